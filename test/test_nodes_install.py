# SPDX-License-Identifier: Apache-2.0
"""The installed layout `ros2 run` and `ros2 launch` use, and how the executables start and stop.

``ros2 launch`` is not installable here: the launch file is checked to be valid, installed
Python that starts the three nodes with the installed parameter file, not run.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
import time
from importlib.metadata import entry_points
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_prefix, get_package_share_path
from ros_processes import ProcessGroup, installed_executable, process_alive

REPO = Path(__file__).resolve().parents[1]
NODES = ("controller", "simulator", "path_publisher")


def wait_until(condition, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.02)
    return bool(condition())


@pytest.mark.parametrize("name", NODES)
def test_each_node_is_an_executable_in_lib_mpc_tracker(name):
    path = installed_executable(name)
    assert path.parent == Path(get_package_prefix("mpc_tracker")) / "lib" / "mpc_tracker"
    shebang = path.read_text().splitlines()[0]
    assert Path(shebang[2:].split()[0]).parent == Path(sys.executable).parent
    [entry] = entry_points(group="console_scripts", name=name)
    assert entry.value == f"mpc_tracker.nodes.{name}:main"


def test_launch_and_config_files_are_installed_in_share():
    share = get_package_share_path("mpc_tracker")
    assert (share / "config" / "params.yaml").read_text() == (
        REPO / "config" / "params.yaml").read_text()
    launch_file = share / "launch" / "tracking.launch.py"
    assert launch_file.read_text() == (REPO / "launch" / "tracking.launch.py").read_text()
    tree = ast.parse(launch_file.read_text(), str(launch_file))
    functions = {node.name for node in tree.body if isinstance(node, ast.FunctionDef)}
    assert "generate_launch_description" in functions
    executables = {
        keyword.value.value
        for node in ast.walk(tree)
        if isinstance(node, ast.Call) and getattr(node.func, "id", "") == "Node"
        for keyword in node.keywords
        if keyword.arg == "executable"
    }
    assert executables == set(NODES)
    assert "params.yaml" in launch_file.read_text()


@pytest.mark.parametrize(
    ("name", "override", "message"),
    [
        ("simulator", "rate:=-5.0", "out of range"),
        ("simulator", "mode:=fast", "mode: 'fast' is not one of realtime, lockstep"),
        ("controller", "horizon_steps:=2.5", "expecting type 'INTEGER'"),
        ("controller", "footprint:=[0.0,0.0,1.0,1.0,1.0,0.0,0.0,1.0]",
         "footprint: edges 1 and 3 intersect: the polygon crosses itself"),
        ("controller", "footprint:=[1.0,0.0,0.0,1.0]", "footprint: 2 points are no polygon"),
        ("path_publisher", "scenario:=nowhere", "scenario 'nowhere' is not one of"),
    ],
)
def test_a_bad_parameter_at_start_is_a_one_line_error_and_exit_code_2(
    ros_local_env, name, override, message
):
    result = subprocess.run(
        [installed_executable(name), "--ros-args", "-p", override],
        env=ros_local_env, capture_output=True, text=True, timeout=60, check=False,
    )
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{name}: error: "), result.stderr
    assert message in lines[0]
    assert "Traceback" not in result.stdout + result.stderr


def test_the_process_fixture_kills_what_ignores_sigint_and_sigterm(
    tmp_path, ros_local_env
):
    group = ProcessGroup(tmp_path)
    stubborn = (
        "import signal, subprocess, sys, time\n"
        "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
        "signal.signal(signal.SIGTERM, signal.SIG_IGN)\n"
        "child = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(600)'])\n"
        "print(child.pid, flush=True)\n"
        "time.sleep(600)\n"
    )
    process = group.start("stubborn", [sys.executable, "-c", stubborn], ros_local_env)
    assert wait_until(lambda: group.log("stubborn").strip(), 30.0)
    child = int(group.log("stubborn").split()[0])
    group.stop_all(grace=0.5)
    assert process.poll() is not None
    # The grandchild was in the group too (SIGKILL lands a moment later).
    assert wait_until(lambda: not process_alive(child), 5.0)


def test_mpc_tracker_run_leaves_metrics_and_no_process(
    tmp_path, ros_local_env
):
    out = tmp_path / "run"
    result = subprocess.run(
        [installed_executable("mpc-tracker"), "run", "--scenario", "study3",
         "--duration", "20", "--out", str(out)],
        env=ros_local_env, capture_output=True, text=True, timeout=180, check=False,
    )
    assert result.returncode == 0, result.stderr + result.stdout
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["steps"] == 200
    assert metrics["position_error_max_m"] == pytest.approx(2**0.5)
    assert metrics["position_error_final_m"] < 0.05
    assert metrics["constraint_violations"] == 0
    assert (out / "figure.png").stat().st_size > 0
    record = json.loads((out / "run.json").read_text())
    assert record["ros_domain_id"] == int(ros_local_env["ROS_DOMAIN_ID"])
    assert {"path_publisher", "controller", "simulator"} <= {
        p["name"] for p in record["processes"]}
    for process in record["processes"]:
        assert process["exit_code"] == 0, process  # stopped cleanly by SIGINT
        assert wait_until(lambda p=process: not process_alive(p["pid"]), 5.0)
    assert "sent the final stop command" in (out / "logs" / "controller.log").read_text()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--duration", "-1"], "--duration must be positive"),
        (["--rate", "0"], "--rate must be within"),
        (["--params", "/nonexistent.yaml"], "cannot read parameter file"),
    ],
)
def test_mpc_tracker_run_refuses_bad_arguments_in_one_line(
    tmp_path, ros_local_env, args, message
):
    result = subprocess.run(
        [installed_executable("mpc-tracker"), "run", "--scenario", "study3", *args,
         "--out", str(tmp_path / "out")],
        env=ros_local_env, capture_output=True, text=True, timeout=60, check=False,
    )
    assert result.returncode == 2
    assert message in result.stderr and len(result.stderr.strip().splitlines()) == 1
