# SPDX-License-Identifier: Apache-2.0
"""ROS_DOMAIN_IDs held through file locks, so runs and tests on one machine never share one.

A domain id in 1..100 is taken by an exclusive ``fcntl`` lock on
``/tmp/mpc_tracker_ros_domain_<id>.lock``, held for as long as the lease is open. The
``run`` command and the tests' process helpers (test/ros_processes.py) use this one scheme.
No rclpy: it only decides which id a ROS process gets.
"""

from __future__ import annotations

import fcntl
from dataclasses import dataclass, field
from typing import IO

DOMAIN_IDS = range(1, 101)
LOCK_PATTERN = "/tmp/mpc_tracker_ros_domain_{}.lock"


class DomainIdError(RuntimeError):
    """Every domain id in :data:`DOMAIN_IDS` is locked by someone else."""


@dataclass
class DomainLease:
    """A ROS_DOMAIN_ID held by an exclusive lock until :meth:`release`."""

    domain_id: int
    _file: IO[str] | None = field(repr=False)

    def release(self) -> None:
        """Give the id back (closing the file drops the lock)."""
        if self._file is not None:
            self._file.close()
            self._file = None


def acquire_domain_id() -> DomainLease:
    """Lock the first free domain id in 1..100; DomainIdError when all are taken."""
    for domain_id in DOMAIN_IDS:
        handle = open(LOCK_PATTERN.format(domain_id), "a")  # noqa: SIM115 - held by the lease
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        return DomainLease(domain_id, handle)
    raise DomainIdError(
        f"all ROS domain ids {DOMAIN_IDS.start}..{DOMAIN_IDS.stop - 1} are locked"
    )
