# SPDX-License-Identifier: Apache-2.0
"""The one conversion between the core's values and ROS messages, for rclpy and for bags.

Reading works on any object with a message's fields: rclpy's messages in the nodes and the
rosbags typestore's in the bag code look alike. Writing goes through a :class:`MessageBuilder`
over a type look-up (``"nav_msgs/msg/Odometry"`` -> class): :func:`rclpy_types` for the nodes
(the message packages' Python classes, serialized by rclpy) and the rosbags typestore for bags.
Every field is given, so both kinds of class are built the same way.

Conventions (REP-103/105): odometry is the antenna pose in ``frame_id`` with the twist in the
antenna frame (``child_frame_id``, axes along the vehicle); a command is ``linear.x = v`` (rear
axle, m/s) and ``angular.z = v tan(alpha) / L`` (rad/s); a path's stamps make it a timed
trajectory only when they strictly increase; a zero quaternion means "heading unknown".
No rclpy import here.
"""

from __future__ import annotations

import functools
import importlib
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from mpc_tracker.control.model import VehicleGeometry
from mpc_tracker.control.vehicle_frame import antenna_twist, steering_of

NANOSECONDS = 1_000_000_000

# Diagnostic levels by name, as diagnostic_msgs/DiagnosticStatus numbers them.
LEVEL_NUMBERS = {"ok": 0, "warn": 1, "error": 2, "stale": 3}


# -- reading ---------------------------------------------------------------------------------
def stamp_nanoseconds(stamp: Any) -> int:
    """Nanoseconds of a builtin_interfaces/Time."""
    return int(stamp.sec) * NANOSECONDS + int(stamp.nanosec)


def stamp_parts(nanoseconds: int) -> tuple[int, int]:
    """(sec, nanosec) of a builtin_interfaces/Time at ``nanoseconds``."""
    return divmod(int(nanoseconds), NANOSECONDS)


def command_twist(command: np.ndarray, wheelbase: float) -> tuple[float, float]:
    """(linear.x (m/s), angular.z (rad/s)) of [v, alpha]: v and v tan(alpha) / L."""
    speed, steering = float(command[0]), float(command[1])
    return speed, speed * math.tan(steering) / wheelbase


def stamp_seconds(stamp: Any) -> float:
    """Seconds of a builtin_interfaces/Time."""
    return int(stamp.sec) + 1e-9 * int(stamp.nanosec)


def to_nanoseconds(seconds: float) -> int:
    """Seconds to integer nanoseconds, rounded."""
    return int(round(seconds * 1e9))


def yaw_of(quaternion: Any) -> float:
    """Heading (rad) of a geometry_msgs/Quaternion; NaN for the zero (unset) quaternion.

    Scale-free, so a quaternion that is not normalised gives the same heading.
    """
    return quaternion_yaw(float(quaternion.x), float(quaternion.y), float(quaternion.z),
                          float(quaternion.w))


def quaternion_yaw(x: float, y: float, z: float, w: float) -> float:
    """Heading (rad) of the rotation (x, y, z, w); NaN for the zero quaternion (see yaw_of)."""
    if x == 0.0 and y == 0.0 and z == 0.0 and w == 0.0:
        return math.nan
    return math.atan2(2.0 * (w * z + x * y), w * w + x * x - y * y - z * z)


def pose_state(pose: Any) -> np.ndarray:
    """[x (m), y (m), yaw (rad)] of a geometry_msgs/Pose; NaN/Inf pass through."""
    return np.array([float(pose.position.x), float(pose.position.y), yaw_of(pose.orientation)])


def grid_fields(grid: Any) -> dict[str, Any]:
    """A nav_msgs/OccupancyGrid as ControlLoop.receive_costmap takes it (data not copied)."""
    info = grid.info
    return {"frame_id": grid.header.frame_id, "stamp": stamp_seconds(grid.header.stamp),
            "resolution": float(info.resolution), "width": int(info.width),
            "height": int(info.height),
            "origin": (float(info.origin.position.x), float(info.origin.position.y),
                       yaw_of(info.origin.orientation)),
            "data": np.frombuffer(grid.data, dtype=np.int8)}


def grid_update_fields(update: Any) -> dict[str, Any]:
    """A map_msgs/OccupancyGridUpdate as ControlLoop.receive_costmap_update takes it."""
    return {"frame_id": update.header.frame_id, "stamp": stamp_seconds(update.header.stamp),
            "x": int(update.x), "y": int(update.y), "width": int(update.width),
            "height": int(update.height), "data": np.frombuffer(update.data, dtype=np.int8)}


def transform_fields(transform: Any, static: bool) -> dict[str, Any]:
    """A geometry_msgs/TransformStamped as ControlLoop.receive_transform takes it (planar)."""
    translation, rotation = transform.transform.translation, transform.transform.rotation
    return {"parent": transform.header.frame_id, "child": transform.child_frame_id,
            "x": float(translation.x), "y": float(translation.y), "yaw": yaw_of(rotation),
            "stamp": stamp_seconds(transform.header.stamp), "static": static}


