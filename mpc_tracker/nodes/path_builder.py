# SPDX-License-Identifier: Apache-2.0
"""Reference paths decoded and built in a worker process, off the controller's interpreter.

On a worker thread the decoding and the numpy and spline work of a 100,000-pose path held the
interpreter for stretches of 0.15-0.25 s, so odometry waited that long for its command. A
process shares nothing with the control path but the CPU, and it runs niced, so the control
path wins that too.

The worker is one process of a ``spawn`` :class:`~concurrent.futures.ProcessPoolExecutor`
(never a fork of a process whose rclpy/DDS threads exist), started and warmed up (imports,
typestore, one small path) when the node starts. It gets the raw message, the parameter
values and the job number of the path tracked now, and answers a
:class:`~mpc_tracker.control.control_loop.PreparedPath` (its reference pickles as arrays), or None
when the message is the tracked path re-sent: the comparison is
:meth:`PreparedPath.same_path`, run in the worker against the arrays of the paths it built
last (a new worker has none, and builds a re-sent path once more).

What crosses to the worker is small: the message goes through a memfd, written by the kernel
with the node's interpreter released (pickling 8.5 MB, a 100,000-pose message, held it
11-58 ms here), and only the job number of the tracked path, not its arrays. The answer
comes back through a second memfd of the node's, which the worker writes; only its size
crosses the pool's result pipe. Through that pipe a worker killed halfway through an
answer (275 MB for 800,000 samples) left a half message that blocked the pool's manager
thread for ever, and with it :meth:`PathBuilder.close` and Python's exit (a controller
SIGTERMed mid-build, in CI). The answer is unpickled on the pool's result thread: about
1 ms for 100,000 poses over 300 m, and for 100,000 resampled samples (10 km at 0.1 m)
56-313 ms in all but at most 18-41 ms at a time (between arrays the interpreter switches
threads).

It dies with the node: :meth:`PathBuilder.close` kills it (normal end, SIGINT, SIGTERM); if the
node is SIGKILLed the kernel kills it (``PR_SET_PDEATHSIG``). It ignores SIGINT, which a
terminal sends to the whole process group: the node decides when it goes. A worker that dies
anyway is noticed by :meth:`PathBuilder.replace_if_dead` and replaced.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import pickle
import select
import signal
import time
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from mpc_tracker.control.control_loop import PreparedPath, build_unless_tracked, prepare_path
from mpc_tracker.messages import path_arrays, stamp_nanoseconds
from mpc_tracker.nodes.child_process import bind_to_parent
from mpc_tracker.topics import REFERENCE_PATH

WORKER_NAME = "path_worker"  # the process's name (ps, /proc/PID/comm)
RESTART_INTERVAL = 1.0  # s: the least time between two starts of a worker

# -- in the worker process ---------------------------------------------------------------------
_latest_job: Any = None  # the shared number of the newest job (a multiprocessing RawValue)
_built: dict[int, PreparedPath] = {}  # job -> what identifies the path it built, the newest
BUILT_KEPT = 4  # paths remembered: the tracked one is among them unless 4 newer were built


def _start_worker(parent_pid: int, latest_job: Any) -> None:
    """Initializer of the worker: dies with the node, leaves SIGINT to it, runs niced."""
    global _latest_job
    _latest_job = latest_job
    bind_to_parent(parent_pid, WORKER_NAME)


def _warm_up(values: dict[str, Any]) -> int:
    """Pay imports and first-call costs before the first path; returns the worker's pid."""
    import numpy as np

    from mpc_tracker.bag.serialization import typestore

    typestore()
    x = np.linspace(0.0, 10.0, 21)
    prepare_path(np.stack((x, 0.0 * x, np.full(len(x), np.nan)), 1), None, "map", values)
    return os.getpid()


def decode_serialized(data: bytes, message_type: str, rclpy_class: Callable[[], type]) -> Any:
    """A serialized message as a message object: rosbags' reader, else rclpy's.

    rosbags reads little-endian plain CDR (XCDR1, what the RMWs send by default) in a
    fraction of rclpy's time and refuses every other encapsulation (XCDR2 among them) and any
    bytes it cannot read; rclpy then decodes them, or refuses them with its RuntimeError, as it
    would alone. ``rclpy_class`` gives the rclpy message class, imported only when needed.
    """
    from mpc_tracker.bag.serialization import plain_cdr_reader

    try:
        return plain_cdr_reader(message_type)(data)
    except Exception:  # noqa: BLE001 - rosbags' errors and the reader's: rclpy decides
        from rclpy.serialization import deserialize_message

        return deserialize_message(data, rclpy_class())


def _path_class() -> type:
    from nav_msgs.msg import Path as PathMessage

    return PathMessage


def decode_path(data: bytes) -> Any:
    """A serialized nav_msgs/Path as a message object (see decode_serialized)."""
    return decode_serialized(data, REFERENCE_PATH.message_type, _path_class)


