# SPDX-License-Identifier: Apache-2.0
"""The code passes `ruff check` with the project's configuration (pyproject.toml)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
LINTED = ("mpc_tracker", "test", "launch", "benchmarks", "setup.py")


def find_ruff() -> str | None:
    """Ruff installed next to the running interpreter (the venv), else on PATH."""
    beside = Path(sys.executable).with_name("ruff")
    if beside.is_file():
        return str(beside)
    return shutil.which("ruff")


def test_ruff_reports_nothing():
    ruff = find_ruff()
    if ruff is None:
        if os.environ.get("CI"):
            pytest.fail("ruff is not installed (it is in requirements.txt)")
        pytest.skip("ruff is not installed")
    paths = [name for name in LINTED if (REPO / name).exists()]
    result = subprocess.run(
        [ruff, "check", "--no-cache", *paths],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    if result.returncode != 0:
        pytest.fail(f"ruff check {' '.join(paths)}:\n{result.stdout}{result.stderr}", pytrace=False)
