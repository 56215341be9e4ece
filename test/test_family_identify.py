# SPDX-License-Identifier: Apache-2.0
"""``compare --plant-family --identify``: each sample identified from one drive of its own.

The tiny family is vehicle 2's samples 1 (MB) and 26 (ST) at seed 0: speed loops of 41 and
19 ms, servos of 55 and 137 ms, delays of 185 and 105 ms, twist noise and bias. Each is
driven once by the MPC with the shipped vehicle_2.yaml (its guess of a car's lags, not these)
along the lane change from rest; identify sees the wheel speed and the IMU yaw rate the
plant's sensors measure. The tyres' yaw lag and the sensors' noise trade servo lag against
delay (their sum is what the yaw rate shows), so each is checked within 0.05 s and their sum
within 30 %; the speed loop, seen in the speed alone, within 30 %. Sample 26's 19 ms speed
loop is too quick for its drive to show (its ramp is the acceleration limit's): identify
refuses it rather than guess, and the sample has no identified run (the report says why).
(Seed 1's samples 0 and 1 served here until the car files' filter followed the GPS noise:
their drives then showed even a 25 ms delay, and both were identified.)
"""

from __future__ import annotations

import json

import pytest

from mpc_tracker.cli import main
from mpc_tracker.commands.compare import config_file
from mpc_tracker.commands.family_identify import identification_cell
from mpc_tracker.params import load_parameter_file
from mpc_tracker.sim.family import load_family, sample_plant

FAMILY = config_file("plant_family.yaml")
TINY = ["compare", "--plant-family", str(FAMILY), "--family-size", "30", "--samples", "1,26",
        "--vehicles", "2", "--seed", "0", "--tracks", "s_curve", "--speeds", "6",
        "--duration", "2", "--workers", "1", "--identify"]


def test_each_sample_is_identified_from_its_own_drive_and_runs_the_identified_column(
        tmp_path, capsys):
    out = tmp_path / "family"
    assert main([*TINY, "--out", str(out)]) == 0
    family = load_family(FAMILY)
    for index in (1,):
        sample = sample_plant(family, 2, index, seed=0)
        path = out / "identified" / "vehicle_2" / f"sample_{index}.yaml"
        found = load_parameter_file(path, "controller")
        assert sorted(found) == ["delay_compensation", "speed_time_constant",
                                 "steering_time_constant"]
        true = {name: sample.plant[f"plant_{truth}"] for name, truth in (
            ("speed_time_constant", "speed_time_constant"),
            ("steering_time_constant", "steering_time_constant"),
            ("delay_compensation", "actuation_delay"))}
        print(index, sample.model, "true", true, "identified", found)
        # 0.041 s of speed loop on this MB car: identified 0.047 s from the drive of the car
        # files before the walking-pace filter, 0.056 s (+- 0.007) from their drive since;
        # over the family the median error is 13-14 ms either way (docs/plant_family.md)
        assert abs(found["speed_time_constant"] - true["speed_time_constant"]) < max(
            0.3 * true["speed_time_constant"], 0.02)
        lag = found["steering_time_constant"] + found["delay_compensation"]
        assert lag == pytest.approx(true["steering_time_constant"]
                                    + true["delay_compensation"], rel=0.3)
        for name in ("steering_time_constant", "delay_compensation"):
            assert abs(found[name] - true[name]) < 0.05, name
        assert (path.with_name(f"sample_{index}.identify.json")).is_file()
        bag = out / "identification" / "vehicle_2" / f"sample_{index}" / "bag"
        assert (bag / "metadata.yaml").is_file()
    records = json.loads((out / "compare.json").read_text())
    assert sorted((r["plant_sample"], r["controller"]) for r in records) == [
        *((1, c) for c in ("mpc", "mpc_identified", "pure_pursuit", "stanley")),
        (26, "mpc"), (26, "pure_pursuit"), (26, "stanley")]
    run = next(r for r in records if r["plant_sample"] == 1 and r["controller"] ==
               "mpc_identified")
    assert run["plant"] == "mb"
    summary = json.loads((out / "family_summary.json").read_text())
    assert {row["mpc"] for row in summary["summary"]} == {"mpc", "mpc_identified"}
    identified = [row for row in summary["summary"] if row["mpc"] == "mpc_identified"]
    assert identified[0]["samples"] == 1
    entries = summary["identification"]
    assert [(e["plant_sample"], e["status"]) for e in entries] == [(1, "identified"),
                                                                   (26, "refused")]
    assert "cannot identify speed_time_constant: the fit leaves it undetermined" in (
        entries[1]["reason"])
    assert not (out / "identified" / "vehicle_2" / "sample_26.yaml").exists()
    assert all(e["drive_goal_reached"] for e in entries)
    table = (out / "compare.md").read_text()
    assert "| MPC (identified) | s_curve | 6 | all | 1 |" in table
    assert "1 of 2 samples identified" in table
    capsys.readouterr()

    assert main([*TINY, "--out", str(out)]) == 0  # resumed: no drive runs again
    err = capsys.readouterr().err
    assert "2/2" in err and "7/7" in err
    assert json.loads((out / "family_summary.json").read_text())["identification"] == entries


