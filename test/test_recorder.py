# SPDX-License-Identifier: Apache-2.0
"""The recorder as a real process over real DDS: complete, ordered, robust to being stopped.

Each test runs the installed ``recorder`` executable (what ``ros2 run mpc_tracker recorder``
starts) on its own locked ROS_DOMAIN_ID with loopback discovery, and publishes into it from a
probe node in the test process.
"""

from __future__ import annotations

import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from bag_helpers import REPO, normalized, read_with_mcap, read_with_rosbags
from ros_processes import installed_executable

from mpc_tracker.bag import BagReader, IncompleteBagError
from mpc_tracker.bag.repair import scan_mcap

FLUSH_PERIOD = 0.2  # s


def reliable(depth: int):
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE)


def start_recorder(processes, env, bag: Path, topics: list[str], **extra):
    args = ["--ros-args", "-p", f"bag_path:={bag}", "-p", f"topics:=[{', '.join(topics)}]",
            "-p", f"flush_period:={FLUSH_PERIOD}"]
    for name, value in extra.items():
        args += ["-p", f"{name}:={value}"]
    return processes.start("recorder", [installed_executable("recorder"), *args], env)


def wait_matched(probe, publisher, what: str) -> None:
    probe.wait_for(lambda: publisher.get_subscription_count() > 0, 20.0,
                   f"the recorder to subscribe to {what}")


def stop(processes, name: str, sig: int) -> int:
    processes.interrupt(name, sig)
    return processes.processes[name].wait(timeout=30)


def test_n_messages_into_a_running_recorder_are_all_in_the_bag_in_order(
        ros_processes, ros_local_env, ros_probe, tmp_path):
    from geometry_msgs.msg import TwistStamped
    from std_msgs.msg import String

    count = 300
    bag = tmp_path / "bag"
    start_recorder(ros_processes, ros_local_env, bag, ["chatter", "cmd_vel"])
    chatter = ros_probe.node.create_publisher(String, "chatter", reliable(count))
    commands = ros_probe.node.create_publisher(TwistStamped, "cmd_vel", reliable(count))
    wait_matched(ros_probe, chatter, "chatter")  # found through the graph (any type)
    wait_matched(ros_probe, commands, "cmd_vel")  # one of the run's topics: subscribed at once
    for i in range(count):
        chatter.publish(String(data=f"msg {i}"))
        command = TwistStamped()
        command.header.stamp.sec = i
        command.twist.linear.x = float(i)
        commands.publish(command)
    from rclpy.duration import Duration

    assert chatter.wait_for_all_acked(Duration(seconds=10.0))
    assert commands.wait_for_all_acked(Duration(seconds=10.0))
    assert stop(ros_processes, "recorder", signal.SIGINT) == 0, ros_processes.log("recorder")

    with BagReader(bag) as reader:
        assert reader.topics["/chatter"].message_type == "std_msgs/msg/String"
        assert reader.topics["/chatter"].message_count == count
        assert reader.topics["/cmd_vel"].message_count == count
        texts = [msg.data for _, msg in reader.decoded(["/chatter"])]
        speeds = [msg.twist.linear.x for _, msg in reader.decoded(["/cmd_vel"])]
        (offered,) = reader.topics["/chatter"].offered_qos_profiles
    assert texts == [f"msg {i}" for i in range(count)]
    assert speeds == [float(i) for i in range(count)]
    assert offered["reliability"] == "reliable" and offered["durability"] == "volatile"
    # The same content through two independent readers.
    with_rosbags = normalized(read_with_rosbags(bag))
    assert with_rosbags == normalized(read_with_mcap(bag / "bag_0.mcap"))
    assert len(with_rosbags) == 2 * count


class SteadyPublisher:
    """Publishes 'msg i' on /chatter every 5 ms from a thread until stopped."""

    def __init__(self, probe) -> None:
        from std_msgs.msg import String

        self.publisher = probe.node.create_publisher(String, "chatter", reliable(1000))
        self.sent = 0
        self._type = String
        self._running = True
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        while self._running:
            self.publisher.publish(self._type(data=f"msg {self.sent}"))
            self.sent += 1
            time.sleep(0.005)

    def stop(self) -> None:
        self._running = False
        self._thread.join(timeout=5.0)


def indices(bag: Path) -> list[int]:
    with BagReader(bag) as reader:
        return [int(msg.data.split()[1]) for _, msg in reader.decoded(["/chatter"])]


