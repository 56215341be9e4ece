# SPDX-License-Identifier: Apache-2.0
"""Paths with cusps: direction segments driven one after another, forward or in reverse.

Reverse driving is forward driving of the mirrored vehicle. With heading ``phi' = phi + pi``,
speed ``v' = -v`` and steering ``alpha' = -alpha`` the body axes flip (``h' = -h``,
``n' = -n``) while the yaw rate ``v tan(alpha) / L`` stays, so the antenna of a vehicle with
offsets (a, b) driving backwards moves exactly as that of one with offsets (-a, -b) driving
forwards. A reverse segment's reference is therefore the forward reference of the mirrored
vehicle, mapped back: its heading ODE is integrated in the mirrored vehicle's stable
direction (backwards along s for a > 0, where the antenna trails the rear axle), its speed
profile keeps within ``reverse_speed_limit``, its secant inputs are exact. The MPC then
tracks the mapped reference with the real model, whose equations hold for v < 0.

Which segment is tracked is the caller's :class:`~mpc_tracker.control.path_progress.PathProgress`
(``segment``); the tracker moves it on at a cusp (:meth:`SegmentedReference.next_segment`).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from mpc_tracker.control.arrays import FloatArray
from mpc_tracker.control.model import VehicleGeometry
from mpc_tracker.control.path_geometry import PathGeometry
from mpc_tracker.control.path_progress import START, PathProgress
from mpc_tracker.control.path_waypoints import DirectionSegment, PathError
from mpc_tracker.control.reference import PathReference, PathSettings, ReferenceHorizon
from mpc_tracker.control.speed_limit import SpeedBound

__all__ = ["ReversedReference", "SegmentedReference", "mirrored"]


def mirrored(geometry: VehicleGeometry) -> VehicleGeometry:
    """The vehicle whose forward driving is ``geometry``'s reverse: antenna offsets negated."""
    return VehicleGeometry(geometry.wheelbase, -geometry.gps_offset_forward,
                           -geometry.gps_offset_left)


def _turned(states: FloatArray, turn: float) -> FloatArray:
    """``states`` (..., 3) with the heading turned by ``turn`` (rad)."""
    states = np.array(states, dtype=float)
    states[..., 2] += turn
    return states


class ReversedReference:
    """A path segment driven backwards: the mirrored vehicle's forward reference, mapped.

    ``forward`` is built with :func:`mirrored` geometry and ``reverse_speed_limit`` as its
    speed limit; states come back with the heading turned by pi and inputs negated
    (``v <= 0``, steering of the real vehicle).
    """

    direction = -1
    path: PathGeometry  # the forward's, through __getattr__

    def __init__(self, forward: PathReference) -> None:
        self.forward = forward

    def __getattr__(self, name: str) -> object:
        """Geometry-only attributes (path, notes, end_warning, speed) are the forward's."""
        if name == "forward":  # not set yet (unpickling)
            raise AttributeError(name)
        return getattr(self.forward, name)

    def horizon(self, time: float, state: FloatArray, steps: int, step_time: float,
                progress: PathProgress = START, speed_cap: SpeedBound | None = None
                ) -> ReferenceHorizon:
        """The mirrored vehicle's horizon for the mirrored ``state``, mapped back.

        ``speed_cap`` bounds the rear axle's speed, which the mirrored vehicle shares.
        """
        state = np.asarray(state, dtype=float)
        mirrored_state = _turned(state, math.pi) if state.shape == (3,) else state
        answer = self.forward.horizon(time, mirrored_state, steps, step_time, progress,
                                      speed_cap)
        return replace(answer, states=_turned(answer.states, -math.pi), inputs=-answer.inputs,
                       direction=-1)

    def states_along(self, s: FloatArray) -> FloatArray:
        """Reference states ``(len(s), 3)`` (antenna position, vehicle heading) at arc lengths."""
        return _turned(self.forward.states_along(s), -math.pi)

    def state_at(self, times: FloatArray) -> FloatArray:
        """Where a robot reversing along the profile from t = 0 would be."""
        return _turned(self.forward.state_at(times), -math.pi)

    def cross_track_distance(self, points: FloatArray, within: float = math.inf
                             ) -> FloatArray:
        """Distance (m) of antenna positions ``(P, 2)`` to the segment."""
        return self.forward.cross_track_distance(points, within)


SegmentReference = PathReference | ReversedReference


