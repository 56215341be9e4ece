# SPDX-License-Identifier: Apache-2.0
"""``mpc-tracker compare``: every plant x vehicle x track x speed x controller.

Plants are ``kinematic`` (the controller's own model) and CommonRoad's ``ks``, ``st``,
``mb``; vehicles are ``params`` (the parameters as given) or CommonRoad cars 1-3, whose
geometry and limits (``config/vehicle_N.yaml``) override the parameters for controller and
plant alike; the file's other values (lags, tuning) yield to a ``--params`` file's.
Baselines run with their tuned gains for the vehicle (``config/baselines.yaml``).
Writes ``DIR/compare.json`` (one record per run), ``DIR/compare.md`` (a markdown table, every
row) and ``DIR/xy_<track>.png`` (the path and every controller's antenna trace, one panel per
plant, vehicle and speed). A progress bar goes to stderr.

Every run (a cell) is one Dask task: on a local cluster of one worker per core, or on an
existing scheduler (``--scheduler``). Cells are deterministic (their seed is a parameter), so
the results are the same wherever they run. Each finished cell is kept in ``DIR/cells`` and
the tables (also ``DIR/compare.parquet``) are assembled from complete cells only: a rerun
into the same directory runs only the cells not done yet.

With ``--plant-family FILE`` the plants are a sampled family instead (``config/plant_family.yaml``,
:mod:`mpc_tracker.sim.family`; docs/plant_family.md): ``--family-size`` plants per vehicle, each
row naming its ``plant_sample`` and the sampled values; ``DIR/family_summary.json`` and the top of
``DIR/compare.md`` give, per track and speed, the median, p90 and worst of the MPC's RMS over
the best baseline's; ``DIR/family_ratios.png`` their distribution and
``DIR/error_along_path_<track>.png`` one sample's cross-track error against arc length.
``--identify`` first identifies each sample from one drive of its own
(:mod:`mpc_tracker.commands.family_identify`) and runs the MPC with what it found as well.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from collections.abc import Callable, Iterable, Mapping
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mpc_tracker.analysis.family_report import (
    ErrorLine,
    along_path,
    ratios,
    render_error_along_path,
    render_ratio_figure,
    summarise,
    summary_table,
)
from mpc_tracker.analysis.fleet import (
    Cell,
    CellResult,
    FleetError,
    add_cluster_arguments,
    dask_client,
    run_grid,
    write_atomically,
    write_parquet,
    write_text,
)
from mpc_tracker.commands.common import (
    CommandError,
    add_params_argument,
    load_overrides,
    load_values,
    output_directory,
)
from mpc_tracker.commands.family_identify import (
    IDENTIFICATION_TRACK,
    IDENTIFIED_DIRECTORY,
    identification_cells,
    identification_table,
    identify_samples,
)
from mpc_tracker.commands.identify import CONTROLLER_PARAMETERS
from mpc_tracker.commands.simulate import plant_options
from mpc_tracker.control.reference import PathError
from mpc_tracker.params import SCHEMA_BY_NAME, ParameterError, load_parameter_file, resolve
from mpc_tracker.sim.baselines import DEFAULT_KEY, load_tuned, tuned_gains
from mpc_tracker.sim.experiment import (
    CONTROLLERS,
    TrackRun,
    geometry_from,
    run_track,
    track_values,
)
from mpc_tracker.sim.family import (
    FamilyError,
    PlantFamily,
    PlantSample,
    load_family,
    sample_family,
)
from mpc_tracker.sim.plants import PLANT_MODELS, VEHICLES, plant_from_values, plant_options_from
from mpc_tracker.sim.scenarios import TRACKS, is_track
from mpc_tracker.sim.scenarios import track as load_track

RECORD_KEYS = ("plant", "vehicle", "track", "speed", "controller", "cross_track_rms_m",
               "cross_track_max_m", "goal_reached", "constraint_violations", "solver_failures",
               "top_speed_m_s", "duration_s", "stopped_because")
IDENTIFIED = "mpc_identified"  # the MPC with what `identify` found from a bag of the plant
# The MPC with the vehicle file as it ships, its guessed lags not told the plant's: what a
# car's owner runs before identifying (a family column, asked for with --controllers).
SHIPPED = "mpc_shipped"
CONTROLLER_NAMES = {"mpc": "MPC", "pure_pursuit": "pure pursuit", "stanley": "Stanley",
                    IDENTIFIED: "MPC (identified)", SHIPPED: "MPC (shipped lags)"}
MPC_COLUMNS = ("mpc", SHIPPED, IDENTIFIED)  # the runs of the MPC, each against the baselines
DEFAULT_PLANT = "kinematic"
DEFAULT_VEHICLE = "params"  # the parameters as given, no vehicle file
DEFAULT_TRACKS = "all"
DEFAULT_SPEEDS = "1,3,5"
# What tells cells apart (plant_sample: the family's sample, absent in other grids).
CELL_NAMES = ("plant", "vehicle", "plant_sample", "track", "speed", "controller")
FAMILY_FILE = "plant_family.yaml"  # the shipped family (--plant-family default)
FAMILY_GAINS_PREFIX = "family_"  # baselines.yaml keys of gains swept over the family
CELLS_DIRECTORY = "cells"
FIGURE_PRIORITY = 1  # a track's figure starts before the cells still queued (Dask priority)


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


# What a car file says of the car itself. The plant is that CommonRoad car, so these always
# come from its file: a --params value would describe another car than the one driven.
CAR_PARAMETERS = frozenset({
    "vehicle", "wheelbase", "gps_offset_forward", "gps_offset_left", "steering_limit",
    "steering_rate_limit", "speed_limit", "acceleration_limit", "vehicle_mass",
    "cog_to_rear_axle", "cornering_stiffness_front", "cornering_stiffness_rear"})


def vehicle_values(values: dict[str, Any], vehicle: str,
                   given: Iterable[str] = ()) -> dict[str, Any]:
    """``values`` with CommonRoad vehicle ``vehicle``'s file over them (``params``: as given).

    The file's geometry and limits (:data:`CAR_PARAMETERS`) are the car's and always win.
    The rest of the file (the lags, a guess for a car not identified, and the estimator's and
    the cost's tuning) is where a user starts: what ``given`` (the user's parameter file)
    names keeps the user's value.
    """
    if vehicle == DEFAULT_VEHICLE:
        return dict(values)
    overrides = load_parameter_file(config_file(f"vehicle_{vehicle}.yaml"), "controller")
    kept = set(given) - CAR_PARAMETERS
    merged = dict(values)
    merged.update({k: v for k, v in overrides.items() if k in SCHEMA_BY_NAME and k not in kept})
    return resolve(merged)


def vehicle_key(vehicle: str) -> str:
    """Key of a vehicle's tuned baseline gains."""
    return DEFAULT_KEY if vehicle == DEFAULT_VEHICLE else f"vehicle_{vehicle}"


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``compare`` subcommand."""
    parser = subparsers.add_parser(
        "compare", help="MPC against pure pursuit and Stanley on the standard tracks"
    )
    parser.add_argument("--tracks",
                        help=f"comma-separated tracks or 'all' ({', '.join(TRACKS)}); "
                        "file:PATH.csv works too (default: all; with --plant-family the "
                        "family's)")
    parser.add_argument("--speeds", help="comma-separated path speeds (m/s) (default: "
                        f"{DEFAULT_SPEEDS}; with --plant-family each track's in the family)")
    parser.add_argument("--controllers", default=",".join(CONTROLLERS),
                        help="comma-separated controllers (default: all); with --plant-family "
                             "also mpc_shipped, the MPC with the vehicle file's own lags")
    parser.add_argument("--noise", type=float, default=0.0, help="GPS noise std (m)")
    parser.add_argument("--delay", type=float, default=0.0, help="actuation delay (s)")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the GPS noise (with --plant-family: of the sampling)")
    parser.add_argument("--plants",
                        help=f"comma-separated plant models ({', '.join(PLANT_MODELS)}; "
                        f"default {DEFAULT_PLANT})")
    parser.add_argument("--vehicles",
                        help="comma-separated vehicles: params (the parameters as given) or "
                        "CommonRoad vehicles " + ", ".join(map(str, VEHICLES))
                        + f" (default {DEFAULT_VEHICLE}; with --plant-family the family's)")
    parser.add_argument("--baselines", type=Path,
                        help="YAML of tuned baseline gains (default: config/baselines.yaml)")
    parser.add_argument("--duration", type=float,
                        help="seconds per run (default: to the goal or one lap)")
    family = parser.add_argument_group("plant family (docs/plant_family.md)")
    family.add_argument("--plant-family", metavar="FILE",
                        help="run sampled plants of this family file instead of --plants "
                        f"('default': the shipped config/{FAMILY_FILE})")
    family.add_argument("--family-size", type=int, metavar="N",
                        help="plants per vehicle (default: the family file's size); growing "
                        "it keeps the samples and results already there")
    family.add_argument("--samples", metavar="LIST",
                        help="only these sample indices of each vehicle, e.g. 4,22 or 0-9 "
                        "(default: all of --family-size); a sample is the same plant whichever "
                        "others run, so a worst row can be rerun alone")
    family.add_argument("--figure-sample", type=int, metavar="I",
                        help="the sample drawn in the xy and error-along-path figures (default: "
                        "the first that runs)")
    family.add_argument("--controller-params-per-sample", type=Path, metavar="DIR",
                        help="parameter files DIR/vehicle_V/sample_I.yaml (what `mpc-tracker "
                        "identify` found from a bag of that plant): each adds an MPC run with "
                        "it over the vehicle's YAML, the 'MPC (identified)' column")
    family.add_argument("--identify", action="store_true",
                        help="make those files: per sample, one drive of that plant by the MPC "
                        "with the shipped YAML, its bag identified (OUT/identified/vehicle_V/"
                        "sample_I.yaml); refused samples are reported and get no identified run")
    add_params_argument(parser)
    add_cluster_arguments(parser)
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.set_defaults(func=compare)


def parse_list(text: str, what: str) -> list[str]:
    """Non-empty comma-separated items."""
    items = [item.strip() for item in text.split(",") if item.strip()]
    if not items:
        raise CommandError(f"--{what} is empty")
    return items


def parse_tracks(text: str) -> list[str]:
    """Track names, or ``all``; each a standard track or ``file:PATH.csv``."""
    tracks = list(TRACKS) if text == "all" else parse_list(text, "tracks")
    for name in tracks:
        if not is_track(name):
            raise CommandError(
                f"unknown track {name!r}: expected {', '.join(TRACKS)}, all or file:PATH.csv"
            )
    return tracks


def parse_controllers(text: str, family: bool = False) -> list[str]:
    """Controller names, each one of :data:`CONTROLLERS` (and, in a family, ``mpc_shipped``)."""
    known = (*CONTROLLERS, SHIPPED) if family else CONTROLLERS
    controllers = parse_list(text, "controllers")
    for name in controllers:
        if name not in known:
            hint = " (mpc_shipped: with --plant-family)" if name == SHIPPED else ""
            raise CommandError(f"unknown controller {name!r}: expected "
                               f"{', '.join(known)}{hint}")
    return controllers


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
        lines.append("| " + " | ".join(cells + _run_cells(runs)) + " |")
    return "\n".join(lines) + "\n"


def _run_cells(runs: list[dict[str, Any] | None]) -> list[str]:
    """A table row's cells of its controllers' runs: rms / max each, goals, violations."""
    cells = ["—" if r is None else f"{r['cross_track_rms_m']:.4f} / {r['cross_track_max_m']:.3f}"
             for r in runs]
    cells.append(" / ".join("—" if r is None else ("yes" if r["goal_reached"] else "no")
                            for r in runs))
    cells.append(" / ".join("—" if r is None else str(r["constraint_violations"])
                            for r in runs))
    return cells


def _grid_order(grid: tuple[str, str]) -> tuple[int, str]:
    plant, vehicle = grid
    return (PLANT_MODELS.index(plant) if plant in PLANT_MODELS else len(PLANT_MODELS), vehicle)


def _track_order(name: str) -> int:
    names = list(TRACKS)
    return names.index(name) if name in names else len(names)


@dataclass(frozen=True)
class Trace:
    """What a plot needs of a run: kept with each cell, so a resumed grid plots every run."""

    track: str
    controller: str
    speed: float
    cross_track_rms_m: float
    waypoints: np.ndarray  # (K, 2) the track as given
    path_xy: np.ndarray  # (M, 2) the path followed
    states_xy: np.ndarray  # (S, 2) the true antenna point
    closed: bool = False  # the path is a loop (its last point joins its first)

    @classmethod
    def of(cls, run: TrackRun) -> Trace:
        """The trace of a finished run."""
        return cls(run.track, run.controller, run.speed, run.metrics["cross_track_rms_m"],
                   run.waypoints, run.reference.path.xy, run.log.array("states")[:, :2],
                   bool(run.reference.closed))

    @classmethod
    def from_cell(cls, record: Mapping[str, Any], arrays: Mapping[str, np.ndarray]) -> Trace:
        """The trace kept with a cell's result."""
        return cls(record["track"], record["controller"], record["speed"],
                   record["cross_track_rms_m"], arrays["waypoints"], arrays["path_xy"],
                   arrays["states_xy"], bool(arrays.get("path_closed", False)))


