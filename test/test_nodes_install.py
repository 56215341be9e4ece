# SPDX-License-Identifier: Apache-2.0
"""The installed layout `ros2 run` and `ros2 launch` use, and how the executables start and stop.

``ros2 launch`` is not installable here: the launch file is checked to be valid, installed
Python that starts the three nodes with the installed parameter file, not run.
"""

from __future__ import annotations

import ast
import contextlib
import json
import os
import signal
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
EVERY_NODE = (*NODES, "recorder", "replay")
# Shared libraries a node's process maps while its modules load (numpy's or rclpy's first).
IMPORT_LIBRARIES = ("_multiarray_umath", "_rclpy_pybind11")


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
    assert entry.value == f"mpc_tracker.nodes.entry:{name}"


def importing(pid: int) -> bool:
    """Whether the process ``pid`` has begun loading its modules' native libraries."""
    try:
        maps = Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return False
    return any(library in maps for library in IMPORT_LIBRARIES)


def has_sockets(pid: int) -> bool:
    """Whether ``pid`` has a socket open: DDS opens its first ones when ROS starts (rcl_init)."""
    with contextlib.suppress(OSError):
        for fd in Path(f"/proc/{pid}/fd").iterdir():
            with contextlib.suppress(OSError):
                if os.readlink(fd).startswith("socket:"):
                    return True
    return False


def stopped_amid_imports(process: subprocess.Popen, timeout: float = 60.0) -> bool:
    """Freeze ``process`` (SIGSTOP) while it loads its modules; False if it was already past.

    Past means ROS had started (its sockets were open): then it goes on (SIGCONT).
    """
    deadline = time.monotonic() + timeout
    while not importing(process.pid):
        assert process.poll() is None and time.monotonic() < deadline, "no imports seen"
    os.kill(process.pid, signal.SIGSTOP)
    if not has_sockets(process.pid):
        return True
    os.kill(process.pid, signal.SIGCONT)
    return False


@pytest.mark.parametrize("name", EVERY_NODE)
def test_a_sigint_amid_the_imports_stops_the_node_before_it_starts(
        name, ros_local_env, tmp_path):
    """A node SIGINTed while its modules load (seconds on a loaded machine) exits 0, unstarted.

    Before, that SIGINT was Python's KeyboardInterrupt in the imports: a traceback and exit -2,
    or, raised in a weakref callback, dropped, and the node ran on deaf to it.
    """
    for _ in range(5):
        log = tmp_path / f"{name}.log"
        with log.open("wb") as handle:
            process = subprocess.Popen([installed_executable(name)], env=ros_local_env,
                                       stdin=subprocess.DEVNULL, stdout=handle,
                                       stderr=subprocess.STDOUT, start_new_session=True)
        try:
            if stopped_amid_imports(process):
                break
            process.kill()
            process.wait()
        except BaseException:
            process.kill()
            raise
    else:
        pytest.fail(f"{name} was never caught amid its imports in 5 starts")
    try:
        os.kill(process.pid, signal.SIGINT)
        os.kill(process.pid, signal.SIGCONT)
        code = process.wait(timeout=60.0)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()
        pytest.fail(f"{name} ran on after a SIGINT amid its imports:\n{log.read_text()}")
    output = log.read_text()
    assert code == 0, output
    assert "Traceback" not in output and "KeyboardInterrupt" not in output, output
    assert f"[{name}]" not in output, output  # no line of its node: it never started


SLOW_FINISH = """
import time
from rclpy.node import Node
from mpc_tracker.nodes.runner import TEARDOWN_REPORT_S, run_node

class SlowToFinish(Node):
    done = True  # its work is done at once; its finish outlasts the report's delay

    def __init__(self):
        super().__init__("slow_to_finish")

    def finish(self):
        time.sleep(TEARDOWN_REPORT_S + 1.0)

raise SystemExit(run_node(SlowToFinish))
"""


def test_a_node_slow_to_finish_writes_where_it_is_to_its_log(ros_local_env):
    """A teardown that outlasts TEARDOWN_REPORT_S leaves every thread's stack (a hang's trace)."""
    result = subprocess.run([sys.executable, "-c", SLOW_FINISH], env=ros_local_env,
                            capture_output=True, text=True, timeout=120, check=False)
    assert result.returncode == 0, result.stderr
    assert "Timeout (" in result.stderr, result.stderr  # faulthandler's report
    assert " in finish\n" in result.stderr and " in run_node\n" in result.stderr, result.stderr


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
        log = (out / "logs" / f"{process['name']}.log").read_text(errors="replace")
        # stopped cleanly by SIGINT; a hang leaves its stacks in the log (runner.py)
        assert process["exit_code"] == 0, f"{process}\n{log[-4000:]}"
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
