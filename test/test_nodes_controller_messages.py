# SPDX-License-Identifier: Apache-2.0
"""The controller's wire formats, read and written with rosbags where rclpy is slower.

Odometry: both encapsulations a DDS writer may use reach the same Fix: XCDR1 (``00 01``, what
rclpy writes) and XCDR2's PLAIN_CDR2 (``00 07``: 8-byte values aligned to 4, so the padding
after the frame names differs), which rosbags refuses and rclpy reads. Bytes that neither
reads raise rclpy's error, which the node answers with a stop ("odometry could not be read").
Commands: the serialized TwistStamped reads back through rclpy as the message rclpy builds.
"""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from geometry_msgs.msg import TwistStamped
from rclpy.serialization import deserialize_message, serialize_message

from mpc_tracker.bag.messages import typestore
from mpc_tracker.messages import MessageBuilder, rclpy_types
from mpc_tracker.nodes.controller import command_bytes, decode_odometry, odometry_fix
from mpc_tracker.topics import ODOMETRY

MESSAGES = MessageBuilder(rclpy_types)
STAMP_NS = 1_797_334_180_123_456_789


def plain_cdr2_odometry(stamp_ns: int, frame_id: str, child_frame_id: str,
                        pose: tuple[float, ...], twist: tuple[float, ...]) -> bytes:
    """An Odometry as XCDR2 PLAIN_CDR2, little endian (zero covariances).

    ``pose`` is (x, y, z, qx, qy, qz, qw), ``twist`` (vx, vy, vz, wx, wy, wz).
    """
    out = bytearray(b"\x00\x07\x00\x00")

    def align(size: int) -> None:
        out.extend(bytes(-(len(out) - 4) % size))

    def string(text: str) -> None:
        align(4)
        data = text.encode() + b"\x00"
        out.extend(struct.pack("<I", len(data)) + data)

    seconds, nanoseconds = divmod(stamp_ns, 1_000_000_000)
    out.extend(struct.pack("<iI", seconds, nanoseconds))
    string(frame_id)
    string(child_frame_id)
    for value in (*pose, *np.zeros(36), *twist, *np.zeros(36)):
        align(4)  # XCDR2: at most 4-byte alignment (XCDR1 aligns doubles to 8)
        out.extend(struct.pack("<d", value))
    return bytes(out)


def odometry(yaw: float, speed: float, yaw_rate: float, child_frame_id: str = "gps_link"
             ) -> object:
    return MESSAGES.odometry(STAMP_NS, "map", child_frame_id, (12.5, -3.25, yaw),
                             (speed, 0.1, yaw_rate))


def assert_same_fix(a, b) -> None:
    assert (a.stamp_ns, a.frame_id, a.child_frame_id) == (b.stamp_ns, b.frame_id,
                                                          b.child_frame_id)
    np.testing.assert_array_equal(a.state, b.state)
    np.testing.assert_array_equal(np.asarray(a.twist), np.asarray(b.twist))


@pytest.mark.parametrize("yaw", [0.0, 1.0, -2.5, math.pi])
def test_plain_cdr_is_read_by_rosbags_to_the_fix_rclpy_reads(yaw):
    msg = odometry(yaw, 2.0, 0.3)
    data = bytes(serialize_message(msg))
    assert data[:2] == b"\x00\x01"  # what this RMW writes: XCDR1 little endian
    decoded = decode_odometry(data)
    assert type(decoded).__module__.startswith("rosbags")  # the fast reader took it
    assert_same_fix(odometry_fix(decoded), odometry_fix(msg))


def test_xcdr2_is_read_by_rclpy_to_the_same_fix():
    # "antenna" ends the names 4 bytes past an 8-byte boundary: XCDR1 pads there, XCDR2 not.
    msg = odometry(0.7, 2.0, -0.2, "antenna")
    pose, twist = msg.pose.pose, msg.twist.twist
    data = plain_cdr2_odometry(
        STAMP_NS, "map", "antenna",
        (pose.position.x, pose.position.y, pose.position.z, pose.orientation.x,
         pose.orientation.y, pose.orientation.z, pose.orientation.w),
        (twist.linear.x, twist.linear.y, twist.linear.z, twist.angular.x, twist.angular.y,
         twist.angular.z))
    assert len(data) == len(serialize_message(msg)) - 4  # no padding before the pose
    with pytest.raises(Exception, match="encapsulation"):
        typestore().deserialize_cdr(data, ODOMETRY.message_type)  # rosbags: XCDR1 only
    decoded = decode_odometry(data)
    assert type(decoded).__module__.startswith("nav_msgs")  # rclpy's
    assert_same_fix(odometry_fix(decoded), odometry_fix(msg))


def test_bytes_neither_reads_raise_rclpys_error():
    data = bytes(serialize_message(odometry(0.0, 1.0, 0.0)))
    with pytest.raises(RuntimeError, match="deserialize"):
        decode_odometry(data[:100])


@pytest.mark.parametrize("command", [(0.0, 0.0), (2.0, 0.3), (13.5, -0.61), (0.4, math.nan)])
def test_command_bytes_read_back_through_rclpy_as_rclpys_message(command):
    built = MESSAGES.command(STAMP_NS, "base_link", np.array(command), 2.5)
    data = command_bytes(STAMP_NS, "base_link", np.array(command), 2.5)
    assert data[:4] == bytes(serialize_message(built))[:4]  # the same encapsulation
    read = deserialize_message(data, TwistStamped)
    assert (read.header.stamp.sec, read.header.stamp.nanosec, read.header.frame_id) == (
        built.header.stamp.sec, built.header.stamp.nanosec, built.header.frame_id)
    for field in ("linear", "angular"):
        for axis in "xyz":
            np.testing.assert_array_equal(getattr(getattr(read.twist, field), axis),
                                          getattr(getattr(built.twist, field), axis))
