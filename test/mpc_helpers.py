# SPDX-License-Identifier: Apache-2.0
"""Reference trajectories for the MPC's own tests (no path, no loop): the QP from known inputs."""

from __future__ import annotations

import numpy as np

from mpc_tracker.control.mpc import MpcSettings


def straight_line(settings: MpcSettings, speed: float = 5.0) -> tuple[np.ndarray, np.ndarray]:
    """A reference along x at ``speed`` (m/s) over the horizon: states (N+1, 3), inputs (N, 2)."""
    n = settings.horizon_steps
    times = np.arange(n + 1) * settings.step_time
    states = np.column_stack((speed * times, np.zeros(n + 1), np.zeros(n + 1)))
    return states, np.tile([speed, 0.0], (n, 1))
