# SPDX-License-Identifier: Apache-2.0
"""The plant family: seeded samples within their ranges, and ``compare --plant-family``."""

import json

import numpy as np
import pytest

from mpc_tracker.analysis.family_report import Ratio, along_path, ratios, summarise
from mpc_tracker.cli import main
from mpc_tracker.commands.compare import config_file
from mpc_tracker.params import load_parameter_file
from mpc_tracker.sim.family import FamilyError, load_family, sample_family, sample_plant

FAMILY = config_file("plant_family.yaml")


def test_the_shipped_family_has_the_ranges_of_issue_19():
    family = load_family(FAMILY)
    assert family.ranges == {
        "plant_speed_time_constant": (0.0, 0.5), "plant_steering_time_constant": (0.0, 0.2),
        "plant_actuation_delay": (0.0, 0.2), "plant_yaw_inertia_scale": (0.8, 1.3),
        "plant_cornering_stiffness_scale": (0.7, 1.1), "plant_gps_noise_std": (0.0, 0.03),
        "plant_speed_noise_std": (0.0, 0.05), "plant_speed_bias": (-0.2, 0.2),
        "plant_yaw_rate_noise_std": (0.0, 0.01), "plant_yaw_rate_bias": (-0.02, 0.02)}
    assert family.models == ("st", "mb") and family.vehicles == (1, 2, 3)
    assert family.told_error == (0.7, 1.3)
    assert set(family.tracks) == {"lane_change", "s_curve", "circle"}
    assert all(6.0 <= s <= 12.0 for speeds in family.tracks.values() for s in speeds)


def test_samples_are_seeded_within_their_ranges_and_do_not_depend_on_the_size():
    family = load_family(FAMILY)
    samples = sample_family(family, [1, 2], 40, seed=3)
    for sample in samples:
        for name, (low, high) in family.ranges.items():
            assert low <= sample.plant[name] <= high
        for told, truth in family.estimates.items():
            assert (0.7 * sample.plant[truth] - 1e-12 <= sample.told[told]
                    <= 1.3 * sample.plant[truth] + 1e-12)
        assert sample.model == ("st", "mb")[sample.index % 2]
    # Spread over the ranges, not a point: each value takes most of its range in 40 samples.
    for name, (low, high) in family.ranges.items():
        drawn = [s.plant[name] for s in samples if s.vehicle == 1]
        assert max(drawn) - min(drawn) > 0.7 * (high - low)
    # Sample i is the same on its own, in a smaller family, and on another call.
    assert sample_family(family, [1, 2], 3, seed=3)[:3] == samples[:3]
    assert sample_plant(family, 2, 7, seed=3) == samples[40 + 7]
    assert sample_plant(family, 1, 7, seed=3) != sample_plant(family, 2, 7, seed=3)
    assert sample_plant(family, 1, 7, seed=4) != sample_plant(family, 1, 7, seed=3)
    seeds = {s.plant["plant_seed"] for s in samples}
    assert len(seeds) == len(samples)  # every sample its own sensor noise


def test_the_controller_is_told_the_estimates_over_the_shipped_yaml():
    family = load_family(FAMILY)
    sample = sample_plant(family, 3, 0)
    shipped = {"wheelbase": 2.47, "steering_time_constant": 0.03, "delay_compensation": 0.0}
    values = sample.values(shipped)
    assert values["wheelbase"] == 2.47 and values["plant_model"] == "st"
    assert values["steering_time_constant"] == sample.told["steering_time_constant"]
    assert values["plant_actuation_delay"] == sample.plant["plant_actuation_delay"]
    identified = sample.identified_values(shipped, {"delay_compensation": 0.05})
    assert identified["delay_compensation"] == 0.05
    assert identified["steering_time_constant"] == 0.03  # identify's, else the shipped YAML's
    row = sample.record()
    assert row["plant_sample"] == 0 and row["plant_yaw_inertia_scale"] == sample.plant[
        "plant_yaw_inertia_scale"]
    assert row["delay_compensation_factor"] == sample.told_factors["delay_compensation"]


GOOD = {"models": "[st]", "vehicles": "[1]", "tracks": "{s_curve: [6]}"}


