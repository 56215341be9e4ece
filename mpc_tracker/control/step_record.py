# SPDX-License-Identifier: Apache-2.0
"""What one control step decided on, as text key/values a bag keeps (the ``~/steps`` topic).

A recorded run replays exactly only if the replay feeds the control loop what the controller
saw: the odometry (a recorder may drop some of a best-effort topic), the clock it judged the
odometry's age by, which path it tracked (paths arrive on another topic, so a bag's receive
order is not the controller's), and the events that change the loop without an odometry
(a watchdog stop, unreadable bytes, parameter changes, speed limits). The controller publishes
one record per event, and replay-check drives the loop from them. Floats are written with
``repr``, which reads back to the same float.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from mpc_tracker.control.control_loop import Fix

STATUS_NAME = "step"


# What a record is about: each changes the loop's state.
ODOMETRY = "odometry"  # an odometry decided on (``fix``)
UNREADABLE = "unreadable"  # odometry bytes that did not decode: a stop
SILENCE = "silence"  # the watchdog's stop
# Parameter changes applied (``parameters``, JSON), written when they took effect: one the path
# depends on waits for the path rebuilt with it, swapped in with it (then ``path_stamp_ns``
# names the path tracked from then on, built with the new values).
PARAMETERS = "parameters"
# A speed limit of the stack taken (``speed_limit``, ``percentage``: the message's fields, the
# loop resolves them against its speed_limit then); refused ones change nothing.
SPEED_LIMIT = "speed_limit"
EVENTS = (ODOMETRY, UNREADABLE, SILENCE, PARAMETERS, SPEED_LIMIT)


@dataclass(frozen=True)
class StepRecord:
    """One event the control loop decided on: what, when, with which path."""

    now_ns: int  # the controller's clock when it decided (ns)
    fix: Fix | None  # the odometry decided on (event ODOMETRY), else None
    path_stamp_ns: int | None  # header stamp of the path message in use; None: no path
    event: str = ODOMETRY
    parameters: str = ""  # JSON object of the changed parameters (event PARAMETERS)
    speed_limit: float = 0.0  # percent or m/s (event SPEED_LIMIT)
    percentage: bool = False  # whether speed_limit is percent (event SPEED_LIMIT)

    def values(self) -> dict[str, str]:
        """The record as DiagnosticStatus key/values."""
        values = {"event": self.event, "now_ns": str(self.now_ns),
                  "path_stamp_ns": "" if self.path_stamp_ns is None else str(self.path_stamp_ns)}
        if self.parameters:
            values["parameters"] = self.parameters
        if self.event == SPEED_LIMIT:
            values["speed_limit"] = repr(float(self.speed_limit))
            values["percentage"] = "true" if self.percentage else "false"
        fix = self.fix
        if fix is not None:
            values.update(
                stamp_ns=str(fix.stamp_ns), frame_id=fix.frame_id,
                child_frame_id=fix.child_frame_id,
                x=repr(float(fix.state[0])), y=repr(float(fix.state[1])),
                yaw=repr(float(fix.state[2])),
                vx=repr(float(fix.twist[0])), vy=repr(float(fix.twist[1])),
                wz=repr(float(fix.twist[2])),
            )
        return values

    @classmethod
    def from_values(cls, values: Mapping[str, str]) -> StepRecord:
        """Read a record back; ValueError/KeyError if it is not one."""
        path = values["path_stamp_ns"]
        event = values.get("event", ODOMETRY)
        if event not in EVENTS:
            raise ValueError(f"unknown step record event {event!r}")
        fix = None
        if event == ODOMETRY:
            fix = Fix(int(values["stamp_ns"]), values["frame_id"], values["child_frame_id"],
                      np.array([float(values["x"]), float(values["y"]), float(values["yaw"])]),
                      (float(values["vx"]), float(values["vy"]), float(values["wz"])))
        limit, percentage = 0.0, False
        if event == SPEED_LIMIT:
            limit, percentage = float(values["speed_limit"]), values["percentage"] == "true"
        return cls(int(values["now_ns"]), fix, int(path) if path else None, event,
                   values.get("parameters", ""), limit, percentage)
