# SPDX-License-Identifier: Apache-2.0
"""References the MPC tracks: what the reference robot does over the next N steps.

A reference answers one question: given the time, the measured antenna state and the
progress so far, what are the reference states ``x_r`` (N+1, 3) and inputs ``u_r`` (N, 2)
over the horizon, and what is the progress now? It is a pure query: it keeps no memory
between calls, the caller keeps the :class:`PathProgress`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from mpc_tracker.control.arrays import FloatArray
from mpc_tracker.control.model import VehicleGeometry, constant_input_trajectory
from mpc_tracker.control.path_detours import drivable_path, undrivable_turn
from mpc_tracker.control.path_geometry import PathGeometry, build_geometry, heading_along
from mpc_tracker.control.path_progress import START, PathProgress, locate, ramped_positions
from mpc_tracker.control.path_search import PathSearch, distance_to_polyline
from mpc_tracker.control.path_values import PathPieces, arc_length_of_waypoints, profile_lookup
from mpc_tracker.control.path_waypoints import (
    CUSP_SPAN_M,
    DirectionSegment,
    PathError,
    check_waypoints,
    direction_segments,
    distinct_points,
    find_cusp,
    find_outlier,
    pose_headings,
)
from mpc_tracker.control.reference_inputs import secant_speed_steering
from mpc_tracker.control.speed_limit import SpeedBound
from mpc_tracker.control.speed_profile import curvature_speed_cap, ramp_speed, speed_profile
from mpc_tracker.params import with_defaults

if TYPE_CHECKING:
    from mpc_tracker.control.reversing import SegmentedReference, SegmentReference

__all__ = [
    "START",
    "PathError",
    "PathProgress",
    "PathReference",
    "PathSettings",
    "Reference",
    "ReferenceHorizon",
    "ReferenceRobot",
    "TimedPathReference",
    "path_reference",
]


# Direction letters (F, R) a path's note lists at most: a shuttle with 1,000 cusps gets the
# first and last ones, not a 1,001-letter line.
DIRECTIONS_SHOWN = 20


@dataclass(frozen=True, eq=False)
class ReferenceHorizon:
    """Reference over one horizon, plus what the reference knows about the situation."""

    states: FloatArray  # (N+1, 3) antenna states [x (m), y (m), phi (rad)]
    inputs: FloatArray  # (N, 2) inputs [v (m/s), alpha (rad)]
    progress_m: float = float("nan")  # arc length reached along a path
    goal_reached: bool = False
    warning: str = ""  # why the robot should not be driven (off path, cusp, bad path)
    progress: PathProgress = START  # to pass to the next horizon
    # Within cusp_tolerance of a cusp: stop there, then the next direction segment.
    cusp: bool = False
    direction: int = 1  # +1 forward (0 <= v), -1 reverse (v <= 0)

    def __eq__(self, other: object) -> bool:
        """Equal values: the same arrays and fields (a NaN progress equals a NaN)."""
        if not isinstance(other, ReferenceHorizon):
            return NotImplemented
        return (np.array_equal(self.states, other.states)
                and np.array_equal(self.inputs, other.inputs)
                and (self.progress_m == other.progress_m
                     or (math.isnan(self.progress_m) and math.isnan(other.progress_m)))
                and self.goal_reached == other.goal_reached and self.warning == other.warning
                and self.progress == other.progress and self.cusp == other.cusp
                and self.direction == other.direction)


class Reference(Protocol):
    """Anything that produces a horizon reference."""

    def horizon(
        self,
        time: float,
        state: FloatArray,
        steps: int,
        step_time: float,
        progress: PathProgress = START,
        speed_cap: SpeedBound | None = None,
    ) -> ReferenceHorizon:
        """Reference for ``steps`` steps of ``step_time`` seconds, starting at ``time``.

        ``progress`` is the previous horizon's :attr:`ReferenceHorizon.progress` (START for
        the first); ``speed_cap`` a speed limit over time (rear axle), None: none binds. Equal
        arguments give equal answers.
        """
        ...

    def state_at(self, times: FloatArray) -> FloatArray:
        """Reference antenna states ``(len(times), 3)`` for evaluating a run."""
        ...


@dataclass(frozen=True)
class ReferenceRobot:
    """The study's reference: a robot driven by a constant input from a known state."""

    initial_state: FloatArray  # (3,) x_r(0)
    control: FloatArray  # (2,) u_r = [v (m/s), alpha (rad)]
    geometry: VehicleGeometry

    def state_at(self, times: FloatArray) -> FloatArray:
        """Exact reference states at the given times (s)."""
        return constant_input_trajectory(self.initial_state, self.control, times, self.geometry)

    def horizon(
        self,
        time: float,
        state: FloatArray,
        steps: int,
        step_time: float,
        progress: PathProgress = START,
        speed_cap: SpeedBound | None = None,
    ) -> ReferenceHorizon:
        """The reference robot's next ``steps`` steps; state and progress do not matter.

        ``progress`` comes back unchanged: the reference robot's time says where it is, and
        a speed cap does not move it (the MPC's speed bound holds the robot back instead).
        """
        times = time + step_time * np.arange(steps + 1, dtype=float)
        inputs = np.empty((steps, 2))
        inputs[:] = self.control
        return ReferenceHorizon(states=self.state_at(times), inputs=inputs, progress=progress)


