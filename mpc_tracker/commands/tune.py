# SPDX-License-Identifier: Apache-2.0
"""``mpc-tracker tune``: search the MPC's weights, horizon and filter time for one vehicle.

Optuna (TPE, seeded) proposes parameters from the space in ``config/tune_space.yaml``; each
trial's grid (tracks x speeds on the vehicle's plant) runs on Dask like ``compare``. The
objective is the worst row's cross-track RMS of the MPC over the best tuned baseline's, plus
penalties for constraint violations, solver failures and a missed goal: below 1 the MPC beats
both baselines on every row. The first trial is the parameters as given. The study lives in
``DIR/study.db`` (SQLite), so a rerun into the same directory resumes it. Writes
``DIR/tuned_params.yaml`` (a ROS 2 parameter file for the controller), ``DIR/report.md``
(tuned against default per row, search and held-out rows), ``DIR/history.png`` and
``DIR/trials.parquet``, ``DIR/rows.parquet``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from mpc_tracker.analysis.fleet import (
    Cell,
    FleetError,
    ProgressLine,
    add_cluster_arguments,
    code_fingerprint,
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
from mpc_tracker.commands.compare import (
    CELLS_DIRECTORY,
    DEFAULT_VEHICLE,
    cell_label,
    compare_cell,
    compare_cells,
    config_file,
    parse_list,
    parse_speeds,
    vehicle_values,
)
from mpc_tracker.params import SCHEMA_BY_NAME, ParameterError, load_parameter_file, resolve
from mpc_tracker.sim.baselines import load_tuned
from mpc_tracker.sim.plants import PLANT_MODELS, VEHICLES
from mpc_tracker.sim.scenarios import TRACKS, is_track

BASELINES = ("pure_pursuit", "stanley")
VIOLATION_PENALTY = 0.5  # added to a row whose MPC run violated a constraint
SOLVER_FAILURE_PENALTY = 0.5  # added to a row with a step not solved by the QP
MISSED_GOAL_PENALTY = 1.0  # added to a row whose run did not reach the goal (full runs only)
FAILED_ROW_SCORE = 10.0  # a row whose run raised
STUDY_NAME = "mpc_tracker-tune"

Row = tuple[str, float]  # track, speed


@dataclass(frozen=True)
class Dimension:
    """One searched parameter: an Optuna name and the controller parameter (elements) it sets."""

    name: str
    parameter: str
    low: float
    high: float
    log: bool = False
    integer: bool = False
    elements: tuple[int, ...] = ()

    def distribution(self) -> Any:
        """Optuna's distribution of the dimension."""
        import optuna

        if self.integer:
            return optuna.distributions.IntDistribution(int(self.low), int(self.high),
                                                        log=self.log)
        return optuna.distributions.FloatDistribution(self.low, self.high, log=self.log)

    def value_in(self, values: Mapping[str, Any]) -> float:
        """The dimension's value in a parameter set (its first element for lists)."""
        value = values[self.parameter]
        return value[self.elements[0]] if self.elements else value

    def apply(self, values: dict[str, Any], value: float) -> None:
        """Set the parameter (or its elements) to ``value``."""
        if self.elements:
            items = list(values[self.parameter])
            for index in self.elements:
                items[index] = float(value)
            values[self.parameter] = items
        else:
            values[self.parameter] = int(value) if self.integer else float(value)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``tune`` subcommand."""
    parser = subparsers.add_parser(
        "tune", help="search the MPC's weights, horizon and filter time (Optuna on Dask)")
    parser.add_argument("--vehicle", default="2",
                        help="params or CommonRoad vehicle " + ", ".join(map(str, VEHICLES)))
    parser.add_argument("--plant", default="st", help=f"plant model ({', '.join(PLANT_MODELS)})")
    parser.add_argument("--tracks", default="lane_change,s_curve",
                        help="comma-separated tracks of the search")
    parser.add_argument("--speeds", default="4,8", help="comma-separated speeds of the search")
    parser.add_argument("--holdout-tracks", default="",
                        help="tracks not searched, only reported (with every speed)")
    parser.add_argument("--holdout-speeds", default="",
                        help="speeds not searched, only reported (with every track)")
    parser.add_argument("--trials", type=int, default=12, help="trials of the study in all")
    parser.add_argument("--batch", type=int, default=4,
                        help="trials proposed and run together (keeps the workers busy)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the sampler and GPS noise")
    parser.add_argument("--space", type=Path, help="search space YAML "
                        "(default: config/tune_space.yaml)")
    parser.add_argument("--noise", type=float, default=0.02, help="GPS noise std (m)")
    parser.add_argument("--delay", type=float, default=0.1, help="actuation delay (s)")
    parser.add_argument("--duration", type=float, help="seconds per run (default: to the goal)")
    parser.add_argument("--baselines", type=Path,
                        help="YAML of tuned baseline gains (default: config/baselines.yaml)")
    add_params_argument(parser)
    add_cluster_arguments(parser)
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.set_defaults(func=tune)


def load_space(path: Path) -> list[Dimension]:
    """The search space of a YAML file (see config/tune_space.yaml), checked."""
    try:
        document = yaml.safe_load(path.read_text())
    except OSError as error:
        raise CommandError(f"cannot read {path}: {error.strerror}") from None
    except yaml.YAMLError as error:
        raise CommandError(f"{path} is not valid YAML: {str(error).splitlines()[0]}") from None
    entries = document.get("search") if isinstance(document, dict) else None
    if not isinstance(entries, list) or not entries:
        raise CommandError(f"{path}: expected a non-empty 'search:' list")
    dimensions = []
    for entry in entries:
        try:
            dimension = Dimension(
                name=str(entry["name"]), parameter=str(entry["parameter"]),
                low=float(entry["low"]), high=float(entry["high"]), log=bool(entry.get("log")),
                integer=entry.get("type", "float") == "int",
                elements=tuple(int(i) for i in entry.get("elements", ())))
        except (KeyError, TypeError, ValueError) as error:
            raise CommandError(f"{path}: bad entry {entry!r} ({error})") from None
        spec = SCHEMA_BY_NAME.get(dimension.parameter)
        if spec is None or "controller" not in spec.nodes:
            raise CommandError(f"{path}: {dimension.parameter!r} is not a controller parameter")
        if bool(dimension.elements) != (spec.length is not None) or any(
                not 0 <= i < (spec.length or 0) for i in dimension.elements):
            raise CommandError(f"{path}: {dimension.name}: elements {list(dimension.elements)} "
                               f"do not fit {dimension.parameter}")
        if not dimension.low < dimension.high or (dimension.log and dimension.low <= 0.0):
            raise CommandError(f"{path}: {dimension.name}: bad range "
                               f"[{dimension.low:g}, {dimension.high:g}]")
        _check_in_schema(path, dimension, spec)
        dimensions.append(dimension)
    return dimensions


def _check_in_schema(path: Path, dimension: Dimension, spec: Any) -> None:
    """A searched parameter must be a number whose schema accepts the whole range."""
    if spec.kind not in (int, float, list):
        raise CommandError(f"{path}: {dimension.name}: {dimension.parameter} is a "
                           f"{spec.kind.__name__} parameter"
                           + (f" ({', '.join(spec.choices)})" if spec.choices else "")
                           + ": tune searches numbers only")
    if spec.kind is int and not dimension.integer:
        raise CommandError(f"{path}: {dimension.name}: {dimension.parameter} is an integer: "
                           "give the entry type: int")
    for end in (dimension.low, dimension.high):
        values = resolve()
        dimension.apply(values, end)
        try:
            spec.validate(values[dimension.parameter])
        except ParameterError as error:
            raise CommandError(f"{path}: {dimension.name}: the range [{dimension.low:g}, "
                               f"{dimension.high:g}] is outside what the schema accepts: "
                               f"{error}") from None


def tuned_values(values: Mapping[str, Any], dimensions: Sequence[Dimension],
                 params: Mapping[str, float]) -> dict[str, Any]:
    """``values`` with a trial's parameters applied (validated by the schema)."""
    merged = dict(values)
    for dimension in dimensions:
        if dimension.name in params:
            dimension.apply(merged, params[dimension.name])
    return resolve(merged)


