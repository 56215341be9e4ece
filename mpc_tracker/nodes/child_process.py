# SPDX-License-Identifier: Apache-2.0
"""What every helper process of a node does first: live and die with the node.

The node's helpers (the path worker, the FollowPath server) are spawned children. A terminal
sends SIGINT to the whole process group, but the node decides when it goes, so they ignore it
(and SIGTERM);
the kernel kills them when the node dies, even by SIGKILL (``PR_SET_PDEATHSIG``); one whose
node died before that request was made exits at once; and they run niced, so the control path
wins the CPU.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal

# prctl options (linux/prctl.h)
PR_SET_PDEATHSIG = 1  # a signal for when the parent dies
PR_SET_NAME = 15  # the thread's name (``comm``: what ps, top and /proc/PID/comm show)


HELPER_NICE = 10  # niceness added to a helper: its work yields the CPU to the control path


def bind_to_parent(parent_pid: int, name: str) -> None:
    """Ignore SIGINT and SIGTERM, die with ``parent_pid``, go by ``name``, run niced.

    ``name`` is at most 15 bytes; the niceness added is HELPER_NICE. A terminal's Ctrl-C and
    a ``kill`` of the process group (``timeout``, a service manager) reach the helpers too;
    the node ends them itself. Linux only; elsewhere the node's close kills the process and
    it keeps Python's name.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        libc.prctl(PR_SET_NAME, ctypes.c_char_p(name.encode()[:15]), 0, 0, 0)
    if os.getppid() != parent_pid:  # the node died before the request was made
        os._exit(0)
    with contextlib.suppress(OSError):
        os.nice(HELPER_NICE)
