# SPDX-License-Identifier: Apache-2.0
"""Reversing runs read back from their bags (issue 21's leftovers), and the three-point turn.

A bag of a path with cusps is judged as the controller drove it: each command against the
bounds of its own direction segment (which the path and the run's parameters decide, through
the core's own cusp decisions), with the cusp stops and the goal errors. The bags are real
MCAP files of an offline closed loop (real OSQP), read back with the evaluation's reader.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from mpc_tracker.analysis.evaluation import evaluate_run, load_run, tracking_series
from mpc_tracker.cli import main
from mpc_tracker.control.model import VehicleGeometry
from mpc_tracker.control.path_waypoints import pose_facing
from mpc_tracker.control.reference import PathError
from mpc_tracker.params import load_parameter_file, resolve
from mpc_tracker.sim.manoeuvres import (
    MANOEUVRES,
    ROAD_WIDTH_M,
    manoeuvre_poses,
    road_three_point_turn,
    run_manoeuvre,
    scenario_poses,
)
from mpc_tracker.sim.offline_bag import write_offline_bag

CONFIG = Path(__file__).resolve().parents[1] / "config"


@pytest.fixture(scope="module")
def reversing_bag(tmp_path_factory) -> tuple[Path, object]:
    """The three-point turn scenario driven offline by the MPC, and the bag of that run."""
    root = tmp_path_factory.mktemp("reversing_bag")
    values = resolve({"allow_reversing": True})
    run = run_manoeuvre(scenario_poses("three_point_turn", values), values)
    write_offline_bag(root / "bag", run, run.values)
    return root / "bag", run


@pytest.fixture(scope="module", params=[0.15, -0.15], ids=["bias+0.15", "bias-0.15"])
def biased_bag(request, tmp_path_factory) -> tuple[Path, object]:
    """The three-point turn on CommonRoad's KS of vehicle 2 (0.3 s speed loop, 0.1 s servo,
    2 cm GPS) whose wheel speed reads ``request.param`` m/s high, and its bag with the twist
    the sensors measured (as a car's odometry carries it)."""
    root = tmp_path_factory.mktemp("biased_bag")
    values = {**load_parameter_file(CONFIG / "vehicle_2.yaml", "controller"),
              "allow_reversing": True, "delay_compensation": 0.0, "plant_model": "ks",
              "plant_speed_time_constant": 0.3, "plant_steering_time_constant": 0.1,
              "speed_time_constant": 0.3, "steering_time_constant": 0.1,
              "plant_gps_noise_std": 0.02, "plant_speed_bias": request.param}
    geometry = VehicleGeometry.from_parameters(resolve(values))
    run = run_manoeuvre(manoeuvre_poses(MANOEUVRES["three_point_turn"], geometry, heading=0.3),
                        values, duration=60.0)
    write_offline_bag(root / "bag", run, run.values, sensor_twist=True)
    return root / "bag", run


def _segments_of(run) -> np.ndarray:
    return np.array([step.reference.progress.segment for step in run.log.steps])


def test_a_reversing_bag_evaluates_without_violations_and_as_the_run_measured(reversing_bag):
    bag, run = reversing_bag
    recorded = load_run(bag)
    speeds = np.array(list(recorded.commands.values()))[:, 0]
    assert speeds.min() < -0.5 and speeds.max() > 0.5  # it reversed and drove forward
    metrics = evaluate_run(recorded, recorded.parameters())
    assert metrics["constraint_violations"] == 0  # before: every reverse command was one
    assert metrics["cusps"] == 2 and metrics["cusps_stopped"] == 1.0
    assert metrics["cusp_stop_error_max_m"] <= run.values["cusp_tolerance"]
    assert metrics["goal_reached"]
    assert metrics["goal_position_error_m"] <= run.values["xy_goal_tolerance"]
    assert metrics["goal_heading_error_rad"] <= run.values["yaw_goal_tolerance"]
    for key in ("cross_track_rms_m", "cross_track_max_m", "cusp_stop_error_max_m",
                "goal_position_error_m", "goal_heading_error_rad"):
        assert metrics[key] == pytest.approx(run.metrics[key], abs=1e-9), key
    assert metrics["cusp_stop_errors_m"] == pytest.approx(run.metrics["cusp_stop_errors_m"])


def test_the_segments_the_evaluation_finds_are_the_ones_the_controller_tracked(reversing_bag):
    bag, run = reversing_bag
    recorded = load_run(bag)
    series = tracking_series(recorded, recorded.parameters())
    tracked = _segments_of(run)
    assert len(series.segments) == len(tracked)
    assert np.array_equal(series.segments, tracked)
    assert sorted(set(tracked)) == [0, 1, 2]


def test_a_biased_wheel_speed_bag_is_split_where_the_controller_switched(biased_bag):
    # The controller takes its learnt wheel-speed bias out of the wheel speed at a cusp;
    # the evaluation takes out the bias each step reported (diagnostics), so it finds the
    # switches where they were. Read raw, 12-13 steps fell in the wrong segment: 1-4
    # commands counted as violations, and a cusp stop of 16-21 mm read as 57-66 mm.
    bag, run = biased_bag
    recorded = load_run(bag)
    series = tracking_series(recorded, recorded.parameters())
    assert np.array_equal(series.segments, _segments_of(run))
    metrics = evaluate_run(recorded, recorded.parameters())
    assert metrics["constraint_violations"] == 0
    assert metrics["cusp_stop_errors_m"] == pytest.approx(run.metrics["cusp_stop_errors_m"])


def _flip_one_command(recorded, segments: np.ndarray, segment: int) -> None:
    """The first moving command on ``segment`` driven the other way (as a sign bug would)."""
    stamps = [step.stamp_ns for step in recorded.answered_steps()]
    for stamp, index in zip(stamps, segments, strict=True):
        speed, yaw_rate = recorded.commands[stamp]
        if index == segment and abs(speed) > 0.3:
            recorded.commands[stamp] = np.array([-speed, yaw_rate])
            return
    raise AssertionError(f"no moving command on segment {segment}")


@pytest.mark.parametrize("segment", [0, 1])
def test_a_command_the_wrong_way_for_its_segment_stays_a_violation(reversing_bag, segment):
    bag, run = reversing_bag
    recorded = load_run(bag)
    _flip_one_command(recorded, _segments_of(run), segment)
    assert evaluate_run(recorded, recorded.parameters())["constraint_violations"] == 1


def test_without_allow_reversing_every_reverse_command_is_a_violation(reversing_bag):
    bag, _ = reversing_bag
    recorded = load_run(bag)
    metrics = evaluate_run(recorded, recorded.parameters({"allow_reversing": False}))
    speeds = np.array([recorded.commands[step.stamp_ns][0]
                       for step in recorded.answered_steps()])
    assert metrics["constraint_violations"] == int(np.count_nonzero(speeds < -1e-6)) > 20
    assert "cusps" not in metrics  # the path ends at its first cusp: no segments


def test_the_three_point_turn_keeps_its_tyres_on_a_7_m_road_at_full_lock():
    values = resolve({})
    moves = road_three_point_turn(values)
    limit = values["steering_limit"]
    assert [move.direction for move in moves] == [1, -1, 1, 1]
    assert [move.steering for move in moves] == [limit, -limit, limit, 0.0]  # min radius
    rear = manoeuvre_poses(moves, VehicleGeometry(values["wheelbase"], 0.0, 0.0))
    half = 0.5 * values["vehicle_width"]
    tyres = np.concatenate([rear[:, 1] + along * np.sin(rear[:, 2]) + side * np.cos(rear[:, 2])
                            for along in (0.0, values["wheelbase"]) for side in (half, -half)])
    near = -(0.25 + half)
    assert near <= tyres.min() <= near + 0.25 + 1e-3  # the reverse leg ends at the near kerb
    assert near + ROAD_WIDTH_M - 0.25 - 1e-3 <= tyres.max() <= near + ROAD_WIDTH_M
    assert rear[-1, 2] == pytest.approx(math.pi, abs=1e-6)  # back down the road


def test_the_three_point_turn_poses_face_the_vehicle_heading_as_smac_s_do():
    values = resolve({})
    poses = scenario_poses("three_point_turn", values)
    facing = pose_facing(poses[:, :2], poses[:, 2])
    assert facing is not None
    runs = facing[np.r_[True, facing[1:] != facing[:-1]]]
    assert runs.tolist() == [1, -1, 1]  # the reverse leg's poses face against the travel


def test_a_road_too_narrow_for_the_car_is_refused_in_one_line():
    with pytest.raises(PathError, match="too narrow for a three-point turn") as caught:
        road_three_point_turn(resolve({"steering_limit": 0.2}))
    assert "\n" not in str(caught.value)


@pytest.mark.parametrize("vehicle", [1, 2, 3])
def test_a_car_that_turns_round_in_one_arc_is_refused_as_such(vehicle):
    """CommonRoad's cars at their library steering limits (0.91-1.066 rad): 1.4-1.9 m radii."""
    values = resolve(load_parameter_file(CONFIG / f"vehicle_{vehicle}.yaml", "controller"))
    with pytest.raises(PathError, match="turns round on a 7 m road in one forward arc") as caught:
        road_three_point_turn(values)
    assert "\n" not in str(caught.value) and "too narrow" not in str(caught.value)


def _run_cli(capsys, *args: str) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_simulate_three_point_turn_reports_the_cusps_and_the_goal(tmp_path, capsys):
    code, out, err = _run_cli(capsys, "simulate", "--scenario", "three_point_turn",
                              "--out", tmp_path / "out")
    assert code == 0, err
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["cusps"] == 2 and metrics["cusps_stopped"] == 1.0
    assert metrics["constraint_violations"] == 0 and metrics["goal_reached"]
    assert metrics["cross_track_rms_m"] < 0.02
    assert "2/2 cusps stopped within 0.1 m" in out and "goal reached" in out
    code, out, err = _run_cli(capsys, "evaluate", tmp_path / "out" / "bag", "--json",
                              tmp_path / "evaluated.json")
    assert code == 0, err
    evaluated = json.loads((tmp_path / "evaluated.json").read_text())
    assert evaluated["cusps_stopped"] == 1.0 and evaluated["constraint_violations"] == 0
    assert evaluated["goal_position_error_m"] == pytest.approx(
        metrics["goal_position_error_m"], abs=1e-9)


def test_simulate_three_point_turn_on_a_car_that_cannot_turn_is_one_line(tmp_path, capsys):
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"steering_limit": 0.2}}}))
    code, _, err = _run_cli(capsys, "simulate", "--scenario", "three_point_turn",
                            "--params", params, "--out", tmp_path / "out")
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "too narrow for a three-point turn" in lines[0], err
    assert "Traceback" not in err
