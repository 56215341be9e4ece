# SPDX-License-Identifier: Apache-2.0
"""The Dask engine: loopback only, a cell that raises or whose worker dies, an unreachable
scheduler, atomic result files."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import psutil
import pytest

from mpc_tracker.analysis import fleet
from mpc_tracker.analysis.fleet import (
    Cell,
    FleetError,
    dask_client,
    read_cell,
    run_grid,
    source_digest,
    write_cell,
)
from mpc_tracker.cli import main


def dying_cell(params: dict[str, Any]) -> dict[str, Any]:
    """Kills its worker process: every time, or only on the first attempt."""
    marker = Path(params["marker"])
    if params["mode"] == "always" or not marker.exists():
        marker.touch()
        os._exit(1)
    return {"record": {"value": params["value"]}}


def timed_cell(params: dict[str, Any]) -> dict[str, Any]:
    """Records when it started (the wall clock is the same in every process here)."""
    started = time.time()
    time.sleep(0.2)
    return {"record": {"value": params["value"], "started": started}}


def raising_cell(params: dict[str, Any]) -> dict[str, Any]:
    if params["value"] == 2:
        raise ValueError("value 2 is refused")
    return {"record": {"value": params["value"] * 10}}


@pytest.fixture(scope="module")
def client():
    with dask_client(workers=2) as client:
        yield client


def test_the_local_cluster_listens_on_loopback_only(client):
    pids = [os.getpid(), *client.run(os.getpid).values()]
    pids += [psutil.Process(pid).ppid() for pid in pids[1:]]  # the nannies
    listening = [c.laddr for pid in set(pids)
                 for c in psutil.Process(pid).net_connections(kind="inet") if c.status == "LISTEN"]
    assert listening and all(address.ip == "127.0.0.1" for address in listening)


def test_the_costliest_cells_start_first_and_the_cheapest_last(client):
    cells = [Cell({"value": v}) for v in (1, 5, 2, 4, 3)]
    results = run_grid(client, timed_cell, cells, cost=lambda cell: cell.params["value"])
    started = sorted(results.values(), key=lambda result: result.record["started"])
    values = [result.record["value"] for result in started]
    assert set(values[:2]) == {5, 4} and values[-1] == 1  # two workers start two at once


def test_workers_of_the_local_cluster_skip_dask_s_own_profiling(client):
    def settings() -> tuple[Any, ...]:
        import dask

        return (dask.config.get("distributed.worker.profile.enabled"),
                dask.config.get("distributed.admin.tick.interval"),
                os.environ.get("OPENBLAS_NUM_THREADS"), os.environ.get("OMP_NUM_THREADS"))

    assert set(client.run(settings).values()) == {(False, "500ms", "1", "1")}


def test_a_cell_that_raises_is_reported_and_the_grid_goes_on(client, tmp_path):
    cells = [Cell({"value": v}) for v in (1, 2, 3)]
    results = run_grid(client, raising_cell, cells, tmp_path)
    assert [results[c.key].record for c in cells] == [{"value": 10}, None, {"value": 30}]
    assert results[cells[1].key].error == "ValueError: value 2 is refused"
    assert cells[1].describe() == "value=2"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        f"{c.key}.npz" for c in (cells[0], cells[2]))  # a failed cell is not kept as done


def test_a_cell_whose_worker_dies_is_retried_then_reported(client, tmp_path):
    once = Cell({"marker": str(tmp_path / "once"), "mode": "once", "value": 1})
    always = Cell({"marker": str(tmp_path / "always"), "mode": "always", "value": 2})
    assert run_grid(client, dying_cell, [once])[once.key].record == {"value": 1}  # rerun
    assert "worker died 3 times" in run_grid(client, dying_cell, [always])[always.key].error
    # The cluster recovers: the next grid runs.
    assert run_grid(client, raising_cell, [Cell({"value": 5})])[Cell({"value": 5}).key].ok


def test_cells_already_done_are_read_back_not_run(client, tmp_path):
    cells = [Cell({"value": v}) for v in (1, 3)]
    write_cell(tmp_path, cells[0].key, {"value": 99}, {})
    (tmp_path / f"{cells[1].key}.npz").write_bytes(b"PK\x03\x04 half written")
    results = run_grid(client, raising_cell, cells, tmp_path)
    assert results[cells[0].key].reused and results[cells[0].key].record == {"value": 99}
    assert not results[cells[1].key].reused and results[cells[1].key].record == {"value": 30}
    assert read_cell(tmp_path / f"{cells[1].key}.npz") == ({"value": 30}, {})


def test_cells_of_other_code_are_run_again(client, tmp_path, monkeypatch):
    monkeypatch.setattr(fleet, "code_fingerprint", lambda: "an older version")
    older = Cell({"value": 1})
    write_cell(tmp_path, older.key, {"value": 99}, {})  # what that version left
    monkeypatch.undo()
    cell = Cell({"value": 1})
    assert cell.key != older.key
    result = run_grid(client, raising_cell, [cell], tmp_path)[cell.key]
    assert not result.reused and result.record == {"value": 10}


def test_the_source_digest_follows_names_and_contents(tmp_path):
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "a.py").write_text("x = 1\n")
    first = source_digest(tmp_path)
    assert source_digest(tmp_path) == first and len(first) == 16
    (tmp_path / "pkg" / "a.py").write_text("x = 2\n")
    changed = source_digest(tmp_path)
    (tmp_path / "pkg" / "a.py").rename(tmp_path / "pkg" / "b.py")
    renamed = source_digest(tmp_path)
    assert len({first, changed, renamed}) == 3
    (tmp_path / "notes.txt").write_text("not code")
    assert source_digest(tmp_path) == renamed


def test_an_unreachable_scheduler_is_one_line_and_quick(tmp_path, capsys):
    started = time.monotonic()
    code = main(["compare", "--tracks", "s_curve", "--speeds", "3", "--duration", "3",
                 "--scheduler", "tcp://127.0.0.1:9", "--out", str(tmp_path)])
    assert code == 2 and time.monotonic() - started < 15.0
    error = capsys.readouterr().err.strip().splitlines()[-1]
    assert "cannot reach the Dask scheduler tcp://127.0.0.1:9" in error
    with pytest.raises(FleetError, match="cannot reach"):
        with dask_client("tcp://127.0.0.1:9"):
            pass


def test_a_full_disk_is_a_clear_error_and_leaves_no_table(tmp_path, capsys, monkeypatch):
    def full(descriptor: int) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    out = tmp_path / "cmp"
    code = main(["compare", "--tracks", "s_curve", "--speeds", "3", "--duration", "3",
                 "--controllers", "mpc", "--out", str(out)])
    assert code == 2
    assert "the disk is full" in capsys.readouterr().err
    assert not (out / "compare.json").exists() and not (out / "compare.parquet").exists()
    assert list((out / "cells").iterdir()) == []  # no temporary file left behind
