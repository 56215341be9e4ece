# SPDX-License-Identifier: Apache-2.0
"""The offline ``mpc-tracker`` command: the same core as the nodes, without ROS.

Each subcommand lives in :mod:`mpc_tracker.commands` and registers itself here.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys

# Subcommand modules; each has ``register(subparsers)`` and sets ``func`` on its parser.
COMMAND_MODULES = ("simulate", "bag", "run", "compare", "tune", "identify")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand."""
    parser = argparse.ArgumentParser(
        prog="mpc-tracker",
        description="LTV-MPC path tracking for a car-like robot's GPS antenna, offline.",
    )
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(f"mpc_tracker.commands.{name}").register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code (errors are one line, never a traceback)."""
    from mpc_tracker.commands.common import CommandError

    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except CommandError as error:
        print(f"mpc-tracker {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # The reader of the output left (``| head``): end quietly, as a tool killed by SIGPIPE
        # does, with nothing more written to the closed pipe at exit.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + signal.SIGPIPE


if __name__ == "__main__":
    sys.exit(main())
