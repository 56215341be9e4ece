# SPDX-License-Identifier: Apache-2.0
"""The installed node executables' entry points: stop signals are kept from the first moment.

setup.py installs ``lib/mpc_tracker/NAME`` as ``mpc_tracker.nodes.entry:NAME``. Each installs
the stop handlers (:mod:`~mpc_tracker.nodes.stop_signals`) and only then imports its node's
module, whose imports take seconds on a loaded machine, and runs its ``main``. Importing this
module imports no rclpy, numpy or core module.
"""

from __future__ import annotations

import importlib

from mpc_tracker.nodes import stop_signals


def _run(node: str) -> int:
    stop_signals.install()
    main = importlib.import_module(f"mpc_tracker.nodes.{node}").main
    return int(main())


def controller() -> int:
    """``lib/mpc_tracker/controller``."""
    return _run("controller")


def simulator() -> int:
    """``lib/mpc_tracker/simulator``."""
    return _run("simulator")


def path_publisher() -> int:
    """``lib/mpc_tracker/path_publisher``."""
    return _run("path_publisher")


def recorder() -> int:
    """``lib/mpc_tracker/recorder``."""
    return _run("recorder")


def replay() -> int:
    """``lib/mpc_tracker/replay``."""
    return _run("replay")