def plot_track(path: Path, runs: list[TrackRun | Trace],
               grids: list[tuple[str, str]] | None = None) -> Path:
    """The path and the antenna traces of every controller, a panel per speed.

    A row of panels per plant and vehicle (``grids``, one per run; default: one row).
    """
    return write_bytes(path, render_track(runs, grids))


def write_bytes(path: Path, content: bytes) -> Path:
    """A binary file (a figure), written atomically."""
    return write_atomically(path, lambda stream: stream.write(content))


def render_track(runs: list[TrackRun | Trace],
                 grids: list[tuple[str, str]] | None = None) -> bytes:
    """``plot_track``'s figure as PNG bytes: drawn on a worker, written by the client."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = [run if isinstance(run, Trace) else Trace.of(run) for run in runs]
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
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=100)
    plt.close(figure)
    return buffer.getvalue()


def _plot_panel(panel: Any, at_speed: list[Trace], title: str) -> None:
    """One panel: the track, the path followed and each controller's trace."""
    if not at_speed:
        panel.set_visible(False)
        return
    speed = at_speed[0].speed
    panel.plot(*at_speed[0].waypoints.T, ":", color="0.3", linewidth=1.0,
               label="track as given")
    panel.plot(*at_speed[0].path_xy.T, color="0.55", linewidth=3.0, alpha=0.5,
               label="path followed")
    for run in at_speed:
        panel.plot(run.states_xy[:, 0], run.states_xy[:, 1], linewidth=1.0,
                   label=f"{CONTROLLER_NAMES[run.controller]} "
                   f"(rms {run.cross_track_rms_m * 100:.1f} cm)")
    panel.set_title(f"{title}{at_speed[0].track} at {speed:g} m/s")
    panel.set_xlabel("x east (m)")
    panel.set_ylabel("y north (m)")
    panel.set_aspect("equal", adjustable="datalim")
    panel.grid(True, alpha=0.3)
    panel.legend(loc="best", fontsize=8)


