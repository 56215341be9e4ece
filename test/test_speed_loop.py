# SPDX-License-Identifier: Apache-2.0
"""The speed loop: a lagging speed in the model, and longitudinal errors kept longitudinal."""

from __future__ import annotations

import math

import numpy as np
import pytest
from mpc_helpers import straight_line

from mpc_tracker.commands.compare import vehicle_values
from mpc_tracker.control.actuated_model import ActuatedModel
from mpc_tracker.control.estimator import StateEstimator
from mpc_tracker.control.model import VehicleGeometry
from mpc_tracker.control.mpc import LtvMpc, MpcSettings
from mpc_tracker.params import resolve
from mpc_tracker.sim.experiment import run_track
from mpc_tracker.sim.plants import plant_options_from
from mpc_tracker.sim.simulation import Plant, PlantOptions

GEOMETRY = VehicleGeometry(2.5, 1.25, 0.0)


def _learnt_disturbance(speed_scale_time: float, monkeypatch) -> dict[str, np.ndarray]:
    """The disturbance an estimator learns when only the speed loop is not what it knows.

    The plant's speed lags the command by 0.4 s and reaches 90 % of it; the model knows the
    servo and nothing of the speed loop. Open-loop commands: 8 s straight at 6 m/s, then a
    steady turn of 0.1 rad for 12 s.
    """
    monkeypatch.setattr(StateEstimator, "SPEED_SCALE_TIME", speed_scale_time)
    options = PlantOptions(speed_time_constant=0.4, speed_scale=0.9, steering_time_constant=0.1)
    plant = Plant(GEOMETRY, np.zeros(3), options, initial_speed=5.4)
    model = ActuatedModel(GEOMETRY, steering_time_constant=0.1)
    estimator = StateEstimator(GEOMETRY, 0.1, 0.0, 0.6, model, disturbance_time_constant=4.0)
    estimator.reset(np.array([6.0, 0.0]))
    learnt = {}
    for k in range(200):
        time = 0.1 * k
        command = np.array([6.0, 0.0 if time < 8.0 else 0.1])
        estimator.plan_state(time, plant.measure())
        if k in (79, 199):  # the end of the straight, the turn settled
            learnt["straight" if k == 79 else "turn"] = estimator.disturbance.copy()
        estimator.record(time, command)
        plant.command(command)
        plant.advance(0.1)
    learnt["speed_scale"] = np.array([estimator.speed_scale])
    return learnt


def test_a_speed_loop_the_model_has_wrong_is_not_learnt_as_a_lateral_disturbance(monkeypatch):
    kept = _learnt_disturbance(StateEstimator.SPEED_SCALE_TIME, monkeypatch)
    assert kept["speed_scale"][0] == pytest.approx(0.9, abs=0.01)
    for where in ("straight", "turn"):  # [d_y (m/s), d_w (rad/s)]
        assert np.all(np.abs(kept[where]) <= [0.01, 0.002]), (where, kept[where])
    # Without the speed scale the turn's heading miss (10 % of 0.24 rad/s) is learnt as yaw.
    confused = _learnt_disturbance(math.inf, monkeypatch)
    assert abs(confused["turn"][1]) > 0.01


def test_the_qp_with_a_speed_state_keeps_its_sparsity_and_commands_ahead_of_a_lagging_speed():
    values = resolve(dict(wheelbase=2.58, steering_time_constant=0.08, speed_time_constant=0.4,
                          speed_limit=10.0, acceleration_limit=5.0))
    settings = MpcSettings.from_parameters(values)
    assert settings.actuated.state_size == 5
    mpc = LtvMpc(settings)
    pattern = mpc.current_qp().constraint_matrix.indices.copy()
    n = settings.horizon_steps
    reference, inputs = straight_line(settings, 5.0)
    on_speed = mpc.solve(np.array([0.0, 0.0, 0.0, 0.0, 5.0]), reference, inputs,
                         np.array([5.0, 0.0]))
    lagging = mpc.solve(np.array([0.0, 0.0, 0.0, 0.0, 3.0]), reference, inputs,
                        np.array([5.0, 0.0]))
    assert on_speed.status.value == lagging.status.value == "solved"
    assert on_speed.command[0] == pytest.approx(5.0, abs=0.05)
    assert lagging.command[0] > 5.2  # the wheels at 3 m/s: ask for more to catch up
    assert lagging.predicted_states.shape == (n + 1, 3)
    assert np.array_equal(mpc.current_qp().constraint_matrix.indices, pattern)


def _circle_rms(**controller) -> float:
    """RMS cross-track error (m) of the MPC on ST vehicle 3 with a 0.33 s speed loop, GPS only."""
    values = resolve(dict(vehicle_values(resolve({}), "3"), plant_model="st",
                          lateral_acceleration_limit=4.0, plant_speed_time_constant=0.33,
                          plant_steering_time_constant=0.05, use_measured_twist="false",
                          **controller))
    options = plant_options_from(values, gps_noise_std=0.02)
    run = run_track("circle", values, "mpc", 8.0, options)
    assert not any(run.log.plan_violations)
    return float(np.sqrt(np.mean(run.cross_track_errors ** 2)))


