# SPDX-License-Identifier: Apache-2.0
"""Baseline path trackers to compare the MPC against: pure pursuit and Stanley, done right.

Both track the vehicle point their law is derived for, on the path that point must follow
when the antenna follows the antenna path: the rear-axle path is the antenna path shifted
back by the antenna offset (a, b) along the reference heading, and the front-axle path is
the rear-axle path moved the wheelbase forward along it. Pure pursuit steers the rear axle
to a point of the rear-axle path with the lookahead law of Nav2's regulated pure pursuit
(``lookahead = clamp(v * lookahead_time, min_lookahead, max_lookahead)``, the point
interpolated on the lookahead circle). Stanley steers the front wheels along the front-axle
path's tangent (the direction a front wheel rolls in) plus ``atan(k e / (v + softening))``
of the front axle's offset. On a circle both have no steady-state offset.

Both drive the speed of the same path reference as the MPC (its profile, ramp, goal and
warnings). Steering is clipped to the steering limit and moved no faster than the
steering-rate limit. Tuned gains per vehicle live in ``config/baselines.yaml``.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from mpc_tracker.control.model import wrap_angle
from mpc_tracker.control.mpc import MpcSettings
from mpc_tracker.control.path_progress import START, PathProgress
from mpc_tracker.control.path_search import nearest_segment
from mpc_tracker.control.reference import PathReference, ReferenceHorizon
from mpc_tracker.control.tracking_step import (
    STEERING_AT_CUSP,
    STEERING_AT_CUSP_MESSAGE,
    CuspProcedure,
    TrackingStep,
    steering_at_rest,
)

SAMPLE_SPACING = 0.05  # m of antenna arc between the samples of the axle paths


class _Baseline:
    """Speed from the path reference, steering from a geometric law (subclasses).

    On a path with cusps (a :class:`~mpc_tracker.control.reversing.SegmentedReference`) the
    law works on the tracked segment and the cusps go as for the MPC
    (:class:`~mpc_tracker.control.tracking_step.CuspProcedure`, on the commanded speed); a law
    that cannot reverse (``reverses`` false) stops at a reverse segment.
    """

    reverses = False

    def __init__(self, settings: MpcSettings, reference: PathReference) -> None:
        self.settings = settings
        self.reference = reference
        self.previous_command: np.ndarray | None = None
        self.progress: PathProgress = START  # along the reference, as MpcTracker keeps it
        self.cusp = CuspProcedure()

    @property
    def segment(self) -> Any:
        """The reference of the direction segment tracked (the whole path without cusps)."""
        segments = getattr(self.reference, "segments", None)
        if segments is None:
            return self.reference
        return segments[min(self.progress.segment, len(segments) - 1)]

    def start_from(self, command: np.ndarray | None) -> None:
        """Declare the input the vehicle applies now (the steering rate starts from it).

        Progress along the path is kept, as :meth:`MpcTracker.start_from` keeps it.
        """
        self.previous_command = None if command is None else np.asarray(command, dtype=float)

    def rear_axle(self, state: np.ndarray) -> np.ndarray:
        """Rear-axle centre (2,) of the antenna state (3,)."""
        return _rear_of(np.asarray(state, dtype=float)[None, :], self.settings)[0]

    def axle_path(self, low: float, high: float, forward: float = 0.0
                  ) -> tuple[np.ndarray, np.ndarray]:
        """Points (K, 2) of the axle path ``forward`` m ahead of the rear axle, and headings.

        Sampled at antenna arc lengths ``[low, high]`` (m): where that axle is when the
        antenna is at each point of its path with the reference heading.
        """
        count = max(int(math.ceil((high - low) / SAMPLE_SPACING)), 1) + 1
        s = np.linspace(low, high, count)
        segment = self.segment
        if not segment.closed:
            s = np.clip(s, 0.0, segment.path.length)
        states = segment.states_along(s)
        points = _rear_of(states, self.settings)
        if forward:
            points += forward * np.column_stack((np.cos(states[:, 2]), np.sin(states[:, 2])))
        return points, states[:, 2]

    def step(self, time: float, state: np.ndarray) -> TrackingStep:
        """Command for the measured antenna ``state`` (3,) at ``time`` (s)."""
        settings = self.settings
        state = np.asarray(state, dtype=float)
        horizon = self.reference.horizon(time, state, 2, settings.step_time, self.progress)
        steering_now = 0.0 if self.previous_command is None else float(self.previous_command[1])
        speed_now = 0.0 if self.previous_command is None else float(self.previous_command[0])
        horizon, switched = self.cusp.advance(
            self.reference, horizon, speed_now,
            lambda progress: self.reference.horizon(time, state, 2, settings.step_time,
                                                    progress),
            time)
        self.progress = horizon.progress
        if horizon.direction < 0 and not self.reverses:
            horizon = replace(horizon, warning=f"{type(self).__name__} drives forward only: "
                              "stopped at the reverse segment")
        if horizon.warning or horizon.goal_reached:
            status = "reference_warning" if horizon.warning else "goal_reached"
            return self._commit(time, 0.0, steering_now, horizon, status,
                                horizon.warning or "goal reached")
        speed = float(horizon.inputs[0, 0])
        limit = settings.steering_limit
        # the law's angle within the limit before anything turns to it, at rest as in motion
        steering = min(max(self.steering(state, horizon.progress_m, speed), -limit), limit)
        if self.cusp.steering_first(horizon, steering_now, steering):
            self.progress = replace(self.progress, ramp_start=None)  # the ramp waits
            command = steering_at_rest(np.array([0.0, steering_now]), steering,
                                       settings.steering_rate_limit, settings.step_time)
            return self._commit(time, 0.0, float(command[1]), horizon, STEERING_AT_CUSP,
                                switched or STEERING_AT_CUSP_MESSAGE)
        if self.previous_command is not None:
            turn = settings.steering_rate_limit * settings.step_time
            steering = min(max(steering, steering_now - turn), steering_now + turn)
        return self._commit(time, speed, steering, horizon, "solved", "")

    def steering(self, state: np.ndarray, progress: float, speed: float) -> float:
        """Steering angle (rad) of the law; ``progress`` is the antenna's arc length (m)."""
        raise NotImplementedError

    def _commit(self, time: float, speed: float, steering: float,
                horizon: ReferenceHorizon, status: str, message: str) -> TrackingStep:
        command = np.array([speed, steering])
        self.previous_command = command
        return TrackingStep(time, command, None, horizon, status, message)


