# SPDX-License-Identifier: Apache-2.0
"""``mpc-tracker compare``: every plant x vehicle x track x speed x controller.

Plants are ``kinematic`` (the controller's own model) and CommonRoad's ``ks``, ``st``,
``mb``; vehicles are ``params`` (the parameters as given) or CommonRoad cars 1-3, whose
geometry and limits (``config/vehicle_N.yaml``) override the parameters for controller and
plant alike. Baselines run with their tuned gains for the vehicle (``config/baselines.yaml``).
Writes ``DIR/compare.json`` (one record per run), ``DIR/compare.md`` (a markdown table, every
row) and ``DIR/xy_<track>.png`` (the path and every controller's antenna trace, one panel per
plant, vehicle and speed). A progress bar goes to stderr.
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
from mpc_tracker.params import SCHEMA_BY_NAME, ParameterError, load_parameter_file, resolve
from mpc_tracker.sim.baselines import DEFAULT_KEY, load_tuned, tuned_gains
from mpc_tracker.sim.experiment import CONTROLLERS, TrackRun, run_track
from mpc_tracker.sim.plants import PLANT_MODELS, VEHICLES, plant_options_from
from mpc_tracker.sim.scenarios import TRACKS, is_track

RECORD_KEYS = ("plant", "vehicle", "track", "speed", "controller", "cross_track_rms_m",
               "cross_track_max_m", "goal_reached", "constraint_violations", "solver_failures",
               "top_speed_m_s", "duration_s", "stopped_because")
CONTROLLER_NAMES = {"mpc": "MPC", "pure_pursuit": "pure pursuit", "stanley": "Stanley"}
DEFAULT_PLANT = "kinematic"
DEFAULT_VEHICLE = "params"  # the parameters as given, no vehicle file


def config_file(name: str) -> Path:
    """A shipped config file: beside the sources, else in the installed share directory."""
    source = Path(__file__).resolve().parents[2] / "config" / name
    if source.exists():
        return source
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("mpc_tracker")) / "config" / name
    except (ImportError, LookupError, ValueError):
        return source


def vehicle_values(values: dict[str, Any], vehicle: str) -> dict[str, Any]:
    """``values`` with CommonRoad vehicle ``vehicle``'s file over them (``params``: as given)."""
    if vehicle == DEFAULT_VEHICLE:
        return dict(values)
    overrides = load_parameter_file(config_file(f"vehicle_{vehicle}.yaml"), "controller")
    merged = dict(values)
    merged.update({k: v for k, v in overrides.items() if k in SCHEMA_BY_NAME})
    return resolve(merged)


def vehicle_key(vehicle: str) -> str:
    """Key of a vehicle's tuned baseline gains."""
    return DEFAULT_KEY if vehicle == DEFAULT_VEHICLE else f"vehicle_{vehicle}"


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
    parser.add_argument("--plants", default=DEFAULT_PLANT,
                        help=f"comma-separated plant models ({', '.join(PLANT_MODELS)})")
    parser.add_argument("--vehicles", default=DEFAULT_VEHICLE,
                        help="comma-separated vehicles: params (the parameters as given) or "
                        "CommonRoad vehicles " + ", ".join(map(str, VEHICLES)))
    parser.add_argument("--baselines", type=Path,
                        help="YAML of tuned baseline gains (default: config/baselines.yaml)")
    parser.add_argument("--duration", type=float,
                        help="seconds per run (default: to the goal or one lap)")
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


def record(run: TrackRun, plant: str = DEFAULT_PLANT, vehicle: str = DEFAULT_VEHICLE
           ) -> dict[str, Any]:
    """The compare.json record of one run."""
    metrics = dict(run.metrics)
    metrics["speed"] = run.speed
    metrics["stopped_because"] = run.reference.end_warning
    metrics["plant"] = plant
    metrics["vehicle"] = vehicle
    return {key: metrics[key] for key in RECORD_KEYS}


def progress_bar(done: int, total: int, label: str, started: float) -> str:
    """One line: ``[#####-----] 12/45  circle 3 m/s stanley  (20 s)``."""
    width = 30
    filled = int(round(width * done / total))
    return (f"\r[{'#' * filled}{'-' * (width - filled)}] {done}/{total}  {label:<36}"
            f"({time.perf_counter() - started:.0f} s)")