def compare(args: argparse.Namespace) -> int:
    """Run the grid, write compare.json, compare.md and the plots."""
    if args.plant_family is not None:
        return compare_family(args)
    for option in ("family_size", "samples", "figure_sample", "controller_params_per_sample"):
        if getattr(args, option) is not None:
            raise CommandError(f"--{option.replace('_', '-')} needs --plant-family")
    if args.identify:
        raise CommandError("--identify needs --plant-family")
    values = load_values(args.params)
    tracks = parse_tracks(args.tracks or DEFAULT_TRACKS)
    speeds = parse_speeds(args.speeds or DEFAULT_SPEEDS)
    controllers = parse_controllers(args.controllers)
    plants = parse_list(args.plants or DEFAULT_PLANT, "plants")
    for name in plants:
        if name not in PLANT_MODELS:
            raise CommandError(f"unknown plant {name!r}: expected {', '.join(PLANT_MODELS)}")
    vehicles = parse_list(args.vehicles or DEFAULT_VEHICLE, "vehicles")
    for name in vehicles:
        if name != DEFAULT_VEHICLE and name not in map(str, VEHICLES):
            raise CommandError(f"unknown vehicle {name!r}: expected {DEFAULT_VEHICLE} or "
                               f"{', '.join(map(str, VEHICLES))}")
    if args.duration is not None and not args.duration > 0.0:
        raise CommandError(f"--duration must be positive, got {args.duration}")
    plant_options(args.noise, args.delay, args.seed)  # checks the disturbances
    try:
        tuned = load_tuned(args.baselines or config_file("baselines.yaml"))
        given = load_overrides(args.params)
        by_vehicle = {vehicle: vehicle_values(values, vehicle, given) for vehicle in vehicles}
    except (ValueError, ParameterError) as error:
        raise CommandError(str(error)) from None
    cells = compare_cells(values=by_vehicle, tracks=tracks, plants=plants, vehicles=vehicles,
                          speeds=speeds, controllers=controllers, tuned=tuned, noise=args.noise,
                          delay=args.delay, seed=args.seed, duration=args.duration)
    out = output_directory(args.out)
    try:
        results, figures = run_cells(cells, out, args.scheduler, args.workers)
        return write_outputs(out, cells, results, tracks, controllers, args, figures)
    except FleetError as error:
        raise CommandError(str(error)) from None


