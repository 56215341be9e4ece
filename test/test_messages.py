# SPDX-License-Identifier: Apache-2.0
"""The one message conversion (mpc_tracker/messages.py) with rclpy's classes and with rosbags'.

Built with either kind of class, a message serializes (rclpy's ``serialize_message``, rosbags'
CDR) to bytes the other side decodes to the same fields, and those fields hold what was asked
for: checked against the vehicle model and known numbers, not against the builder's formulas.
"""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from bag_helpers import plain
from rclpy.serialization import deserialize_message, serialize_message

from mpc_tracker.bag.serialization import BAG_MESSAGES, deserialize, serialize
from mpc_tracker.control.model import VehicleGeometry, dynamics, heading_rate
from mpc_tracker.control.vehicle_frame import antenna_motion, antenna_twist
from mpc_tracker.messages import (
    MessageBuilder,
    Status,
    command_input,
    diagnostic_values,
    path_arrays,
    pose_state,
    rclpy_types,
    stamp_nanoseconds,
    stamp_seconds,
    yaw_of,
)

ROS_MESSAGES = MessageBuilder(rclpy_types)
GEOMETRY = VehicleGeometry(2.6, 1.3, 0.4)  # the antenna 0.4 m left of the centre line
STAMP = 1_797_143_822_426_601_101  # ns
STATES = np.array([[0.0, 0.0, 0.0], [1.0, 0.5, math.nan], [2.0, 1.5, 1.2], [3.0, 3.0, -2.9]])
STATUSES = [
    Status("ok", "/controller: tracking", "tracking", "mpc_tracker",
           {"speed": 1.23456789, "status": "solved", "count": 3}),
    Status("warn", "w", "slow", "hw", {}),
    Status("error", "e", "failed", "hw", {"x": -0.5}),
]

# name -> (type, build): every builder method, with values that exercise its fields.
KINDS: dict[str, tuple[str, Any]] = {
    "time": ("builtin_interfaces/msg/Time", lambda b: b.time(STAMP)),
    "header": ("std_msgs/msg/Header", lambda b: b.header(STAMP, "map")),
    "quaternion": ("geometry_msgs/msg/Quaternion", lambda b: b.quaternion(2.0)),
    "unknown heading": ("geometry_msgs/msg/Quaternion", lambda b: b.quaternion(math.nan)),
    "pose": ("geometry_msgs/msg/Pose", lambda b: b.pose(1.5, -2.0, -3.0)),
    "vector3": ("geometry_msgs/msg/Vector3", lambda b: b.vector3(1.0, -2.0, 3.0)),
    "twist": ("geometry_msgs/msg/Twist", lambda b: b.twist(1.0, 0.2, -0.4)),
    "odometry": ("nav_msgs/msg/Odometry", lambda b: b.odometry(
        STAMP, "map", "gps_link", (10.0, -20.0, 0.3), (1.5, 0.1, 0.2))),
    "antenna odometry": ("nav_msgs/msg/Odometry", lambda b: b.antenna_odometry(
        STAMP, "odom", "gps_link", np.array([3.0, 4.0, -1.0]), np.array([1.5, 0.3]), GEOMETRY)),
    "command": ("geometry_msgs/msg/TwistStamped", lambda b: b.command(
        STAMP, "gps_link", np.array([2.0, 0.5]), GEOMETRY.wheelbase)),
    "twist stamped": ("geometry_msgs/msg/TwistStamped", lambda b: b.twist_stamped(
        STAMP, "base_link", -1.0, 0.25)),
    "timed path": ("nav_msgs/msg/Path", lambda b: b.path(
        STAMP, "map", STATES, [STAMP + 100_000_000 * k for k in range(len(STATES))])),
    "geometric path": ("nav_msgs/msg/Path", lambda b: b.path(STAMP, "map", STATES)),
    "empty path": ("nav_msgs/msg/Path", lambda b: b.path(0, "", np.zeros((0, 3)))),
    "diagnostics": ("diagnostic_msgs/msg/DiagnosticArray",
                    lambda b: b.diagnostics(STAMP, STATUSES)),
    "clock": ("rosgraph_msgs/msg/Clock", lambda b: b.clock(STAMP)),
}


def fields(value: Any) -> Any:
    """A message as nested plain Python, alike for rclpy's and rosbags' classes."""
    if hasattr(value, "get_fields_and_field_types"):  # an rclpy message
        return {name: fields(getattr(value, name)) for name in value.get_fields_and_field_types()}
    if isinstance(value, bytes) and len(value) == 1:  # rclpy's `byte` field; rosbags: an int
        return value[0]
    if isinstance(value, list | tuple):
        return [fields(v) for v in value]
    return plain(value)