# -- references from paths ------------------------------------------------------------------


@dataclass(frozen=True)
class PathSettings:
    """What a path reference needs from the parameter schema."""

    geometry: VehicleGeometry
    path_speed: float  # m/s, antenna cruise speed
    speed_limit: float  # m/s, rear axle
    steering_limit: float  # rad
    steering_rate_limit: float  # rad/s
    lateral_acceleration_limit: float  # m/s^2
    path_acceleration_limit: float  # m/s^2
    path_deceleration_limit: float  # m/s^2
    speed_time_constant: float  # s of the speed loop the profile's braking and ramp allow for
    max_path_distance: float  # m
    goal_tolerance: float  # m
    path_resolution: float  # m
    path_smoothing: float  # m
    undrivable_turn: str  # follow a drivable curve nearby, or stop before the turn
    path_max_poses: int
    path_max_samples: int
    allow_reversing: bool  # drive reverse segments (else the path ends at a cusp)
    reverse_speed_limit: float  # m/s, rear axle, reversing
    cusp_tolerance: float  # m along the path before a cusp

    @classmethod
    def from_parameters(cls, values: Mapping[str, Any]) -> PathSettings:
        """From schema values (missing names take the schema defaults)."""
        merged = with_defaults(values)
        geometry = VehicleGeometry.from_parameters(merged)
        special = {"geometry", "undrivable_turn", "path_max_poses", "path_max_samples",
                   "allow_reversing"}
        names = [name for name in cls.__dataclass_fields__ if name not in special]
        return cls(geometry=geometry, undrivable_turn=str(merged["undrivable_turn"]),
                   path_max_poses=int(merged["path_max_poses"]),
                   path_max_samples=int(merged["path_max_samples"]),
                   allow_reversing=bool(merged["allow_reversing"]),
                   **{name: float(merged[name]) for name in names})


def _stopped(state: FloatArray, steps: int, **info: Any) -> ReferenceHorizon:
    """A horizon that holds ``state`` with zero speed (for warnings and the goal)."""
    held = np.where(np.isfinite(state), state, 0.0)
    return ReferenceHorizon(
        states=np.tile(held, (steps + 1, 1)), inputs=np.zeros((steps, 2)), **info
    )


