# SPDX-License-Identifier: Apache-2.0
"""Pure pursuit and Stanley: small textbook baselines on the same plant and reference."""

import math

import numpy as np
import pytest

from mpc_tracker.control.mpc import MpcSettings
from mpc_tracker.control.reference import path_reference
from mpc_tracker.params import resolve
from mpc_tracker.sim.baselines import PurePursuit, Stanley
from mpc_tracker.sim.experiment import run_track
from mpc_tracker.sim.scenarios import track


@pytest.mark.parametrize("controller", ["pure_pursuit", "stanley"])
def test_baselines_follow_a_lane_change_to_the_goal_within_limits(controller):
    metrics = run_track("lane_change", resolve(), controller, 3.0).metrics
    assert metrics["goal_reached"]
    assert metrics["cross_track_max_m"] < 0.1
    assert metrics["constraint_violations"] == 0


def test_pure_pursuit_on_a_circle_puts_the_rear_axle_on_the_antenna_path():
    """Its known bias: the antenna, 1.25 m ahead, circles sqrt(R^2 + a^2) - R = 7.8 cm out."""
    run = run_track("circle", resolve(), "pure_pursuit", 2.0)
    errors = run.cross_track_errors[len(run.log.times) // 2 :]
    assert np.median(errors) == pytest.approx(math.hypot(10.0, 1.25) - 10.0, abs=0.01)


@pytest.mark.parametrize("kind", [PurePursuit, Stanley])
def test_baselines_turn_towards_the_path_and_respect_steering_limits(kind):
    values = resolve()
    settings = MpcSettings.from_parameters(values)
    x = np.arange(0.0, 50.0, 0.5)
    reference = path_reference(np.column_stack((x, np.zeros_like(x), np.full_like(x, np.nan))),
                               None, values)
    controller = kind(settings, reference)
    left_of_path = controller.step(1.0, np.array([5.0, 1.0, 0.0])).command
    assert left_of_path[1] < 0.0  # steer right, back to the line
    controller = kind(settings, reference)
    far_right = controller.step(1.0, np.array([5.0, -3.0, -1.0])).command
    assert 0.0 < far_right[1] <= settings.steering_limit + 1e-12


def test_baselines_stop_when_the_reference_warns():
    values = resolve()
    settings = MpcSettings.from_parameters(values)
    reference = path_reference(track("s_curve").poses, None, values)
    step = Stanley(settings, reference).step(0.0, np.array([0.0, 30.0, 0.0]))
    assert step.status == "reference_warning" and step.command[0] == 0.0
    assert "from the path" in step.message
