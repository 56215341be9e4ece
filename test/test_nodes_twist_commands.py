# SPDX-License-Identifier: Apache-2.0
"""command_type twist over DDS: unstamped geometry_msgs/Twist on cmd_vel, as Jazzy's Nav2 takes.

Real controller, simulator and recorder processes (installed executables, own ROS_DOMAIN_ID,
loopback discovery) with ``command_type: twist``, realtime; the test process publishes the
path and watches the graph. The robot drives the path on Twist commands, the graph shows
cmd_vel as geometry_msgs/msg/Twist only, a TwistStamped subscriber hears nothing, and the
recorded bag evaluates, plots and replay-checks exactly (by the step records' send times).
The controller warns once about a subscriber of another type (DDS itself says nothing). A
lockstep simulator refuses unstamped commands at start.
"""

from __future__ import annotations

import subprocess

import numpy as np
import pytest
from ament_index_python.packages import get_package_share_path
from cli_helpers import cli
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry, Path
from ros_processes import RosProbe, installed_executable, ros_environment
from ros_rig import ros_args

from mpc_tracker.analysis.evaluation import load_run
from mpc_tracker.messages import MessageBuilder, rclpy_types
from mpc_tracker.nodes.qos import qos_profile
from mpc_tracker.topics import COMMAND_VELOCITY, ODOMETRY_SUBSCRIPTION, REFERENCE_PATH

PARAMS = get_package_share_path("mpc_tracker") / "config" / "params.yaml"
TIMEOUT = 60.0  # s for the robot to start and drive (2 cores, other suites running)
MESSAGES = MessageBuilder(rclpy_types)
TWIST = "geometry_msgs/msg/Twist"


def straight_path(length: float) -> Path:
    """A geometric path along x from the origin (the robot's start), headings unknown."""
    x = np.arange(0.0, length + 1e-9, 0.5)
    return MESSAGES.path(0, "map", np.column_stack([x, 0 * x, np.full_like(x, np.nan)]))




@pytest.fixture
def twist_run(ros_domain, ros_processes, tmp_path):
    """Recorder, controller and realtime simulator with command_type twist; a driven path."""
    env = ros_environment(ros_domain)
    bag = tmp_path / "bag"
    ros_processes.start("recorder", [installed_executable("recorder"), "--ros-args",
                                     "-p", f"bag_path:={bag}"], env)
    ros_processes.start("controller", [installed_executable("controller"), *ros_args(
        PARAMS, {"command_type": "twist"})], env)
    ros_processes.start("simulator", [installed_executable("simulator"), *ros_args(
        PARAMS, {"command_type": "twist", "mode": "realtime", "rate": 50.0})], env)
    probe = RosProbe(ros_domain)
    try:
        reliable = qos_profile(COMMAND_VELOCITY.qos)
        twists: list = probe.collect(Twist, COMMAND_VELOCITY.name, reliable)
        odometry: list = probe.collect(Odometry, "odom", qos_profile(ODOMETRY_SUBSCRIPTION))
        publisher = probe.node.create_publisher(Path, REFERENCE_PATH.name,
                                                qos_profile(REFERENCE_PATH.qos))
        publisher.publish(straight_path(30.0))
        probe.wait_for(lambda: odometry and odometry[-1].pose.pose.position.x > 8.0, TIMEOUT,
                       "the robot driving 8 m along the path")
        yield probe, ros_processes, twists, odometry, bag, ros_domain
    finally:
        probe.close()


def test_the_robot_drives_on_unstamped_twist_and_nothing_is_stamped(twist_run):
    probe, processes, twists, odometry, _, domain_id = twist_run
    assert max(msg.linear.x for msg in twists) > 1.0
    assert abs(odometry[-1].pose.pose.position.y) < 0.2  # on the path, not just moving
    # The recorder switched its cmd_vel subscription to Twist once it saw the publisher:
    # then every endpoint on cmd_vel (controller, simulator, recorder, this probe) is Twist.
    probe.wait_for(lambda: dict(probe.node.get_topic_names_and_types()).get("/cmd_vel")
                   == [TWIST], 10.0, "cmd_vel as geometry_msgs/msg/Twist only")
    publishers = probe.node.get_publishers_info_by_topic("/cmd_vel")
    assert [(p.node_name, p.topic_type) for p in publishers] == [("controller", TWIST)]
    assert "command_type twist: sending geometry_msgs/msg/Twist on /cmd_vel (unstamped" in \
        processes.log("controller")
    # A participant takes one type per topic name: the TwistStamped listener is another one.
    listener = RosProbe(domain_id, "stamped_listener")
    try:
        stamped: list = listener.collect(TwistStamped, COMMAND_VELOCITY.name,
                                         qos_profile(COMMAND_VELOCITY.qos))
        listener.wait_for(lambda: listener.node.get_publishers_info_by_topic("/cmd_vel"), 10.0,
                          "the controller's publisher seen by the TwistStamped listener")
        mark = len(twists)
        probe.wait_for(lambda: len(twists) > mark + 50, 10.0, "50 more Twist commands")
        assert stamped == []
        # DDS says nothing about a reader of another type; the controller does, once.
        warning = ("/cmd_vel: /stamped_listener subscribes geometry_msgs/msg/TwistStamped but "
                   "command_type twist sends geometry_msgs/msg/Twist: it gets no commands; "
                   "command_type twist_stamped sends TwistStamped (what twist meant before)")
        probe.wait_for(lambda: warning in processes.log("controller"), 10.0,
                       "the controller's WARN about the TwistStamped subscriber")
    finally:
        listener.close()
    log = processes.log("controller")
    assert log.count(warning) == 1
    assert "/recorder subscribes" not in log  # it switched to Twist before two checks passed


def test_the_recorded_bag_of_twist_commands_evaluates_and_plots(twist_run, tmp_path, capsys):
    probe, processes, twists, _, bag, _ = twist_run
    processes.stop_all()  # SIGINT: the recorder completes the bag
    assert "is published as geometry_msgs/msg/Twist" in processes.log("recorder")
    run = load_run(bag)
    assert not run.stamped_commands and run.command_topic == "/cmd_vel"
    assert len(run.answered_steps()) > 100
    assert max(float(c[0]) for c in run.commands.values()) > 1.0
    code, out, err = cli(capsys, "evaluate", bag)
    assert code == 0, err
    assert "cross_track_rms_m" in out
    code, out, err = cli(capsys, "plot", bag, "--out", tmp_path / "plot.png")
    assert code == 0, err
    assert (tmp_path / "plot.png").stat().st_size > 10_000
    # The controller's step records and the send times the recorder keeps say which step
    # sent each command: the replay is compared exactly.
    assert run.command_pairing == "send time" and run.step_records
    code, out, err = cli(capsys, "replay-check", bag, "--tolerance", "0")
    assert code == 0, out + err
    assert "ok: largest 0 " in out
    assert int(out.split("compared ")[1].split()[0]) > 100, out


def test_a_lockstep_simulator_refuses_unstamped_commands_with_exit_2(ros_domain):
    result = subprocess.run(
        [installed_executable("simulator"), *ros_args(
            PARAMS, {"command_type": "twist", "mode": "lockstep"})],
        env=ros_environment(ros_domain), capture_output=True, text=True, timeout=60)
    assert result.returncode == 2, result.stdout + result.stderr
    lines = result.stderr.strip().splitlines()
    assert lines == ["simulator: error: lockstep needs stamped commands: command_type "
                     "twist_stamped, ackermann or both (twist is unstamped: realtime only)"], \
        result.stderr