class _PathBase:
    """Shared by geometric and timed path references: samples, heading, interpolation."""

    def __init__(
        self,
        path: PathGeometry,
        settings: PathSettings,
        cusp: tuple[float, float] | None,
        notes: tuple[str, ...],
    ) -> None:
        self.settings = settings
        self.cusp = cusp  # (x, y) where the path would need reversing, or None
        # Why the robot stops at the end of the path instead of reaching a goal ("" if it does).
        self.end_warning = ""
        kept_notes = list(notes)
        if cusp is not None:
            self.end_warning = (
                f"path needs reversing at ({cusp[0]:.2f}, {cusp[1]:.2f}) m, "
                f"s = {path.length:.2f} m; the robot drives forward only: stopped at the cusp"
            )
        cut = undrivable_turn(path, settings.geometry, settings.steering_limit)
        if cut is not None:
            index, radius, reach = cut
            x, y = path.xy[index]
            self.end_warning = (
                f"path turns with radius {radius:.2f} m after ({x:.2f}, {y:.2f}) m, "
                f"s = {path.s[index]:.2f} m; the antenna cannot turn tighter than {reach:.2f} m: "
                "stopped before the turn"
            )
            kept_notes.append(self.end_warning)
            if index < 1:
                raise PathError(
                    f"path turns with radius {radius:.3g} m at its start ({x:.4g}, {y:.4g}) m; "
                    f"the antenna cannot turn tighter than {reach:.3g} m: nothing to drive"
                )
            path = PathGeometry(path.s[: index + 1], path.xy[: index + 1],
                                path.tangent[: index + 1], path.curvature[: index + 1], False,
                                path.noise)
        self.path = path
        self.heading = heading_along(path, settings.geometry)
        steering = self.heading.steering
        infeasible = ~np.isfinite(steering) | (np.abs(steering) > settings.steering_limit)
        if np.any(infeasible):
            first = int(np.argmax(infeasible))
            kept_notes.append(
                f"path curvature {path.curvature[first]:.3f} 1/m at s = {path.s[first]:.1f} m "
                f"needs more than the steering limit; it will be cut"
            )
        limit = settings.steering_limit
        self._steering = np.clip(np.nan_to_num(steering, nan=0.0), -limit, limit)
        self.notes = tuple(kept_notes)
        # Per-path constants every horizon needs, computed once.
        self._pieces = PathPieces(path, self.heading.heading, self._steering)
        self._length = path.length
        # Heading gained per lap of a closed path (a lap's samples are unrolled onto the next).
        self._lap_turn = float(self.heading.heading[-1] - self.heading.heading[0])
        self._dense_xy: FloatArray | None = None

    @property
    def closed(self) -> bool:
        """Whether the path loops."""
        return self.path.closed

    def _rows(self, s: FloatArray) -> FloatArray:
        """Rows x, y, heading, steady steering ``(4, len(s))`` at arc lengths ``s``.

        Arc lengths of closed paths run on over laps: the heading gains a lap's turn per lap.
        """
        length = self._length
        if self.path.closed:
            laps = np.floor(s / length)
            rows = self._pieces(s - laps * length)
            rows[2] += laps * self._lap_turn
            return rows
        return self._pieces(np.minimum(np.maximum(s, 0.0), length))

    def _sample(self, s: FloatArray) -> tuple[FloatArray, FloatArray]:
        """States ``(len(s), 3)`` and steady steering at arc lengths ``s`` (laps unrolled)."""
        rows = self._rows(s)
        return np.ascontiguousarray(rows[:3].T), rows[3]

    def _horizon_at(self, s: FloatArray, step_time: float) -> tuple[FloatArray, FloatArray]:
        """Reference states at arc lengths ``s`` (N+1,) and the inputs between them."""
        x, y, phi, steady_steering = self._rows(s)
        speed, steering = secant_speed_steering(x, y, phi, step_time, self.settings.geometry,
                                                 steady_steering[:-1])
        limit = self.settings.steering_limit
        inputs = np.empty((len(speed), 2))
        np.minimum(np.maximum(speed, 0.0, out=speed), self.settings.speed_limit,
                   out=inputs[:, 0])
        np.minimum(np.maximum(steering, -limit, out=steering), limit, out=inputs[:, 1])
        states = np.empty((len(s), 3))
        states[:, 0], states[:, 1], states[:, 2] = x, y, phi
        return states, inputs

    def horizon(
        self,
        time: float,
        state: FloatArray,
        steps: int,
        step_time: float,
        progress: PathProgress = START,
        speed_cap: SpeedBound | None = None,
    ) -> ReferenceHorizon:
        """Reference over the next ``steps`` steps; never raises (a failure is a stop).

        ``progress`` is the previous horizon's :attr:`ReferenceHorizon.progress` (START for
        the first); the answer carries the progress to pass next time. ``speed_cap``: the
        stack's speed limit (rear axle) over time, None when it does not bind.
        """
        try:
            return self._horizon(float(time), np.asarray(state, dtype=float), steps, step_time,
                                 progress, speed_cap)
        except Exception as error:  # noqa: BLE001 - the control loop must get an answer
            return _stopped(np.zeros(3), steps, progress=progress,
                            warning=f"path reference failed: {type(error).__name__}: {error}")

    def _horizon(
        self, time: float, state: FloatArray, steps: int, step_time: float,
        progress: PathProgress, speed_cap: SpeedBound | None,
    ) -> ReferenceHorizon:
        raise NotImplementedError

    def cross_track_distance(self, points: FloatArray, within: float = math.inf
                             ) -> FloatArray:
        """Distance (m) of antenna positions ``(P, 2)`` to the path (nearest point anywhere).

        Measured to the path's curve densified four times between samples, so the chords do
        not add their sagitta (0.1 mm for 0.1 m samples on a 10 m radius) to the distance.
        With ``within`` (m) only the part of the path that can be that close is measured (a
        distance beyond it comes back as inf): on a 1 km path at 0.01 m the whole curve took
        1 s for a horizon's points, a swap of paths on the control thread.
        """
        points = np.atleast_2d(np.asarray(points, dtype=float))
        path = self.path
        count = 4 * (len(path.s) - 1) + 1
        if not math.isfinite(within) or not np.all(np.isfinite(points)):
            if self._dense_xy is None:
                s = np.linspace(0.0, path.length, count)
                self._dense_xy = np.ascontiguousarray(self._pieces(s)[:2].T)
            return distance_to_polyline(self._dense_xy, points)
        # A curve point within ``within`` of the points lies in their box grown by it, and
        # the samples on either side of it within one sample spacing more (arc >= chord).
        margin = within + float(np.max(np.diff(path.s), initial=0.0))
        low, high = points.min(axis=0) - margin, points.max(axis=0) + margin
        near = np.flatnonzero(np.all((path.xy >= low) & (path.xy <= high), axis=1))
        result = np.full(len(points), math.inf)
        if near.size == 0:
            return result
        dense = np.linspace(0.0, path.length, count)  # the whole curve's densified points
        breaks = np.flatnonzero(np.diff(near) > 1) + 1
        for run in np.split(near, breaks):  # each stretch of samples near the points
            first, last = max(int(run[0]) - 1, 0), min(int(run[-1]) + 1, len(path.s) - 1)
            lo = max(int(np.searchsorted(dense, path.s[first], "right")) - 1, 0)
            hi = int(np.searchsorted(dense, path.s[last], "left")) + 1
            xy = np.ascontiguousarray(self._pieces(dense[lo:hi])[:2].T)
            if len(xy) >= 2:
                result = np.minimum(result, distance_to_polyline(xy, points))
        return result


