# SPDX-License-Identifier: Apache-2.0
"""The installed path_publisher: latched paths from a CSV, a track or a study run."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest
from ament_index_python.packages import get_package_share_path
from nav_msgs.msg import Path
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from ros_processes import installed_executable

from mpc_tracker.messages import path_arrays
from mpc_tracker.nodes.qos import qos_profile
from mpc_tracker.sim.scenarios import STUDY_RUNS, track
from mpc_tracker.topics import REFERENCE_PATH

TIMEOUT = 20.0


def start(processes, env, *overrides: str):
    params = get_package_share_path("mpc_tracker") / "config" / "params.yaml"
    args = [item for override in overrides for item in ("-p", override)]
    return processes.start("path_publisher", [installed_executable("path_publisher"),
                                              "--ros-args", "--params-file", params, *args],
                           env)


def latest_path(probe, paths, count: int = 1) -> Path:
    probe.wait_for(lambda: len(paths) >= count, TIMEOUT, f"{count} path message(s)")
    return paths[-1]


def test_a_csv_file_is_published_latched_in_its_frame(
    tmp_path, ros_probe, ros_processes, ros_local_env
):
    csv = tmp_path / "route.csv"
    csv.write_text("x,y,speed\n0,0,1\n5,0,1\n10,2,1\n15,5,0.5\n")
    start(ros_processes, ros_local_env, f"path_file:={csv}", "frame_id:=odom")
    ros_probe.wait_for(lambda: f"published {csv}" in ros_processes.log("path_publisher"),
                       TIMEOUT, "the path to be published")
    # Subscribed after it was published: transient_local delivers it all the same.
    paths = ros_probe.collect(Path, REFERENCE_PATH.name, qos_profile(REFERENCE_PATH.qos))
    msg = latest_path(ros_probe, paths)
    poses, stamps = path_arrays(msg)
    assert msg.header.frame_id == "odom"
    assert all(p.header.frame_id == "odom" for p in msg.poses)
    np.testing.assert_array_equal(poses[:, :2], [[0, 0], [5, 0], [10, 2], [15, 5]])
    assert np.all(np.isnan(poses[:, 2]))  # heading unknown: the zero quaternion
    assert stamps is None  # a geometric path


def test_a_track_at_a_speed_is_a_timed_trajectory_and_a_parameter_change_republishes(
    ros_probe, ros_processes, ros_local_env
):
    paths = ros_probe.collect(Path, REFERENCE_PATH.name, qos_profile(REFERENCE_PATH.qos))
    start(ros_processes, ros_local_env, "scenario:=circle", "track_speed:=2.0",
          "trajectory_start_time:=100.0")
    poses, stamps = path_arrays(latest_path(ros_probe, paths))
    expected = track("circle").poses
    np.testing.assert_allclose(poses[:, :2], expected[:, :2], atol=1e-12)
    steps = np.hypot(*np.diff(poses[:, :2], axis=0).T)
    assert stamps[0] == pytest.approx(100.0)
    np.testing.assert_allclose(np.diff(stamps), steps / 2.0, atol=1e-8)

    request = SetParameters.Request(parameters=[Parameter(name="scenario", value=ParameterValue(
        type=ParameterType.PARAMETER_STRING, string_value="study1"))])
    [result] = ros_probe.call(SetParameters, "/path_publisher/set_parameters", request).results
    assert result.successful, result.reason
    poses, stamps = path_arrays(latest_path(ros_probe, paths, count=2))
    run = STUDY_RUNS["study1"]
    assert len(poses) == int(run.duration / 0.1) + 1  # every trajectory_sample_time
    np.testing.assert_allclose(np.diff(stamps), 0.1, atol=1e-8)
    np.testing.assert_allclose(poses[-1, :2], [run.reference_input[0] * run.duration, 0.0],
                               atol=1e-9)

    bad = SetParameters.Request(parameters=[Parameter(name="scenario", value=ParameterValue(
        type=ParameterType.PARAMETER_STRING, string_value="moon"))])
    [result] = ros_probe.call(SetParameters, "/path_publisher/set_parameters", bad).results
    assert not result.successful
    assert "scenario 'moon' is not one of" in result.reason


def test_an_unreadable_csv_is_a_one_line_error(tmp_path, ros_local_env):  # noqa: F811
    csv = tmp_path / "bad.csv"
    csv.write_text("x,y\n1,2\nthree,4\n")
    result = subprocess.run(
        [installed_executable("path_publisher"), "--ros-args", "-p", f"path_file:={csv}"],
        env=ros_local_env, capture_output=True, text=True, timeout=60, check=False,
    )
    assert result.returncode == 2
    [line] = result.stderr.strip().splitlines()
    assert line.startswith("path_publisher: error: ") and str(csv) in line
