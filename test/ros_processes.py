# SPDX-License-Identifier: Apache-2.0
"""Shared helpers for tests that start ROS processes (conftest registers the fixtures).

- :func:`acquire_domain_id` (from :mod:`mpc_tracker.commands.ros_domain`) / fixture
  ``ros_domain`` (``domain_id``: one for a whole module): a ROS_DOMAIN_ID in 1..100 held
  through an exclusive ``fcntl`` lock on ``/tmp/mpc_tracker_ros_domain_<id>.lock`` for the
  whole test, so suites running at the same time on this machine never share a domain.
- :func:`ros_environment` / fixture ``ros_local_env``: the environment for ROS processes:
  loopback-only discovery and that domain.
- :func:`installed_executable`: ``<prefix>/lib/mpc_tracker/<name>`` found through the ament
  index, which is what ``ros2 run mpc_tracker <name>`` executes.
- :class:`ProcessGroup` / fixture ``ros_processes``: starts each process in its own process
  group and, at teardown (also when the test fails), stops every group with SIGINT, then
  SIGTERM, then SIGKILL.
- :class:`RosProbe` / fixture ``ros_probe``: an rclpy node inside the test process, on the same
  domain, to publish into and listen to the processes under test.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from mpc_tracker.commands.ros_domain import acquire_domain_id

PACKAGE = "mpc_tracker"


# -- domain ids (the lock scheme of mpc_tracker.commands.ros_domain, as `mpc-tracker run`) --
def ros_environment(domain_id: int, base: dict[str, str] | None = None) -> dict[str, str]:
    """Environment for a ROS process: loopback discovery only, the given domain."""
    env = dict(os.environ if base is None else base)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env.pop("ROS_LOCALHOST_ONLY", None)  # deprecated in Jazzy; conflicts with the range
    env["PYTHONUNBUFFERED"] = "1"
    return env


@contextlib.contextmanager
def locked_domain() -> Iterator[int]:
    """A ROS_DOMAIN_ID held (locked) until the block ends."""
    lease = acquire_domain_id()
    try:
        yield lease.domain_id
    finally:
        lease.release()


@pytest.fixture
def ros_domain() -> Iterator[int]:
    """A ROS_DOMAIN_ID locked for this test only."""
    with locked_domain() as domain_id:
        yield domain_id


@pytest.fixture(scope="module")
def domain_id() -> Iterator[int]:
    """A ROS_DOMAIN_ID locked for the whole module (its lockstep runs share it)."""
    with locked_domain() as locked:
        yield locked


@pytest.fixture
def ros_local_env(ros_domain: int) -> dict[str, str]:
    """Environment for this test's ROS processes."""
    return ros_environment(ros_domain)


# -- installed executables -------------------------------------------------------------------
def installed_executable(name: str) -> Path:
    """``<prefix>/lib/mpc_tracker/<name>`` through the ament index; fails the test if absent."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        prefix = Path(get_package_prefix(PACKAGE))
    except PackageNotFoundError:
        pytest.fail("mpc_tracker is not in the ament index: source install/setup.bash")
    path = prefix / "lib" / PACKAGE / name
    if not (path.is_file() and os.access(path, os.X_OK)):
        pytest.fail(f"{path} is not installed: is {name!r} in setup.py NODE_EXECUTABLES?")
    return path


# -- processes -------------------------------------------------------------------------------
def process_alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie waiting to be reaped does not count)."""
    try:
        with open(f"/proc/{pid}/stat") as handle:
            state = handle.read().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False
    return state not in ("Z", "X")