def compare_cells(values: Mapping[str, dict[str, Any]], tracks: list[str], plants: list[str],
                  vehicles: list[str], speeds: list[float], controllers: list[str],
                  tuned: Mapping[str, Any], noise: float, delay: float, seed: int,
                  duration: float | None, traces: bool = True) -> list[Cell]:
    """The grid's cells in the table's order; each holds everything its run depends on.

    ``values`` are the parameters per vehicle. Raises CommandError for a track, speed or
    plant that no cell could run (checked here, before any cluster starts).
    """
    digests = {name: _track_digest(name) for name in tracks}
    for plant in plants:
        for vehicle in vehicles:
            _check_plant(dict(values[vehicle], plant_model=plant), speeds)
    cells = []
    for name in tracks:
        for plant in plants:
            for vehicle in vehicles:
                run_values = dict(values[vehicle], plant_model=plant)
                for speed in speeds:
                    for controller in controllers:
                        gains = tuned_gains(tuned, controller, vehicle_key(vehicle))
                        cells.append(Cell({
                            "plant": plant, "vehicle": vehicle, "track": name, "speed": speed,
                            "controller": controller, "values": run_values, "noise": noise,
                            "delay": delay, "seed": seed, "duration": duration,
                            "gains": gains, "track_digest": digests[name], "traces": traces,
                        }))
    return cells


def _track_digest(name: str) -> str:
    """The track's waypoints as a digest (a changed path file is a new cell); checks the track."""
    try:
        poses = load_track(name).poses
    except (PathError, ValueError) as error:
        raise CommandError(f"{name}: {error}") from None
    return hashlib.sha256(np.ascontiguousarray(poses, dtype=float).tobytes()).hexdigest()[:16]


def _check_plant(values: dict[str, Any], speeds: list[float]) -> None:
    """Fail in one line for speeds or a plant the parameters cannot run."""
    try:
        for speed in speeds:
            track_values(values, speed)
        plant_from_values(values, geometry_from(values), np.zeros(3))
    except (ParameterError, ValueError) as error:
        raise CommandError(str(error)) from None


def compare_cell(params: Mapping[str, Any]) -> dict[str, Any]:
    """One run of the grid (on a worker): its compare.json record and its plot's arrays.

    A family cell (``plant_sample`` in its parameters) tells the MPC the values' delay
    (``compensate_delay`` false: the sample's estimate, not the plant's delay) and adds the
    sample's fields to its record; an ``mpc_identified`` cell runs the MPC.
    """
    values = params["values"]
    options = plant_options_from(values, gps_noise_std=params["noise"],
                                 actuation_delay=params["delay"], seed=params["seed"])
    controller = "mpc" if params["controller"] in MPC_COLUMNS else params["controller"]
    run = run_track(params["track"], values, controller, params["speed"], options,
                    params["duration"], compensate_delay=params.get("compensate_delay", True),
                    baseline_gains=params["gains"])
    arrays = {}
    if params.get("traces", True):
        trace = Trace.of(run)
        arrays = {"waypoints": trace.waypoints, "path_xy": trace.path_xy,
                  "states_xy": trace.states_xy, "path_closed": np.array(trace.closed)}
    row = record(run, params["plant"], params["vehicle"])
    if "plant_sample" in params:
        row.update(params["sample"])
        if params["controller"] in (SHIPPED, IDENTIFIED):  # not told the sample's estimates
            row.update({name: float(values[name]) for name in CONTROLLER_PARAMETERS})
        row["controller"] = params["controller"]
        row["baseline_gains"] = json.dumps(params["gains"], sort_keys=True)
    return {"record": row, "arrays": arrays}


def cell_label(cell: Cell) -> str:
    """``st 2 s_curve 4 m/s mpc``: a cell for the progress bar (``st 2#5 ...``: sample 5)."""
    p = cell.params
    sample = f"#{p['plant_sample']}" if "plant_sample" in p else ""
    return (f"{p['plant']} {p['vehicle']}{sample} {p['track']} {p['speed']:g} m/s "
            f"{p['controller']}")


def expected_cost(cells: list[Cell]) -> Any:
    """A cell's expected run time for ``run_grid``: the track's total, then the cell's own.

    A run's cost is about its simulated time, track length / speed. Tracks go costliest first,
    and within a track its costliest cells: each track's figure is drawn on a worker while the
    next track runs, and the last cells are the shortest ones.
    """
    lengths = {name: _track_length(name) for name in {cell.params["track"] for cell in cells}}

    def seconds(cell: Cell) -> float:
        return lengths[cell.params["track"]] / cell.params["speed"]

    by_track: dict[str, float] = {}
    for cell in cells:
        by_track[cell.params["track"]] = by_track.get(cell.params["track"], 0.0) + seconds(cell)
    return lambda cell: (by_track[cell.params["track"]], seconds(cell))


