# SPDX-License-Identifier: Apache-2.0
"""LTV-MPC path tracking for car-like robots: a ROS-free core and thin ROS 2 Jazzy nodes.

The public API, importable from here (loaded on first use, so ``import mpc_tracker`` stays
cheap and needs no ROS)::

    from mpc_tracker import ControlLoop, Fix, resolve

    loop = ControlLoop(resolve({"path_speed": 1.5}))
    loop.receive_path(poses, None, "map")          # (K, 3) antenna poses [x, y, yaw or NaN]
    decision = loop.receive_odometry(fix, now)     # decision.command: [v (m/s), alpha (rad)]

- settings: :func:`resolve` (schema defaults + overrides), :func:`load_parameter_file`,
  :class:`MpcSettings`, :class:`VehicleGeometry`
- control: :class:`ControlLoop` and its :class:`Fix`, :class:`MpcTracker`, :class:`LtvMpc`,
  :func:`path_reference` (raises :class:`PathError`), :class:`PathProgress`
- offline runs: :func:`run_study`, :func:`run_track`
- bags: :class:`BagReader`, :func:`load_run`, :func:`replay_check`
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

# Public name -> the module that defines it.
_EXPORTS = {
    "resolve": "mpc_tracker.params",
    "load_parameter_file": "mpc_tracker.params",
    "ParameterError": "mpc_tracker.params",
    "MpcSettings": "mpc_tracker.control.mpc",
    "LtvMpc": "mpc_tracker.control.mpc",
    "VehicleGeometry": "mpc_tracker.control.model",
    "ControlLoop": "mpc_tracker.control.control_loop",
    "Fix": "mpc_tracker.control.control_loop",
    "MpcTracker": "mpc_tracker.control.tracking_step",
    "path_reference": "mpc_tracker.control.reference",
    "PathError": "mpc_tracker.control.reference",
    "PathProgress": "mpc_tracker.control.path_progress",
    "run_study": "mpc_tracker.sim.experiment",
    "run_track": "mpc_tracker.sim.experiment",
    "BagReader": "mpc_tracker.bag",
    "BagError": "mpc_tracker.bag",
    "load_run": "mpc_tracker.analysis.evaluation",
    "replay_check": "mpc_tracker.analysis.replay_check",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    """Load a public name's module on first use."""
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'mpc_tracker' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