class PathReference(_PathBase):
    """A geometric path driven at a speed profile: the reference starts where the robot is.

    Each horizon starts at the robot's progress (the nearest point of the path, searched in
    a window around the :class:`PathProgress` passed in, so self-crossing paths never jump
    branches) and runs ahead at the profile speed, ramped up from rest at
    ``path_acceleration_limit`` after a start or a stop. Open paths end at rest (goal
    reached); closed paths loop.
    """

    CRAWL_SPEED = 0.2  # m/s, the least the profile slows to for curvature or steering rate

    def __init__(
        self,
        path: PathGeometry,
        settings: PathSettings,
        speeds: FloatArray | None = None,
        cusp: tuple[float, float] | None = None,
        notes: tuple[str, ...] = (),
    ) -> None:
        super().__init__(path, settings, cusp, notes)
        path = self.path
        heading = self.heading
        ratio = np.maximum(heading.speed_ratio, 1e-3)
        caps = [
            curvature_speed_cap(path.curvature, settings.lateral_acceleration_limit),
            settings.speed_limit / ratio,  # rear-axle speed within its limit
        ]
        # Steering changes no faster than the steering-rate limit allows (with a margin).
        steering_slope = np.abs(np.gradient(self._steering, path.s))
        with np.errstate(divide="ignore"):
            caps.append(np.where(steering_slope > 1e-9,
                                 0.8 * settings.steering_rate_limit / steering_slope, np.inf))
        # A floor keeps the reference moving through a kink (a polyline corner) at a crawl.
        caps = [np.maximum(cap, min(self.CRAWL_SPEED, settings.path_speed)) for cap in caps]
        if speeds is not None:
            caps.append(speeds)
        self.speed = speed_profile(
            path.s,
            settings.path_speed,
            np.min(np.vstack(caps), axis=0),
            settings.path_acceleration_limit,
            settings.path_deceleration_limit,
            closed=path.closed,
            speed_time_constant=settings.speed_time_constant,
        )
        self._closed = path.closed
        self._speed_at = self._speed_lookup()
        self._search = PathSearch(path, heading.heading)

    def _speed_lookup(self) -> Callable[[float], float]:
        """Profile speed (m/s) at an arc length (m); samples are uniform, so no search."""
        spacing = self._length / (len(self.path.s) - 1)
        return profile_lookup(self.speed, spacing, self._length, self._closed)

    def __getstate__(self) -> dict[str, Any]:
        """Pickled (a path built in another process) without the lookup, a closure."""
        state = self.__dict__.copy()
        del state["_speed_at"]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._speed_at = self._speed_lookup()

    def nearest(self, point: FloatArray, low: float, high: float) -> tuple[float, float]:
        """Nearest point of the path to ``point`` (2,) with arc length in [low, high] (m).

        Returns (arc length, distance); arc lengths of closed paths run on over laps.
        """
        return self._search.window(np.asarray(point, dtype=float), low, high)

    def tangent_at(self, s: FloatArray) -> FloatArray:
        """Direction of travel (rad) of the path at arc lengths ``s`` (laps unrolled)."""
        s = np.asarray(s, dtype=float)
        path = self.path
        if path.closed:
            laps = np.floor(s / path.length)
            turn = path.tangent[-1] - path.tangent[0]
            lapped: FloatArray = (np.interp(s - laps * path.length, path.s, path.tangent)
                                  + laps * turn)
            return lapped
        tangent: FloatArray = np.interp(np.clip(s, 0.0, path.length), path.s, path.tangent)
        return tangent

    def position_at(self, s: FloatArray) -> FloatArray:
        """Antenna positions ``(len(s), 2)`` of the path at arc lengths ``s``."""
        return self.states_along(s)[:, :2]

    def states_along(self, s: FloatArray) -> FloatArray:
        """Reference states ``(len(s), 3)`` (antenna position, vehicle heading) at arc lengths."""
        return self._sample(np.atleast_1d(np.asarray(s, dtype=float)))[0]

    def _horizon(
        self, time: float, state: FloatArray, steps: int, step_time: float,
        progress: PathProgress, speed_cap: SpeedBound | None,
    ) -> ReferenceHorizon:
        settings = self.settings
        if state.shape != (3,) or not np.isfinite(state).all():
            return _stopped(np.zeros(3), steps, progress_m=progress.progress_m,
                            progress=progress,
                            warning=f"robot state must be 3 finite numbers, got {state!r}")
        arc, distance = locate(self._search, progress, time, state[:2], float(state[2]),
                               settings.speed_limit, settings.max_path_distance)
        if distance > settings.max_path_distance:
            held = PathProgress(progress.arc_m, time, None)  # stopped: the ramp starts again
            warning = (f"robot is {distance:.2f} m from the path (max_path_distance "
                       f"{settings.max_path_distance:g} m): not driving")
            return _stopped(state, steps, progress_m=progress.progress_m, progress=held,
                            warning=warning)
        ramp_start = time if progress.ramp_start is None else progress.ramp_start
        reached = PathProgress(arc, time, ramp_start)
        length = self._length
        if not self.closed and arc >= length - settings.goal_tolerance:
            end_state, _ = self._sample(np.array([length]))
            if self.end_warning:
                return _stopped(end_state[0], steps, progress_m=arc, progress=reached,
                                warning=self.end_warning)
            return _stopped(end_state[0], steps, progress_m=arc, progress=reached,
                            goal_reached=True)
        caps = antenna_caps = None
        if speed_cap is not None:  # at each half step; as the antenna's speed at the robot
            caps = speed_cap.at_times(time + 0.5 * step_time * np.arange(2 * steps, dtype=float))
            antenna_caps = (caps / self._speed_ratio_at(arc)).tolist()
        s = np.array(ramped_positions(
            self._speed_at, arc, time, ramp_start, settings.path_acceleration_limit,
            None if self._closed else length, steps, step_time, antenna_caps,
            settings.speed_time_constant))
        states, inputs = self._horizon_at(s, step_time)
        if caps is not None:  # the secant speeds within it too
            np.minimum(inputs[:, 0], caps[::2], out=inputs[:, 0])
        return ReferenceHorizon(states=states, inputs=inputs, progress_m=arc, progress=reached)

    def _speed_ratio_at(self, arc: float) -> float:
        """Rear-axle speed per antenna speed, v/w, at arc length ``arc`` (m, laps unrolled)."""
        local = arc % self._length if self._closed else min(max(arc, 0.0), self._length)
        return max(float(np.interp(local, self.path.s, self.heading.speed_ratio)), 1e-3)

    def state_at(self, times: FloatArray) -> FloatArray:
        """Where a robot driving the profile exactly from the start at t = 0 would be."""
        times = np.asarray(times, dtype=float)
        s = np.zeros(len(times))
        position, clock, dt = 0.0, 0.0, 0.01
        rate, lag = self.settings.path_acceleration_limit, self.settings.speed_time_constant
        for i, target in enumerate(times):
            while clock < target - 1e-12:
                step = min(dt, target - clock)
                speed = min(self._speed_at(position), ramp_speed(clock, rate, lag))
                middle = position + 0.5 * step * speed
                speed = min(self._speed_at(middle), ramp_speed(clock + step / 2, rate, lag))
                position += step * speed
                if not self.closed:
                    position = min(position, self.path.length)
                clock += step
            s[i] = position
        return self._sample(s)[0]


