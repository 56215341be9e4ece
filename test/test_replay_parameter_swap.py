# SPDX-License-Identifier: Apache-2.0
"""replay-check of parameter changes applied when their rebuilt path was swapped in.

The controller node drives on with the previous path and values while its worker rebuilds
the path, and records the change when the two are swapped in together (also with a new path
message built with the new values). replay-check feeds the record's change, with the path it
names, to the same :class:`~mpc_tracker.control.path_updates.PathUpdates` the node feeds (its
builds finishing at once) and must give the same commands to 1e-9 and the same records.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from loop_helpers import Builds, circle_poses

from mpc_tracker.analysis.evaluation import PathSample, RecordedRun
from mpc_tracker.analysis.replay_check import replay_check
from mpc_tracker.control.control_loop import ControlLoop, Fix, prepare_path
from mpc_tracker.control.path_updates import Answer, PathUpdates
from mpc_tracker.control.step_record import PARAMETERS, StepRecord
from mpc_tracker.control.vehicle_frame import antenna_twist
from mpc_tracker.params import resolve

STEP = 0.05  # s


@pytest.fixture
def values() -> dict:
    """Defaults, with path_max_samples 1.2 x what the circle needs at path_resolution 0.1."""
    length = prepare_path(circle_poses(), None, "map", resolve({})).reference.path.length
    return resolve({"path_resolution": 0.1, "path_max_samples": int(1.2 * length / 0.1)})


class Node:
    """The node's side: a loop and its path updates, the step records and commands it sends.

    As the controller node: each step first takes a finished build (``take_ready``), and the
    records the path updates answer are published with the odometry's, in order.
    """

    def __init__(self, values: dict) -> None:
        self.values = dict(values)
        self.loop = ControlLoop(values)
        self.builds = Builds()
        self.updates = PathUpdates(self.loop, self.builds)
        self.records: list[StepRecord] = []
        self.commands: dict[int, np.ndarray] = {}
        self.k = 0

    @property
    def now_ns(self) -> int:
        return int(round(self.k * STEP * 1e9))

    def carry_out(self, answer: Answer) -> None:
        """What the node publishes of an answer: its step records."""
        self.records += answer.records

    def step(self) -> None:
        """One odometry where a robot following the commands would be (a crude integrator)."""
        self.carry_out(self.updates.take_ready(self.values, self.now_ns))
        loop = self.loop
        poses = circle_poses()
        t = self.k * STEP
        speed = float(loop.command[0])
        s = 0.5 * speed * t  # roughly along the start of the path, moving
        heading = math.atan2(poses[1, 1] - poses[0, 1], poses[1, 0] - poses[0, 0])
        state = np.array([poses[0, 0] + s * math.cos(heading),
                          poses[0, 1] + s * math.sin(heading), heading])
        twist = antenna_twist(np.array([speed, loop.command[1]]), loop.settings.geometry)
        fix = Fix(int(round(t * 1e9)), "map", "gps_link", state, twist)
        command = loop.receive_odometry(fix, t).command
        self.records.append(StepRecord(fix.stamp_ns, fix, loop.path_stamp_ns))
        wheelbase = loop.settings.geometry.wheelbase
        self.commands[fix.stamp_ns] = np.array(
            [command[0], command[0] * math.tan(command[1]) / wheelbase])
        self.k += 1

    def path_arrived(self, name: bytes, poses: np.ndarray) -> None:
        """A reference_path message (``name`` stands for its bytes), built with the values."""
        self.carry_out(self.updates.path_arrived(self.builds.path(name, poses), False,
                                                 self.values))

    def parameters_changed(self, changes: dict) -> None:
        """Accepted changes, handed over as the node's parameter callback does."""
        self.values = {**self.values, **changes}
        self.carry_out(self.updates.parameters_changed(changes, self.values, self.now_ns))