def row_score(mpc: Mapping[str, Any] | None, best_baseline_rms: float, full_runs: bool
              ) -> float:
    """MPC rms over the best baseline's, plus the penalties of the row."""
    if mpc is None:
        return FAILED_ROW_SCORE
    score = mpc["cross_track_rms_m"] / max(best_baseline_rms, 1e-9)
    score += VIOLATION_PENALTY * (mpc["constraint_violations"] > 0)
    score += SOLVER_FAILURE_PENALTY * (mpc["solver_failures"] > 0)
    if full_runs and not mpc["goal_reached"]:
        score += MISSED_GOAL_PENALTY
    return float(score) if math.isfinite(score) else FAILED_ROW_SCORE


@dataclass
class Setup:
    """What every grid of the study shares."""

    vehicle: str
    plant: str
    values: dict[str, Any]
    tuned: Any
    noise: float
    delay: float
    seed: int
    duration: float | None

    def cells(self, values: Mapping[str, Any], rows: Sequence[Row],
              controllers: Sequence[str]) -> list[Cell]:
        """Cells of ``rows`` for the controllers with these parameters."""
        cells = []
        for track, speed in rows:
            cells += compare_cells({self.vehicle: dict(values)}, [track], [self.plant],
                                   [self.vehicle], [speed], list(controllers), self.tuned,
                                   self.noise, self.delay, self.seed, self.duration,
                                   traces=False)
        return cells


