# SPDX-License-Identifier: Apache-2.0
"""The code passes `ruff check` and mypy --strict as pyproject.toml configures them."""

from __future__ import annotations

import ast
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


# -- array annotations say their dtype (issue 22) ------------------------------------------

# ndarray[Any, dtype[Any]] under other names: mypy checks no dtype of an array annotated so.
ARRAY_NAMES = ("ndarray", "NDArray")


def _is_array_name(node: ast.expr) -> bool:
    """``np.ndarray``, ``numpy.ndarray``, ``ndarray``, ``NDArray``, ``npt.NDArray``."""
    name = node.attr if isinstance(node, ast.Attribute) else getattr(node, "id", None)
    return name in ARRAY_NAMES


def _is_any(node: ast.expr) -> bool:
    return (isinstance(node, ast.Name) and node.id == "Any"
            or isinstance(node, ast.Attribute) and node.attr == "Any")


def _imprecise_arrays(annotation: ast.expr) -> list[ast.expr]:
    """The array types in ``annotation`` that name no dtype: bare, or with ``Any`` for it."""
    if isinstance(annotation, ast.Constant) and isinstance(annotation.value, str):
        annotation = ast.parse(annotation.value, mode="eval").body  # a quoted annotation
    subscripted = {id(node.value) for node in ast.walk(annotation)
                   if isinstance(node, ast.Subscript)}
    found = []
    for node in ast.walk(annotation):
        if _is_array_name(node) and id(node) not in subscripted:
            found.append(node)  # bare: ndarray[Any, dtype[Any]]
        elif isinstance(node, ast.Subscript) and _is_array_name(node.value):
            # NDArray[Any], ndarray[..., Any] or ndarray[..., dtype[Any]]: no dtype either
            last = (node.slice.elts[-1] if isinstance(node.slice, ast.Tuple) else node.slice)
            if _is_any(last) or (isinstance(last, ast.Subscript) and _is_any(last.slice)):
                found.append(node)
    return found


def _annotations(tree: ast.Module) -> list[ast.expr]:
    """Every annotation: parameters, returns, annotated names, ``cast`` types, aliases."""
    found: list[ast.expr] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            arguments = node.args
            found += [argument.annotation for argument in (
                *arguments.posonlyargs, *arguments.args, *arguments.kwonlyargs,
                arguments.vararg, arguments.kwarg) if argument and argument.annotation]
            found += [node.returns] if node.returns else []
        elif isinstance(node, ast.AnnAssign):
            found.append(node.annotation)
        elif isinstance(node, ast.Call) and getattr(node.func, "id", None) == "cast" and node.args:
            found.append(node.args[0])
    # Module-level aliases (FloatArray = NDArray[np.float64]): a name, a subscript or a union.
    found += [node.value for node in getattr(tree, "body", [])
              if isinstance(node, ast.Assign | ast.AnnAssign) and node.value is not None
              and isinstance(node.value, ast.Name | ast.Attribute | ast.Subscript | ast.BinOp)]
    return found


def imprecise_array_annotations(source: str, name: str) -> list[str]:
    """``name:line: annotation`` for each array annotation in ``source`` without a dtype."""
    tree = ast.parse(source, name)
    return [f"{name}:{node.lineno}: {ast.unparse(node)}"
            for annotation in _annotations(tree) for node in _imprecise_arrays(annotation)]


def test_arrays_in_control_and_bag_are_annotated_with_their_dtype():
    """A bare ``np.ndarray`` is ndarray[Any, dtype[Any]]: an array of float64 annotated so
    passes mypy when an int or bool array is given or returned. control/ and bag/ say what
    each array holds (mpc_tracker.control.arrays: FloatArray, BoolArray, IntArray, ...)."""
    found = []
    for folder in STRICTLY_TYPED:
        for path in sorted((REPO / folder).rglob("*.py")):
            found += imprecise_array_annotations(path.read_text(), str(path.relative_to(REPO)))
    assert not found, "array annotations without a dtype (use mpc_tracker.control.arrays):\n" + (
        "\n".join(found))


@pytest.mark.parametrize("annotation", [
    "np.ndarray", "np.ndarray | None", "tuple[np.ndarray, float]", "list[numpy.ndarray]",
    "NDArray", "npt.NDArray", "NDArray[Any]", "np.ndarray[Any, np.dtype[Any]]",
    "'np.ndarray'",
])
def test_the_dtype_check_finds_an_array_annotation_without_one(annotation):
    sources = [f"def f(x: {annotation}) -> None: ...", f"def f() -> {annotation}: ...",
               f"x: {annotation}", f"y = cast({annotation}, x)"]
    if not annotation.startswith("'"):  # a quoted alias is a string, not a type
        sources.append(f"Alias = {annotation}")
    for source in sources:
        assert imprecise_array_annotations(source, "m.py"), source


@pytest.mark.parametrize("annotation", [
    "FloatArray", "NDArray[np.float64]", "NDArray[np.bool_] | None",
    "np.ndarray[tuple[int], np.dtype[np.float64]]", "tuple[FloatArray, IntArray]",
])
def test_the_dtype_check_passes_an_array_annotation_with_one(annotation):
    assert not imprecise_array_annotations(f"def f(x: {annotation}) -> {annotation}: ...",
                                           "m.py")
