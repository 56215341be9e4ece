# SPDX-License-Identifier: Apache-2.0
"""The path's speed profile planned with the speed loop (issue 19): ramps and stops it can follow.

A first-order speed loop ``dv/dt = (v_c - v) / tau`` follows a speed ``v(t)`` with the command
``v_c = v + tau dv/dt``; on a forward segment that command is never below zero, so the profile
may brake no harder than ``v / tau``, and a start from rest without a step in the command
begins with no acceleration.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mpc_tracker.control.mpc import MpcSettings
from mpc_tracker.control.reference import PathReference, path_reference
from mpc_tracker.control.reversing import SegmentedReference
from mpc_tracker.control.speed_profile import (
    braking_reach,
    ramp_elapsed,
    ramp_speed,
    speed_profile,
)
from mpc_tracker.control.tracking_step import MpcTracker
from mpc_tracker.params import load_parameter_file, resolve
from mpc_tracker.sim.manoeuvres import scenario_poses
from mpc_tracker.sim.plants import plant_from_values
from mpc_tracker.sim.simulation import run_closed_loop

CONFIG = Path(__file__).resolve().parents[1] / "config"


def _command_for_the_lag(s: np.ndarray, speed: np.ndarray, tau: float) -> np.ndarray:
    """``v + tau dv/dt`` along a profile ``speed(s)``, with ``dv/dt = v dv/ds`` per interval."""
    middle = 0.5 * (speed[1:] + speed[:-1])
    acceleration = middle * np.diff(speed) / np.diff(s)
    return middle + tau * acceleration


@pytest.mark.parametrize("tau", [0.3, 0.5, 1.0])
def test_a_stop_planned_with_the_lag_needs_no_negative_command_and_no_more_braking(tau):
    s = np.linspace(0.0, 30.0, 3001)
    speed = speed_profile(s, 5.0, None, 1.0, 1.0, speed_time_constant=tau)
    assert speed[-1] == 0.0 and speed.max() == pytest.approx(5.0)
    command = _command_for_the_lag(s, speed, tau)
    assert command.min() >= -1e-3  # a forward command never below zero
    deceleration = -0.5 * np.diff(speed**2) / np.diff(s)
    assert deceleration.max() <= 1.0 + 1e-9  # within path_deceleration_limit
    # The last metres: the speed falls by 1 / tau per metre, the zero command's coasting.
    near = s >= 30.0 - 0.5 * tau**2
    assert np.allclose(speed[near], (30.0 - s[near]) / tau, atol=1e-9)
    # Without the lag the same stop needs a command of -tau * deceleration at the end.
    plain = speed_profile(s, 5.0, None, 1.0, 1.0)
    assert _command_for_the_lag(s, plain, tau).min() < -0.5 * tau


def test_no_lag_is_the_profile_as_before():
    s = np.linspace(0.0, 20.0, 201)
    caps = np.where((s > 8.0) & (s < 10.0), 1.0, np.inf)
    before = speed_profile(s, 4.0, caps, 1.0, 1.5)
    assert np.array_equal(before, speed_profile(s, 4.0, caps, 1.0, 1.5, speed_time_constant=0.0))
    assert braking_reach(0.5, 0.2, 1.5) == math.sqrt(0.5**2 + 2.0 * 1.5 * 0.2)
    assert ramp_speed(2.0, 1.5) == 3.0 and ramp_elapsed(3.0, 1.5) == 2.0


@pytest.mark.parametrize("tau", [0.3, 0.5])
def test_the_start_from_rest_is_the_lagged_car_under_a_command_ramping_at_the_limit(tau):
    times = np.linspace(0.0, 5.0, 5001)
    speed = np.array([ramp_speed(t, 1.0, tau) for t in times])
    command = speed + tau * np.gradient(speed, times)
    assert np.abs(command[5:-5] - times[5:-5]).max() < 1e-4  # the command: 1 m/s^2 from 0
    assert np.gradient(speed, times).max() <= 1.0 + 1e-6
    for t in (0.05, 0.7, 3.0):
        assert ramp_elapsed(ramp_speed(t, 1.0, tau), 1.0, tau) == pytest.approx(t, abs=1e-9)


def _rest_past_the_end(speed_lag: float) -> float:
    """A KS plant (vehicle 2) with a speed loop of ``speed_lag`` s, told, stops on a 15 m line.

    Returns where the antenna comes to rest along the end tangent (m, + past the end).
    """
    values = resolve({
        **load_parameter_file(CONFIG / "vehicle_2.yaml", "controller"),
        "delay_compensation": 0.0,  # the plant has no delay: told so
        "plant_model": "ks", "prediction_model": "kinematic", "disturbance_time_constant": 0.0,
        "plant_speed_time_constant": speed_lag, "speed_time_constant": speed_lag,
        "plant_steering_time_constant": 0.1, "steering_time_constant": 0.1,
        "path_speed": 3.0, "speed_limit": 3.6})
    x = np.linspace(0.0, 15.0, 31)
    reference = path_reference(np.column_stack((x, np.zeros_like(x), np.zeros_like(x))),
                               None, values)
    assert isinstance(reference, PathReference)
    settings = MpcSettings.from_parameters(values)
    tracker = MpcTracker(settings, reference, measurement_filter_time=0.0)
    tracker.start_from(np.zeros(2))
    plant = plant_from_values(values, settings.geometry, np.zeros(3))
    log = run_closed_loop(tracker, plant, 16.0)
    assert any(step.status == "goal_reached" for step in log.steps)
    assert abs(log.applied[-1][0]) < 1e-3  # at rest
    return float(log.states[-1][0] - 15.0)


def test_a_lagged_car_comes_to_rest_on_the_end_of_the_path():
    # With the braking of the profile without the lag it rested 21.2 mm past the end.
    assert abs(_rest_past_the_end(0.5)) < 0.005


def _straight(values: dict) -> PathReference:
    x = np.linspace(0.0, 40.0, 81)
    reference = path_reference(np.column_stack((x, np.zeros_like(x), np.zeros_like(x))),
                               None, resolve(values))
    assert isinstance(reference, PathReference)
    return reference


def test_a_horizon_from_rest_ramps_as_the_lagged_car_can():
    values = {"path_speed": 2.0, "path_acceleration_limit": 1.0}
    steps, step_time = 20, 0.1
    middles = step_time * (np.arange(steps) + 0.5)
    for tau in (0.0, 0.5):
        reference = _straight({**values, "speed_time_constant": tau})
        speeds = reference.horizon(0.0, np.zeros(3), steps, step_time).inputs[:, 0]
        expected = [ramp_speed(t, 1.0, tau) for t in middles]  # the midpoint rule's speeds
        assert np.allclose(speeds, expected, atol=2e-3), tau
    # The lagged ramp is tau behind the plain one once it runs: 0.5 m/s slower at 1.5 s.
    assert ramp_speed(1.5, 1.0, 0.0) - ramp_speed(1.5, 1.0, 0.5) == pytest.approx(0.5, abs=0.06)


def test_a_new_path_while_moving_goes_on_with_the_lagged_ramp_where_the_car_is():
    values = resolve({"path_speed": 2.0, "speed_time_constant": 0.5})
    reference = _straight(values)
    tracker = MpcTracker(MpcSettings.from_parameters(values), reference)
    tracker.continue_on(reference, 10.0, 0.8, keep_plan=False)
    since = 10.0 - tracker.progress.ramp_start
    assert ramp_speed(since, 1.0, 0.5) == pytest.approx(0.8, abs=1e-9)
    assert since > 0.8 / 1.0  # later on the lagged ramp than on the plain one


def test_a_lagged_car_turns_at_the_cusps_of_a_three_point_turn():
    values = resolve({
        **load_parameter_file(CONFIG / "vehicle_2.yaml", "controller"),
        "delay_compensation": 0.0,  # the plant has no delay: told so
        "plant_model": "ks", "prediction_model": "kinematic", "disturbance_time_constant": 0.0,
        "plant_speed_time_constant": 0.5, "speed_time_constant": 0.5,
        "plant_steering_time_constant": 0.1, "steering_time_constant": 0.1,
        "steering_limit": 0.5236, "path_speed": 2.0, "allow_reversing": True})
    reference = path_reference(scenario_poses("three_point_turn", values), None, values)
    assert isinstance(reference, SegmentedReference)
    settings = MpcSettings.from_parameters(values)
    start = reference.segments[0].states_along(np.array([0.0]))[0]
    steering = float(reference.horizon(0.0, start, 1, settings.step_time).inputs[0, 1])
    tracker = MpcTracker(settings, reference, measurement_filter_time=0.0)
    tracker.start_from(np.array([0.0, steering]))
    plant = plant_from_values(values, settings.geometry, start, initial_steering=steering)
    log = run_closed_loop(tracker, plant, 40.0)
    assert any(step.status == "goal_reached" for step in log.steps)
    # Where the car turned: the antenna at the first step whose speed left the old direction.
    speeds = np.concatenate(([0.0], log.array("applied")[:-1, 0]))
    segment = np.array([-1 if step.reference is None else step.reference.progress.segment
                        for step in log.steps])
    turned = []
    for index, cusp in enumerate(reference.cusp_points()):
        old = reference.directions[index]
        after = np.flatnonzero((segment > index) & (old * speeds <= 0.0))
        turned.append(float(np.hypot(*(log.states[after[0]][:2] - cusp))))
    # With the braking of the profile without the lag it turned 19.1 and 17.5 mm off them.
    assert max(turned) < 0.005, turned