def _row(cell: Cell) -> Row:
    return (cell.params["track"], float(cell.params["speed"]))


def tune(args: argparse.Namespace) -> int:
    """Run (or resume) the study, then write the best parameters and the report."""
    setup, rows, holdout, dimensions = _parse(args)
    out = output_directory(args.out)
    try:
        return _tune(args, setup, rows, holdout, dimensions, out)
    except FleetError as error:
        raise CommandError(str(error)) from None


def _parse(args: argparse.Namespace) -> tuple[Setup, list[Row], list[Row], list[Dimension]]:
    tracks = parse_list(args.tracks, "tracks")
    speeds = parse_speeds(args.speeds)
    holdout_tracks = [t.strip() for t in args.holdout_tracks.split(",") if t.strip()]
    holdout_speeds = parse_speeds(args.holdout_speeds) if args.holdout_speeds.strip() else []
    for name in tracks + holdout_tracks:
        if not is_track(name):
            raise CommandError(f"unknown track {name!r}: expected {', '.join(TRACKS)} "
                               "or file:PATH.csv")
    if args.plant not in PLANT_MODELS:
        raise CommandError(f"unknown plant {args.plant!r}: expected {', '.join(PLANT_MODELS)}")
    if args.vehicle != DEFAULT_VEHICLE and args.vehicle not in map(str, VEHICLES):
        raise CommandError(f"unknown vehicle {args.vehicle!r}: expected {DEFAULT_VEHICLE} or "
                           f"{', '.join(map(str, VEHICLES))}")
    if args.trials < 1 or args.batch < 1:
        raise CommandError("--trials and --batch must be at least 1")
    if args.duration is not None and not args.duration > 0.0:
        raise CommandError(f"--duration must be positive, got {args.duration}")
    if args.noise < 0.0 or args.delay < 0.0:
        raise CommandError("--noise and --delay must be zero or positive")
    dimensions = load_space(args.space or config_file("tune_space.yaml"))
    try:
        tuned = load_tuned(args.baselines or config_file("baselines.yaml"))
        values = vehicle_values(load_values(args.params), args.vehicle,
                                load_overrides(args.params))
    except (ValueError, ParameterError) as error:
        raise CommandError(str(error)) from None
    setup = Setup(args.vehicle, args.plant, values, tuned, args.noise, args.delay, args.seed,
                  args.duration)
    rows = [(t, s) for t in tracks for s in speeds]
    every = [(t, s) for t in tracks + holdout_tracks for s in speeds + holdout_speeds]
    holdout = [row for row in dict.fromkeys(every) if row not in rows]
    for dimension in dimensions:  # the first trial is the parameters as given
        default = dimension.value_in(values)
        if not dimension.low <= default <= dimension.high:
            raise CommandError(f"{dimension.name}: the value as given, {default:g}, is outside "
                               f"[{dimension.low:g}, {dimension.high:g}]: widen the range")
    setup.cells(values, rows + holdout, ["mpc"])  # one-line errors before any cluster starts
    return setup, rows, holdout, dimensions


