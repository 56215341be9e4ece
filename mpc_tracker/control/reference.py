# SPDX-License-Identifier: Apache-2.0
"""References the MPC tracks: what the reference robot does over the next N steps.

A reference answers one question: given the time and the measured antenna state, what are
the reference states ``x_r`` (N+1, 3) and inputs ``u_r`` (N, 2) over the horizon?
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from mpc_tracker.control.model import VehicleGeometry, constant_input_trajectory
from mpc_tracker.control.path_geometry import (
    PathError,
    PathGeometry,
    build_geometry,
    check_waypoints,
    distance_to_polyline,
    distinct_points,
    find_cusp,
    find_outlier,
    heading_along,
    project,
    undrivable_turn,
)
from mpc_tracker.control.speed_profile import curvature_speed_cap, speed_profile
from mpc_tracker.params import defaults

__all__ = [
    "PathError",
    "PathReference",
    "PathSettings",
    "Reference",
    "ReferenceHorizon",
    "ReferenceRobot",
    "TimedPathReference",
    "load_path_csv",
    "path_reference",
]


@dataclass(frozen=True)
class ReferenceHorizon:
    """Reference over one horizon, plus what the reference knows about the situation."""

    states: np.ndarray  # (N+1, 3) antenna states [x (m), y (m), phi (rad)]
    inputs: np.ndarray  # (N, 2) inputs [v (m/s), alpha (rad)]
    progress_m: float = float("nan")  # arc length reached along a path
    goal_reached: bool = False
    warning: str = ""  # why the robot should not be driven (off path, cusp, bad path)


class Reference(Protocol):
    """Anything that produces a horizon reference."""

    def horizon(
        self, time: float, state: np.ndarray, steps: int, step_time: float
    ) -> ReferenceHorizon:
        """Reference for ``steps`` steps of ``step_time`` seconds, starting at ``time``."""
        ...

    def state_at(self, times: np.ndarray) -> np.ndarray:
        """Reference antenna states ``(len(times), 3)`` for evaluating a run."""
        ...


@dataclass(frozen=True)
class ReferenceRobot:
    """The study's reference: a robot driven by a constant input from a known state."""

    initial_state: np.ndarray  # (3,) x_r(0)
    control: np.ndarray  # (2,) u_r = [v (m/s), alpha (rad)]
    geometry: VehicleGeometry

    def state_at(self, times: np.ndarray) -> np.ndarray:
        """Exact reference states at the given times (s)."""
        return constant_input_trajectory(self.initial_state, self.control, times, self.geometry)

    def horizon(
        self, time: float, state: np.ndarray, steps: int, step_time: float
    ) -> ReferenceHorizon:
        """The reference robot's next ``steps`` steps; the measured state does not matter."""
        times = time + step_time * np.arange(steps + 1)
        inputs = np.empty((steps, 2))
        inputs[:] = self.control
        return ReferenceHorizon(states=self.state_at(times), inputs=inputs)


# -- references from paths ------------------------------------------------------------------


@dataclass(frozen=True)
class PathSettings:
    """What a path reference needs from the parameter schema."""

    geometry: VehicleGeometry
    path_speed: float = 2.0  # m/s, antenna cruise speed
    speed_limit: float = 2.0  # m/s, rear axle
    steering_limit: float = math.radians(30.0)  # rad
    steering_rate_limit: float = 1.0  # rad/s
    lateral_acceleration_limit: float = 2.0  # m/s^2
    path_acceleration_limit: float = 1.0  # m/s^2
    path_deceleration_limit: float = 1.0  # m/s^2
    max_path_distance: float = 5.0  # m
    goal_tolerance: float = 0.1  # m
    path_resolution: float = 0.1  # m
    path_smoothing: float = 0.0  # m

    @classmethod
    def from_parameters(cls, values: Mapping[str, Any]) -> PathSettings:
        """From schema values (missing names take the schema defaults)."""
        merged = {**defaults(), **values}
        geometry = VehicleGeometry(
            merged["wheelbase"], merged["gps_offset_forward"], merged["gps_offset_left"]
        )
        names = [name for name in cls.__dataclass_fields__ if name != "geometry"]
        return cls(geometry=geometry, **{name: float(merged[name]) for name in names})


