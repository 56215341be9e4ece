# SPDX-License-Identifier: Apache-2.0
"""Paths with cusps (issue 21): direction segments, reverse tracking, the switch at a cusp.

Every path here is what the vehicle's antenna traces driving a list of moves (the model's
exact arcs, sim/manoeuvres.py), with Smac-style orientations or NavFn-style identity ones;
nothing is tuned to the controller.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mpc_tracker.control.actuated_model import (
    ActuatedModel,
    actuated_linearization,
    adapt_reference,
)
from mpc_tracker.control.control_loop import ControlLoop, Fix
from mpc_tracker.control.estimator import StateEstimator
from mpc_tracker.control.model import VehicleGeometry
from mpc_tracker.control.mpc import LtvMpc, MpcSettings
from mpc_tracker.control.path_waypoints import direction_segments, distinct_points, pose_headings
from mpc_tracker.control.reference import PathReference, path_reference
from mpc_tracker.control.reversing import SegmentedReference
from mpc_tracker.control.tracking_step import CUSP_STOP_SPEED, MpcTracker
from mpc_tracker.control.vehicle_frame import antenna_twist
from mpc_tracker.params import defaults, load_parameter_file, resolve
from mpc_tracker.sim.manoeuvres import (
    MANOEUVRES,
    Move,
    manoeuvre_poses,
    run_manoeuvre,
    scenario_poses,
)
from mpc_tracker.sim.plants import plant_from_values
from mpc_tracker.sim.simulation import run_closed_loop

CONFIG = Path(__file__).resolve().parents[1] / "config"
GEOMETRY = VehicleGeometry()
# CommonRoad's KS model of vehicle 2, its YAML, a 0.3 s speed loop and a 0.1 s servo the
# controller is told of (the actuator issue's settings).
KS_VEHICLE_2 = {**load_parameter_file(CONFIG / "vehicle_2.yaml", "controller"),
                "delay_compensation": 0.0,  # the plant has no delay: told so
                "plant_model": "ks", "plant_speed_time_constant": 0.3,
                "plant_steering_time_constant": 0.1, "speed_time_constant": 0.3,
                "steering_time_constant": 0.1}


def _poses(name: str, orientations: bool = True, wheelbase: float = 2.5) -> np.ndarray:
    geometry = VehicleGeometry(wheelbase, GEOMETRY.gps_offset_forward, 0.0)
    return manoeuvre_poses(MANOEUVRES[name], geometry, heading=0.3, orientations=orientations)


def test_the_reversing_parameters_are_off_by_default_in_the_one_schema():
    values = defaults()
    assert values["allow_reversing"] is False
    assert values["reverse_speed_limit"] == 1.0
    assert values["cusp_tolerance"] == 0.1


@pytest.mark.parametrize("orientations", [True, False])
def test_a_three_point_turn_splits_at_its_two_cusps_forward_reverse_forward(orientations):
    poses = _poses("three_point_turn", orientations)
    keep = distinct_points(poses[:, :2])
    segments = direction_segments(poses[keep, :2], pose_headings(poses[keep, 2]))
    assert [segment.direction for segment in segments] == [1, -1, 1]
    # Each move is 7 m at 0.05 m spacing: the cusps are poses 140 and 280.
    assert [segment.last for segment in segments[:2]] == [140, 280]


def test_a_straight_reverse_path_is_one_reverse_segment_from_its_orientations():
    poses = _poses("straight_reverse")
    reference = path_reference(poses, None, resolve({"allow_reversing": True}))
    assert isinstance(reference, SegmentedReference)
    assert reference.directions == (-1,)
    horizon = reference.horizon(0.0, reference.segments[0].states_along(np.array([0.0]))[0],
                                10, 0.1)
    assert np.all(horizon.inputs[:, 0] <= 0.0) and np.any(horizon.inputs[:, 0] < 0.0)
    # The vehicle heading is the pose yaw, not the travel direction (which is opposite).
    assert math.cos(horizon.states[0, 2] - 0.3) == pytest.approx(1.0)


def test_without_allow_reversing_the_path_still_ends_at_its_first_cusp():
    poses = _poses("three_point_turn")
    values = resolve({})
    reference = path_reference(poses, None, values)
    assert isinstance(reference, PathReference)
    assert "stopped at the cusp" in reference.end_warning
    settings = MpcSettings.from_parameters(values)
    start = reference.states_along(np.array([0.0]))[0]
    tracker = MpcTracker(settings, reference)
    tracker.start_from(np.array([0.0, reference.horizon(0.0, start, 1, 0.1).inputs[0, 1]]))
    plant = plant_from_values(values, settings.geometry, start)
    log = run_closed_loop(tracker, plant, 30.0,
                          until=lambda step: step.message == reference.end_warning)
    assert log.steps[-1].message == reference.end_warning
    assert np.all(log.array("commands")[:, 0] >= 0.0)
    cusp = poses[140, :2]
    assert np.hypot(*(log.states[-1][:2] - cusp)) < 0.2


def _check(run, tolerance: float = 0.1) -> None:
    metrics = run.metrics
    assert metrics["goal_reached"]
    assert metrics["goal_position_error_m"] <= 0.1 + 0.02  # goal_tolerance, as forward
    for row in metrics["segments"]:
        assert row["steps"] > 0
        assert row["wrong_sign_commands"] == 0, row
    for distance in metrics["cusp_stop_errors_m"]:
        assert distance is not None and distance <= tolerance


@pytest.mark.parametrize("orientations", [True, False])
def test_a_three_point_turn_is_driven_forward_reverse_forward_to_the_goal(orientations):
    run = run_manoeuvre(_poses("three_point_turn", orientations), {})
    _check(run)
    assert len(run.metrics["cusp_stop_errors_m"]) == 2
    for row in run.metrics["segments"]:
        assert row["rms_m"] < 0.005 and row["max_m"] < 0.01, row


def test_forward_then_reverse_without_orientations_reverses_over_its_own_line():
    run = run_manoeuvre(_poses("forward_then_reverse", orientations=False), {})
    _check(run)
    assert [row["direction"] for row in run.metrics["segments"]] == [1, -1]


@pytest.mark.parametrize("bias", [0.15, -0.15])
def test_a_biased_wheel_speed_does_not_switch_a_cusp_while_the_car_still_rolls(bias):
    # The wheel speed read raw said "stopped" while a car it read 0.15 m/s slow still rolled
    # at 0.11-0.14 m/s, 45-65 mm short of the cusp (the family's tight gap missed two cusps
    # so, by 106 and 111 mm). With the learnt bias out: under 0.04 m/s, 8-21 mm.
    values = {**KS_VEHICLE_2, "plant_speed_bias": bias, "plant_gps_noise_std": 0.02}
    run = run_manoeuvre(_poses("three_point_turn", wheelbase=float(values["wheelbase"])),
                        values, duration=60.0)
    segments = np.array([step.reference.progress.segment for step in run.log.steps])
    switches = [int(np.flatnonzero(segments > cusp)[0]) for cusp in range(2)]
    rolling = np.abs(run.log.array("applied")[switches, 0])  # the plant's speed loop's
    assert np.all(rolling < CUSP_STOP_SPEED), rolling
    assert max(run.metrics["cusp_stop_errors_m"]) < 0.03, run.metrics["cusp_stop_errors_m"]


def test_a_three_point_turn_on_commonroad_ks_with_lags_stops_at_each_cusp():
    run = run_manoeuvre(_poses("three_point_turn", wheelbase=KS_VEHICLE_2["wheelbase"]),
                        KS_VEHICLE_2)
    _check(run)
    reverse = run.metrics["segments"][1]
    assert reverse["rms_m"] < 0.05 and reverse["max_m"] < 0.1, reverse


def test_a_straight_reverse_on_commonroad_ks_with_gps_noise_reaches_the_goal():
    values = {**KS_VEHICLE_2, "plant_gps_noise_std": 0.02}
    run = run_manoeuvre(_poses("straight_reverse", wheelbase=KS_VEHICLE_2["wheelbase"]),
                        values)
    _check(run)
    assert run.metrics["segments"][0]["rms_m"] < 0.05


def test_settle_judges_the_goal_where_the_car_came_to_rest_and_keeps_every_other_metric():
    """The goal counts goal_tolerance before the end while a lagging car still rolls."""
    values = {"plant_speed_time_constant": 0.3, "speed_time_constant": 0.3}
    poses = _poses("straight_reverse")
    ended = run_manoeuvre(poses, values)
    held = run_manoeuvre(poses, values, settle=3.0)
    assert len(held.log.steps) == len(ended.log.steps) + 30
    measured = set(ended.metrics) - {"solve_time_ms"}  # wall times differ run to run
    assert set(held.metrics) == set(ended.metrics) | {"settled_goal_position_error_m",
                                                      "settled_goal_heading_error_rad"}
    assert {k: held.metrics[k] for k in measured} == {k: ended.metrics[k] for k in measured}
    states = held.log.array("states")
    assert np.abs(states[-1, :2] - states[-5, :2]).max() < 1e-4  # at rest
    rest = float(np.hypot(*(states[-1, :2] - poses[-1, :2])))
    assert held.metrics["settled_goal_position_error_m"] == pytest.approx(rest)
    # It rolled on toward the end after the goal step.
    assert rest < ended.metrics["goal_position_error_m"] - 0.01
    assert "settled_goal_position_error_m" not in ended.metrics


def test_reverse_speeds_stay_within_reverse_speed_limit():
    run = run_manoeuvre(_poses("straight_reverse"), {"reverse_speed_limit": 0.6})
    _check(run)
    speeds = run.log.array("commands")[:, 0]
    assert speeds.min() >= -0.6 - 1e-9 and speeds.min() < -0.5


def test_delay_compensation_predicts_backwards_when_reversing():
    # A sign error in the prediction through the commands in flight would make it worse.
    poses = _poses("three_point_turn")
    delayed = {"plant_actuation_delay": 0.2}
    told = run_manoeuvre(poses, {**delayed, "delay_compensation": 0.2}).metrics["segments"]
    blind = run_manoeuvre(poses, delayed).metrics["segments"]
    assert told[1]["rms_m"] < 0.5 * blind[1]["rms_m"], (told[1], blind[1])
    assert told[1]["rms_m"] < 0.01


def test_the_mpc_speed_bounds_follow_the_segment_direction():
    reference = path_reference(_poses("straight_reverse"), None, resolve({"allow_reversing":
                                                                          True}))
    settings = MpcSettings.from_parameters({})
    state = reference.segments[0].states_along(np.array([1.0]))[0]
    horizon = reference.horizon(5.0, state, settings.horizon_steps, settings.step_time)
    mpc = LtvMpc(settings)
    mpc.set_direction(-1)
    reverse = mpc.solve(state, horizon.states, horizon.inputs, np.array([-0.9, 0.0]))
    assert -settings.reverse_speed_limit <= reverse.command[0] < 0.0
    mpc.set_direction(1)
    forward = mpc.solve(state, horizon.states, horizon.inputs, np.array([-0.9, 0.0]))
    assert forward.command[0] >= 0.0


@pytest.mark.parametrize(
    ("moves", "extra", "words"),
    [
        ((Move(5.0, 0.1), Move(0.15, 0.1, -1), Move(5.0, 0.1)), {}, "shorter than 0.3 m"),
        ((Move(5.0, 0.0), Move(5.0, 0.0, -1)), {"reverse_speed_limit": 0.0},
         "reverse_speed_limit is 0"),
    ],
)
def test_an_undrivable_cusp_path_is_refused_in_one_line(moves, extra, words):
    poses = manoeuvre_poses(moves, GEOMETRY, heading=0.3)
    loop = ControlLoop(resolve({"allow_reversing": True, **extra}))
    outcome = loop.receive_path(poses, None, "map")
    assert not outcome.accepted
    assert words in outcome.message and "\n" not in outcome.message
    assert "Traceback" not in outcome.message


def test_a_shuttle_of_1000_cusps_is_taken_and_said_in_a_short_line():
    moves = [Move(1.0, 0.0, 1 if k % 2 == 0 else -1) for k in range(1001)]
    poses = manoeuvre_poses(moves, GEOMETRY)
    outcome = ControlLoop(resolve({"allow_reversing": True})).receive_path(poses, None, "map")
    assert outcome.accepted, outcome.message
    assert "1001 direction segments (FRFRFRFRFR...RFRFRFRFRF), 1000 cusps" in outcome.message
    assert len(outcome.message) < 300 and "\n" not in outcome.message


def test_nan_orientations_on_a_path_with_cusps_fall_back_to_its_geometry():
    # Some poses' headings unknown (NaN), or all of them: the cusps come from the geometry.
    poses = manoeuvre_poses((Move(5.0, 0.1), Move(5.0, 0.1, -1), Move(5.0, 0.1)), GEOMETRY)
    for unknown in (slice(5, 20), slice(None)):
        broken = poses.copy()
        broken[unknown, 2] = np.nan
        outcome = ControlLoop(resolve({"allow_reversing": True})).receive_path(broken, None,
                                                                              "map")
        assert outcome.accepted and "3 direction segments (FRF), 2 cusps" in outcome.message


def test_cusps_every_5_cm_are_jitter_and_refused_in_one_line():
    x = np.cumsum(np.tile([0.05, -0.05, 0.05], 100))
    poses = np.column_stack([x, np.zeros_like(x), np.full_like(x, 0.3)])
    outcome = ControlLoop(resolve({"allow_reversing": True})).receive_path(poses, None, "map")
    assert not outcome.accepted and "jitter" in outcome.message
    assert "\n" not in outcome.message


def _loop_run(poses: np.ndarray, values: dict, steps: int) -> tuple[list[Fix], list[np.ndarray],
                                                                     list[int]]:
    """Drive a ControlLoop with odometry of the kinematic plant; fixes, commands, segments."""
    loop = ControlLoop(values)
    assert loop.receive_path(poses, None, "map").accepted
    reference = loop.tracker.reference
    start = reference.segments[0].states_along(np.array([0.0]))[0]
    settings = loop.settings
    plant = plant_from_values(values, settings.geometry, start)
    fixes, commands, segments = [], [], []
    for k in range(steps):
        stamp_ns = k * 100_000_000
        twist = antenna_twist(np.array([plant.speed, plant.steering]), settings.geometry)
        fix = Fix(stamp_ns, "map", "gps_link", plant.measure(), twist)
        decision = loop.receive_odometry(fix, k * 0.1)
        fixes.append(fix)
        commands.append(decision.command)
        segments.append(loop.tracker.progress.segment)
        plant.command(decision.command)
        plant.advance(0.1)
    return fixes, commands, segments


def test_the_control_loop_switches_at_cusps_the_same_way_when_its_odometry_is_replayed():
    values = resolve({"allow_reversing": True})
    poses = _poses("three_point_turn")
    fixes, commands, segments = _loop_run(poses, values, 260)
    assert max(segments) == 2  # both cusps passed through the control loop
    replay = ControlLoop(values)
    replay.receive_path(poses, None, "map")
    for k, fix in enumerate(fixes):
        decision = replay.receive_odometry(fix, k * 0.1)
        assert np.array_equal(decision.command, commands[k])
        assert replay.tracker.progress.segment == segments[k]


def test_pure_pursuit_reverses_through_a_three_point_turn_as_nav2_rpp_does():
    gains = {"lookahead_time": 0.25, "min_lookahead": 3.0, "max_lookahead": 20.0}
    run = run_manoeuvre(_poses("three_point_turn"), {}, controller="pure_pursuit", gains=gains)
    assert run.metrics["goal_reached"]
    for row in run.metrics["segments"]:
        assert row["steps"] > 0 and row["wrong_sign_commands"] == 0, row
        assert row["max_m"] < 0.3, row
    assert run.metrics["cusp_stop_error_max_m"] <= 0.1
    assert run.log.array("commands")[:, 0].min() < -0.5  # it did reverse


def test_pure_pursuit_turns_its_wheels_at_a_cusp_only_to_the_steering_limit():
    # At rest before a segment it turned to the law's angle unclipped: past the limit on
    # the turn's arcs at the minimum radius, two raw violations with its default gains.
    run = run_manoeuvre(scenario_poses("three_point_turn", {}), {}, controller="pure_pursuit")
    steering = run.log.array("commands")[:, 1]
    assert np.abs(steering).max() <= defaults()["steering_limit"] + 1e-12
    assert run.metrics["constraint_violations"] == 0


def test_stanley_stops_at_a_reverse_segment_with_one_line():
    run = run_manoeuvre(_poses("three_point_turn"), {}, controller="stanley")
    assert not run.metrics["goal_reached"]
    assert run.log.steps[-1].message == ("Stanley drives forward only: stopped at the reverse "
                                         "segment")
    assert np.all(run.log.array("commands")[:, 0] >= 0.0)


def test_the_dynamic_model_reverses_with_tyre_forces_that_oppose_the_sliding():
    # A tyre's force opposes its sliding (F = -C u / |v|), so the single track's v^2 is
    # v |v|: driving the same circle backwards the rear axle still slides outwards and the
    # car oversteers (L - K v^2). The adapted reference needs the less steering for it, and
    # its heading shift turns sign. It took "moving" as speed > 0, so before it adapted
    # nothing in reverse (the kind of sign error Autoware's PR #6578 fixed).
    wheelbase, understeer, slip, speed, steering = 2.5, 0.02, 0.01, 3.0, 0.2
    model = ActuatedModel(GEOMETRY, understeer_gradient=understeer,
                          rear_slip_coefficient=slip, linear_steering=False)
    backwards = float(model.yaw_rate(np.array([-speed]), np.array([steering]))[0])
    assert backwards == pytest.approx(-speed * math.tan(steering)
                                      / (wheelbase - understeer * speed**2))
    states = np.tile([0.0, 0.0, 0.3], (5, 1))
    forward_inputs = np.tile([speed, steering], (4, 1))
    forward_states, forward = adapt_reference(model, states, forward_inputs)
    reverse_states, reverse = adapt_reference(model, states, forward_inputs * [-1.0, 1.0])
    ratio = math.tan(steering) / wheelbase
    assert forward[0, 1] == pytest.approx(math.atan(ratio * (wheelbase
                                                             + understeer * speed**2)))
    assert reverse[0, 1] == pytest.approx(math.atan(ratio * (wheelbase
                                                             - understeer * speed**2)))
    forward_shift, reverse_shift = forward_states[0, 2] - 0.3, reverse_states[0, 2] - 0.3
    assert forward_shift > 1e-3
    assert reverse_shift == pytest.approx(-forward_shift, rel=0.05)


def _reverse_s_at_2_m_s(speed_loop: float, servo: float):
    """The reverse S on CommonRoad's KS of vehicle 2, config/vehicle_2.yaml as shipped (the
    dynamic model, the disturbance learnt), lags told, forward and reverse at 2 m/s."""
    values = {**KS_VEHICLE_2, "plant_speed_time_constant": speed_loop,
              "speed_time_constant": speed_loop, "plant_steering_time_constant": servo,
              "steering_time_constant": servo, "reverse_speed_limit": 2.0, "path_speed": 2.0}
    poses = _poses("reverse_s", wheelbase=float(values["wheelbase"]))
    return run_manoeuvre(poses, values, duration=40.0, settle=5.0)


@pytest.mark.parametrize(("speed_loop", "servo", "heading"), [(0.3, 0.1, 0.02),
                                                              (0.07, 0.05, 0.05)])
def test_a_reverse_s_at_2_m_s_comes_to_rest_facing_the_goal(speed_loop, servo, heading):
    # The S ends on its arc. The disturbance learnt at 2 m/s (what the slip model has that
    # KS has not) was held over the horizon's stop: the adapted reference turned its heading
    # by atan(d_y / v) as v -> 0 and the car came to rest 41 and 85 mrad off the goal's
    # heading, 17 and 60 mm from its position. At each step's own speed it fades with the
    # speed: 0.3 and 7 mrad.
    run = _reverse_s_at_2_m_s(speed_loop, servo)
    _check(run)
    assert abs(run.metrics["settled_goal_heading_error_rad"]) <= heading
    assert run.metrics["settled_goal_position_error_m"] <= 0.1


def test_reverse_segments_predict_the_disturbance_per_step_and_forward_ones_hold_it(
        monkeypatch):
    # Forward driving is as it was: the plan state's disturbance (2,) over the horizon.
    given = []
    solve = LtvMpc.solve

    def spy(mpc, *args, **kwargs):
        given.append((mpc._direction, None if args[5] is None else np.array(args[5])))
        return solve(mpc, *args, **kwargs)

    monkeypatch.setattr(LtvMpc, "solve", spy)
    _reverse_s_at_2_m_s(0.3, 0.1)
    forward = [d for direction, d in given if direction > 0]
    reverse = [d for direction, d in given if direction < 0]
    assert forward and reverse
    assert all(d.shape == (2,) for d in forward)
    assert all(d.shape == (resolve(KS_VEHICLE_2)["horizon_steps"], 2) for d in reverse)
    assert any(np.abs(d).max() > 0.0 for d in forward + reverse)


@pytest.mark.parametrize("turn_speed", [0.0, 2.0])
@pytest.mark.parametrize("scaling", ["lateral_acceleration", "speed", "constant"])
def test_the_disturbance_along_a_horizon_is_the_estimators_at_each_step(scaling, turn_speed):
    model = ActuatedModel(GEOMETRY, 0.1, 0.01, 0.0046, speed_time_constant=0.3)
    estimator = StateEstimator(GEOMETRY, 0.1, model=model, disturbance_time_constant=4.0,
                               disturbance_scaling=scaling, turn_speed=turn_speed)
    estimator.disturbance_gains = np.array([0.02, -0.5])  # beyond the yaw-rate limit at 2 m/s
    speeds, steerings = np.linspace(-2.0, 0.0, 20), np.linspace(-0.5, 0.5, 20)
    along = estimator.disturbance_along(speeds, steerings)
    each = [estimator.disturbance_at(v, a) for v, a in zip(speeds, steerings, strict=True)]
    np.testing.assert_allclose(along, each, rtol=1e-12, atol=1e-15)


def test_a_disturbance_per_step_equal_to_the_held_one_predicts_the_same():
    model = ActuatedModel(GEOMETRY, 0.1, 0.01, 0.0046, speed_time_constant=0.3)
    held = np.array([0.02, -0.01])
    steps = 6
    states = np.column_stack((np.linspace(0.0, -3.0, steps + 1), np.zeros(steps + 1),
                              np.full(steps + 1, 0.3), np.full(steps + 1, 0.2),
                              np.full(steps + 1, -2.0)))
    inputs = np.tile([-2.0, 0.2], (steps, 1))
    per_step = np.tile(held, (steps, 1))
    one, every = (actuated_linearization(model, states[:-1], inputs, 0.1, d)
                  for d in (held, per_step))
    for a, b in zip(one, every, strict=True):
        np.testing.assert_allclose(a, b, rtol=0.0, atol=1e-15)
    for a, b in zip(adapt_reference(model, states[:, :3], inputs, held),
                    adapt_reference(model, states[:, :3], inputs, per_step), strict=True):
        np.testing.assert_allclose(a, b, rtol=0.0, atol=1e-15)


def test_a_path_with_cusps_survives_the_path_workers_pickling():
    # The controller node builds paths in a spawned process and sends the reference back.
    import pickle

    reference = path_reference(_poses("three_point_turn"), None,
                               resolve({"allow_reversing": True}))
    copy = pickle.loads(pickle.dumps(reference))
    state = reference.segments[1].states_along(np.array([1.0]))[0]
    progress = reference.next_segment(reference.horizon(0.0, state, 2, 0.1).progress)
    assert copy.horizon(3.0, state, 20, 0.1, progress) == reference.horizon(
        3.0, state, 20, 0.1, progress)
    assert copy.horizon(3.0, state, 20, 0.1, progress).direction == -1



def test_a_speed_limit_bounds_the_reverse_speed_too():
    """The stack's limit bounds |v|: in reverse the speed rows' lower ends, not their upper."""
    settings = MpcSettings.from_parameters({})
    mpc = LtvMpc(settings)
    mpc.set_direction(-1)
    n = settings.horizon_steps
    speeds = np.full(n, -0.9)
    states = np.column_stack([np.cumsum(np.r_[0.0, speeds]) * settings.step_time,
                              np.zeros(n + 1), np.zeros(n + 1)])
    inputs = np.column_stack([speeds, np.zeros(n)])
    bounds = np.linspace(0.8, 0.4, n)
    free = mpc.solve(states[0], states, inputs, np.array([-0.9, 0.0]))
    mpc.reset()
    bounded = mpc.solve(states[0], states, inputs, np.array([-0.9, 0.0]), speed_bounds=bounds)
    assert free.predicted_inputs[:, 0].max() < -0.85
    assert np.all(bounded.predicted_inputs[:, 0] >= -bounds - 1e-9)
    assert np.all(bounded.raw_inputs[:, 0] >= -bounds - 1e-4)  # the QP's own bound
    assert np.all(bounded.predicted_inputs[:, 0] <= 0.0)


def test_a_replan_with_one_more_leg_keeps_a_reversing_robot_reversing():
    # The planner first sends forward-then-reverse (two segments), then re-sends the whole
    # three-point turn (three) while the robot reverses: its segment comes from where the
    # robot is and the way it moves. Before, a different count restarted at segment 0, and
    # the robot drove the first (forward) leg again.
    values = resolve({"allow_reversing": True})
    turn = MANOEUVRES["three_point_turn"]
    two_legs = manoeuvre_poses(turn[:2], GEOMETRY, heading=0.3)
    three_legs = manoeuvre_poses(turn, GEOMETRY, heading=0.3)
    loop = ControlLoop(values)
    assert loop.receive_path(two_legs, None, "map").accepted
    settings = loop.settings
    start = loop.tracker.reference.segments[0].states_along(np.array([0.0]))[0]
    plant = plant_from_values(values, settings.geometry, start)
    speeds, segments = [], []
    replanned_at = None
    for k in range(400):
        twist = antenna_twist(np.array([plant.speed, plant.steering]), settings.geometry)
        fix = Fix(k * 100_000_000, "map", "gps_link", plant.measure(), twist)
        if replanned_at is None and loop.tracker.progress.segment == 1 and plant.speed < -0.5:
            outcome = loop.receive_path(three_legs, None, "map")
            assert outcome.accepted and "continuing at -" in outcome.message, outcome.message
            replanned_at = k
        decision = loop.receive_odometry(fix, k * 0.1)
        plant.command(decision.command)
        plant.advance(0.1)
        if replanned_at is not None:
            speeds.append(float(decision.command[0]))
            segments.append(loop.tracker.progress.segment)
        if decision.values.get("status") == "goal_reached":
            break
    assert replanned_at is not None
    assert segments[0] == 1 and speeds[0] < -0.3, (segments[:5], speeds[:5])
    assert sorted(set(segments)) == [1, 2]  # on to the new forward leg, never back to 0
    assert decision.values.get("status") == "goal_reached"
    assert np.hypot(*(plant.measure()[:2] - three_legs[-1, :2])) < 0.15


def test_a_replan_at_rest_on_a_cusp_goes_on_the_way_the_robot_was_about_to_drive():
    reference = path_reference(_poses("three_point_turn"), None,
                               resolve({"allow_reversing": True}))
    cusp = reference.segments[0].states_along(np.array([reference.lengths[0]]))[0]
    assert reference.segment_to_continue(cusp, 1) == 0
    assert reference.segment_to_continue(cusp, -1) == 1
    tracker = MpcTracker(MpcSettings.from_parameters({}), reference)
    tracker.progress = reference.next_segment(tracker.progress)  # switched: now reversing
    tracker.continue_on(reference, 10.0, 0.0, keep_plan=False, state=cusp)
    assert tracker.progress.segment == 1


def test_a_replan_on_a_shuttle_keeps_the_pass_the_robot_is_on():
    # Forward, back and forward again over one line: the third segment lies on the first, so
    # where the robot is cannot tell them apart; the segment tracked before the replan does.
    poses = manoeuvre_poses((Move(5.0, 0.0), Move(5.0, 0.0, -1), Move(5.0, 0.0)), GEOMETRY,
                            heading=0.3)
    reference = path_reference(poses, None, resolve({"allow_reversing": True}))
    assert reference.directions == (1, -1, 1)
    state = reference.segments[2].states_along(np.array([2.0]))[0]
    assert reference.segment_to_continue(state, 1, current=2) == 2
    assert reference.segment_to_continue(state, 1, current=0) == 0
    tracker = MpcTracker(MpcSettings.from_parameters({}), reference)
    tracker.progress = reference.next_segment(reference.next_segment(tracker.progress))
    tracker.continue_on(reference, 20.0, 0.8, keep_plan=False, state=state)
    assert tracker.progress.segment == 2  # before: the earlier pass (0) on a tie


def test_a_timed_trajectory_with_a_cusp_ends_there_and_says_why_with_allow_reversing():
    poses = _poses("three_point_turn")
    stamps = np.arange(len(poses)) * 0.05
    timed = path_reference(poses, stamps, resolve({"allow_reversing": True}))
    assert not isinstance(timed, SegmentedReference)
    note = next(note for note in timed.notes if "needs reversing" in note)
    assert "a timed trajectory is driven forward only" in note
    forward_only = path_reference(poses, stamps, resolve({"allow_reversing": False}))
    assert [n for n in forward_only.notes if "needs reversing" in n][0].endswith(
        "; it ends there")


@pytest.mark.parametrize(("bias", "noise"), [(0.15, 0.0), (0.0, 0.05)])
def test_a_biased_or_noisy_wheel_speed_neither_holds_the_car_before_a_cusp_nor_spoils_it(
        bias, noise):
    # "At rest" read the raw wheel speed: a bias above 0.05 m/s never stopped (the car
    # waited at its first cusp until the run ended), and noise cancelled the wheels' turn at
    # rest (cross-track RMS 198 mm). Now stop commands that have settled mean rest, and the
    # turn at rest ends only when the command moves too: 2 cusps, 19-22 mm.
    values = {**KS_VEHICLE_2, "plant_speed_bias": bias, "plant_speed_noise_std": noise,
              "plant_gps_noise_std": 0.02}
    poses = _poses("three_point_turn", wheelbase=float(values["wheelbase"]))
    run = run_manoeuvre(poses, values, duration=60.0)
    assert run.metrics["goal_reached"]
    assert run.metrics["cusps_stopped"] == 1.0
    assert run.metrics["cross_track_rms_m"] < 0.05


@pytest.mark.parametrize("bias", [0.15, -0.15])
def test_a_replan_at_rest_on_a_cusp_with_a_biased_wheel_speed_keeps_the_next_leg(bias):
    # At rest on the first cusp, switched to the reverse leg, the planner re-sends its path.
    # Read raw, a wheel speed 0.15 m/s high said "moving forward" and the robot was put back
    # on the forward leg it had just finished; now the learnt bias is out and at rest is the
    # cusp's own verdict.
    values = resolve({"allow_reversing": True})
    poses = manoeuvre_poses(MANOEUVRES["three_point_turn"], GEOMETRY, heading=0.3)
    loop = ControlLoop(values)
    assert loop.receive_path(poses, None, "map").accepted
    geometry = loop.settings.geometry
    plant = plant_from_values(values, geometry,
                              loop.tracker.reference.segments[0].states_along(np.array([0.0]))[0])
    replanned = None
    for k in range(300):
        twist = antenna_twist(np.array([plant.speed + bias, plant.steering]), geometry)
        fix = Fix(k * 100_000_000, "map", "gps_link", plant.measure(), twist)
        if (replanned is None and loop.tracker.progress.segment == 1
                and abs(plant.speed) < 1e-3):
            outcome = loop.receive_path(poses[:-1], None, "map")  # a replan, one pose less
            assert outcome.accepted and "continuing at" in outcome.message, outcome.message
            replanned = loop.tracker.progress.segment
        decision = loop.receive_odometry(fix, k * 0.1)
        plant.command(decision.command)
        plant.advance(0.1)
        if replanned is not None:
            break
    assert replanned == 1
