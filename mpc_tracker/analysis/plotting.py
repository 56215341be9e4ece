# SPDX-License-Identifier: Apache-2.0
"""Figures of a run: the study's x, y, phi against time, the XY plane and the inputs.

One writer, :func:`plot_run`, serves the offline runs (``simulate``, ``run``) and, with the
tracking-error panel, recorded bags (:func:`plot_bag`, the ``plot`` command).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mpc_tracker.control.model import wrap_angle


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
    errors: bool = False,
    cross_track_m: np.ndarray | None = None,
    dpi: int = 110,
) -> Path:
    """Write a PNG with the robot (GPS point) against its reference; returns the path.

    ``states``/``reference_states`` (K, 3), ``commands`` (K, 2) [v, alpha];
    ``reference_path_xy`` (M, 2 or more) is drawn in the XY plane. With ``errors`` a fourth
    row shows the position and heading errors and ``cross_track_m`` (K,) if given, log scale.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = 4 if errors else 3
    figure = plt.figure(figsize=(12, 10 if errors else 8), constrained_layout=True)
    grid = figure.add_gridspec(rows, 2)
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
        if row == rows - 1:
            axes.set_xlabel("time (s)")
    if errors:
        _plot_errors(figure.add_subplot(grid[3, 0]), times, states, reference_states,
                     cross_track_m)
    plane = figure.add_subplot(grid[0:rows - 1, 1])
    if reference_path_xy is not None and len(reference_path_xy):
        plane.plot(*np.asarray(reference_path_xy)[:, :2].T, ":", color="0.6", label="path")
    plane.plot(reference_states[:, 0], reference_states[:, 1], "--", color="tab:orange",
               label="reference")
    plane.plot(states[:, 0], states[:, 1], color="tab:blue", label="robot (GPS point)")
    plane.plot(*states[0, :2], "o", color="tab:blue")
    plane.set_xlabel("x east (m)")
    plane.set_ylabel("y north (m)")
    plane.set_aspect("equal", adjustable="datalim")
    plane.grid(True, alpha=0.3)
    plane.legend(loc="best")
    inputs = figure.add_subplot(grid[rows - 1, 1])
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
    figure.savefig(path, dpi=dpi)
    plt.close(figure)
    return path


def _plot_errors(axes, times: np.ndarray, states: np.ndarray, reference_states: np.ndarray,
                 cross_track_m: np.ndarray | None) -> None:
    """Position error (m), |heading error| (rad) and cross-track (m) on a log scale."""
    position_error = np.hypot(*(states[:, :2] - reference_states[:, :2]).T)
    axes.semilogy(times, np.maximum(position_error, 1e-9), color="tab:blue",
                  label="position error (m)")
    heading_error = np.abs(wrap_angle(states[:, 2] - reference_states[:, 2]))
    axes.semilogy(times, np.maximum(heading_error, 1e-9), color="tab:purple",
                  label="|heading error| (rad)")
    if cross_track_m is not None:
        axes.semilogy(times, np.maximum(cross_track_m, 1e-9), color="tab:gray",
                      label="cross-track (m)")
    axes.set_xlabel("time (s)")
    axes.set_ylabel("error")
    axes.grid(True, which="both", alpha=0.3)
    axes.legend(loc="best", fontsize="small")


def plot_bag(bag: str | Path, png: str | Path, overrides: dict | None = None,
             namespace: str = "/") -> Path:
    """The figure of the run recorded in ``bag`` (its parameters, updated by ``overrides``).

    Raises:
        BagError: the bag cannot be read or is not the bag of a run.
        OSError: the PNG cannot be written.
    """
    from mpc_tracker.analysis.evaluation import cross_track, load_run, tracking_series

    run = load_run(bag, namespace)
    values = run.parameters(overrides)
    series = tracking_series(run, values)
    path_xy = run.paths[-1].poses[:, :2] if run.paths else None
    return plot_run(png, series.times, series.states, series.reference_states,
                    series.commands, title=run.directory.name, reference_path_xy=path_xy,
                    errors=True, cross_track_m=cross_track(series), dpi=100)
