# SPDX-License-Identifier: Apache-2.0
"""The controller's wire formats, read and written with rosbags where rclpy is slower.

Odometry: both encapsulations a DDS writer may use reach the Fix rclpy's own reading gives:
XCDR1 (``00 01``, what rclpy writes), read by rosbags as the flat odometry fields, and XCDR2's
PLAIN_CDR2 (``00 07``: 8-byte values aligned to 4, so the padding after the frame names
differs), which rosbags refuses and rclpy reads. Bytes that neither
reads raise rclpy's error, which the node answers with a stop ("odometry could not be read").
Commands: the serialized TwistStamped reads back through rclpy as the message rclpy builds.
"""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from geometry_msgs.msg import Twist, TwistStamped
from rclpy.serialization import deserialize_message, serialize_message

from mpc_tracker.bag.serialization import (
    BAG_MESSAGES,
    ReusedMessage,
    plain_cdr_reader,
    serialize,
    typestore,
)
from mpc_tracker.messages import MessageBuilder, command_twist, rclpy_types
from mpc_tracker.nodes import odometry_reader
from mpc_tracker.nodes.controller import CommandWriter
from mpc_tracker.nodes.odometry_reader import odometry_fix, read_odometry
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


def rclpy_odometry() -> type:
    from nav_msgs.msg import Odometry

    return Odometry


def full_type_not_read(monkeypatch) -> None:
    """Make the fallback (the full type, rosbags or rclpy) fail the test if it is reached."""
    def refuse(*_args):
        raise AssertionError("the fallback read it")
    monkeypatch.setattr(odometry_reader, "decode_serialized", refuse)


@pytest.mark.parametrize("child_frame_id", ["", "a", "gps", "gps_link", "antenna", "gps_antenna_1"])
@pytest.mark.parametrize("yaw", [0.0, 1.0, -2.5, math.pi])
def test_plain_cdr_is_read_by_the_fields_reader_to_the_fix_rclpy_reads(yaw, child_frame_id,
                                                                      monkeypatch):
    # Frame names of 0..13 characters end at every offset modulo 8: every padding before
    # the pose's float64.
    msg = odometry(yaw, 2.0, 0.3, child_frame_id)
    msg.pose.pose.position.z = 7.5  # values the Fix skips, so a shifted read shows
    msg.pose.covariance[0] = msg.twist.covariance[35] = 99.0
    msg.twist.twist.linear.z = msg.twist.twist.angular.x = -4.0
    data = bytes(serialize_message(msg))
    assert data[:2] == b"\x00\x01"  # what this RMW writes: XCDR1 little endian
    full_type_not_read(monkeypatch)
    assert_same_fix(read_odometry(data, rclpy_odometry),
                    odometry_fix(deserialize_message(data, rclpy_odometry())))


def test_nan_and_unset_orientation_pass_through_the_fields_reader(monkeypatch):
    msg = odometry(0.0, math.nan, math.inf)
    msg.pose.pose.orientation.w = 0.0  # the zero quaternion: heading unknown
    msg.pose.pose.position.y = math.nan
    data = bytes(serialize_message(msg))
    full_type_not_read(monkeypatch)
    fix = read_odometry(data, rclpy_odometry)
    assert math.isnan(fix.state[1]) and math.isnan(fix.state[2])
    assert math.isnan(fix.twist[0]) and fix.twist[2] == math.inf


def test_xcdr2_is_read_by_rclpy_to_the_same_fix(monkeypatch):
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
    read = []
    real = odometry_reader.decode_serialized

    def spy(*args):
        read.append(real(*args))
        return read[-1]

    monkeypatch.setattr(odometry_reader, "decode_serialized", spy)
    fix = read_odometry(data, rclpy_odometry)
    assert type(read[0]).__module__.startswith("nav_msgs")  # rclpy's
    assert_same_fix(fix, odometry_fix(msg))


def test_bytes_neither_reads_raise_rclpys_error():
    data = bytes(serialize_message(odometry(0.0, 1.0, 0.0)))
    with pytest.raises(RuntimeError, match="deserialize"):
        read_odometry(data[:100], rclpy_odometry)


COMMANDS = [(0.0, 0.0), (2.0, 0.3), (13.5, -0.61), (0.4, math.nan)]
WRITER = CommandWriter("base_link", stamped=True)  # one for every case: reused, as the node does
UNSTAMPED_WRITER = CommandWriter("base_link", stamped=False)  # command_type twist


@pytest.mark.parametrize("stamp_ns", [STAMP_NS, 0, 7])
@pytest.mark.parametrize("command", COMMANDS)
def test_command_bytes_read_back_through_rclpy_as_rclpys_message(command, stamp_ns):
    built = MESSAGES.command(stamp_ns, "base_link", np.array(command), 2.5)
    data = WRITER.serialize(stamp_ns, np.array(command), 2.5)
    # rosbags' bytes of a new message (rclpy's differ only in their uninitialised padding)
    assert data == serialize(BAG_MESSAGES.command(stamp_ns, "base_link", np.array(command), 2.5))
    assert data[:4] == bytes(serialize_message(built))[:4]  # the same encapsulation
    read = deserialize_message(data, TwistStamped)
    assert (read.header.stamp.sec, read.header.stamp.nanosec, read.header.frame_id) == (
        built.header.stamp.sec, built.header.stamp.nanosec, built.header.frame_id)
    for field in ("linear", "angular"):
        for axis in "xyz":
            np.testing.assert_array_equal(getattr(getattr(read.twist, field), axis),
                                          getattr(getattr(built.twist, field), axis))


@pytest.mark.parametrize("command", COMMANDS)
def test_unstamped_command_bytes_read_back_through_rclpy_as_a_twist(command):
    data = UNSTAMPED_WRITER.serialize(STAMP_NS, np.array(command), 2.5)
    assert data == serialize(BAG_MESSAGES.unstamped_command(np.array(command), 2.5))
    read = deserialize_message(data, Twist)
    speed, yaw_rate = command_twist(np.array(command), 2.5)
    np.testing.assert_array_equal([read.linear.x, read.angular.z], [speed, yaw_rate])
    assert (read.linear.y, read.linear.z, read.angular.x, read.angular.y) == (0.0,) * 4


@pytest.mark.parametrize("frame_id", ["", "base_link_of_the_trailer"])
def test_a_reused_message_that_changed_size_is_refused(frame_id):
    reused = ReusedMessage(BAG_MESSAGES.twist_stamped(0, "base_link", 1.0, 0.0))
    reused.message.header.frame_id = "odom"  # as long, with the padding: still its bytes
    assert reused.serialize() == serialize(BAG_MESSAGES.twist_stamped(0, "odom", 1.0, 0.0))
    reused.message.header.frame_id = frame_id  # 8 bytes shorter, 16 longer
    with pytest.raises(ValueError, match="changed its size"):
        reused.serialize()


def test_the_plain_cdr_reader_refuses_other_encapsulations_and_trailing_bytes():
    read = plain_cdr_reader(ODOMETRY.message_type)
    data = bytes(serialize_message(odometry(0.2, 1.0, 0.0)))
    assert read(data).child_frame_id == "gps_link"
    with pytest.raises(ValueError, match="plain CDR: 0000"):
        read(b"\x00\x00" + data[2:])  # big endian
    with pytest.raises(ValueError, match="8 bytes after"):
        read(data + bytes(8))
