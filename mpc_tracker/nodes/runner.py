# SPDX-License-Identifier: Apache-2.0
"""The ``main`` of every node: start, spin until SIGINT/SIGTERM or done, finish, shut down.

rclpy's own signal handlers shut the context down at once, after which nothing can be
published; a controller must still send its final stop command. So the nodes install their own
handlers, which only ask the spin loop to end; the node's :meth:`finish` then runs with the
context still up, and only then is ROS shut down.
"""

from __future__ import annotations

import signal
import sys
from collections.abc import Callable
from pathlib import Path

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from mpc_tracker.nodes.cpu_wakeup import CpuLatencyRequest
from mpc_tracker.params import ParameterError

CPU_LATENCY_PARAMETER = "cpu_wakeup_latency_us"


def run_node(make_node: Callable[[], Node], args: list[str] | None = None) -> int:
    """Run one node in this process; returns the exit code (2: bad parameters).

    The node may have a ``done`` attribute (set when it has finished its work) and a
    ``finish()`` method (last actions while ROS is still up, e.g. a stop command).
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop_requested: list[int] = []

    def request_stop(signum: int, _frame: object) -> None:
        stop_requested.append(signum)

    previous = {sig: signal.signal(sig, request_stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    node = None
    latency_request = None
    try:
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
        for sig, handler in previous.items():
            signal.signal(sig, handler)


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
        code = run_node(make, args)
    except errors as error:
        print(f"{program}: error: {error}", file=sys.stderr)
        return 1
    if nodes and getattr(nodes[-1], "error", ""):
        return 1
    return code