def _tune(args: argparse.Namespace, setup: Setup, rows: list[Row], holdout: list[Row],
          dimensions: list[Dimension], out: Path) -> int:
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = _open_study(out, args, setup, rows, dimensions)
    distributions = {d.name: d.distribution() for d in dimensions}
    cells_dir = out / CELLS_DIRECTORY
    progress = ProgressLine(sys.stderr)
    with dask_client(args.scheduler, args.workers) as client:
        progress.show(0, 1, "baselines")
        baseline = _records(run_grid(client, compare_cell,
                                     setup.cells(setup.values, rows + holdout, BASELINES),
                                     cells_dir))
        best_baseline = {row: min((r["cross_track_rms_m"] for r in recs), default=math.nan)
                         for row, recs in _by_row(baseline).items()}
        full_runs = setup.duration is None
        while (done := _finished(study)) < args.trials:
            trials = [study.ask(distributions) for _ in range(min(args.batch,
                                                                    args.trials - done))]
            grids = {t.number: setup.cells(tuned_values(setup.values, dimensions, t.params),
                                           rows, ["mpc"]) for t in trials}
            results = run_grid(client, compare_cell, [c for g in grids.values() for c in g],
                               cells_dir)
            for trial in trials:
                scores = {_row(c): row_score(results[c.key].record, best_baseline[_row(c)],
                                             full_runs) for c in grids[trial.number]}
                failures = [f"{cell_label(c)}: {results[c.key].error}"
                            for c in grids[trial.number] if not results[c.key].ok]
                trial.set_user_attr("rows", [[t, s, v] for (t, s), v in scores.items()])
                if failures:
                    trial.set_user_attr("failures", failures)
                study.tell(trial, max(scores.values()))
            progress.show(_finished(study), args.trials,
                          f"trials, best {study.best_value:.3f}")
        progress.close()
        best = study.best_trial
        default_values = setup.values
        best_values = tuned_values(setup.values, dimensions, best.params)
        final = run_grid(client, compare_cell,
                         setup.cells(default_values, rows + holdout, ["mpc"])
                         + setup.cells(best_values, rows + holdout, ["mpc"]), cells_dir)
    default_mpc = {_row(c): final[c.key].record
                   for c in setup.cells(default_values, rows + holdout, ["mpc"])}
    tuned_mpc = {_row(c): final[c.key].record
                 for c in setup.cells(best_values, rows + holdout, ["mpc"])}
    table = []
    for row in rows + holdout:
        table.append({
            "set": "search" if row in rows else "held-out", "track": row[0], "speed": row[1],
            "best_baseline_rms_m": best_baseline[row],
            "default_mpc_rms_m": _rms(default_mpc[row]), "tuned_mpc_rms_m": _rms(tuned_mpc[row]),
            "default_score": row_score(default_mpc[row], best_baseline[row], full_runs),
            "tuned_score": row_score(tuned_mpc[row], best_baseline[row], full_runs),
        })
    return _write_report(out, args, setup, study, dimensions, best_values, table)


def _rms(record: Mapping[str, Any] | None) -> float:
    return math.nan if record is None else float(record["cross_track_rms_m"])


def _records(results: Mapping[str, Any]) -> list[dict[str, Any]]:
    return [r.record for r in results.values() if r.ok]


def _by_row(records: Sequence[Mapping[str, Any]]) -> dict[Row, list[Mapping[str, Any]]]:
    rows: dict[Row, list[Mapping[str, Any]]] = {}
    for record in records:
        rows.setdefault((record["track"], float(record["speed"])), []).append(record)
    return rows


def _finished(study: Any) -> int:
    import optuna

    return len(study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)))


