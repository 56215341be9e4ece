# SPDX-License-Identifier: Apache-2.0
"""What the control loop reads from serialized odometry: one rosbags call, else rclpy's reading.

In little-endian plain CDR (XCDR1, what the RMWs send by default) a nav_msgs/Odometry is its
stamp, its two frame names and then 85 float64 in a row: the pose (7), its covariance (36),
the twist (6) and its covariance (36), since nested structs of float64 add no padding there.
rosbags reads those bytes as :data:`FIELDS_TEXT`, a stamp, two strings and one array, where
the nested type costs 13 objects and two arrays: after a 20 ms sleep, as on a 50 Hz control
path, 0.15 ms against 0.28 (microbenchmark); in the node the read and the Fix went from 0.20
to 0.15 ms. The tests check it against rclpy's reading of the real type for frame names
ending at every padding. Bytes it refuses (XCDR2, big endian, malformed) go to
:func:`~mpc_tracker.nodes.path_builder.decode_serialized`, which reads them as Odometry with
rosbags or rclpy, or raises rclpy's RuntimeError as rclpy alone would. No rclpy at import.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import numpy as np

from mpc_tracker.bag.serialization import plain_cdr_reader, register_definition
from mpc_tracker.control.control_loop import Fix
from mpc_tracker.messages import planar_twist, pose_state, quaternion_yaw, stamp_nanoseconds
from mpc_tracker.nodes.path_builder import decode_serialized
from mpc_tracker.topics import ODOMETRY

FIELDS_TYPE = "mpc_tracker/msg/OdometryFields"  # in this process's typestore only
FIELDS_TEXT = """builtin_interfaces/Time stamp
string frame_id
string child_frame_id
float64[85] values
"""
# x, y; orientation x, y, z, w; twist linear.x, linear.y, angular.z
FIX_VALUES = np.array([0, 1, 3, 4, 5, 6, 43, 44, 48])


def odometry_fix(msg: Any) -> Fix:
    """What the control loop reads from an Odometry message (rclpy's or rosbags')."""
    return Fix(stamp_nanoseconds(msg.header.stamp), msg.header.frame_id, msg.child_frame_id,
               pose_state(msg.pose.pose), planar_twist(msg.twist.twist))


@functools.cache
def _fields_reader() -> Callable[[bytes], Any]:
    register_definition(FIELDS_TYPE, FIELDS_TEXT)
    return plain_cdr_reader(FIELDS_TYPE)


def read_odometry(data: bytes, rclpy_class: Callable[[], type]) -> Fix:
    """The Fix of serialized Odometry; rclpy's RuntimeError when the bytes are none.

    ``rclpy_class`` gives rclpy's Odometry class, for bytes the fast reader refuses.
    """
    try:
        fields = _fields_reader()(data)
    except Exception:  # noqa: BLE001 - any refusal: the full type decides
        return odometry_fix(decode_serialized(data, ODOMETRY.message_type, rclpy_class))
    x, y, qx, qy, qz, qw, vx, vy, wz = fields.values[FIX_VALUES].tolist()
    return Fix(stamp_nanoseconds(fields.stamp), fields.frame_id, fields.child_frame_id,
               np.array([x, y, quaternion_yaw(qx, qy, qz, qw)]), (vx, vy, wz))
