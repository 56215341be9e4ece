# SPDX-License-Identifier: Apache-2.0
"""``mpc-tracker run``: the ROS nodes as processes (what the launch file starts), then metrics.

For machines without ``ros2 launch``: starts the installed ``path_publisher``, ``controller``
and ``simulator`` executables (found through the ament index, as ``ros2 run`` finds them),
each in its own process group with its output in ``DIR/logs/``, waits until the simulator
has simulated the duration and exits, then stops the others with SIGINT (SIGTERM, SIGKILL if
they do not go). The metrics come from the simulator's ground-truth log
(``DIR/ground_truth.csv``): the simulator writes one row per step as it simulates, so they do
not depend on DDS delivering anything to this command, and a cut-short run still has its log.

Processes run with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless the environment says
otherwise, and on the environment's ``ROS_DOMAIN_ID`` or, without one, on the first id in
1..100 that no other run or test holds (an exclusive lock on
``/tmp/mpc_tracker_ros_domain_<id>.lock``, the tests' scheme).
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import math
import os
import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from mpc_tracker.commands.common import (
    CommandError,
    add_params_argument,
    load_values,
    output_directory,
    write_json,
)
from mpc_tracker.metrics import tracking_metrics
from mpc_tracker.mpc import MpcSettings
from mpc_tracker.nodes.run_log import RunLogError, read_ground_truth
from mpc_tracker.scenarios import STUDY_RUNS

PACKAGE = "mpc_tracker"
NODES = ("path_publisher", "controller", "simulator")
DOMAIN_LOCK = "/tmp/mpc_tracker_ros_domain_{}.lock"
REALTIME_START_DELAY = 2.0  # s: the timed reference starts once the nodes are up
STOP_GRACE = 5.0  # s per signal


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``run`` subcommand."""
    parser = subparsers.add_parser(
        "run", help="run the ROS nodes (simulator, path_publisher, controller) as processes"
    )
    parser.add_argument("--scenario", required=True, choices=sorted(STUDY_RUNS))
    parser.add_argument("--duration", type=float, help="simulated seconds (default: scenario's)")
    add_params_argument(parser)
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                        help="lockstep: deterministic, faster than real time (default)")
    parser.add_argument("--rate", type=float,
                        help="simulator rate in Hz (default: 1/step_time in lockstep, as "
                        "`simulate` steps; the parameter file's rate in realtime)")
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.set_defaults(func=run)


# -- environment -------------------------------------------------------------------------------
def installed_prefix() -> Path:
    """Install prefix of mpc_tracker in the ament index, or a one-line error."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        return Path(get_package_prefix(PACKAGE))
    except PackageNotFoundError:
        raise CommandError(
            "mpc_tracker is not installed in the ament index: build it and source "
            "install/setup.bash"
        ) from None


def lock_domain_id() -> tuple[int, IO[str]]:
    """The first ROS_DOMAIN_ID in 1..100 nobody holds; the open file keeps the lock."""
    for domain_id in range(1, 101):
        handle = open(DOMAIN_LOCK.format(domain_id), "a")  # noqa: SIM115 - held for the run
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        return domain_id, handle
    raise CommandError("every ROS_DOMAIN_ID 1..100 is in use: set ROS_DOMAIN_ID")


def ros_value(value: Any) -> str:
    """A parameter value as ``-p name:=value`` reads it (floats keep their decimal point)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


