# SPDX-License-Identifier: Apache-2.0
"""The shape of the package: a core without ROS, thin nodes, and a public API that works.

Checked on the import graph as Python sees it (a fresh interpreter per check), not on the
file list: a module that pulls rclpy in through another module fails here too.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "mpc_tracker"
# Folders of the ROS-free core, and the shared modules at the top.
CORE = ("control", "sim", "analysis", "bag")
SHARED = ("params", "topics", "messages")


def core_modules() -> list[str]:
    names = [f"mpc_tracker.{name}" for name in SHARED]
    for folder in CORE:
        for path in sorted((PACKAGE / folder).glob("*.py")):
            stem = "" if path.stem == "__init__" else f".{path.stem}"
            names.append(f"mpc_tracker.{folder}{stem}")
    return names


def imports_after(module: str) -> set[str]:
    """Top-level module names loaded by importing ``module`` in a fresh interpreter."""
    code = (f"import sys, importlib; importlib.import_module({module!r}); "
            "print(' '.join(sorted({m.split('.')[0] for m in sys.modules})))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            cwd=REPO, timeout=120)
    assert result.returncode == 0, result.stderr
    return set(result.stdout.split())


def test_the_core_imports_no_rclpy():
    loaded = imports_after("mpc_tracker")  # the package itself
    assert "rclpy" not in loaded
    code = ("import sys, importlib\n"
            f"for name in {core_modules()!r}:\n"
            "    importlib.import_module(name)\n"
            "print('rclpy' in sys.modules, 'rosidl_runtime_py' in sys.modules)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            cwd=REPO, timeout=300)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["False", "False"]


def test_rclpy_is_imported_in_nodes_only():
    for path in PACKAGE.rglob("*.py"):
        relative = path.relative_to(PACKAGE)
        if relative.parts[0] in ("nodes",) or relative.parts[:2] == ("commands", "run.py"):
            continue  # the nodes, and `run`, which checks the ROS graph before it starts
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            assert not any(n.split(".")[0] == "rclpy" for n in names), relative


@pytest.mark.parametrize("name", __import__("mpc_tracker").__all__)
def test_every_public_name_resolves_to_the_object_its_module_defines(name):
    import importlib

    import mpc_tracker

    if name == "__version__":  # the package's, as package.xml declares it
        import xml.etree.ElementTree as ElementTree

        declared = ElementTree.parse(PACKAGE.parent / "package.xml").getroot().findtext("version")
        assert mpc_tracker.__version__ == declared
        return
    module = mpc_tracker._EXPORTS[name]
    assert getattr(mpc_tracker, name) is getattr(importlib.import_module(module), name)
    assert name in dir(mpc_tracker)


def test_the_public_api_example_runs():
    """The public API as docs/design.md shows it: a loop, a path, one odometry, a command.

    test_docs.py runs the example itself; this spells it out and checks the path is accepted.
    """
    import numpy as np

    from mpc_tracker import ControlLoop, Fix, resolve

    loop = ControlLoop(resolve({"path_speed": 1.5}))
    x = np.linspace(0.0, 20.0, 201)
    poses = np.stack((x, 0 * x, np.full_like(x, np.nan)), 1)
    assert loop.receive_path(poses, None, "map").accepted
    fix = Fix(0, "map", "gps_link", np.zeros(3), (0.0, 0.0, 0.0))
    decision = loop.receive_odometry(fix, now=0.0)
    assert decision.level == "ok", decision.message
    speed, steering = decision.command  # at rest on the line's start: pull away, straight
    assert 0.0 < speed <= 1.5 and steering == pytest.approx(0.0, abs=1e-6)


def test_unknown_public_names_are_an_attribute_error():
    import mpc_tracker

    with pytest.raises(AttributeError):
        mpc_tracker.not_a_public_name  # noqa: B018


def test_the_layers_of_the_import_graph_hold():
    """``.importlinter``'s layers: each folder imports only the ones below it (no arrow up).

    Lazy imports inside functions count: an arrow up hidden in a function is still one.
    """
    result = subprocess.run(
        [sys.executable, "-c", "import sys; from importlinter.cli import lint_imports; "
         "sys.exit(lint_imports(config_filename='.importlinter', no_cache=True, no_logo=True))"],
        capture_output=True, text=True, cwd=REPO, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr


def _schema_names() -> set[str]:
    from mpc_tracker.params import SCHEMA

    return {spec.name for spec in SCHEMA}


def test_a_parameter_default_is_written_only_in_the_schema():
    """No ``values.get("name", literal)`` for a schema name and no ``*Settings`` field default
    for one: each would be a second home of that default, free to drift from params.py."""
    names = _schema_names()
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        if path.name == "params.py":
            continue
        tree = ast.parse(path.read_text(), str(path))
        for node in ast.walk(tree):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                    and node.func.attr == "get" and len(node.args) == 2
                    and isinstance(node.args[0], ast.Constant)
                    and node.args[0].value in names
                    and isinstance(node.args[1], ast.Constant | ast.List | ast.Tuple)):
                found.append(f"{path.relative_to(REPO)}:{node.lineno} .get({node.args[0].value!r})")
            if isinstance(node, ast.ClassDef) and any(
                    isinstance(d, ast.Name) and d.id == "dataclass"
                    or isinstance(d, ast.Call) and getattr(d.func, "id", "") == "dataclass"
                    for d in node.decorator_list) and node.name.endswith("Settings"):
                found += [f"{path.relative_to(REPO)}:{item.lineno} {node.name}.{item.target.id}"
                          for item in node.body
                          if isinstance(item, ast.AnnAssign) and item.value is not None
                          and isinstance(item.target, ast.Name) and item.target.id in names]
    assert not found, "defaults written outside params.py:\n" + "\n".join(found)


def test_values_meet_the_defaults_only_through_with_defaults():
    """``{**defaults(), **values}`` written outside params.py is a second copy of the merge
    ``params.with_defaults`` is the home of (issue 22): one way to fill missing names."""
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        if path.name == "params.py":
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Dict) and any(
                    key is None and isinstance(value, ast.Call)
                    and getattr(value.func, "id", getattr(value.func, "attr", "")) == "defaults"
                    for key, value in zip(node.keys, node.values, strict=True)):
                found.append(f"{path.relative_to(REPO)}:{node.lineno}")
    assert not found, "defaults merged by hand (use params.with_defaults):\n" + "\n".join(found)


def test_no_test_module_imports_another():
    """Helpers several test modules use live in helper modules (ros_rig, ros_processes,
    loop_helpers, bag_helpers) or conftest: importing a test module runs its module-level
    skips and fixtures in the importer, and hides where a helper lives."""
    found = []
    for path in sorted((REPO / "test").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            found += [f"{path.name}:{node.lineno} imports {name}"
                      for name in names if name.split(".")[0].startswith("test_")]
    assert not found, "\n".join(found)
