# SPDX-License-Identifier: Apache-2.0
"""A tracker restarted from a command forgets the plan it had before."""

import math

import numpy as np

from mpc_tracker.control.model import VehicleGeometry
from mpc_tracker.control.mpc import MpcSettings, MpcStatus
from mpc_tracker.control.reference import ReferenceRobot
from mpc_tracker.control.tracking_step import MpcTracker


def test_start_from_drops_the_previous_plan():
    settings = MpcSettings.from_parameters(dict(horizon_steps=10))
    reference = ReferenceRobot(np.array([0.0, 0.0, 0.0]), np.array([1.0, math.pi / 12]),
                               VehicleGeometry())
    tracker = MpcTracker(settings, reference)
    first = tracker.step(0.0, np.array([0.1, -0.1, 0.0]))
    assert first.mpc is not None and first.mpc.status is MpcStatus.SOLVED
    tracker.start_from(np.array([0.0, 0.0]))  # e.g. after the controller stopped the robot
    tracker.mpc._solver.update_settings(max_iter=10, eps_abs=1e-12, eps_rel=1e-12)
    after = tracker.step(0.1, np.array([0.5, -0.4, 0.2]))
    assert after.mpc is not None and after.mpc.status is MpcStatus.FALLBACK_STOP
    assert after.command[0] == 0.0