class TimedPathReference(_PathBase):
    """A time-stamped path: track where the reference is at each time (the study's case).

    Stamps are on the clock ``horizon(time, ...)`` is called with. Before the first stamp the
    reference waits at the first pose; after the last it holds the last pose, and the goal is
    reached once the robot has come within ``goal_tolerance`` of the end along the path. The
    time alone says where the reference is: the progress passed in comes back unchanged.
    """

    def __init__(
        self,
        path: PathGeometry,
        settings: PathSettings,
        stamps: FloatArray,
        stamp_s: FloatArray,
        cusp: tuple[float, float] | None = None,
        notes: tuple[str, ...] = (),
    ) -> None:
        super().__init__(path, settings, cusp, notes)
        self.stamps = np.asarray(stamps, dtype=float)
        self.stamp_s = np.minimum(np.maximum.accumulate(np.asarray(stamp_s, dtype=float)),
                                  self.path.length)

    @property
    def end_time(self) -> float:
        """Stamp of the last pose (s)."""
        return float(self.stamps[-1])

    def _arc_at(self, times: FloatArray) -> FloatArray:
        arc: FloatArray = np.interp(times, self.stamps, self.stamp_s)
        return arc

    def state_at(self, times: FloatArray) -> FloatArray:
        """Reference antenna states ``(len(times), 3)`` at the given times (s)."""
        return self._sample(self._arc_at(np.asarray(times, dtype=float)))[0]

    def _horizon(
        self, time: float, state: FloatArray, steps: int, step_time: float,
        progress: PathProgress, speed_cap: SpeedBound | None,
    ) -> ReferenceHorizon:
        # The stamps say where the reference is: a speed cap does not move it (the MPC's
        # speed bound holds the robot back, behind the trajectory).
        return replace(self._timed_horizon(time, state, steps, step_time), progress=progress)

    def _timed_horizon(
        self, time: float, state: FloatArray, steps: int, step_time: float
    ) -> ReferenceHorizon:
        settings = self.settings
        s = self._arc_at(time + step_time * np.arange(steps + 1, dtype=float))
        if state.shape != (3,) or not np.all(np.isfinite(state)):
            return _stopped(np.zeros(3), steps, progress_m=float(s[0]),
                            warning=f"robot state must be 3 finite numbers, got {state!r}")
        states, inputs = self._horizon_at(s, step_time)
        distance = float(np.hypot(*(state[:2] - states[0, :2])))
        if distance > settings.max_path_distance:
            return _stopped(state, steps, progress_m=float(s[0]), warning=(
                f"robot is {distance:.2f} m from where the timed reference is now "
                f"(max_path_distance {settings.max_path_distance:g} m): not driving"))
        if time >= self.end_time or s[0] >= self.path.length - 1e-9:
            end = states[0]
            along = (state[0] - end[0]) * math.cos(end[2]) + (state[1] - end[1]) * math.sin(
                end[2])
            if along >= -settings.goal_tolerance:
                if self.end_warning:
                    return _stopped(end, steps, progress_m=float(s[0]), warning=self.end_warning)
                if time >= self.end_time:
                    return _stopped(end, steps, progress_m=float(s[0]), goal_reached=True)
        return ReferenceHorizon(states=states, inputs=inputs, progress_m=float(s[0]))


