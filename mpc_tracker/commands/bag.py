# SPDX-License-Identifier: Apache-2.0
"""Offline tools on recorded runs: ``evaluate``, ``plot``, ``replay-check`` and ``bag``.

Each takes a bag directory (rosbag2 MCAP) written by the recorder or by ``simulate``. Bad
input — a missing, truncated, corrupt or non-bag file, a bag without a run's topics — is a
one-line error and exit code 2; ``replay-check`` exits 1 when the commands differ by more than
the tolerance. Also here: ``simulate``'s bag of its run, and the ``plot.png`` that ``simulate``
and ``run`` leave beside their bags.

``evaluate`` and ``replay-check`` also take a directory tree of bags: every bag is one Dask
task (a local cluster on 127.0.0.1, or ``--scheduler``), and one summary table has a row per
bag; a corrupt bag is a row, not the end of the run, and any bag that fails makes exit code 1.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from mpc_tracker.analysis.fleet import (
    Cell,
    FleetError,
    ProgressLine,
    add_cluster_arguments,
    dask_client,
    run_grid,
    write_parquet,
)
from mpc_tracker.bag import BagError, BagReader, repair_bag
from mpc_tracker.bag.reader import format_ns
from mpc_tracker.commands.common import (
    CommandError,
    add_params_argument,
    load_overrides,
    write_json,
    writing,
)

DEFAULT_TOLERANCE = 1e-6


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``evaluate``, ``plot``, ``replay-check`` and ``bag {info,repair}``."""
    evaluate = subparsers.add_parser("evaluate", help="metrics of a recorded run")
    evaluate.add_argument("bag", type=Path, help="bag directory, or a directory tree of bags")
    evaluate.add_argument("--json", type=Path, help="also write the metrics to this file")
    _add_run_arguments(evaluate)
    _add_tree_arguments(evaluate)
    evaluate.set_defaults(func=evaluate_command)

    plot = subparsers.add_parser("plot", help="figure of a recorded run")
    plot.add_argument("bag", type=Path, help="bag directory")
    plot.add_argument("--out", type=Path, required=True, help="PNG file to write")
    _add_run_arguments(plot)
    plot.set_defaults(func=plot_command)

    check = subparsers.add_parser(
        "replay-check",
        help="feed a bag's odometry and path through the controller; compare the commands",
    )
    check.add_argument("bag", type=Path, help="bag directory, or a directory tree of bags")
    check.add_argument("--tolerance", type=float, default=DEFAULT_TOLERANCE,
                       help=f"largest accepted difference (default {DEFAULT_TOLERANCE:g})")
    _add_run_arguments(check)
    _add_tree_arguments(check)
    check.set_defaults(func=replay_check_command)

    bag = subparsers.add_parser("bag", help="inspect or repair a bag")
    actions = bag.add_subparsers(dest="action", required=True, metavar="ACTION")
    info = actions.add_parser("info", help="topics, types, counts, duration")
    info.add_argument("bag", type=Path, help="bag directory")
    info.set_defaults(func=info_command)
    repair = actions.add_parser("repair", help="rebuild a complete bag after an interruption")
    repair.add_argument("bag", type=Path, help="bag directory")
    repair.set_defaults(func=repair_command)


def _add_run_arguments(parser: argparse.ArgumentParser) -> None:
    add_params_argument(parser)
    parser.add_argument("--namespace", default="/", help="namespace of the run's topics")


def _add_tree_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--table", type=Path,
                        help="for a directory of bags: also write the summary as Parquet")
    add_cluster_arguments(parser)


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The controller parameters of --params (none without it), for the run's namespace."""
    return load_overrides(args.params, "controller", args.namespace)


def _load(args: argparse.Namespace) -> tuple[Any, dict[str, Any]]:
    """The recorded run and its parameters (the bag's, overridden by --params)."""
    from mpc_tracker.analysis.evaluation import load_run

    run = load_run(args.bag, args.namespace)
    return run, run.parameters(_overrides(args))


def _bag_errors(function: Any) -> Any:
    """Turn a BagError into the command's one-line error."""

    def wrapped(args: argparse.Namespace) -> int:
        try:
            return function(args)
        except BagError as error:
            raise CommandError(str(error)) from None

    wrapped.__doc__ = function.__doc__
    return wrapped


