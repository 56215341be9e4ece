# SPDX-License-Identifier: Apache-2.0
"""Messages <-> the core's arrays: odometry, commands, paths, stamps, QoS.

Conventions (DESIGN §2): odometry is the antenna pose in ``frame_id`` with the twist in the
antenna frame (``gps_link``, axes along the vehicle); a command is ``linear.x = v`` (rear
axle) and ``angular.z = v tan(alpha) / L``; a path's stamps make it a timed trajectory only
when they strictly increase; a zero quaternion in a path pose means "heading unknown".
"""

from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, Quaternion, TwistStamped
from nav_msgs.msg import Odometry, Path
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from mpc_tracker.control.model import VehicleGeometry
from mpc_tracker.topics import ANTENNA_FRAME, QosSpec

# Below this speed (m/s) a twist's yaw rate says nothing about the steering angle.
STANDSTILL_SPEED = 1e-6  # m/s: below it a command's steering cannot be recovered from omega
# m/s: below it a *measured* twist is noise; its steering is taken as 0, not atan(w L / v).
MEASURED_STANDSTILL_SPEED = 0.05


def qos_profile(spec: QosSpec, transient_local: bool | None = None) -> QoSProfile:
    """The rclpy profile of a topic's QoS (durability overridable, e.g. by a parameter)."""
    latched = spec.transient_local if transient_local is None else transient_local
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=spec.depth,
        reliability=ReliabilityPolicy.RELIABLE if spec.reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


# -- time ------------------------------------------------------------------------------------
def stamp_seconds(stamp: Time) -> float:
    """A message stamp in seconds."""
    return stamp.sec + 1e-9 * stamp.nanosec


def seconds_stamp(seconds: float) -> Time:
    """Seconds as a message stamp (rounded to the nanosecond)."""
    nanoseconds = int(round(seconds * 1e9))
    return Time(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)


# -- orientation -----------------------------------------------------------------------------
def yaw_quaternion(yaw: float) -> Quaternion:
    """Rotation about z by ``yaw`` (rad)."""
    return Quaternion(x=0.0, y=0.0, z=math.sin(0.5 * yaw), w=math.cos(0.5 * yaw))


def quaternion_yaw(q: Quaternion) -> float:
    """Heading (rad) of a quaternion; NaN for a zero (unset) quaternion."""
    return yaw_of_quaternion(q.x, q.y, q.z, q.w)


def yaw_of_quaternion(x: float, y: float, z: float, w: float) -> float:
    """Heading (rad) of the quaternion ``(x, y, z, w)``; NaN for the zero (unset) one."""
    if x == 0.0 and y == 0.0 and z == 0.0 and w == 0.0:
        return math.nan
    # Scale-free form: also right for a quaternion that is not normalised.
    return math.atan2(2.0 * (w * z + x * y), w * w + x * x - y * y - z * z)


# -- odometry --------------------------------------------------------------------------------
def odometry_state(msg: Odometry) -> np.ndarray:
    """Antenna state [x (m), y (m), phi (rad)]; NaN/Inf pass through for the caller to refuse."""
    pose = msg.pose.pose
    return np.array([pose.position.x, pose.position.y, quaternion_yaw(pose.orientation)])


def odometry_motion(msg: Odometry, geometry: VehicleGeometry) -> np.ndarray:
    """The input [v, alpha] the vehicle applies, from the twist in the antenna frame.

    The antenna moves at ``(v - b w, a w)`` in vehicle axes with yaw rate ``w``, so
    ``v = linear.x + b w`` and ``alpha = atan(w L / v)`` (0 near standstill).
    """
    twist = msg.twist.twist
    return antenna_motion(twist.linear.x, twist.angular.z, geometry)


def antenna_motion(forward_speed: float, yaw_rate: float, geometry: VehicleGeometry
                   ) -> np.ndarray:
    """[v, alpha] from the antenna's forward speed (m/s) and the yaw rate (rad/s)."""
    speed = forward_speed + geometry.gps_offset_left * yaw_rate
    if abs(speed) < MEASURED_STANDSTILL_SPEED:
        return np.array([speed, 0.0])
    return np.array([speed, math.atan(yaw_rate * geometry.wheelbase / speed)])


