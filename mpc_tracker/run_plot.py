# SPDX-License-Identifier: Apache-2.0
"""The figure of a recorded run.

The study's x, y, phi against the reference over time, the XY plane, the inputs and the
tracking errors.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mpc_tracker.model import wrap_angle
from mpc_tracker.plotting import continuous_heading


def plot_recorded_run(
    path: str | Path,
    times: np.ndarray,
    states: np.ndarray,
    reference_states: np.ndarray,
    commands: np.ndarray,
    title: str = "",
    path_xy: np.ndarray | None = None,
    cross_track_m: np.ndarray | None = None,
) -> Path:
    """Write a PNG; ``states``/``reference_states`` (K, 3), ``commands`` (K, 2) [v, alpha]."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure = plt.figure(figsize=(12, 10), constrained_layout=True)
    grid = figure.add_gridspec(4, 2)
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
    errors = figure.add_subplot(grid[3, 0])
    position_error = np.hypot(*(states[:, :2] - reference_states[:, :2]).T)
    errors.semilogy(times, np.maximum(position_error, 1e-9), color="tab:blue",
                    label="position error (m)")
    heading_error = np.abs(wrap_angle(states[:, 2] - reference_states[:, 2]))
    errors.semilogy(times, np.maximum(heading_error, 1e-9), color="tab:purple",
                    label="|heading error| (rad)")
    if cross_track_m is not None:
        errors.semilogy(times, np.maximum(cross_track_m, 1e-9), color="tab:gray",
                        label="cross-track (m)")
    errors.set_xlabel("time (s)")
    errors.set_ylabel("error")
    errors.grid(True, which="both", alpha=0.3)
    errors.legend(loc="best", fontsize="small")

    plane = figure.add_subplot(grid[0:3, 1])
    if path_xy is not None and len(path_xy):
        plane.plot(*np.asarray(path_xy)[:, :2].T, ":", color="0.6", label="path")
    plane.plot(reference_states[:, 0], reference_states[:, 1], "--", color="tab:orange",
               label="reference")
    plane.plot(states[:, 0], states[:, 1], color="tab:blue", label="robot (GPS point)")
    plane.plot(*states[0, :2], "o", color="tab:blue")
    plane.set_xlabel("x east (m)")
    plane.set_ylabel("y north (m)")
    plane.set_aspect("equal", adjustable="datalim")
    plane.grid(True, alpha=0.3)
    plane.legend(loc="best")

    inputs = figure.add_subplot(grid[3, 1])
    inputs.plot(times, commands[:, 0], color="tab:green")
    inputs.set_ylabel("v (m/s)", color="tab:green")
    inputs.set_xlabel("time (s)")
    steering = inputs.twinx()
    steering.plot(times, np.degrees(commands[:, 1]), color="tab:red")
    steering.set_ylabel("steering alpha (deg)", color="tab:red")
    inputs.grid(True, alpha=0.3)
    if title:
        figure.suptitle(title)
    path = Path(path)
    figure.savefig(path, dpi=100)
    plt.close(figure)
    return path


def plot_bag(bag: str | Path, png: str | Path, overrides: dict | None = None,
             namespace: str = "/") -> Path:
    """The figure of the run recorded in ``bag`` (its parameters, updated by ``overrides``).

    Raises:
        BagError: the bag cannot be read or is not the bag of a run.
        OSError: the PNG cannot be written.
    """
    from mpc_tracker.evaluation import cross_track, load_run, tracking_series

    run = load_run(bag, namespace)
    values = run.parameters(overrides)
    series = tracking_series(run, values)
    path_xy = run.paths[-1].poses[:, :2] if run.paths else None
    return plot_recorded_run(png, series.times, series.states, series.reference_states,
                             series.commands, title=run.directory.name, path_xy=path_xy,
                             cross_track_m=cross_track(series))
