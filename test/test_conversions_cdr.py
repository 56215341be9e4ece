# SPDX-License-Identifier: Apache-2.0
"""The CDR bytes the nodes write and read themselves (nodes/cdr.py), against rclpy's own.

Written: what rclpy would have serialized from the message, the same bytes apart from
alignment padding (whose content CDR leaves undefined), and the same message when decoded.
Read: the same numbers as rclpy's deserialization; bad bytes raise ValueError.
"""

from __future__ import annotations

import struct

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry, Path
from rclpy.serialization import deserialize_message, serialize_message

from mpc_tracker.control.model import VehicleGeometry
from mpc_tracker.nodes.cdr import (
    OdometryFix,
    command_bytes,
    odometry_bytes,
    parse_odometry,
    path_bytes,
)
from mpc_tracker.nodes.conversions import (
    command_message,
    odometry_message,
    odometry_motion,
    odometry_state,
    path_message,
)


@pytest.mark.parametrize("frame_id", ["", "m", "map", "odom", "a_longer_frame_name"])
@pytest.mark.parametrize("count", [0, 1, 2, 21])
def test_path_bytes_decode_to_the_path_message(frame_id: str, count: int) -> None:
    rng = np.random.default_rng(count)
    states = rng.normal(size=(count, 3)) * [50.0, 50.0, 3.0]
    if count > 1:
        states[1, 2] = np.nan  # heading unknown: the zero quaternion
    stamp = Time(sec=1_797_143_822, nanosec=426_601_101)
    for pose_stamps in (None, 1_797_143_822.4266 + 0.1 * np.arange(count),
                        0.14 + 0.1 * np.arange(count)):
        expected = path_message(states, frame_id, stamp, pose_stamps)
        data = path_bytes(states, frame_id, stamp, pose_stamps)
        assert deserialize_message(data, Path) == expected
        reference = serialize_message(expected)
        assert len(data) == len(reference)
        differing = sum(a != b for a, b in zip(data, reference, strict=True))
        assert differing <= 7 * (count + 1)  # at most the padding before doubles and strings


def test_a_changed_pose_changes_the_bytes() -> None:
    states = np.zeros((3, 3))
    stamp = Time(sec=5, nanosec=0)
    moved = states.copy()
    moved[2, 0] = 1e-9
    assert path_bytes(states, "map", stamp) != path_bytes(moved, "map", stamp)
    decoded = deserialize_message(path_bytes(moved, "map", stamp), Path)
    assert decoded.poses[2].pose.position.x == 1e-9


@pytest.mark.parametrize("frame_id", ["", "m", "gps_link", "a_longer_frame_name"])
@pytest.mark.parametrize("command", [(0.0, 0.0), (1.5, -0.4), (2.0, 0.5235987755982988)])
def test_command_bytes_decode_to_the_command_message(frame_id: str, command: tuple) -> None:
    stamp = Time(sec=1_797_143_822, nanosec=426_601_101)
    expected = command_message(np.array(command), 2.5, stamp, frame_id)
    data = command_bytes(np.array(command), 2.5, stamp, frame_id)
    assert deserialize_message(data, TwistStamped) == expected
    reference = serialize_message(expected)
    assert len(data) == len(reference)
    assert sum(a != b for a, b in zip(data, reference, strict=True)) <= 7  # padding only


@pytest.mark.parametrize("frame_id", ["", "map", "a_longer_frame_name"])
@pytest.mark.parametrize("geometry", [VehicleGeometry(), VehicleGeometry(4.0, 2.0, 0.5)])
def test_odometry_bytes_decode_to_the_odometry_message(frame_id: str, geometry) -> None:
    stamp = Time(sec=12, nanosec=340_000_000)
    for state, motion in (([1.0, -2.0, 0.3], [1.5, 0.2]), ([1e4, 3e3, -7.0], [0.0, -0.5])):
        expected = odometry_message(np.array(state), np.array(motion), geometry, stamp, frame_id)
        data = odometry_bytes(np.array(state), np.array(motion), geometry, stamp, frame_id)
        assert deserialize_message(data, Odometry) == expected
        reference = serialize_message(expected)
        assert len(data) == len(reference)
        assert sum(a != b for a, b in zip(data, reference, strict=True)) <= 7 + 7


