# SPDX-License-Identifier: Apache-2.0
"""A control loop on the circle track and odometry on it, for the tests of the loop's decisions.

Shared by test_control_loop.py, test_control_loop_rebuild.py and test_replay_parameter_swap.py;
:class:`Builds`, the path builder that PathUpdates is given, by test_path_updates.py and
test_replay_parameter_swap.py.
"""

from __future__ import annotations

import math
from concurrent.futures import Future
from typing import Any

import numpy as np

from mpc_tracker.control.control_loop import ControlLoop, Fix, prepare_path
from mpc_tracker.control.vehicle_frame import antenna_twist
from mpc_tracker.sim.scenarios import track

STEP = 0.1  # s


def circle_poses() -> np.ndarray:
    """The circle track's poses (K, 3)."""
    return np.asarray(track("circle").poses, dtype=float)


def on_path_fix(loop: ControlLoop, time: float, speed: float = 0.0, steering: float = 0.0,
                frame: str = "map", offset: float = 0.0) -> Fix:
    """An odometry at the start of the circle, ``offset`` m to the left, moving as given."""
    poses = circle_poses()
    heading = math.atan2(poses[1, 1] - poses[0, 1], poses[1, 0] - poses[0, 0])
    state = np.array([poses[0, 0] - offset * math.sin(heading),
                      poses[0, 1] + offset * math.cos(heading), heading])
    twist = antenna_twist(np.array([speed, steering]), loop.settings.geometry)
    return Fix(int(round(time * 1e9)), frame, "gps_link", state, twist)


def started_loop(values: dict) -> ControlLoop:
    """A loop with ``values`` that took the circle as its path."""
    loop = ControlLoop(values)
    assert loop.receive_path(circle_poses(), None, "map").accepted
    return loop


class Builds:
    """Builds the test finishes by hand; ``data`` names a path of ``self.paths``."""

    def __init__(self) -> None:
        self.paths: dict[bytes, np.ndarray] = {}
        self.submitted: list[tuple[bytes, dict[str, Any], bool, Future]] = []
        self.swaps = 0
        self.dead = ""

    def path(self, name: bytes, poses: np.ndarray) -> bytes:
        self.paths[name] = poses
        return name

    def build(self, data: bytes, values: dict[str, Any], rebuild: bool = False) -> Future:
        future: Future = Future()
        self.submitted.append((data, values, rebuild, future))
        return future

    def finish(self, index: int = -1, stamp_ns: int | None = None) -> Any:
        """Finish submission ``index``; its stamp ``stamp_ns``, else its submission's number."""
        data, values, _, future = self.submitted[index]
        stamp = len(self.submitted) if index == -1 else index + 1
        stamp = stamp if stamp_ns is None else stamp_ns
        future.set_result(prepare_path(self.paths[data], None, "map", values, stamp_ns=stamp))
        return future.result()

    def swapped_in(self) -> None:
        self.swaps += 1

    def replace_if_dead(self) -> str:
        dead, self.dead = self.dead, ""
        return dead