class ProcessGroup:
    """Processes of one test, each the leader of its own process group."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.processes: dict[str, subprocess.Popen] = {}

    def start(
        self, name: str, command: list[str], env: dict[str, str], **kwargs: Any
    ) -> subprocess.Popen:
        """Start ``command``; its stdout and stderr go to ``<log_dir>/<name>.log``."""
        self.log_dir.mkdir(parents=True, exist_ok=True)
        with open(self.log_dir / f"{name}.log", "wb") as log:
            process = subprocess.Popen(
                [str(part) for part in command],
                env=env,
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,  # own session, so own process group
                **kwargs,
            )
        self.processes[name] = process
        return process

    def log(self, name: str) -> str:
        """What the process printed so far."""
        path = self.log_dir / f"{name}.log"
        return path.read_text(errors="replace") if path.exists() else ""

    def interrupt(self, name: str, sig: int = signal.SIGINT) -> None:
        """Send ``sig`` to the process group of ``name``."""
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.processes[name].pid, sig)

    def stop_all(self, grace: float = 5.0) -> None:
        """SIGINT, then SIGTERM, then SIGKILL to every group still running; reap them all."""
        for sig, wait in ((signal.SIGINT, grace), (signal.SIGTERM, grace), (signal.SIGKILL, 5.0)):
            running = [p for p in self.processes.values() if p.poll() is None]
            if not running:
                break
            for process in running:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(process.pid, sig)
            deadline = time.monotonic() + wait
            for process in running:
                with contextlib.suppress(subprocess.TimeoutExpired):
                    process.wait(timeout=max(0.0, deadline - time.monotonic()))
        # Children a node may have started stay in its group: make sure none survives.
        for process in self.processes.values():
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(process.pid, signal.SIGKILL)


@pytest.fixture
def ros_processes(tmp_path: Path) -> Iterator[ProcessGroup]:
    """Start processes through this; all are stopped at teardown, also on failure."""
    group = ProcessGroup(tmp_path / "logs")
    try:
        yield group
    finally:
        group.stop_all()


# -- an rclpy node inside the test process ---------------------------------------------------
class RosProbe:
    """A node in the test process: subscribe, publish, call services, wait for conditions."""

    def __init__(self, domain_id: int, name: str = "test_probe") -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        # Read by the middleware when the context starts: same rules as the processes.
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        os.environ.pop("ROS_LOCALHOST_ONLY", None)
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id,
                   signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._running = True
        self._thread.start()

    def _spin(self) -> None:
        while self._running and self.context.ok():
            with contextlib.suppress(Exception):
                self.executor.spin_once(timeout_sec=0.05)

    def collect(self, message_type: Any, topic: str, qos: Any) -> list:
        """Subscribe; received messages are appended to the returned list."""
        received: list = []
        self.node.create_subscription(message_type, topic, received.append, qos)
        return received

    def wait_for(self, condition: Callable[[], Any], timeout: float, what: str) -> Any:
        """Poll ``condition`` until truthy; fail the test with ``what`` after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            result = condition()
            if result:
                return result
            time.sleep(0.02)
        pytest.fail(f"timed out after {timeout} s waiting for {what}")

    def in_spin_thread(self, call: Callable[[], Any], timeout: float = 10.0) -> Any:
        """Run ``call`` on the executor's thread and return what it returned.

        rclpy's ActionClient records a request's future after sending it, without a lock
        (Jazzy's rclpy/action/client.py, send_goal_async and the cancel and result requests):
        called from the test's thread while this probe spins, the response can be taken first
        and dropped ("Ignoring unexpected goal response"), and the future never completes.
        On the spinning thread nothing runs in between.
        """
        task = self.executor.create_task(call)
        self.wait_for(task.done, timeout, "the executor's thread")
        return task.result()

    def call(self, service_type: Any, name: str, request: Any, timeout: float = 30.0) -> Any:
        """Call a service and return its response.

        The default wait is long because the first call often meets a process just started:
        under a loaded CI (2 cores, other suites running) its node has been seen to take
        over 10 s to offer its services.
        """
        client = self.node.create_client(service_type, name)
        self.wait_for(client.service_is_ready, timeout, f"service {name}")
        future = client.call_async(request)
        self.wait_for(future.done, timeout, f"a response from {name}")
        return future.result()

    def close(self) -> None:
        """Stop spinning and shut the context down."""
        self._running = False
        self._thread.join(timeout=5.0)
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.context.try_shutdown()


@pytest.fixture
def ros_probe(ros_domain: int) -> Iterator[RosProbe]:
    """A probe node on this test's domain."""
    probe = RosProbe(ros_domain)
    try:
        yield probe
    finally:
        probe.close()
