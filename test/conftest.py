# SPDX-License-Identifier: Apache-2.0
"""Fixtures shared by every test module.

The fixtures of :mod:`ros_processes` (``ros_domain``, ``domain_id``, ``ros_local_env``,
``ros_processes``, ``ros_probe``: locked domain ids, loopback-only discovery, process-group
cleanup) are registered here, so a test module asks for them by name instead of importing
them; the rigs several modules start are :mod:`ros_rig`'s.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from ros_processes import (
    PACKAGE,
    domain_id,
    ros_domain,
    ros_local_env,
    ros_probe,
    ros_processes,
)
from ros_processes import installed_executable as find_installed_executable

__all__ = ["domain_id", "ros_domain", "ros_local_env", "ros_probe", "ros_processes"]  # fixtures


@pytest.fixture(scope="session")
def install_prefix() -> Path:
    """Install prefix of mpc_tracker found through the ament index, as `ros2 run` finds it."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        return Path(get_package_prefix(PACKAGE))
    except PackageNotFoundError:
        pytest.fail("mpc_tracker is not installed: run `make test`, or source install/setup.bash")


@pytest.fixture(scope="session")
def installed_executable() -> Callable[[str], Path]:
    """``<prefix>/lib/mpc_tracker/<name>``, failing the test if it is not installed."""
    return find_installed_executable