def _rear_of(states: np.ndarray, settings: MpcSettings) -> np.ndarray:
    """Rear-axle centres (K, 2) of antenna states (K, 3)."""
    return np.column_stack(settings.geometry.rear_axle(states[:, 0], states[:, 1],
                                                       states[:, 2]))


def _nearest_on_polyline(points: np.ndarray, point: np.ndarray) -> tuple[int, float, float]:
    """Segment index, fraction along it and distance of the polyline point nearest ``point``."""
    return nearest_segment(points, point, 0, len(points) - 1)


class PurePursuit(_Baseline):
    """Pure pursuit of the rear axle on the rear-axle path, Nav2's lookahead law.

    ``lookahead = clamp(|v| * lookahead_time, min_lookahead, max_lookahead)`` (m) with ``v``
    the path reference's speed command; curvature ``2 y / d^2`` to the lookahead point at
    lateral offset ``y`` and distance ``d``; steering ``atan(L kappa)``. Reversing (as Nav2's
    RPP with allow_reversing), the lookahead point lies behind on the segment's rear-axle
    path and the same law holds: the arc tangent to the heading at the rear axle through
    that point has the same curvature, and the steering angle fixes the arc whichever way
    the car drives it.
    """

    reverses = True

    def __init__(self, settings: MpcSettings, reference: PathReference,
                 lookahead_time: float = 1.5, min_lookahead: float = 2.0,
                 max_lookahead: float = 20.0) -> None:
        super().__init__(settings, reference)
        self.lookahead_time = lookahead_time  # s
        self.min_lookahead = min_lookahead  # m
        self.max_lookahead = max_lookahead  # m

    def lookahead(self, speed: float) -> float:
        """Lookahead distance (m) at ``speed`` (m/s)."""
        return min(max(abs(speed) * self.lookahead_time, self.min_lookahead), self.max_lookahead)

    def steering(self, state: np.ndarray, progress: float, speed: float) -> float:
        """``atan(2 L y / d^2)`` towards the lookahead point of the rear-axle path."""
        rear = self.rear_axle(state)
        lookahead = self.lookahead(speed)
        offset = abs(self.settings.geometry.gps_offset_forward) + abs(
            self.settings.geometry.gps_offset_left)
        points, _ = self.axle_path(progress - offset - 2.0,
                                   progress + 2.0 * lookahead + offset + 2.0)
        index, _, _ = _nearest_on_polyline(points, rear)
        ahead = points[index:]
        distance = np.hypot(*(ahead - rear).T)
        beyond = np.nonzero(distance >= lookahead)[0]
        if beyond.size == 0:
            target = ahead[-1]
        elif beyond[0] == 0:
            target = ahead[0]
        else:
            target = _circle_crossing(ahead[beyond[0] - 1], ahead[beyond[0]], rear, lookahead)
        cos_phi, sin_phi = math.cos(state[2]), math.sin(state[2])
        dx, dy = target - rear
        lateral = -sin_phi * dx + cos_phi * dy
        distance2 = max(dx * dx + dy * dy, 1e-9)
        return math.atan(self.settings.geometry.wheelbase * 2.0 * lateral / distance2)


