# SPDX-License-Identifier: Apache-2.0
"""The state estimator: commands act after the delay, GPS is filtered with the model."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mpc_tracker.control.estimator import StateEstimator
from mpc_tracker.control.model import VehicleGeometry, dynamics

GEOMETRY = VehicleGeometry(2.5, 1.25, 0.3)
START = np.array([2.0, -1.0, 0.4])


def integrated(state: np.ndarray, pieces: list[tuple[float, float, np.ndarray]]) -> np.ndarray:
    """The model integrated by scipy through (start, end, input) pieces, to 1e-12."""
    current = np.asarray(state, dtype=float)
    for start, end, control in pieces:
        solution = solve_ivp(lambda _t, x, u=control: dynamics(x, u, GEOMETRY), (start, end),
                             current, method="DOP853", rtol=1e-12, atol=1e-12)
        current = solution.y[:, -1]
    return current


def test_each_command_acts_from_its_send_time_plus_the_delay_until_the_next_one():
    estimator = StateEstimator(GEOMETRY, step_time=0.01, delay=0.25)
    acting_now, first, second = np.array([1.0, 0.0]), np.array([1.5, 0.3]), np.array([0.8, -0.2])
    estimator.reset(acting_now)
    estimator.record(0.0, first)
    estimator.record(0.1, second)
    expected = integrated(START, [(0.0, 0.25, acting_now), (0.25, 0.35, first),
                                  (0.35, 0.6, second)])
    np.testing.assert_allclose(estimator.propagate(START, 0.0, 0.6), expected, atol=1e-8)


def test_propagation_takes_steps_no_longer_than_the_step_time():
    """A long span in one RK4 step would be visibly wrong on a tight turn."""
    control = np.array([2.0, 0.5])
    estimator = StateEstimator(GEOMETRY, step_time=0.05, delay=0.0)
    estimator.reset(control)
    expected = integrated(START, [(0.0, 3.0, control)])
    np.testing.assert_allclose(estimator.propagate(START, 0.0, 3.0), expected, atol=1e-5)


def test_before_any_command_the_vehicle_stands_still():
    estimator = StateEstimator(GEOMETRY, step_time=0.1, delay=0.3)
    np.testing.assert_array_equal(estimator.propagate(START, 0.0, 1.0), START)
    estimator.record(0.5, np.array([1.0, 0.2]))  # acts from 0.8 s
    expected = integrated(START, [(0.8, 1.0, np.array([1.0, 0.2]))])
    np.testing.assert_allclose(estimator.propagate(START, 0.0, 1.0), expected, atol=1e-8)


def test_the_plan_starts_where_the_vehicle_will_be_when_the_next_command_acts():
    estimator = StateEstimator(GEOMETRY, step_time=0.02, delay=0.2)
    sent = np.array([1.2, 0.25])
    estimator.reset(np.array([1.0, 0.0]))
    estimator.record(-0.1, sent)
    time, state = estimator.plan_state(1.0, START)
    assert time == pytest.approx(1.2)
    np.testing.assert_allclose(state, integrated(START, [(1.0, 1.2, sent)]), atol=1e-8)


def test_without_delay_or_filter_the_plan_starts_at_the_measurement():
    estimator = StateEstimator(GEOMETRY, step_time=0.1, delay=-1.0, filter_time=-1.0)
    assert estimator.delay == 0.0 and estimator.filter_time == 0.0
    estimator.record(0.0, np.array([1.0, 0.2]))
    time, state = estimator.plan_state(0.5, START)
    assert time == 0.5
    np.testing.assert_array_equal(state, START)


def test_commands_kept_over_many_steps_still_give_the_delayed_trajectory():
    """Old commands are dropped as they stop acting, never the one acting now."""
    delay, period = 0.25, 0.1
    estimator = StateEstimator(GEOMETRY, step_time=0.01, delay=delay)
    commands = [np.array([1.0 + 0.1 * k, 0.3 * math.sin(k)]) for k in range(12)]
    for k, command in enumerate(commands):
        estimator.plan_state(k * period, START)
        estimator.record(k * period, command)
    now = 11 * period
    # At 1.1 s the command sent at 0.8 s acts (since 1.05 s); 0.9 s's acts from 1.15 s, ...
    pieces = [(now, 1.15, commands[8]), (1.15, 1.25, commands[9]), (1.25, 1.35, commands[10])]
    np.testing.assert_allclose(estimator.propagate(START, now, 1.35), integrated(START, pieces),
                               atol=1e-8)


def test_the_filter_blends_the_measurement_into_the_model_prediction():
    control = np.array([1.0, 0.1])
    estimator = StateEstimator(GEOMETRY, step_time=0.01, filter_time=0.5)
    estimator.reset(control)
    np.testing.assert_array_equal(estimator.estimate(0.0, START), START)  # nothing to blend
    predicted = integrated(START, [(0.0, 0.2, control)])
    offset = np.array([0.3, -0.2, 0.1])
    measured = predicted + offset
    measured[2] += 2.0 * math.pi  # the same heading, one turn on
    gain = 1.0 - math.exp(-0.2 / 0.5)
    np.testing.assert_allclose(estimator.estimate(0.2, measured), predicted + gain * offset,
                               atol=1e-8)


@pytest.mark.parametrize(
    "jump", [[1.1, 0.0, 0.0], [0.0, -1.1, 0.0], [0.0, 0.0, 0.6], [0.0, 0.0, -0.6]]
)
def test_a_jump_beyond_the_reset_distance_or_heading_replaces_the_estimate(jump):
    estimator = StateEstimator(GEOMETRY, step_time=0.1, filter_time=0.5)
    estimator.estimate(0.0, START)
    measured = START + np.array(jump)
    np.testing.assert_array_equal(estimator.estimate(0.1, measured), measured)


def test_a_small_offset_within_the_reset_limits_is_filtered_not_taken():
    estimator = StateEstimator(GEOMETRY, step_time=0.1, filter_time=0.5)
    estimator.estimate(0.0, START)
    measured = START + np.array([0.6, 0.7, 0.45])  # 0.92 m, 0.45 rad
    gain = 1.0 - math.exp(-0.1 / 0.5)
    np.testing.assert_allclose(estimator.estimate(0.1, measured),
                               START + gain * (measured - START), atol=1e-12)


def test_reset_forgets_the_estimate_and_the_commands():
    estimator = StateEstimator(GEOMETRY, step_time=0.1, delay=0.1, filter_time=0.5)
    estimator.record(0.0, np.array([1.0, 0.2]))
    estimator.estimate(0.0, START)
    estimator.reset()
    moved = START + np.array([0.3, 0.0, 0.0])
    np.testing.assert_array_equal(estimator.estimate(0.2, moved), moved)
    np.testing.assert_array_equal(estimator.propagate(START, 0.2, 1.0), START)


def test_a_measurement_after_a_long_gap_replaces_the_estimate():
    estimator = StateEstimator(GEOMETRY, step_time=0.1, filter_time=0.5)
    estimator.estimate(0.0, START)
    gap = StateEstimator.RESET_GAP_S
    measured = START + np.array([0.2, 0.0, 0.0])  # close enough to be filtered after 0.1 s
    np.testing.assert_array_equal(estimator.estimate(gap + 0.1, measured), measured)
    later = measured + np.array([0.2, 0.0, 0.0])
    assert not np.array_equal(estimator.estimate(gap + 0.2, later), later)


# -- the measured twist, the actuators, the disturbance -------------------------------------

def _drive(estimator: StateEstimator, plant, seconds: float, steering, twist: bool,
           speed: float = 3.0) -> np.ndarray:
    """Errors (K, 3) of the estimate against the true antenna pose, 10 Hz, given steering(t)."""
    errors = []
    for k in range(int(round(seconds / 0.1))):
        time = 0.1 * k
        command = np.array([speed, steering(time)])
        measured_twist = plant.measure_twist() if twist else None
        estimate = estimator.estimate(time, plant.measure(), measured_twist)
        error = estimate[:3] - plant.state
        error[2] = float(np.angle(np.exp(1j * error[2])))
        errors.append(error)
        estimator.record(time, command)
        plant.command(command)
        plant.advance(0.1)
    return np.array(errors)


def _sinusoid(time: float) -> float:
    return 0.3 * math.sin(0.5 * time)


def test_the_measured_twist_reduces_the_heading_and_position_error_the_model_gets_wrong():
    """A slower servo and a faster speed loop than the model: the twist carries the motion."""
    from mpc_tracker.sim.simulation import Plant, PlantOptions

    options = PlantOptions(gps_noise_std=0.02, heading_noise_std=0.02, seed=3,
                           steering_time_constant=0.4, speed_scale=1.05,
                           speed_noise_std=0.05, yaw_rate_noise_std=0.01)
    rms = {}
    for twist in (False, True):
        plant = Plant(GEOMETRY, np.zeros(3), options, initial_speed=3.0)
        estimator = StateEstimator(GEOMETRY, 0.02, filter_time=1.0)
        estimator.reset(np.array([3.0, 0.0]))
        errors = _drive(estimator, plant, 40.0, _sinusoid, twist)[50:]
        rms[twist] = (float(np.sqrt(np.mean(errors[:, 2] ** 2))),
                      float(np.sqrt(np.mean(np.sum(errors[:, :2] ** 2, axis=1)))))
    assert rms[True][0] < 0.5 * rms[False][0]  # heading
    assert rms[True][1] < 0.5 * rms[False][1]  # position


@pytest.mark.parametrize("with_model", [False, True])
def test_biased_twist_sensors_are_learnt_and_leave_no_steady_error(with_model):
    from mpc_tracker.control.actuated_model import ActuatedModel
    from mpc_tracker.sim.simulation import Plant, PlantOptions

    options = PlantOptions(gps_noise_std=0.005, heading_noise_std=0.005, seed=4,
                           speed_bias=0.2, yaw_rate_bias=0.04)
    plant = Plant(GEOMETRY, np.zeros(3), options, initial_speed=3.0)
    model = ActuatedModel(GEOMETRY) if with_model else None
    estimator = StateEstimator(GEOMETRY, 0.02, filter_time=1.0, model=model)
    estimator.reset(np.array([3.0, 0.0]))
    errors = _drive(estimator, plant, 60.0, _sinusoid, twist=True)[-200:]
    np.testing.assert_allclose(estimator.twist_bias, [0.2, 0.04], rtol=0.15)
    assert abs(float(np.mean(errors[:, 2]))) < 0.004  # rad: 0.04 rad/s x 1 s unlearnt
    assert float(np.max(np.hypot(errors[:, 0], errors[:, 1]))) < 0.05


def test_a_twist_with_nan_or_of_the_wrong_shape_is_ignored():
    estimator = StateEstimator(GEOMETRY, step_time=0.01, filter_time=0.5)
    control = np.array([1.0, 0.1])
    estimator.reset(control)
    estimator.estimate(0.0, START, np.array([1.0, math.nan]))
    expected = estimator.estimate(0.2, START + 0.01, np.array([1.0]))
    plain = StateEstimator(GEOMETRY, step_time=0.01, filter_time=0.5)
    plain.reset(control)
    plain.estimate(0.0, START)
    np.testing.assert_array_equal(expected, plain.estimate(0.2, START + 0.01))


def test_a_ramp_of_yaw_under_servo_lag_leaves_the_estimate_and_the_disturbance_unbiased():
    """The servo modelled: the wheels lag the ramp, the prediction with them, nothing learnt."""
    from mpc_tracker.control.actuated_model import ActuatedModel
    from mpc_tracker.sim.simulation import Plant, PlantOptions

    options = PlantOptions(steering_time_constant=0.3, steering_rate_limit=0.5)
    worst = {}
    for tau in (0.0, 0.3):
        model = ActuatedModel(GEOMETRY, steering_time_constant=tau, steering_rate_limit=0.5)
        plant = Plant(GEOMETRY, np.zeros(3), options, initial_speed=3.0)
        estimator = StateEstimator(GEOMETRY, 0.02, filter_time=1.0, model=model,
                                   disturbance_time_constant=2.0)
        estimator.reset(np.array([3.0, 0.0]))
        errors = _drive(estimator, plant, 6.0, lambda t: 0.05 * t, twist=False)
        worst[tau] = (float(np.max(np.abs(errors))),
                      float(np.max(np.abs(estimator.disturbance_gains))))
    assert worst[0.3][0] < 1e-4 and worst[0.3][1] < 1e-4
    assert worst[0.0][0] > 1e-3  # the servo ignored: the ramp's lag biases the pose


def test_the_disturbance_grows_with_the_lateral_acceleration_none_on_a_straight_or_at_a_stop():
    """Learnt in a turn the model gets wrong, it is not predicted where the car runs straight."""
    from mpc_tracker.control.actuated_model import ActuatedModel
    from mpc_tracker.sim.simulation import Plant, PlantOptions

    plant_geometry = VehicleGeometry(2.3, 1.25, 0.3)  # turns tighter than the model thinks
    handed = {}
    for scaling in ("constant", "lateral_acceleration"):
        plant = Plant(plant_geometry, np.zeros(3), PlantOptions(), initial_speed=3.0)
        estimator = StateEstimator(GEOMETRY, 0.02, filter_time=0.5,
                                   model=ActuatedModel(GEOMETRY), disturbance_time_constant=1.0,
                                   disturbance_scaling=scaling)
        estimator.reset(np.array([3.0, 0.2]))
        _drive(estimator, plant, 20.0, lambda t: 0.2, twist=False)
        turn = estimator.plan_state(20.0, plant.measure())[1]
        in_turn = estimator.disturbance.copy()
        straight = estimator.disturbance_at(3.0, 0.0)
        stopped = estimator.disturbance_at(0.0, float(turn[3]))
        handed[scaling] = (in_turn, straight, stopped)
    in_turn, straight, stopped = handed["lateral_acceleration"]
    assert abs(in_turn[1]) > 0.01  # rad/s: the tighter turn is learnt
    assert np.all(straight == 0.0) and np.all(stopped == 0.0)
    assert abs(handed["constant"][1][1]) > 0.01  # a constant one is a phantom on the straight


def test_an_unknown_disturbance_scaling_is_refused():
    with pytest.raises(ValueError, match="disturbance_scaling 'wind'"):
        StateEstimator(GEOMETRY, 0.1, disturbance_scaling="wind")


@pytest.mark.parametrize("use", [False, True])
def test_offline_runs_hand_the_plants_measured_twist_to_the_estimator_when_asked(use, monkeypatch):
    """use_measured_twist: the odometry's twist reaches the estimator; off, it does not."""
    from mpc_tracker.params import resolve
    from mpc_tracker.sim.experiment import run_track

    received = []
    estimate = StateEstimator.estimate

    def spy(self, time, measured, twist=None):
        received.append(None if twist is None else np.array(twist))
        return estimate(self, time, measured, twist)

    monkeypatch.setattr(StateEstimator, "estimate", spy)
    values = resolve({"use_measured_twist": use, "plant_yaw_rate_bias": 0.02,
                      "measurement_filter_time": 0.3})
    run_track("lane_change", values, "mpc", 1.0, duration=2.0)
    assert len(received) == 20
    if not use:
        assert all(twist is None for twist in received)
    else:  # [wheel speed, yaw rate]: the plant's, with the yaw-rate sensor's bias
        assert received[-1][0] == pytest.approx(1.0, abs=0.2)
        assert received[0][1] == pytest.approx(0.02, abs=1e-6)  # at rest on a straight