def _number(value: Any, spec: str) -> str:
    """A metric as text; n/a where the run has nothing to measure (NaN, e.g. no diagnostics)."""
    if isinstance(value, float) and not math.isfinite(value):
        return "n/a"
    return format(value, spec) if isinstance(value, int | float) else str(value)


@_bag_errors
def evaluate_command(args: argparse.Namespace) -> int:
    """Print the metrics of a recorded run; optionally write them as JSON."""
    from mpc_tracker.analysis.evaluation import evaluate_run

    bags = bag_tree(args.bag)
    if bags is not None:
        return _tree_command(args, bags, evaluate_cell, EVALUATE_COLUMNS,
                             failing=("corrupt", "error"))
    run, values = _load(args)
    metrics = evaluate_run(run, values)
    for key in sorted(metrics):
        value = metrics[key]
        if isinstance(value, dict):
            value = ", ".join(f"{k} {_number(v, '.4g')}" for k, v in value.items())
        elif isinstance(value, float):
            value = _number(value, ".6g")
        print(f"{key}: {value}")
    if not run.has_stored_parameters() and args.params is None:
        print("(the bag stores no parameters: limits from the defaults; use --params)")
    if args.json is not None:
        write_json(args.json, metrics)
    return 0


@_bag_errors
def plot_command(args: argparse.Namespace) -> int:
    """Write the figure of a recorded run."""
    from mpc_tracker.analysis.plotting import plot_bag

    with writing(args.out):
        plot_bag(args.bag, args.out, _overrides(args), args.namespace)
    print(f"wrote {args.out}")
    return 0


@_bag_errors
def replay_check_command(args: argparse.Namespace) -> int:
    """Replay the bag through the controller core; exit 1 beyond the tolerance."""
    from mpc_tracker.analysis.replay_check import replay_check

    if not (math.isfinite(args.tolerance) and args.tolerance >= 0.0):
        raise CommandError(f"--tolerance must be a non-negative number, got {args.tolerance}")
    bags = bag_tree(args.bag)
    if bags is not None:
        return _tree_command(args, bags, replay_check_cell, REPLAY_COLUMNS,
                             failing=("FAILED", "not replayable", "corrupt", "error"))
    run, values = _load(args)
    result = replay_check(run, values, args.tolerance)
    print(f"replayed {result.steps} steps, compared {result.compared} commands"
          + (f" ({result.unanswered} steps had no recorded command)" if result.unanswered
             else ""))
    print(f"largest difference: speed {result.speed.describe('m/s')}, "
          f"yaw rate {result.yaw_rate.describe('rad/s')}, "
          f"steering {result.steering.describe('rad')}")
    for line in result.records_differ:
        print(f"parameter change replayed otherwise: {line}")
    if result.compared == 0:
        print("FAILED: no recorded command to compare with")
        return 1
    if result.inexact and not result.passed:
        raise CommandError(result.inexact)
    verdict = "ok" if result.passed else "FAILED"
    print(f"{verdict}: largest {result.largest:.3g} against tolerance {result.tolerance:g}")
    return 0 if result.passed else 1


METADATA_FILE = "metadata.yaml"
REPLAY_COLUMNS = ("bag", "status", "steps", "compared", "largest", "detail")
EVALUATE_COLUMNS = ("bag", "status", "position_error_rms_m", "cross_track_rms_m",
                    "cross_track_max_m", "constraint_violations", "solver_failures", "detail")


def find_bags(root: Path) -> list[Path]:
    """Bag directories (metadata.yaml or an .mcap file in them) under ``root``, sorted."""
    found = []
    for directory, subdirectories, files in os.walk(root):
        if METADATA_FILE in files or any(name.endswith(".mcap") for name in files):
            found.append(Path(directory))
            subdirectories.clear()  # a bag's own folders are not more bags
        else:
            subdirectories.sort()
    return sorted(found)


def bag_tree(path: Path) -> list[Path] | None:
    """The bags under a directory that is not itself a bag; None for one bag (or no bags)."""
    if not path.is_dir() or (path / METADATA_FILE).exists() or any(path.glob("*.mcap")):
        return None
    return find_bags(path) or None


def _bag_params(args: argparse.Namespace, bags: Sequence[Path]) -> list[Cell]:
    overrides = _overrides(args)
    tolerance = getattr(args, "tolerance", None)
    return [Cell({"bag": str(bag.resolve()), "name": str(bag.relative_to(args.bag)) or ".",
                  "namespace": args.namespace, "overrides": overrides, "tolerance": tolerance})
            for bag in bags]


