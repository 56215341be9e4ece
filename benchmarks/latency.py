# SPDX-License-Identifier: Apache-2.0
"""Closed-loop latency through the real nodes over real DDS (loopback), and lockstep speed.

Starts the installed ``path_publisher``, ``controller`` and ``simulator`` (what ``ros2 run``
runs) on a ROS domain of their own, loopback discovery only, and measures from outside with a
probe node in this process:

1. Realtime: the simulator at ``--rate`` Hz (default 50) for ``--duration`` seconds (default
   300) after a warm-up, tracking the study's run 3 reference robot. The controller replies to
   every odometry with a command carrying the odometry's stamp, so each reply is matched to its
   odometry. Reported (median, p99, max):

   - ``node_all_ms`` (the target): odometry received -> command published, in the
     controller: from its DDS reader's receive timestamp to just after its publish call, over
     every step of its run (warm-up included), from the summary it logs when it stops;
     ``node_ms``: the same sampled by its /diagnostics (``receive_to_publish_ms``, at most
     every ``diagnostics_period``), inside the measured window;
   - ``callback_ms`` and ``compute_ms``: the part from its callback's start, and its MPC
     step, from the same diagnostics;
   - ``loop_ms``: odometry stamp -> command arrival at this probe, two DDS hops;
   - with ``--probe-odometry`` only (the probe then deserializes every odometry just when
     the controller answers it, on the same cores, and slows it): ``probe_ms``, odometry
     received by the probe -> the command's source timestamp, and
     ``publish_to_publish_ms``, odometry published -> command published.

   The floor run puts benchmarks/echo_node.py in the controller's place: the same executor,
   raw odometry decoded by rclpy, a TwistStamped reply, no work, the same ``node_ms`` report.

   ``cpu_ms_per_odometry`` is the responder's CPU time (user + system, all its threads) in
   the window per odometry answered: waiting for a core, which inflates the latencies on a
   loaded machine, is not in it. ``missed_cycles`` counts simulation steps that did not apply
   the reply to the previous odometry (from the simulator's ground-truth log: the reply came
   too late, or never);
   ``late_replies`` counts replies that reached the probe more than one period after their
   odometry's stamp. The controller's resident memory (VmRSS) is sampled at the start of the
   window, every 10 s and at its end.
2. Lockstep: the simulator publishes /clock and steps as soon as each command arrives; the
   real-time factor is simulated seconds per wall second over ``--lockstep-duration``
   simulated seconds.
3. Side by side (``--baseline [LABEL=]INSTALL``, repeatable, instead of 1 and 2): the
   controller of another checkout's colcon install (e.g. an older commit's, built into its
   own prefix) against this install's ("now"), ``--rounds`` rounds of ``--duration`` seconds
   each, interleaved (the order rotating from round to round), and this install's echo node
   for ``--floor-duration`` seconds in every round. Only the controller differs: the simulator,
   the path publisher, the echo floor and the probe are this install's in every run. Each
   round reports ``node_all_ms`` of both, the floor's and the load average (other jobs on the
   machine show up in the numbers). To rerun the comparison with commit C::

       git worktree add /tmp/before C && (cd /tmp/before && colcon build --paths .)
       python benchmarks/latency.py --baseline /tmp/before/install --rounds 3 --duration 40

Run after ``make setup`` with the install sourced (``source install/setup.bash``); ``make
bench-latency`` does both. Uses the domain-id locks of test/ros_processes.py, so it can run
beside the test suites. A fixed amount of time, then it stops every process it started.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "test"))  # the shared helpers for ROS processes

from ros_processes import (  # noqa: E402
    ProcessGroup,
    RosProbe,
    acquire_domain_id,
    ros_environment,
)

PACKAGE = "mpc_tracker"
RSS_SAMPLE_PERIOD = 10.0  # s
LATENCY_SUMMARY = re.compile(r"odometry receive -> command publish over (\d+) steps: median "
                             r"([\d.]+) ms, p99 ([\d.]+) ms, max ([\d.]+) ms")
# The controller's diagnostics values recorded, and their names in the results.
REPORTED = {"receive_to_publish_ms": "node_ms", "callback_to_publish_ms": "callback_ms",
            "compute_time_ms": "compute_ms"}

# Targets of this benchmark (reported, not asserted).
TARGETS = {
    "node_all_ms_median": ("<=", 1.0),
    "node_all_ms_p99": ("<=", 3.0),
    "missed_cycles": ("<=", 0),
    "memory_growth_mb": ("<", 5.0),
    "lockstep_realtime_factor": (">=", 10.0),
}


def package_prefix(install: Path | None = None) -> Path:
    """The package's prefix: in the ament index (the sourced install), or in ``install``.

    ``install`` is a colcon install directory (``<checkout>/install``) of another checkout.
    """
    if install is not None:
        prefix = install / PACKAGE
        if not (prefix / "lib" / PACKAGE).is_dir():
            raise SystemExit(f"latency: no {PACKAGE} install in {install}")
        return prefix
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        return Path(get_package_prefix(PACKAGE))
    except PackageNotFoundError:
        raise SystemExit(
            "latency: mpc_tracker is not installed: source install/setup.bash"
        ) from None


def executable(name: str, install: Path | None = None) -> Path:
    """``<prefix>/lib/mpc_tracker/<name>``, as ``ros2 run`` finds it."""
    path = package_prefix(install) / "lib" / PACKAGE / name
    if not os.access(path, os.X_OK):
        raise SystemExit(f"latency: {path} is not installed")
    return path


def parameter_file(install: Path | None = None) -> Path:
    """The installed config/params.yaml (every node reads its ``/**`` section)."""
    return package_prefix(install) / "share" / PACKAGE / "config" / "params.yaml"


def node_command(name: str, install: Path | None = None, **parameters: Any) -> list[str]:
    """Command line of an installed node with its parameter file and overrides."""
    from mpc_tracker.params import ros_value

    command = [str(executable(name, install)), "--ros-args", "--params-file",
               str(parameter_file(install))]
    for key, value in parameters.items():
        command += ["-p", f"{key}:={ros_value(value)}"]
    return command


def install_environment(env: dict[str, str], install: Path) -> dict[str, str]:
    """``env`` with another install's package first: its Python modules and share files."""
    prefix = package_prefix(install)
    sites = sorted(str(p) for p in prefix.glob("lib/python3*/site-packages"))
    found = dict(env)
    found["PYTHONPATH"] = os.pathsep.join([*sites, env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    found["AMENT_PREFIX_PATH"] = os.pathsep.join(
        [str(prefix), env.get("AMENT_PREFIX_PATH", "")]).rstrip(os.pathsep)
    return found


def resident_mb(pid: int) -> float | None:
    """VmRSS of a process in MB (None once it is gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def cpu_seconds(pid: int) -> float | None:
    """User + system CPU time of a process (all its threads) so far, s (None once gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def stats_ms(values_ms: list[float]) -> dict[str, float]:
    """Median, p99 and max (ms) and the count."""
    if not values_ms:
        return {"median": math.nan, "p99": math.nan, "max": math.nan, "count": 0}
    array = np.asarray(values_ms, dtype=float)
    return {"median": float(np.median(array)), "p99": float(np.percentile(array, 99)),
            "max": float(array.max()), "count": int(array.size)}


def logged_latency(log: str) -> dict[str, float]:
    """Every step's receive -> publish, from the summary a node logs when it stops."""
    found = LATENCY_SUMMARY.findall(log)
    if not found:
        return {"median": math.nan, "p99": math.nan, "max": math.nan, "count": 0}
    count, median, p99, maximum = found[-1]
    return {"median": float(median), "p99": float(p99), "max": float(maximum),
            "count": int(count)}


class Probe:
    """A node in this process recording when odometry, commands and diagnostics arrive.

    For odometry and commands it keeps the middleware's message info: ``source_timestamp``
    (when the publisher wrote the message) and ``received_timestamp`` (when this process's
    DDS reader got it), both on the system clock that the simulator also stamps odometry with
    in realtime mode. So a command's source timestamp is the controller's publish time, and
    the odometry's received timestamp here is when the controller's reader got it too (the
    writer sends to both readers at once), without this probe's own Python in the numbers.
    ``topics`` picks what to subscribe.
    """

    def __init__(self, domain_id: int, topics: tuple[str, ...] = ("odometry", "commands",
                                                                    "diagnostics")) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import TwistStamped
        from nav_msgs.msg import Odometry

        from mpc_tracker.messages import stamp_nanoseconds
        from mpc_tracker.nodes.qos import qos_profile
        from mpc_tracker.topics import COMMAND_VELOCITY, DIAGNOSTICS, ODOMETRY

        self.ros = RosProbe(domain_id, "latency_probe")  # node, executor thread, loopback
        self.odometry: dict[int, tuple[int, int]] = {}  # stamp -> (source, received) ns
        self.commands: dict[int, tuple[int, int, Any]] = {}  # stamp -> (source, received, msg)
        # (arrival (ns), ms) of the controller's diagnostics values, by key
        self.reported: dict[str, list[tuple[int, float]]] = {key: [] for key in REPORTED}
        self.collision: dict[str, int] = {}  # the diagnostics' collision values, counted
        self.recording = True  # cleared at the end of the measured window

        def on_odometry(msg: Any, info: dict) -> None:
            if self.recording:
                self.odometry.setdefault(stamp_nanoseconds(msg.header.stamp),
                                         (info["source_timestamp"], info["received_timestamp"]))

        def on_command(msg: Any, info: dict) -> None:
            if self.recording:
                self.commands.setdefault(
                    stamp_nanoseconds(msg.header.stamp),
                    (info["source_timestamp"], info["received_timestamp"], msg),
                )

        def on_diagnostics(msg: Any) -> None:
            for status in msg.status:
                for item in status.values:
                    if item.key in self.reported and self.recording:
                        self.reported[item.key].append((time.time_ns(), float(item.value)))
                    elif item.key == "collision" and self.recording:
                        self.collision[item.value] = self.collision.get(item.value, 0) + 1

        subscriptions = {
            "odometry": (Odometry, ODOMETRY, on_odometry),
            "commands": (TwistStamped, COMMAND_VELOCITY, on_command),
            "diagnostics": (DiagnosticArray, DIAGNOSTICS, on_diagnostics),
        }
        for topic in topics:
            message_type, spec, callback = subscriptions[topic]
            self.ros.node.create_subscription(message_type, spec.name, callback,
                                              qos_profile(spec.qos))

    def close(self) -> None:
        """Stop spinning and shut the context down."""
        self.ros.close()


def wait_until(condition: Callable[[], bool], timeout: float, what: str,
               processes: ProcessGroup) -> None:
    """Poll ``condition``; exit with the process logs' tails if it does not hold in time."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return
        for name, process in processes.processes.items():
            if process.poll() is not None:
                raise SystemExit(f"latency: {name} exited early ({process.returncode}):\n"
                                 + processes.log(name)[-2000:])
        time.sleep(0.05)
    tails = "\n".join(f"--- {n}\n{processes.log(n)[-1000:]}" for n in processes.processes)
    raise SystemExit(f"latency: timed out after {timeout:g} s waiting for {what}\n{tails}")


def missed_cycles(log_path: Path, window: tuple[int, int], commands: dict[int, tuple],
                  wheelbase: float) -> tuple[int, int]:
    """(steps in the window, steps that did not apply the reply to the previous odometry)."""
    from mpc_tracker.messages import command_input
    from mpc_tracker.nodes.run_log import read_ground_truth

    log = read_ground_truth(log_path)
    # The log's times are float seconds (about 0.2 us resolution at today's epoch): match
    # them to the replies' integer-nanosecond stamps by the nearest within 2 us.
    times_ns = log["time"] * 1e9
    reply_stamps = np.array(sorted(commands), dtype=np.int64)

    def reply_to(time_ns: float) -> Any:
        index = int(np.searchsorted(reply_stamps, time_ns))
        for candidate in (index - 1, index):
            if 0 <= candidate < len(reply_stamps) and abs(
                reply_stamps[candidate] - time_ns
            ) < 2000:
                return commands[int(reply_stamps[candidate])]
        return None

    steps = missed = 0
    for j in range(1, len(times_ns)):
        if not window[0] <= times_ns[j] <= window[1]:
            continue
        steps += 1
        reply = reply_to(times_ns[j - 1])
        applied = log["commands"][j]
        if reply is None:
            missed += 1
            continue
        speed, expected_steering = command_input(reply[2].twist, wheelbase, applied[1])
        if abs(applied[0] - speed) > 1e-9 or abs(applied[1] - expected_steering) > 1e-6:
            missed += 1
    return steps, missed


def realtime_run(
    args: argparse.Namespace, workdir: Path, responder: str, duration: float,
    controller_install: Path | None = None, overrides: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The realtime loop with ``responder`` ("controller" or "echo") answering the odometry.

    Latencies, missed cycles and the responder's memory over ``duration`` seconds. The
    controller is ``controller_install``'s when given, else this install's, with parameter
    ``overrides``. With ``--costmap`` benchmarks/costmap_node.py publishes a local costmap in
    every controller run (whether the controller checks its plans on it or not).
    """
    from mpc_tracker.params import resolve

    wheelbase = resolve({})["wheelbase"]
    period_ns = int(round(1e9 / args.rate))
    lease = acquire_domain_id()
    processes = ProcessGroup(workdir / responder)
    probe = None
    try:
        env = ros_environment(lease.domain_id)
        # Off the odometry topic by default: the probe would deserialize each odometry at the
        # moment the controller answers it, on the same two cores.
        topics = ("odometry", "commands", "diagnostics") if args.probe_odometry else (
            "commands", "diagnostics")
        probe = Probe(lease.domain_id, topics)
        if responder == "controller":
            processes.start("path_publisher", node_command(
                "path_publisher", scenario="study3",
                trajectory_duration=args.warmup + duration + 120.0), env)
            if args.costmap:
                processes.start("costmap", [sys.executable,
                                            str(REPO / "benchmarks" / "costmap_node.py")], env)
            answering = processes.start("controller", node_command(
                "controller", controller_install,
                cpu_wakeup_latency_us=args.cpu_wakeup_latency_us, **(overrides or {})),
                env if controller_install is None else install_environment(
                    env, controller_install))
            what = "the controller to drive"

            def started() -> bool:
                return any(r[2].twist.linear.x > 0.0 for r in list(probe.commands.values()))
        else:
            answering = processes.start(
                "echo", [sys.executable, str(REPO / "benchmarks" / "echo_node.py")], env)
            what = "the echo node to answer"

            def started() -> bool:
                return bool(probe.commands)
        log_path = workdir / f"{responder}_ground_truth.csv"
        processes.start("simulator", node_command(
            "simulator", mode="realtime", rate=float(args.rate), initial_yaw=5.0,
            ground_truth_log=str(log_path), cpu_wakeup_latency_us=args.cpu_wakeup_latency_us),
            env)
        wait_until(started, 60.0, what, processes)
        print(f"latency: {responder} loop running; warm-up {args.warmup:g} s, then "
              f"{duration:g} s measured", file=sys.stderr, flush=True)
        time.sleep(args.warmup)
        start_ns = time.time_ns()
        cpu_start = cpu_seconds(answering.pid)
        rss = [(0.0, resident_mb(answering.pid))]
        while (elapsed := (time.time_ns() - start_ns) * 1e-9) < duration:
            time.sleep(min(RSS_SAMPLE_PERIOD, duration - elapsed))
            rss.append(((time.time_ns() - start_ns) * 1e-9, resident_mb(answering.pid)))
        end_ns = time.time_ns()
        cpu_end = cpu_seconds(answering.pid)
        time.sleep(0.5)  # let the last replies arrive
        probe.recording = False
        alive = {name: p.poll() is None for name, p in processes.processes.items()}
    finally:
        if probe is not None:
            probe.close()
        processes.stop_all()
        lease.release()

    stamps = sorted(set(probe.odometry) | set(probe.commands))
    window = [s for s in stamps if start_ns <= s <= end_ns]
    with (workdir / f"{responder}_messages.csv").open("w") as table:
        table.write("stamp_ns,odometry_source_ns,odometry_received_ns,"
                    "command_source_ns,command_received_ns\n")
        for stamp in stamps:
            odometry = probe.odometry.get(stamp, ("", ""))
            reply = probe.commands.get(stamp, ("", "", None))
            table.write(f"{stamp},{odometry[0]},{odometry[1]},{reply[0]},{reply[1]}\n")
    probe_ms, publish_ms, loop_ms, late, unanswered = [], [], [], 0, 0
    for stamp in window:
        reply = probe.commands.get(stamp)
        if reply is None:
            unanswered += 1  # seen as odometry, never answered (with --probe-odometry)
            continue
        command_source, command_received, _ = reply
        if stamp in probe.odometry:
            odometry_source, odometry_received = probe.odometry[stamp]
            probe_ms.append((command_source - odometry_received) * 1e-6)
            publish_ms.append((command_source - odometry_source) * 1e-6)
        loop_ms.append((command_received - stamp) * 1e-6)
        late += command_received - stamp > period_ns
    steps, missed = missed_cycles(log_path, (start_ns, end_ns), probe.commands, wheelbase)
    reported = {REPORTED[key]: stats_ms([ms for arrival, ms in samples
                                         if start_ns <= arrival <= end_ns])
                for key, samples in probe.reported.items()}
    sizes = [mb for _, mb in rss if mb is not None]
    cpu_ms = None if cpu_start is None or cpu_end is None or not window else (
        1e3 * (cpu_end - cpu_start) / len(window))
    return {
        "responder": responder,
        "overrides": overrides or {},
        "collision_reports": dict(probe.collision),
        "install": str(package_prefix(controller_install)) if responder == "controller"
        else None,
        "duration_s": (end_ns - start_ns) * 1e-9,
        "rate_hz": args.rate,
        "odometry_answered": len(window) - unanswered,
        **reported,
        "node_all_ms": logged_latency(processes.log(responder)),
        "probe_ms": stats_ms(probe_ms),
        "publish_to_publish_ms": stats_ms(publish_ms),
        "loop_ms": stats_ms(loop_ms),
        "unanswered": unanswered if args.probe_odometry else None,  # needs the odometry
        "late_replies": int(late),
        "simulation_steps": steps,
        "missed_cycles": missed,
        "cpu_ms_per_odometry": cpu_ms,
        "rss_mb": {"start": sizes[0] if sizes else None,
                              "end": sizes[-1] if sizes else None,
                              "samples": [[t, mb] for t, mb in rss]},
        "memory_growth_mb": (sizes[-1] - sizes[0]) if len(sizes) > 1 else None,
        "processes_alive_at_end": alive,
    }


def lockstep_run(args: argparse.Namespace, workdir: Path) -> dict[str, Any]:
    """Lockstep: simulated seconds per wall second, as the simulator measures them.

    The simulator times itself from the first command it gets to its stop (its "stopped
    after" log line), leaving out the start-up wait for a controller with a path. A probe
    would have to be discovered before the first step to time from outside, and a short run
    can be over by then; nothing else listens to /clock here.
    """
    lease = acquire_domain_id()
    processes = ProcessGroup(workdir / "lockstep")
    try:
        env = ros_environment(lease.domain_id)
        processes.start("path_publisher", node_command(
            "path_publisher", scenario="study3", use_sim_time=True,
            trajectory_duration=args.lockstep_duration + 60.0), env)
        processes.start("controller", node_command(
            "controller", use_sim_time=True,
            cpu_wakeup_latency_us=args.cpu_wakeup_latency_us), env)
        simulator = processes.start("simulator", node_command(
            "simulator", mode="lockstep", rate=float(args.rate), initial_yaw=5.0,
            stop_after=float(args.lockstep_duration),
            cpu_wakeup_latency_us=args.cpu_wakeup_latency_us), env)
        deadline = time.monotonic() + 60.0 + 10.0 * args.lockstep_duration
        while simulator.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        finished = simulator.poll() is not None
    finally:
        processes.stop_all()
        lease.release()
    pattern = re.compile(r"; (\d+) steps \(([\d.]+) s\) in ([\d.]+) s wall from the first")
    found = pattern.findall(processes.log("simulator"))
    if not (finished and found):
        return {"finished": False, "realtime_factor": None,
                "note": "the lockstep simulation did not finish in time"}
    steps, simulated, wall = int(found[-1][0]), float(found[-1][1]), float(found[-1][2])
    return {"simulated_s": simulated, "wall_s": wall, "steps": steps,
            "step_wall_ms": 1e3 * wall / steps if steps else None,
            "realtime_factor": simulated / wall if wall > 0 else None, "finished": True}


def evaluate(results: dict[str, Any]) -> dict[str, Any]:
    """Each target with its value and whether it is met."""
    realtime, lockstep = results.get("realtime"), results.get("lockstep")
    values = {
        "node_all_ms_median": realtime and realtime["node_all_ms"]["median"],
        "node_all_ms_p99": realtime and realtime["node_all_ms"]["p99"],
        "missed_cycles": realtime and realtime["missed_cycles"],
        "memory_growth_mb": realtime and realtime["memory_growth_mb"],
        "lockstep_realtime_factor": lockstep and lockstep["realtime_factor"],
    }
    checks = {"<=": lambda v, b: v <= b, "<": lambda v, b: v < b, ">=": lambda v, b: v >= b}
    return {name: {"value": values[name], "target": f"{rel} {bound:g}",
                   "met": None if values[name] is None else checks[rel](values[name], bound)}
            for name, (rel, bound) in TARGETS.items()}


def report(results: dict[str, Any]) -> str:
    """A table of the latencies and the targets."""
    lines = []
    for key in ("realtime", "floor"):
        run = results.get(key)
        if not run:
            continue
        lines.append(f"{run['responder']} answering a {run['rate_hz']:g} Hz realtime simulator "
                     f"for {run['duration_s']:.0f} s ({run['odometry_answered']} odometry "
                     "answered)")
        lines.append(f"  {'latency (ms)':<52}{'median':>9}{'p99':>9}{'max':>9}")
        for name, label in (
            ("node_all_ms", "odometry received -> command published (every step)"),
            ("node_ms", "  the same, sampled by its /diagnostics"),
            ("callback_ms", "  of which callback start -> published (sampled)"),
            ("compute_ms", "  of which the MPC step (sampled)"),
            ("probe_ms", "odometry received by the probe -> published"),
            ("publish_to_publish_ms", "odometry published -> command published"),
            ("loop_ms", "odometry stamp -> command received (loop)"),
        ):
            s = run[name]
            if s["count"]:
                lines.append(f"  {label:<52}{s['median']:>9.3f}{s['p99']:>9.3f}"
                             f"{s['max']:>9.3f}")
        unanswered = "n/a" if run["unanswered"] is None else run["unanswered"]
        lines.append(f"  missed cycles {run['missed_cycles']} of {run['simulation_steps']} "
                     f"steps; late replies {run['late_replies']}; unanswered {unanswered}")
        if run["cpu_ms_per_odometry"] is not None:
            lines.append(f"  {run['responder']} CPU time {run['cpu_ms_per_odometry']:.3f} ms "
                         "per odometry (all its threads)")
        rss = run["rss_mb"]
        if rss["start"] is not None:
            lines.append(f"  {run['responder']} memory {rss['start']:.1f} MB -> "
                         f"{rss['end']:.1f} MB")
    lockstep = results.get("lockstep")
    if lockstep and lockstep["finished"]:
        lines.append(f"lockstep: {lockstep['simulated_s']:.1f} s simulated in "
                     f"{lockstep['wall_s']:.2f} s wall ({lockstep['step_wall_ms']:.2f} ms "
                     "a step)")
    elif lockstep:
        lines.append(f"lockstep: {lockstep['note']}")
    lines.append("")
    for name, target in results["targets"].items():
        value = "n/a" if target["value"] is None else f"{target['value']:.3g}"
        met = {True: "yes", False: "NO", None: "-"}[target["met"]]
        lines.append(f"{name:<34}{value:>10}  {target['target']:<8}{met}")
    return "\n".join(lines)


def side_by_side(args: argparse.Namespace) -> dict[str, Any]:
    """Rounds of the baselines' controllers, this install's and the echo floor, interleaved."""
    runs: list[dict[str, Any]] = []
    controllers = [(label, install, None) for label, install in args.baseline]
    controllers.append(("now", None, None))
    if args.costmap:  # this install checking its plans on the costmap
        controllers.append(("costmap", None, {"use_costmap": True}))
    for round_index in range(1, args.rounds + 1):
        # Rotated, so a drift of the machine's load favours none of them.
        shift = (round_index - 1) % len(controllers)
        order = controllers[shift:] + controllers[:shift]
        for label, install, overrides in [*order, ("floor", None, None)]:
            responder = "echo" if label == "floor" else "controller"
            duration = args.floor_duration if label == "floor" else args.duration
            if duration <= 0.0:
                continue
            load = os.getloadavg()
            run = realtime_run(args, args.workdir / f"round{round_index}" / label, responder,
                               duration, install, overrides)
            run.update(round=round_index, label=label,
                       load_before=load, load_after=os.getloadavg())
            runs.append(run)
            print(f"latency: round {round_index} {label}: node_all_ms median "
                  f"{run['node_all_ms']['median']:.3f} (load {load[0]:.2f})",
                  file=sys.stderr, flush=True)
    return {"rounds": args.rounds, "runs": runs,
            "baselines": {label: str(install) for label, install in args.baseline}}


def side_by_side_report(results: dict[str, Any]) -> str:
    """One row per run: receive -> publish (every step) and the load it ran under."""
    named = [f"{label} = {install}" for label, install in results["baselines"].items()]
    named.append("now = this install")
    if any(r["label"] == "costmap" for r in results["runs"]):
        named.append("costmap = this install with use_costmap (collision reports counted)")
    lines = [f"side by side: {', '.join(named)}; "
             "odometry received -> command published, every step (ms)",
             f"  {'round':<6}{'run':<8}{'median':>8}{'p99':>8}{'max':>9}{'steps':>7}"
             f"{'missed':>7}{'cpu/odom':>9}  load (1 min) before/after"]
    for run in results["runs"]:
        s = run["node_all_ms"]
        cpu = run["cpu_ms_per_odometry"]
        lines.append(f"  {run['round']:<6}{run['label']:<8}{s['median']:>8.3f}{s['p99']:>8.3f}"
                     f"{s['max']:>9.2f}{s['count']:>7}{run['missed_cycles']:>7}"
                     f"{math.nan if cpu is None else cpu:>9.3f}  "
                     f"{run['load_before'][0]:.2f}/{run['load_after'][0]:.2f}"
                     + (f"  collision {run['collision_reports']}"
                        if run.get("collision_reports") else ""))
    for label in [*results["baselines"], "now", "costmap", "floor"]:
        medians = [r["node_all_ms"]["median"] for r in results["runs"] if r["label"] == label]
        if medians:
            lines.append(f"  {label:<14}medians " + ", ".join(f"{m:.3f}" for m in medians))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the realtime and lockstep measurements; print, and write JSON if asked."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=300.0,
                        help="measured realtime seconds (default 300)")
    parser.add_argument("--warmup", type=float, default=5.0, help="seconds before measuring")
    parser.add_argument("--rate", type=float, default=50.0, help="simulator rate (Hz)")
    parser.add_argument("--lockstep-duration", type=float, default=60.0,
                        help="simulated seconds of the lockstep run (0: skip it)")
    parser.add_argument("--floor-duration", type=float, default=30.0,
                        help="seconds of the echo-node floor run (0: skip it)")
    parser.add_argument("--cpu-wakeup-latency-us", type=int, default=-1,
                        help="the nodes' cpu_wakeup_latency_us (default -1: no PM QoS request; "
                             "the simulator holds it in the echo run too)")
    parser.add_argument("--probe-odometry", action="store_true",
                        help="the probe also listens to odometry (adds the probe's own rows; "
                             "its deserialization then competes with the controller)")
    parser.add_argument("--baseline", action="append", default=[], metavar="[LABEL=]INSTALL",
                        help="side by side: a colcon install directory of another checkout "
                             "whose controller runs against this install's (no lockstep); "
                             "repeatable, labelled 'before' unless given")
    parser.add_argument("--rounds", type=int, default=3,
                        help="side-by-side rounds (default 3)")
    parser.add_argument("--costmap", action="store_true",
                        help="side by side: also this install's controller with use_costmap "
                             "true, every controller run with benchmarks/costmap_node.py "
                             "publishing a 200 x 200 local costmap at 2 Hz (no --baseline "
                             "needed)")
    parser.add_argument("--json", type=Path, help="write the results here")
    parser.add_argument("--workdir", type=Path, default=Path("runs/latency"),
                        help="process logs and the ground-truth log (default runs/latency)")
    args = parser.parse_args(argv)
    for name in ("duration", "rate"):
        if not getattr(args, name) > 0.0:
            parser.error(f"--{name} must be positive")
    if min(args.warmup, args.lockstep_duration, args.floor_duration) < 0.0:
        parser.error("--warmup, --lockstep-duration and --floor-duration must not be negative")
    if args.rounds < 1:
        parser.error("--rounds must be at least 1")
    args.workdir.mkdir(parents=True, exist_ok=True)
    results: dict[str, Any] = {"options": {k: (str(v) if isinstance(v, Path) else v)
                                           for k, v in vars(args).items()},
                               "cores": os.cpu_count()}
    if args.baseline or args.costmap:
        baselines = []
        for number, text in enumerate(args.baseline, 1):
            label, _, path = text.rpartition("=")
            label = label or ("before" if len(args.baseline) == 1 else f"before{number}")
            if label in ("now", "floor") or label in dict(baselines):
                parser.error(f"--baseline label {label!r} is taken")
            install = Path(path).resolve()
            package_prefix(install)  # a wrong directory fails before any run
            baselines.append((label, install))
        args.baseline = baselines
        results["side_by_side"] = side_by_side(args)
        text = side_by_side_report(results["side_by_side"])
    else:
        text = measure(args, results)
    print(text)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=2, sort_keys=True) + "\n")
        print(f"wrote {args.json}")
    return 0


def measure(args: argparse.Namespace, results: dict[str, Any]) -> str:
    """The realtime, floor and lockstep runs into ``results``; their report."""
    results["realtime"] = realtime_run(args, args.workdir, "controller", args.duration)
    if args.floor_duration > 0.0:
        results["floor"] = realtime_run(args, args.workdir, "echo", args.floor_duration)
    if args.lockstep_duration > 0.0:
        results["lockstep"] = lockstep_run(args, args.workdir)
    results["lockstep_realtime_factor"] = (results.get("lockstep") or {}).get("realtime_factor")
    results["targets"] = evaluate(results)
    return report(results)


if __name__ == "__main__":
    raise SystemExit(main())
