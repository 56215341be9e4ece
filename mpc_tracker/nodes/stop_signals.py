# SPDX-License-Identifier: Apache-2.0
"""SIGINT and SIGTERM as a request to stop, kept from the first moment of a node's process.

A node's module imports numpy, scipy, rclpy and the core before its ``main`` runs: 20 s were
measured here on a loaded machine. Without a handler of ours meanwhile, a SIGINT is Python's
KeyboardInterrupt, raised wherever the imports happen to be: the node dies with a traceback,
or, where CPython cannot raise it (an importlib weakref callback: "Exception ignored in ..."),
the SIGINT is dropped and the node starts and runs on as if it had never been asked to stop.
A process started with SIGINT ignored (a background job of a non-interactive shell) ignores
it until then. So the installed executables start in :mod:`~mpc_tracker.nodes.entry`, which
calls :func:`install` before it imports the node; :func:`~mpc_tracker.nodes.runner.run_node`
takes the same requests and ends at once, without starting the node, when a stop came first.
Importing this module imports nothing but :mod:`signal`.
"""

from __future__ import annotations

import signal
from types import FrameType

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopRequests:
    """The stop signals received since the handlers were installed, in order."""

    def __init__(self) -> None:
        self.received: list[int] = []
        self._previous = {sig: signal.signal(sig, self._record) for sig in STOP_SIGNALS}

    def _record(self, signum: int, _frame: FrameType | None) -> None:
        self.received.append(signum)  # only this: the node decides when it goes

    def __bool__(self) -> bool:
        """True once a stop was requested."""
        return bool(self.received)

    def restore(self) -> None:
        """Put back the handlers there were before :func:`install` (the process is done)."""
        global _installed
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        if _installed is self:
            _installed = None


_installed: StopRequests | None = None


def install() -> StopRequests:
    """The process's stop requests: the handlers installed now, or those installed earlier."""
    global _installed
    if _installed is None:
        _installed = StopRequests()
    return _installed