def test_on_gps_alone_the_known_speed_loop_keeps_a_lagging_car_on_the_circle():
    told = _circle_rms(speed_time_constant=0.33, steering_time_constant=0.05)
    assert told <= 0.01  # pure pursuit: 0.032 m on this row


def _track_rms(track: str, **controller) -> float:
    """RMS cross-track error (m) of the MPC on ST vehicle 3 with a 0.33 s speed loop at 8 m/s."""
    values = resolve(dict(vehicle_values(resolve({}), "3"), plant_model="st",
                          lateral_acceleration_limit=4.0, plant_speed_time_constant=0.33,
                          plant_steering_time_constant=0.05, speed_time_constant=0.33,
                          steering_time_constant=0.05, **controller))
    run = run_track(track, values, "mpc", 8.0, plant_options_from(values, gps_noise_std=0.02))
    assert not any(run.log.plan_violations)
    return float(np.sqrt(np.mean(run.cross_track_errors ** 2)))


def test_a_biased_noisy_twist_is_on_the_whole_no_worse_than_gps_alone():
    """The issue's sensor: bias 0.2 m/s and 0.02 rad/s, noise 0.05 m/s and 0.01 rad/s.

    Measured: circle 0.0090 m against 0.0058 on GPS alone (the one row it loses), lane
    change 0.0089 against 0.0126, S-curve 0.0095 against 0.0113.
    """
    bad_twist = dict(use_measured_twist="auto", plant_speed_bias=0.2, plant_yaw_rate_bias=0.02,
                     plant_speed_noise_std=0.05, plant_yaw_rate_noise_std=0.01)
    tracks = ("circle", "lane_change", "s_curve")
    with_twist = np.array([_track_rms(track, **bad_twist) for track in tracks])
    gps_alone = np.array([_track_rms(track, use_measured_twist="false") for track in tracks])
    assert with_twist.mean() <= gps_alone.mean()
    assert np.all(with_twist <= 1.6 * gps_alone), (with_twist, gps_alone)
    assert np.all(with_twist <= 0.012)


def _speed_state_after_a_ramp(monkeypatch, speed_filter_time: float) -> dict[str, float]:
    """A car far quicker than its model's speed loop, ramped up on a turn with a biased wheel.

    The plant's speed follows the command within 0.01 s, its wheel speed reads 0.1 m/s low;
    the model is told 0.25 s (a car file's guess). Open-loop commands at 50 Hz: 1 m/s^2 from
    rest to 6 m/s on 0.25 rad of steering (a circle of about 10 m), then 3 s at 6 m/s.
    """
    monkeypatch.setattr(StateEstimator, "SPEED_FILTER_TIME", speed_filter_time)
    options = PlantOptions(speed_time_constant=0.01, steering_time_constant=0.05,
                           speed_bias=-0.1)
    plant = Plant(GEOMETRY, np.zeros(3), options)
    model = ActuatedModel(GEOMETRY, steering_time_constant=0.05, speed_time_constant=0.25)
    estimator = StateEstimator(GEOMETRY, 0.02, 0.0, 0.6, model, disturbance_time_constant=4.0)
    estimator.reset(np.array([0.0, 0.25]))
    worst, bias = 0.0, 0.0
    for k in range(450):
        time = 0.02 * k
        command = np.array([min(time, 6.0), 0.25])
        estimator.plan_state(time, plant.measure(), plant.measure_twist())
        if time >= 6.0:  # after the ramp: the state is the car's speed
            assert estimator._estimate is not None
            worst = max(worst, abs(float(estimator._estimate[4]) - plant.speed))
            bias = float(estimator.twist_bias[0])
        estimator.record(time, command)
        plant.command(command)
        plant.advance(0.02)
    return {"speed_error": worst, "bias": bias}


def test_the_speed_state_follows_a_car_quicker_than_its_model_through_a_ramp(monkeypatch):
    """The wheel speed measures the speed state: blended over the pose's 0.6 s filter, the state
    fell behind the car through the ramp, the wheel-speed bias learnt the gap and the state then
    ran ahead of the car after it (on the family's vehicle 3 sample 7: 39 mm RMS on the circle,
    against 15.6 mm)."""
    kept = _speed_state_after_a_ramp(monkeypatch, StateEstimator.SPEED_FILTER_TIME)
    assert kept["speed_error"] <= 0.1, kept  # measured 0.074 m/s
    assert kept["bias"] == pytest.approx(-0.1, abs=0.03), kept  # measured -0.111 m/s
    slow = _speed_state_after_a_ramp(monkeypatch, 0.6)  # the pose's filter time, as before
    assert slow["bias"] < -0.3, slow  # measured -0.371 m/s: the ramp's lag taken for a bias
