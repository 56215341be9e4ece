# SPDX-License-Identifier: Apache-2.0
"""The tracking loop's one step: measured state and time in, command out.

Shared by the offline simulation and the controller node, so both make the same decisions:
ask the reference for a horizon, refuse to drive when it raises a warning, otherwise solve
the MPC with the last command as the start of the rate limits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mpc_tracker.mpc import LtvMpc, MpcResult, MpcSettings
from mpc_tracker.reference import Reference, ReferenceHorizon


@dataclass(frozen=True)
class TrackingStep:
    """What one control step decided and why."""

    time: float  # s
    command: np.ndarray  # [v (m/s), alpha (rad)]
    mpc: MpcResult | None  # None when the reference said not to drive
    reference: ReferenceHorizon | None
    status: str  # an MpcStatus value, "goal_reached" or "reference_warning"
    message: str = ""


class MpcTracker:
    """An LTV-MPC following a :class:`~mpc_tracker.reference.Reference`."""

    def __init__(self, settings: MpcSettings, reference: Reference | None = None) -> None:
        self.settings = settings
        self.mpc = LtvMpc(settings)
        self.reference = reference
        self.previous_command: np.ndarray | None = None
        self._previous_time: float | None = None

    def set_reference(self, reference: Reference | None) -> None:
        """Track a new reference from the next step on."""
        self.reference = reference
        self.mpc.reset()

    def start_from(self, command: np.ndarray | None) -> None:
        """Declare the input the vehicle applies now (rate limits start from it)."""
        self.previous_command = None if command is None else np.asarray(command, dtype=float)
        self._previous_time = None

    def step(self, time: float, state: np.ndarray) -> TrackingStep:
        """Command for the measured antenna ``state`` (3,) at ``time`` (s)."""
        settings = self.settings
        if self.reference is None:
            return self._hold(time, None, "reference_warning", "no reference to track")
        horizon = self.reference.horizon(time, state, settings.horizon_steps, settings.step_time)
        if horizon.warning:
            return self._hold(time, horizon, "reference_warning", horizon.warning)
        if horizon.goal_reached:
            return self._hold(time, horizon, "goal_reached", "goal reached")
        elapsed = None if self._previous_time is None else time - self._previous_time
        result = self.mpc.solve(
            state, horizon.states, horizon.inputs, self.previous_command, elapsed
        )
        return self._commit(time, result.command, result, horizon, result.status.value,
                            result.message)

    def _hold(
        self, time: float, horizon: ReferenceHorizon | None, status: str, message: str
    ) -> TrackingStep:
        """Stop: zero speed, steering where it is."""
        steering = 0.0 if self.previous_command is None else float(self.previous_command[1])
        self.mpc.reset()
        return self._commit(time, np.array([0.0, steering]), None, horizon, status, message)

    def _commit(
        self,
        time: float,
        command: np.ndarray,
        result: MpcResult | None,
        horizon: ReferenceHorizon | None,
        status: str,
        message: str,
    ) -> TrackingStep:
        self.previous_command = command
        self._previous_time = time
        return TrackingStep(time, command, result, horizon, status, message)
