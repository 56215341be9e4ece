# SPDX-License-Identifier: Apache-2.0
"""The path-update state machine without DDS: which build is taken, with which values, when.

The builder here is a stand-in for the controller's worker process: each build is a future the
test finishes (with the real ``prepare_path``) when it chooses, so the orders a loaded machine
produces (a cancel before the build ends, a new path during a rebuild) are each one test.
"""

from __future__ import annotations

import json
from concurrent.futures.process import BrokenProcessPool
from typing import Any

import numpy as np
import pytest
from loop_helpers import Builds

from mpc_tracker.analysis.evaluation import PathSample
from mpc_tracker.control.control_loop import ControlLoop
from mpc_tracker.control.path_updates import ImmediateBuilds, PathUpdates
from mpc_tracker.control.step_record import PARAMETERS
from mpc_tracker.params import resolve


def line(length: float, y: float = 0.0) -> np.ndarray:
    xs = np.arange(0.0, length + 1e-9, 0.5)
    return np.column_stack([xs, np.full_like(xs, y), np.zeros_like(xs)])


@pytest.fixture
def values() -> dict[str, Any]:
    return resolve({})


@pytest.fixture
def rig(values) -> tuple[PathUpdates, Builds]:
    builds = Builds()
    return PathUpdates(ControlLoop(values), builds), builds


def tracked_length(updates: PathUpdates) -> float:
    return float(updates.loop.tracker.reference.path.length)


def track_a_10_m_line(updates: PathUpdates, builds: Builds, values: dict[str, Any]) -> None:
    """A 10 m line (b"a") arrived, built and swapped in: the tracked path of the test."""
    updates.path_arrived(builds.path(b"a", line(10.0)), False, values)
    builds.finish()
    updates.take_ready(values, 0)


def test_a_finished_build_is_swapped_in_once_and_said(rig, values):
    updates, builds = rig
    updates.path_arrived(builds.path(b"a", line(10.0)), False, values)
    assert updates.take_ready(values, 0).notices == []  # still building
    builds.finish()
    answer = updates.take_ready(values, 0)
    assert tracked_length(updates) == pytest.approx(10.0, abs=0.05)
    assert [n.level for n in answer.notices] == ["info"] and builds.swaps == 1
    assert updates.idle and updates.take_ready(values, 0).notices == []


def test_the_newest_path_wins_and_a_superseded_build_is_never_taken(rig, values):
    updates, builds = rig
    updates.path_arrived(builds.path(b"a", line(10.0)), False, values)
    updates.path_arrived(builds.path(b"b", line(20.0)), False, values)
    builds.finish(0)  # the older one ends last-but-not-taken
    updates.take_ready(values, 0)
    assert updates.loop.path_stamp_ns is None
    builds.finish(1)
    updates.take_ready(values, 0)
    assert tracked_length(updates) == pytest.approx(20.0, abs=0.05)


def test_a_goal_cancelled_while_its_path_builds_never_drives_that_path(rig, values):
    updates, builds = rig
    track_a_10_m_line(updates, builds, values)
    updates.loop.goal_started()
    updates.path_arrived(builds.path(b"goal", line(30.0, y=1.0)), True, values)
    updates.loop.halt("FollowPath goal canceled")
    answer = updates.goal_cancelled(values, 0)
    assert "dropped" in answer.notices[0].text
    builds.finish()
    updates.take_ready(values, 0)
    assert tracked_length(updates) == pytest.approx(10.0, abs=0.05)  # not the goal's 30 m
    assert updates.loop.halted  # still stopped: no path came after the cancel
    assert builds.swaps == 1


def test_a_cancel_leaves_a_topic_path_building(rig, values):
    updates, builds = rig
    updates.path_arrived(builds.path(b"topic", line(12.0)), False, values)
    assert updates.goal_cancelled(values, 0).notices == []
    builds.finish()
    updates.take_ready(values, 0)
    assert tracked_length(updates) == pytest.approx(12.0, abs=0.05)


