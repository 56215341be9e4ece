# SPDX-License-Identifier: Apache-2.0
"""Grids of independent cells on Dask: a LocalCluster on this machine or an existing scheduler.

Every cell is a pure function of its parameters, so where and in which order it runs does not
change its result. Results are kept one file per cell, written beside and renamed into place,
so an interrupted grid resumes with the cells already done and a half-written file is never
read as a result. A cell that raises is reported with its parameters and the grid goes on; a
cell whose worker dies is retried on another worker, then reported.
"""

from __future__ import annotations

import argparse
import errno
import functools
import hashlib
import json
import logging
import os
import time
import uuid
import zipfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

SCHEDULER_ENV = "DASK_SCHEDULER_ADDRESS"
CONNECT_TIMEOUT_S = 3.0
# A cell whose worker dies is run again, twice at most; a third death reports it (KilledWorker).
WORKER_DEATHS_ALLOWED = 2
LOOPBACK = "127.0.0.1"
RECORD_ENTRY = "__record__"

CellFunction = Callable[[Mapping[str, Any]], Mapping[str, Any]]


class FleetError(Exception):
    """A failure of the grid itself (no scheduler, a full disk): one line for the user."""


@dataclass(frozen=True)
class Cell:
    """One unit of work: JSON-able parameters and a stable key derived from them."""

    params: dict[str, Any]
    key: str = ""

    def __post_init__(self) -> None:
        if not self.key:
            object.__setattr__(self, "key", cell_key(self.params))

    def describe(self, names: Sequence[str] | None = None) -> str:
        """``plant=st vehicle=2 ...``: the parameters that tell the cell apart."""
        names = names if names is not None else [
            k for k, v in self.params.items() if isinstance(v, str | int | float)]
        return " ".join(f"{name}={self.params[name]}" for name in names if name in self.params)


@dataclass
class CellResult:
    """A finished cell: its record and arrays, or the one-line reason it failed."""

    cell: Cell
    record: dict[str, Any] | None = None
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    error: str | None = None
    reused: bool = False  # read back from an earlier run's file

    @property
    def ok(self) -> bool:
        """The cell produced a record."""
        return self.error is None