@pytest.mark.parametrize(("entry", "text", "reason"), [
    ("ranges", "{plant_speed_time_constant: [0.5, 0.1]}", "wrong way round"),
    ("ranges", "{speed_time_constant: [0, 0.1]}", "not a plant_* parameter"),
    ("ranges", "{plant_gps_noise_std: [-1, 0.1]}", "plant_gps_noise_std"),
    ("models", "[bicycle]", "models: expected some of ks, st, mb"),
    ("estimates", "{delay_compensation: plant_actuation_delay}", "which has no range"),
    ("colour", "red", "unknown entries ['colour']"),
])
def test_a_bad_family_file_is_one_line_naming_the_entry(tmp_path, entry, text, reason):
    path = tmp_path / "family.yaml"
    path.write_text("".join(f"{k}: {v}\n" for k, v in {**GOOD, entry: text}.items()))
    with pytest.raises(FamilyError, match="family.yaml") as error:
        load_family(path)
    assert reason in str(error.value)
    path.write_text("".join(f"{k}: {v}\n" for k, v in GOOD.items()))
    assert load_family(path).tracks == {"s_curve": (6.0,)}


def test_along_path_gives_arc_length_and_signed_cross_track_error():
    path = np.column_stack((np.linspace(0.0, 10.0, 11), np.zeros(11)))
    arc, error = along_path(path, np.array([[2.5, 0.03], [7.25, -0.01], [0.0, 0.0]]))
    assert arc == pytest.approx([2.5, 7.25, 0.0]) and error == pytest.approx([0.03, -0.01, 0.0])
    # A closed circle (radius 10, counter-clockwise): a lap and a bit counts on past its length.
    angle = np.linspace(0.0, 2.0 * np.pi, 629, endpoint=False)
    circle = np.column_stack((10.0 * np.sin(angle), 10.0 * (1.0 - np.cos(angle))))
    lap = np.linspace(0.0, 2.2 * np.pi, 300)
    inside = np.column_stack((9.95 * np.sin(lap), 10.0 - 9.95 * np.cos(lap)))
    arc, error = along_path(circle, inside, closed=True)
    assert np.all(np.diff(arc) > 0.0) and arc[-1] == pytest.approx(10.0 * 2.2 * np.pi, rel=2e-3)
    assert error == pytest.approx(np.full(len(lap), 0.05), abs=1e-3)  # inside: to the left


def test_the_summary_takes_the_best_baseline_of_each_plant():
    def row(controller, sample, rms, vehicle="1"):
        return {"vehicle": vehicle, "plant_sample": sample, "plant": "st", "track": "circle",
                "speed": 6.0, "controller": controller, "cross_track_rms_m": rms,
                "cross_track_max_m": 2 * rms, "constraint_violations": 0,
                "goal_reached": True}

    records = [row("mpc", 0, 0.01), row("pure_pursuit", 0, 0.02), row("stanley", 0, 0.04),
               row("mpc", 1, 0.03), row("pure_pursuit", 1, 0.05), row("stanley", 1, 0.01),
               row("mpc", 2, 0.02), row("pure_pursuit", 2, 0.04), row("stanley", 2, 0.05)]
    found = ratios(records)
    assert [r.ratio for r in found] == pytest.approx([0.5, 3.0, 0.5])
    assert [r.baseline for r in found] == ["pure_pursuit", "stanley", "pure_pursuit"]
    overall, vehicle_1 = summarise(found)
    assert overall["vehicle"] == "all" and vehicle_1["vehicle"] == "1"
    assert overall["median"] == pytest.approx(0.5)
    assert overall["p90"] == pytest.approx(0.5 + 0.8 * 2.5)  # numpy's linear interpolation
    assert overall["worst"] == pytest.approx(3.0) and overall["mpc_wins"] == 2
    assert overall["mpc_max_m"] == pytest.approx(0.06)
    assert overall["baseline_goals_missed"] == 0
    records[1]["goal_reached"] = False  # sample 0's best baseline left the path
    assert summarise(ratios(records))[0]["baseline_goals_missed"] == 1
    assert Ratio("1", 0, "st", "c", 1.0, "mpc", 0.0, 0.0, 0, True, "stanley", 0.0).ratio == 1.0