def path_reference(
    poses: FloatArray,
    stamps: FloatArray | None,
    values: Mapping[str, Any],
    speeds: FloatArray | None = None,
) -> PathReference | TimedPathReference | SegmentedReference:
    """The reference for a path of antenna poses, as a nav_msgs/Path carries them.

    ``poses`` (K, 3) are [x (m), y (m), yaw (rad)] with yaw NaN where unknown; ``stamps``
    (K,) in seconds or None; ``values`` the resolved parameters; ``speeds`` (K,) optional
    speed limits per pose (m/s, from a CSV). Strictly increasing stamps make a timed
    trajectory (:class:`TimedPathReference`), anything else a geometric path driven at a
    speed profile (:class:`PathReference`).

    The reference heading is not the pose yaw: it is the heading a forward-driving vehicle
    needs for its antenna to move along the path (see :func:`heading_along`). Known yaws
    only mark reverse segments; a grid planner's identity orientations are unknown yaws
    (:func:`~mpc_tracker.control.path_waypoints.pose_headings`). The path ends at its first
    cusp (where it would need reversing); the robot stops there with a warning. With
    ``allow_reversing`` a geometric path with cusps (or starting in reverse) becomes a
    :class:`~mpc_tracker.control.reversing.SegmentedReference` of its direction segments.

    Raises:
        PathError: empty path, one pose, all poses identical, NaN/Inf positions or stamps
            given but malformed, coordinates beyond 1e7 m (not a map position), or a lone
            pose far off its neighbours (a spike of more than 50 m). A path that is merely
            far from the robot is accepted; its horizons then warn and stop.
    """
    try:
        return _path_reference(poses, stamps, values, speeds)
    except PathError:
        raise
    except Exception as error:  # noqa: BLE001 - a path is data: refuse it, do not crash
        text = " ".join(str(error).split())
        raise PathError(f"path could not be built: {type(error).__name__}: {text[:200]}"
                        ) from error