def cell_key(params: Mapping[str, Any]) -> str:
    """A digest of the parameters and the code: the cell's file name, the same on every machine.

    With :func:`code_fingerprint` in it, a grid resumed into the output of another version of
    this package runs its cells again instead of mixing that version's results with its own.
    """
    text = json.dumps({"code": code_fingerprint(), "params": params}, sort_keys=True,
                      separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


@functools.cache
def code_fingerprint() -> str:
    """The :func:`source_digest` of this package."""
    return source_digest(Path(__file__).resolve().parent.parent)


def source_digest(directory: Path) -> str:
    """A digest of the Python sources under ``directory``: their names and contents."""
    digest = hashlib.sha256()
    for source in sorted(directory.rglob("*.py")):
        digest.update(source.relative_to(directory).as_posix().encode() + b"\0")
        digest.update(source.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


def available_cores() -> int:
    """Cores this process may run on (the default number of local workers)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def add_cluster_arguments(parser: argparse.ArgumentParser) -> None:
    """``--scheduler`` and ``--workers``: where the grid runs."""
    parser.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                        help="run on this existing Dask scheduler (default: $DASK_SCHEDULER_"
                        "ADDRESS, else a local cluster on 127.0.0.1)")
    parser.add_argument("--workers", type=int,
                        help="worker processes of the local cluster (default: one per core)")


def _dask_settings() -> dict[str, Any]:
    """Dask settings of the grid (the client, and the scheduler and workers of a local cluster).

    Cells are CPU-bound Python, one per core: every CPU-second Dask's own periodic work takes
    is taken from a cell when the cluster fills the machine. Its defaults (event-loop tick every
    20 ms, a sampling profiler every 10 ms in each worker, system and memory monitors several
    times a second) cost 4 % of a core in the client and 3 % in each worker of an idle local
    cluster on 2 cores; these settings bring that to 1 % and 0.4 %. Workers run with one BLAS /
    OpenMP thread each (Dask's ``distributed.nanny.pre-spawn-environ``, kept as it is).
    """
    return {
        "distributed.scheduler.allowed-failures": WORKER_DEATHS_ALLOWED,
        # One task per single-threaded worker: a worker that dies takes only its own cell.
        "distributed.scheduler.worker-saturation": 1.0,
        "distributed.comm.timeouts.connect": f"{CONNECT_TIMEOUT_S}s",
        "distributed.admin.system-monitor.gil.enabled": False,
        "distributed.admin.system-monitor.interval": "2s",  # the dashboard's CPU/memory plots
        "distributed.admin.tick.interval": "500ms",  # still finds a loop blocked for 3 s
        "distributed.worker.profile.enabled": False,  # the dashboard's profile page only
        "distributed.worker.memory.monitor-interval": "500ms",  # memory limits still enforced
    }


@contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None) -> Iterator[Any]:
    """A Dask client: on ``scheduler`` (or $DASK_SCHEDULER_ADDRESS), else a LocalCluster.

    The local cluster has ``workers`` single-threaded worker processes (default one per
    core) and listens on 127.0.0.1 only (its HTTP endpoint too, on a free port).

    Raises:
        FleetError: the scheduler cannot be reached, or the local cluster cannot start.
    """
    import dask
    from distributed import Client, LocalCluster

    address = scheduler or os.environ.get(SCHEDULER_ENV) or None
    if workers is not None and workers < 1:
        raise FleetError(f"--workers must be at least 1, got {workers}")
    with dask.config.set(_dask_settings()):
        if address:
            try:
                client = Client(address, timeout=f"{CONNECT_TIMEOUT_S}s", set_as_default=False)
            except (OSError, TimeoutError, ValueError, TypeError) as error:
                reason = str(error).splitlines()[0] if str(error) else type(error).__name__
                raise FleetError(f"cannot reach the Dask scheduler {address}: {reason}") from None
            try:
                yield client
            finally:
                client.close()
            return
        try:
            cluster = LocalCluster(n_workers=workers or available_cores(), threads_per_worker=1,
                                   processes=True, host=LOOPBACK, scheduler_port=0,
                                   dashboard_address=f"{LOOPBACK}:0",
                                   silence_logs=logging.CRITICAL)
        except (OSError, RuntimeError, TimeoutError) as error:
            raise FleetError(f"cannot start a local Dask cluster: {error}") from None
        try:
            with Client(cluster, set_as_default=False) as client:
                yield client
        finally:
            cluster.close()


def _run_cell(function: CellFunction, params: Mapping[str, Any]) -> dict[str, Any]:
    """On a worker: the cell's result, or its exception as one line (the grid goes on)."""
    try:
        result = dict(function(params))
    except Exception as error:  # noqa: BLE001 - any failure of one cell is that cell's result
        return {"error": f"{type(error).__name__}: {error}"}
    result.setdefault("arrays", {})
    return result


def run_grid(
    client: Any,
    function: CellFunction,
    cells: Sequence[Cell],
    results_dir: Path | None = None,
    on_result: Callable[[CellResult, int, int], None] | None = None,
    cost: Callable[[Cell], Any] | None = None,
) -> dict[str, CellResult]:
    """Run every cell on the cluster; results by cell key, as they finish.

    With ``results_dir`` each complete cell is written there (``KEY.npz``) as it finishes and
    cells already there are read back instead of run. ``on_result(result, done, total)`` is
    called for each cell, reused ones first. Cells start in the order given, or, with
    ``cost(cell)`` (an expected run time, or any sortable), the costliest first: the last cells
    to start are short ones, so no worker is left running a long cell while the others idle.
    A KeyboardInterrupt cancels what is still queued; the files written so far stay for the
    next run.

    Raises:
        FleetError: a result cannot be written (e.g. the disk is full).
    """
    from distributed import as_completed
    from distributed.scheduler import KilledWorker

    unique = list({cell.key: cell for cell in cells}.values())
    total = len(unique)
    results: dict[str, CellResult] = {}
    pending: list[Cell] = []
    if results_dir is not None:
        _make_directory(results_dir)
    for cell in unique:
        stored = read_cell(results_dir / f"{cell.key}.npz") if results_dir else None
        if stored is None:
            pending.append(cell)
            continue
        results[cell.key] = CellResult(cell, stored[0], stored[1], reused=True)
        if on_result:
            on_result(results[cell.key], len(results), total)
    if not pending:
        return results
    if cost is not None:
        pending.sort(key=cost, reverse=True)  # stable: equal costs keep the order given
    run = uuid.uuid4().hex[:8]
    name = getattr(function, "__name__", "cell")
    futures = {client.submit(_run_cell, function, cell.params, key=f"{name}-{cell.key}-{run}",
                             pure=False): cell for cell in pending}
    try:
        for future in as_completed(list(futures), loop=client.loop):
            cell = futures.pop(future)
            if future.status == "error":
                error = future.exception()
                if isinstance(error, KilledWorker):
                    reason = (f"its worker died {WORKER_DEATHS_ALLOWED + 1} times "
                              "(run again on another worker, then given up)")
                else:
                    reason = f"{type(error).__name__}: {error}"
                result = CellResult(cell, error=reason)
            elif future.status == "cancelled":
                result = CellResult(cell, error="cancelled")
            else:
                output = future.result()
                if "error" in output:
                    result = CellResult(cell, error=str(output["error"]))
                else:
                    result = CellResult(cell, dict(output["record"]),
                                        {k: np.asarray(v) for k, v in output["arrays"].items()})
                    if results_dir is not None:
                        write_cell(results_dir, cell.key, result.record, result.arrays)
            future.release()
            results[cell.key] = result
            if on_result:
                on_result(result, len(results), total)
    finally:
        if futures:
            client.cancel(list(futures))
    return results


def _make_directory(path: Path) -> None:
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise FleetError(f"cannot create {path}: {error.strerror or error}") from None


def write_atomically(path: Path, write: Callable[[Any], None]) -> Path:
    """Write ``path`` through ``write(stream)`` into a file beside it, then rename it into place.

    Raises:
        FleetError: the file cannot be written (the disk is full, no permission); nothing is
            left at ``path`` that was not there before.
    """
    temporary = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:6]}.tmp")
    try:
        with temporary.open("wb") as stream:
            write(stream)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(temporary, path)
    except OSError as error:
        temporary.unlink(missing_ok=True)
        what = "the disk is full" if error.errno == errno.ENOSPC else (error.strerror or error)
        raise FleetError(f"cannot write {path}: {what}") from None
    return path


def write_cell(directory: Path, key: str, record: Mapping[str, Any],
               arrays: Mapping[str, np.ndarray]) -> Path:
    """One cell's result as ``directory/KEY.npz``: its record (JSON) and its arrays."""
    document = np.array(json.dumps(dict(record), sort_keys=True))
    return write_atomically(directory / f"{key}.npz",
                            lambda stream: np.savez(stream, **{RECORD_ENTRY: document},
                                                    **arrays))


def read_cell(path: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]] | None:
    """A cell's record and arrays; None if the file is missing or not a complete result."""
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            record = json.loads(str(data[RECORD_ENTRY]))
            arrays = {name: data[name] for name in data.files if name != RECORD_ENTRY}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return None
    return record, arrays