# -- what each node gets ------------------------------------------------------------------------
def node_overrides(
    scenario: str, mode: str, duration: float, rate: float, out: Path, horizon: float
) -> tuple[dict[str, dict[str, Any]], float]:
    """``-p`` overrides per node, and the ROS time (s) at which the reference starts.

    The published trajectory outlasts the run by the MPC's horizon (``horizon`` s) and a
    second, so the run's last steps still see a moving reference, as the offline run does.
    """
    run = STUDY_RUNS[scenario]
    x, y, yaw = run.initial_state
    speed, steering = run.reference_input
    lockstep = mode == "lockstep"
    # Lockstep: simulated time starts at 0 and waits there for the first command, so the
    # trajectory starts at 0 too. Realtime: a few seconds from now, once the nodes are up.
    start = 0.0 if lockstep else time.time() + REALTIME_START_DELAY
    sim_time = {"use_sim_time": lockstep}
    simulator = {
        "mode": mode, "rate": rate,
        "stop_after": duration + (0.0 if lockstep else REALTIME_START_DELAY),
        "initial_x": x, "initial_y": y, "initial_yaw": yaw,
        "initial_speed": speed, "initial_steering": steering,
        "ground_truth_log": str(out / "ground_truth.csv"),
    }
    path = {**sim_time, "scenario": scenario, "trajectory_start_time": start,
            "trajectory_duration": duration + horizon + 1.0}
    return {"path_publisher": path, "controller": sim_time, "simulator": simulator}, start


# -- processes ----------------------------------------------------------------------------------
@dataclass
class NodeProcess:
    """One started executable."""

    name: str
    command: list[str]
    process: subprocess.Popen
    log: Path

    def tail(self, lines: int = 5) -> str:
        """The last lines it printed, for an error message."""
        text = self.log.read_text(errors="replace").strip().splitlines()
        return " | ".join(text[-lines:])


def start_nodes(
    prefix: Path, params_file: Path, overrides: dict[str, dict[str, Any]], env: dict[str, str],
    logs: Path,
) -> list[NodeProcess]:
    """Start every node, each leading its own process group."""
    logs.mkdir(parents=True, exist_ok=True)
    started = []
    for name in NODES:
        command = [str(prefix / "lib" / PACKAGE / name), "--ros-args",
                   "--params-file", str(params_file)]
        for key, value in overrides[name].items():
            command += ["-p", f"{key}:={ros_value(value)}"]
        log = logs / f"{name}.log"
        with log.open("wb") as handle:
            process = subprocess.Popen(command, env=env, stdin=subprocess.DEVNULL,
                                       stdout=handle, stderr=subprocess.STDOUT,
                                       start_new_session=True)
        started.append(NodeProcess(name, command, process, log))
    return started


def stop_nodes(nodes: list[NodeProcess]) -> None:
    """SIGINT, then SIGTERM, then SIGKILL, each to the groups still running."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        running = [n for n in nodes if n.process.poll() is None]
        if not running:
            return
        for node in running:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(node.process.pid, sig)
        deadline = time.monotonic() + STOP_GRACE
        for node in running:
            with contextlib.suppress(subprocess.TimeoutExpired):
                node.process.wait(timeout=max(0.0, deadline - time.monotonic()))


def wait_for_simulator(nodes: list[NodeProcess], limit: float) -> None:
    """Until the simulator exits; a node that dies first or a run over ``limit`` s fails."""
    by_name = {node.name: node for node in nodes}
    deadline = time.monotonic() + limit
    while time.monotonic() < deadline:
        code = by_name["simulator"].process.poll()
        if code is not None:
            if code != 0:
                raise CommandError(f"simulator exited with {code}: {by_name['simulator'].tail()}")
            return
        for node in nodes:
            code = node.process.poll()
            if code is not None:
                raise CommandError(f"{node.name} exited with {code}: {node.tail()}")
        time.sleep(0.1)
    raise CommandError(f"the simulator did not finish within {limit:.0f} s (see logs/)")


# -- metrics ------------------------------------------------------------------------------------
def run_metrics(
    scenario: str, values: dict[str, Any], log_path: Path, start: float
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Tracking metrics of the ground truth against the scenario's reference robot."""
    try:
        log = read_ground_truth(log_path)
    except RunLogError as error:
        raise CommandError(str(error)) from None
    keep = log["time"] >= start - 1e-9
    if not np.any(keep):
        raise CommandError(f"{log_path} has no step after the reference started")
    times = log["time"][keep] - start
    states, commands = log["states"][keep], log["commands"][keep]
    settings = MpcSettings.from_parameters(values)
    reference = STUDY_RUNS[scenario].reference(settings.geometry).state_at(times)
    metrics = tracking_metrics(times, states, reference, commands, settings.input_lower,
                               settings.input_upper, 0, np.array([]))
    # Solver statistics are the controller's: they are in its /diagnostics, not the log.
    del metrics["solver_failures"], metrics["solve_time_ms"]
    metrics["steps"] = int(len(times))
    metrics["source"] = "simulator ground truth (ground_truth.csv)"
    return metrics, {"times": times, "states": states, "reference": reference,
                     "commands": commands}