def _track_length(name: str) -> float:
    """Length of a track's waypoint polyline (m)."""
    xy = np.asarray(load_track(name).poses, dtype=float)[:, :2]
    return float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))


def run_cells(cells: list[Cell], out: Path, scheduler: str | None, workers: int | None,
              stream: Any = None, drawn: Callable[[Cell], bool] | None = None,
              client: Any = None) -> tuple[dict[str, CellResult], dict[str, bytes | str]]:
    """Run the cells on Dask with a progress bar; finished ones are kept in ``out/cells``.

    Each track's figure is drawn on the cluster as soon as its last cell is done, while
    the rest of the grid runs; ``drawn(cell)`` (default: every cell) picks the runs it shows.
    Returns the results and, per track, its PNG bytes (or why it could not be drawn; a track
    with no complete cell has none). Tables of an earlier run are removed first, so none is
    left that does not describe this grid; on Ctrl-C the cells done so far stay for the next
    run. The last line says where the time went. ``client``: a Dask client to run on (the
    caller's cluster, kept open), else one on ``scheduler`` or a local cluster of ``workers``.
    """
    stream = stream or sys.stderr
    for name in ("compare.json", "compare.md", "compare.parquet", FAMILY_SUMMARY):
        (out / name).unlink(missing_ok=True)
    started = time.perf_counter()
    stream.write(progress_bar(0, len(cells), "starting the cluster", started))
    stream.flush()
    remaining: dict[str, int] = {}  # cells of each track not reported yet (as run_grid: once)
    for cell in {cell.key: cell for cell in cells}.values():
        remaining[cell.params["track"]] = remaining.get(cell.params["track"], 0) + 1
    finished: dict[str, list[CellResult]] = {name: [] for name in remaining}
    drawing: dict[str, Any] = {}
    given = client

    def show(result: CellResult, done: int, total: int) -> None:
        label = cell_label(result.cell) + ("" if result.ok else " FAILED")
        stream.write(progress_bar(done, total, label, started))
        stream.flush()
        name = result.cell.params["track"]
        finished[name].append(result)
        remaining[name] -= 1
        complete = [r for r in finished[name] if r.ok and (drawn is None or drawn(r.cell))]
        if remaining[name] == 0 and complete:
            traces = [Trace.from_cell(r.record, r.arrays) for r in complete]
            grids = [(r.cell.params["plant"], r.cell.params["vehicle"]) for r in complete]
            drawing[name] = client.submit(render_track, traces, grids, pure=False,
                                          priority=FIGURE_PRIORITY)

    timing: dict[str, float] = {}
    try:
        with (nullcontext(given) if given is not None
              else dask_client(scheduler, workers)) as client:
            timing["cluster start"] = time.perf_counter() - started
            results = run_grid(client, compare_cell, cells, out / CELLS_DIRECTORY, show,
                               cost=expected_cost(cells))
            timing["cells"] = time.perf_counter() - started - timing["cluster start"]
            figures = {name: _figure(future) for name, future in drawing.items()}
            timing["figures after the last cell"] = (time.perf_counter() - started
                                                     - sum(timing.values()))
            closing = time.perf_counter()
        timing["cluster close"] = time.perf_counter() - closing
    except KeyboardInterrupt:
        stream.write(f"\ninterrupted: the finished cells are kept in {out / CELLS_DIRECTORY}; "
                     "the same command resumes\n")
        raise
    except FleetError:
        stream.write("\n")
        raise
    stream.write(progress_bar(len(results), len(cells), "done", started) + "\n")
    stream.write(", ".join(f"{what} {seconds:.1f} s" for what, seconds in timing.items())
                 + "\n")
    return results, figures


def _figure(future: Any) -> bytes | str:
    """A drawn figure's bytes, or the one-line reason it could not be drawn."""
    try:
        return future.result()
    except Exception as error:  # noqa: BLE001 - a figure that fails leaves the tables whole
        return f"{type(error).__name__}: {error}".splitlines()[0]


def write_outputs(out: Path, cells: list[Cell], results: dict[str, CellResult],
                  tracks: list[str], controllers: list[str], args: argparse.Namespace,
                  drawn: Mapping[str, bytes | str]) -> int:
    """compare.json, compare.parquet, compare.md and the plots, from the complete cells.

    ``drawn``: each track's figure (PNG bytes) or why it could not be drawn (a warning).
    Failed cells are reported with their parameters on stderr (exit code 1).
    """
    done = [results[cell.key] for cell in cells if results[cell.key].ok]
    failed = [results[cell.key] for cell in cells if not results[cell.key].ok]
    records = [result.record for result in done]
    figures = _write_track_figures(drawn, tracks, out)
    write_text(out / "compare.json", json.dumps(records, indent=2, sort_keys=True) + "\n")
    write_parquet(out / "compare.parquet", records)
    table = markdown_table(records, controllers)
    missing = "".join(f"- FAILED {r.cell.describe(CELL_NAMES)}: {r.error}\n" for r in failed)
    write_text(out / "compare.md",
               f"Cross-track error of the true antenna point (m): GPS noise {args.noise:g} m, "
               f"actuation delay {args.delay:g} s, seed {args.seed}.\n\n" + table
               + (f"\n{len(failed)} of {len(cells)} runs failed:\n{missing}" if failed else ""))
    print(table, end="")
    print(f"wrote {out / 'compare.json'}, {out / 'compare.md'} and {len(figures)} plots")
    for result in failed:
        print(f"mpc-tracker compare: cell {result.cell.describe(CELL_NAMES)} failed: "
              f"{result.error}", file=sys.stderr)
    return 1 if failed else 0


