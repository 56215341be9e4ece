# SPDX-License-Identifier: Apache-2.0
"""The planar frame tree that places a costmap in another frame under the plan (issue 20).

Checked against transforms composed by hand from rotation matrices (numpy), not against the
module's own formulas: a point's homogeneous coordinates through each link in turn.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mpc_tracker.control.frame_tree import FrameError, FrameTree


def matrix(x: float, y: float, yaw: float) -> np.ndarray:
    """The 3 x 3 homogeneous matrix of a child frame's pose in its parent."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, x], [s, c, y], [0.0, 0.0, 1.0]])


def tree() -> FrameTree:
    frames = FrameTree()
    frames.receive("map", "odom", 5.0, 2.0, 0.3, stamp=10.0, static=False)
    frames.receive("odom", "base_link", 1.0, -1.0, -0.7, stamp=12.0, static=False)
    frames.receive("base_link", "gps_link", 0.5, 0.2, 0.0, stamp=0.0, static=True)
    frames.receive("map", "utm", -300.0, 40.0, 1.1, stamp=0.0, static=True)
    return frames


@pytest.mark.parametrize("target, source, chain", [
    ("map", "odom", [("map", "odom")]),
    ("odom", "map", [("odom", "map")]),
    ("map", "gps_link", [("map", "odom"), ("odom", "base_link"), ("base_link", "gps_link")]),
    ("gps_link", "utm", [("gps_link", "base_link"), ("base_link", "odom"), ("odom", "map"),
                         ("map", "utm")]),
])
def test_a_lookup_moves_poses_as_the_chain_of_links_does(target, source, chain):
    links = {("map", "odom"): matrix(5.0, 2.0, 0.3),
             ("odom", "base_link"): matrix(1.0, -1.0, -0.7),
             ("base_link", "gps_link"): matrix(0.5, 0.2, 0.0),
             ("map", "utm"): matrix(-300.0, 40.0, 1.1)}
    expected = np.eye(3)
    for parent, child in chain:
        expected = expected @ (links[(parent, child)] if (parent, child) in links
                               else np.linalg.inv(links[(child, parent)]))
    poses = np.array([[0.0, 0.0, 0.0], [3.0, -4.0, 0.5], [-10.0, 7.5, -2.0]])
    moved = tree().lookup(target, source).transform.apply(poses)
    points = expected @ np.column_stack((poses[:, :2], np.ones(len(poses)))).T
    assert moved[:, :2] == pytest.approx(points[:2].T, abs=1e-9)
    turn = math.atan2(expected[1, 0], expected[0, 0])
    wrapped = np.angle(np.exp(1j * (moved[:, 2] - poses[:, 2] - turn)))
    assert wrapped == pytest.approx(0.0, abs=1e-9)


def test_the_age_of_a_lookup_is_its_oldest_dynamic_link():
    frames = tree()
    assert frames.lookup("map", "gps_link").stamp == 10.0
    assert frames.lookup("base_link", "gps_link").stamp == math.inf  # static only
    assert frames.lookup("map", "utm").stamp == math.inf
    assert frames.lookup("odom", "map").chain == "map -> odom"
    assert frames.lookup("utm", "odom").chain == "odom -> map -> utm"


def test_the_newest_transform_of_a_child_wins_and_a_late_older_one_is_ignored():
    frames = tree()
    frames.receive("map", "odom", 6.0, 2.0, 0.3, stamp=11.0, static=False)
    frames.receive("map", "odom", 0.0, 0.0, 0.0, stamp=9.0, static=False)  # late, older
    assert frames.lookup("map", "odom").transform.x == 6.0
    frames.receive("/map", "/odom", 7.0, 2.0, 0.3, stamp=12.0, static=False)  # tf2's slashes
    assert frames.lookup("map", "odom").transform.x == 7.0


def test_frames_that_are_not_connected_are_an_error_naming_what_is_known():
    with pytest.raises(FrameError, match="no transform from 'earth' to 'map'.*frames known: "
                                         "base_link, gps_link, map, odom, utm"):
        tree().lookup("map", "earth")
    with pytest.raises(FrameError, match="frames known: none"):
        FrameTree().lookup("map", "odom")
    assert FrameTree().lookup("map", "/map").chain == "map"  # the same frame: identity
