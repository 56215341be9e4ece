# SPDX-License-Identifier: Apache-2.0
"""Figures of a run: the study's x, y, phi against time, the XY plane and the inputs."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mpc_tracker.model import wrap_angle


def continuous_heading(heading: np.ndarray, like: np.ndarray | None = None) -> np.ndarray:
    """Unwrapped heading (rad), moved onto the same 2 pi branch as ``like`` if given."""
    unwrapped = np.unwrap(heading)
    if like is not None and len(like):
        unwrapped += like[0] + wrap_angle(unwrapped[0] - like[0]) - unwrapped[0]
    return unwrapped


def plot_run(
    path: str | Path,
    times: np.ndarray,
    states: np.ndarray,
    reference_states: np.ndarray,
    commands: np.ndarray,
    title: str = "",
    reference_path_xy: np.ndarray | None = None,
) -> Path:
    """Write a PNG with the robot (GPS point) against its reference; returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure = plt.figure(figsize=(12, 8), constrained_layout=True)
    grid = figure.add_gridspec(3, 2)
    reference_heading = np.unwrap(reference_states[:, 2])
    series = (
        ("x (m)", states[:, 0], reference_states[:, 0]),
        ("y (m)", states[:, 1], reference_states[:, 1]),
        ("phi (rad)", continuous_heading(states[:, 2], reference_heading), reference_heading),
    )
    for row, (label, robot, reference) in enumerate(series):
        axes = figure.add_subplot(grid[row, 0])
        axes.plot(times, reference, "--", color="tab:orange", label="reference")
        axes.plot(times, robot, color="tab:blue", label="robot")
        axes.set_ylabel(label)
        axes.grid(True, alpha=0.3)
        if row == 0:
            axes.legend(loc="best")
        if row == 2:
            axes.set_xlabel("time (s)")
    plane = figure.add_subplot(grid[0:2, 1])
    if reference_path_xy is not None:
        plane.plot(*reference_path_xy.T, ":", color="0.6", label="path")
    plane.plot(reference_states[:, 0], reference_states[:, 1], "--", color="tab:orange",
               label="reference")
    plane.plot(states[:, 0], states[:, 1], color="tab:blue", label="robot (GPS point)")
    plane.plot(*states[0, :2], "o", color="tab:blue")
    plane.set_xlabel("x east (m)")
    plane.set_ylabel("y north (m)")
    plane.set_aspect("equal", adjustable="datalim")
    plane.grid(True, alpha=0.3)
    plane.legend(loc="best")
    inputs = figure.add_subplot(grid[2, 1])
    inputs.plot(times, commands[:, 0], color="tab:green", label="v (m/s)")
    inputs.set_ylabel("v (m/s)", color="tab:green")
    inputs.set_xlabel("time (s)")
    steering = inputs.twinx()
    steering.plot(times, np.degrees(commands[:, 1]), color="tab:red", label="alpha (deg)")
    steering.set_ylabel("steering alpha (deg)", color="tab:red")
    inputs.grid(True, alpha=0.3)
    if title:
        figure.suptitle(title)
    path = Path(path)
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path