def _file_name(track: str) -> str:
    """A file-name-safe form of a track name (``file:a/b.csv`` -> ``file_b``)."""
    stem = Path(track.split(":", 1)[1]).stem if track.startswith("file:") else track
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in stem)


def _write_track_figures(drawn: dict[str, Any], tracks: list[str], out: Path) -> list[Path]:
    """Each track's xy figure (PNG bytes) written as ``xy_TRACK.png``; why one is not, said.

    Returns the paths written.
    """
    figures = []
    for name in tracks:
        figure = drawn.get(name)
        path = out / f"xy_{_file_name(name)}.png"
        if isinstance(figure, bytes):
            figures.append(write_bytes(path, figure))
        elif figure is not None:
            print(f"mpc-tracker compare: {path.name} not drawn: {figure}", file=sys.stderr)
    return figures


# -- the plant family ------------------------------------------------------------------------

FAMILY_SUMMARY = "family_summary.json"
FAMILY_FIGURE = "family_ratios.png"


def compare_family(args: argparse.Namespace) -> int:
    """``--plant-family``: sampled plants x vehicles x tracks x speeds x controllers."""
    path = config_file(FAMILY_FILE) if args.plant_family == "default" else Path(args.plant_family)
    try:
        family = load_family(path)
    except FamilyError as error:
        raise CommandError(str(error)) from None
    if args.plants is not None:
        raise CommandError("--plants: the family file names the plant models (models:)")
    if args.noise or args.delay:
        raise CommandError("--noise and --delay: the family samples them (plant_gps_noise_std, "
                           "plant_actuation_delay)")
    size = family.size if args.family_size is None else args.family_size
    if size < 1:
        raise CommandError(f"--family-size must be at least 1, got {size}")
    indices = family_sample_indices(args.samples, size)
    figure_sample = indices[0] if args.figure_sample is None else args.figure_sample
    if figure_sample not in indices:
        raise CommandError(f"--figure-sample {figure_sample} is not one of the samples run")
    args = argparse.Namespace(**{**vars(args), "figure_sample": figure_sample})
    vehicles = family_vehicles(args.vehicles, family)
    tracks = family_tracks(args.tracks, args.speeds, family)
    controllers = parse_controllers(args.controllers, family=True)
    if args.duration is not None and not args.duration > 0.0:
        raise CommandError(f"--duration must be positive, got {args.duration}")
    try:
        given = load_overrides(args.params)
        base = resolve({**family.params, **given})
        shipped = {vehicle: vehicle_values(base, str(vehicle), given) for vehicle in vehicles}
        tuned = load_tuned(args.baselines or config_file("baselines.yaml"))
    except (ValueError, ParameterError) as error:
        raise CommandError(str(error)) from None
    if args.identify and args.controller_params_per_sample is not None:
        raise CommandError("--identify writes the per-sample files itself (OUT/"
                           f"{IDENTIFIED_DIRECTORY}): drop --controller-params-per-sample")
    if args.identify and "mpc" not in controllers:
        raise CommandError("--identify adds identified MPC runs: --controllers needs mpc")
    samples = sample_family(family, vehicles, size, args.seed, indices)
    identifying = (identification_cells(samples, shipped, _track_digest(IDENTIFICATION_TRACK))
                   if args.identify else [])
    # Checked before any cluster starts (with --identify: all but the identified runs).
    family_cells(samples, shipped, tracks, controllers, tuned, args.duration,
                 identified_parameters(args.controller_params_per_sample, samples))
    out = output_directory(args.out)
    try:
        with dask_client(args.scheduler, args.workers) as client:
            entries = (identify_samples(client, identifying, out, sys.stderr)
                       if identifying else None)
            directory = out / IDENTIFIED_DIRECTORY if args.identify \
                else args.controller_params_per_sample
            cells = family_cells(samples, shipped, tracks, controllers, tuned, args.duration,
                                 identified_parameters(directory, samples))
            results, figures = run_cells(
                cells, out, args.scheduler, args.workers,
                drawn=lambda cell: cell.params["plant_sample"] == figure_sample, client=client)
        return write_family_outputs(out, cells, results, family, path, tracks, controllers,
                                    args, figures, entries)
    except FleetError as error:
        raise CommandError(str(error)) from None


def family_sample_indices(text: str | None, size: int) -> list[int]:
    """``--samples`` (indices and ranges ``A-B``, each below ``size``), else 0 .. size - 1."""
    if text is None:
        return list(range(size))
    indices: set[int] = set()
    for item in parse_list(text, "samples"):
        first, _, last = item.partition("-")
        try:
            low, high = int(first), int(last or first)
        except ValueError:
            raise CommandError(f"--samples: {item!r} is not an index or a range A-B") from None
        if not 0 <= low <= high < size:
            raise CommandError(f"--samples: {item} is not within the {size} samples "
                               f"0-{size - 1} (--family-size)")
        indices.update(range(low, high + 1))
    return sorted(indices)


def family_vehicles(text: str | None, family: PlantFamily) -> list[int]:
    """``--vehicles`` (CommonRoad vehicles only), else the family's."""
    if text is None:
        return list(family.vehicles)
    vehicles = []
    for name in parse_list(text, "vehicles"):
        if name not in map(str, VEHICLES):
            raise CommandError(f"unknown vehicle {name!r}: a family's plants are CommonRoad "
                               f"vehicles {', '.join(map(str, VEHICLES))}")
        vehicles.append(int(name))
    return vehicles


