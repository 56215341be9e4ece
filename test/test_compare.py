# SPDX-License-Identifier: Apache-2.0
"""``mpc-tracker compare`` and the track options of ``simulate``, end to end."""

import json

import pytest

from mpc_tracker.cli import main


def test_compare_writes_records_a_table_and_a_plot_per_track(tmp_path, capsys):
    out = tmp_path / "cmp"
    code = main(["compare", "--tracks", "s_curve,circle", "--speeds", "3", "--noise", "0.02",
                 "--delay", "0.1", "--out", str(out)])
    assert code == 0
    records = json.loads((out / "compare.json").read_text())
    assert len(records) == 6
    keys = {"track", "speed", "controller", "cross_track_rms_m", "cross_track_max_m",
            "goal_reached", "constraint_violations"}
    assert all(keys <= set(record) for record in records)
    assert {(r["track"], r["controller"]) for r in records} == {
        (t, c) for t in ("s_curve", "circle") for c in ("mpc", "pure_pursuit", "stanley")}
    # The defaults are today's grid: our kinematic plant, the parameters as given.
    assert {(r["plant"], r["vehicle"]) for r in records} == {("kinematic", "params")}
    table = (out / "compare.md").read_text()
    assert "| s_curve | 3 |" in table and "| circle | 3 |" in table
    assert table.startswith("Cross-track") and "| plant |" not in table
    assert (out / "xy_s_curve.png").stat().st_size > 10000
    assert (out / "xy_circle.png").stat().st_size > 10000
    captured = capsys.readouterr()
    assert "6/6" in captured.err  # the progress bar
    assert "MPC rms / max (m)" in captured.out
    timing = captured.err.strip().splitlines()[-1]  # where the time went
    assert timing.startswith("cluster start ") and ", cells " in timing
    assert "cluster close" in timing


def test_a_cell_given_twice_runs_once_and_its_track_is_drawn(tmp_path):
    out = tmp_path / "cmp"
    assert main(["compare", "--tracks", "s_curve", "--speeds", "3,3", "--duration", "2",
                 "--controllers", "mpc", "--out", str(out)]) == 0
    assert len(list((out / "cells").glob("*.npz"))) == 1
    assert (out / "xy_s_curve.png").stat().st_size > 10000


def refusing_figure(*args, **kwargs) -> bytes:
    """A figure that cannot be drawn (on the worker)."""
    raise RuntimeError("no backend for this figure")


def test_a_figure_that_cannot_be_drawn_is_one_line_and_the_tables_are_written(
        tmp_path, capsys, monkeypatch):
    from mpc_tracker.commands import compare

    monkeypatch.setattr(compare, "render_track", refusing_figure)
    out = tmp_path / "cmp"
    assert main(["compare", "--tracks", "s_curve", "--speeds", "3", "--duration", "2",
                 "--controllers", "mpc", "--out", str(out)]) == 0
    assert len(json.loads((out / "compare.json").read_text())) == 1
    assert not (out / "xy_s_curve.png").exists()
    assert ("xy_s_curve.png not drawn: RuntimeError: no backend for this figure"
            in capsys.readouterr().err)


@pytest.mark.parametrize(
    ("arguments", "reason"),
    [
        (["--tracks", "oval"], "unknown track 'oval'"),
        (["--speeds", "1,fast"], "'fast' is not a number"),
        (["--speeds", "-1"], "not a positive speed"),
        (["--controllers", "lqr"], "unknown controller 'lqr'"),
        (["--noise", "-0.1"], "--noise must be zero or positive"),
        (["--plants", "bicycle"], "unknown plant 'bicycle'"),
        (["--vehicles", "7"], "unknown vehicle '7'"),
        (["--plants", "st", "--tracks", "s_curve", "--speeds", "4"], "vehicle_2.yaml"),
    ],
)
def test_compare_rejects_bad_arguments_in_one_line(tmp_path, capsys, arguments, reason):
    assert main(["compare", *arguments, "--out", str(tmp_path)]) == 2
    assert reason in capsys.readouterr().err


