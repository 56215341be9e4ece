# SPDX-License-Identifier: Apache-2.0
"""The lateral disturbance learns in slow turns too (``disturbance_turn_speed``).

CommonRoad's multi-body car drifts inward in a turn beyond the model, at a lateral velocity
that grows with the yaw rate (measured open loop on the 10 m circle: 1.7-2.9 mm/s at 1 m/s,
as if it turned about a point 2-4 cm behind its rear axle). The regressor ``v w`` of the
lateral disturbance is too small at walking pace to learn it from; ``sign(v) (|v| + v0) w``
is not (docs/plant_family.md).
"""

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

GEOMETRY = VehicleGeometry(2.5, 1.25, 0.0)


def _circle_rms(plant_model: str, **controller: float) -> float:
    """RMS cross-track error (m): vehicle 2 and its file on the circle at 1 m/s, no GPS noise.

    The car has the file's speed loop, servo and delay (0.25, 0.1 and 0.15 s).
    """
    values = resolve(dict(vehicle_values(resolve({}), "2"), plant_model=plant_model,
                          lateral_acceleration_limit=4.0, plant_speed_time_constant=0.25,
                          plant_steering_time_constant=0.1, **controller))
    options = plant_options_from(values, gps_noise_std=0.0, actuation_delay=0.15)
    run = run_track("circle", values, "mpc", 1.0, options)
    assert not any(run.log.plan_violations)
    return float(np.sqrt(np.mean(run.cross_track_errors ** 2)))


def test_the_car_files_learn_the_multi_body_cars_drift_in_a_slow_turn():
    """Measured: 1.50 mm RMS against 2.53 with the regressor ``v w`` alone (v0 = 0)."""
    assert resolve(vehicle_values(resolve({}), "2"))["disturbance_turn_speed"] == 2.0
    assert _circle_rms("mb") <= 0.7 * _circle_rms("mb", disturbance_turn_speed=0.0)


def test_a_car_without_the_drift_pays_a_fraction_of_a_millimetre():
    """Measured on ST: 0.99 mm RMS against 0.75 (Stanley: 3.2-4.1 mm on these cars)."""
    assert _circle_rms("st") <= 1.5e-3


def _estimator(turn_speed: float) -> StateEstimator:
    estimator = StateEstimator(GEOMETRY, 0.1, model=ActuatedModel(GEOMETRY),
                               disturbance_time_constant=4.0, turn_speed=turn_speed)
    estimator.disturbance_gains = np.array([0.01, 0.02])
    return estimator


@pytest.mark.parametrize("speed", [1.0, -1.0, 4.0])
def test_the_turn_speed_adds_to_the_lateral_regressor_only(speed):
    """At 1 m/s, v0 = 2 m/s triples the lateral disturbance; the yaw-rate one keeps ``v w``."""
    plain, turning = _estimator(0.0), _estimator(2.0)
    lateral, yaw = turning.disturbance_at(speed, 0.1)
    assert lateral == pytest.approx(plain.disturbance_at(speed, 0.1)[0]
                                    * (abs(speed) + 2.0) / abs(speed))
    assert yaw == pytest.approx(plain.disturbance_at(speed, 0.1)[1])
    assert np.all(turning.disturbance_at(0.0, 0.1) == 0.0)
    assert np.all(turning.disturbance_at(speed, 0.0) == 0.0)


@pytest.mark.parametrize("turn_speed", [0.0, 2.0])
def test_dead_reckoning_moves_the_antenna_across_at_the_lateral_disturbance_the_plan_predicts(
        turn_speed):
    """Between fixes on the measured twist and in the plan, one ``d_y`` of the same motion."""
    estimator = _estimator(turn_speed)
    speed, yaw_rate, elapsed = 1.0, 0.1, 0.1
    steering = float(estimator.model.steering_for(np.array(speed), np.array(yaw_rate)))
    pose = np.zeros(3)
    moved = estimator._dead_reckon(pose, elapsed, speed, yaw_rate)
    estimator.disturbance_gains = np.array([0.0, 0.02])
    unmoved = estimator._dead_reckon(pose, elapsed, speed, yaw_rate)
    heading = 0.5 * yaw_rate * elapsed  # the mean heading over the arc
    across = -np.sin(heading) * (moved - unmoved)[0] + np.cos(heading) * (moved - unmoved)[1]
    lateral = _estimator(turn_speed).disturbance_at(speed, steering)[0]
    assert lateral > 0.0
    assert across == pytest.approx(lateral * elapsed, rel=1e-3)
