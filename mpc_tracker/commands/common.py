# SPDX-License-Identifier: Apache-2.0
"""What the subcommands share: parameter loading and clear, one-line errors."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import tempfile
from collections.abc import Iterator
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


@contextlib.contextmanager
def writing(path: Path) -> Iterator[None]:
    """Turn an OSError of the block (which writes ``path``) into the one-line CommandError."""
    try:
        yield
    except OSError as error:
        raise CommandError(f"cannot write {path}: {error.strerror or error}") from None


def write_json(path: Path, document: Any) -> None:
    """Pretty JSON with a trailing newline, complete or not at all (CommandError if it fails)."""
    text = json.dumps(document, indent=2, sort_keys=True) + "\n"
    staging = path.with_name(f".{path.name}.tmp")
    with writing(path):
        try:
            staging.write_text(text)
            os.replace(staging, path)
        finally:
            staging.unlink(missing_ok=True)


def output_directory(path: Path) -> Path:
    """Create the output directory, or fail with a clear reason if it cannot be written."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise CommandError(f"cannot create output directory {path}: {error.strerror}") from None
    try:  # an existing directory may refuse files (permissions, a read-only file system)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".mpc-tracker-write-check-"):
            pass
    except OSError as error:
        raise CommandError(f"cannot write into output directory {path}: "
                           f"{error.strerror or error}") from None
    return path
