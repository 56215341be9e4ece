# SPDX-License-Identifier: Apache-2.0
"""``mpc-tracker compare``: every track x speed x controller on the same plant.

Writes ``DIR/compare.json`` (one record per run), ``DIR/compare.md`` (a markdown table) and
``DIR/xy_<track>.png`` (the path and every controller's antenna trace, one panel per speed).
A progress bar goes to stderr.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from mpc_tracker.commands.common import (
    CommandError,
    add_params_argument,
    load_values,
    output_directory,
    write_json,
)
from mpc_tracker.commands.simulate import plant_options
from mpc_tracker.control.reference import PathError
from mpc_tracker.params import ParameterError
from mpc_tracker.sim.experiment import CONTROLLERS, TrackRun, run_track
from mpc_tracker.sim.scenarios import TRACKS, is_track

RECORD_KEYS = ("track", "speed", "controller", "cross_track_rms_m", "cross_track_max_m",
               "goal_reached", "constraint_violations", "solver_failures", "top_speed_m_s",
               "duration_s", "stopped_because")
CONTROLLER_NAMES = {"mpc": "MPC", "pure_pursuit": "pure pursuit", "stanley": "Stanley"}


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``compare`` subcommand."""
    parser = subparsers.add_parser(
        "compare", help="MPC against pure pursuit and Stanley on the standard tracks"
    )
    parser.add_argument("--tracks", default="all",
                        help=f"comma-separated tracks or 'all' ({', '.join(TRACKS)}); "
                        "file:PATH.csv works too")
    parser.add_argument("--speeds", default="1,3,5", help="comma-separated path speeds (m/s)")
    parser.add_argument("--controllers", default=",".join(CONTROLLERS),
                        help="comma-separated controllers (default: all)")
    parser.add_argument("--noise", type=float, default=0.0, help="GPS noise std (m)")
    parser.add_argument("--delay", type=float, default=0.0, help="actuation delay (s)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the GPS noise")
    add_params_argument(parser)
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.set_defaults(func=compare)


def parse_list(text: str, what: str) -> list[str]:
    """Non-empty comma-separated items."""
    items = [item.strip() for item in text.split(",") if item.strip()]
    if not items:
        raise CommandError(f"--{what} is empty")
    return items


def parse_speeds(text: str) -> list[float]:
    """Positive speeds (m/s)."""
    speeds = []
    for item in parse_list(text, "speeds"):
        try:
            speed = float(item)
        except ValueError:
            raise CommandError(f"--speeds: {item!r} is not a number") from None
        if not speed > 0.0:
            raise CommandError(f"--speeds: {item} is not a positive speed")
        speeds.append(speed)
    return speeds


def record(run: TrackRun) -> dict[str, Any]:
    """The compare.json record of one run."""
    metrics = dict(run.metrics)
    metrics["speed"] = run.speed
    metrics["stopped_because"] = run.reference.end_warning
    return {key: metrics[key] for key in RECORD_KEYS}


def progress_bar(done: int, total: int, label: str, started: float) -> str:
    """One line: ``[#####-----] 12/45  circle 3 m/s stanley  (20 s)``."""
    width = 30
    filled = int(round(width * done / total))
    return (f"\r[{'#' * filled}{'-' * (width - filled)}] {done}/{total}  {label:<36}"
            f"({time.perf_counter() - started:.0f} s)")


