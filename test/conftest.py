# SPDX-License-Identifier: Apache-2.0
"""Shared fixtures for tests that start ROS processes.

Every ROS process a test starts must stay on loopback and on a DDS domain of its own:
pass ``env=ros_env`` to ``subprocess``, and start installed executables by the path
``installed_executable("controller")`` gives, which is what ``ros2 run mpc_tracker controller``
runs on a ROS machine.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Callable
from pathlib import Path

import pytest

PACKAGE = "mpc_tracker"

# Domain IDs 1..101 are valid with the default DDS port mapping on Linux. Each test gets the
# next one; the start depends on the process id so two suites running at once rarely meet.
_DOMAIN_COUNT = 101
_domain_ids = itertools.count(os.getpid() % _DOMAIN_COUNT)


def next_domain_id() -> int:
    """A ROS_DOMAIN_ID in 1..101 not handed out before in this test session (up to 101)."""
    return 1 + next(_domain_ids) % _DOMAIN_COUNT


@pytest.fixture
def ros_domain_id() -> int:
    """A ROS_DOMAIN_ID for this test only."""
    return next_domain_id()


@pytest.fixture
def ros_env(ros_domain_id: int) -> dict[str, str]:
    """Environment for ROS processes of this test: loopback discovery, its own domain."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(ros_domain_id)
    env.pop("ROS_LOCALHOST_ONLY", None)  # deprecated in Jazzy; would conflict
    env["PYTHONUNBUFFERED"] = "1"
    return env


@pytest.fixture(scope="session")
def install_prefix() -> Path:
    """Install prefix of mpc_tracker found through the ament index, as `ros2 run` finds it."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        return Path(get_package_prefix(PACKAGE))
    except PackageNotFoundError:
        pytest.fail("mpc_tracker is not installed: run `make test`, or source install/setup.bash")


@pytest.fixture(scope="session")
def installed_executable(install_prefix: Path) -> Callable[[str], Path]:
    """Map an executable name to ``<prefix>/lib/mpc_tracker/<name>``, failing if absent."""

    def find(name: str) -> Path:
        path = install_prefix / "lib" / PACKAGE / name
        if not (path.is_file() and os.access(path, os.X_OK)):
            pytest.fail(f"{path} is not installed: is {name!r} in setup.py NODE_EXECUTABLES?")
        return path

    return find