def planar_twist(twist: Any) -> tuple[float, float, float]:
    """(linear.x (m/s), linear.y (m/s), angular.z (rad/s)) of a geometry_msgs/Twist."""
    return float(twist.linear.x), float(twist.linear.y), float(twist.angular.z)


def command_input(twist: Any, wheelbase: float, last_steering: float = 0.0) -> np.ndarray:
    """[v (m/s), alpha (rad)] of a command's geometry_msgs/Twist (at standstill: the last)."""
    speed, yaw_rate = float(twist.linear.x), float(twist.angular.z)
    return np.array([speed, steering_of(speed, yaw_rate, wheelbase, last_steering)])


def ackermann_input(drive: Any) -> np.ndarray:
    """[v (m/s), alpha (rad)] of an ackermann_msgs/AckermannDrive."""
    return np.array([float(drive.speed), float(drive.steering_angle)])


def path_arrays(path: Any) -> tuple[np.ndarray, np.ndarray | None]:
    """Poses ``(K, 3)`` [x, y, yaw or NaN] of a nav_msgs/Path, and its stamps (s).

    The stamps ``(K,)`` only when they strictly increase (a timed trajectory), else None.
    """
    poses = np.array([pose_state(p.pose) for p in path.poses], dtype=float).reshape(-1, 3)
    stamps = np.array([stamp_seconds(p.header.stamp) for p in path.poses], dtype=float)
    timed = len(stamps) >= 2 and bool(np.all(np.diff(stamps) > 0.0))
    return poses, stamps if timed else None


def diagnostic_values(status: Any) -> dict[str, str]:
    """The key/value pairs of a DiagnosticStatus."""
    return {item.key: item.value for item in status.values}


def format_value(value: object) -> str:
    """A diagnostics value as text: floats to 6 significant digits."""
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


# -- writing ---------------------------------------------------------------------------------
def rclpy_types(name: str) -> type:
    """The Python class of ``package/msg/Name`` as its ROS package installs it (for rclpy)."""
    package, kind, type_name = name.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), type_name)


@dataclass(frozen=True)
class Status:
    """One diagnostic_msgs/DiagnosticStatus as plain data (``level``: ok, warn, error, stale)."""

    level: str
    name: str
    message: str
    hardware_id: str
    values: Mapping[str, object]