def markdown_table(records: list[dict[str, Any]], controllers: list[str]) -> str:
    """Rows: track and speed; columns: each controller's rms / max (m), goal, violations."""
    header = ["track", "speed (m/s)"]
    header += [f"{CONTROLLER_NAMES[c]} rms / max (m)" for c in controllers]
    header += ["goal reached", "constraint violations"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    keyed = {(r["track"], r["speed"], r["controller"]): r for r in records}
    rows = sorted({(r["track"], r["speed"]) for r in records},
                  key=lambda row: (_track_order(row[0]), row[1]))
    for track, speed in rows:
        cells = [track, f"{speed:g}"]
        runs = [keyed.get((track, speed, c)) for c in controllers]
        for run in runs:
            cells.append("—" if run is None else
                         f"{run['cross_track_rms_m']:.4f} / {run['cross_track_max_m']:.3f}")
        cells.append(" / ".join("—" if r is None else ("yes" if r["goal_reached"] else "no")
                                for r in runs))
        cells.append(" / ".join("—" if r is None else str(r["constraint_violations"])
                                for r in runs))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _track_order(name: str) -> int:
    names = list(TRACKS)
    return names.index(name) if name in names else len(names)


def plot_track(path: Path, runs: list[TrackRun]) -> Path:
    """The path and the antenna traces of every controller, one panel per speed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    speeds = sorted({run.speed for run in runs})
    figure, axes = plt.subplots(1, len(speeds), figsize=(5.5 * len(speeds), 5.0),
                                constrained_layout=True, squeeze=False)
    for panel, speed in zip(axes[0], speeds, strict=True):
        at_speed = [run for run in runs if run.speed == speed]
        panel.plot(*at_speed[0].waypoints.T, ":", color="0.3", linewidth=1.0,
                   label="track as given")
        panel.plot(*at_speed[0].reference.path.xy.T, color="0.55", linewidth=3.0, alpha=0.5,
                   label="path followed")
        for run in at_speed:
            states = run.log.array("states")
            panel.plot(states[:, 0], states[:, 1], linewidth=1.0,
                       label=f"{CONTROLLER_NAMES[run.controller]} "
                       f"(rms {run.metrics['cross_track_rms_m'] * 100:.1f} cm)")
        panel.set_title(f"{at_speed[0].track} at {speed:g} m/s")
        panel.set_xlabel("x east (m)")
        panel.set_ylabel("y north (m)")
        panel.set_aspect("equal", adjustable="datalim")
        panel.grid(True, alpha=0.3)
        panel.legend(loc="best", fontsize=8)
    figure.savefig(path, dpi=100)
    plt.close(figure)
    return path


def compare(args: argparse.Namespace) -> int:
    """Run the matrix, write compare.json, compare.md and the plots."""
    values = load_values(args.params)
    tracks = list(TRACKS) if args.tracks == "all" else parse_list(args.tracks, "tracks")
    for name in tracks:
        if not is_track(name):
            raise CommandError(
                f"unknown track {name!r}: expected {', '.join(TRACKS)}, all or file:PATH.csv"
            )
    speeds = parse_speeds(args.speeds)
    controllers = parse_list(args.controllers, "controllers")
    for name in controllers:
        if name not in CONTROLLERS:
            raise CommandError(f"unknown controller {name!r}: expected {', '.join(CONTROLLERS)}")
    options = plant_options(args.noise, args.delay, args.seed)
    out = output_directory(args.out)
    total = len(tracks) * len(speeds) * len(controllers)
    records: list[dict[str, Any]] = []
    figures = []
    started = time.perf_counter()
    done = 0
    for name in tracks:
        runs: list[TrackRun] = []
        for speed in speeds:
            for controller in controllers:
                sys.stderr.write(progress_bar(done, total, f"{name} {speed:g} m/s {controller}",
                                              started))
                sys.stderr.flush()
                try:
                    run = run_track(name, values, controller, speed, options)
                except (PathError, ParameterError) as error:
                    sys.stderr.write("\n")
                    raise CommandError(f"{name}: {error}") from None
                runs.append(run)
                records.append(record(run))
                done += 1
        figures.append(plot_track(out / f"xy_{_file_name(name)}.png", runs))
    sys.stderr.write(progress_bar(done, total, "done", started) + "\n")
    write_json(out / "compare.json", records)
    table = markdown_table(records, controllers)
    (out / "compare.md").write_text(
        f"Cross-track error of the true antenna point (m): GPS noise {args.noise:g} m, "
        f"actuation delay {args.delay:g} s, seed {args.seed}.\n\n" + table
    )
    print(table, end="")
    print(f"wrote {out / 'compare.json'}, {out / 'compare.md'} and {len(figures)} plots")
    return 0


def _file_name(track: str) -> str:
    """A file-name-safe form of a track name (``file:a/b.csv`` -> ``file_b``)."""
    stem = Path(track.split(":", 1)[1]).stem if track.startswith("file:") else track
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in stem)
