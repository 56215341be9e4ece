# SPDX-License-Identifier: Apache-2.0
"""References the MPC tracks: what the reference robot does over the next N steps.

A reference answers one question: given the time and the measured antenna state, what are
the reference states ``x_r`` (N+1, 3) and inputs ``u_r`` (N, 2) over the horizon?
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from mpc_tracker.model import VehicleGeometry, constant_input_trajectory


@dataclass(frozen=True)
class ReferenceHorizon:
    """Reference over one horizon, plus what the reference knows about the situation."""

    states: np.ndarray  # (N+1, 3) antenna states [x (m), y (m), phi (rad)]
    inputs: np.ndarray  # (N, 2) inputs [v (m/s), alpha (rad)]
    progress_m: float = float("nan")  # arc length reached along a path
    goal_reached: bool = False
    warning: str = ""  # why the robot should not be driven (off path, cusp, bad path)


class Reference(Protocol):
    """Anything that produces a horizon reference."""

    def horizon(
        self, time: float, state: np.ndarray, steps: int, step_time: float
    ) -> ReferenceHorizon:
        """Reference for ``steps`` steps of ``step_time`` seconds, starting at ``time``."""
        ...

    def state_at(self, times: np.ndarray) -> np.ndarray:
        """Reference antenna states ``(len(times), 3)`` for evaluating a run."""
        ...


@dataclass(frozen=True)
class ReferenceRobot:
    """The study's reference: a robot driven by a constant input from a known state."""

    initial_state: np.ndarray  # (3,) x_r(0)
    control: np.ndarray  # (2,) u_r = [v (m/s), alpha (rad)]
    geometry: VehicleGeometry

    def state_at(self, times: np.ndarray) -> np.ndarray:
        """Exact reference states at the given times (s)."""
        return constant_input_trajectory(self.initial_state, self.control, times, self.geometry)

    def horizon(
        self, time: float, state: np.ndarray, steps: int, step_time: float
    ) -> ReferenceHorizon:
        """The reference robot's next ``steps`` steps; the measured state does not matter."""
        times = time + step_time * np.arange(steps + 1)
        return ReferenceHorizon(
            states=self.state_at(times),
            inputs=np.tile(np.asarray(self.control, dtype=float), (steps, 1)),
        )
