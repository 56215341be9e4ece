# SPDX-License-Identifier: Apache-2.0
"""The code passes `ruff check` and mypy --strict as pyproject.toml configures them."""

from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path
from typing import TypeVar

import pytest

T = TypeVar("T")

REPO = Path(__file__).resolve().parents[1]
LINTED = ("mpc_tracker", "test", "launch", "benchmarks", "setup.py")
# Type-checked strictly (issue 22): the control core and the bag code.
STRICTLY_TYPED = ["mpc_tracker/control", "mpc_tracker/bag"]


def find_ruff() -> str | None:
    """Ruff installed next to the running interpreter (the venv), else on PATH."""
    beside = Path(sys.executable).with_name("ruff")
    if beside.is_file():
        return str(beside)
    return shutil.which("ruff")


def require_tool(found: T | None, name: str) -> T:
    """``found``; if None (not installed) the test fails in CI and is skipped elsewhere."""
    if found is not None:
        return found
    if os.environ.get("CI"):
        pytest.fail(f"{name} is not installed (it is in requirements.txt)")
    pytest.skip(f"{name} is not installed")


def assert_reports_nothing(command: list[str], what: str, timeout: float) -> None:
    """Run a linter in the repository; fail with ``what`` and its report if it finds anything."""
    result = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=timeout,
                            check=False)
    if result.returncode != 0:
        pytest.fail(f"{what}:\n{result.stdout}{result.stderr}", pytrace=False)


def test_ruff_reports_nothing():
    ruff = require_tool(find_ruff(), "ruff")
    paths = [name for name in LINTED if (REPO / name).exists()]
    assert_reports_nothing([ruff, "check", "--no-cache", *paths],
                           f"ruff check {' '.join(paths)}", timeout=120)


def test_mypy_checks_control_and_bag_strictly():
    """The configuration `make lint` and the test below use: strict, on both packages."""
    config = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["mypy"]
    assert config["strict"] is True
    assert config["files"] == STRICTLY_TYPED


def pinned_numpy() -> str:
    """The numpy of requirements-ros.txt: the ROS wheels' and CI's."""
    for line in (REPO / "requirements-ros.txt").read_text().splitlines():
        if line.startswith("numpy=="):
            return line.removeprefix("numpy==").strip()
    raise AssertionError("requirements-ros.txt pins no numpy")


def test_mypy_strict_reports_nothing():
    require_tool(importlib.util.find_spec("mypy"), "mypy")
    import numpy

    # The verdict rests on numpy's own types (a system ROS's numpy 1.26 has no defaults for
    # ndarray's type parameters): checked with the numpy the wheels and CI install.
    if numpy.__version__ != pinned_numpy():
        pytest.skip(f"numpy {numpy.__version__} here; the types are checked with numpy "
                    f"{pinned_numpy()}")
    # No paths given: mypy checks pyproject.toml's `files`; its cache (.mypy_cache) makes a
    # second run take about 2 s instead of 15-50 s.
    assert_reports_nothing([sys.executable, "-m", "mypy"],
                           f"mypy (strict on {', '.join(STRICTLY_TYPED)})", timeout=300)