def antenna_twist(motion: np.ndarray, geometry: VehicleGeometry) -> tuple[float, float, float]:
    """(linear.x, linear.y, angular.z) of the antenna frame for the input [v, alpha]."""
    speed, steering = float(motion[0]), float(motion[1])
    yaw_rate = speed * math.tan(steering) / geometry.wheelbase
    return (speed - geometry.gps_offset_left * yaw_rate, geometry.gps_offset_forward * yaw_rate,
            yaw_rate)


def odometry_message(
    state: np.ndarray,
    motion: np.ndarray,
    geometry: VehicleGeometry,
    stamp: Time,
    frame_id: str,
) -> Odometry:
    """Odometry of the antenna at ``state`` moving with input ``motion`` = [v, alpha]."""
    msg = Odometry()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.child_frame_id = ANTENNA_FRAME
    msg.pose.pose.position.x = float(state[0])
    msg.pose.pose.position.y = float(state[1])
    msg.pose.pose.orientation = yaw_quaternion(float(state[2]))
    twist = msg.twist.twist
    twist.linear.x, twist.linear.y, twist.angular.z = antenna_twist(motion, geometry)
    return msg


# -- commands --------------------------------------------------------------------------------
def command_message(
    command: np.ndarray, wheelbase: float, stamp: Time, frame_id: str
) -> TwistStamped:
    """TwistStamped of [v, alpha]: linear.x = v, angular.z = v tan(alpha) / L."""
    msg = TwistStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    speed, steering = float(command[0]), float(command[1])
    msg.twist.linear.x = speed
    msg.twist.angular.z = speed * math.tan(steering) / wheelbase
    return msg


def command_input(msg: TwistStamped, wheelbase: float, last_steering: float) -> np.ndarray:
    """[v, alpha] from a command: alpha = atan(w L / v); at standstill the last steering."""
    speed, yaw_rate = msg.twist.linear.x, msg.twist.angular.z
    if abs(speed) < STANDSTILL_SPEED:
        return np.array([speed, last_steering])
    return np.array([speed, math.atan(yaw_rate * wheelbase / speed)])


# -- paths -----------------------------------------------------------------------------------
def path_arrays(msg: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Poses ``(K, 3)`` [x, y, yaw or NaN] and, when they strictly increase, stamps ``(K,)``."""
    poses = np.array(
        [
            (p.pose.position.x, p.pose.position.y, quaternion_yaw(p.pose.orientation))
            for p in msg.poses
        ],
        dtype=float,
    ).reshape(-1, 3)
    stamps = np.array([stamp_seconds(p.header.stamp) for p in msg.poses], dtype=float)
    timed = len(stamps) >= 2 and bool(np.all(np.diff(stamps) > 0.0))
    return poses, stamps if timed else None


def path_message(
    states: np.ndarray,
    frame_id: str,
    stamp: Time,
    pose_stamps: np.ndarray | None = None,
) -> Path:
    """A Path of antenna states ``(K, 3)``; a NaN heading becomes the zero quaternion."""
    msg = Path()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    for k, (x, y, yaw) in enumerate(np.asarray(states, dtype=float)):
        pose = PoseStamped()
        pose.header.frame_id = frame_id
        pose.header.stamp = stamp if pose_stamps is None else seconds_stamp(pose_stamps[k])
        pose.pose.position.x = float(x)
        pose.pose.position.y = float(y)
        if math.isnan(yaw):
            pose.pose.orientation = Quaternion(x=0.0, y=0.0, z=0.0, w=0.0)
        else:
            pose.pose.orientation = yaw_quaternion(float(yaw))
        msg.poses.append(pose)
    return msg


# -- diagnostics -----------------------------------------------------------------------------
LEVELS = {"ok": DiagnosticStatus.OK, "warn": DiagnosticStatus.WARN,
          "error": DiagnosticStatus.ERROR}


def diagnostics_message(
    name: str, hardware_id: str, level: str, message: str, values: dict[str, object], stamp: Time
) -> DiagnosticArray:
    """One DiagnosticStatus (level "ok", "warn" or "error") with its key/value pairs."""
    status = DiagnosticStatus(
        level=LEVELS[level],
        name=name,
        message=message,
        hardware_id=hardware_id,
        values=[KeyValue(key=key, value=_format(value)) for key, value in values.items()],
    )
    array = DiagnosticArray()
    array.header.stamp = stamp
    array.status.append(status)
    return array


def _format(value: object) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)
