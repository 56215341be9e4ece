# SPDX-License-Identifier: Apache-2.0
"""``mpc-tracker run``: the ROS nodes as processes (what the launch file starts), then metrics.

For machines without ``ros2 launch``: starts the installed ``recorder`` (into ``DIR/bag``),
then the ``path_publisher``, ``controller`` and ``simulator`` executables (found through the
ament index, as ``ros2 run`` finds them), each in its own process group with its output in
``DIR/logs/``, waits until the simulator has simulated the duration and exits, then stops the
others with SIGINT (SIGTERM, SIGKILL if they do not go), and draws ``DIR/plot.png`` from the
bag. The metrics come from the simulator's ground-truth log
(``DIR/ground_truth.csv``): the simulator writes one row per step as it simulates, so they do
not depend on DDS delivering anything to this command, and a cut-short run still has its log.

Processes run with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless the environment says
otherwise, and on the environment's ``ROS_DOMAIN_ID`` or, without one, on the first id in
1..100 that no other run or test holds (:mod:`mpc_tracker.commands.ros_domain`'s lock on
``/tmp/mpc_tracker_ros_domain_<id>.lock``, which the tests take too).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import re
import shutil
import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mpc_tracker.analysis.metrics import path_metrics, tracking_metrics
from mpc_tracker.commands.bag import plot_run_bag
from mpc_tracker.commands.common import (
    CommandError,
    add_params_argument,
    load_values,
    output_directory,
    write_json,
    writing,
)
from mpc_tracker.commands.ros_domain import DomainIdError, acquire_domain_id
from mpc_tracker.commands.simulate import check_plant
from mpc_tracker.control.mpc import MpcSettings
from mpc_tracker.control.reference import PathError, PathReference, path_reference
from mpc_tracker.nodes.run_log import RunLogError, read_ground_truth
from mpc_tracker.params import ros_value
from mpc_tracker.sim.manoeuvres import MANOEUVRE_SCENARIOS, scenario_poses
from mpc_tracker.sim.scenarios import STUDY_RUNS, TRACKS, is_track, track
from mpc_tracker.topics import lockstep_refusal, velocity_command

PACKAGE = "mpc_tracker"
NODES = ("path_publisher", "controller", "simulator")
TRACK_DURATION = 60.0  # s
REALTIME_START_DELAY = 2.0  # s: the timed reference starts once the nodes are up
STOP_GRACE = 5.0  # s per signal


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``run`` subcommand."""
    parser = subparsers.add_parser(
        "run", help="run the ROS nodes (simulator, path_publisher, controller) as processes"
    )
    parser.add_argument("--scenario", required=True, metavar="NAME",
                        help=f"one of {', '.join([*STUDY_RUNS, *TRACKS, *MANOEUVRE_SCENARIOS])} "
                        "or file:PATH.csv")
    parser.add_argument("--duration", type=float,
                        help=f"simulated seconds (default: a study run's, {TRACK_DURATION:g} "
                        "for a track)")
    add_params_argument(parser)
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                        help="lockstep: deterministic, faster than real time (default)")
    parser.add_argument("--rate", type=float,
                        help="simulator rate in Hz (default: 1/step_time in lockstep, as "
                        "`simulate` steps; the parameter file's rate in realtime)")
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.add_argument("--replace", action="store_true",
                        help="replace the bag an earlier run left in the output directory "
                        "(without it such a bag is kept and the run refused)")
    parser.set_defaults(func=run)