TINY = ["compare", "--plant-family", str(FAMILY), "--family-size", "2", "--vehicles", "1",
        "--tracks", "s_curve", "--speeds", "6", "--duration", "2", "--workers", "1"]


def cell_files(out):
    return {path.name: path.stat().st_mtime_ns for path in (out / "cells").glob("*.npz")}


def test_a_tiny_family_runs_end_to_end_and_resumes_without_running_again(tmp_path, capsys):
    out = tmp_path / "family"
    assert main([*TINY, "--out", str(out)]) == 0
    records = json.loads((out / "compare.json").read_text())
    assert len(records) == 6  # 2 plants x 3 controllers
    assert sorted((r["plant_sample"], r["plant"], r["controller"]) for r in records) == [
        (i, ("st", "mb")[i], c) for i in (0, 1) for c in ("mpc", "pure_pursuit", "stanley")]
    sample = sample_plant(load_family(FAMILY), 1, 1)
    row = next(r for r in records if r["plant_sample"] == 1 and r["controller"] == "mpc")
    for name, value in {**sample.plant, **sample.told}.items():
        assert row[name] == value
    summary = json.loads((out / "family_summary.json").read_text())
    assert summary["family_size"] == 2 and summary["vehicles"] == [1]
    overall = summary["summary"][0]
    assert (overall["track"], overall["speed"], overall["vehicle"]) == ("s_curve", 6.0, "all")
    assert overall["samples"] == 2
    assert 0.0 < overall["median"] <= overall["p90"] <= overall["worst"]
    table = (out / "compare.md").read_text()
    assert "| median | p90 | worst |" in table and "best baseline missed goal" in table
    assert "| MPC | s_curve | 6 | all | 2 |" in table
    assert "| 1 | 1 | mb | s_curve | 6 |" in table  # every run below the summary
    for figure in ("family_ratios.png", "error_along_path_s_curve.png", "xy_s_curve.png"):
        assert (out / figure).stat().st_size > 10000
    kept = cell_files(out)
    assert len(kept) == 6
    capsys.readouterr()

    assert main([*TINY, "--out", str(out)]) == 0  # resumed: nothing runs again
    assert cell_files(out) == kept
    assert json.loads((out / "compare.json").read_text()) == records
    assert "6/6" in capsys.readouterr().err

    assert main([*TINY[:4], "3", *TINY[5:], "--out", str(out)]) == 0  # one more sample
    grown = cell_files(out)
    assert len(grown) == 9 and all(grown[name] == stamp for name, stamp in kept.items())
    assert len(json.loads((out / "compare.json").read_text())) == 9


def test_identified_parameters_add_an_mpc_column_for_the_samples_that_have_them(tmp_path):
    identified = tmp_path / "identified" / "vehicle_1"
    identified.mkdir(parents=True)
    (identified / "sample_0.yaml").write_text(
        "/**:\n  ros__parameters:\n    speed_time_constant: 0.3\n"
        "    steering_time_constant: 0.1\n    delay_compensation: 0.05\n")
    out = tmp_path / "family"
    assert main(["compare", "--plant-family", str(FAMILY), "--family-size", "2",
                 "--vehicles", "1", "--tracks", "s_curve", "--speeds", "6", "--duration", "2",
                 "--controllers", "mpc", "--workers", "1",
                 "--controller-params-per-sample", str(tmp_path / "identified"),
                 "--out", str(out)]) == 0
    records = json.loads((out / "compare.json").read_text())
    assert sorted((r["plant_sample"], r["controller"]) for r in records) == [
        (0, "mpc"), (0, "mpc_identified"), (1, "mpc")]
    assert "MPC (identified) rms / max (m)" in (out / "compare.md").read_text()