def test_compare_on_a_commonroad_st_plant_of_vehicle_2(tmp_path, capsys):
    out = tmp_path / "st"
    code = main(["compare", "--plants", "st", "--vehicles", "2", "--tracks", "s_curve",
                 "--speeds", "4", "--duration", "3", "--noise", "0.02", "--delay", "0.1",
                 "--out", str(out)])
    assert code == 0
    records = json.loads((out / "compare.json").read_text())
    assert [(r["plant"], r["vehicle"], r["controller"]) for r in records] == [
        ("st", "2", c) for c in ("mpc", "pure_pursuit", "stanley")]
    for r in records:  # 3 s from rest: the vehicle moved, along the path
        assert r["duration_s"] == pytest.approx(3.0)
        assert 0.0 < r["cross_track_max_m"] < 0.5 and r["top_speed_m_s"] > 1.0
    table = (out / "compare.md").read_text()
    assert "| plant | vehicle | track |" in table and "| st | 2 | s_curve | 4 |" in table
    assert (out / "xy_s_curve.png").stat().st_size > 10000


def test_simulate_a_track_adds_cross_track_metrics(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(["simulate", "--scenario", "lane_change", "--controller", "stanley",
                 "--speed", "2", "--noise", "0.02", "--delay", "0.1", "--out", str(out)])
    assert code == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["goal_reached"] is True
    assert 0.0 < metrics["cross_track_rms_m"] <= metrics["cross_track_max_m"] < 0.2
    assert (out / "figure.png").is_file()
    assert "lane_change at 2 m/s, stanley" in capsys.readouterr().out


def test_simulate_study_runs_are_unchanged_and_reject_track_options(tmp_path, capsys):
    assert main(["simulate", "--scenario", "study1", "--duration", "5",
                 "--out", str(tmp_path / "s1")]) == 0
    metrics = json.loads((tmp_path / "s1" / "metrics.json").read_text())
    assert metrics["position_error_max_m"] < 1e-6 and "cross_track_rms_m" not in metrics
    assert main(["simulate", "--scenario", "study1", "--controller", "stanley",
                 "--out", str(tmp_path)]) == 2
    assert "only --controller mpc" in capsys.readouterr().err


def test_simulate_a_csv_file_path(tmp_path):
    csv = tmp_path / "arc.csv"
    csv.write_text("".join(f"{x:.3f},{0.02 * x * x:.4f}\n" for x in range(0, 31)))
    out = tmp_path / "csv"
    assert main(["simulate", "--scenario", f"file:{csv}", "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["goal_reached"] and metrics["cross_track_max_m"] < 0.05


def test_a_users_actuator_constants_win_over_the_vehicle_files_guess():
    """The file's lags are a guess for a car not identified; its geometry is the car's."""
    from mpc_tracker.commands.compare import vehicle_values
    from mpc_tracker.params import resolve

    given = {"speed_time_constant": 0.0, "delay_compensation": 0.05, "wheelbase": 9.0}
    values = vehicle_values(resolve(given), "2", given)
    assert values["speed_time_constant"] == 0.0 and values["delay_compensation"] == 0.05
    assert values["wheelbase"] == pytest.approx(2.5789128)  # the car's, whatever was given
    assert values["steering_time_constant"] == 0.1  # not given: the file's
    shipped = vehicle_values(resolve(given), "2")
    assert (shipped["speed_time_constant"], shipped["delay_compensation"]) == (0.25, 0.15)


def test_a_users_tuning_wins_over_the_vehicle_files_and_the_cars_limits_do_not():
    """A --params file that retunes the estimator or the cost is run as given (it was
    silently replaced by the file's values); the car's geometry and limits stay the car's."""
    from mpc_tracker.commands.compare import vehicle_values
    from mpc_tracker.params import resolve

    given = {"measurement_filter_time": 0.0, "disturbance_time_constant": 1.0,
             "lateral_jerk_weight": 0.0, "use_measured_twist": "false",
             "steering_limit": 0.2, "speed_limit": 3.0}
    values = vehicle_values(resolve(given), "2", given)
    assert (values["measurement_filter_time"], values["disturbance_time_constant"],
            values["lateral_jerk_weight"], values["use_measured_twist"]) == (0.0, 1.0, 0.0,
                                                                             "false")
    shipped = vehicle_values(resolve({}), "2")
    assert (values["steering_limit"], values["speed_limit"]) == (
        shipped["steering_limit"], shipped["speed_limit"])
    assert shipped["measurement_filter_time"] == 0.6 and shipped["lateral_jerk_weight"] == 5e-5