def test_a_change_the_path_depends_on_is_applied_with_the_rebuilt_path(rig, values):
    updates, builds = rig
    track_a_10_m_line(updates, builds, values)
    new = {**values, "path_speed": values["path_speed"] / 2}
    answer = updates.parameters_changed({"path_speed": new["path_speed"]}, new, 5)
    assert "rebuilding the path" in answer.notices[0].text and not answer.records
    data, built_with, rebuild, _ = builds.submitted[-1]
    assert data == b"a" and built_with == new and rebuild
    assert updates.loop.values["path_speed"] == values["path_speed"]  # old values drive on
    builds.finish()
    answer = updates.take_ready(new, 7)
    assert updates.loop.values["path_speed"] == new["path_speed"]
    [record] = answer.records
    assert (record.now_ns, record.event) == (7, PARAMETERS)
    assert json.loads(record.parameters) == {"path_speed": new["path_speed"]}
    assert answer.applied == {"path_speed": new["path_speed"]}


def test_a_tracker_only_change_is_applied_at_once(rig, values):
    updates, builds = rig
    track_a_10_m_line(updates, builds, values)
    submitted = len(builds.submitted)
    new = {**values, "odom_timeout": 0.8}
    answer = updates.parameters_changed({"odom_timeout": 0.8}, new, 3)
    assert len(builds.submitted) == submitted and answer.applied == {"odom_timeout": 0.8}
    assert updates.loop.values["odom_timeout"] == 0.8 and len(answer.records) == 1


def test_a_new_path_during_a_rebuild_is_built_with_the_new_values(rig, values):
    updates, builds = rig
    track_a_10_m_line(updates, builds, values)
    new = {**values, "path_speed": values["path_speed"] / 2}
    updates.parameters_changed({"path_speed": new["path_speed"]}, new, 1)
    updates.path_arrived(builds.path(b"b", line(20.0)), False, new)
    assert builds.submitted[-1][:3] == (b"b", new, True)
    builds.finish()
    updates.take_ready(new, 2)
    assert tracked_length(updates) == pytest.approx(20.0, abs=0.05)
    assert updates.loop.values["path_speed"] == new["path_speed"] and updates.idle


def test_a_goal_path_refused_is_the_goals_refusal(rig, values):
    updates, builds = rig
    updates.path_arrived(builds.path(b"short", line(0.0)), True, values)
    builds.finish()
    answer = updates.take_ready(values, 0)
    assert answer.refused_goal and answer.notices[-1].level == "warn"
    assert answer.notices[-1].throttle == "path"


def test_a_builder_dying_with_a_goal_path_refuses_the_goal_and_says_so(rig, values):
    updates, builds = rig
    updates.path_arrived(builds.path(b"a", line(10.0)), True, values)
    builds.submitted[-1][3].set_exception(BrokenProcessPool("gone"))
    builds.dead = "the path worker process died (signal 9): started a new one"
    answer = updates.take_ready(values, 0)
    assert answer.refused_goal == "the path worker process died building the path"
    assert answer.notices[0].level == "error" and "died" in answer.notices[0].text
    assert updates.loop.path_stamp_ns is None


def test_immediate_builds_skip_the_tracked_path_re_sent_but_rebuild_it_for_new_values(values):
    """The offline builder follows the worker's rule: a re-sent tracked path is not rebuilt."""
    updates = PathUpdates(ControlLoop(values), ImmediateBuilds())
    first = PathSample(0, "map", line(10.0), None, 1)
    updates.path_arrived(first, False, values)
    assert "new path: 21 poses" in updates.take_ready(values, 0).notices[0].text
    updates.path_arrived(PathSample(0, "map", line(10.0), None, 2), False, values)
    answer = updates.take_ready(values, 0)
    assert answer.notices == [] and updates.loop.path_stamp_ns == 1  # nothing rebuilt
    finer = {**values, "path_resolution": 0.05}
    answer = updates.parameters_changed({"path_resolution": 0.05}, finer, 5)
    answer.extend(updates.take_ready(finer, 5))
    assert [json.loads(r.parameters) for r in answer.records] == [{"path_resolution": 0.05}]
    assert len(updates.loop.tracker.reference.path.s) == 201  # rebuilt at 0.05 m