def run(args: argparse.Namespace) -> int:
    """Start the nodes, wait for the simulated duration, stop them, write metrics."""
    scenario = args.scenario
    duration = STUDY_RUNS[scenario].duration if args.duration is None else args.duration
    if not (math.isfinite(duration) and duration > 0.0):
        raise CommandError(f"--duration must be positive, got {duration}")
    values = load_values(args.params, "controller")  # also checks the file
    simulator_values = load_values(args.params, "simulator")
    prefix = installed_prefix()
    params_file = args.params or prefix / "share" / PACKAGE / "config" / "params.yaml"
    if args.rate is not None:
        rate = args.rate
    elif args.mode == "lockstep":
        rate = 1.0 / values["step_time"]
    else:
        rate = simulator_values["rate"]
    if not (math.isfinite(rate) and 0.1 <= rate <= 1000.0):
        raise CommandError(f"--rate must be within 0.1..1000 Hz, got {rate}")
    out = output_directory(args.out).resolve()

    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    lock = None
    if not env.get("ROS_DOMAIN_ID"):
        domain_id, lock = lock_domain_id()
        env["ROS_DOMAIN_ID"] = str(domain_id)
    horizon = values["horizon_steps"] * values["step_time"]
    overrides, start = node_overrides(scenario, args.mode, duration, rate, out, horizon)
    (out / "ground_truth.csv").unlink(missing_ok=True)
    began = time.monotonic()
    nodes: list[NodeProcess] = []
    try:
        nodes = start_nodes(prefix, Path(params_file), overrides, env, out / "logs")
        limit = 60.0 + (2.0 * duration if args.mode == "lockstep" else duration + 10.0)
        wait_for_simulator(nodes, limit)
    finally:
        stop_nodes(nodes)
        if lock is not None:
            lock.close()
        write_json(out / "run.json", {
            "scenario": scenario, "mode": args.mode, "duration_s": duration, "rate_hz": rate,
            "ros_domain_id": int(env["ROS_DOMAIN_ID"]),
            "wall_time_s": time.monotonic() - began,
            "processes": [{"name": n.name, "pid": n.process.pid, "command": n.command,
                           "exit_code": n.process.returncode} for n in nodes],
        })
    metrics, series = run_metrics(scenario, values, out / "ground_truth.csv", start)
    write_json(out / "metrics.json", metrics)
    from mpc_tracker.plotting import plot_run

    plot_run(out / "figure.png", series["times"], series["states"], series["reference"],
             series["commands"], title=f"{scenario} through ROS ({args.mode})")
    settling = metrics["settling_time_s"]
    print(
        f"{scenario} ({args.mode}, {rate:g} Hz, ROS_DOMAIN_ID {env['ROS_DOMAIN_ID']}): "
        f"{metrics['steps']} steps in {time.monotonic() - began:.1f} s, "
        f"position error rms {metrics['position_error_rms_m']:.4f} m, "
        f"final {metrics['position_error_final_m']:.2e} m, "
        f"settled {'never' if settling is None else f'at {settling:.1f} s'}, "
        f"{metrics['constraint_violations']} constraint violations"
    )
    print(f"wrote {out / 'metrics.json'}, {out / 'figure.png'}, ground_truth.csv and logs/")
    return 0
