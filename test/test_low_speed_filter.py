# SPDX-License-Identifier: Apache-2.0
"""Issue 19's low speeds: the GPS filter averages over a distance, dead reckoning is exact."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mpc_tracker.commands.compare import config_file
from mpc_tracker.control.estimator import StateEstimator
from mpc_tracker.control.model import VehicleGeometry
from mpc_tracker.params import defaults, resolve
from mpc_tracker.sim.baselines import DEFAULT_KEY, load_tuned, tuned_gains
from mpc_tracker.sim.experiment import run_track
from mpc_tracker.sim.simulation import Plant, PlantOptions

GEOMETRY = VehicleGeometry(2.5, 1.25, 0.0)
START = np.array([2.0, -1.0, 0.4])


def _estimator(**options: float) -> StateEstimator:
    """An estimator with the schema's default filter (0.3 s, 2 m, at most 2 s) unless told."""
    values = defaults()
    settings = {"filter_time": values["measurement_filter_time"],
                "filter_distance": values["measurement_filter_distance"],
                "filter_time_limit": values["measurement_filter_time_limit"], **options}
    return StateEstimator(GEOMETRY, 0.01, **settings)


def test_the_filter_averages_over_the_distance_at_low_speed_and_its_own_time_at_high_speed():
    estimator = _estimator(filter_time=0.3, filter_distance=2.0, filter_time_limit=3.0)
    assert estimator.filter_time_at(8.0) == pytest.approx(0.3)  # 2 m take 0.25 s: the floor
    assert estimator.filter_time_at(4.0) == pytest.approx(0.5)  # 2 m / 4 m/s
    assert estimator.filter_time_at(-1.0) == pytest.approx(2.0)  # reversing: |v|
    assert estimator.filter_time_at(0.5) == pytest.approx(3.0)  # 4 s: the limit
    assert estimator.filter_time_at(0.0) == pytest.approx(3.0)  # at rest: the limit
    assert _estimator(filter_distance=0.0).filter_time_at(0.5) == pytest.approx(0.3)
    assert _estimator(filter_time=0.0).filter_time_at(0.5) == 0.0  # no filter stays none


@pytest.mark.parametrize("speed", [1.0, 8.0])
def test_across_the_heading_the_blend_uses_the_filter_time_of_the_speed_along_it_its_own(speed):
    """A wheel-speed or gyro bias shows along the heading and in it: those keep 0.3 s."""
    estimator = _estimator(filter_time=0.3, filter_distance=2.0, filter_time_limit=2.0)
    estimator.reset(np.array([speed, 0.0]))
    estimator.estimate(0.0, START)
    predicted = estimator.propagate(START, 0.0, 0.1)
    heading = predicted[2]
    along, across = np.array([math.cos(heading), math.sin(heading)]), np.array(
        [-math.sin(heading), math.cos(heading)])
    offset = np.array([*(0.03 * along - 0.05 * across), 0.01])
    base = 1.0 - math.exp(-0.1 / 0.3)
    slow = 1.0 - math.exp(-0.1 / (2.0 if speed == 1.0 else 0.3))
    expected = predicted + np.array([*(base * 0.03 * along - slow * 0.05 * across), base * 0.01])
    np.testing.assert_allclose(estimator.estimate(0.1, predicted + offset), expected, atol=1e-9)


def test_dead_reckoning_on_a_twist_that_steps_at_the_stamps_stays_on_the_true_pose():
    """Wheels that follow each command at once: a twist at a stamp is the motion before it.

    The mean of two such twists lags the yaw rate by half a step, which a long filter kept
    as a heading error (the lane change at 3 m/s lost to Stanley with a 2 s filter).
    """
    # 1 ms substeps: the plant holds a changed steering at its mid-substep mean for one
    options = PlantOptions(actuation_delay=0.1, substeps=100)
    plant = Plant(GEOMETRY, START, options, initial_speed=1.0)
    estimator = _estimator(filter_time=2.0, filter_distance=0.0, delay=0.1)
    estimator.reset(np.array([1.0, 0.0]))
    worst = 0.0
    for k in range(100):
        time = 0.1 * k
        estimate = estimator.estimate(time, plant.measure(), plant.measure_twist())
        worst = max(worst, float(np.max(np.abs(estimate - plant.state))))
        command = np.array([1.0 + 0.5 * math.sin(0.7 * time), 0.4 * math.sin(time)])
        estimator.record(time, command)
        plant.command(command)
        plant.advance(0.1)
    assert worst < 1e-3  # m, rad: 0.2 mm here, 3.5 cm with the mean of the two twists


def test_on_the_slow_circle_with_gps_noise_the_mpc_tracks_closer_than_pure_pursuit():
    """Issue 19: a lap at 2 m/s, 2 cm GPS noise, 0.1 s delay, the project's kinematic plant.

    Pure pursuit with its tuned gains, as `compare` runs it. Measured: MPC 0.0040 m against
    0.0045 m (0.0059 m with the filter at 0.3 s at every speed).
    """
    options = PlantOptions(gps_noise_std=0.02, actuation_delay=0.1)
    values = resolve()
    gains = tuned_gains(load_tuned(config_file("baselines.yaml")), "pure_pursuit", DEFAULT_KEY)
    rms = {controller: run_track("circle", values, controller, 2.0, options,
                                 baseline_gains=gains if controller != "mpc" else None
                                 ).metrics["cross_track_rms_m"]
           for controller in ("mpc", "pure_pursuit")}
    assert rms["mpc"] < rms["pure_pursuit"]