def _path_reference(
    poses: FloatArray,
    stamps: FloatArray | None,
    values: Mapping[str, Any],
    speeds: FloatArray | None,
) -> PathReference | TimedPathReference | SegmentedReference:
    settings = PathSettings.from_parameters(values)
    poses = np.asarray(poses)
    if poses.ndim == 2 and len(poses) > settings.path_max_poses:
        raise PathError(f"path has {len(poses)} poses, more than path_max_poses "
                        f"{settings.path_max_poses}")
    try:
        poses = poses.astype(float)
    except (TypeError, ValueError) as error:
        raise PathError(f"poses must be numbers: {type(error).__name__}") from error
    if poses.ndim != 2 or poses.shape[1] not in (2, 3):
        raise PathError(f"poses must have shape (K, 3) [x, y, yaw], got {poses.shape}")
    xy = check_waypoints(poses[:, :2])
    yaw = pose_headings(poses[:, 2]) if poses.shape[1] == 3 else np.full(len(poses), np.nan)
    spike = find_outlier(xy)
    if spike is not None:
        raise PathError(
            f"pose {spike} at ({xy[spike, 0]:.4g}, {xy[spike, 1]:.4g}) m is far off its "
            "neighbours (a spike): refusing the path"
        )
    timed = False
    if stamps is not None:
        stamps = np.asarray(stamps, dtype=float)
        if stamps.shape != (len(poses),):
            raise PathError(f"stamps must have shape ({len(poses)},), got {stamps.shape}")
        timed = bool(np.all(np.isfinite(stamps)) and np.all(np.diff(stamps) > 0.0))
    keep = distinct_points(xy)
    notes: list[str] = []
    if settings.allow_reversing and not timed:
        segments = direction_segments(xy[keep], yaw[keep])
        if len(segments) > 1 or segments[0].direction < 0:
            return _segmented_reference(xy[keep], segments, settings,
                                        None if speeds is None else speeds[keep])
    cusp_index = find_cusp(xy[keep], yaw[keep])
    cusp = None
    if cusp_index is not None:
        cusp = (float(xy[keep[cusp_index], 0]), float(xy[keep[cusp_index], 1]))
        ends = "it ends there"
        if settings.allow_reversing and timed:
            ends = ("a timed trajectory is driven forward only (allow_reversing drives "
                    "paths without increasing stamps): it ends there")
        notes.append(f"path needs reversing at pose {int(keep[cusp_index])}; {ends}")
        last_pose = int(keep[cusp_index])
        if cusp_index < 1:
            raise PathError("path starts by reversing: the robot drives forward only")
        xy, yaw = xy[: last_pose + 1], yaw[: last_pose + 1]
        stamps = stamps[: last_pose + 1] if stamps is not None else None
        speeds = speeds[: last_pose + 1] if speeds is not None else None
        check_waypoints(xy)
    if timed:
        assert stamps is not None  # a timed path has stamps
        path = build_geometry(xy, settings.path_resolution, settings.path_smoothing,
                              closed=False, condition=True,
                              max_samples=settings.path_max_samples)
        path = _drivable(path, settings, notes)
        stamp_s = arc_length_of_waypoints(xy, path)
        return TimedPathReference(path, settings, stamps, stamp_s, cusp, tuple(notes))
    path = build_geometry(xy, settings.path_resolution, settings.path_smoothing,
                          closed=False if cusp is not None else None, condition=True,
                          max_samples=settings.path_max_samples)
    path = _drivable(path, settings, notes)
    speed_caps = None
    if speeds is not None:
        speeds = np.asarray(speeds, dtype=float)
        if speeds.shape != (len(xy),) or not np.all(np.isfinite(speeds)) or np.any(speeds < 0):
            raise PathError("path speeds must be one finite, non-negative number per pose")
        speed_caps = np.interp(path.s, arc_length_of_waypoints(xy, path), speeds)
    return PathReference(path, settings, speed_caps, cusp, tuple(notes))


