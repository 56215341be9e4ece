"""The planar transforms between frames, as /tf and /tf_static tell them (no rclpy).

Nav2's local costmap lives in ``odom`` while a GPS path lives in ``map``: the collision check
needs ``map -> odom`` to put the plan on the costmap. tf2_ros has no Python wheel for the
environments without a ROS installation, so this keeps the little the check needs: the newest
transform of each child frame (TF's tree: one parent per child), chained through the tree.
Planar: x, y and the yaw about z; a transform's z, roll and pitch are not used (a ground
robot's map -> odom has none worth a costmap cell). No interpolation: the newest transform
is used with its age, which the caller bounds (``transform_timeout``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mpc_tracker.control.arrays import FloatArray


class FrameError(ValueError):
    """No transform between two frames, or a transform that cannot be one."""


@dataclass(frozen=True)
class PlanarTransform:
    """The pose (x (m), y (m), yaw (rad)) of a child frame in its parent frame.

    Applied to a point given in the child frame, it gives the point in the parent frame.
    """

    x: float
    y: float
    yaw: float

    def compose(self, other: PlanarTransform) -> PlanarTransform:
        """``self * other``: other's child frame in self's parent frame."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return PlanarTransform(self.x + c * other.x - s * other.y,
                               self.y + s * other.x + c * other.y, self.yaw + other.yaw)

    def inverse(self) -> PlanarTransform:
        """The parent frame's pose in the child frame."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return PlanarTransform(-c * self.x - s * self.y, s * self.x - c * self.y, -self.yaw)

    def apply(self, poses: FloatArray) -> FloatArray:
        """(K, 3) poses [x (m), y (m), yaw (rad)] in the child frame, in the parent frame."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        x, y = poses[:, 0], poses[:, 1]
        return np.column_stack((self.x + c * x - s * y, self.y + s * x + c * y,
                                poses[:, 2] + self.yaw))


IDENTITY = PlanarTransform(0.0, 0.0, 0.0)


@dataclass(frozen=True)
class FrameLookup:
    """A transform from one frame into another, and how old its newest knowledge is."""

    transform: PlanarTransform  # source-frame poses -> target-frame poses
    stamp: float  # s: the oldest stamp of its dynamic links; inf when all links are static
    chain: str  # the frames poses pass, source first, for a person: "map -> odom"


@dataclass(frozen=True)
class _Link:
    parent: str
    transform: PlanarTransform  # the child's pose in parent
    stamp: float  # s
    static: bool


class FrameTree:
    """The newest transform of each child frame, from /tf (dynamic) and /tf_static."""

    def __init__(self) -> None:
        self._links: dict[str, _Link] = {}  # child frame -> its link to its parent

    def __len__(self) -> int:
        return len(self._links)

    def receive(self, parent: str, child: str, x: float, y: float, yaw: float, stamp: float,
                static: bool) -> None:
        """One TransformStamped: ``child``'s pose (x, y (m), yaw (rad)) in ``parent``.

        Raises FrameError for one that cannot be a transform (no frame names, the same
        frame twice, a non-finite value); the tree keeps what it had.
        """
        parent, child = parent.lstrip("/"), child.lstrip("/")  # tf2 ignores a leading slash
        if not parent or not child:
            raise FrameError(f"transform with an empty frame name ('{parent}' -> '{child}')")
        if parent == child:
            raise FrameError(f"transform from frame '{parent}' to itself")
        if not all(math.isfinite(value) for value in (x, y, yaw, stamp)):
            raise FrameError(f"transform '{parent}' -> '{child}' is not finite")
        link = self._links.get(child)
        if link is not None and link.parent == parent and not static and stamp < link.stamp:
            return  # an older transform arriving late: the newest holds
        self._links[child] = _Link(parent, PlanarTransform(x, y, yaw), stamp, static)

    def lookup(self, target: str, source: str) -> FrameLookup:
        """The transform taking ``source``-frame poses into ``target``'s; FrameError if none."""
        target, source = target.lstrip("/"), source.lstrip("/")
        if target == source:
            return FrameLookup(IDENTITY, math.inf, target)
        up_source = self._to_root(source)  # [(frame, pose of source in frame, stamp)]
        up_target = {frame: (pose, stamp) for frame, pose, stamp in self._to_root(target)}
        for frame, source_in_frame, source_stamp in up_source:
            if frame in up_target:
                target_in_frame, target_stamp = up_target[frame]
                transform = target_in_frame.inverse().compose(source_in_frame)
                chain = f"{source} -> {target}" if frame in (target, source) else (
                    f"{source} -> {frame} -> {target}")
                return FrameLookup(transform, min(source_stamp, target_stamp), chain)
        known = ", ".join(sorted({*self._links, *(link.parent for link in self._links.values())}))
        raise FrameError(f"no transform from '{source}' to '{target}' on /tf or /tf_static "
                         f"(frames known: {known or 'none'})")

    def _to_root(self, frame: str) -> list[tuple[str, PlanarTransform, float]]:
        """``frame`` and each ancestor, with frame's pose in it and the chain's oldest stamp."""
        path = [(frame, IDENTITY, math.inf)]
        pose, stamp, seen = IDENTITY, math.inf, {frame}
        while (link := self._links.get(frame)) is not None and link.parent not in seen:
            pose = link.transform.compose(pose)
            if not link.static:
                stamp = min(stamp, link.stamp)
            frame = link.parent
            seen.add(frame)
            path.append((frame, pose, stamp))
        return path
