# SPDX-License-Identifier: Apache-2.0
"""The GPS filter follows the noise it measures (``measurement_filter_noise``)."""

from __future__ import annotations

import numpy as np
import pytest

from mpc_tracker.commands.compare import vehicle_values
from mpc_tracker.control.actuated_model import ActuatedModel
from mpc_tracker.control.estimator import StateEstimator
from mpc_tracker.control.model import VehicleGeometry
from mpc_tracker.params import resolve
from mpc_tracker.sim.experiment import run_track
from mpc_tracker.sim.plants import plant_options_from
from mpc_tracker.sim.simulation import Plant, PlantOptions

GEOMETRY = VehicleGeometry(2.5, 1.25, 0.0)


def _measured_noise(gps_noise: float, filter_noise: float = 0.03, fixes: int = 120,
                    actuated: bool = True, heading_noise: float = 0.0,
                    heading_filter_noise: float = 0.0) -> StateEstimator:
    """An estimator after ``fixes`` fixes (12 s) from a car its model has wrong, at 10 Hz.

    The car's speed loop (0.4 s, 90 % of the command) and servo (0.1 s) are unknown to the
    model (``actuated``: the single track with a servo and speed state, of 0 s; else the
    kinematic model); open-loop commands: 4 s straight at 6 m/s, then a steady turn of
    0.15 rad.
    """
    options = PlantOptions(gps_noise_std=gps_noise, speed_time_constant=0.4, speed_scale=0.9,
                           steering_time_constant=0.1, seed=3, heading_noise_std=heading_noise)
    plant = Plant(GEOMETRY, np.zeros(3), options, initial_speed=5.4)
    estimator = StateEstimator(GEOMETRY, 0.1, 0.0, 0.6,
                               ActuatedModel(GEOMETRY) if actuated else None,
                               disturbance_time_constant=4.0, filter_noise=filter_noise,
                               heading_noise=heading_filter_noise)
    estimator.reset(np.array([6.0, 0.0]))
    for k in range(fixes):
        time = 0.1 * k
        command = np.array([6.0, 0.0 if time < 4.0 else 0.15])
        estimator.plan_state(time, plant.measure())
        estimator.record(time, command)
        plant.command(command)
        plant.advance(0.1)
    return estimator


@pytest.mark.parametrize("actuated", [True, False])
@pytest.mark.parametrize("gps_noise", [0.005, 0.02])
def test_the_gps_noise_is_measured_from_the_fixes(gps_noise, actuated):
    estimator = _measured_noise(gps_noise, actuated=actuated)
    assert np.sqrt(estimator.noise_variance) == pytest.approx(gps_noise, rel=0.3)
    assert estimator.filter_scale == pytest.approx(gps_noise / 0.03, rel=0.3)


def test_a_model_that_has_the_car_wrong_does_not_show_as_noise():
    """Without GPS noise the lags and scale the model does not know leave about 1 mm.

    Measured 0.93 mm: in the turn, a speed 10 % off its model turns each 0.1 s arc 10 %
    short, about 1 mm across the heading per fix, until the speed scale is learnt.
    """
    estimator = _measured_noise(0.0)
    assert np.sqrt(estimator.noise_variance) < 0.0015
    assert estimator.filter_scale < 0.05


def test_a_start_does_not_wait_for_the_noise_to_be_measured():
    """After 1 s of clean fixes the filter is short (the mean of the fixes measured so far)."""
    assert _measured_noise(0.0, fixes=10).filter_scale < 0.1


def test_more_noise_than_the_reference_keeps_the_configured_filter():
    assert _measured_noise(0.05).filter_scale == 1.0


def test_without_a_reference_noise_the_filter_keeps_its_times():
    estimator = _measured_noise(0.0, filter_noise=0.0)
    assert estimator.filter_scale == 1.0
    assert estimator.filter_time_at(6.0) == pytest.approx(0.6)


def test_a_reset_forgets_the_noise_measured():
    estimator = _measured_noise(0.0)
    estimator.reset()
    assert estimator.filter_scale == 1.0


def _lane_change_rms(gps_noise: float, **controller: float) -> float:
    """RMS cross-track error (m): CommonRoad ST vehicle 2 and its file, lane change at 8 m/s.

    The car has a 0.3 s speed loop, a 0.1 s servo and a 0.1 s delay (the file guesses 0.25,
    0.1 and 0.15 s) and a biased, noisy twist.
    """
    values = resolve(dict(vehicle_values(resolve({}), "2"), plant_model="st",
                          lateral_acceleration_limit=4.0, plant_speed_time_constant=0.3,
                          plant_steering_time_constant=0.1, plant_speed_bias=0.1,
                          plant_yaw_rate_bias=0.01, plant_speed_noise_std=0.02,
                          plant_yaw_rate_noise_std=0.005, **controller))
    options = plant_options_from(values, gps_noise_std=gps_noise, actuation_delay=0.1)
    run = run_track("lane_change", values, "mpc", 8.0, options)
    assert not any(run.log.plan_violations)
    return float(np.sqrt(np.mean(run.cross_track_errors ** 2)))


