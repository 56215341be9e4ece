# SPDX-License-Identifier: Apache-2.0
"""Time of the collision check of one plan (issue 20): N = 20 poses on a 200 x 200 costmap.

    python benchmarks/collision.py [--repeats 2000]

Prints the median (and 90th percentile) of :func:`colliding_poses` (the default rectangle, and a
non-convex footprint of six corners, which takes the slower exact test) for a 21-pose plan at
2 m/s (0.2 m apart) on a 200 x 200 costmap of 0.05 m cells around it: no obstacle near the
plan, a 1 m x 1 m blob on it, 10 % of all cells lethal at random, and a wall 0.3 m beside the
footprints of a plan heading 45 deg (their boxes hold the wall, none collides); of reading one
such OccupancyGrid (:meth:`Costmap.from_grid`, once per message); and of a whole control-loop
step on a straight with and without ``use_costmap``.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from mpc_tracker.control.collision import Costmap, colliding_poses, footprint_polygon
from mpc_tracker.control.control_loop import ControlLoop, Fix
from mpc_tracker.control.model import rk4_step
from mpc_tracker.control.vehicle_frame import antenna_twist
from mpc_tracker.params import resolve

SIZE, RESOLUTION = 200, 0.05
ORIGIN = (-3.0, -5.0, 0.0)  # the grid spans x -3..7 m, y -5..5 m


def grid(kind: str, rng: np.random.Generator) -> np.ndarray:
    """Costmap values (SIZE * SIZE,) of one case."""
    data = np.zeros((SIZE, SIZE), dtype=np.int8)
    centres = (np.arange(SIZE) + 0.5) * RESOLUTION
    x, y = np.meshgrid(ORIGIN[0] + centres, ORIGIN[1] + centres)
    if kind == "clear":
        data[(np.abs(y) > 4.0)] = 100  # walls at the grid's sides, far from the plan
    elif kind == "diagonal wall":  # 0.3 m beside the footprint of the diagonal plan
        data[np.abs(y - x) / math.sqrt(2.0) <= 0.05] = 100
    elif kind == "blob":
        data[(np.abs(x - 5.0) <= 0.5) & (np.abs(y) <= 0.5)] = 100
    else:
        data[rng.random((SIZE, SIZE)) < 0.1] = 100
    return data.ravel()


def timed(call, repeats: int) -> tuple[float, float]:
    """(median, 90th percentile) of ``call()`` in milliseconds."""
    times = np.empty(repeats)
    for index in range(repeats):
        started = time.perf_counter()
        call()
        times[index] = time.perf_counter() - started
    return 1e3 * float(np.median(times)), 1e3 * float(np.percentile(times, 90))


def loop_steps(use_costmap: bool, steps: int) -> np.ndarray:
    """Seconds of each ControlLoop.receive_odometry on a straight at up to 2 m/s, 50 Hz."""
    loop = ControlLoop(resolve({"use_costmap": use_costmap, "costmap_timeout": 0.0}))
    path = np.arange(0.0, 400.0, 0.5)
    loop.receive_path(np.column_stack([path, 0 * path, 0 * path + math.nan]), None, "map")
    data = np.zeros((SIZE, SIZE), dtype=np.int8)
    data[:5] = 100  # a wall along the grid's bottom edge, 4.75 m to the right of the path
    state, command, times = np.zeros(3), np.zeros(2), np.empty(steps)
    for index in range(steps):
        t = 0.02 * index
        if use_costmap and index % 25 == 0:  # a costmap around the car at 2 Hz
            loop.receive_costmap("map", t, RESOLUTION, SIZE, SIZE,
                                 (state[0] - 3.0, -5.0, 0.0), data)
        fix = Fix(int(round(t * 1e9)), "map", "gps_link", state.copy(),
                  tuple(antenna_twist(command, loop.settings.geometry)))
        started = time.perf_counter()
        command = loop.receive_odometry(fix, t).command
        times[index] = time.perf_counter() - started
        state = rk4_step(state, command, loop.settings.geometry, 0.02)
    return times[steps // 5:]  # after the start-up ramp


def main() -> None:
    """Time each case and print the medians."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=2000)
    repeats = parser.parse_args().repeats
    rng = np.random.default_rng(0)
    footprint = footprint_polygon(resolve({}))
    bow = np.array([[3.4, 0.9], [-0.9, 0.9], [-0.9, -0.9], [3.4, -0.9], [3.4, -0.3],
                    [3.0, 0.0]])  # a notch in the front: not convex
    straight = np.column_stack([0.2 * np.arange(21), np.zeros(21), np.zeros(21)])
    print(f"collision check of {len(straight)} poses, {SIZE} x {SIZE} cells of {RESOLUTION} m, "
          f"{repeats} repeats (median / p90, ms):")
    diagonal = np.column_stack([0.2 * np.arange(21) * math.sqrt(0.5) - 1.2 * math.sqrt(0.5),
                                0.2 * np.arange(21) * math.sqrt(0.5) + 1.2 * math.sqrt(0.5),
                                np.full(21, math.pi / 4)])
    for kind in ("clear", "blob", "dense", "diagonal wall"):
        data = grid(kind, rng)
        plan = diagonal if kind == "diagonal wall" else straight
        costmap = Costmap.from_grid("map", 0.0, RESOLUTION, SIZE, SIZE, ORIGIN, data, 100)
        hits = colliding_poses(costmap, footprint, plan)
        hits = colliding_poses(costmap, footprint, plan)
        median, p90 = timed(lambda c=costmap, p=plan: colliding_poses(c, footprint, p), repeats)
        crossed = timed(lambda c=costmap, p=plan: colliding_poses(c, bow, p), repeats)
        print(f"  {kind:13s} {len(costmap.obstacles):5d} obstacle cells, {int(hits.sum()):2d} "
              f"poses colliding: {median:.3f} / {p90:.3f} (non-convex footprint: "
              f"{crossed[0]:.3f} / {crossed[1]:.3f})")
    data = grid("dense", rng)
    median, p90 = timed(lambda: Costmap.from_grid("map", 0.0, RESOLUTION, SIZE, SIZE, ORIGIN,
                                                  data, 100), repeats)
    print(f"  reading one OccupancyGrid (dense): {median:.3f} / {p90:.3f}")
    for use in (False, True):
        steps = 1e3 * loop_steps(use, max(repeats, 500))
        print(f"  control-loop step, use_costmap {str(use).lower():5s}: "
              f"{np.median(steps):.3f} / {np.percentile(steps, 90):.3f}")


if __name__ == "__main__":
    main()
