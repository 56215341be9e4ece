# SPDX-License-Identifier: Apache-2.0
"""The simulator's ground-truth log: one CSV row per simulation step (no rclpy).

Columns: ``time`` (s, ROS time of the step's odometry: simulated time in lockstep), the
true antenna state ``x, y, yaw`` then, the measurement the simulator published
(``measured_*``), the command it applied over the step (``command_speed``,
``command_steering``) and the input at the wheels at the step's end (``applied_*``): the
rows of :class:`~mpc_tracker.sim.simulation.SimulationLog`. Floats are written with ``repr`` so
they read back exactly.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

COLUMNS = (
    "time",
    "x",
    "y",
    "yaw",
    "measured_x",
    "measured_y",
    "measured_yaw",
    "command_speed",
    "command_steering",
    "applied_speed",
    "applied_steering",
)


class RunLogError(ValueError):
    """A ground-truth log that cannot be read; the message says why."""


class GroundTruthWriter:
    """Appends rows to a new log file; each row reaches the file when it is written."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._file = self.path.open("w", buffering=1)  # line-buffered
        self._file.write(",".join(COLUMNS) + "\n")

    def write(
        self,
        time: float,
        state: np.ndarray,
        measured: np.ndarray,
        command: np.ndarray,
        applied: np.ndarray,
    ) -> None:
        """One step: values in the order of :data:`COLUMNS`."""
        numbers = [time, *state, *measured, *command, *applied]
        self._file.write(",".join(repr(float(n)) for n in numbers) + "\n")

    def close(self) -> None:
        """Flush and close."""
        self._file.close()


def read_ground_truth(path: str | Path) -> dict[str, np.ndarray]:
    """Columns of a log as arrays.

    Keys: ``time`` (K,), ``states`` and ``measured`` (K, 3), ``commands`` and ``applied`` (K, 2).
    """
    path = Path(path)
    try:
        with path.open(newline="") as handle:
            rows = list(csv.reader(handle))
    except OSError as error:
        raise RunLogError(f"cannot read ground-truth log {path}: {error.strerror}") from None
    if not rows or tuple(rows[0]) != COLUMNS:
        raise RunLogError(f"{path} is not a ground-truth log (header {rows[:1]})")
    try:
        table = np.array([[float(v) for v in row] for row in rows[1:]], dtype=float)
    except ValueError as error:
        raise RunLogError(f"{path}: {error}") from None
    table = table.reshape(-1, len(COLUMNS))
    return {
        "time": table[:, 0],
        "states": table[:, 1:4],
        "measured": table[:, 4:7],
        "commands": table[:, 7:9],
        "applied": table[:, 9:11],
    }
