# SPDX-License-Identifier: Apache-2.0
"""Pure pursuit and Stanley: small textbook baselines on the same plant and reference."""

import math
from pathlib import Path

import numpy as np
import pytest

from mpc_tracker.control.mpc import MpcSettings
from mpc_tracker.control.reference import path_reference
from mpc_tracker.params import resolve
from mpc_tracker.sim.baselines import BASELINES, PurePursuit, Stanley, load_tuned, tuned_gains
from mpc_tracker.sim.experiment import run_track
from mpc_tracker.sim.scenarios import track

CONFIG = Path(__file__).resolve().parent.parent / "config"


@pytest.mark.parametrize("controller", ["pure_pursuit", "stanley"])
def test_baselines_follow_a_lane_change_to_the_goal_within_limits(controller):
    metrics = run_track("lane_change", resolve(), controller, 3.0).metrics
    assert metrics["goal_reached"]
    assert metrics["cross_track_max_m"] < 0.1
    assert metrics["constraint_violations"] == 0


@pytest.mark.parametrize("controller", ["pure_pursuit", "stanley"])
@pytest.mark.parametrize("offset", [(1.25, 0.0), (1.25, 0.3)])
def test_baselines_have_no_steady_state_offset_on_a_circle(controller, offset):
    """Each tracks its own axle on that axle's path: the antenna stays on the antenna path.

    Pure pursuit of the rear axle on the antenna path itself circled sqrt(R^2 + a^2) - R =
    7.8 cm outside it.
    """
    values = resolve({"gps_offset_forward": offset[0], "gps_offset_left": offset[1]})
    run = run_track("circle", values, controller, 2.0)
    errors = run.cross_track_errors[len(run.log.times) // 2 :]
    assert np.max(errors) < 0.002
    assert run.metrics["goal_reached"]


def test_axle_paths_are_the_antenna_path_shifted_by_the_offset():
    values = resolve({"gps_offset_left": 0.5})
    settings = MpcSettings.from_parameters(values)
    reference = path_reference(track("circle").poses, None, values)
    controller = PurePursuit(settings, reference)
    s = np.linspace(0.0, 30.0, 7)
    rear, _ = controller.axle_path(0.0, 30.0)
    a, b, radius = 1.25, 0.5, 10.0
    # Steady left turn: the rear axle circles the same centre at sqrt(R^2 - a^2) + b.
    rear_radius = math.sqrt(radius**2 - a**2) + b
    assert np.hypot(rear[:, 0], rear[:, 1] - radius) == pytest.approx(rear_radius, abs=2e-3)
    front, _ = controller.axle_path(0.0, 30.0, forward=settings.geometry.wheelbase)
    front_radius = math.hypot(settings.geometry.wheelbase, rear_radius)
    assert np.hypot(front[:, 0], front[:, 1] - radius) == pytest.approx(front_radius, abs=2e-3)
    states = reference.states_along(s)
    assert rear[0] == pytest.approx(states[0, :2] - [a * math.cos(states[0, 2])
                                                      - b * math.sin(states[0, 2]),
                                                      a * math.sin(states[0, 2])
                                                      + b * math.cos(states[0, 2])])


def test_pure_pursuit_lookahead_is_nav2s_clamped_speed_times_time():
    values = resolve()
    reference = path_reference(track("s_curve").poses, None, values)
    controller = PurePursuit(MpcSettings.from_parameters(values), reference,
                             lookahead_time=1.5, min_lookahead=2.0, max_lookahead=6.0)
    assert controller.lookahead(0.5) == 2.0
    assert controller.lookahead(3.0) == pytest.approx(4.5)
    assert controller.lookahead(10.0) == 6.0


def test_tuned_gains_are_read_for_every_vehicle(tmp_path):
    tuned = load_tuned(CONFIG / "baselines.yaml")
    for controller in ("pure_pursuit", "stanley"):
        for key in ("default", "vehicle_1", "vehicle_2", "vehicle_3"):
            gains = tuned_gains(tuned, controller, key)
            assert gains, (controller, key)
            BASELINES[controller](MpcSettings.from_parameters(resolve()),
                                  path_reference(track("s_curve").poses, None, resolve()),
                                  **gains)
    bad = tmp_path / "bad.yaml"
    bad.write_text("stanley:\n  default: {lookahead_time: 1.0}\n")
    with pytest.raises(ValueError, match="no gains"):
        load_tuned(bad)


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
