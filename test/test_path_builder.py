# SPDX-License-Identifier: Apache-2.0
"""The controller's path worker process (mpc_tracker.nodes.path_builder), without DDS.

- a built reference crosses the process boundary whole: the same horizons after a pickle;
- the worker decodes the raw message and builds what prepare_path builds; the tracked path
  re-sent (new header stamp) is not rebuilt; a superseded job is skipped;
- close() kills a worker busy with a 100,000-pose path; a killed worker is replaced once.
- close() returns when the worker was killed halfway through sending its answer.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import pickle
import signal
import subprocess
import sys
import time
from concurrent.futures import Future

import numpy as np
import pytest
from ros_processes import process_alive

from mpc_tracker.control.control_loop import prepare_path
from mpc_tracker.messages import MessageBuilder, rclpy_types
from mpc_tracker.nodes import path_builder
from mpc_tracker.nodes.path_builder import PathBuilder, build_path
from mpc_tracker.params import resolve

serialization = pytest.importorskip("rclpy.serialization")
MESSAGES = MessageBuilder(rclpy_types)
VALUES = resolve({})


def wave(count: int, length: float = 50.0) -> np.ndarray:
    x = np.linspace(0.0, length, count)
    return np.c_[x, np.sin(x / 5.0), np.full(count, np.nan)]


def serialized(poses: np.ndarray, stamp_ns: int = 7, frame_id: str = "map",
               pose_ns: list[int] | None = None) -> bytes:
    return serialization.serialize_message(MESSAGES.path(stamp_ns, frame_id, poses, pose_ns))


@pytest.mark.parametrize("timed", [False, True])
def test_a_reference_gives_the_same_horizons_after_a_pickle(timed):
    poses = wave(300)
    prepared = prepare_path(poses, np.arange(300) * 0.1 if timed else None, "map", VALUES, 3)
    copy = pickle.loads(pickle.dumps(prepared))
    state = np.array([1.0, 0.2, 0.1])
    for time_s in (0.0, 0.5, 7.0):
        assert copy.reference.horizon(time_s, state, 20, 0.1) == prepared.reference.horizon(
            time_s, state, 20, 0.1)
    assert copy.same_path(prepared.poses, prepared.stamps, "map")


def test_the_worker_builds_what_prepare_path_builds_and_skips_the_tracked_path():
    poses = wave(200)
    built = build_path(serialized(poses), VALUES, None, 1)  # job 1
    expected = prepare_path(poses, None, "map", VALUES, 7)
    assert built.stamp_ns == 7 and built.frame_id == "map"
    np.testing.assert_array_equal(built.poses, expected.poses)
    state = np.array([0.5, 0.0, 0.0])
    assert built.reference.horizon(0.0, state, 20, 0.1) == expected.reference.horizon(
        0.0, state, 20, 0.1)
    # Re-sent with a new header stamp (a planner's re-publication): nothing to rebuild.
    assert build_path(serialized(poses, stamp_ns=99), VALUES, 1, 2) is None
    assert build_path(serialized(poses, stamp_ns=99), VALUES, None, 3) is not None
    assert build_path(serialized(poses, frame_id="odom"), VALUES, 1, 4) is not None
    timed = build_path(serialized(poses, pose_ns=[int(k * 1e8) for k in range(200)]),
                       VALUES, 1, 5)
    assert timed is not None and timed.stamps is not None
    refused = build_path(serialized(poses[:1]), VALUES, None, 6)
    assert refused.reference is None and refused.problem
    assert build_path(serialized(poses[:1]), VALUES, 6, 7) is None  # refused again: the same


def test_the_answer_goes_through_the_nodes_memfd_or_else_whole():
    answer = os.memfd_create("test_answer")
    try:
        size = path_builder._build_answer((os.getpid(), answer), serialized(wave(200)),
                                          VALUES, None, 1)
        assert isinstance(size, int) and os.fstat(answer).st_size == size
        with open(answer, "rb", closefd=False) as memfd:
            built = pickle.load(memfd)
    finally:
        os.close(answer)
    assert built.reference.horizon(0.0, np.zeros(3), 20, 0.1) == prepare_path(
        wave(200), None, "map", VALUES, 7).reference.horizon(0.0, np.zeros(3), 20, 0.1)
    # A descriptor the worker cannot open: the answer itself, through the pool's pipe.
    whole = path_builder._build_answer((os.getpid(), 10**6), serialized(wave(200)),
                                       VALUES, None, 2)
    assert whole.reference is not None


_READING: list[Future] = []  # the result whose answer is being unpickled


def _cancel_while_read() -> str:
    """Unpickled from an answer: the node supersedes the path in the middle of reading it."""
    _READING[0].cancel()
    return "the answer"


class _AnswerThatIsCancelledWhileRead:
    def __reduce__(self):
        return _cancel_while_read, ()


def test_a_path_superseded_while_its_answer_is_read_still_gets_it_and_nothing_raises():
    answer = os.memfd_create("test_answer")
    with open(f"/proc/self/fd/{answer}", "wb") as memfd:  # as the worker writes it
        pickle.dump(_AnswerThatIsCancelledWhileRead(), memfd)
    built, result = Future(), Future()
    built.set_result(os.fstat(answer).st_size)
    _READING[:] = [result]
    path_builder._take_answer(built, answer, b"", result)  # closes the memfd
    assert not result.cancelled() and result.result() == "the answer"
    with pytest.raises(OSError):
        os.fstat(answer)
    superseded = Future()
    superseded.cancel()  # before its answer came: it gets none
    answer = os.memfd_create("test_answer")
    path_builder._take_answer(built, answer, b"", superseded)
    assert superseded.cancelled()


def test_a_superseded_job_is_not_built(monkeypatch):
    latest = multiprocessing.get_context("spawn").RawValue("q", 5)
    monkeypatch.setattr(path_builder, "_latest_job", latest)
    assert build_path(serialized(wave(50)), VALUES, None, 4) is None
    assert build_path(serialized(wave(50)), VALUES, None, 5) is not None


@pytest.fixture
def builder():
    builder = PathBuilder(VALUES)
    try:
        yield builder
    finally:
        builder.close()


def test_paths_are_built_in_another_process(builder):
    pid = builder.wait_started(60.0)
    assert pid != os.getpid() and process_alive(pid)
    prepared = builder.build(serialized(wave(100)), VALUES).result(60.0)
    assert prepared.reference is not None
    builder.swapped_in()
    assert builder.build(serialized(wave(100), 8), VALUES).result(60.0) is None
    # Behind a long build, a path superseded before its build began is never built.
    x = np.linspace(0.0, 200.0, 100_000)
    builder.build(serialized(np.c_[x, 0 * x, np.full(len(x), np.nan)]), VALUES)
    middle = builder.build(serialized(wave(100, 40.0)), VALUES)
    newest = builder.build(serialized(wave(100, 30.0)), VALUES)
    assert newest.result(60.0).poses[-1, 0] == 30.0
    assert middle.cancelled() or middle.result(60.0) is None
    # Still the first path tracked (the newest was not swapped in): it is not rebuilt.
    assert builder.build(serialized(wave(100), 9), VALUES).result(60.0) is None
    # Every message's memfd is closed once its job is done, which may be a moment after its
    # future resolved (a run under a CPU hog saw two still open right after it).
    deadline = time.monotonic() + 10.0
    while open_memfds() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not open_memfds()


def open_memfds() -> list[str]:
    found = []
    for fd in os.listdir("/proc/self/fd"):
        with contextlib.suppress(OSError):  # the listing's own descriptor, closed by now
            if "memfd:" in os.readlink(f"/proc/self/fd/{fd}"):
                found.append(fd)
    return found


def test_close_kills_a_worker_busy_with_a_big_path(builder):
    pid = builder.wait_started(60.0)
    x = np.linspace(0.0, 200.0, 100_000)
    builder.build(serialized(np.c_[x, 0 * x, np.full(len(x), np.nan)]), VALUES)
    time.sleep(0.5)  # decoding
    builder.close()
    deadline = time.monotonic() + 5.0
    while process_alive(pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not process_alive(pid)


def test_a_killed_worker_is_replaced_once(builder):
    pid = builder.wait_started(60.0)
    assert builder.replace_if_dead() == ""
    os.kill(pid, signal.SIGKILL)
    deadline = time.monotonic() + 5.0
    while not builder.dead() and time.monotonic() < deadline:
        time.sleep(0.02)
    message = builder.replace_if_dead()
    assert f"path worker process {pid} died" in message
    assert builder.replace_if_dead() == ""
    assert builder.wait_started(60.0) != pid
    assert builder.build(serialized(wave(100)), VALUES).result(60.0).reference is not None


# Run in its own interpreter: a hang here would also hang pytest's exit, whose handler joins
# every process pool's manager thread.
KILLED_MID_ANSWER = """
import os, signal, sys, time
from mpc_tracker.nodes.path_builder import PathBuilder
from mpc_tracker.params import resolve

