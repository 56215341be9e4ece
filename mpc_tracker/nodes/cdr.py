# SPDX-License-Identifier: Apache-2.0
"""The messages on the controller's and simulator's hot paths, as CDR bytes, both ways.

rclpy turns every message into Python objects field by field. On a 50 Hz loop that wakes
from 20 ms of idle this dominates: deserializing one Odometry took 0.52 ms here after a
20 ms sleep (41 us in a tight loop), reading the same bytes with ``struct`` 0.06 ms. So the
controller subscribes to odometry raw and reads it with :func:`parse_odometry`, and the nodes
publish bytes they build themselves (rclpy's ``publish`` takes serialized bytes as they are).

The wire format is plain CDR (XCDR1), which every ROS 2 RMW uses for these types: a 4-byte
encapsulation header (``00 01``: little-endian, ``00 00``: big-endian), then each field
aligned to its size, counted from after that header. A string is its uint32 length (NUL
included), its bytes and the NUL; a sequence its uint32 length and its elements. Tests check
every function here against rclpy's own serialization.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from mpc_tracker.control.model import VehicleGeometry
from mpc_tracker.messages import antenna_motion, antenna_twist, yaw_of
from mpc_tracker.topics import ANTENNA_FRAME

_CDR_LITTLE_ENDIAN = b"\x00\x01\x00\x00"  # the encapsulation header we write
_BYTE_ORDERS = {b"\x00\x01": "<", b"\x00\x00": ">"}  # encapsulation -> struct byte order
_STAMP = struct.Struct("<iI")  # builtin_interfaces/Time: int32 sec, uint32 nanosec
_POSE = struct.Struct("<7d")  # geometry_msgs/Pose: Point x, y, z; Quaternion x, y, z, w
_TWIST = struct.Struct("<6d")  # geometry_msgs/Twist: linear x, y, z; angular x, y, z
_COVARIANCE_SIZE = 36 * 8  # float64[36]
_ZERO_COVARIANCE = bytes(_COVARIANCE_SIZE)
# m/s: below it a measured twist is noise; its steering is taken as 0, not atan(w L / v).
MEASURED_STANDSTILL_SPEED = 0.05


class _Quaternion(NamedTuple):
    x: float
    y: float
    z: float
    w: float


class Stamp(NamedTuple):
    """A message time as builtin_interfaces/Time carries it (usable where a Time is)."""

    sec: int
    nanosec: int


@dataclass(frozen=True, slots=True)
class OdometryFix:
    """What the controller reads from a nav_msgs/Odometry (covariances are skipped)."""

    stamp: Stamp
    frame_id: str
    child_frame_id: str
    position: tuple[float, float, float]  # m, in frame_id
    orientation: tuple[float, float, float, float]  # quaternion x, y, z, w
    linear: tuple[float, float, float]  # m/s, in child_frame_id
    angular: tuple[float, float, float]  # rad/s

    @property
    def stamp_s(self) -> float:
        """The stamp in seconds."""
        return self.stamp.sec + 1e-9 * self.stamp.nanosec

    def state(self) -> np.ndarray:
        """Antenna state [x (m), y (m), phi (rad)]; NaN/Inf pass through for the caller."""
        return np.array([self.position[0], self.position[1],
                         yaw_of(_Quaternion(*self.orientation))])

    def motion(self, geometry: VehicleGeometry) -> np.ndarray:
        """The input [v, alpha] the vehicle applies (steering 0 near standstill)."""
        motion = antenna_motion(self.linear[0], self.angular[2], geometry)
        if abs(motion[0]) < MEASURED_STANDSTILL_SPEED:
            motion[1] = 0.0
        return motion


def parse_odometry(data: bytes) -> OdometryFix:
    """Read serialized nav_msgs/Odometry; ValueError says what is wrong with bad bytes."""
    order = _BYTE_ORDERS.get(bytes(data[:2]))
    if order is None:
        raise ValueError(f"not plain CDR: encapsulation header {bytes(data[:4]).hex()}")
    try:
        sec, nanosec = struct.unpack_from(order + "iI", data, 4)
        frame_id, offset = _read_string(data, 12, order)
        offset += -(offset - 4) % 4
        child_frame_id, offset = _read_string(data, offset, order)
        offset += -(offset - 4) % 8
        pose = struct.unpack_from(order + "7d", data, offset)
        offset += _POSE.size + _COVARIANCE_SIZE
        twist = struct.unpack_from(order + "6d", data, offset)
    except struct.error as error:
        raise ValueError(f"truncated Odometry ({len(data)} bytes): {error}") from None
    if len(data) < offset + _TWIST.size + _COVARIANCE_SIZE:
        raise ValueError(f"truncated Odometry ({len(data)} bytes): its twist covariance is cut")
    return OdometryFix(Stamp(sec, nanosec), frame_id, child_frame_id, pose[:3], pose[3:],
                       twist[:3], twist[3:])


def _read_string(data: bytes, offset: int, order: str) -> tuple[str, int]:
    """The string at ``offset`` (4-aligned) and the offset after it."""
    (length,) = struct.unpack_from(order + "I", data, offset)
    start, end = offset + 4, offset + 4 + length
    if length == 0 or end > len(data) or data[end - 1] != 0:
        raise ValueError(f"malformed string of length {length} at byte {offset}")
    try:
        return bytes(data[start : end - 1]).decode(), end
    except UnicodeDecodeError as error:
        raise ValueError(f"string at byte {offset} is not UTF-8: {error}") from None


def _align(out: bytearray, size: int) -> None:
    """Pad ``out`` so the next field of ``size`` bytes is aligned (counted after the header)."""
    out += bytes(-(len(out) - 4) % size)


def _cdr_string(text: str) -> bytes:
    encoded = text.encode() + b"\0"
    return struct.pack("<I", len(encoded)) + encoded


def odometry_bytes(
    state: np.ndarray,
    motion: np.ndarray,
    geometry: VehicleGeometry,
    stamp: Stamp,
    frame_id: str,
) -> bytes:
    """Serialized ``MessageBuilder.antenna_odometry(...)`` (covariances zero).

    The simulator publishes two per step; an Odometry object and its conversion cost about
    25 us in a tight loop, these bytes 3 us.
    """
    x, y, yaw = float(state[0]), float(state[1]), float(state[2])
    out = bytearray(_CDR_LITTLE_ENDIAN)
    out += _STAMP.pack(stamp.sec, stamp.nanosec)
    out += _cdr_string(frame_id)
    _align(out, 4)
    out += _cdr_string(ANTENNA_FRAME)
    _align(out, 8)
    out += _POSE.pack(x, y, 0.0, 0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw))
    out += _ZERO_COVARIANCE
    linear_x, linear_y, angular_z = antenna_twist(motion, geometry)
    out += _TWIST.pack(linear_x, linear_y, 0.0, 0.0, 0.0, angular_z)
    out += _ZERO_COVARIANCE
    return bytes(out)


def command_bytes(command: np.ndarray, wheelbase: float, stamp: Stamp, frame_id: str) -> bytes:
    """Serialized ``MessageBuilder.command(...)``: 2 us against 30 us for the object."""
    speed, steering = float(command[0]), float(command[1])
    out = bytearray(_CDR_LITTLE_ENDIAN)
    out += _STAMP.pack(stamp.sec, stamp.nanosec)
    out += _cdr_string(frame_id)
    _align(out, 8)
    out += _TWIST.pack(speed, 0.0, 0.0, 0.0, 0.0, speed * math.tan(steering) / wheelbase)
    return bytes(out)


def path_bytes(
    states: np.ndarray,
    frame_id: str,
    stamp: Stamp,
    pose_stamps: np.ndarray | None = None,
) -> bytes:
    """Serialized ``MessageBuilder.path(...)``.

    About ten times cheaper than the message: rclpy builds three objects per pose and
    converts them again when it publishes, which at a 21-step horizon cost more than the
    MPC step.
    """
    states = np.asarray(states, dtype=float).reshape(-1, 3)
    frame = _cdr_string(frame_id)
    if pose_stamps is None:
        stamps = [(stamp.sec, stamp.nanosec)] * len(states)
    else:
        nanoseconds = np.rint(np.asarray(pose_stamps, dtype=float) * 1e9).astype(np.int64)
        stamps = zip((nanoseconds // 1_000_000_000).tolist(),
                     (nanoseconds % 1_000_000_000).tolist(), strict=True)
    out = bytearray(_CDR_LITTLE_ENDIAN)
    out += _STAMP.pack(stamp.sec, stamp.nanosec)
    out += frame
    _align(out, 4)
    out += struct.pack("<I", len(states))
    for (sec, nanosec), (x, y, yaw) in zip(stamps, states.tolist(), strict=True):
        out += _STAMP.pack(sec, nanosec)  # offsets stay 4-aligned here: no padding
        out += frame
        _align(out, 8)
        if math.isnan(yaw):
            out += _POSE.pack(x, y, 0.0, 0.0, 0.0, 0.0, 0.0)
        else:
            out += _POSE.pack(x, y, 0.0, 0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw))
    return bytes(out)