def build_path(message: bytes | tuple[int, int, int], values: dict[str, Any],
               tracked_job: int | None, job: int) -> PreparedPath | None:
    """The reference of a serialized path; None when it is the tracked path or superseded.

    ``message`` is the bytes, or (pid, fd, size) of a memfd of the node holding them;
    ``tracked_job`` the job that built the path tracked now (None: none). A job superseded by
    a newer one (the node only takes the newest) is skipped before its decoding and before
    its build.
    """
    if _superseded(job):
        return None
    msg = decode_path(message if isinstance(message, bytes) else _read_memfd(*message))
    poses, stamps = path_arrays(msg)
    frame_id = msg.header.frame_id
    tracked = _built.get(tracked_job) if tracked_job is not None else None
    if _superseded(job):
        return None
    prepared = build_unless_tracked(poses, stamps, frame_id, stamp_nanoseconds(msg.header.stamp),
                                    values, tracked)
    if prepared is None:
        return None
    _built[job] = PreparedPath(prepared.poses, prepared.stamps, frame_id, None)
    for old in sorted(_built)[:-BUILT_KEPT]:
        del _built[old]
    return prepared


def _build_answer(answer: tuple[int, int] | None, message: bytes | tuple[int, int, int],
                  values: dict[str, Any], tracked_job: int | None, job: int
                  ) -> PreparedPath | int | None:
    """build_path's answer, pickled into the node's memfd ``answer`` (pid, fd): its size.

    Without such a memfd, or where it cannot be opened, the answer itself (it crosses the
    pool's pipe).
    """
    prepared = build_path(message, values, tracked_job, job)
    if answer is None or prepared is None:
        return prepared
    try:
        with open(_node_descriptor(*answer), "wb") as memfd:
            pickle.dump(prepared, memfd, protocol=pickle.HIGHEST_PROTOCOL)
            return memfd.tell()
    except OSError:  # e.g. no access to the node's descriptors
        return prepared


def _read_memfd(pid: int, fd: int, size: int) -> bytes:
    """The bytes the node wrote to its memfd ``fd`` (open while the job runs)."""
    with open(_node_descriptor(pid, fd), "rb") as memfd:
        return memfd.read(size)


def _node_descriptor(pid: int, fd: int) -> str:
    """The path through which the worker opens the node's memfd ``fd`` anew."""
    return f"/proc/{pid}/fd/{fd}"


def _superseded(job: int) -> bool:
    return _latest_job is not None and job < _latest_job.value


# -- in the node -------------------------------------------------------------------------------
def _new_memfd(name: str) -> int | None:
    """An empty memfd, closed on exec (None where memfds do not exist)."""
    try:
        return os.memfd_create(name, os.MFD_CLOEXEC)
    except (AttributeError, OSError):
        return None


def _take_answer(built: Future, answer: int | None, message: bytes | tuple[int, int, int],
                 result: Future) -> None:
    """The worker's answer, read back from its memfd, as ``result``; closes the memfds.

    ``result`` is marked running first: a cancel from the node while the answer is read
    (up to 0.3 s) then fails, as it did for a running job, instead of racing set_result.
    A result cancelled before (superseded: the node takes the newest) gets nothing.
    """
    try:
        if built.cancelled():
            result.cancel()
        elif result.set_running_or_notify_cancel():
            _settle(built, answer, result)
    finally:
        if answer is not None:
            os.close(answer)
        if not isinstance(message, bytes):
            os.close(message[1])


def _settle(built: Future, answer: int | None, result: Future) -> None:
    """``result`` from the finished job: its error, its answer whole, or the memfd's."""
    error = built.exception()
    if error is not None:
        result.set_exception(error)
    elif not isinstance(built.result(), int):  # None, or the answer itself
        result.set_result(built.result())
    else:
        try:
            with open(answer, "rb", closefd=False) as memfd:
                result.set_result(pickle.load(memfd))
        except Exception as error:  # noqa: BLE001 - said where the result is taken
            result.set_exception(error)


def _memfd_message(data: bytes) -> bytes | tuple[int, int, int]:
    """``data`` in a memfd, as (pid, fd, size) for the worker; the bytes where none exists."""
    fd = _new_memfd("mpc_tracker_path")
    if fd is None:
        return data
    view, written = memoryview(data), 0
    try:
        while written < len(data):  # the kernel copies, with the interpreter released
            written += os.write(fd, view[written:])
    except OSError:
        os.close(fd)
        return data
    return os.getpid(), fd, len(data)