def test_a_drive_identify_refuses_gives_no_values_and_says_why(tmp_path):
    """A straight line: the servo and the delay are not excited, identify refuses, says why."""
    straight = tmp_path / "straight.csv"
    straight.write_text("x,y\n" + "".join(f"{x:.1f},0.0\n" for x in range(0, 61)))
    from mpc_tracker.commands.compare import vehicle_values
    from mpc_tracker.params import resolve

    sample = sample_plant(load_family(FAMILY), 2, 0, seed=1)
    values = resolve({**vehicle_values(resolve({}), "2"), **sample.plant_values()})
    result = identification_cell({"vehicle": "2", "plant_sample": 0, "plant": "st",
                                  "track": f"file:{straight}", "speed": 4.0, "values": values})
    record = result["record"]
    assert record["status"] == "refused"
    assert record["reason"].startswith("cannot identify ")
    assert "parameter_file" not in record and "identified" not in record
    assert result["arrays"]  # the bag is kept all the same


@pytest.mark.parametrize(("arguments", "reason"), [
    (["--controller-params-per-sample", "."], "drop --controller-params-per-sample"),
    (["--controllers", "stanley"], "--controllers needs mpc"),
])
def test_identify_options_are_checked_in_one_line(tmp_path, capsys, arguments, reason):
    assert main(["compare", "--plant-family", "default", "--identify", *arguments,
                 "--out", str(tmp_path)]) == 2
    assert reason in capsys.readouterr().err


def test_identify_needs_a_family(tmp_path, capsys):
    assert main(["compare", "--identify", "--out", str(tmp_path)]) == 2
    assert "--identify needs --plant-family" in capsys.readouterr().err


def test_a_speed_loop_too_quick_to_see_is_refused_alone_and_the_others_keep_their_spread():
    """Vehicle 2 sample 26 (seed 0): a 19 ms speed loop, its ramp shaped by the acceleration
    limit alone. The fit leaves it at its bound 0 with a Jacobian column of zeros; that one
    column once made every standard deviation infinite, and the refusal named all five."""
    from mpc_tracker.commands.compare import _track_digest, vehicle_values
    from mpc_tracker.commands.family_identify import (
        IDENTIFICATION_TRACK,
        identification_cells,
    )
    from mpc_tracker.params import resolve

    family = load_family(FAMILY)
    sample = sample_plant(family, 2, 26)
    assert sample.plant["plant_speed_time_constant"] < 0.02
    shipped = {2: vehicle_values(resolve(family.params), "2", {})}
    cell = identification_cells([sample], shipped, _track_digest(IDENTIFICATION_TRACK))[0]
    record = identification_cell(cell.params)["record"]
    assert record["status"] == "refused"
    reason = record["reason"]
    assert reason.startswith("cannot identify speed_time_constant: the fit leaves it "
                             "undetermined"), reason
    assert reason.count("cannot identify") == 1, reason