class MessageBuilder:
    """Builds the messages of a run from the core's values with one kind of message class."""

    def __init__(self, types: Callable[[str], type]) -> None:
        self._lookup = functools.cache(types)

    def type(self, name: str) -> type:
        """The class of ``package/msg/Name``."""
        return self._lookup(name)

    def time(self, nanoseconds: int) -> Any:
        """builtin_interfaces/Time."""
        seconds, rest = stamp_parts(nanoseconds)
        return self.type("builtin_interfaces/msg/Time")(sec=seconds, nanosec=rest)

    def header(self, nanoseconds: int, frame_id: str) -> Any:
        """std_msgs/Header."""
        return self.type("std_msgs/msg/Header")(stamp=self.time(nanoseconds), frame_id=frame_id)

    def quaternion(self, yaw: float) -> Any:
        """Rotation by ``yaw`` (rad) about z; the zero quaternion for a NaN yaw (unknown)."""
        if math.isnan(yaw):
            return self.type("geometry_msgs/msg/Quaternion")(x=0.0, y=0.0, z=0.0, w=0.0)
        return self.type("geometry_msgs/msg/Quaternion")(
            x=0.0, y=0.0, z=math.sin(0.5 * yaw), w=math.cos(0.5 * yaw))

    def pose(self, x: float, y: float, yaw: float) -> Any:
        """geometry_msgs/Pose in the plane."""
        point = self.type("geometry_msgs/msg/Point")(x=float(x), y=float(y), z=0.0)
        return self.type("geometry_msgs/msg/Pose")(position=point,
                                                    orientation=self.quaternion(float(yaw)))

    def vector3(self, x: float = 0.0, y: float = 0.0, z: float = 0.0) -> Any:
        """geometry_msgs/Vector3."""
        return self.type("geometry_msgs/msg/Vector3")(x=float(x), y=float(y), z=float(z))

    def twist(self, linear_x: float, linear_y: float, angular_z: float) -> Any:
        """geometry_msgs/Twist in the plane."""
        return self.type("geometry_msgs/msg/Twist")(
            linear=self.vector3(linear_x, linear_y), angular=self.vector3(z=angular_z))

    def odometry(
        self,
        nanoseconds: int,
        frame_id: str,
        child_frame_id: str,
        pose: tuple[float, float, float],
        velocity: tuple[float, float, float],
    ) -> Any:
        """nav_msgs/Odometry with zero (unknown) covariances.

        ``pose`` (x, y, yaw) in ``frame_id``, ``velocity`` (vx, vy, yaw rate) in
        ``child_frame_id``.
        """
        return self.type("nav_msgs/msg/Odometry")(
            header=self.header(nanoseconds, frame_id),
            child_frame_id=child_frame_id,
            pose=self.type("geometry_msgs/msg/PoseWithCovariance")(
                pose=self.pose(*pose), covariance=np.zeros(36)),
            twist=self.type("geometry_msgs/msg/TwistWithCovariance")(
                twist=self.twist(*velocity), covariance=np.zeros(36)),
        )

    def antenna_odometry(
        self, nanoseconds: int, frame_id: str, child_frame_id: str, state: np.ndarray,
        motion: np.ndarray, geometry: VehicleGeometry,
    ) -> Any:
        """Odometry of the antenna at ``state`` [x, y, phi] moving with input [v, alpha]."""
        return self.odometry(nanoseconds, frame_id, child_frame_id,
                             (float(state[0]), float(state[1]), float(state[2])),
                             antenna_twist(motion, geometry))

    def command(self, nanoseconds: int, frame_id: str, command: np.ndarray, wheelbase: float
                ) -> Any:
        """geometry_msgs/TwistStamped of [v, alpha] (see command_twist)."""
        return self.twist_stamped(nanoseconds, frame_id, *command_twist(command, wheelbase))

    def ackermann(self, nanoseconds: int, frame_id: str, command: np.ndarray,
                  rates: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> Any:
        """ackermann_msgs/AckermannDriveStamped of [v, alpha] and its planned rates.

        ``rates`` are (steering angle velocity (rad/s), acceleration (m/s^2), jerk (m/s^3)),
        magnitudes as AckermannDrive defines them (0: as fast as the vehicle can).
        """
        speed, steering = float(command[0]), float(command[1])
        steering_rate, acceleration, jerk = (abs(float(rate)) for rate in rates)
        drive = self.type("ackermann_msgs/msg/AckermannDrive")(
            steering_angle=steering, steering_angle_velocity=steering_rate, speed=speed,
            acceleration=acceleration, jerk=jerk)
        return self.type("ackermann_msgs/msg/AckermannDriveStamped")(
            header=self.header(nanoseconds, frame_id), drive=drive)

    def transform(self, nanoseconds: int, parent: str, child: str, x: float, y: float,
                  yaw: float) -> Any:
        """geometry_msgs/TransformStamped of ``child`` at (x, y, yaw) in ``parent``."""
        translation = self.vector3(x, y)
        return self.type("geometry_msgs/msg/TransformStamped")(
            header=self.header(nanoseconds, parent), child_frame_id=child,
            transform=self.type("geometry_msgs/msg/Transform")(
                translation=translation, rotation=self.quaternion(float(yaw))))

    def transforms(self, transforms: Iterable[Any]) -> Any:
        """tf2_msgs/TFMessage of TransformStamped messages."""
        return self.type("tf2_msgs/msg/TFMessage")(transforms=list(transforms))

    def twist_stamped(self, nanoseconds: int, frame_id: str, linear_x: float, angular_z: float
                      ) -> Any:
        """geometry_msgs/TwistStamped with linear.x and angular.z set."""
        return self.type("geometry_msgs/msg/TwistStamped")(
            header=self.header(nanoseconds, frame_id), twist=self.twist(linear_x, 0.0, angular_z))

    def path(self, nanoseconds: int, frame_id: str, states: np.ndarray,
             pose_nanoseconds: Iterable[int] | None = None) -> Any:
        """nav_msgs/Path of antenna states ``(K, 3)``; a NaN heading is the zero quaternion.

        Poses are stamped ``pose_nanoseconds``, else with the path's stamp.
        """
        states = np.asarray(states, dtype=float).reshape(-1, 3)
        stamps = ([nanoseconds] * len(states) if pose_nanoseconds is None
                  else list(pose_nanoseconds))
        pose_stamped = self.type("geometry_msgs/msg/PoseStamped")
        return self.type("nav_msgs/msg/Path")(
            header=self.header(nanoseconds, frame_id),
            poses=[pose_stamped(header=self.header(stamp, frame_id), pose=self.pose(x, y, yaw))
                   for stamp, (x, y, yaw) in zip(stamps, states, strict=True)],
        )

    def diagnostics(self, nanoseconds: int, statuses: Iterable[Status]) -> Any:
        """diagnostic_msgs/DiagnosticArray; values formatted by :func:`format_value`."""
        key_value = self.type("diagnostic_msgs/msg/KeyValue")
        status_type = self.type("diagnostic_msgs/msg/DiagnosticStatus")
        levels = {name: getattr(status_type, name.upper()) for name in LEVEL_NUMBERS}
        return self.type("diagnostic_msgs/msg/DiagnosticArray")(
            header=self.header(nanoseconds, ""),
            status=[
                status_type(
                    level=levels[status.level],
                    name=status.name,
                    message=status.message,
                    hardware_id=status.hardware_id,
                    values=[key_value(key=str(k), value=format_value(v))
                            for k, v in status.values.items()],
                )
                for status in statuses
            ],
        )

    def clock(self, nanoseconds: int) -> Any:
        """rosgraph_msgs/Clock."""
        return self.type("rosgraph_msgs/msg/Clock")(clock=self.time(nanoseconds))
