# SPDX-License-Identifier: Apache-2.0
"""Nav2's speed limit over DDS: real recorder, controller and simulator processes.

The test process is the Nav2 side: it sends a FollowPath goal along a 200 m line and, with the
robot at its 2 m/s, publishes ``nav2_msgs/SpeedLimit`` on ``speed_limit`` as Nav2's costmap
SpeedFilter does (rclcpp::QoS(10): reliable, volatile; header in the map frame): 50 %, then a
value that is no limit (-5 %), then 0 (no limit). The robot's odometry speed brakes to 1 m/s at
the path's 1 m/s^2 and settles under the limit, the bad message gets one WARN line and changes
nothing, the lifted limit lets it speed up again at 1 m/s^2, and the goal's feedback speed is
the robot's. A second run, its path on ``reference_path`` (a goal's path is in no bag) and the
recorder recording, replays exactly: ``mpc-tracker replay-check BAG --tolerance 0``.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from interface_hashes import UPSTREAM_HASHES
from ros_processes import (
    ProcessGroup,
    RosProbe,
    acquire_domain_id,
    installed_executable,
    ros_environment,
)
from ros_rig import PARAMS, Nav2Side, line_path, ros_args, skip_without_nav2

from mpc_tracker.analysis.evaluation import load_run
from mpc_tracker.messages import stamp_nanoseconds
from mpc_tracker.nodes.qos import qos_profile
from mpc_tracker.topics import REFERENCE_PATH

skip_without_nav2()

from builtin_interfaces.msg import Time  # noqa: E402
from nav2_msgs.msg import SpeedLimit  # noqa: E402
from nav_msgs.msg import Path as PathMessage  # noqa: E402
from rclpy.qos import QoSProfile  # noqa: E402

CRUISE = 2.0  # m/s: speed_limit and path_speed of config/params.yaml
LIMITED = 1.0  # m/s: 50 % of speed_limit
BAND = 0.02  # m/s around the limit that counts as settled
HOLD = 6.0  # s driven under each message


def publish_limit(publisher: Any, value: float, percentage: bool) -> int:
    """One SpeedLimit as Nav2's SpeedFilter sends it; the wall time (ns) it went out."""
    now = time.time_ns()
    stamp = Time(sec=now // 1_000_000_000, nanosec=now % 1_000_000_000)
    message = SpeedLimit(percentage=percentage, speed_limit=value)
    message.header.stamp, message.header.frame_id = stamp, "map"
    publisher.publish(message)
    return now


def speeds_since(side: Nav2Side, since_ns: int, until_ns: int | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(seconds after ``since_ns``, speed) of the odometry stamped in the window."""
    samples = [(stamp_nanoseconds(m.header.stamp), m.twist.twist.linear.x)
               for m in list(side.odometry)]
    chosen = [(s, v) for s, v in samples
              if s >= since_ns and (until_ns is None or s < until_ns)]
    times = np.array([(s - since_ns) * 1e-9 for s, _ in chosen])
    return times, np.array([v for _, v in chosen])


def settling_time(times: np.ndarray, speeds: np.ndarray, target: float) -> float:
    """Seconds until the speed stays within BAND of ``target``."""
    outside = np.flatnonzero(np.abs(speeds - target) > BAND)
    assert outside.size < len(speeds), "never settled"
    return 0.0 if outside.size == 0 else float(times[outside[-1] + 1])


class Rig:
    """Controller and simulator (realtime, 50 Hz), optionally the recorder, and the Nav2 side."""

    def __init__(self, out: Path, record: bool) -> None:
        self.lease = acquire_domain_id()
        env = ros_environment(self.lease.domain_id)
        self.processes = ProcessGroup(out / "logs")
        self.bag = out / "bag"
        self.probe: RosProbe | None = None
        if record:
            self.processes.start("recorder", [
                installed_executable("recorder"), "--ros-args", "-p", f"bag_path:={self.bag}",
                "-p", "compression:=none"], env)
            deadline = time.monotonic() + 30.0
            while ("topics into" not in self.processes.log("recorder")
                   and time.monotonic() < deadline):
                time.sleep(0.1)
        self.processes.start("controller", [installed_executable("controller"),
                                            *ros_args(PARAMS, {})], env)
        self.processes.start("simulator", [installed_executable("simulator"), *ros_args(
            PARAMS, {"mode": "realtime", "rate": 50.0})], env)
        self.probe = RosProbe(self.lease.domain_id, "nav2_side")
        self.side = Nav2Side(self.probe, self.processes)
        self.limits = self.probe.node.create_publisher(SpeedLimit, "speed_limit",
                                                       QoSProfile(depth=10))
        self.probe.wait_for(lambda: self.limits.get_subscription_count() >= 1, 20.0,
                            "the controller's speed_limit subscription")

    def cruise(self) -> None:
        """Wait for the robot at its cruise speed, a second more."""
        self.probe.wait_for(lambda: self.side.speed() > CRUISE - 0.01, 30.0, "the cruise speed")
        time.sleep(1.0)

    def limit(self, value: float, percentage: bool, hold: float) -> int:
        """Publish a limit, drive ``hold`` s; the wall time (ns) it went out."""
        sent = publish_limit(self.limits, value, percentage)
        time.sleep(hold)
        return sent

    def close(self) -> None:
        """The probe, the processes, the domain."""
        if self.probe is not None:
            self.probe.close()
        self.processes.stop_all()
        self.lease.release()


@pytest.fixture(scope="module")
def limited_run(tmp_path_factory) -> dict[str, Any]:
    """A FollowPath goal driven under 50 %, a bad limit, then no limit."""
    rig = Rig(tmp_path_factory.mktemp("speed_limit"), record=False)
    try:
        subscriptions = rig.probe.node.get_subscriptions_info_by_topic("/speed_limit")
        goal, feedback = rig.side.send(line_path(0.0, 200.0, spacing=0.5))
        rig.cruise()
        sent = {"half": rig.limit(50.0, True, HOLD)}
        sent["bad"] = rig.limit(-5.0, True, HOLD / 2)
        sent["lifted"] = rig.limit(0.0, False, HOLD / 2)
        sent["end"] = time.time_ns()
        rig.side.cancel(goal)
        return {"side": rig.side, "sent": sent, "feedback": list(feedback),
                "subscriptions": subscriptions, "log": rig.processes.log("controller")}
    finally:
        rig.close()


@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory) -> Path:
    """A path on reference_path driven under 50 %, then no limit, recorded: the bag."""
    rig = Rig(tmp_path_factory.mktemp("speed_limit_bag"), record=True)
    try:
        paths = rig.probe.node.create_publisher(PathMessage, REFERENCE_PATH.name,
                                                qos_profile(REFERENCE_PATH.qos))
        paths.publish(line_path(0.0, 200.0, spacing=0.5))
        rig.cruise()
        rig.limit(50.0, True, HOLD / 2)
        rig.limit(0.0, False, HOLD / 2)
        rig.processes.interrupt("recorder", signal.SIGINT)
        assert rig.processes.processes["recorder"].wait(timeout=30.0) == 0, (
            rig.processes.log("recorder"))
        return rig.bag
    finally:
        rig.close()


def test_the_subscription_has_nav2s_type_hash(limited_run):
    [info] = limited_run["subscriptions"]
    assert info.topic_type == "nav2_msgs/msg/SpeedLimit"
    assert str(info.topic_type_hash) == UPSTREAM_HASHES["nav2_msgs/msg/SpeedLimit"]


def test_half_the_limit_brakes_smoothly_and_the_speed_settles_under_it(limited_run):
    side, sent, log = limited_run["side"], limited_run["sent"], limited_run["log"]
    assert "speed limit 1 m/s (50 %): braking from 2 m/s at 1 m/s^2" in log, log
    times, speeds = speeds_since(side, sent["half"], sent["bad"])
    before = speeds_since(side, sent["half"] - 500_000_000, sent["half"])[1]
    assert before.min() > CRUISE - 0.01  # at cruise when the limit came
    settled = settling_time(times, speeds, LIMITED)
    halfway = float(times[np.argmax(speeds < 1.5)])  # 0.5 s at 1 m/s^2, 0.25 s at 2 m/s^2
    undershoot = LIMITED - speeds.min()
    # The ramp's 1 s at 1 m/s^2, and the odometry two 20 ms steps behind the commands.
    after = speeds[times >= 1.1]
    print(f"50 % limit: at 1.5 m/s after {halfway:.2f} s, within {BAND} m/s of 1 m/s after "
          f"{settled:.2f} s; undershoot {undershoot:.4f} m/s, from 1.1 s on "
          f"{after.min():.6f}..{after.max():.6f} m/s")
    assert 0.35 < halfway < 0.9, halfway
    assert 0.8 < settled < 1.3, settled
    assert after.max() <= LIMITED + 1e-3  # under the limit once there
    assert undershoot < BAND
    assert times[-1] > HOLD - 0.5  # the window was driven through


def test_a_bad_limit_gets_one_warn_line_and_changes_nothing(limited_run):
    side, sent, log = limited_run["side"], limited_run["sent"], limited_run["log"]
    warning = "speed limit -5% is not a speed: ignored, the previous limit holds (1 m/s, 50 %)"
    lines = [text for text in log.splitlines() if "speed limit -5%" in text]
    assert len(lines) == 1 and warning in lines[0] and "WARN" in lines[0], log
    assert "Traceback" not in log
    _, speeds = speeds_since(side, sent["bad"], sent["lifted"])
    assert len(speeds) > 50
    assert np.all(np.abs(speeds - LIMITED) <= 1e-3), (speeds.min(), speeds.max())


def test_lifting_the_limit_speeds_up_at_the_path_acceleration(limited_run):
    side, sent = limited_run["side"], limited_run["sent"]
    assert "speed limit lifted (0: no limit): speeding up from 1 m/s" in limited_run["log"]
    times, speeds = speeds_since(side, sent["lifted"], sent["end"])
    halfway = float(times[np.argmax(speeds > 1.5)])
    print(f"lifted: at 1.5 m/s after {halfway:.2f} s, settled after "
          f"{settling_time(times, speeds, CRUISE):.2f} s")
    assert 0.35 < halfway < 0.9, halfway
    assert settling_time(times, speeds, CRUISE) < 1.6


def test_the_goals_feedback_speed_is_the_robots(limited_run):
    side, sent = limited_run["side"], limited_run["sent"]
    feedback = [f.feedback.speed for f in limited_run["feedback"]]
    assert max(feedback) > CRUISE - 0.05
    _, limited = speeds_since(side, sent["half"] + 2_000_000_000, sent["lifted"])
    assert limited.max() <= LIMITED + 1e-3
    assert any(abs(speed - LIMITED) < 0.01 for speed in feedback)
    assert max(feedback) <= CRUISE + 0.01


def test_replay_check_reproduces_the_limited_run_exactly(recorded_run):
    bag = recorded_run
    run = load_run(bag)
    records = [r for r in run.step_records if r.event == "speed_limit"]
    assert [(r.speed_limit, r.percentage) for r in records] == [(50.0, True), (0.0, False)]
    result = subprocess.run(
        [sys.executable, "-m", "mpc_tracker", "replay-check", str(bag), "--tolerance", "0",
         "--params", str(PARAMS)], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "ok: largest 0 against tolerance 0" in result.stdout, result.stdout
