# SPDX-License-Identifier: Apache-2.0
"""A planner re-sending its path while the robot drives: the control loop keeps going.

Nav2 and other planners publish a new plan every second or faster: the same path again, or
the rest of it from where the robot is. Each must continue from the robot's progress and
speed, not restart from rest (which made a path re-sent at 1 Hz drive at 0.75 m/s instead
of 2 m/s, and at 10 Hz at 0.13 m/s).
"""

from __future__ import annotations

import numpy as np
import pytest

from mpc_tracker.control.control_loop import ControlLoop, Fix
from mpc_tracker.control.reference import path_reference
from mpc_tracker.control.vehicle_frame import antenna_twist
from mpc_tracker.messages import to_nanoseconds
from mpc_tracker.params import resolve
from mpc_tracker.sim.scenarios import track
from mpc_tracker.sim.simulation import Plant

DURATION = 20.0  # s
TRACK = "lane_change"


def drive(resend_every: int | None, sends_per_step: int = 1, pruned: bool = False) -> dict:
    """Closed loop of ControlLoop and the kinematic plant; the path re-sent as a planner does.

    ``resend_every`` steps (None: once) the path is sent ``sends_per_step`` times; ``pruned``
    sends only the rest of it from just behind the robot (as Nav2's planner does).
    """
    values = resolve({})
    poses = np.asarray(track(TRACK).poses, dtype=float)
    loop = ControlLoop(values)
    assert loop.receive_path(poses, None, "map").accepted
    reference = path_reference(poses, None, values)
    start = np.array([*reference.path.xy[0], reference.heading.heading[0]])
    plant = Plant(loop.settings.geometry, start)
    dt = loop.settings.step_time
    applied = np.zeros(2)
    speeds, states = [], []
    for k in range(int(round(DURATION / dt))):
        time = k * dt
        if resend_every and k and k % resend_every == 0:
            sent = poses
            if pruned:
                nearest = int(np.argmin(np.hypot(*(poses[:, :2] - plant.state[:2]).T)))
                sent = poses[max(nearest - 5, 0):]
            for _ in range(sends_per_step):
                assert loop.receive_path(sent, None, "map").accepted
        fix = Fix(to_nanoseconds(time), "map", "gps_link", plant.measure(),
                  antenna_twist(applied, loop.settings.geometry))
        decision = loop.receive_odometry(fix, fix.time)
        plant.command(decision.command)
        applied = plant.advance(dt)
        speeds.append(applied[0])
        states.append(plant.state.copy())
    states = np.array(states)
    error = reference.cross_track_distance(states[:, :2])
    return {"mean_speed": float(np.mean(speeds)), "rms": float(np.sqrt(np.mean(error**2))),
            "progress": float(np.hypot(*(states[-1, :2] - start[:2])))}


@pytest.fixture(scope="module")
def single() -> dict:
    return drive(None)


@pytest.mark.parametrize(("every", "per_step", "pruned"), [
    (10, 1, False),  # the same path at 1 Hz
    (1, 1, False),  # 10 Hz
    (1, 10, False),  # 100 Hz
    (10, 1, True),  # the rest of the path from the robot, at 1 Hz
    (1, 1, True),  # ... at 10 Hz
])
def test_a_re_sent_path_drives_within_5_percent_of_the_single_path(single, every, per_step,
                                                                    pruned):
    assert single["mean_speed"] > 1.0  # it really drove
    replanned = drive(every, per_step, pruned)
    assert replanned["mean_speed"] == pytest.approx(single["mean_speed"], rel=0.05)
    assert replanned["rms"] <= 1.05 * single["rms"] + 2e-3
    assert replanned["progress"] == pytest.approx(single["progress"], rel=0.05)


def test_the_same_path_again_is_not_rebuilt():
    values = resolve({})
    poses = np.asarray(track(TRACK).poses, dtype=float)
    loop = ControlLoop(values)
    first = loop.receive_path(poses, None, "map")
    reference = loop.tracker.reference
    again = loop.receive_path(poses.copy(), None, "map")
    assert first.changed and not again.changed and again.accepted
    assert loop.tracker.reference is reference
    other = loop.receive_path(poses[5:], None, "map")
    assert other.changed and loop.tracker.reference is not reference
