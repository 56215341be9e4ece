# SPDX-License-Identifier: Apache-2.0
"""package.xml is a valid ament_python manifest that agrees with setup.py and the install tree."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest
from catkin_pkg.package import parse_package

REPO = Path(__file__).resolve().parents[1]
PACKAGE = "mpc_tracker"

# The rosdep key of each third-party Python library the package imports; None: no key exists
# (README.md, "Dependencies", says how it is installed).
LIBRARY_KEYS = {
    "numpy": "python3-numpy",
    "scipy": "python3-scipy",
    "yaml": "python3-yaml",
    "matplotlib": "python3-matplotlib",
    "rosbags": "python3-rosbags-pip",
    "mcap": "mcap-ros2-support",  # no key for mcap alone; this pip key depends on it
    "mcap_ros2": "mcap-ros2-support",
    "zstandard": "mcap-ros2-support",  # no key of its own; mcap (its dependent) requires it
    "osqp": None,
    "vehiclemodels": None,  # commonroad-vehicle-models: pip only, for the simulated plants
    "dask": None,  # dask, distributed, pyarrow, optuna: pip only, for the fleet-scale grids
    "distributed": None,
    "pyarrow": None,
    "optuna": None,
    # pip only: the rosdep key ompl (ros-jazzy-ompl) is the C++ library without Python; for
    # the offline parking scenario's planner (sim/parking.py).
    "ompl": None,
}
# ROS packages whose message classes mpc_tracker.messages loads by name at run time.
MESSAGE_PACKAGES = {"builtin_interfaces", "std_msgs", "geometry_msgs", "nav_msgs",
                    "diagnostic_msgs", "rosgraph_msgs"}
STANDARD_LIBRARY = set(sys.stdlib_module_names)


def imported_top_level_modules() -> set[str]:
    """Every top-level module that mpc_tracker/ and launch/ import, read from their syntax."""
    names: set[str] = set()
    for path in [*(REPO / PACKAGE).rglob("*.py"), *(REPO / "launch").glob("*.py")]:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names.update(alias.name.split(".")[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return names - STANDARD_LIBRARY - {PACKAGE, "__future__"}


@pytest.fixture(scope="module")
def manifest():
    warnings: list[str] = []
    package = parse_package(str(REPO / "package.xml"), warnings=warnings)
    package.validate(warnings=warnings)
    return package


def setup_py_constants() -> dict[str, object]:
    """Module-level literal assignments of setup.py (PACKAGE_NAME, VERSION, NODE_EXECUTABLES)."""
    tree = ast.parse((REPO / "setup.py").read_text())
    constants = {}
    for node in tree.body:
        if isinstance(node, ast.Assign | ast.AnnAssign) and node.value is not None:
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for target in targets:
                if isinstance(target, ast.Name):
                    try:
                        constants[target.id] = ast.literal_eval(node.value)
                    except ValueError:
                        pass
    return constants


def test_manifest_is_format_3_and_validates(manifest):
    assert manifest.name == PACKAGE
    assert manifest.package_format == 3
    assert manifest.licenses == ["Apache-2.0"]
    assert manifest.maintainers and all(m.email for m in manifest.maintainers)


def test_colcon_builds_it_as_ament_python(manifest):
    assert manifest.get_build_type() == "ament_python"


def test_manifest_declares_every_package_the_code_imports(manifest):
    declared = {dependency.name for dependency in manifest.exec_depends}
    imported = imported_top_level_modules()
    unknown = imported - set(LIBRARY_KEYS) - {"rclpy", "launch", "launch_ros",
                                                "ament_index_python"} - {
        name for name in imported if name.endswith(("_msgs", "_interfaces"))}
    assert not unknown, f"imported, with no rosdep key recorded here: {sorted(unknown)}"
    required = {LIBRARY_KEYS.get(name, name) for name in imported} - {None} | MESSAGE_PACKAGES
    assert required <= declared, sorted(required - declared)


def test_setup_py_python_requires_the_version_the_code_needs():
    text = (REPO / "setup.py").read_text()
    assert 'python_requires=">=3.11"' in text  # enum.StrEnum is new in 3.11


def test_manifest_declares_the_test_runner(manifest):
    assert "python3-pytest" in {dependency.name for dependency in manifest.test_depends}


def test_setup_py_name_and_version_match_the_manifest(manifest):
    constants = setup_py_constants()
    assert constants["PACKAGE_NAME"] == manifest.name
    assert constants["VERSION"] == manifest.version


def test_ament_resource_marker_exists():
    assert (REPO / "resource" / PACKAGE).is_file()


def test_every_declared_executable_has_its_module():
    modules = ["cli"] + [f"nodes/{name}" for name in setup_py_constants()["NODE_EXECUTABLES"]]
    missing = [m for m in modules if not (REPO / PACKAGE / f"{m}.py").is_file()]
    assert not missing, f"setup.py declares executables whose modules do not exist: {missing}"
    from mpc_tracker.nodes import entry

    no_entry = [name for name in setup_py_constants()["NODE_EXECUTABLES"]
                if not callable(getattr(entry, name, None))]
    assert not no_entry, f"no entry point in mpc_tracker/nodes/entry.py for: {no_entry}"


def test_install_tree_is_an_ament_package(install_prefix):
    share = install_prefix / "share"
    assert (share / "ament_index" / "resource_index" / "packages" / PACKAGE).is_file()
    assert (share / PACKAGE / "package.xml").is_file()


def test_installed_command_runs_with_the_test_interpreter(installed_executable):
    executable = installed_executable("mpc-tracker")
    shebang = executable.read_text().splitlines()[0]
    assert shebang.startswith("#!")
    # The venv's interpreter: same prefix as the one running the tests.
    assert Path(shebang[2:].split()[0]).parent == Path(sys.executable).parent
