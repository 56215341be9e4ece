# SPDX-License-Identifier: Apache-2.0
"""The controller publishes its commands and plan paths as CDR bytes it builds itself.

They must be what rclpy would have serialized from path_message: the same bytes apart from
alignment padding (whose content CDR leaves undefined), and the same message when decoded.
"""

from __future__ import annotations

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Path
from rclpy.serialization import deserialize_message, serialize_message

from mpc_tracker.nodes.conversions import (
    command_bytes,
    command_message,
    path_bytes,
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