def answering(pid):
    # sending its answer: blocked writing a pipe, or holding the answer's memfd open
    with open(f"/proc/{pid}/wchan") as wchan:
        if "pipe_write" in wchan.read():
            return True
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            if "mpc_tracker_answer" in os.readlink(f"/proc/{pid}/fd/{fd}"):
                return True
        except OSError:
            pass
    return False

values = resolve({"path_resolution": 0.005})
builder = PathBuilder(values)
pid = builder.wait_started(60.0)
future = builder.build(open(sys.argv[1], "rb").read(), values)
while not answering(pid) and not future.done():
    time.sleep(0.0005)
assert not future.done(), "answered before it could be killed"
os.kill(pid, signal.SIGKILL)
started = time.monotonic()
builder.close()
print(f"closed {time.monotonic() - started:.3f} s after the kill", flush=True)
"""


def test_close_returns_when_the_worker_died_writing_its_answer(tmp_path):
    """A worker killed while its answer (here 275 MB) is half sent must not hang close().

    Through the pool's result pipe that half message blocked its manager thread for ever,
    and with it close() and Python's exit (a controller SIGTERMed mid-build in CI).
    """
    path = tmp_path / "path.cdr"
    path.write_bytes(serialized(np.array([[0.0, 0.0, np.nan], [4000.0, 0.0, np.nan]])))
    try:
        done = subprocess.run([sys.executable, "-c", KILLED_MID_ANSWER, str(path)],
                              capture_output=True, text=True, timeout=60.0)
    except subprocess.TimeoutExpired as hung:
        pytest.fail(f"close() or the exit hung after the kill: {hung.stdout}{hung.stderr}")
    assert done.returncode == 0, done.stderr
    assert "closed" in done.stdout and "Traceback" not in done.stderr, done.stderr