def family_tracks(tracks_text: str | None, speeds_text: str | None, family: PlantFamily
                  ) -> dict[str, list[float]]:
    """Tracks and their speeds: the family's, or ``--tracks`` at ``--speeds`` or the family's."""
    names = list(family.tracks) if tracks_text is None else parse_tracks(tracks_text)
    speeds = None if speeds_text is None else parse_speeds(speeds_text)
    tracks = {}
    for name in names:
        if speeds is None and name not in family.tracks:
            raise CommandError(f"--tracks {name}: the family gives it no speeds; use --speeds")
        tracks[name] = list(speeds if speeds is not None else family.tracks[name])
    return tracks


def sample_parameter_file(directory: Path, vehicle: int, index: int) -> Path:
    """Where ``--controller-params-per-sample`` looks for one sample's identified YAML."""
    return directory / f"vehicle_{vehicle}" / f"sample_{index}.yaml"


def identified_parameters(directory: Path | None, samples: list[PlantSample]
                          ) -> dict[tuple[int, int], dict[str, Any]]:
    """The controller parameters found by ``identify`` for each sample that has a file.

    Keys ``(vehicle, index)``; values the file's controller parameters (validated). A sample
    without a file has no identified column.

    Raises:
        CommandError: no such directory, or a file that is not a valid parameter file.
    """
    if directory is None:
        return {}
    if not directory.is_dir():
        raise CommandError(f"--controller-params-per-sample: {directory} is not a directory")
    found = {}
    for sample in samples:
        path = sample_parameter_file(directory, sample.vehicle, sample.index)
        if path.is_file():
            try:
                found[(sample.vehicle, sample.index)] = {
                    k: v for k, v in load_parameter_file(path, "controller").items()
                    if not k.startswith("plant_")}
            except ParameterError as error:
                raise CommandError(str(error)) from None
    return found


def family_gains(tuned: Mapping[str, Any], controller: str, vehicle: int) -> dict[str, Any]:
    """A baseline's gains for every sample of ``vehicle``: ``family_vehicle_N``, else ``vehicle_N``.

    One set per vehicle for the whole family, never per sample (config/baselines.yaml).
    """
    key = vehicle_key(str(vehicle))
    if FAMILY_GAINS_PREFIX + key in tuned.get(controller, {}):
        key = FAMILY_GAINS_PREFIX + key
    return tuned_gains(tuned, controller, key)


def family_cells(samples: list[PlantSample], shipped: Mapping[int, Mapping[str, Any]],
                 tracks: Mapping[str, list[float]], controllers: list[str],
                 tuned: Mapping[str, Any], duration: float | None,
                 identified: Mapping[tuple[int, int], Mapping[str, Any]] | None = None,
                 traces: bool = True) -> list[Cell]:
    """The family's cells: track, then vehicle, sample, speed and controller.

    Each sample's MPC runs with the vehicle's shipped values and the sample's estimates
    (``mpc``), and with its ``identified`` parameters if it has them (``mpc_identified``);
    the baselines with one set of gains per vehicle (:func:`family_gains`). The plant's noise,
    delay and noise seed are the sample's. Raises CommandError for values that cannot run.
    """
    identified = identified or {}
    digests = {name: _track_digest(name) for name in tracks}
    runs: list[tuple[PlantSample, str, dict[str, Any]]] = []
    for sample in samples:
        variants = [(name, sample.shipped_values(shipped[sample.vehicle]) if name == SHIPPED
                     else sample.values(shipped[sample.vehicle])) for name in controllers]
        extra = identified.get((sample.vehicle, sample.index))
        if extra is not None and "mpc" in controllers:
            variants.append((IDENTIFIED, sample.identified_values(shipped[sample.vehicle],
                                                                  extra)))
        for name, values in variants:
            try:
                runs.append((sample, name, resolve(values)))
            except ParameterError as error:
                raise CommandError(f"vehicle {sample.vehicle} sample {sample.index}: "
                                   f"{error}") from None
    for model in {sample.model for sample in samples}:
        for vehicle in {sample.vehicle for sample in samples}:
            _check_plant(dict(shipped[vehicle], plant_model=model),
                         [s for speeds in tracks.values() for s in speeds])
    cells = []
    for name, speeds in tracks.items():
        for sample, controller, values in runs:
            for speed in speeds:
                gains = ({} if controller in MPC_COLUMNS
                         else family_gains(tuned, controller, sample.vehicle))
                cells.append(Cell({
                    "plant": sample.model, "vehicle": str(sample.vehicle),
                    "plant_sample": sample.index, "track": name, "speed": speed,
                    "controller": controller, "values": values,
                    "noise": float(values["plant_gps_noise_std"]),
                    "delay": float(values["plant_actuation_delay"]),
                    "seed": int(sample.plant["plant_seed"]), "duration": duration,
                    "gains": gains, "track_digest": digests[name], "traces": traces,
                    "compensate_delay": False, "sample": sample.record(),
                }))
    return cells


