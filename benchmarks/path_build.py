# SPDX-License-Identifier: Apache-2.0
"""How long building a path reference takes for big inputs, and what it does to the commands.

Offline (default): medians over repeats of the build. The per-waypoint loops the cusp and
duplicate checks used to run are kept here only, to show what vectorising them saved on the
same inputs in the same run.

``--ros``: the real controller and simulator (realtime, ``--rate`` Hz odometry) over DDS on
``--domain-id`` (loopback only); once the robot drives a short path, a probe in this process
publishes a ``--poses``-pose path along it and measures, from the middleware's receive
timestamps of the commands, the gaps between consecutive commands and each odometry's wait
for its command (odometry and command both as the probe's DDS reader got them), from the
publication until 1 s after the controller took the path, and over a window as long before
it (the machine's floor). ``--baseline INSTALL`` runs another checkout's controller (a colcon
install, e.g. of the thread-based commit) against this install's, ``--runs`` times each,
interleaved::

    git worktree add /tmp/before C && (cd /tmp/before && colcon build --paths .)
    python benchmarks/path_build.py --ros --baseline /tmp/before/install --runs 5
"""

from __future__ import annotations

import argparse
import fcntl
import math
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from mpc_tracker.control.path_waypoints import (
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


def offline() -> None:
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


# -- over DDS: the commands while a big path is built -----------------------------------------
PATH_LENGTH = 300.0  # m along x from the simulator's start: 150 s of driving at 2 m/s


def line(count: int) -> np.ndarray:
    """``count`` poses along x over PATH_LENGTH (yaw unknown)."""
    x = np.linspace(0.0, PATH_LENGTH, count)
    return np.c_[x, 0.0 * x, np.full(count, np.nan)]


def gap_stats(times_ns: list[int], window: tuple[int, int]) -> dict[str, float]:
    """Max and p99 (ms) of the gaps between consecutive times both inside ``window``."""
    inside = np.array(sorted(t for t in times_ns if window[0] <= t <= window[1]), dtype=float)
    gaps = np.diff(inside) * 1e-6
    if len(gaps) == 0:
        return {"max": math.nan, "p99": math.nan, "count": 0}
    return {"max": float(gaps.max()), "p99": float(np.percentile(gaps, 99)),
            "count": int(len(gaps))}


def commands_while_building(install: Path | None, args: argparse.Namespace,
                            workdir: Path) -> dict[str, Any]:
    """One run: command gaps and odometry waits while a ``args.poses``-pose path is built."""
    from geometry_msgs.msg import TwistStamped
    from latency import install_environment, node_command, wait_until
    from nav_msgs.msg import Odometry
    from nav_msgs.msg import Path as PathMessage
    from rclpy.serialization import serialize_message
    from ros_processes import ProcessGroup, RosProbe, ros_environment

    from mpc_tracker.messages import MessageBuilder, rclpy_types, stamp_nanoseconds
    from mpc_tracker.nodes.qos import qos_profile
    from mpc_tracker.topics import COMMAND_VELOCITY, ODOMETRY, REFERENCE_PATH

    messages = MessageBuilder(rclpy_types)
    big = serialize_message(messages.path(1, "map", line(args.poses)))  # before any window
    env = ros_environment(args.domain_id)
    processes = ProcessGroup(workdir)
    probe = RosProbe(args.domain_id, "path_build_probe")
    commands: dict[int, tuple[int, float]] = {}  # stamp -> (received ns, speed)
    odometry: dict[int, int] = {}  # stamp -> received ns
    probe.node.create_subscription(
        TwistStamped, COMMAND_VELOCITY.name,
        lambda m, info: commands.setdefault(stamp_nanoseconds(m.header.stamp), (
            info["received_timestamp"], m.twist.linear.x)), qos_profile(COMMAND_VELOCITY.qos))
    probe.node.create_subscription(
        Odometry, ODOMETRY.name,
        lambda m, info: odometry.setdefault(stamp_nanoseconds(m.header.stamp),
                                            info["received_timestamp"]),
        qos_profile(ODOMETRY.qos))
    paths = probe.node.create_publisher(PathMessage, REFERENCE_PATH.name,
                                        qos_profile(REFERENCE_PATH.qos))
    try:
        processes.start("controller", node_command("controller", install),
                        env if install is None else install_environment(env, install))
        processes.start("simulator", node_command("simulator", mode="realtime",
                                                  rate=float(args.rate)), env)
        paths.publish(messages.path(0, "map", line(601)))
        wait_until(lambda: any(v > 0.5 for _, v in list(commands.values())), 60.0,
                   "the controller to drive", processes)
        time.sleep(args.quiet)
        published = time.time_ns()
        paths.publish(big)
        taken = f"new path: {args.poses} poses"
        wait_until(lambda: taken in processes.log("controller"), 120.0,
                   "the controller to take the big path", processes)
        built = time.time_ns()
        time.sleep(1.0)
        end = time.time_ns()
    finally:
        probe.close()
        processes.stop_all()
    window = (published, end)
    quiet = (published - (end - published), published)
    received = [r for r, _ in commands.values()]
    waits = np.array([(commands[s][0] - odometry[s]) * 1e-6 for s in odometry
                      if s in commands and window[0] <= odometry[s] <= window[1]])
    in_window = [s for s, r in odometry.items() if window[0] <= r <= window[1] - 0.2e9]
    # The three longest waits: when (s after the publication) and how long (ms).
    worst = sorted(((commands[s][0] - r) * 1e-6, (r - published) * 1e-9)
                   for s, r in odometry.items() if s in commands and window[0] <= r)[-3:]
    return {
        "build_s": (built - published) * 1e-9,
        "worst_waits": [(round(at, 2), round(ms, 1)) for ms, at in worst],
        "gap_ms": gap_stats(received, window),
        "quiet_gap_ms": gap_stats(received, quiet),
        "wait_ms": {"max": float(waits.max()), "p99": float(np.percentile(waits, 99))}
        if len(waits) else {"max": math.nan, "p99": math.nan},
        "unanswered": sum(s not in commands for s in in_window),
    }


def lock_domain(domain_id: int) -> Any:
    """Hold the domain id through the tests' lock scheme (mpc_tracker.commands.ros_domain)."""
    from mpc_tracker.commands.ros_domain import LOCK_PATTERN

    handle = open(LOCK_PATTERN.format(domain_id), "a")  # noqa: SIM115 - held while running
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        raise SystemExit(f"path_build: ROS domain {domain_id} is in use") from None
    return handle


def over_dds(args: argparse.Namespace) -> None:
    """``args.runs`` runs of this install (and the baseline's, interleaved); one row each."""
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "test"))
    lock = lock_domain(args.domain_id)
    installs: list[tuple[str, Path | None]] = [("this", None)]
    if args.baseline is not None:
        installs.append(("baseline", args.baseline.resolve()))
    results: dict[str, list[dict[str, Any]]] = {name: [] for name, _ in installs}
    try:
        for run in range(args.runs):
            for name, install in installs[:: 1 if run % 2 == 0 else -1]:
                row = commands_while_building(install, args, args.workdir / f"{name}{run}")
                results[name].append(row)
                print(f"{name:8s} run {run}: build {row['build_s']:5.2f} s; command gap max "
                      f"{row['gap_ms']['max']:6.1f} p99 {row['gap_ms']['p99']:6.1f} ms "
                      f"(before the path: max {row['quiet_gap_ms']['max']:6.1f}); odometry "
                      f"wait max {row['wait_ms']['max']:6.1f} p99 {row['wait_ms']['p99']:6.1f}"
                      f" ms; unanswered {row['unanswered']}; longest waits (s, ms) "
                      f"{row['worst_waits']}", flush=True)
    finally:
        lock.close()
    for name, rows in results.items():
        gaps = [r["gap_ms"]["max"] for r in rows]
        p99 = [r["gap_ms"]["p99"] for r in rows]
        print(f"{name:8s} over {len(rows)} runs: command gap max {min(gaps):.1f}-{max(gaps):.1f}"
              f" ms (median {statistics.median(gaps):.1f}), p99 {min(p99):.1f}-{max(p99):.1f} ms;"
              f" period {1e3 / args.rate:.1f} ms")


def main(argv: list[str] | None = None) -> None:
    """Offline build times, or with ``--ros`` the commands while a big path is built."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ros", action="store_true", help="over DDS (see the docstring)")
    parser.add_argument("--baseline", type=Path, help="colcon install of another checkout")
    parser.add_argument("--runs", type=int, default=5, help="runs of each (default 5)")
    parser.add_argument("--poses", type=int, default=100_000, help="poses of the big path")
    parser.add_argument("--rate", type=float, default=20.0, help="odometry rate (Hz)")
    parser.add_argument("--quiet", type=float, default=3.0,
                        help="seconds of driving before the big path (default 3)")
    parser.add_argument("--domain-id", type=int, default=50, help="ROS_DOMAIN_ID (default 50)")
    parser.add_argument("--workdir", type=Path, default=Path("runs/path_build"),
                        help="process logs (default runs/path_build)")
    args = parser.parse_args(argv)
    if args.ros:
        over_dds(args)
    else:
        offline()


if __name__ == "__main__":
    main()
