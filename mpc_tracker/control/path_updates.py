# SPDX-License-Identifier: Apache-2.0
"""Which path drives with which parameter values, and when: the controller's path updates.

Paths are built off the control path (the controller's worker process); the previous path drives
until the new one is ready. A parameter change that changes the tracked path's reference
(:func:`~mpc_tracker.control.control_loop.path_rebuild_needed`) has the tracked path rebuilt
with it, and the new values and the rebuilt path are swapped in together between two steps. This
class holds what is pending (the build under way, the tracked path's bytes, the changes not
applied yet) and decides, on each event, what is built, dropped or swapped in. The node hands it
events (a path arrived, a build finished, parameters changed, a goal was cancelled) and carries
out what it answers (log lines, a goal's refusal, the step records); nothing here imports ROS,
so the decisions are unit-tested without DDS.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from concurrent.futures import Future
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from typing import Any, Generic, Protocol, TypeVar

from mpc_tracker.control.arrays import FloatArray
from mpc_tracker.control.control_loop import (
    ControlLoop,
    PathOutcome,
    PreparedPath,
    build_unless_tracked,
    path_rebuild_needed,
)
from mpc_tracker.control.step_record import PARAMETERS, StepRecord

# What a path arrives as: the node's serialized message (bytes); replay-check's recorded path.
Message = TypeVar("Message")
MessageIn = TypeVar("MessageIn", contravariant=True)


class PathBuilds(Protocol[MessageIn]):
    """Where paths are built (the node's worker process; anything returning futures)."""

    def build(self, data: MessageIn, values: dict[str, Any], rebuild: bool = False
              ) -> Future[PreparedPath | None]:
        """Start building a path message with ``values``.

        The future's result is a PreparedPath, or None for the tracked path re-sent unchanged.
        """

    def swapped_in(self) -> None:
        """The last finished build is now the tracked path."""

    def replace_if_dead(self) -> str:
        """Replace a builder that died: the line saying so, else ""."""


class PathArrays(Protocol):
    """A path message read into arrays (replay-check's recorded paths, an offline run's)."""

    @property
    def poses(self) -> FloatArray:
        """(K, 3) antenna poses [x, y, yaw or NaN] (m, rad)."""

    @property
    def stamps(self) -> FloatArray | None:
        """(K,) s when the poses are timed."""

    @property
    def frame_id(self) -> str:
        """The path's frame."""

    @property
    def stamp_ns(self) -> int:
        """The message's header stamp (ns): names the path in step records."""


class ImmediateBuilds:
    """Paths built at once, as the node's worker builds them, where nothing runs concurrently.

    A path re-sending the tracked one is not rebuilt (None) unless for new values; the
    tracked one is the last build swapped in (the worker's rule, nodes/path_builder.py).
    """

    def __init__(self) -> None:
        self._last: PreparedPath | None = None
        self._tracked: PreparedPath | None = None

    def build(self, data: PathArrays, values: dict[str, Any], rebuild: bool = False
              ) -> Future[PreparedPath | None]:
        """The path built with ``values``: a finished future."""
        future: Future[PreparedPath | None] = Future()
        prepared = build_unless_tracked(data.poses, data.stamps, data.frame_id, data.stamp_ns,
                                        values, None if rebuild else self._tracked)
        if prepared is not None:
            self._last = prepared
        future.set_result(prepared)
        return future

    def swapped_in(self) -> None:
        """The last build is the tracked path."""
        self._tracked = self._last

    def replace_if_dead(self) -> str:
        """Nothing to replace: no worker."""
        return ""


@dataclass(frozen=True)
class Notice:
    """A log line: ``throttle`` names lines repeated at most every few seconds ("" = never)."""

    level: str  # info, warn or error
    text: str
    throttle: str = ""


@dataclass
class Answer:
    """What the node carries out after an event."""

    notices: list[Notice] = field(default_factory=list)
    refused_goal: str = ""  # the FollowPath goal's path was refused: its error message
    records: list[StepRecord] = field(default_factory=list)  # to publish on ~/steps
    applied: dict[str, Any] = field(default_factory=dict)  # changes the loop took now

    def extend(self, other: Answer) -> Answer:
        """This answer followed by ``other``."""
        self.notices += other.notices
        self.refused_goal = self.refused_goal or other.refused_goal
        self.records += other.records
        self.applied.update(other.applied)
        return self


@dataclass
class _Build(Generic[Message]):
    """A path submitted to the builder, and what it was submitted with."""

    future: Future[PreparedPath | None]
    data: Message
    values: dict[str, Any]
    from_goal: bool  # a FollowPath goal's path
    rebuild: bool  # the tracked path, rebuilt for new values


class PathUpdates(Generic[Message]):
    """The path-update state machine beside :class:`ControlLoop` (see the module docstring).

    ``Message`` is what paths arrive as: the node's serialized bytes, replay-check's recorded
    paths (:mod:`mpc_tracker.analysis.replay_check` feeds this class the bag's events).
    """

    def __init__(self, loop: ControlLoop, builds: PathBuilds[Message]) -> None:
        self.loop = loop
        self._builds = builds
        self._pending: _Build[Message] | None = None
        self._tracked_data: Message | None = None  # the tracked path's message
        self._unapplied: dict[str, Any] = {}  # accepted changes waiting for their path

    @property
    def idle(self) -> bool:
        """Nothing building and nothing waiting: no need to look before a step."""
        return self._pending is None and not self._unapplied

    @property
    def pending(self) -> Future[PreparedPath | None] | None:
        """The build under way, if any."""
        return None if self._pending is None else self._pending.future

    def check_builder(self) -> Answer:
        """A builder that died is replaced, said at ERROR."""
        replaced = self._builds.replace_if_dead()
        return Answer([Notice("error", replaced)] if replaced else [])

    # -- events ---------------------------------------------------------------------------
    def path_arrived(self, data: Message, from_goal: bool, values: Mapping[str, Any]
                     ) -> Answer:
        """A path message: built with ``values``, the newest wins.

        A superseded build is never taken. With changes the tracked path waits for, even the
        tracked path re-sent is new (built as a rebuild).
        """
        answer = self.check_builder()
        self._submit(data, from_goal, values, rebuild=self.loop.path_rebuild_needed(values))
        return answer

    def parameters_changed(self, changes: Mapping[str, Any], values: Mapping[str, Any],
                           now_ns: int) -> Answer:
        """Accepted changes: applied now, or when the path rebuilt with them is ready.

        Keeping the old MPC settings until then keeps the reference and the MPC's model and
        limits from the same values (a new wheelbase or speed limit with a path built for the
        old one would not), and the change one event, recorded when it took effect, that
        replays as it was applied.
        """
        if not changes:
            return Answer()
        self._unapplied.update(changes)
        return self._rebuild_for_parameters(values, now_ns)

    def goal_cancelled(self, values: Mapping[str, Any], now_ns: int) -> Answer:
        """A cancelled goal's path still building is dropped: it must never be driven.

        Changes that waited for it are then applied, or the tracked path rebuilt for them.
        """
        if self._pending is None or not self._pending.from_goal:
            return Answer()
        self._pending = None
        answer = Answer([Notice("info", "the cancelled goal's path was still being built: "
                                "dropped")])
        return answer.extend(self._rebuild_for_parameters(values, now_ns))

    def take_ready(self, values: Mapping[str, Any], now_ns: int) -> Answer:
        """Swap in a finished build (between two steps), then what waits for values."""
        answer = self._swap_finished(values, now_ns)
        return answer.extend(self._rebuild_for_parameters(values, now_ns))

    # -- decisions ------------------------------------------------------------------------
    def _submit(self, data: Message, from_goal: bool, values: Mapping[str, Any], rebuild: bool,
                tracked: bool = False) -> None:
        values = dict(values)
        future = self._builds.build(data, values, rebuild=rebuild)
        self._pending = _Build(future, data, values, from_goal, tracked)

    def _swap_finished(self, values: Mapping[str, Any], now_ns: int) -> Answer:
        answer = self.check_builder()
        pending = self._pending
        if pending is None or not pending.future.done():
            return answer
        self._pending = None
        try:
            prepared = pending.future.result()
        except BrokenProcessPool:  # the builder died building it: said by check_builder
            if pending.from_goal:
                answer.refused_goal = "the path worker process died building the path"
            return answer
        except Exception as error:  # a bug in path handling must not stop the controller
            answer.notices.append(Notice("error", f"reference path could not be built: "
                                         f"{error!r}", "path"))
            return answer
        if prepared is not None:
            self._builds.swapped_in()
            self._tracked_data = pending.data
        goal = pending.from_goal
        if prepared is not None and self._unapplied and not path_rebuild_needed(
                pending.values, values):
            outcome = self._apply(values, prepared, goal, now_ns, answer)  # built with them
        elif prepared is None:
            outcome = self.loop.unchanged(goal)
        else:
            outcome = self.loop.use_path(prepared, goal=goal)
        if outcome is None or outcome.accepted:
            if outcome is not None and outcome.changed:
                answer.notices.append(Notice("info", outcome.message))
        else:
            answer.notices.append(Notice("warn", outcome.message, "path"))
            if goal:
                answer.refused_goal = outcome.message
        return answer

    def _rebuild_for_parameters(self, values: Mapping[str, Any], now_ns: int) -> Answer:
        """Changes not applied yet: applied now when the tracked path does not depend on them.

        Else the tracked path is submitted with them, unless a build with them is under way.
        A build under way for other values is dropped (a rebuild) or submitted again with
        these (a new path).
        """
        answer = Answer()
        if not self._unapplied:
            return answer
        pending = self._pending
        if pending is not None and path_rebuild_needed(pending.values, values):
            if pending.rebuild:
                self._pending = None  # built below again if these need it
            else:
                self._submit(pending.data, pending.from_goal, values, rebuild=True)
        if not self.loop.path_rebuild_needed(values) or self._tracked_data is None:
            self._apply(values, None, False, now_ns, answer)
        elif self._pending is None:
            self._submit(self._tracked_data, False, values, rebuild=True, tracked=True)
            answer.notices.append(Notice(
                "info", "rebuilding the path in the worker for " + ", ".join(
                    sorted(self._unapplied)) + ": the previous path and parameters drive until "
                "it is ready"))
        return answer

    def _apply(self, values: Mapping[str, Any], prepared: PreparedPath | None, goal: bool,
               now_ns: int, answer: Answer) -> PathOutcome | None:
        """Give the loop ``values`` (with ``prepared``, the path built with them); recorded.

        ``goal``: ``prepared`` is the path of the FollowPath goal that came last.
        """
        changes, self._unapplied = self._unapplied, {}
        outcome = self.loop.set_parameters(values, prepared, goal)
        answer.records.append(StepRecord(now_ns, None, self.loop.path_stamp_ns, PARAMETERS,
                                         json.dumps(changes, sort_keys=True)))
        answer.applied.update(changes)
        text = "parameters applied: " + ", ".join(f"{k}={v}" for k, v in sorted(changes.items()))
        geometry = getattr(getattr(prepared, "reference", None), "path", None)
        if geometry is not None:  # swapped in with the path built with them
            text += (f"; path built with them: {len(geometry.s)} samples over "
                     f"{float(geometry.length):.4g} m")
        answer.notices.append(Notice("info", text))
        return outcome
