# SPDX-License-Identifier: Apache-2.0
"""``mpc-tracker simulate``: one offline closed-loop run, with metrics and a figure."""

from __future__ import annotations

import argparse
from pathlib import Path

from mpc_tracker.commands.common import (
    CommandError,
    add_params_argument,
    load_values,
    output_directory,
    write_json,
)
from mpc_tracker.experiment import run_study
from mpc_tracker.plotting import plot_run
from mpc_tracker.scenarios import STUDY_RUNS


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``simulate`` subcommand."""
    parser = subparsers.add_parser("simulate", help="run one scenario offline")
    parser.add_argument("--scenario", required=True, choices=sorted(STUDY_RUNS))
    parser.add_argument("--model", choices=("exact", "study"), help="override the model")
    add_params_argument(parser)
    parser.add_argument("--duration", type=float, help="seconds to simulate")
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.set_defaults(func=simulate)


def simulate(args: argparse.Namespace) -> int:
    """Run, write metrics.json and figure.png, print a summary."""
    values = load_values(args.params)
    if args.model:
        values["model"] = args.model
    if args.duration is not None and not args.duration > 0.0:
        raise CommandError(f"--duration must be positive, got {args.duration}")
    out = output_directory(args.out)
    run = run_study(args.scenario, values, args.duration)
    write_json(out / "metrics.json", run.metrics)
    log = run.log
    plot_run(
        out / "figure.png",
        log.array("times"),
        log.array("states"),
        run.reference_states,
        log.array("commands"),
        title=f"{args.scenario}, model {values['model']}",
    )
    metrics = run.metrics
    settling = metrics["settling_time_s"]
    print(
        f"{args.scenario} ({values['model']} model): "
        f"position error rms {metrics['position_error_rms_m']:.4f} m, "
        f"final {metrics['position_error_final_m']:.2e} m, "
        f"settled {'never' if settling is None else f'at {settling:.1f} s'}, "
        f"{metrics['constraint_violations']} constraint violations, "
        f"{metrics['solver_failures']} solver failures, "
        f"step {metrics['solve_time_ms']['median']:.3f} ms median"
    )
    print(f"wrote {out / 'metrics.json'} and {out / 'figure.png'}")
    return 0