def _open_study(out: Path, args: argparse.Namespace, setup: Setup, rows: list[Row],
                dimensions: list[Dimension]) -> Any:
    """The study of ``out/study.db``: created with the defaults as first trial, or resumed."""
    import optuna
    from optuna.trial import TrialState

    signature = json.dumps({"vehicle": setup.vehicle, "plant": setup.plant, "rows": rows,
                            "noise": setup.noise, "delay": setup.delay, "seed": setup.seed,
                            "duration": setup.duration, "code": code_fingerprint(),
                            "space": [d.__dict__ for d in dimensions]}, sort_keys=True)
    sampler = optuna.samplers.TPESampler(seed=args.seed, n_startup_trials=max(2, args.trials // 3))
    try:
        study = optuna.create_study(storage=f"sqlite:///{out / 'study.db'}",
                                    study_name=STUDY_NAME, direction="minimize",
                                    sampler=sampler, load_if_exists=True)
    except Exception as error:  # noqa: BLE001 - a broken database is the user's file
        raise CommandError(f"cannot open {out / 'study.db'}: {error}") from None
    stored = study.user_attrs.get("setup")
    if stored is None:
        study.set_user_attr("setup", signature)
        study.enqueue_trial({d.name: d.value_in(setup.values) for d in dimensions})
    elif stored != signature:
        raise CommandError(f"{out / 'study.db'} is a study of another setup (vehicle, plant, "
                           "rows, disturbances, space or this package's code): use another "
                           "--out")
    for trial in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        study.tell(trial.number, state=TrialState.FAIL)  # left running by an interrupted run
    return study


def _write_report(out: Path, args: argparse.Namespace, setup: Setup, study: Any,
                  dimensions: list[Dimension], best_values: Mapping[str, Any],
                  table: list[dict[str, Any]]) -> int:
    """tuned_params.yaml, report.md, history.png, trials.parquet and rows.parquet."""
    parameters = {d.parameter: best_values[d.parameter] for d in dimensions}
    summary = {which: {kind: max((r[f"{kind}_score"] for r in table if r["set"] == which),
                                 default=math.nan) for kind in ("default", "tuned")}
               for which in ("search", "held-out")}
    header = (f"# Tuned by `mpc-tracker tune`: vehicle {setup.vehicle} on the {setup.plant} "
              f"plant, GPS noise {setup.noise:g} m, delay {setup.delay:g} s, seed {setup.seed}, "
              f"{len(study.trials)} trials.\n"
              f"# Objective (worst row, MPC rms / best tuned baseline rms, with penalties): "
              f"search default {summary['search']['default']:.3f}, tuned "
              f"{summary['search']['tuned']:.3f}")
    if any(r["set"] == "held-out" for r in table):
        header += (f"; held-out default {summary['held-out']['default']:.3f}, tuned "
                   f"{summary['held-out']['tuned']:.3f}")
    header += ".\n"
    if setup.vehicle != DEFAULT_VEHICLE:
        header += f"# Use after config/vehicle_{setup.vehicle}.yaml (its geometry and limits).\n"
    params_path = out / "tuned_params.yaml"
    body = yaml.safe_dump({"/**": {"ros__parameters": parameters}}, sort_keys=False)
    write_text(params_path, header + body)
    try:
        load_parameter_file(params_path, "controller")
    except ParameterError as error:  # pragma: no cover - the values came through resolve
        raise CommandError(f"{params_path}: {error}") from None
    trials = [{"number": t.number, "state": t.state.name, "value": t.value,
               **{d.name: t.params.get(d.name) for d in dimensions}} for t in study.trials]
    write_parquet(out / "trials.parquet", trials)
    write_parquet(out / "rows.parquet", table)
    _plot_history(out / "history.png", trials)
    lines = [header.replace("# ", "").replace("\n", "\n\n"), "",
             "| set | track | speed (m/s) | best baseline rms (m) | default MPC rms (m) | "
             "tuned MPC rms (m) | default score | tuned score |", "|" + "---|" * 8]
    for r in table:
        lines.append(f"| {r['set']} | {r['track']} | {r['speed']:g} | "
                     f"{r['best_baseline_rms_m']:.4f} | {r['default_mpc_rms_m']:.4f} | "
                     f"{r['tuned_mpc_rms_m']:.4f} | {r['default_score']:.3f} | "
                     f"{r['tuned_score']:.3f} |")
    lines += ["", "| parameter | default | tuned |", "|---|---|---|"]
    lines += [f"| {name} | {setup.values[name]} | {value} |" for name, value in parameters.items()]
    lines += ["", "Trials (history.png): " + ", ".join(
        f"{t['number']}: {'failed' if t['value'] is None else format(t['value'], '.3f')}"
        for t in trials), ""]
    write_text(out / "report.md", "\n".join(lines))
    print("\n".join(lines[2:3 + len(table) + 1]))
    print(f"objective search: default {summary['search']['default']:.3f}, tuned "
          f"{summary['search']['tuned']:.3f}" + (
              f"; held-out: default {summary['held-out']['default']:.3f}, tuned "
              f"{summary['held-out']['tuned']:.3f}"
              if any(r["set"] == "held-out" for r in table) else ""))
    print(f"wrote {params_path}, {out / 'report.md'} and {out / 'history.png'}")
    return 0


def _plot_history(path: Path, trials: list[dict[str, Any]]) -> None:
    """Each trial's objective and the best so far."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(7, 4), constrained_layout=True)
    done = [t for t in trials if t["value"] is not None]
    numbers = [t["number"] for t in done]
    values = [t["value"] for t in done]
    best = [min(values[: i + 1]) for i in range(len(values))]
    axis.plot(numbers, values, "o", label="trial")
    axis.step(numbers, best, where="post", label="best so far")
    axis.axhline(1.0, color="0.5", linestyle=":", label="best baseline")
    axis.set_xlabel("trial")
    axis.set_ylabel("worst row: MPC rms / best baseline rms")
    axis.grid(True, alpha=0.3)
    axis.legend()
    write_atomically(path, lambda stream: figure.savefig(stream, format="png", dpi=100))
    plt.close(figure)