def secant_inputs(
    states: np.ndarray,
    step_time: float,
    geometry: VehicleGeometry,
    fallback_steering: np.ndarray,
) -> np.ndarray:
    """Constant inputs ``(N, 2)`` that carry each antenna state to the next in ``step_time``.

    A constant input moves the rear axle along an arc of heading change ``dphi``; the chord
    between the rear-axle positions then has length ``2 r sin(dphi / 2)``. Inverting that
    gives the speed and steering of each step, so the MPC's model residual
    ``F(x_r,k, u_r,k) - x_r,k+1`` is only the (second-order) misalignment of the chord.
    Where the reference does not move the steering is ``fallback_steering`` (N,).
    """
    speed, steering = _secant_speed_steering(
        states[:, 0], states[:, 1], states[:, 2], step_time, geometry, fallback_steering)
    inputs = np.empty((len(speed), 2))
    inputs[:, 0], inputs[:, 1] = speed, steering
    return inputs


def _secant_speed_steering(
    x: np.ndarray,
    y: np.ndarray,
    phi: np.ndarray,
    step_time: float,
    geometry: VehicleGeometry,
    fallback_steering: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`secant_inputs` of states given as columns: speeds (N,) and steering (N,).

    Called every control step on ~10 rows, where each numpy call costs more than its
    arithmetic: one-dimensional columns, masked ufuncs (``where=``) instead of boolean-index
    copies, and differences by slicing (np.diff's own overhead is most of its cost here).
    """
    a, b, wheelbase = geometry.gps_offset_forward, geometry.gps_offset_left, geometry.wheelbase
    cos_phi, sin_phi = np.cos(phi), np.sin(phi)
    rear_x, rear_y = x - a * cos_phi, y - a * sin_phi
    if b != 0.0:  # an antenna off the centre line; the same sums, left out when b = 0
        rear_x += b * sin_phi
        rear_y -= b * cos_phi
    chord_x, chord_y = rear_x[1:] - rear_x[:-1], rear_y[1:] - rear_y[:-1]
    turn = phi[1:] - phi[:-1]
    half = 0.5 * turn
    mid = phi[:-1] + half
    # arc / chord = half / sin(half); 1 on a straight.
    ratio = np.divide(half, np.sin(half), out=np.ones(len(half)), where=np.abs(half) > 1e-9)
    arc = np.hypot(chord_x, chord_y) * ratio
    forward = chord_x * np.cos(mid) + chord_y * np.sin(mid) >= 0.0
    speed = np.where(forward, arc / step_time, 0.0)
    moving = arc > 1e-9
    steering = np.array(fallback_steering, dtype=float)  # a copy: the fallback is kept
    curvature = np.divide(wheelbase * turn, arc, out=np.zeros(len(arc)), where=moving)
    np.arctan(curvature, out=steering, where=moving)
    return speed, steering


class _PathPieces:
    """A path's samples as one polynomial per segment: a lookup is a search and Horner's rule.

    Between samples ``i`` and ``i + 1`` (``u`` from 0 to 1 across the segment) the position
    is the cubic Hermite curve through the samples with their unit tangents, so a curve is
    not cut by chords (a 0.1 m spacing on a 10 m radius would otherwise be off by 0.1 mm);
    heading and steady steering are linear. The coefficients are fitted once per path, so
    a horizon's lookup costs a handful of numpy calls whatever its length.
    """

    ROWS = ("x", "y", "heading", "steering")  # what a lookup returns, in this order

    def __init__(self, path: PathGeometry, heading: np.ndarray, steering: np.ndarray) -> None:
        width = np.diff(path.s)
        start, rise = path.xy[:-1].T, (path.xy[1:] - path.xy[:-1]).T
        unit_tangent = np.stack((np.cos(path.tangent), np.sin(path.tangent)))
        start_slope = width * unit_tangent[:, :-1]  # d(xy)/du at u = 0, (2, M-1)
        end_slope = width * unit_tangent[:, 1:]  # and at u = 1
        # coefficients[p, row, i] multiplies u**p on segment i: the Hermite basis by powers
        # of u. Segments last, so a lookup gathers contiguous rows.
        coefficients = np.zeros((4, len(self.ROWS), len(width)))
        coefficients[0, :2] = start
        coefficients[1, :2] = start_slope
        coefficients[2, :2] = 3.0 * rise - 2.0 * start_slope - end_slope
        coefficients[3, :2] = -2.0 * rise + start_slope + end_slope
        for row, values in ((2, heading), (3, steering)):
            coefficients[0, row] = values[:-1]
            coefficients[1, row] = values[1:] - values[:-1]
        self.coefficients = coefficients  # (4, 4, M-1) [power of u, row, segment]
        # Searching the interior knots gives the segment index already clamped to [0, M-2].
        self._interior_knots = path.s[1:-1]
        self._segment_start, self._segment_width = path.s[:-1], width

    def __call__(self, s: np.ndarray) -> np.ndarray:
        """Values ``(4, len(s))`` (:attr:`ROWS`) at arc lengths ``s`` (m) in [0, length].

        The search finds the segment that contains each ``s``, so ``u`` is in [0, 1] (to a
        rounding error) and needs no clipping.
        """
        segment = self._interior_knots.searchsorted(s, "right")
        u = (s - self._segment_start.take(segment)) / self._segment_width.take(segment)
        c0, c1, c2, c3 = self.coefficients.take(segment, axis=2)
        return c0 + u * (c1 + u * (c2 + u * c3))


def _stopped(state: np.ndarray, steps: int, **info: Any) -> ReferenceHorizon:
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
        notes = list(notes)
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
            notes.append(self.end_warning)
            path = PathGeometry(path.s[: index + 1], path.xy[: index + 1],
                                path.tangent[: index + 1], path.curvature[: index + 1], False)
        self.path = path
        self.heading = heading_along(path, settings.geometry)
        steering = self.heading.steering
        infeasible = ~np.isfinite(steering) | (np.abs(steering) > settings.steering_limit)
        if np.any(infeasible):
            first = int(np.argmax(infeasible))
            notes.append(
                f"path curvature {path.curvature[first]:.3f} 1/m at s = {path.s[first]:.1f} m "
                f"needs more than the steering limit; it will be cut"
            )
        limit = settings.steering_limit
        self._steering = np.clip(np.nan_to_num(steering, nan=0.0), -limit, limit)
        self.notes = tuple(notes)
        # Per-path constants every horizon needs, computed once.
        self._pieces = _PathPieces(path, self.heading.heading, self._steering)
        self._length = path.length
        # Heading gained per lap of a closed path (a lap's samples are unrolled onto the next).
        self._lap_turn = float(self.heading.heading[-1] - self.heading.heading[0])
        self._dense_xy: np.ndarray | None = None

    @property
    def closed(self) -> bool:
        """Whether the path loops."""
        return self.path.closed

    def _rows(self, s: np.ndarray) -> np.ndarray:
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

    def _sample(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """States ``(len(s), 3)`` and steady steering at arc lengths ``s`` (laps unrolled)."""
        rows = self._rows(s)
        return np.ascontiguousarray(rows[:3].T), rows[3]

    def _horizon_at(self, s: np.ndarray, step_time: float) -> tuple[np.ndarray, np.ndarray]:
        """Reference states at arc lengths ``s`` (N+1,) and the inputs between them."""
        x, y, phi, steady_steering = self._rows(s)
        speed, steering = _secant_speed_steering(x, y, phi, step_time, self.settings.geometry,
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
        self, time: float, state: np.ndarray, steps: int, step_time: float
    ) -> ReferenceHorizon:
        """Reference over the next ``steps`` steps; never raises (a failure is a stop)."""
        try:
            return self._horizon(float(time), np.asarray(state, dtype=float), steps, step_time)
        except Exception as error:  # noqa: BLE001 - the control loop must get an answer
            return _stopped(np.zeros(3), steps,
                            warning=f"path reference failed: {type(error).__name__}: {error}")

    def _horizon(
        self, time: float, state: np.ndarray, steps: int, step_time: float
    ) -> ReferenceHorizon:
        raise NotImplementedError

    def cross_track_distance(self, points: np.ndarray) -> np.ndarray:
        """Distance (m) of antenna positions ``(P, 2)`` to the path (nearest point anywhere).

        Measured to the path's curve densified four times between samples, so the chords do
        not add their sagitta (0.1 mm for 0.1 m samples on a 10 m radius) to the distance.
        """
        if self._dense_xy is None:
            path = self.path
            s = np.linspace(0.0, path.length, 4 * (len(path.s) - 1) + 1)
            self._dense_xy = np.ascontiguousarray(self._pieces(s)[:2].T)
        return distance_to_polyline(self._dense_xy, points)


class PathReference(_PathBase):
    """A geometric path driven at a speed profile: the reference starts where the robot is.

    Each horizon starts at the robot's progress (the nearest point of the path, searched in
    a window ahead of the previous progress so self-crossing paths never jump branches) and
    runs ahead at the profile speed, ramped up from rest at ``path_acceleration_limit``
    after a start or a stop. Open paths end at rest (goal reached); closed paths loop.
    """

    SEARCH_BEHIND_M = 1.0  # how far progress may go back (noise, a robot backing off)
    SEARCH_AHEAD_M = 2.0  # plus the distance drivable since the previous call
    CRAWL_SPEED = 0.2  # m/s, the least the profile slows to for curvature or steering rate

    def __init__(
        self,
        path: PathGeometry,
        settings: PathSettings,
        speeds: np.ndarray | None = None,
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
        )
        self._closed = path.closed
        self._segment_count = len(path.s) - 1
        self._spacing = self._length / self._segment_count
        # Profile speed (m/s) at an arc length (m); samples are uniform, so no search.
        self._speed_at = _profile_lookup(self.speed, self._spacing, self._length, path.closed)
        # The nearest-point search's segments: start, vector and squared length.
        self._segment_start = path.xy[:-1]
        self._segment = np.diff(path.xy, axis=0)
        self._segment_length_sq = np.maximum(
            np.einsum("ij,ij->i", self._segment, self._segment), 1e-18)
        # The same for the windowed search, as complex numbers x + iy (a window's arithmetic
        # then takes half the numpy calls). A closed path's copy holds two laps, so a window
        # across the start of the loop is a slice too.
        laps = 2 if path.closed else 1
        self._window_start = np.tile(self._segment_start @ [1.0, 1.0j], laps)
        self._window_vector = np.tile(self._segment @ [1.0, 1.0j], laps)
        self._window_vector_conj = self._window_vector.conj()
        self._window_length_sq = np.tile(self._segment_length_sq, laps)
        self.reset()

    def reset(self) -> None:
        """Forget progress: the next horizon searches the whole path and ramps up from rest."""
        self._progress: float | None = None  # unrolled arc length (m), laps included
        self._last_time: float | None = None
        self._ramp_start: float | None = None

    @property
    def progress_m(self) -> float:
        """Arc length reached (m), laps included; NaN before the first horizon."""
        return math.nan if self._progress is None else self._progress

    def _search(self, point: np.ndarray, heading: float, low: float, high: float
                ) -> tuple[float, float]:
        """Nearest foot within unrolled arc lengths [low, high]: (arc length, distance)."""
        segments, step = self._segment_count, self._spacing
        first = int(math.floor(low / step))
        last = int(math.ceil(high / step))
        window: slice | np.ndarray
        if not self._closed:
            first, last = max(first, 0), min(max(last, first + 1), segments)
            window = slice(first, last)
        else:
            begin = first % segments  # unrolled segment k is segment k % segments
            end = begin + last - first
            if end <= 2 * segments:
                window = slice(begin, end)
            else:  # a window longer than a lap (a long pause between calls)
                window = np.arange(first, last) % segments
        vector = self._window_vector[window]
        to_point = complex(point[0], point[1]) - self._window_start[window]
        # Re(to_point * conj(vector)) is the dot product of the two.
        fraction = (to_point * self._window_vector_conj[window]).real
        fraction /= self._window_length_sq[window]
        np.minimum(np.maximum(fraction, 0.0, out=fraction), 1.0, out=fraction)
        distance = np.abs(to_point - fraction * vector)
        best = int(distance.argmin())
        if not self._closed:
            segment = first + best
            arc_start, arc_end = self.path.s[segment], self.path.s[segment + 1]
        else:
            arc_start, arc_end = first * step + step * best, first * step + step * (best + 1)
        arc = arc_start + fraction[best] * (arc_end - arc_start)
        return float(arc), float(distance[best])

    def nearest(self, point: np.ndarray, low: float, high: float) -> tuple[float, float]:
        """Nearest point of the path to ``point`` (2,) with arc length in [low, high] (m).

        Returns (arc length, distance); arc lengths of closed paths run on over laps.
        """
        return self._search(np.asarray(point, dtype=float), 0.0, low, high)

    def tangent_at(self, s: np.ndarray) -> np.ndarray:
        """Direction of travel (rad) of the path at arc lengths ``s`` (laps unrolled)."""
        s = np.asarray(s, dtype=float)
        path = self.path
        if path.closed:
            laps = np.floor(s / path.length)
            turn = path.tangent[-1] - path.tangent[0]
            return np.interp(s - laps * path.length, path.s, path.tangent) + laps * turn
        return np.interp(np.clip(s, 0.0, path.length), path.s, path.tangent)

    def position_at(self, s: np.ndarray) -> np.ndarray:
        """Antenna positions ``(len(s), 2)`` of the path at arc lengths ``s``."""
        return self.states_along(s)[:, :2]

    def states_along(self, s: np.ndarray) -> np.ndarray:
        """Reference states ``(len(s), 3)`` (antenna position, vehicle heading) at arc lengths."""
        return self._sample(np.atleast_1d(np.asarray(s, dtype=float)))[0]

    def _global_search(self, point: np.ndarray, heading: float) -> tuple[float, float]:
        """Nearest point of the whole path, preferring where the path heads like the robot."""
        path = self.path
        start, direction = self._segment_start, self._segment
        length_sq = self._segment_length_sq
        fraction = np.clip(np.einsum("ij,ij->i", point - start, direction) / length_sq, 0, 1)
        distance = np.hypot(*(point - start - fraction[:, None] * direction).T)
        aligned = np.cos(self.heading.heading[:-1] - heading) > 0.0
        penalised = distance + np.where(aligned, 0.0, self.settings.max_path_distance)
        best = int(np.argmin(penalised))
        arc = float(path.s[best] + fraction[best] * (path.s[best + 1] - path.s[best]))
        if path.closed and arc >= path.length - self.SEARCH_BEHIND_M:
            arc -= path.length  # just before the start of a loop: the lap has not begun
        return arc, float(distance[best])

    def _locate(self, time: float, state: np.ndarray) -> tuple[float, float]:
        point, heading = state[:2], float(state[2])
        if self._progress is None:
            return self._global_search(point, heading)
        elapsed = 0.0 if self._last_time is None else max(time - self._last_time, 0.0)
        reach = self.SEARCH_AHEAD_M + 1.5 * self.settings.speed_limit * elapsed
        low, high = self._progress - self.SEARCH_BEHIND_M, self._progress + reach
        arc, distance = self._search(point, heading, low, high)
        if distance > self.settings.max_path_distance:
            # Far from where it was: only a robot moved elsewhere gets here; look everywhere.
            found, found_distance = self._global_search(point, heading)
            if found_distance <= self.settings.max_path_distance:
                laps = math.floor(self._progress / self.path.length) if self.closed else 0
                return found + laps * self.path.length, found_distance
        return arc, distance

    def _horizon(
        self, time: float, state: np.ndarray, steps: int, step_time: float
    ) -> ReferenceHorizon:
        settings = self.settings
        if state.shape != (3,) or not np.isfinite(state).all():
            return _stopped(np.zeros(3), steps, progress_m=self.progress_m,
                            warning=f"robot state must be 3 finite numbers, got {state!r}")
        arc, distance = self._locate(time, state)
        if distance > settings.max_path_distance:
            self._ramp_start = None
            self._last_time = time
            return _stopped(state, steps, progress_m=self.progress_m, warning=(
                f"robot is {distance:.2f} m from the path (max_path_distance "
                f"{settings.max_path_distance:g} m): not driving"))
        self._progress, self._last_time = arc, time
        if self._ramp_start is None:
            self._ramp_start = time
        length = self._length
        if not self.closed and arc >= length - settings.goal_tolerance:
            end_state, _ = self._sample(np.array([length]))
            if self.end_warning:
                return _stopped(end_state[0], steps, progress_m=arc, warning=self.end_warning)
            return _stopped(end_state[0], steps, progress_m=arc, goal_reached=True)
        s = np.array(self._advance(arc, time, steps, step_time))
        states, inputs = self._horizon_at(s, step_time)
        return ReferenceHorizon(states=states, inputs=inputs, progress_m=arc)

    def _advance(self, arc: float, time: float, steps: int, step_time: float) -> list[float]:
        """Arc lengths (m) of the horizon's ``steps + 1`` states from ``arc`` at ``time``.

        Each step is the midpoint rule through the profile speed, which is capped by the ramp
        from rest (``path_acceleration_limit`` since the ramp began). Plain floats and
        comparisons instead of min(): the loop does two profile look-ups per step.
        """
        ramp_rate, ramp_start = self.settings.path_acceleration_limit, self._ramp_start
        speed_at, clamp, length = self._speed_at, not self._closed, self._length
        position, positions = arc, [arc]
        for k in range(steps):
            elapsed = time + k * step_time - ramp_start
            speed = speed_at(position)
            ramp_speed = ramp_rate * elapsed
            if ramp_speed < speed:
                speed = ramp_speed
            middle = position + 0.5 * step_time * speed
            speed = speed_at(middle)
            ramp_speed = ramp_rate * (elapsed + 0.5 * step_time)
            if ramp_speed < speed:
                speed = ramp_speed
            position += step_time * speed
            if clamp and position > length:
                position = length
            positions.append(position)
        return positions

    def state_at(self, times: np.ndarray) -> np.ndarray:
        """Where a robot driving the profile exactly from the start at t = 0 would be."""
        times = np.asarray(times, dtype=float)
        s = np.zeros(len(times))
        position, clock, dt = 0.0, 0.0, 0.01
        ramp = self.settings.path_acceleration_limit
        for i, target in enumerate(times):
            while clock < target - 1e-12:
                step = min(dt, target - clock)
                speed = min(self._speed_at(position), ramp * clock)
                middle = position + 0.5 * step * speed
                speed = min(self._speed_at(middle), ramp * (clock + step / 2))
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
    reached once the robot has come within ``goal_tolerance`` of the end along the path.
    """

    def __init__(
        self,
        path: PathGeometry,
        settings: PathSettings,
        stamps: np.ndarray,
        stamp_s: np.ndarray,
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

    def _arc_at(self, times: np.ndarray) -> np.ndarray:
        return np.interp(times, self.stamps, self.stamp_s)

    def state_at(self, times: np.ndarray) -> np.ndarray:
        """Reference antenna states ``(len(times), 3)`` at the given times (s)."""
        return self._sample(self._arc_at(np.asarray(times, dtype=float)))[0]

    def _horizon(
        self, time: float, state: np.ndarray, steps: int, step_time: float
    ) -> ReferenceHorizon:
        settings = self.settings
        s = self._arc_at(time + step_time * np.arange(steps + 1))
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
    poses: np.ndarray,
    stamps: np.ndarray | None,
    values: Mapping[str, Any],
    speeds: np.ndarray | None = None,
) -> PathReference | TimedPathReference:
    """The reference for a path of antenna poses, as a nav_msgs/Path carries them.

    ``poses`` (K, 3) are [x (m), y (m), yaw (rad)] with yaw NaN where unknown; ``stamps``
    (K,) in seconds or None; ``values`` the resolved parameters; ``speeds`` (K,) optional
    speed limits per pose (m/s, from a CSV). Strictly increasing stamps make a timed
    trajectory (:class:`TimedPathReference`), anything else a geometric path driven at a
    speed profile (:class:`PathReference`).

    The reference heading is not the pose yaw: it is the heading a forward-driving vehicle
    needs for its antenna to move along the path (see :func:`heading_along`). Known yaws
    only mark reverse segments. The path ends at its first cusp (where it would need
    reversing); the robot stops there with a warning.

    Raises:
        PathError: empty path, one pose, all poses identical, NaN/Inf positions or stamps
            given but malformed, coordinates beyond 1e7 m (not a map position), or a lone
            pose far off its neighbours (a spike of more than 50 m). A path that is merely
            far from the robot is accepted; its horizons then warn and stop.
    """
    settings = PathSettings.from_parameters(values)
    poses = np.asarray(poses, dtype=float)
    if poses.ndim != 2 or poses.shape[1] not in (2, 3):
        raise PathError(f"poses must have shape (K, 3) [x, y, yaw], got {poses.shape}")
    xy = check_waypoints(poses[:, :2])
    yaw = poses[:, 2] if poses.shape[1] == 3 else np.full(len(poses), np.nan)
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
    cusp_index = find_cusp(xy[keep], yaw[keep])
    cusp = None
    if cusp_index is not None:
        cusp = (float(xy[keep[cusp_index], 0]), float(xy[keep[cusp_index], 1]))
        notes.append(f"path needs reversing at pose {int(keep[cusp_index])}; it ends there")
        last_pose = int(keep[cusp_index])
        if cusp_index < 1:
            raise PathError("path starts by reversing: the robot drives forward only")
        xy, yaw = xy[: last_pose + 1], yaw[: last_pose + 1]
        stamps = stamps[: last_pose + 1] if stamps is not None else None
        speeds = speeds[: last_pose + 1] if speeds is not None else None
        check_waypoints(xy)
    if timed:
        path = build_geometry(xy, settings.path_resolution, settings.path_smoothing, closed=False)
        stamp_s = _arc_length_of_waypoints(xy, path)
        return TimedPathReference(path, settings, stamps, stamp_s, cusp, tuple(notes))
    path = build_geometry(xy, settings.path_resolution, settings.path_smoothing,
                          closed=False if cusp is not None else None)
    speed_caps = None
    if speeds is not None:
        speeds = np.asarray(speeds, dtype=float)
        if speeds.shape != (len(xy),) or not np.all(np.isfinite(speeds)) or np.any(speeds < 0):
            raise PathError("path speeds must be one finite, non-negative number per pose")
        speed_caps = np.interp(path.s, _arc_length_of_waypoints(xy, path), speeds)
    return PathReference(path, settings, speed_caps, cusp, tuple(notes))


def _profile_lookup(
    speed: np.ndarray, spacing: float, length: float, closed: bool
) -> Callable[[float], float]:
    """Speed (m/s) at an arc length (m) from a profile ``speed`` sampled every ``spacing`` m.

    A closure over Python floats and lists: it runs twice per horizon step, where numpy
    scalars and attribute look-ups would cost several times its arithmetic.
    """
    speeds = speed.tolist()
    rises = np.diff(speed).tolist()  # from each sample to the next
    last = len(rises) - 1  # the last segment

    def speed_at(s: float) -> float:
        local = s % length if closed else min(max(s, 0.0), length)
        position = local / spacing
        index = int(position)
        if index > last:
            index = last
        return speeds[index] + (position - index) * rises[index]

    return speed_at


def _arc_length_of_waypoints(xy: np.ndarray, path: PathGeometry) -> np.ndarray:
    """Arc length (m) along ``path`` of each waypoint (nearest foot, searched in order)."""
    result = np.empty(len(xy))
    segment = 0
    last = len(path.s) - 1
    for i, point in enumerate(xy):
        window_end = min(segment + 400, last)
        arc, _, segment = project(path.xy, path.s, point, segment, max(window_end, segment + 1))
        result[i] = arc
    return np.maximum.accumulate(result)


def load_path_csv(path: str | Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Waypoints from a CSV file of ``x,y[,speed]`` rows (m, m/s).

    A first line that is not numbers is a header; blank lines and ``#`` comments are
    skipped. Returns poses ``(K, 3)`` with unknown yaw (NaN) and the speeds ``(K,)`` or None.

    Raises:
        PathError: the file cannot be read, a row is not 2 or 3 numbers, or only some rows
            have a speed. The message names the file and line.
    """
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except OSError as error:
        raise PathError(f"cannot read path file {path}: {error.strerror}") from None
    except UnicodeDecodeError:
        raise PathError(f"path file {path} is not text") from None
    rows: list[list[float]] = []
    for number, line in enumerate(lines, start=1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        fields = [field.strip() for field in text.split(",")]
        try:
            values = [float(field) for field in fields]
        except ValueError:
            if not rows and number == _first_content_line(lines):
                continue  # header
            raise PathError(f"{path}:{number}: expected numbers x,y[,speed], got {text!r}"
                            ) from None
        if len(values) not in (2, 3):
            raise PathError(f"{path}:{number}: expected x,y[,speed], got {len(values)} fields")
        if rows and len(values) != len(rows[0]):
            raise PathError(f"{path}:{number}: every row needs the same columns as the first")
        rows.append(values)
    if not rows:
        raise PathError(f"path file {path} has no waypoints")
    table = np.asarray(rows, dtype=float)
    poses = np.column_stack((table[:, :2], np.full(len(table), np.nan)))
    return poses, (table[:, 2].copy() if table.shape[1] == 3 else None)


def _first_content_line(lines: list[str]) -> int:
    for number, line in enumerate(lines, start=1):
        if line.split("#", 1)[0].strip():
            return number
    return 0