def test_the_controller_loop_hands_the_odometrys_twist_at_the_rear_axle(monkeypatch):
    """An antenna twist (v - b w, a w, w) reaches the estimator as [v, w]."""
    from mpc_tracker.control.control_loop import ControlLoop, Fix
    from mpc_tracker.control.vehicle_frame import antenna_twist
    from mpc_tracker.params import resolve
    from mpc_tracker.sim.scenarios import track

    received = []
    estimate = StateEstimator.estimate

    def spy(self, time, measured, twist=None):
        received.append(twist)
        return estimate(self, time, measured, twist)

    monkeypatch.setattr(StateEstimator, "estimate", spy)
    loop = ControlLoop(resolve({"use_measured_twist": True, "gps_offset_left": 0.3}))
    poses = np.asarray(track("circle").poses, dtype=float)
    assert loop.receive_path(poses, None, "map").accepted
    twist = antenna_twist(np.array([1.0, 0.2]), loop.settings.geometry)
    heading = math.atan2(poses[1, 1] - poses[0, 1], poses[1, 0] - poses[0, 0])
    state = np.array([poses[0, 0], poses[0, 1], heading])
    assert loop.receive_odometry(Fix(0, "map", "gps_link", state, twist), 0.0).step is not None
    yaw_rate = math.tan(0.2) / loop.settings.geometry.wheelbase
    np.testing.assert_allclose(received[-1], [1.0, yaw_rate], atol=1e-12)