def write_parquet(path: Path, records: Sequence[Mapping[str, Any]]) -> Path:
    """The records as one Parquet table (a column per key of any record), written atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    columns = list(dict.fromkeys(key for record in records for key in record))
    table = pa.Table.from_pylist([{key: record.get(key) for key in columns}
                                  for record in records])
    return write_atomically(path, lambda stream: pq.write_table(table, stream))


def write_text(path: Path, text: str) -> Path:
    """A text file, written atomically."""
    return write_atomically(path, lambda stream: stream.write(text.encode()))


class ProgressLine:
    """``[#####-----] 12/45  label  (20 s)`` on one rewritten stderr line."""

    def __init__(self, stream: Any, width: int = 30) -> None:
        self.stream = stream
        self.width = width
        self.started = time.perf_counter()

    def show(self, done: int, total: int, label: str) -> None:
        """Rewrite the line: ``done`` of ``total``, the last cell's ``label``."""
        filled = int(round(self.width * done / max(total, 1)))
        self.stream.write(f"\r[{'#' * filled}{'-' * (self.width - filled)}] {done}/{total}  "
                          f"{label:<36}({time.perf_counter() - self.started:.0f} s)")
        self.stream.flush()

    def close(self) -> None:
        """End the line."""
        self.stream.write("\n")
        self.stream.flush()