def test_changes_swapped_in_with_their_rebuilt_or_new_path_replay_to_1e_9(values):
    node = Node(values)
    first = circle_poses()
    node.path_arrived(b"first", first)
    node.builds.finish(stamp_ns=1)
    for _ in range(30):
        node.step()
    finer = {"path_resolution": 0.11, "horizon_steps": 15}
    node.parameters_changed(finer)  # the tracked path is rebuilt with them (the worker)
    for _ in range(5):  # meanwhile: the previous path and values
        node.step()
    node.builds.finish(stamp_ns=1)  # the same message rebuilt: swapped in at the next step
    for _ in range(20):
        node.step()
    # A new path message built with new values: both swapped in together. It is 1.5 times
    # as long: refused at the previous resolution (path_max_samples), taken at the new one.
    second = first.copy()
    second[:, :2] = first[0, :2] + 1.5 * (first[:, :2] - first[0, :2])
    coarser = {**finer, "path_resolution": 0.2}
    assert prepare_path(second, None, "map", {**values, **finer}).reference is None
    assert prepare_path(second, None, "map", {**values, **coarser}).reference is not None
    node.path_arrived(b"second", second)  # built with the values of then...
    node.parameters_changed({"path_resolution": 0.2})  # ...submitted again with these
    node.builds.finish(stamp_ns=2)
    for _ in range(20):
        node.step()
    swaps = [(r.now_ns, r.path_stamp_ns, json.loads(r.parameters))
             for r in node.records if r.event == PARAMETERS]
    assert swaps == [(int(round(35 * STEP * 1e9)), 1, finer),
                     (int(round(55 * STEP * 1e9)), 2, {"path_resolution": 0.2})]
    run = RecordedRun(Path("synthetic"), {}, commands=node.commands,
                      paths=[PathSample(0, "map", first, None, 1),
                             PathSample(0, "map", second, None, 2)],
                      step_records=node.records)
    result = replay_check(run, values, 1e-9)
    assert result.compared == 75
    assert result.passed, (result.speed.describe("m/s"), result.steering.describe("rad"))
    # The records matter: replayed without the changes, the commands differ.
    plain = RecordedRun(Path("synthetic"), {}, commands=node.commands, paths=run.paths,
                        step_records=[r for r in node.records if r.event != PARAMETERS])
    assert not replay_check(plain, values, 1e-9).passed


def test_a_change_recorded_with_a_path_the_path_updates_would_not_take_it_with_fails(values):
    """replay-check feeds the recorded events to PathUpdates and compares its records.

    A tracker-only change (horizon_steps) takes effect at once with the tracked path; a bag
    saying it took effect with a new path was not made by this core's path updates.
    """
    node = Node(values)
    first = circle_poses()
    node.path_arrived(b"first", first)
    node.builds.finish(stamp_ns=1)
    for _ in range(10):
        node.step()
    node.parameters_changed({"horizon_steps": 15})
    for _ in range(10):
        node.step()
    records = list(node.records)
    index = next(i for i, r in enumerate(records) if r.event == PARAMETERS)
    assert records[index].path_stamp_ns == 1  # applied at once, with the path tracked
    paths = [PathSample(0, "map", first, None, 1), PathSample(0, "map", first + 0.01, None, 2)]
    run = RecordedRun(Path("synthetic"), {}, commands=node.commands, paths=paths,
                      step_records=records)
    assert replay_check(run, values, 1e-9).passed
    records[index] = StepRecord(records[index].now_ns, None, 2, PARAMETERS,
                                records[index].parameters)
    tampered = RecordedRun(Path("synthetic"), {}, commands=node.commands, paths=paths,
                           step_records=records)
    result = replay_check(tampered, values, 1e-9)
    assert not result.passed
    assert len(result.records_differ) == 1
    assert "took effect with path 2; replayed: " in result.records_differ[0]
    assert result.records_differ[0].endswith('{"horizon_steps": 15} with path 1')