def markdown_table(records: list[dict[str, Any]], controllers: list[str]) -> str:
    """Rows: (plant, vehicle,) track, speed; columns: each controller's rms / max (m), goal.

    Also violations; plant and vehicle columns appear when the grid is more than the defaults.
    """
    grids = sorted({(r.get("plant", DEFAULT_PLANT), str(r.get("vehicle", DEFAULT_VEHICLE)))
                    for r in records}, key=_grid_order)
    with_grid = grids != [(DEFAULT_PLANT, DEFAULT_VEHICLE)]
    header = (["plant", "vehicle"] if with_grid else []) + ["track", "speed (m/s)"]
    header += [f"{CONTROLLER_NAMES[c]} rms / max (m)" for c in controllers]
    header += ["goal reached", "constraint violations"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    keyed = {(r.get("plant", DEFAULT_PLANT), str(r.get("vehicle", DEFAULT_VEHICLE)),
              r["track"], r["speed"], r["controller"]): r for r in records}
    rows = sorted({key[:4] for key in keyed},
                  key=lambda row: (_grid_order(row[:2]), _track_order(row[2]), row[3]))
    for plant, vehicle, track, speed in rows:
        cells = ([plant, vehicle] if with_grid else []) + [track, f"{speed:g}"]
        runs = [keyed.get((plant, vehicle, track, speed, c)) for c in controllers]
        for run in runs:
            cells.append("—" if run is None else
                         f"{run['cross_track_rms_m']:.4f} / {run['cross_track_max_m']:.3f}")
        cells.append(" / ".join("—" if r is None else ("yes" if r["goal_reached"] else "no")
                                for r in runs))
        cells.append(" / ".join("—" if r is None else str(r["constraint_violations"])
                                for r in runs))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _grid_order(grid: tuple[str, str]) -> tuple[int, str]:
    plant, vehicle = grid
    return (PLANT_MODELS.index(plant) if plant in PLANT_MODELS else len(PLANT_MODELS), vehicle)


def _track_order(name: str) -> int:
    names = list(TRACKS)
    return names.index(name) if name in names else len(names)


def plot_track(path: Path, runs: list[TrackRun],
               grids: list[tuple[str, str]] | None = None) -> Path:
    """The path and the antenna traces of every controller, a panel per speed.

    A row of panels per plant and vehicle (``grids``, one per run; default: one row).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grids = grids or [(DEFAULT_PLANT, DEFAULT_VEHICLE)] * len(runs)
    rows = sorted(set(grids), key=_grid_order)
    speeds = sorted({run.speed for run in runs})
    figure, axes = plt.subplots(len(rows), len(speeds),
                                figsize=(5.5 * len(speeds), 5.0 * len(rows)),
                                constrained_layout=True, squeeze=False)
    for row, grid in enumerate(rows):
        for column, speed in enumerate(speeds):
            at_speed = [run for run, g in zip(runs, grids, strict=True)
                        if run.speed == speed and g == grid]
            title = "" if len(rows) == 1 else f"{grid[0]} plant, vehicle {grid[1]}: "
            _plot_panel(axes[row][column], at_speed, title)
    figure.savefig(path, dpi=100)
    plt.close(figure)
    return path


def _plot_panel(panel: Any, at_speed: list[TrackRun], title: str) -> None:
    """One panel: the track, the path followed and each controller's trace."""
    if not at_speed:
        panel.set_visible(False)
        return
    speed = at_speed[0].speed
    panel.plot(*at_speed[0].waypoints.T, ":", color="0.3", linewidth=1.0,
               label="track as given")
    panel.plot(*at_speed[0].reference.path.xy.T, color="0.55", linewidth=3.0, alpha=0.5,
               label="path followed")
    for run in at_speed:
        states = run.log.array("states")
        panel.plot(states[:, 0], states[:, 1], linewidth=1.0,
                   label=f"{CONTROLLER_NAMES[run.controller]} "
                   f"(rms {run.metrics['cross_track_rms_m'] * 100:.1f} cm)")
    panel.set_title(f"{title}{at_speed[0].track} at {speed:g} m/s")
    panel.set_xlabel("x east (m)")
    panel.set_ylabel("y north (m)")
    panel.set_aspect("equal", adjustable="datalim")
    panel.grid(True, alpha=0.3)
    panel.legend(loc="best", fontsize=8)


def compare(args: argparse.Namespace) -> int:
    """Run the grid, write compare.json, compare.md and the plots."""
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
    plants = parse_list(args.plants, "plants")
    for name in plants:
        if name not in PLANT_MODELS:
            raise CommandError(f"unknown plant {name!r}: expected {', '.join(PLANT_MODELS)}")
    vehicles = parse_list(args.vehicles, "vehicles")
    for name in vehicles:
        if name != DEFAULT_VEHICLE and name not in map(str, VEHICLES):
            raise CommandError(f"unknown vehicle {name!r}: expected {DEFAULT_VEHICLE} or "
                               f"{', '.join(map(str, VEHICLES))}")
    if args.duration is not None and not args.duration > 0.0:
        raise CommandError(f"--duration must be positive, got {args.duration}")
    plant_options(args.noise, args.delay, args.seed)  # checks the disturbances
    try:
        tuned = load_tuned(args.baselines or config_file("baselines.yaml"))
        by_vehicle = {vehicle: vehicle_values(values, vehicle) for vehicle in vehicles}
    except (ValueError, ParameterError) as error:
        raise CommandError(str(error)) from None
    out = output_directory(args.out)
    total = len(plants) * len(vehicles) * len(tracks) * len(speeds) * len(controllers)
    records: list[dict[str, Any]] = []
    figures = []
    started = time.perf_counter()
    done = 0
    for name in tracks:
        runs: list[TrackRun] = []
        grids: list[tuple[str, str]] = []
        for plant in plants:
            for vehicle in vehicles:
                run_values = dict(by_vehicle[vehicle], plant_model=plant)
                options = plant_options_from(run_values, gps_noise_std=args.noise,
                                             actuation_delay=args.delay, seed=args.seed)
                for speed in speeds:
                    for controller in controllers:
                        label = f"{plant} {vehicle} {name} {speed:g} m/s {controller}"
                        sys.stderr.write(progress_bar(done, total, label, started))
                        sys.stderr.flush()
                        gains = tuned_gains(tuned, controller, vehicle_key(vehicle))
                        try:
                            run = run_track(name, run_values, controller, speed, options,
                                            args.duration, baseline_gains=gains)
                        except (PathError, ParameterError, ValueError) as error:
                            sys.stderr.write("\n")
                            raise CommandError(f"{name}: {error}") from None
                        runs.append(run)
                        grids.append((plant, vehicle))
                        records.append(record(run, plant, vehicle))
                        done += 1
        figures.append(plot_track(out / f"xy_{_file_name(name)}.png", runs, grids))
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