# -- environment -------------------------------------------------------------------------------
def installed_prefix() -> Path:
    """Install prefix of mpc_tracker in the ament index, or a one-line error."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        prefix = Path(get_package_prefix(PACKAGE))
    except PackageNotFoundError:
        raise CommandError(
            "mpc_tracker is not installed in the ament index: build it and source "
            "install/setup.bash"
        ) from None
    for name in (*NODES, "recorder"):
        executable = prefix / "lib" / PACKAGE / name
        if not os.access(executable, os.X_OK):
            raise CommandError(
                f"{executable} is not installed: rebuild the package (make setup, or colcon build)"
            )
    return prefix


# -- the ROS graph the run joins ----------------------------------------------------------------
# s: how long to listen for other participants before starting; beyond the first second
# Fast DDS re-announces a participant every few seconds, so a lost first exchange costs that.
GRAPH_CHECK_WAIT = 3.5
GRAPH_TOPICS = ("/odom", "/cmd_vel", "/ackermann_cmd", "/reference_path", "/clock")


def foreign_publishers(domain_id: int, wait: float = GRAPH_CHECK_WAIT) -> list[str]:
    """Nodes already publishing a run's topics on ``domain_id``, as ``/node on /topic``.

    Two runs (or a run and a robot) on one domain would drive each other's simulators and
    record each other's messages, so the run looks before it starts anything.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    context = Context()
    rclpy.init(context=context, domain_id=domain_id,
               signal_handler_options=SignalHandlerOptions.NO)
    found: list[str] = []
    try:
        node = rclpy.create_node("mpc_tracker_run_graph_check", context=context,
                                 start_parameter_services=False, enable_rosout=False)
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline:
            time.sleep(0.1)
            found = [f"{info.node_namespace.rstrip('/')}/{info.node_name} on {topic}"
                     for topic in GRAPH_TOPICS
                     for info in node.get_publishers_info_by_topic(topic)]
            # An endpoint is discovered before its node's name: wait for the names.
            if found and not any("_UNKNOWN_" in name for name in found):
                break
        node.destroy_node()
    finally:
        context.try_shutdown()
    return found


# -- what each node gets ------------------------------------------------------------------------
def track_reference(name: str, values: dict[str, Any]) -> PathReference:
    """The geometric reference the controller builds from a track's path."""
    try:
        poses = track(name).poses
        reference = path_reference(poses, None, values)
    except PathError as error:
        raise CommandError(str(error)) from None
    if not isinstance(reference, PathReference):
        raise CommandError(f"track {name!r} is not a geometric path")
    return reference


def track_start(reference: PathReference, step_time: float) -> tuple[np.ndarray, float]:
    """Where a track run starts: on the path, at rest, heading and steering of the reference.

    As the offline ``run_track`` starts.
    """
    state = np.array([*reference.path.xy[0], reference.heading.heading[0]])
    steering = float(reference.horizon(0.0, state, 1, step_time).inputs[0, 1])
    return state, steering


def manoeuvre_start(name: str, values: dict[str, Any]) -> tuple[np.ndarray, float]:
    """Where a manoeuvre run starts: at rest at its first pose, steering as it begins.

    As the offline ``run_manoeuvre`` starts (its first segment's reference state and first
    steering angle).
    """
    try:
        reference = path_reference(scenario_poses(name, values), None, values)
    except PathError as error:
        raise CommandError(str(error)) from None
    first = reference.segments[0]
    state = first.states_along(np.array([0.0]))[0]
    steering = float(reference.horizon(0.0, state, 1, values["step_time"]).inputs[0, 1])
    return state, steering


def node_overrides(
    scenario: str, mode: str, duration: float, rate: float, out: Path, values: dict[str, Any]
) -> tuple[dict[str, dict[str, Any]], float]:
    """``-p`` overrides per node, and the ROS time (s) at which a timed reference starts.

    A study run's trajectory outlasts the run by the MPC's horizon and a second, so the
    run's last steps still see a moving reference, as the offline run does.
    """
    lockstep = mode == "lockstep"
    # Lockstep: simulated time starts at 0 and waits there for the first command, so the
    # trajectory starts at 0 too. Realtime: a few seconds from now, once the nodes are up.
    start = 0.0 if lockstep else time.time() + REALTIME_START_DELAY
    sim_time = {"use_sim_time": lockstep}
    path: dict[str, Any] = {**sim_time, "scenario": scenario}
    if scenario in STUDY_RUNS:
        run = STUDY_RUNS[scenario]
        initial, (speed, steering) = run.initial_state, run.reference_input
        horizon = values["horizon_steps"] * values["step_time"]
        path.update(trajectory_start_time=start, trajectory_duration=duration + horizon + 1.0)
    elif scenario in MANOEUVRE_SCENARIOS:
        state, steering = manoeuvre_start(scenario, values)
        initial, speed, start = state.tolist(), 0.0, -math.inf
    else:
        state, steering = track_start(track_reference(scenario, values), values["step_time"])
        initial, speed, start = state.tolist(), 0.0, -math.inf
    x, y, yaw = initial
    simulator = {
        "mode": mode, "rate": rate,
        "stop_after": duration + (0.0 if lockstep or scenario not in STUDY_RUNS
                                  else REALTIME_START_DELAY),
        "initial_x": x, "initial_y": y, "initial_yaw": yaw,
        "initial_speed": speed, "initial_steering": steering,
        "ground_truth_log": str(out / "ground_truth.csv"),
    }
    controller = {**sim_time}
    if scenario in MANOEUVRE_SCENARIOS:
        controller["allow_reversing"] = True
    return {"path_publisher": path, "controller": controller, "simulator": simulator}, start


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
    logs: Path, names: tuple[str, ...] = NODES,
) -> list[NodeProcess]:
    """Start the nodes ``names`` (default every node), each leading its own process group."""
    logs.mkdir(parents=True, exist_ok=True)
    started = []
    for name in names:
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