def _circle_crossing(inside: np.ndarray, outside: np.ndarray, centre: np.ndarray,
                     radius: float) -> np.ndarray:
    """Where the segment from ``inside`` to ``outside`` leaves the circle (Nav2's carrot)."""
    p, d = inside - centre, outside - inside
    a, b, c = d @ d, 2.0 * (p @ d), p @ p - radius * radius
    root = (-b + math.sqrt(max(b * b - 4.0 * a * c, 0.0))) / (2.0 * max(a, 1e-18))
    return inside + min(max(root, 0.0), 1.0) * d


class Stanley(_Baseline):
    """Stanley of the front axle on the front-axle path.

    ``delta = (path tangent - heading) - atan(k e / (v + softening))`` with ``e`` the front
    axle's offset left of the front-axle path and the tangent that path's own direction.
    """

    def __init__(self, settings: MpcSettings, reference: PathReference, gain: float = 1.0,
                 softening: float = 1.0) -> None:
        super().__init__(settings, reference)
        self.gain = gain  # 1/s
        self.softening = softening  # m/s

    def steering(self, state: np.ndarray, progress: float, speed: float) -> float:
        """Steer the front axle onto the front-axle path and along its tangent."""
        geometry = self.settings.geometry
        wheelbase = geometry.wheelbase
        heading = np.array([math.cos(state[2]), math.sin(state[2])])
        front = self.rear_axle(state) + wheelbase * heading
        reach = wheelbase + abs(geometry.gps_offset_forward) + abs(geometry.gps_offset_left)
        points, _ = self.axle_path(progress - reach - 2.0, progress + reach + 4.0,
                                   forward=wheelbase)
        index, fraction, _ = _nearest_on_polyline(points, front)
        # Tangent at the foot: vertex tangents (central differences) interpolated along the
        # segment, so the sampling of the path leaves no steady offset.
        gradient = np.gradient(points, axis=0)
        moving = np.hypot(*gradient.T) > 1e-12
        if not moving[index] or not moving[index + 1]:  # clipped samples at a path end
            moved = np.nonzero(moving)[0]
            index = int(moved[-1]) - 1 if moved.size > 1 else index
            fraction = 1.0
        angles = np.unwrap(np.arctan2(gradient[index:index + 2, 1], gradient[index:index + 2, 0]))
        tangent = float(angles[0] + fraction * (angles[1] - angles[0]))
        start, end = points[index], points[index + 1]
        segment = end - start
        foot = start + fraction * segment
        offset = front - foot
        left_error = -math.sin(tangent) * offset[0] + math.cos(tangent) * offset[1]
        heading_error = float(wrap_angle(tangent - state[2]))
        return heading_error - math.atan2(self.gain * left_error, speed + self.softening)


BASELINES = {"pure_pursuit": PurePursuit, "stanley": Stanley}
DEFAULT_KEY = "default"  # tuned gains for the parameters as given (no vehicle file)


def load_tuned(path: str | Path) -> dict[str, dict[str, dict[str, float]]]:
    """Tuned gains ``{controller: {vehicle key: {argument: value}}}`` from a YAML file.

    Raises:
        ValueError: unreadable file, an unknown controller or argument.
    """
    try:
        document = yaml.safe_load(Path(path).read_text()) or {}
    except (OSError, yaml.YAMLError) as error:
        raise ValueError(f"cannot read baseline gains {path}: {error}") from None
    tuned: dict[str, dict[str, dict[str, float]]] = {}
    for controller, by_vehicle in document.items():
        if controller not in BASELINES or not isinstance(by_vehicle, Mapping):
            raise ValueError(f"{path}: {controller!r} is not a baseline")
        arguments = list(inspect.signature(BASELINES[controller]).parameters)[2:]
        tuned[controller] = {}
        for key, gains in by_vehicle.items():
            unknown = set(gains or {}) - set(arguments)
            if unknown:
                raise ValueError(f"{path}: {controller} has no gains {sorted(unknown)}")
            tuned[controller][str(key)] = {k: float(v) for k, v in (gains or {}).items()}
    return tuned


def tuned_gains(tuned: Mapping[str, Mapping[str, Mapping[str, float]]], controller: str,
                vehicle_key: str) -> dict[str, Any]:
    """The gains of ``controller`` for ``vehicle_key`` (``vehicle_N`` or default)."""
    by_vehicle = tuned.get(controller, {})
    return dict(by_vehicle.get(vehicle_key, by_vehicle.get(DEFAULT_KEY, {})))