def test_sigterm_mid_run_leaves_a_complete_bag(
        ros_processes, ros_local_env, ros_probe, tmp_path):
    bag = tmp_path / "bag"
    start_recorder(ros_processes, ros_local_env, bag, ["chatter"])
    publisher = SteadyPublisher(ros_probe)
    wait_matched(ros_probe, publisher.publisher, "chatter")
    publisher.start()
    ros_probe.wait_for(lambda: publisher.sent > 300, 20.0, "300 messages sent")
    code = stop(ros_processes, "recorder", signal.SIGTERM)
    publisher.stop()
    assert code == 0, ros_processes.log("recorder")
    assert (bag / "metadata.yaml").is_file()
    received = indices(bag)  # BagReader checks metadata.yaml against the MCAP summary
    assert len(received) > 200
    assert received == list(range(received[0], received[0] + len(received)))  # no gap


def test_sigkill_mid_run_then_bag_repair_recovers_every_flushed_message(
        ros_processes, ros_local_env, ros_probe, tmp_path):
    from rclpy.duration import Duration
    from std_msgs.msg import String

    count = 200
    bag = tmp_path / "bag"
    start_recorder(ros_processes, ros_local_env, bag, ["chatter"])
    chatter = ros_probe.node.create_publisher(String, "chatter", reliable(count))
    wait_matched(ros_probe, chatter, "chatter")
    for i in range(count):
        chatter.publish(String(data=f"msg {i}"))
    assert chatter.wait_for_all_acked(Duration(seconds=10.0))
    mcap_file = bag / "bag_0.mcap"
    # The recorder flushes within FLUSH_PERIOD of wall time; give it ample time to do so.
    ros_probe.wait_for(lambda: len(scan_mcap(mcap_file).messages) == count, 10.0,
                       "every message to reach the file")
    assert stop(ros_processes, "recorder", signal.SIGKILL) == -signal.SIGKILL
    assert not (bag / "metadata.yaml").exists()
    with pytest.raises(IncompleteBagError):
        BagReader(bag)
    result = subprocess.run([sys.executable, "-m", "mpc_tracker", "bag", "repair", str(bag)],
                            cwd=REPO, capture_output=True, text=True, timeout=60, check=False)
    assert result.returncode == 0, result.stderr
    assert f"recovered {count} messages" in result.stdout
    assert indices(bag) == list(range(count))
    assert len(read_with_rosbags(bag)) == count


def test_recorder_refuses_an_existing_bag_and_an_unwritable_path(
        ros_processes, ros_local_env, tmp_path):
    existing = tmp_path / "existing"
    existing.mkdir()
    (existing / "keep.txt").write_text("mine")
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    for name, bag, expected in (("existing", existing, "exists already"),
                                ("unwritable", blocker / "bag", "cannot create bag directory")):
        process = ros_processes.start(name, [installed_executable("recorder"), "--ros-args",
                                             "-p", f"bag_path:={bag}"], ros_local_env)
        assert process.wait(timeout=30) == 1
        log = ros_processes.log(name)
        assert expected in log and "Traceback" not in log
    assert [p.name for p in existing.iterdir()] == ["keep.txt"]
    assert (existing / "keep.txt").read_text() == "mine"


def test_recorder_stops_with_a_clear_error_when_the_disk_is_full(
        ros_processes, ros_local_env, ros_probe, tmp_path):
    """The bag on a 64 KiB tmpfs mounted in a private mount namespace (unshare)."""
    unshare = shutil.which("unshare")
    if unshare is None or subprocess.run([unshare, "-rm", "true"], capture_output=True,
                                         check=False).returncode != 0:
        pytest.skip("unshare -rm (private mount namespace) is not permitted here")
    from std_msgs.msg import String

    small = tmp_path / "small"
    small.mkdir()
    command = (f"mount -t tmpfs -o size=64k tmpfs {small} && exec "
               f"{installed_executable('recorder')} --ros-args -p bag_path:={small}/bag "
               f"-p 'topics:=[chatter]' -p flush_period:={FLUSH_PERIOD}")
    recorder = ros_processes.start("recorder", [unshare, "-rm", "sh", "-c", command],
                                   ros_local_env)
    chatter = ros_probe.node.create_publisher(String, "chatter", reliable(10))
    wait_matched(ros_probe, chatter, "chatter")

    def exited() -> bool:
        chatter.publish(String(data="x" * 2000))
        time.sleep(0.01)
        return recorder.poll() is not None

    ros_probe.wait_for(exited, 30.0, "the recorder to stop on the full disk")
    assert recorder.returncode == 1
    log = ros_processes.log("recorder")
    assert "No space left on device" in log and "Traceback" not in log
