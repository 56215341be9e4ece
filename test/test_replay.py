# SPDX-License-Identifier: Apache-2.0
"""The replay node and recorded runs over real DDS, with the installed executables.

A golden bag's odometry and path replayed into a running controller make it send the
recorded commands again; the replay's options do what they say; ``mpc-tracker run`` leaves a
complete bag and its plot.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import yaml
from bag_helpers import DATA, REPO
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from ros_processes import installed_executable

from mpc_tracker.analysis.evaluation import load_run
from mpc_tracker.bag import BagReader, BagWriter, qos_profile
from mpc_tracker.bag import serialization as m
from mpc_tracker.commands.bag import DEFAULT_TOLERANCE
from mpc_tracker.messages import stamp_nanoseconds

GOLDEN = DATA / "study3_lockstep" / "bag"


def ros_list(items: list[str]) -> str:
    return "[" + ", ".join(items) + "]"


def params_file(path: Path, bag: Path) -> Path:
    """The controller parameters a bag was recorded with, as a ROS 2 parameter file.

    Bags from before twist_stamped have ``command_type: twist``, which sent TwistStamped.
    """
    with BagReader(bag) as reader:
        values = json.loads(reader.metadata.custom_data["mpc_tracker.parameters"])
    if values.get("command_type") == "twist":
        values["command_type"] = "twist_stamped"
    # An empty list (footprint: [], the default) goes in as it is: rclpy leaves it not set,
    # and the controller takes that as the empty list.
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": values}}))
    return path


def test_replayed_odometry_and_path_make_a_controller_send_the_recorded_commands(
        ros_processes, ros_local_env, ros_probe, tmp_path):
    replayed = tmp_path / "replayed"
    ros_processes.start("recorder", [
        installed_executable("recorder"), "--ros-args", "-p", f"bag_path:={replayed}",
        "-p", f"topics:={ros_list(['cmd_vel', '/diagnostics'])}",
    ], ros_local_env)
    ros_processes.start("controller", [
        installed_executable("controller"), "--ros-args",
        "--params-file", str(params_file(tmp_path / "params.yaml", GOLDEN)),
        "-p", "use_sim_time:=true",
    ], ros_local_env)
    # The controller reports at 1 Hz while idle: once the recorder has that, it hears it.
    ros_probe.wait_for(lambda: "recording /diagnostics " in ros_processes.log("recorder"),
                       30.0, "the recorder to hear the controller")
    replay = ros_processes.start("replay", [
        installed_executable("replay"), "--ros-args", "-p", f"bag_path:={GOLDEN}",
        "-p", f"topics:={ros_list(['/odom', '/reference_path'])}", "-p", "clock:=true",
        "-p", "wait_for_subscribers:=30.0", "-p", "paused:=true",
    ], ros_local_env)
    # Real time, and odometry is best-effort, as recorded: the replay sees the controller's
    # subscription before the controller takes its messages (a loaded CI run lost the first
    # three), and the first odometry came while the path was still being built. Paused, the
    # replay sends the latched path; play once the controller has taken it and says its side
    # of the odometry is connected, as the lockstep run had both before its first step.
    ros_probe.wait_for(lambda: "new timed trajectory" in ros_processes.log("controller"),
                       30.0, "the controller to take the replayed path")
    ros_probe.wait_for(lambda: "odom: 1 publisher connected" in ros_processes.log("controller"),
                       30.0, "the controller to connect to the replay's odometry")
    [resumed] = ros_probe.call(SetParameters, "/replay/set_parameters", SetParameters.Request(
        parameters=[Parameter("paused", value=False).to_parameter_msg()])).results
    assert resumed.successful
    assert replay.wait(timeout=120) == 0, ros_processes.log("replay")
    ros_processes.interrupt("controller")
    assert ros_processes.processes["controller"].wait(timeout=30) == 0
    ros_processes.interrupt("recorder")
    assert ros_processes.processes["recorder"].wait(timeout=30) == 0

    golden = load_run(GOLDEN)
    with BagReader(replayed) as reader:
        commands = {}
        for _, msg in reader.decoded(["/cmd_vel"]):
            stamp = stamp_nanoseconds(msg.header.stamp)
            commands.setdefault(stamp, np.array([msg.twist.linear.x, msg.twist.angular.z]))
    steps = golden.answered_steps()
    assert len(steps) == 150
    missing = [s.time for s in steps if s.stamp_ns not in commands]
    assert not missing, f"no command for t = {missing[:5]}"
    difference = max(float(np.max(np.abs(commands[s.stamp_ns] - golden.commands[s.stamp_ns])))
                     for s in steps)
    assert difference <= DEFAULT_TOLERANCE


def feature_bag(path: Path) -> Path:
    """/chatter: 'msg i' every 20 ms for 1 s; /latched (transient_local): 'state' at 0.5 s."""
    string = m.typestore().types["std_msgs/msg/String"]
    with BagWriter(path) as writer:
        chatter = writer.add_topic("/chatter", "std_msgs/msg/String", [qos_profile(depth=100)])
        latched = writer.add_topic("/latched", "std_msgs/msg/String",
                                   [qos_profile(transient_local=True, depth=1)])
        for i in range(50):
            writer.write(chatter, 1_000_000_000 + 20_000_000 * i,
                         m.serialize(string(data=f"msg {i}")))
            if i == 25:
                writer.write(latched, 1_000_000_000 + 20_000_000 * i,
                             m.serialize(string(data="state")))
    return path


def reliable(depth: int, latched: bool = False):
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                  else DurabilityPolicy.VOLATILE))


def test_replay_selects_remaps_offsets_and_publishes_the_clock(
        ros_processes, ros_local_env, ros_probe, tmp_path):
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import String

    bag = feature_bag(tmp_path / "features")
    renamed = ros_probe.collect(String, "/renamed", reliable(100))
    original = ros_probe.collect(String, "/chatter", reliable(100))
    clock = ros_probe.collect(Clock, "/clock", reliable(100))
    replay = ros_processes.start("replay", [
        installed_executable("replay"), "--ros-args", "-p", f"bag_path:={bag}",
        "-p", "topics:=[/chatter]", "-p", "remappings:=['/chatter:=/renamed']",
        "-p", "start_offset:=0.5", "-p", "clock:=true", "-p", "rate:=2.0",
        "-p", "wait_for_subscribers:=30.0",
    ], ros_local_env)
    assert replay.wait(timeout=60) == 0, ros_processes.log("replay")
    ros_probe.wait_for(lambda: len(renamed) >= 25, 10.0, "the replayed messages")
    assert [msg.data for msg in renamed] == [f"msg {i}" for i in range(25, 50)]
    assert original == []
    times = [c.clock.sec * 1_000_000_000 + c.clock.nanosec for c in clock]
    assert times == sorted(times)
    assert times[0] == 1_500_000_000 and times[-1] == 1_980_000_000


def test_replay_loops_and_keeps_latched_topics_for_late_subscribers(
        ros_processes, ros_local_env, ros_probe, tmp_path):
    from std_msgs.msg import String

    bag = feature_bag(tmp_path / "features")
    chatter = ros_probe.collect(String, "/chatter", reliable(100))
    ros_processes.start("replay", [
        installed_executable("replay"), "--ros-args", "-p", f"bag_path:={bag}",
        "-p", "loop:=true", "-p", "rate:=4.0", "-p", "wait_for_subscribers:=30.0",
    ], ros_local_env)
    ros_probe.wait_for(lambda: len(chatter) > 60, 30.0, "a second pass through the bag")
    assert [msg.data for msg in chatter[:50]] == [f"msg {i}" for i in range(50)]
    assert chatter[50].data == "msg 0"
    late = ros_probe.collect(String, "/latched", reliable(1, latched=True))
    ros_probe.wait_for(lambda: late, 30.0, "the latched message for a late subscriber")
    assert late[0].data == "state"
    ros_processes.interrupt("replay", signal.SIGINT)
    assert ros_processes.processes["replay"].wait(timeout=30) == 0


def test_replay_of_a_missing_bag_is_a_one_line_error(
        ros_processes, ros_local_env, tmp_path):
    replay = ros_processes.start("replay", [
        installed_executable("replay"), "--ros-args", "-p", f"bag_path:={tmp_path / 'none'}",
    ], ros_local_env)
    assert replay.wait(timeout=30) == 1
    log = ros_processes.log("replay")
    assert "does not exist" in log and "Traceback" not in log


def test_mpc_tracker_run_leaves_a_complete_bag_and_its_plot(
        ros_local_env, tmp_path):
    out = tmp_path / "run"
    result = subprocess.run(
        [sys.executable, "-m", "mpc_tracker", "run", "--scenario", "study3", "--duration", "3",
         "--out", str(out)],
        cwd=REPO, env=ros_local_env, capture_output=True, text=True, timeout=180, check=False,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert (out / "plot.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    run = load_run(out / "bag")
    assert len(run.steps()) == 30 == len(run.answered_steps())  # every step, none missed
    # The simulator lived until the recorder had its last messages (else they may be lost).
    assert "last messages acknowledged in" in (out / "logs" / "simulator.log").read_text()
    assert run.paths and len(run.ground_truth) >= 30
    check = subprocess.run([sys.executable, "-m", "mpc_tracker", "replay-check", out / "bag"],
                           cwd=REPO, capture_output=True, text=True, timeout=60, check=False)
    assert check.returncode == 0, check.stdout
