# SPDX-License-Identifier: Apache-2.0
"""The ``main`` of every node: start, spin until SIGINT/SIGTERM or done, finish, shut down.

rclpy's own signal handlers shut the context down at once, after which nothing can be
published; a controller must still send its final stop command. So the nodes install their own
handlers, which only ask the spin loop to end; the node's :meth:`finish` then runs with the
context still up, and only then is ROS shut down. The handlers are those of
:mod:`~mpc_tracker.nodes.stop_signals`, installed by the executable before the node's imports:
a node asked to stop before it started ends at once, with exit code 0.

Once the spin loop has ended, every thread's Python stack goes to stderr (the node's log) if
the node is still finishing and shutting down after TEARDOWN_REPORT_S: a node that once hung
there under a CPU hog (a path_publisher that exited neither on SIGINT nor on SIGTERM and was
killed) left no trace of where.
"""

from __future__ import annotations

import faulthandler
import sys
from collections.abc import Callable
from pathlib import Path

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from mpc_tracker.nodes import stop_signals
from mpc_tracker.nodes.cpu_wakeup import CpuLatencyRequest
from mpc_tracker.nodes.fastdds_profiles import FastDdsProfiles
from mpc_tracker.params import ParameterError

CPU_LATENCY_PARAMETER = "cpu_wakeup_latency_us"
# s from the end of the spin loop to a stack report of a node still finishing: `mpc-tracker
# run` and the tests' process groups wait 5 s after SIGINT, then 5 s after SIGTERM, then kill.
TEARDOWN_REPORT_S = 4.0


def run_node(make_node: Callable[[], Node], args: list[str] | None = None,
             profiles: FastDdsProfiles | None = None) -> int:
    """Run one node in this process; returns the exit code (2: bad parameters).

    The node may have a ``done`` attribute (set when it has finished its work) and a
    ``finish()`` method (last actions while ROS is still up, e.g. a stop command).
    ``profiles``: Fast DDS settings for this process's participant.
    """
    stop_requested = stop_signals.install()
    node = None
    latency_request = None
    try:
        if stop_requested:
            return 0  # asked to stop while it started: it never runs
        # The participant comes with the process's first node: both within the profiles.
        with (profiles or FastDdsProfiles()).applied():
            rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
            try:
                node = make_node()
            except (ParameterError, ParameterException) as error:
                print(f"{Path(sys.argv[0]).name}: error: {error}", file=sys.stderr)
                return 2
        latency_request = request_cpu_latency(node)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        try:
            while not stop_requested and not getattr(node, "done", False) and rclpy.ok():
                executor.spin_once(timeout_sec=0.05)
        finally:
            faulthandler.dump_traceback_later(TEARDOWN_REPORT_S, exit=False)
            # Also when a callback raised: the final stop command still goes out.
            if hasattr(node, "finish") and rclpy.ok():
                node.finish()
        return 0
    finally:
        if latency_request is not None:
            latency_request.close()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        faulthandler.cancel_dump_traceback_later()
        stop_requested.restore()


def request_cpu_latency(node: Node) -> CpuLatencyRequest | None:
    """The node's ``cpu_wakeup_latency_us`` request, held while it runs (see cpu_wakeup).

    None when the node has no such parameter, it is -1, or the request failed (logged as a
    warning: the node runs on without it).
    """
    if not node.has_parameter(CPU_LATENCY_PARAMETER):
        return None
    microseconds = node.get_parameter(CPU_LATENCY_PARAMETER).value
    if microseconds < 0:
        return None
    try:
        request = CpuLatencyRequest(microseconds)
    except OSError as error:
        node.get_logger().warning(f"{error}; running without it")
        return None
    node.get_logger().info(f"holding a CPU wake-up latency request of {microseconds} us")
    return request


def run_fallible_node(
    make_node: Callable[[], Node],
    program: str,
    errors: tuple[type[Exception], ...],
    args: list[str] | None = None,
    profiles: FastDdsProfiles | None = None,
) -> int:
    """Run a node whose work can fail (the recorder, the replay); exit code 1 when it did.

    The work failed when starting or running the node raised one of ``errors`` (printed as
    one line ``<program>: error: ...``) or when the node ends with a non-empty ``error``
    attribute; otherwise the exit code is :func:`run_node`'s.
    """
    nodes: list[Node] = []

    def make() -> Node:
        nodes.append(make_node())
        return nodes[-1]

    try:
        code = run_node(make, args, profiles)
    except errors as error:
        print(f"{program}: error: {error}", file=sys.stderr)
        return 1
    if nodes and getattr(nodes[-1], "error", ""):
        return 1
    return code