def both_ways(kind: str) -> tuple[Any, Any]:
    """The message of ``kind`` from rclpy's bytes of the rosbags-built one, and the reverse."""
    type_name, build = KINDS[kind]
    ros, bag = build(ROS_MESSAGES), build(BAG_MESSAGES)
    assert isinstance(ros, rclpy_types(type_name))  # what an rclpy publisher takes
    assert bag.__msgtype__ == type_name
    bag_bytes, ros_bytes = serialize(bag), serialize_message(ros)
    assert len(bag_bytes) == len(ros_bytes)  # equal but for padding, whose content is undefined
    from_bag = deserialize_message(bag_bytes, rclpy_types(type_name))
    from_ros = deserialize(ros_bytes, type_name)
    assert fields(from_bag) == fields(ros)
    assert fields(from_ros) == fields(bag)
    assert fields(ros) == fields(bag)
    return from_bag, from_ros


@pytest.mark.parametrize("kind", list(KINDS))
def test_both_builders_give_messages_that_decode_on_the_other_side_to_the_same_fields(kind):
    both_ways(kind)


def test_the_messages_hold_the_asked_values():
    for decoded in both_ways("header"):
        assert stamp_nanoseconds(decoded.stamp) == STAMP
        assert (decoded.stamp.sec, decoded.stamp.nanosec) == (1_797_143_822, 426_601_101)
        assert stamp_seconds(decoded.stamp) == pytest.approx(1_797_143_822.426601101, abs=1e-6)
        assert decoded.frame_id == "map"
    for decoded in both_ways("quaternion"):  # a rotation by 2 rad about z
        assert (decoded.x, decoded.y) == (0.0, 0.0)
        assert (decoded.z, decoded.w) == pytest.approx((0.8414709848, 0.5403023059))
    for decoded in both_ways("unknown heading"):
        assert (decoded.x, decoded.y, decoded.z, decoded.w) == (0.0, 0.0, 0.0, 0.0)
    for decoded in both_ways("pose"):
        np.testing.assert_allclose(pose_state(decoded), [1.5, -2.0, -3.0], atol=1e-12)
    for decoded in both_ways("odometry"):
        assert (decoded.header.frame_id, decoded.child_frame_id) == ("map", "gps_link")
        np.testing.assert_allclose(pose_state(decoded.pose.pose), [10.0, -20.0, 0.3])
        twist = decoded.twist.twist
        assert (twist.linear.x, twist.linear.y, twist.angular.z) == (1.5, 0.1, 0.2)
        assert not np.any(decoded.pose.covariance) and not np.any(decoded.twist.covariance)
    for decoded in both_ways("twist stamped"):
        assert (decoded.twist.linear.x, decoded.twist.angular.z) == (-1.0, 0.25)
        assert decoded.header.frame_id == "base_link"
    for decoded in both_ways("clock"):
        assert stamp_nanoseconds(decoded.clock) == STAMP


def test_antenna_odometry_moves_as_the_vehicle_model_says():
    """The twist is the antenna's velocity in its frame: the model's, rotated by -phi."""
    state, motion = np.array([3.0, 4.0, -1.0]), np.array([1.5, 0.3])
    vx, vy, phi_rate = dynamics(state, motion, GEOMETRY)
    c, s = math.cos(state[2]), math.sin(state[2])
    for decoded in both_ways("antenna odometry"):
        twist = decoded.twist.twist
        assert [twist.linear.x, twist.linear.y, twist.angular.z] == pytest.approx(
            [c * vx + s * vy, -s * vx + c * vy, phi_rate], abs=1e-12)
        np.testing.assert_allclose(pose_state(decoded.pose.pose), state, atol=1e-12)
        assert decoded.child_frame_id == "gps_link"


def test_a_command_is_speed_and_yaw_rate_and_reads_back_as_speed_and_steering():
    for decoded in both_ways("command"):
        assert decoded.twist.linear.x == 2.0
        assert decoded.twist.angular.z == pytest.approx(
            float(heading_rate(np.array([2.0, 0.5]), GEOMETRY)))
        np.testing.assert_allclose(command_input(decoded.twist, GEOMETRY.wheelbase), [2.0, 0.5])
    reverse = ROS_MESSAGES.command(0, "gps_link", np.array([-1.0, 0.3]), GEOMETRY.wheelbase)
    np.testing.assert_allclose(command_input(reverse.twist, GEOMETRY.wheelbase), [-1.0, 0.3])


@pytest.mark.parametrize("speed", [0.0, 1e-9, -1e-9])
def test_command_input_at_standstill_keeps_the_last_steering(speed):
    """omega = v tan(alpha) / L is 0 whatever alpha is, so the yaw rate cannot tell alpha."""
    twist = ROS_MESSAGES.twist(speed, 0.0, 0.0)
    np.testing.assert_array_equal(command_input(twist, 2.5, last_steering=0.3), [speed, 0.3])
    np.testing.assert_array_equal(command_input(twist, 2.5), [speed, 0.0])