# -- the recorder -------------------------------------------------------------------------------
RUN_SOURCE = "mpc-tracker run"
RECORDER_READY = "recording "  # the recorder's first log line once its subscriptions exist
RECORDER_START_LIMIT = 20.0  # s


def _yaml_strings(items: list[str]) -> str:
    """A YAML flow sequence of single-quoted strings, as ``-p name:=[...]`` reads it."""
    return "[" + ", ".join("'" + item.replace("'", "''") + "'" for item in items) + "]"


def earlier_bag(out: Path, replace: bool = False) -> Path | None:
    """A bag at ``out/bag`` that the run may remove (with ``replace``), or None if there is none.

    The recorder never overwrites a bag: one there is an error, unless ``replace`` is given and
    it is the bag of an earlier ``run``.
    """
    from mpc_tracker.bag import BagError
    from mpc_tracker.bag.metadata import read_metadata_file
    from mpc_tracker.bag.run_bag import SOURCE_KEY

    bag = out / "bag"
    if not bag.exists():
        return None
    try:
        own = (read_metadata_file(bag).custom_data or {}).get(SOURCE_KEY) == RUN_SOURCE
    except BagError:
        own = False
    if not own:
        raise CommandError(f"{bag} exists and is not the bag of an earlier run: not "
                           "overwriting it")
    if not replace:
        raise CommandError(f"{bag} holds the bag of an earlier run and a bag is never "
                           "overwritten: move it, use another --out, or pass --replace")
    return bag


def remove_earlier_bag(bag: Path) -> None:
    """Remove the earlier run's bag (``--replace``), saying so."""
    try:
        shutil.rmtree(bag)
    except OSError as error:
        raise CommandError(f"cannot remove the earlier run's bag {bag}: "
                           f"{error.strerror}") from None
    print(f"removed the earlier run's bag {bag} (--replace)")


def start_run_recorder(prefix: Path, out: Path, mode: str, values: dict[str, Any],
                       scenario: str, env: dict[str, str], logs: Path) -> Any:
    """Start the recorder of ``mpc-tracker run`` into ``out/bag`` and wait until it listens.

    It records the run's topics with the commands of the controller's ``command_type``
    (cmd_vel, ackermann_cmd or both). The bag stores the controller's parameters and, for a
    study run, the reference robot the run is judged against. ``out/bag`` must not exist
    (:func:`clear_bag_path`).
    """
    from mpc_tracker.bag.run_bag import (
        PARAMETERS_KEY,
        REFERENCE_KEY,
        SOURCE_KEY,
        reference_robot_data,
        run_topics,
    )
    bag = out / "bag"
    if bag.exists():
        raise CommandError(f"{bag} exists: a bag is never overwritten")
    custom = [f"{SOURCE_KEY}={RUN_SOURCE}", f"{PARAMETERS_KEY}={json.dumps(values)}"]
    if scenario in STUDY_RUNS:
        custom.append(f"{REFERENCE_KEY}={reference_robot_data(STUDY_RUNS[scenario])}")
    recorded = [topic.relative_name() for topic in run_topics(values["command_type"])]
    command = [str(prefix / "lib" / PACKAGE / "recorder"), "--ros-args",
               "-p", f"bag_path:={bag}", "-p", "compression:=zstd",
               "-p", f"use_sim_time:={'true' if mode == 'lockstep' else 'false'}",
               "-p", f"topics:={_yaml_strings(recorded)}",
               "-p", f"custom_data:={_yaml_strings(custom)}"]
    logs.mkdir(parents=True, exist_ok=True)
    log = logs / "recorder.log"
    with log.open("wb") as handle:
        process = subprocess.Popen(command, env=env, stdin=subprocess.DEVNULL, stdout=handle,
                                   stderr=subprocess.STDOUT, start_new_session=True)
    recorder = NodeProcess("recorder", command, process, log)
    deadline = time.monotonic() + RECORDER_START_LIMIT
    while RECORDER_READY not in log.read_text(errors="replace"):
        if process.poll() is not None:
            raise CommandError(f"recorder exited with {process.returncode}: {recorder.tail()}")
        if time.monotonic() > deadline:
            process.kill()
            raise CommandError(f"the recorder did not start within {RECORDER_START_LIMIT:g} s")
        time.sleep(0.05)
    return recorder


