# SPDX-License-Identifier: Apache-2.0
"""How long building a path reference takes for big inputs (medians over repeats).

The per-waypoint loops the cusp and duplicate checks used to run are kept here only, to
show what vectorising them saved on the same inputs in the same run.
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable

import numpy as np

from mpc_tracker.control.path_geometry import (
    CUSP_ANGLE,
    CUSP_SPAN_M,
    DUPLICATE_TOLERANCE_M,
    distinct_points,
    find_cusp,
)
from mpc_tracker.control.reference import path_reference
from mpc_tracker.params import resolve


def loop_distinct_points(xy: np.ndarray) -> np.ndarray:
    """The former per-waypoint duplicate merge."""
    keep = [0]
    for i in range(1, len(xy)):
        if math.hypot(*(xy[i] - xy[keep[-1]])) >= DUPLICATE_TOLERANCE_M:
            keep.append(i)
    return np.asarray(keep)


def loop_find_cusp(xy: np.ndarray) -> int | None:
    """The former per-waypoint geometric cusp check."""
    count = len(xy)
    cumulative = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))))
    for i in range(1, count - 1):
        back = np.searchsorted(cumulative, cumulative[i] - CUSP_SPAN_M, side="right") - 1
        ahead = np.searchsorted(cumulative, cumulative[i] + CUSP_SPAN_M, side="left")
        back, ahead = max(back, 0), min(ahead, count - 1)
        incoming, outgoing = xy[i] - xy[back], xy[ahead] - xy[i]
        norms = np.hypot(*incoming) * np.hypot(*outgoing)
        if norms <= 0.0:
            continue
        if float(np.dot(incoming, outgoing)) / norms < math.cos(CUSP_ANGLE):
            return i
    return None


def wave(count: int, length: float) -> np.ndarray:
    """``count`` poses along a 5 m sine wave ``length`` metres long."""
    x = np.linspace(0.0, length, count)
    return np.c_[x, 5.0 * np.sin(x / length * 6.0 * np.pi), np.full(count, np.nan)]


def median_time(work: Callable[[], object], repeats: int) -> float:
    """Median wall time (s) of ``repeats`` calls."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        work()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    """Print one row per case: checks before and after, and the whole build."""
    cases = [("20,000 poses, 2 km", wave(20_000, 2000.0), 0.1),
             ("100,000 poses, 10 km", wave(100_000, 10_000.0), 0.1),
             ("200 poses, 1 km at 0.005 m", wave(200, 1000.0), 0.005)]
    for name, poses, resolution in cases:
        xy = poses[:, :2]
        repeats = 5 if len(poses) <= 20_000 else 3
        loops = median_time(lambda xy=xy: (loop_find_cusp(xy), loop_distinct_points(xy)), repeats)
        vectors = median_time(lambda xy=xy: (find_cusp(xy), distinct_points(xy)), repeats)
        values = resolve({"path_resolution": resolution})
        build = median_time(lambda poses=poses, values=values: path_reference(poses, None, values),
                            repeats)
        print(f"{name:28s} checks: loops {1e3 * loops:8.1f} ms, numpy {1e3 * vectors:6.1f} ms;"
              f" path_reference {1e3 * build:7.1f} ms")


if __name__ == "__main__":
    main()