def test_use_measured_twist_is_auto_by_default_and_reads_true_false_as_yaml_and_ros_give_them():
    from mpc_tracker.params import ParameterError, defaults, resolve

    assert defaults()["use_measured_twist"] == "auto"
    assert resolve({"use_measured_twist": True})["use_measured_twist"] == "true"
    assert resolve({"use_measured_twist": False})["use_measured_twist"] == "false"
    with pytest.raises(ParameterError, match="use_measured_twist: 'sometimes' is not one of"):
        resolve({"use_measured_twist": "sometimes"})


def _twists_reaching_the_estimator(mode, twists, monkeypatch):
    from mpc_tracker.control.mpc import MpcSettings
    from mpc_tracker.control.reference import path_reference
    from mpc_tracker.control.tracking_step import MpcTracker
    from mpc_tracker.params import resolve
    from mpc_tracker.sim.scenarios import track

    received = []
    estimate = StateEstimator.estimate

    def spy(self, time, measured, twist=None):
        received.append(None if twist is None else tuple(twist))
        return estimate(self, time, measured, twist)

    monkeypatch.setattr(StateEstimator, "estimate", spy)
    values = resolve({"use_measured_twist": mode, "measurement_filter_time": 0.3})
    reference = path_reference(np.asarray(track("lane_change").poses, dtype=float), None, values)
    tracker = MpcTracker(MpcSettings.from_parameters(values), reference,
                         measurement_filter_time=0.3,
                         use_measured_twist=values["use_measured_twist"])
    tracker.start_from(np.zeros(2))
    for k, twist in enumerate(twists):  # the antenna moves at 1 m/s along the track's start
        tracker.step(0.1 * k, np.array([0.1 * k, 0.0, 0.0]), np.array(twist))
    return received


def test_auto_ignores_the_zero_twist_of_odometry_without_one_and_takes_a_twist_once_one_arrives(
        monkeypatch):
    """A pose-only odometry reads twist 0 while moving: dead reckoning on it would stand still."""
    twists = [(0.0, 0.0)] * 3 + [(1.0, 0.01), (0.0, 0.0), (1.0, 0.0)]
    received = _twists_reaching_the_estimator("auto", twists, monkeypatch)
    assert received == [None, None, None, (1.0, 0.01), (0.0, 0.0), (1.0, 0.0)]
    assert _twists_reaching_the_estimator("true", twists, monkeypatch)[-6:] == twists
    assert _twists_reaching_the_estimator("false", twists, monkeypatch)[-6:] == [None] * 6