def test_on_a_clean_fix_the_car_file_filters_less_and_tracks_closer():
    """Measured: 3.9 mm against 6.9 with the 0.6 s filter at any noise, of the heading too."""
    assert resolve(vehicle_values(resolve({}), "2"))["measurement_filter_noise"] == 0.03
    follows = _lane_change_rms(0.0)
    assert follows <= 0.75 * _lane_change_rms(0.0, measurement_filter_noise=0.0,
                                              measurement_filter_heading_noise=0.0)


def test_at_the_reference_noise_the_car_file_filters_as_before():
    """Measured at 3 cm: 6.7 mm against 8.7 (the exact heading no longer filtered)."""
    follows = _lane_change_rms(0.03)
    assert follows <= 1.05 * _lane_change_rms(0.03, measurement_filter_noise=0.0,
                                              measurement_filter_heading_noise=0.0)


@pytest.mark.parametrize(("gps_noise", "heading_noise"), [(0.02, 0.0), (0.0, 0.0025),
                                                          (0.01, 0.004)])
def test_the_heading_noise_is_measured_apart_from_the_positions(gps_noise, heading_noise):
    """An exact heading beside a noisy fix is hardly filtered, a noisy one beside a clean fix is.

    On the exact heading the model's yaw error over one fix (its servo is 0 s, the car's
    0.1 s) measures as 0.11 of the 5 mrad reference.
    """
    estimator = _measured_noise(gps_noise, heading_noise=heading_noise,
                                heading_filter_noise=0.005)
    assert estimator.filter_scale == pytest.approx(gps_noise / 0.03, rel=0.3, abs=0.05)
    assert estimator.heading_filter_scale == pytest.approx(heading_noise / 0.005, rel=0.3,
                                                           abs=0.15)


@pytest.mark.parametrize(("heading_noise", "distance"), [(0.0, 2.7), (0.0025, 1.5),
                                                       (0.005, 0.0)])
def test_the_distance_across_the_heading_shrinks_as_the_heading_noise_grows(heading_noise,
                                                                           distance):
    """3 m configured: all of it on an exact heading (less the model's 0.11), none at 5 mrad."""
    estimator = _measured_noise(0.03, heading_noise=heading_noise, heading_filter_noise=0.005)
    estimator.filter_distance, estimator.filter_time_limit = 3.0, 10.0
    expected = max(0.6, distance / 0.5) * estimator.filter_scale
    assert estimator.filter_time_at(0.5) == pytest.approx(expected, rel=0.2)


def test_without_a_heading_reference_the_heading_follows_the_positions_noise():
    estimator = _measured_noise(0.015, heading_noise=0.0)
    assert estimator.heading_filter_scale == estimator.filter_scale == pytest.approx(0.5, rel=0.3)


def test_a_reset_forgets_the_heading_noise_measured():
    estimator = _measured_noise(0.0, heading_filter_noise=0.005)
    estimator.reset()
    assert estimator.heading_filter_scale == 1.0


def _slow_lane_change_rms(heading_noise: float, **controller: float) -> float:
    """RMS cross-track error (m): ST vehicle 2 and its file, lane change at 1 m/s, 2 cm GPS noise.

    The car has the file's speed loop, servo and delay (0.25, 0.1 and 0.15 s).
    """
    values = resolve(dict(vehicle_values(resolve({}), "2"), plant_model="st",
                          lateral_acceleration_limit=4.0, plant_speed_time_constant=0.25,
                          plant_steering_time_constant=0.1,
                          plant_heading_noise_std=heading_noise, **controller))
    options = plant_options_from(values, gps_noise_std=0.02, actuation_delay=0.15)
    run = run_track("lane_change", values, "mpc", 1.0, options)
    assert not any(run.log.plan_violations)
    return float(np.sqrt(np.mean(run.cross_track_errors ** 2)))


PREVIOUS_FILTER = {"measurement_filter_heading_noise": 0.0, "measurement_filter_distance": 0.0}


def test_at_walking_pace_the_car_file_filters_the_noisy_fix_longer_and_the_heading_less():
    """Measured: 2.7 mm RMS against 4.6 with 0.6 s across at any speed (the files before).

    At 1 cm of heading noise: 6.8 mm against 6.9 (the distance shrinks to none there).
    """
    values = resolve(vehicle_values(resolve({}), "2"))
    assert values["measurement_filter_heading_noise"] == 0.005
    assert values["measurement_filter_distance"] == 3.0
    assert _slow_lane_change_rms(0.0) <= 0.85 * _slow_lane_change_rms(0.0, **PREVIOUS_FILTER)


def test_an_exact_heading_beside_a_noisy_fix_is_not_filtered_as_the_fix_is():
    """Measured at 3 cm of GPS noise, 8 m/s: 6.7 mm RMS against 8.2 with the fix's scale."""
    assert _lane_change_rms(0.03) <= 0.9 * _lane_change_rms(
        0.03, measurement_filter_heading_noise=0.0)


def test_a_noisy_heading_is_filtered_as_before():
    """Measured at 5 mrad of heading noise: 5.59 mm RMS against 5.57 (no distance there)."""
    assert _slow_lane_change_rms(0.005) <= 1.05 * _slow_lane_change_rms(0.005,
                                                                       **PREVIOUS_FILTER)
