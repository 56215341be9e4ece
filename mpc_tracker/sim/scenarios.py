# SPDX-License-Identifier: Apache-2.0
"""Named scenarios: the study's three runs and the standard tracks."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mpc_tracker.control.model import VehicleGeometry
from mpc_tracker.control.path_io import load_path_csv
from mpc_tracker.control.reference import PathError, ReferenceRobot


@dataclass(frozen=True)
class StudyRun:
    """One run of the study's Table of simulations (angles in radians, as printed)."""

    reference_initial_state: tuple[float, float, float]
    reference_input: tuple[float, float]
    initial_state: tuple[float, float, float]
    duration: float = 60.0

    def reference(self, geometry: VehicleGeometry) -> ReferenceRobot:
        """The reference robot of this run for the given antenna geometry."""
        return ReferenceRobot(
            np.array(self.reference_initial_state, dtype=float),
            np.array(self.reference_input, dtype=float),
            geometry,
        )


STUDY_RUNS: dict[str, StudyRun] = {
    "study1": StudyRun((0.0, 0.0, 0.0), (0.5, 0.0), (0.0, 0.0, 0.0)),
    "study2": StudyRun((0.0, 0.0, 10.0), (0.5, math.pi / 12.0), (0.0, 0.0, 10.0)),
    "study3": StudyRun((-1.0, -1.0, 5.0), (0.5, math.pi / 9.0), (0.0, 0.0, 5.0)),
}


# -- standard tracks --------------------------------------------------------------------------


@dataclass(frozen=True)
class Track:
    """A path to follow: antenna waypoints, optional per-waypoint speed limits (m/s)."""

    name: str
    poses: np.ndarray  # (K, 3) [x (m), y (m), yaw (rad, NaN: unknown)]
    speeds: np.ndarray | None = None  # (K,) m/s
    description: str = ""


def _waypoints(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.stack((x, y, np.full(len(x), np.nan)), axis=1)


def circle_track(radius: float = 10.0, spacing: float = 0.1) -> np.ndarray:
    """Counter-clockwise circle from the origin heading east (centre (0, radius))."""
    count = max(int(round(2.0 * math.pi * radius / spacing)), 8)
    angle = 2.0 * math.pi * np.arange(count) / count
    return _waypoints(radius * np.sin(angle), radius * (1.0 - np.cos(angle)))


def figure_eight_track(half_width: float = 20.0, spacing: float = 0.1) -> np.ndarray:
    """Lissajous figure eight ``(w sin t, w/2 sin 2t)``: crosses itself at the origin at 90 deg.

    The radius is ``w`` at the tips of the lobes (20 m), but tightest just before and after
    them: 0.209 w (4.18 m) at about (+-0.78 w, +-0.49 w), i.e. (+-15.7, +-9.7) m.
    """
    count = max(int(round(6.1 * half_width / spacing)), 16)
    t = 2.0 * math.pi * np.arange(count) / count
    return _waypoints(half_width * np.sin(t), 0.5 * half_width * np.sin(2.0 * t))


def _shift(x: np.ndarray, start: float, length: float, offset: float) -> np.ndarray:
    """Lateral offset ramp with zero curvature at both ends: ``h (u - sin(2 pi u) / 2 pi)``."""
    u = np.clip((x - start) / length, 0.0, 1.0)
    return offset * (u - np.sin(2.0 * math.pi * u) / (2.0 * math.pi))


def lane_change_track(spacing: float = 0.1) -> np.ndarray:
    """Double lane change: 15 m straight, 3.5 m to the left over 30 m, 25 m, back over 25 m, 15 m.

    Curvature-continuous shifts (largest curvature 0.035 1/m), after ISO 3888's layout.
    """
    x = np.arange(0.0, 110.0 + 1e-9, spacing)
    y = _shift(x, 15.0, 30.0, 3.5) - _shift(x, 70.0, 25.0, 3.5)
    return _waypoints(x, y)


def s_curve_track(spacing: float = 0.1) -> np.ndarray:
    """An S: 10 m straight, 10 m to the left over 40 m, 10 m straight (curvature <= 0.04 1/m)."""
    x = np.arange(0.0, 60.0 + 1e-9, spacing)
    return _waypoints(x, _shift(x, 10.0, 40.0, 10.0))


SWITCHBACK_WAYPOINTS = ((0.0, 0.0), (60.0, 0.0), (125.0, 50.0), (50.0, 65.0), (75.0, 30.0),
                        (30.0, 50.0), (-10.0, -20.0))


def switchback_track(spacing: float = 0.1) -> np.ndarray:
    """The course of many Python MPC demos: a natural cubic spline through seven waypoints.

    Each coordinate is a natural cubic spline over the cumulative chord length, as in
    PythonRobotics' ``cubic_spline_planner``; sampled every ``spacing`` metres of chord.
    """
    from scipy.interpolate import CubicSpline

    points = np.asarray(SWITCHBACK_WAYPOINTS)
    chord = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))))
    spline = CubicSpline(chord, points, bc_type="natural")
    u = np.linspace(0.0, chord[-1], int(math.ceil(chord[-1] / spacing)) + 1)
    xy = spline(u)
    return _waypoints(xy[:, 0], xy[:, 1])


TRACKS = {
    "circle": circle_track,
    "figure_eight": figure_eight_track,
    "lane_change": lane_change_track,
    "s_curve": s_curve_track,
    "switchback": switchback_track,
}

FILE_PREFIX = "file:"


def is_track(name: str) -> bool:
    """Whether ``name`` is a standard track or ``file:PATH.csv``."""
    return name in TRACKS or name.startswith(FILE_PREFIX)


def track(name: str) -> Track:
    """A standard track by name, or ``file:PATH.csv`` (x,y[,speed] rows).

    Raises:
        PathError: unknown name, or a CSV file that cannot be read (the message says why).
    """
    if name.startswith(FILE_PREFIX):
        path = name[len(FILE_PREFIX) :]
        poses, speeds = load_path_csv(path)
        return Track(name, poses, speeds, f"waypoints from {path}")
    builder = TRACKS.get(name)
    if builder is None:
        raise PathError(
            f"unknown track {name!r}: expected one of {', '.join(TRACKS)} or file:PATH.csv"
        )
    return Track(name, builder(), None, (builder.__doc__ or "").split("\n")[0])