def test_diagnostics_carry_levels_names_and_formatted_values():
    from diagnostic_msgs.msg import DiagnosticStatus

    for decoded in both_ways("diagnostics"):
        assert [fields(s.level) for s in decoded.status] == [
            DiagnosticStatus.OK[0], DiagnosticStatus.WARN[0], DiagnosticStatus.ERROR[0]]
        first = decoded.status[0]
        assert (first.name, first.message, first.hardware_id) == (
            "/controller: tracking", "tracking", "mpc_tracker")
        assert diagnostic_values(first) == {"speed": "1.23457", "status": "solved", "count": "3"}
        assert diagnostic_values(decoded.status[1]) == {}
        assert diagnostic_values(decoded.status[2]) == {"x": "-0.5"}


def test_a_path_with_increasing_stamps_reads_back_timed_and_unknown_headings_as_nan():
    for decoded in both_ways("timed path"):
        poses, stamps = path_arrays(decoded)
        np.testing.assert_allclose(poses, STATES, atol=1e-12)  # NaN where NaN was given
        assert np.isnan(poses[1, 2]) and not np.isnan(poses[2, 2])
        np.testing.assert_allclose(stamps - stamps[0], 0.1 * np.arange(len(STATES)), atol=1e-6)
        assert stamps[0] == pytest.approx(STAMP * 1e-9)
        assert all(p.header.frame_id == "map" for p in decoded.poses)
    for decoded in both_ways("geometric path"):  # every pose has the path's stamp
        poses, stamps = path_arrays(decoded)
        np.testing.assert_allclose(poses, STATES, atol=1e-12)
        assert stamps is None
    for decoded in both_ways("empty path"):
        poses, stamps = path_arrays(decoded)
        assert poses.shape == (0, 3) and stamps is None


@pytest.mark.parametrize("pose_stamps, timed", [
    ([0, 1, 2, 3], True),
    ([5, 5, 6, 7], False),  # a repeated stamp: not strictly increasing
    ([0, 2, 1, 3], False),
    ([3, 2, 1, 0], False),
])
def test_only_strictly_increasing_stamps_make_a_timed_path(pose_stamps, timed):
    path = ROS_MESSAGES.path(0, "map", STATES, [s * 1_000_000_000 for s in pose_stamps])
    _, stamps = path_arrays(path)
    if timed:
        np.testing.assert_array_equal(stamps, pose_stamps)
    else:
        assert stamps is None


def test_a_single_pose_path_is_not_timed():
    _, stamps = path_arrays(ROS_MESSAGES.path(0, "map", STATES[:1], [7]))
    assert stamps is None


def test_yaw_of_is_scale_free_and_nan_for_the_zero_quaternion():
    half = 0.35  # a rotation by 0.7 rad about z
    for scale in (1.0, 2.5, 1e-3, -4.0):  # q and -q are the same rotation
        q = SimpleNamespace(x=0.0, y=0.0, z=scale * math.sin(half), w=scale * math.cos(half))
        assert yaw_of(q) == pytest.approx(0.7, abs=1e-12)
    assert yaw_of(SimpleNamespace(x=0.0, y=0.0, z=3.0, w=0.0)) == pytest.approx(math.pi)
    assert yaw_of(SimpleNamespace(x=0.0, y=0.0, z=-0.2, w=0.2)) == pytest.approx(-math.pi / 2)
    assert math.isnan(yaw_of(SimpleNamespace(x=0.0, y=0.0, z=0.0, w=0.0)))
    assert math.isnan(pose_state(ROS_MESSAGES.pose(1.0, 2.0, math.nan))[2])


@pytest.mark.parametrize("motion", [[1.5, 0.3], [2.0, -0.5], [-1.0, 0.4], [0.5, 0.0]])
@pytest.mark.parametrize("geometry", [GEOMETRY, VehicleGeometry(2.5, -0.8, -0.6)])
def test_antenna_twist_and_antenna_motion_invert_each_other_with_a_lateral_offset(
        motion, geometry):
    motion = np.array(motion)
    linear_x, linear_y, yaw_rate = antenna_twist(motion, geometry)
    # The antenna's velocity in vehicle axes is the model's, whatever the offsets.
    phi = 0.8
    vx, vy, phi_rate = dynamics(np.array([0.0, 0.0, phi]), motion, geometry)
    assert [linear_x, linear_y, yaw_rate] == pytest.approx(
        [math.cos(phi) * vx + math.sin(phi) * vy, -math.sin(phi) * vx + math.cos(phi) * vy,
         phi_rate], abs=1e-12)
    np.testing.assert_allclose(antenna_motion(linear_x, yaw_rate, geometry), motion, atol=1e-12)


def test_antenna_motion_at_standstill_has_no_steering():
    assert antenna_motion(0.0, 0.0, GEOMETRY).tolist() == [0.0, 0.0]