def family_table(records: list[dict[str, Any]], controllers: list[str]) -> str:
    """Markdown, every run: vehicle, sample, model, track, speed, each controller's rms / max."""
    header = ["vehicle", "sample", "plant", "track", "speed (m/s)"]
    header += [f"{CONTROLLER_NAMES[c]} rms / max (m)" for c in controllers]
    header += ["goal reached", "constraint violations"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    keyed = {(str(r["vehicle"]), r["plant_sample"], r["track"], r["speed"], r["controller"]): r
             for r in records}
    rows = sorted({key[:4] for key in keyed},
                  key=lambda row: (_track_order(row[2]), row[2], row[3], row[0], row[1]))
    for vehicle, sample, track, speed in rows:
        runs = [keyed.get((vehicle, sample, track, speed, c)) for c in controllers]
        plant = next(r["plant"] for r in runs if r is not None)
        cells = [vehicle, str(sample), plant, track, f"{speed:g}"]
        lines.append("| " + " | ".join(cells + _run_cells(runs)) + " |")
    return "\n".join(lines) + "\n"


def error_lines(results: list[CellResult], sample: int) -> dict[str, list[ErrorLine]]:
    """Per track, the error-along-path lines of sample ``sample``'s runs (with traces)."""
    lines: dict[str, list[ErrorLine]] = {}
    ordered = sorted((r for r in results if r.cell.params["plant_sample"] == sample
                      and "states_xy" in r.arrays),
                     key=lambda r: (r.cell.params["vehicle"], r.cell.params["speed"],
                                    list(CONTROLLER_NAMES).index(r.cell.params["controller"])))
    for result in ordered:
        trace = Trace.from_cell(result.record, result.arrays)
        p = result.cell.params
        arc, error = along_path(trace.path_xy, trace.states_xy, trace.closed)
        panel = f"{p['track']}: vehicle {p['vehicle']}, sample {sample} ({p['plant']}), " \
                f"{p['speed']:g} m/s"
        label = (f"{CONTROLLER_NAMES[p['controller']]} (rms {trace.cross_track_rms_m * 100:.1f}"
                 f" cm, max {result.record['cross_track_max_m'] * 100:.1f} cm)")
        lines.setdefault(p["track"], []).append(ErrorLine(panel, label, arc, error))
    return lines


def write_family_outputs(out: Path, cells: list[Cell], results: dict[str, CellResult],
                         family: PlantFamily, path: Path, tracks: Mapping[str, list[float]],
                         controllers: list[str], args: argparse.Namespace,
                         drawn: Mapping[str, bytes | str],
                         identification: list[dict[str, Any]] | None = None) -> int:
    """compare.json, .parquet, .md, family_summary.json and the figures of a family grid.

    ``identification``: with ``--identify``, each sample's identification (summary, table).
    """
    unique = list({cell.key: cell for cell in cells}.values())
    done = [results[cell.key] for cell in unique if results[cell.key].ok]
    failed = [results[cell.key] for cell in unique if not results[cell.key].ok]
    records = [result.record for result in done]
    columns = [c for c in (*controllers, IDENTIFIED)
               if c in controllers or any(r["controller"] == c for r in records)]
    mpc_columns = [c for c in MPC_COLUMNS if c in columns]
    found = ratios(records, mpc_columns)
    order = list(tracks)
    summary = summarise(found, order)
    size = max((cell.params["plant_sample"] for cell in cells), default=-1) + 1
    samples = sorted({(int(c.params["vehicle"]), c.params["plant_sample"]) for c in cells})
    indices = sorted({index for _, index in samples})
    write_text(out / "compare.json", json.dumps(records, indent=2, sort_keys=True) + "\n")
    write_parquet(out / "compare.parquet", records)
    write_text(out / FAMILY_SUMMARY, json.dumps({
        "family": str(path), "seed": args.seed, "family_size": size,
        "vehicles": sorted({v for v, _ in samples}), "plant_samples": indices,
        "summary": summary,
        "ratios": [{**ratio.__dict__, "ratio": ratio.ratio} for ratio in found],
        **({} if identification is None else {"identification": identification}),
    }, indent=2, sort_keys=True) + "\n")
    figures = _write_track_figures(drawn, tracks, out)
    which = (f"{size} per vehicle" if len(indices) == size
             else f"samples {', '.join(map(str, indices))} of each vehicle")
    title = f"{len(samples)} sampled plants ({which}), {path.name}, seed {args.seed}"
    if found:
        figures.append(write_bytes(out / FAMILY_FIGURE, render_ratio_figure(
            found, CONTROLLER_NAMES, title, order)))
    for name, lines in error_lines(done, args.figure_sample).items():
        figures.append(write_bytes(
            out / f"error_along_path_{_file_name(name)}.png",
            render_error_along_path(lines, f"cross-track error of the true antenna point, "
                                    f"sample {args.figure_sample}")))
    table = summary_table(summary, CONTROLLER_NAMES)
    identified_text = ""
    if identification is not None:
        count = sum(entry["status"] == "identified" for entry in identification)
        identified_text = (
            f"\nIdentification (--identify): {count} of {len(identification)} samples "
            "identified from one drive each by the MPC with the shipped YAML "
            f"({IDENTIFICATION_TRACK} from rest); the others have no MPC (identified) run.\n\n"
            + identification_table(identification))
    missing = "".join(f"- FAILED {r.cell.describe(CELL_NAMES)}: {r.error}\n" for r in failed)
    write_text(out / "compare.md",
               f"Plant family {path.name}: {title}. Each ratio is one sampled plant's MPC "
               "cross-track RMS (true antenna point) over the lowest baseline RMS on the same "
               "plant; median, p90 and worst over the samples (vehicle 'all': every vehicle's "
               "samples together).\n\n" + table + identified_text
               + "\nEvery run:\n\n" + family_table(records, columns)
               + (f"\n{len(failed)} of {len(unique)} runs failed:\n{missing}" if failed else ""))
    print(table + identified_text, end="")
    print(f"wrote {out / 'compare.json'}, {out / 'compare.md'}, {out / FAMILY_SUMMARY} and "
          f"{len(figures)} figures")
    for result in failed:
        print(f"mpc-tracker compare: cell {result.cell.describe(CELL_NAMES)} failed: "
              f"{result.error}", file=sys.stderr)
    return 1 if failed else 0