def replay_check_cell(params: Mapping[str, Any]) -> dict[str, Any]:
    """One bag's replay-check (on a worker): ok, FAILED or corrupt, and the differences."""
    from mpc_tracker.analysis.evaluation import load_run
    from mpc_tracker.analysis.replay_check import replay_check

    record: dict[str, Any] = {"bag": params["name"], "steps": None, "compared": None,
                              "largest": None, "speed": None, "yaw_rate": None,
                              "steering": None, "detail": ""}
    try:
        run = load_run(Path(params["bag"]), params["namespace"])
        result = replay_check(run, run.parameters(params["overrides"]), params["tolerance"])
    except BagError as error:
        return {"record": dict(record, status="corrupt", detail=str(error))}
    passed = result.passed and result.compared > 0
    status = "ok" if passed else ("not replayable" if result.inexact else "FAILED")
    record.update(status=status, steps=result.steps,
                  compared=result.compared, largest=float(result.largest),
                  speed=float(result.speed.value), yaw_rate=float(result.yaw_rate.value),
                  steering=float(result.steering.value),
                  detail="" if passed else (result.inexact or (
                      "no recorded command to compare with" if result.compared == 0 else
                      "; ".join(result.records_differ)
                      or f"beyond tolerance {result.tolerance:g}")))
    return {"record": record}


def evaluate_cell(params: Mapping[str, Any]) -> dict[str, Any]:
    """One bag's metrics (on a worker), nested ones flattened (``solve_time_ms.median``)."""
    from mpc_tracker.analysis.evaluation import evaluate_run, load_run

    try:
        run = load_run(Path(params["bag"]), params["namespace"])
        metrics = evaluate_run(run, run.parameters(params["overrides"]))
    except BagError as error:
        return {"record": {"bag": params["name"], "status": "corrupt", "detail": str(error)}}
    record: dict[str, Any] = {"bag": params["name"], "status": "ok", "detail": ""}
    for key, value in sorted(metrics.items()):
        if isinstance(value, dict):
            record.update({f"{key}.{k}": v for k, v in value.items()})
        else:
            record[key] = value
    return {"record": record}


def _tree_command(args: argparse.Namespace, bags: list[Path], function: Any,
                  columns: Sequence[str], failing: Sequence[str]) -> int:
    """Every bag of the tree on Dask; one table; exit 1 if any bag's status is failing."""
    cells = _bag_params(args, bags)
    progress = ProgressLine(sys.stderr)
    started = time.perf_counter()

    def show(result: Any, done: int, total: int) -> None:
        progress.show(done, total, result.cell.params["name"][-36:])

    try:
        with dask_client(args.scheduler, args.workers) as client:
            progress.show(0, len(cells), "starting the cluster")
            results = run_grid(client, function, cells, on_result=show)
    except FleetError as error:
        progress.close()
        raise CommandError(str(error)) from None
    progress.close()
    elapsed = time.perf_counter() - started
    records = []
    for cell in cells:
        result = results[cell.key]
        records.append(result.record if result.ok else
                       {"bag": cell.params["name"], "status": "error", "detail": result.error})
    shown = [c for c in columns if any(r.get(c) is not None for r in records)]
    print("| " + " | ".join(shown) + " |")
    print("|" + "---|" * len(shown))
    for r in records:
        print("| " + " | ".join(_cell_text(r.get(c)) for c in shown) + " |")
    counts = {status: sum(r["status"] == status for r in records)
              for status in dict.fromkeys(r["status"] for r in records)}
    print(f"{len(records)} bags: " + ", ".join(f"{n} {s}" for s, n in counts.items())
          + f" ({elapsed:.1f} s, {len(records) / elapsed:.1f} bags/s)")
    try:
        if args.table is not None:
            write_parquet(args.table, records)
            print(f"wrote {args.table}")
        if getattr(args, "json", None) is not None:
            write_json(args.json, records)
    except FleetError as error:
        raise CommandError(str(error)) from None
    return 1 if any(r["status"] in failing for r in records) else 0