def _segmented_reference(
    xy: FloatArray, segments: tuple[DirectionSegment, ...], settings: PathSettings,
    speeds: FloatArray | None,
) -> SegmentedReference:
    """One reference per direction segment of distinct waypoints ``xy`` (allow_reversing).

    Refused in one line: reversing with reverse_speed_limit 0, or a segment too short to
    stop and start on (shorter than twice cusp_tolerance or the cusp test's span).
    """
    # reversing builds on this module's references; it is imported here, not at the top.
    from mpc_tracker.control.reversing import (
        ReversedReference,
        SegmentedReference,
        segment_settings,
    )

    if settings.reverse_speed_limit <= 0.0 and any(seg.direction < 0 for seg in segments):
        first = next(seg for seg in segments if seg.direction < 0)
        x, y = xy[first.first]
        raise PathError(f"path needs reversing at ({x:.2f}, {y:.2f}) m but "
                        "reverse_speed_limit is 0: refusing the path")
    shortest = max(2.0 * settings.cusp_tolerance, CUSP_SPAN_M)
    built: list[SegmentReference] = []
    notes: list[str] = []
    for number, segment in enumerate(segments):
        points = xy[segment.first: segment.last + 1]
        length = float(np.sum(np.hypot(*np.diff(points, axis=0).T)))
        if length < shortest:
            kind = "reverse" if segment.direction < 0 else "forward"
            raise PathError(
                f"path segment {number} ({kind}, from pose {segment.first}) is {length:.3g} m "
                f"long, shorter than {shortest:.3g} m (2 x cusp_tolerance, at least "
                f"{CUSP_SPAN_M:g} m): cusps this close are jitter, not a manoeuvre; refusing")
        own = segment_settings(settings, segment, number == len(segments) - 1)
        path = build_geometry(points, own.path_resolution, own.path_smoothing, closed=False,
                              condition=True, max_samples=own.path_max_samples)
        path = _drivable(path, own, notes)
        caps = None
        if speeds is not None:
            part = np.asarray(speeds[segment.first: segment.last + 1], dtype=float)
            if not np.all(np.isfinite(part)) or np.any(part < 0):
                raise PathError("path speeds must be one finite, non-negative number per pose")
            caps = np.interp(path.s, arc_length_of_waypoints(points, path), part)
        reference = PathReference(path, own, caps, None, ())
        notes.extend(reference.notes)
        built.append(reference if segment.direction > 0 else ReversedReference(reference))
    directions = "".join("F" if segment.direction > 0 else "R" for segment in segments)
    if len(directions) > DIRECTIONS_SHOWN:  # a log line, not a page: the start and the end
        half = DIRECTIONS_SHOWN // 2
        directions = f"{directions[:half]}...{directions[-half:]}"
    notes.insert(0, f"{len(segments)} direction segments ({directions}), "
                    f"{len(segments) - 1} cusps")
    return SegmentedReference(tuple(built), settings, settings.cusp_tolerance, tuple(notes))


def _drivable(path: PathGeometry, settings: PathSettings, notes: list[str]) -> PathGeometry:
    """The path to drive: noisy waypoints reported, too-tight turns replaced when following."""
    if path.noise > 0.0:
        notes.append(f"waypoints jitter by about {path.noise:.3g} m: smoothed before use")
    if settings.undrivable_turn != "follow":
        return path
    drivable, detours = drivable_path(path, settings.geometry, settings.steering_limit)
    for detour in detours:
        notes.append(
            f"path turns with radius {detour.radius:.3g} m at s = {detour.s:.4g} m "
            f"({detour.x:.4g}, {detour.y:.4g}); the vehicle cannot drive it: following a "
            f"drivable curve up to {detour.deviation:.3g} m off the path there"
        )
    return drivable