def test_the_shipped_lags_column_runs_the_vehicle_file_as_it_ships(tmp_path, capsys):
    """mpc_shipped: the car file's own lags (what an owner runs before identifying), not told."""
    out = tmp_path / "family"
    assert main(["compare", "--plant-family", str(FAMILY), "--family-size", "1",
                 "--vehicles", "1", "--tracks", "s_curve", "--speeds", "6", "--duration", "2",
                 "--controllers", "mpc,mpc_shipped,pure_pursuit", "--workers", "1",
                 "--out", str(out)]) == 0
    records = {r["controller"]: r for r in json.loads((out / "compare.json").read_text())}
    assert sorted(records) == ["mpc", "mpc_shipped", "pure_pursuit"]
    file = load_parameter_file(config_file("vehicle_1.yaml"), "controller")
    sample = sample_plant(load_family(FAMILY), 1, 0)
    for name in ("speed_time_constant", "steering_time_constant", "delay_compensation"):
        assert records["mpc_shipped"][name] == file[name]  # what each controller ran with
        assert records["mpc"][name] == sample.told[name]
    summary = json.loads((out / "family_summary.json").read_text())
    assert {row["mpc"] for row in summary["summary"]} == {"mpc", "mpc_shipped"}
    assert "MPC (shipped lags) rms / max (m)" in (out / "compare.md").read_text()
    capsys.readouterr()
    assert main(["compare", "--controllers", "mpc_shipped", "--out", str(tmp_path / "x")]) == 2
    assert "mpc_shipped: with --plant-family" in capsys.readouterr().err


@pytest.mark.parametrize(("arguments", "reason"), [
    (["--plants", "st"], "the family file names the plant models"),
    (["--noise", "0.02"], "the family samples them"),
    (["--family-size", "0"], "--family-size must be at least 1"),
    (["--vehicles", "params"], "CommonRoad vehicles"),
    (["--tracks", "figure_eight"], "use --speeds"),
    (["--figure-sample", "40"], "--figure-sample 40"),
    (["--samples", "30"], "--samples: 30 is not within the 30 samples 0-29"),
    (["--samples", "3-1"], "--samples: 3-1 is not within"),
    (["--samples", "a"], "--samples: 'a' is not an index or a range A-B"),
    (["--samples", "2,5", "--figure-sample", "0"], "--figure-sample 0 is not one of the samples"),
])
def test_family_options_are_checked_in_one_line(tmp_path, capsys, arguments, reason):
    assert main(["compare", "--plant-family", "default", *arguments,
                 "--out", str(tmp_path)]) == 2
    assert reason in capsys.readouterr().err


@pytest.mark.parametrize("option", [["--family-size", "3"], ["--samples", "1"]])
def test_family_options_need_a_family(tmp_path, capsys, option):
    assert main(["compare", *option, "--out", str(tmp_path)]) == 2
    assert f"{option[0]} needs --plant-family" in capsys.readouterr().err


def test_samples_runs_only_those_each_the_same_plant_as_in_the_whole_family(tmp_path):
    """A worst row rerun alone (--samples) is the row of the whole run, not another plant."""
    grid = ["compare", "--plant-family", "default", "--family-size", "3", "--vehicles", "1",
            "--tracks", "s_curve", "--speeds", "6", "--duration", "2",
            "--controllers", "pure_pursuit", "--workers", "1"]
    assert main([*grid, "--out", str(tmp_path / "whole")]) == 0
    assert main([*grid, "--samples", "2", "--out", str(tmp_path / "one")]) == 0
    whole = {r["plant_sample"]: r for r in
             json.loads((tmp_path / "whole" / "compare.json").read_text())}
    alone = json.loads((tmp_path / "one" / "compare.json").read_text())
    assert sorted(whole) == [0, 1, 2] and [r["plant_sample"] for r in alone] == [2]
    assert alone[0] == whole[2] != {**whole[1], "plant_sample": 2}  # every sampled value, the run
    summary = json.loads((tmp_path / "one" / "family_summary.json").read_text())
    assert summary["plant_samples"] == [2]


def test_the_baseline_sweep_over_the_family_scores_one_gain_set_on_every_sample():
    from mpc_tracker.sim.tuning import family_score

    mean, runs = family_score("stanley", {"gain": 2.0, "softening": 0.5}, load_family(FAMILY),
                              1, 2, 1, [("s_curve", 6.0)])
    assert [(r["plant_sample"], r["plant"], r["track"]) for r in runs] == [
        (0, "st", "s_curve"), (1, "mb", "s_curve")]
    scores = [r["cross_track_rms_m"] if r["goal_reached"] else 1.0 for r in runs]  # a miss: 1 m
    assert mean == pytest.approx(np.mean(scores)) and 0.0 < mean < 1.0