def _cell_text(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return _number(value, ".3g")
    return str(value).replace("|", "/").replace("\n", " ")


def write_simulate_bag(out: Path, run: Any, values: dict[str, Any],
                       plant_options: Any = None) -> Path:
    """``simulate``'s bag of its run in ``out/bag``, and its figure ``out/plot.png``."""
    from mpc_tracker.sim.offline_bag import write_offline_bag

    try:
        write_offline_bag(out / "bag", run, values, plant_options)
    except BagError as error:
        raise CommandError(str(error)) from None
    plot_run_bag(out)
    return out / "bag"


def plot_run_bag(out: Path) -> Path:
    """``out/plot.png`` from ``out/bag`` (a one-line error if the bag is not usable)."""
    from mpc_tracker.analysis.plotting import plot_bag

    try:
        with writing(out / "plot.png"):
            return plot_bag(out / "bag", out / "plot.png")
    except BagError as error:
        raise CommandError(f"the run's bag: {error}") from None


def _size(path: Path) -> str:
    size = float(path.stat().st_size)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if size < 1024.0 or unit == "GiB":
            return f"{size:.1f} {unit}"
        size /= 1024.0
    return ""


def _qos_text(profiles: tuple) -> str:
    if not profiles:
        return "unknown"
    return "; ".join(
        f"{p['reliability']} {p['durability']} {p['history']} depth {p['depth']}" for p in profiles
    )


@_bag_errors
def info_command(args: argparse.Namespace) -> int:
    """Print a bag's files, duration, topics, types and counts; every chunk is checked."""
    with BagReader(args.bag) as reader:
        chunks = reader.verify()
        metadata = reader.metadata
        start = metadata.starting_time_ns
        end = start + metadata.duration_ns
        print(f"Bag:          {reader.directory}")
        print(f"File:         {metadata.storage_file} ({_size(reader.storage_path)}, "
              f"{chunks} chunks, CRCs verified)")
        print(f"Storage:      mcap, metadata version {metadata.version}, "
              f"ros_distro {metadata.ros_distro or '?'}")
        print(f"Duration:     {format_ns(metadata.duration_ns)} s")
        print(f"Start:        {format_ns(start)} s ({start} ns)")
        print(f"End:          {format_ns(end)} s ({end} ns)")
        print(f"Messages:     {metadata.message_count}")
        print("Topics:")
        width = max((len(t.name) for t in metadata.topics), default=0)
        type_width = max((len(t.message_type) for t in metadata.topics), default=0)
        for topic in metadata.topics:
            print(f"  {topic.name:<{width}}  {topic.message_type:<{max(36, type_width)}}  "
                  f"{topic.message_count:>7}  {topic.serialization_format}  "
                  f"QoS: {_qos_text(topic.offered_qos_profiles)}")
        commands = _commands_text(reader.directory, metadata)
        if commands:
            print(f"Commands:     {commands}")
        if metadata.custom_data:
            print("Custom data:  " + ", ".join(sorted(metadata.custom_data)))
    return 0


def _commands_text(directory: Path, metadata: Any) -> str:
    """Which topic holds the run's commands and why; "" for a bag that is not of a run."""
    from mpc_tracker import topics
    from mpc_tracker.bag.run_bag import command_source

    names = {topic.name: topic.message_type for topic in metadata.topics}
    try:
        source = command_source(metadata.custom_data or {}, names, where=f"bag {directory}")
    except BagError as error:
        return f"none: {error}" if f"/{topics.ODOMETRY.name}" in names else ""
    unstamped = "" if source.stamped else ", unstamped: matched to steps by send or receive time"
    return f"{source.name} ({source.topic.spec.message_type}: {source.reason}{unstamped})"


@_bag_errors
def repair_command(args: argparse.Namespace) -> int:
    """Rebuild a complete bag from an interrupted recording."""
    report = repair_bag(args.bag)
    if not report.repaired:
        print(f"{report.directory} is complete ({report.recovered_messages} messages): "
              "nothing to repair")
        return 0
    topics = ", ".join(f"{name} {count}" for name, count in sorted(report.topics.items()))
    print(f"repaired {report.directory}: recovered {report.recovered_messages} messages "
          f"({topics or 'none'})")
    dropped = ("an unknown number of" if report.dropped_messages is None
               else str(report.dropped_messages))
    print(f"dropped {dropped} messages and {report.dropped_bytes} bytes: {report.problem}; "
          f"original kept as {report.backup.name}")
    return 0