class PathBuilder:
    """The worker process that builds the node's paths; the newest submitted path wins."""

    def __init__(self, values: dict[str, Any]) -> None:
        self._values = values
        self._context = multiprocessing.get_context("spawn")
        self._latest_job = self._context.RawValue("q", 0)
        self._jobs = 0
        self._pending: Future | None = None
        self._pending_job = self._tracked_job = None  # job numbers: the newest, the tracked
        self._unreported = ""  # a death seen by build(), for the next replace_if_dead()
        self._start()

    def _start(self) -> None:
        """A new pool; its process is spawned now, from this thread, and warmed up."""
        self._pool = pool = ProcessPoolExecutor(
            max_workers=1, mp_context=self._context, initializer=_start_worker,
            initargs=(os.getpid(), self._latest_job))
        self._pid: int | None = None
        self._pidfd: int | None = None
        self._started = time.monotonic()
        self._warm = pool.submit(_warm_up, self._values)
        self._warm.add_done_callback(lambda warm: self._learn_pid(warm, pool))

    def _learn_pid(self, warm: Future, pool: ProcessPoolExecutor) -> None:
        """Keep the worker's pid and a pidfd (to see it die and to kill it without a race)."""
        if warm.cancelled() or warm.exception() is not None or pool is not self._pool:
            return
        pid = warm.result()
        with contextlib.suppress(OSError, AttributeError):
            self._pidfd = os.pidfd_open(pid)
        self._pid = pid

    @property
    def pid(self) -> int | None:
        """The worker's process id (None until it has warmed up)."""
        return self._pid

    def wait_started(self, timeout: float | None = None) -> int:
        """Wait for the worker's warm-up; its process id."""
        return self._warm.result(timeout)

    def build(self, data: bytes, values: dict[str, Any], rebuild: bool = False) -> Future:
        """Submit a serialized path; an older one not taken yet is cancelled or skipped.

        ``rebuild``: built even when it is the tracked path (new parameter values change it).
        """
        if self._pending is not None:
            self._pending.cancel()
        self._jobs += 1
        self._latest_job.value = self._jobs
        message, answer = _memfd_message(data), _new_memfd("mpc_tracker_answer")
        where = None if answer is None else (os.getpid(), answer)
        try:
            built = self._submit(message, where, values, rebuild)
        except BrokenProcessPool:  # died since the last look: a new worker takes it
            self._unreported = self._death()
            self.replace()
            built = self._submit(message, where, values, rebuild)
        result: Future = Future()
        # The memfds are kept until the worker is done; a cancel of ours cancels its job.
        built.add_done_callback(lambda _: _take_answer(built, answer, message, result))
        result.add_done_callback(lambda _: built.cancel())
        self._pending, self._pending_job = result, self._jobs
        return result

    def _submit(self, message: bytes | tuple[int, int, int], answer: tuple[int, int] | None,
                values: dict[str, Any], rebuild: bool) -> Future:
        tracked = None if rebuild else self._tracked_job
        return self._pool.submit(_build_answer, answer, message, values, tracked, self._jobs)

    def swapped_in(self) -> None:
        """The pending path is tracked now: later ones re-sending it are not rebuilt."""
        self._tracked_job = self._pending_job

    def dead(self) -> bool:
        """Whether the worker process has exited (a cheap poll of its pidfd)."""
        if self._pidfd is not None:
            return bool(select.select([self._pidfd], [], [], 0.0)[0])
        if self._pid is not None:  # no pidfd (not Linux): whether the pid is still there
            try:
                os.kill(self._pid, 0)
            except ProcessLookupError:
                return True
            return False
        return self._warm.done() and self._warm.exception() is not None

    def replace_if_dead(self) -> str:
        """Replace a worker that died; returns what happened ("" when it is alive).

        One that died before its warm-up ended is replaced at most once per
        RESTART_INTERVAL: a worker that cannot start is not respawned at every odometry.
        """
        unreported, self._unreported = self._unreported, ""
        if unreported or not self.dead() or (
                self._pid is None and time.monotonic() - self._started < RESTART_INTERVAL):
            return unreported
        message = self._death()
        self.replace()
        return message

    def _death(self) -> str:
        pid = self._pid if self._pid is not None else "(starting)"
        return (f"the path worker process {pid} died; a new one is started (a path it was "
                "building, if any, is dropped)")

    def replace(self) -> None:
        """Kill the worker and start a fresh one."""
        self._stop()
        self._start()

    def _stop(self) -> None:
        """Kill the worker; one still warming up ends after it (the shutdown's sentinel)."""
        self._pool.shutdown(wait=False, cancel_futures=True)
        self._kill()

    def _kill(self) -> bool:
        """SIGKILL the worker; whether its pid was known (else it is still warming up)."""
        pidfd, self._pidfd = self._pidfd, None
        if pidfd is not None:
            with contextlib.suppress(OSError):  # already gone
                signal.pidfd_send_signal(pidfd, signal.SIGKILL)
            os.close(pidfd)
            return True
        if self._pid is not None:  # no pidfd: not reaped while the pool runs, so still ours
            with contextlib.suppress(OSError):
                os.kill(self._pid, signal.SIGKILL)
            return True
        return False

    def close(self) -> None:
        """Kill the worker now (the node is going: a build in progress is abandoned).

        The pool of a killed worker is then waited for (its manager thread ends at once):
        exiting while that thread closed its wake-up pipe made Python's exit handler write
        to the closed pipe and print a traceback (CPython's ``_python_exit`` takes no lock;
        one run of test_nodes_path_worker in a loaded CI run).
        """
        if self._pending is not None:
            self._pending.cancel()
        killed = self._kill()
        self._pool.shutdown(wait=killed, cancel_futures=True)
