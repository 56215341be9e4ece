# SPDX-License-Identifier: Apache-2.0
"""``mpc-tracker bench``: the controller's speed against OSQP alone and a cvxpy formulation."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mpc_tracker.benchmark import BenchmarkOptions, format_report, run_benchmark
from mpc_tracker.commands.common import (
    CommandError,
    add_params_argument,
    load_values,
    output_directory,
    write_json,
)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``bench`` subcommand."""
    parser = subparsers.add_parser(
        "bench",
        help="time the controller step, OSQP alone, the cvxpy formulation, the offline loop",
    )
    parser.add_argument("--json", type=Path, help="write the results to this JSON file")
    parser.add_argument("--quick", action="store_true",
                        help="fewer steps and passes (well within a minute)")
    add_params_argument(parser)
    parser.set_defaults(func=bench)


def bench(args: argparse.Namespace) -> int:
    """Measure, print the table, optionally write JSON."""
    values = load_values(args.params)
    if args.json is not None:
        if args.json.is_dir():
            raise CommandError(f"--json {args.json} is a directory; give a file name")
        output_directory(args.json.parent)
    options = BenchmarkOptions.quick() if args.quick else BenchmarkOptions()

    def progress(message: str) -> None:
        print(f"bench: {message}", file=sys.stderr, flush=True)

    results = run_benchmark(values, options, progress)
    print(format_report(results))
    if args.json is not None:
        write_json(args.json, results)
        print(f"wrote {args.json}")
    return 0
