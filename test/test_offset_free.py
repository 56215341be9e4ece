# SPDX-License-Identifier: Apache-2.0
"""Offset-free tracking: a steady turn on the slip model leaves no steady-state error."""

from __future__ import annotations

import numpy as np

from mpc_tracker.commands.compare import vehicle_values
from mpc_tracker.params import resolve
from mpc_tracker.sim.experiment import run_track
from mpc_tracker.sim.plants import plant_options_from

LAP_S = 2.0 * np.pi * 10.0 / np.sqrt(4.0 * 10.0)  # circle of 10 m at 4 m/s^2 lateral


def _circle_on_st(**controller):
    values = resolve(dict(vehicle_values(resolve({}), "2"), plant_model="st",
                          lateral_acceleration_limit=4.0, **controller))
    options = plant_options_from(values, gps_noise_std=0.02, actuation_delay=0.1)
    run = run_track("circle", values, "mpc", 8.0, options, duration=2.0 * LAP_S + 3.0)
    errors = run.cross_track_errors
    second_lap = run.log.array("times") > LAP_S + 3.0
    return float(np.mean(errors[second_lap])), run


def test_a_steady_turn_at_8_m_s_on_the_st_plant_leaves_at_most_1_cm_after_the_first_lap():
    steady, run = _circle_on_st()
    assert steady <= 0.01
    assert not any(run.log.plan_violations)


def test_the_learnt_disturbance_takes_out_what_the_kinematic_model_misses_in_the_turn():
    without, _ = _circle_on_st(prediction_model="kinematic", disturbance_time_constant=0.0)
    learnt, _ = _circle_on_st(prediction_model="kinematic", disturbance_time_constant=2.0)
    assert without > 0.05  # the kinematic model alone: the car slides out of the turn
    assert learnt <= 0.01