RECORDER_GATE_LIMIT = 30.0  # s
CONTROLLER_PATH_LIMIT = 60.0  # s: a controller starting and building the run's path
TAKEN_PATH = re.compile(r"\[controller\]: new (path|timed trajectory): ")


def wait_for_controller_path(nodes: list[Any]) -> None:
    """Until the controller's log says it took the run's path.

    A realtime run lasts ``--duration`` of wall time from the simulator's start: on a loaded
    machine the controller's start (its path worker, its FollowPath process) and the path's
    build took longer than a 6 s run, which then had no command at all.
    """
    controller = next(node for node in nodes if node.name == "controller")
    deadline = time.monotonic() + CONTROLLER_PATH_LIMIT
    while not TAKEN_PATH.search(controller.log.read_text(errors="replace")):
        for node in nodes:
            if node.process.poll() is not None:
                raise CommandError(f"{node.name} exited with {node.process.returncode}: "
                                   f"{node.tail()}")
        if time.monotonic() > deadline:
            raise CommandError(f"the controller took no path within {CONTROLLER_PATH_LIMIT:g} s "
                               "(see logs/controller.log)")
        time.sleep(0.05)


def wait_for_recorder(nodes: list[Any], gate: tuple[str, ...] = ("simulator", "controller")
                      ) -> None:
    """Until the recorder receives messages of the ``gate`` nodes ("path" for the path).

    A node started after the recorder may take seconds to discover it (new participants
    learn of old ones from their periodic announcements), and a lockstep run is over in
    about as long. In lockstep the simulator re-sends its first step and the controller
    reports that it waits for a path, so their messages arriving show that the recorder
    hears both before the path starts the run; the latched path itself arrives when the
    recorder discovers the path publisher.
    """
    from mpc_tracker import topics
    from mpc_tracker.bag.run_bag import RUN_TOPICS

    specs = {"simulator": (topics.CLOCK, topics.ODOMETRY, topics.GROUND_TRUTH),
             "controller": (topics.DIAGNOSTICS,), "path": (topics.REFERENCE_PATH,)}
    wanted = [spec for name in gate for spec in specs[name]]
    recorder = next(node for node in nodes if node.name == "recorder")
    needed = [f"recording {t.name()} " for t in RUN_TOPICS if t.spec in wanted]
    deadline = time.monotonic() + RECORDER_GATE_LIMIT
    while True:
        text = recorder.log.read_text(errors="replace")
        if all(line in text for line in needed):
            return
        for node in nodes:
            if node.process.poll() is not None and node.name != "simulator":
                raise CommandError(f"{node.name} exited with {node.process.returncode}: "
                                   f"{node.tail()}")
        if time.monotonic() > deadline:
            missing = [line.split()[1] for line in needed if line not in text]
            raise CommandError(f"the recorder received nothing on {', '.join(missing)} within "
                               f"{RECORDER_GATE_LIMIT:g} s (see logs/)")
        time.sleep(0.05)


