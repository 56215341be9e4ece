# SPDX-License-Identifier: Apache-2.0
"""`mpc-tracker run` refuses a broken install with one line, before starting anything."""

import os
import subprocess
import sys


def test_missing_executable_is_a_one_line_error(tmp_path):
    prefix = tmp_path / "prefix"
    (prefix / "share/ament_index/resource_index/packages").mkdir(parents=True)
    (prefix / "share/ament_index/resource_index/packages/mpc_tracker").touch()
    (prefix / "lib/mpc_tracker").mkdir(parents=True)
    for name in ("path_publisher", "controller", "simulator"):  # no recorder
        executable = prefix / "lib/mpc_tracker" / name
        executable.write_text("#!/bin/sh\nexit 1\n")
        executable.chmod(0o755)
    env = dict(os.environ, AMENT_PREFIX_PATH=str(prefix),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    result = subprocess.run(
        [sys.executable, "-m", "mpc_tracker", "run", "--scenario", "study3",
         "--out", str(tmp_path / "out")],
        env=env, capture_output=True, text=True, timeout=60,
    )
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert "recorder is not installed" in lines[0]
    assert "Traceback" not in result.stderr


def test_a_domain_where_others_publish_the_run_topics_is_refused_naming_them(tmp_path):
    """Two runs (or a run and a robot) on one ROS_DOMAIN_ID would mix their messages."""
    from ros_processes import RosProbe, acquire_domain_id

    from mpc_tracker.nodes.qos import qos_profile
    from mpc_tracker.topics import ODOMETRY

    lease = acquire_domain_id()
    probe = RosProbe(lease.domain_id, name="someone_elses_simulator")
    try:
        from nav_msgs.msg import Odometry

        probe.node.create_publisher(Odometry, "/odom", qos_profile(ODOMETRY.qos))
        env = dict(os.environ, ROS_DOMAIN_ID=str(lease.domain_id),
                   ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        result = subprocess.run(
            [sys.executable, "-m", "mpc_tracker", "run", "--scenario", "study3",
             "--duration", "1", "--out", str(tmp_path / "out")],
            env=env, capture_output=True, text=True, timeout=120,
        )
    finally:
        probe.close()
        lease.release()
    assert result.returncode == 2, result.stdout + result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert f"ROS_DOMAIN_ID {lease.domain_id} is in use" in lines[0]
    assert "/someone_elses_simulator on /odom" in lines[0]
    assert not (tmp_path / "out" / "bag").exists()
