# SPDX-License-Identifier: Apache-2.0
"""Path files: waypoints from CSV, checked line by line so a bad file names its bad line."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mpc_tracker.control.arrays import FloatArray
from mpc_tracker.control.path_waypoints import PathError

__all__ = ["load_path_csv"]


def load_path_csv(path: str | Path) -> tuple[FloatArray, FloatArray | None]:
    """Waypoints from a CSV file of ``x,y[,speed]`` rows (m, m/s).

    A first line that is not numbers is a header; blank lines and ``#`` comments are
    skipped. Returns poses ``(K, 3)`` with unknown yaw (NaN) and the speeds ``(K,)`` or None.

    Raises:
        PathError: the file cannot be read, a row is not 2 or 3 numbers, or only some rows
            have a speed. The message names the file and line.
    """
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except OSError as error:
        raise PathError(f"cannot read path file {path}: {error.strerror}") from None
    except UnicodeDecodeError:
        raise PathError(f"path file {path} is not text") from None
    rows: list[list[float]] = []
    for number, line in enumerate(lines, start=1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        fields = [field.strip() for field in text.split(",")]
        try:
            values = [float(field) for field in fields]
        except ValueError:
            if not rows and number == _first_content_line(lines):
                continue  # header
            raise PathError(f"{path}:{number}: expected numbers x,y[,speed], got {text!r}"
                            ) from None
        if len(values) not in (2, 3):
            raise PathError(f"{path}:{number}: expected x,y[,speed], got {len(values)} fields")
        if rows and len(values) != len(rows[0]):
            raise PathError(f"{path}:{number}: every row needs the same columns as the first")
        rows.append(values)
    if not rows:
        raise PathError(f"path file {path} has no waypoints")
    table = np.asarray(rows, dtype=float)
    poses = np.column_stack((table[:, :2], np.full(len(table), np.nan)))
    return poses, (table[:, 2].copy() if table.shape[1] == 3 else None)


def _first_content_line(lines: list[str]) -> int:
    for number, line in enumerate(lines, start=1):
        if line.split("#", 1)[0].strip():
            return number
    return 0
