# SPDX-License-Identifier: Apache-2.0
"""What the subcommands share: parameter loading and clear, one-line errors."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from mpc_tracker.params import SCHEMA_BY_NAME, ParameterError, load_parameter_file, resolve


class CommandError(Exception):
    """A user-facing failure: printed as one line, exit code 2."""


def add_params_argument(parser: argparse.ArgumentParser) -> None:
    """``--params FILE``: a ROS 2 parameter YAML file (``/**: ros__parameters:``)."""
    parser.add_argument("--params", type=Path, help="ROS 2 parameter YAML file")


def load_overrides(params_file: Path | None, node: str = "controller",
                   namespace: str = "/") -> dict[str, Any]:
    """The schema values the file sets for ``namespace/node`` (unknown names are an error)."""
    if params_file is None:
        return {}
    try:
        overrides = load_parameter_file(params_file, node, namespace)
    except ParameterError as error:
        raise CommandError(str(error)) from None
    return {k: v for k, v in overrides.items() if k in SCHEMA_BY_NAME}


def load_values(params_file: Path | None, node: str = "controller",
                namespace: str = "/") -> dict[str, Any]:
    """Schema defaults overridden by the sections of the file that apply to the node."""
    try:
        return resolve(load_overrides(params_file, node, namespace))
    except ParameterError as error:
        raise CommandError(str(error)) from None


def write_json(path: Path, document: Any) -> None:
    """Pretty JSON with a trailing newline."""
    path.write_text(json.dumps(document, indent=2, sort_keys=True) + "\n")


def output_directory(path: Path) -> Path:
    """Create the output directory or fail with a clear reason."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise CommandError(f"cannot create output directory {path}: {error.strerror}") from None
    return path