class SegmentedReference:
    """A geometric path with cusps: its direction segments, the one tracked in the progress.

    Each horizon is the tracked segment's (``progress.segment``). Within ``cusp_tolerance``
    of the end of a segment that is not the last the horizon says ``cusp``: the segment's
    reference holds the robot at the cusp at rest, and the tracker moves on
    (:meth:`next_segment`) once the robot has stopped. The goal is only the last segment's end.
    """

    closed = False

    def __init__(self, segments: tuple[SegmentReference, ...], settings: PathSettings,
                 cusp_tolerance: float, notes: tuple[str, ...] = ()) -> None:
        if not segments:
            raise PathError("a path with cusps needs at least one segment")
        self.segments = segments
        self.directions = tuple(int(getattr(segment, "direction", 1)) for segment in segments)
        self.settings = settings
        self.cusp_tolerance = cusp_tolerance
        self.notes = notes
        self.end_warning = segments[-1].end_warning
        self.lengths = np.array([segment.path.length for segment in segments])

    def _index(self, progress: PathProgress) -> int:
        return min(max(progress.segment, 0), len(self.segments) - 1)

    def horizon(self, time: float, state: FloatArray, steps: int, step_time: float,
                progress: PathProgress = START, speed_cap: SpeedBound | None = None
                ) -> ReferenceHorizon:
        """The tracked segment's horizon; ``cusp`` once within ``cusp_tolerance`` of its end."""
        index = self._index(progress)
        answer = self.segments[index].horizon(time, state, steps, step_time, progress,
                                              speed_cap)
        kept = replace(answer.progress, segment=index)
        if index == len(self.segments) - 1:
            return replace(answer, progress=kept, direction=self.directions[index])
        near = (math.isfinite(answer.progress_m)
                and answer.progress_m >= self.lengths[index] - self.cusp_tolerance)
        # A segment's end is a cusp, not the goal; its reference holds the robot there.
        return replace(answer, progress=kept, direction=self.directions[index],
                       goal_reached=False, cusp=near and not answer.warning)

    def next_segment(self, progress: PathProgress) -> PathProgress:
        """The progress that starts the segment after ``progress``'s, from rest."""
        return PathProgress(segment=self._index(progress) + 1)

    def distance_to_goal(self, progress: PathProgress) -> float:
        """Arc length (m) still to drive: the rest of this segment and all after it."""
        index = self._index(progress)
        arc = progress.arc_m
        if arc is None:
            return math.nan
        rest = max(float(self.lengths[index]) - float(arc), 0.0)
        return rest + float(np.sum(self.lengths[index + 1:]))

    def state_at(self, times: FloatArray) -> FloatArray:
        """The first segment's reference states (a segmented path is judged by distance)."""
        return self.segments[0].state_at(times)

    def cross_track_distance(self, points: FloatArray, within: float = math.inf
                             ) -> FloatArray:
        """Distance (m) of antenna positions ``(P, 2)`` to the nearest segment."""
        nearest: FloatArray = np.min([segment.cross_track_distance(points, within)
                                      for segment in self.segments], axis=0)
        return nearest

    def cusp_points(self) -> FloatArray:
        """Antenna positions ``(C, 2)`` (m) of the cusps: the ends of all segments but the last."""
        return np.array([segment.states_along(np.array([length]))[0, :2] for segment, length
                         in zip(self.segments[:-1], self.lengths[:-1], strict=True)]
                        ).reshape(-1, 2)

    def goal_state(self) -> FloatArray:
        """The reference state (3,) at the end of the last segment: the pose to stop in."""
        goal: FloatArray = self.segments[-1].states_along(np.array([self.lengths[-1]]))[0]
        return goal

    def segment_to_continue(self, state: FloatArray, direction: int, current: int = 0) -> int:
        """The segment a robot at antenna ``state`` (3,) goes on in after a replan.

        The nearest segment driven in ``direction`` (+1 forward, -1 reverse: the robot's
        motion), else the nearest of all. The direction settles the places where segments
        meet: at a cusp the robot is on both. Segments of one direction within
        ``cusp_tolerance`` of the nearest are the same place (a shuttle forward, back and
        forward again over one line): of those, the one nearest in order to ``current``, the
        segment tracked before the replan.
        """
        point = np.asarray(state, dtype=float)[None, :2]
        distances = np.array([float(self.segment_distance(index, point)[0])
                              for index in range(len(self.segments))])
        along = [index for index, way in enumerate(self.directions) if way == direction]
        candidates = along or list(range(len(self.segments)))
        nearest = min(distances[index] for index in candidates)
        close = [index for index in candidates
                 if distances[index] <= nearest + self.cusp_tolerance]
        return min(close, key=lambda index: (abs(index - current), index))

    def segment_distance(self, index: int, points: FloatArray) -> FloatArray:
        """Distance (m) of antenna positions ``(P, 2)`` to segment ``index``."""
        return self.segments[index].cross_track_distance(points)


def segment_settings(settings: PathSettings, segment: DirectionSegment, last: bool
                     ) -> PathSettings:
    """The settings a segment's reference is built with.

    Reverse: the mirrored vehicle at ``reverse_speed_limit``. Not the last: its end is a
    cusp, reached when the robot stops there (the goal check of the segment's reference
    must not stop it ``goal_tolerance`` short).
    """
    if segment.direction < 0:
        settings = replace(settings, geometry=mirrored(settings.geometry),
                           speed_limit=settings.reverse_speed_limit)
    if not last:
        settings = replace(settings, goal_tolerance=0.0)
    return settings