# -- metrics ------------------------------------------------------------------------------------
def run_metrics(
    scenario: str, values: dict[str, Any], log_path: Path, start: float
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Metrics of the ground truth, as ``simulate`` reports them.

    Errors against a study run's reference robot, or cross-track errors to a track.
    """
    try:
        log = read_ground_truth(log_path)
    except RunLogError as error:
        raise CommandError(str(error)) from None
    keep = log["time"] >= start - 1e-9
    if not np.any(keep):
        raise CommandError(f"{log_path} has no step after the reference started")
    times = log["time"][keep] - (start if math.isfinite(start) else log["time"][0])
    states, commands = log["states"][keep], log["commands"][keep]
    settings = MpcSettings.from_parameters(values)
    series: dict[str, Any] = {"times": times, "states": states, "commands": commands}
    if scenario in STUDY_RUNS:
        reference = STUDY_RUNS[scenario].reference(settings.geometry).state_at(times)
        metrics = tracking_metrics(times, states, reference, commands, settings.input_lower,
                                   settings.input_upper, 0, np.array([]))
        series.update(reference=reference, path_xy=None)
    else:
        path = track_reference(scenario, values)
        end = path.path.xy[-1]
        goal = bool(not path.closed and np.hypot(*(states[-1, :2] - end)) <=
                    values["goal_tolerance"] + 0.05 and log["applied"][keep][-1, 0] < 0.01)
        metrics = path_metrics(path.cross_track_distance(states[:, :2]), commands,
                               settings.input_lower, settings.input_upper, goal, 0,
                               np.array([]))
        if path.closed:
            del metrics["goal_reached"]  # a closed track has no goal; it loops
        series.update(reference=path.state_at(times), path_xy=path.path.xy)
    # Solver statistics are the controller's: they are in its /diagnostics, not the log.
    del metrics["solver_failures"], metrics["solve_time_ms"]
    metrics["steps"] = int(len(times))
    metrics["source"] = "simulator ground truth (ground_truth.csv)"
    return metrics, series


def manoeuvre_metrics_of_bag(bag: Path, values: dict[str, Any]
                             ) -> tuple[dict[str, Any], dict[str, Any]]:
    """Metrics of a manoeuvre run as ``evaluate`` computes them from its recorded bag.

    Each command judged against its own direction segment's bounds, with the cusp stops and
    the goal errors (the ground-truth log does not say which segment the controller was on).
    """
    from mpc_tracker.analysis.evaluation import evaluate_run, load_run, tracking_series
    from mpc_tracker.bag import BagError

    try:
        recorded = load_run(bag)
        metrics = evaluate_run(recorded, values)
        series = tracking_series(recorded, values)
    except BagError as error:
        raise CommandError(f"the run's bag: {error}") from None
    metrics["steps"] = int(len(series.times))
    metrics["source"] = "the run's bag (as mpc-tracker evaluate)"
    return metrics, {"times": series.times - series.times[0], "states": series.states,
                     "reference": series.reference_states, "commands": series.commands,
                     "path_xy": recorded.paths[-1].poses[:, :2] if recorded.paths else None}


def check_commands(mode: str, controller_type: str, simulator_type: str) -> None:
    """Refuse, before anything starts, a run whose simulator could not take the commands.

    Lockstep matches commands to steps by stamp (unstamped ``twist`` runs with --mode
    realtime), and a simulator listening on cmd_vel for another type would hear nothing.
    """
    refusal = lockstep_refusal(mode, controller_type)
    if refusal:
        raise CommandError(f"{refusal}; or run it with --mode realtime")
    if velocity_command(controller_type) != velocity_command(simulator_type):
        raise CommandError(
            f"command_type {controller_type} for the controller but {simulator_type} for the "
            "simulator: the simulator would hear no cmd_vel commands; set one for both")


def run(args: argparse.Namespace) -> int:
    """Start the nodes, wait for the simulated duration, stop them, write metrics."""
    scenario = args.scenario
    if scenario not in STUDY_RUNS and not is_track(scenario) and (
            scenario not in MANOEUVRE_SCENARIOS):
        raise CommandError(f"unknown scenario {scenario!r}: expected one of "
                           f"{', '.join([*STUDY_RUNS, *TRACKS, *MANOEUVRE_SCENARIOS])} or "
                           "file:PATH.csv")
    if args.duration is not None:
        duration = args.duration
    else:
        duration = STUDY_RUNS[scenario].duration if scenario in STUDY_RUNS else TRACK_DURATION
    if not (math.isfinite(duration) and duration > 0.0):
        raise CommandError(f"--duration must be positive, got {duration}")
    values = load_values(args.params, "controller")  # also checks the file
    if scenario in MANOEUVRE_SCENARIOS:  # the controller drives it with allow_reversing
        values["allow_reversing"] = True
    simulator_values = load_values(args.params, "simulator")
    check_plant(simulator_values)  # the simulator's plant, before anything starts
    check_commands(args.mode, values["command_type"], simulator_values["command_type"])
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
    stale = earlier_bag(out, args.replace)  # refused before anything starts

    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    lease = None
    if not env.get("ROS_DOMAIN_ID"):
        try:
            lease = acquire_domain_id()
        except DomainIdError:
            raise CommandError("every ROS_DOMAIN_ID 1..100 is in use: set ROS_DOMAIN_ID") from None
        env["ROS_DOMAIN_ID"] = str(lease.domain_id)
    # The check joins the graph as the nodes will: same domain, same discovery range.
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = env["ROS_AUTOMATIC_DISCOVERY_RANGE"]
    others = foreign_publishers(int(env["ROS_DOMAIN_ID"]))  # a lease ends with the process
    if others:
        if lease is not None:
            lease.release()
        raise CommandError(
            f"ROS_DOMAIN_ID {env['ROS_DOMAIN_ID']} is in use: {', '.join(others)}; a run "
            "there would mix with them: set another ROS_DOMAIN_ID (or unset it) or stop them")
    overrides, start = node_overrides(scenario, args.mode, duration, rate, out, values)
    if stale is not None:
        remove_earlier_bag(stale)
    (out / "ground_truth.csv").unlink(missing_ok=True)
    began = time.monotonic()
    nodes: list[NodeProcess] = []
    record_error: CommandError | None = None
    try:
        nodes = [start_run_recorder(prefix, out, args.mode, values, scenario, env, out / "logs")]
        if args.mode == "lockstep":  # the path starts the run once the recorder hears the rest
            overrides["simulator"]["lockstep_timeout"] = RECORDER_GATE_LIMIT + 30.0
            nodes += start_nodes(prefix, Path(params_file), overrides, env, out / "logs",
                                 ("controller", "simulator"))
            wait_for_recorder(nodes)
            nodes += start_nodes(prefix, Path(params_file), overrides, env, out / "logs",
                                 ("path_publisher",))
        else:  # realtime: the simulator's wall-clock run starts once the controller has a path
            nodes += start_nodes(prefix, Path(params_file), overrides, env, out / "logs",
                                 ("path_publisher", "controller"))
            wait_for_controller_path(nodes)
            nodes += start_nodes(prefix, Path(params_file), overrides, env, out / "logs",
                                 ("simulator",))
        limit = 60.0 + (2.0 * duration if args.mode == "lockstep" else duration + 10.0)
        wait_for_simulator(nodes, limit)
        wait_for_recorder(nodes, ("path",))
    finally:
        stop_nodes(nodes)
        if lease is not None:
            lease.release()
        try:
            write_json(out / "run.json", {
                "scenario": scenario, "mode": args.mode, "duration_s": duration,
                "rate_hz": rate, "ros_domain_id": int(env["ROS_DOMAIN_ID"]),
                "wall_time_s": time.monotonic() - began,
                "processes": [{"name": n.name, "pid": n.process.pid, "command": n.command,
                               "exit_code": n.process.returncode} for n in nodes],
            })
        except OSError as error:  # not raised here: it would hide the run's own failure
            record_error = CommandError(f"cannot write {out / 'run.json'}: {error.strerror}")
    if record_error is not None:
        raise record_error
    if scenario in MANOEUVRE_SCENARIOS:
        metrics, series = manoeuvre_metrics_of_bag(out / "bag", values)
    else:
        metrics, series = run_metrics(scenario, values, out / "ground_truth.csv", start)
    write_json(out / "metrics.json", metrics)
    from mpc_tracker.analysis.plotting import plot_run

    with writing(out / "figure.png"):
        plot_run(out / "figure.png", series["times"], series["states"], series["reference"],
                 series["commands"], title=f"{scenario} through ROS ({args.mode})",
                 reference_path_xy=series["path_xy"])
    plot_run_bag(out)
    if "settling_time_s" in metrics:
        settling = metrics["settling_time_s"]
        summary = (f"position error rms {metrics['position_error_rms_m']:.4f} m, "
                   f"final {metrics['position_error_final_m']:.2e} m, "
                   f"settled {'never' if settling is None else f'at {settling:.1f} s'}")
    else:
        summary = (f"cross-track rms {metrics['cross_track_rms_m']:.4f} m, "
                   f"max {metrics['cross_track_max_m']:.4f} m"
                   + (f", goal reached: {metrics['goal_reached']}"
                      if "goal_reached" in metrics else ""))
        if "cusps" in metrics:
            largest = metrics.get("cusp_stop_error_max_m")
            summary += (f", {round((metrics['cusps_stopped'] or 0) * metrics['cusps'])}/"
                        f"{metrics['cusps']} cusps stopped within cusp_tolerance"
                        + ("" if largest is None else f" (largest {largest:.4f} m)")
                        + f", goal error {metrics['goal_position_error_m']:.4f} m")
    print(
        f"{scenario} ({args.mode}, {rate:g} Hz, ROS_DOMAIN_ID {env['ROS_DOMAIN_ID']}): "
        f"{metrics['steps']} steps in {time.monotonic() - began:.1f} s, {summary}, "
        f"{metrics['constraint_violations']} constraint violations"
    )
    print(f"wrote {out / 'metrics.json'}, {out / 'figure.png'}, ground_truth.csv, logs/, "
          f"bag/ and plot.png")
    return 0