def _odometry(frame_id: str = "map", child: str = "gps_link") -> Odometry:
    msg = Odometry()
    msg.header.stamp = Time(sec=-3, nanosec=999_999_999)
    msg.header.frame_id = frame_id
    msg.child_frame_id = child
    msg.pose.pose.position.x, msg.pose.pose.position.y, msg.pose.pose.position.z = 1.5, -2.0, 0.1
    o = msg.pose.pose.orientation
    o.x, o.y, o.z, o.w = 0.01, -0.02, 0.6, 0.8
    msg.pose.covariance = np.arange(36, dtype=float)
    msg.twist.twist.linear.x, msg.twist.twist.linear.y = 1.25, 0.3
    msg.twist.twist.angular.z = -0.4
    msg.twist.covariance = -np.arange(36, dtype=float)
    return msg


@pytest.mark.parametrize("frame_id", ["", "m", "map", "odom_longer"])
@pytest.mark.parametrize("child", ["", "gps_link", "abc"])
def test_parse_odometry_reads_what_rclpy_serialized(frame_id: str, child: str) -> None:
    msg = _odometry(frame_id, child)
    fix = parse_odometry(serialize_message(msg))
    assert isinstance(fix, OdometryFix)
    assert tuple(fix.stamp) == (-3, 999_999_999)
    assert (fix.frame_id, fix.child_frame_id) == (frame_id, child)
    assert fix.position == (1.5, -2.0, 0.1)
    assert fix.orientation == (0.01, -0.02, 0.6, 0.8)
    assert fix.linear == (1.25, 0.3, 0.0) and fix.angular == (0.0, 0.0, -0.4)
    np.testing.assert_array_equal(fix.state(), odometry_state(msg))
    geometry = VehicleGeometry(2.5, 1.25, 0.4)
    np.testing.assert_array_equal(fix.motion(geometry), odometry_motion(msg, geometry))


def test_parse_odometry_reads_big_endian_cdr_too() -> None:
    little = serialize_message(_odometry("map", "gps_link"))
    # The same message big-endian: header 00 00, every field byte-swapped in place.
    big = bytearray(little)
    big[:2] = b"\x00\x00"

    def swap(code: str, offset: int) -> None:
        (value,) = struct.unpack_from("<" + code, little, offset)
        struct.pack_into(">" + code, big, offset, value)

    swap("i", 4)
    swap("I", 8)
    offset = 12 + 4 + 4  # "map\0"
    swap("I", 12)
    swap("I", offset)  # child_frame_id length ("gps_link\0": 9)
    offset += 4 + 9
    offset += -(offset - 4) % 8
    for k in range(7 + 36 + 6 + 36):
        swap("d", offset + 8 * k)
    assert parse_odometry(bytes(big)) == parse_odometry(little)


@pytest.mark.parametrize("damage", ["header", "truncated", "string_length", "no_nul", "short"])
def test_unreadable_odometry_bytes_raise_a_value_error_that_says_why(damage: str) -> None:
    data = bytearray(serialize_message(_odometry()))
    if damage == "header":
        data[:2] = b"\x00\x07"
    elif damage == "truncated":
        data = data[: len(data) - 8]
    elif damage == "string_length":
        struct.pack_into("<I", data, 12, 10_000)
    elif damage == "no_nul":
        data[12 + 4 + 3] = ord("x")  # "map\0" -> "mapx"
    else:
        data = data[:10]
    with pytest.raises(ValueError, match="CDR|truncated|string"):
        parse_odometry(bytes(data))
