# SPDX-License-Identifier: Apache-2.0
"""compare, tune and bag directories on Dask: the same numbers as a sequential run, resumed
runs, a separate cluster through --scheduler, a directory of bags with a corrupt one."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from mpc_tracker.analysis import fleet
from mpc_tracker.cli import main
from mpc_tracker.commands import tune
from mpc_tracker.commands.compare import config_file, record, vehicle_key
from mpc_tracker.params import load_parameter_file, resolve
from mpc_tracker.sim.baselines import load_tuned, tuned_gains
from mpc_tracker.sim.experiment import run_track
from mpc_tracker.sim.plants import plant_options_from

REPO = Path(__file__).resolve().parents[1]
DATA = Path(__file__).resolve().parent / "data"
GRID = ["--plants", "kinematic,ks", "--vehicles", "2", "--tracks", "s_curve",
        "--speeds", "3", "--duration", "3", "--noise", "0.02", "--delay", "0.1"]


def sequential(plants: list[str]) -> list[dict]:
    """The grid of GRID run in this process, one run after another."""
    from mpc_tracker.commands.compare import vehicle_values

    tuned = load_tuned(config_file("baselines.yaml"))
    records = []
    for plant in plants:
        values = dict(vehicle_values(resolve({}), "2"), plant_model=plant)
        options = plant_options_from(values, gps_noise_std=0.02, actuation_delay=0.1, seed=0)
        for controller in ("mpc", "pure_pursuit", "stanley"):
            run = run_track("s_curve", values, controller, 3.0, options, 3.0,
                            baseline_gains=tuned_gains(tuned, controller, vehicle_key("2")))
            records.append(record(run, plant, "2"))
    return records


@pytest.fixture(scope="module")
def expected() -> list[dict]:
    return json.loads(json.dumps(sequential(["kinematic", "ks"])))


def test_compare_on_two_workers_equals_the_sequential_run_cell_by_cell(tmp_path, expected):
    out = tmp_path / "cmp"
    assert main(["compare", *GRID, "--workers", "2", "--out", str(out)]) == 0
    assert json.loads((out / "compare.json").read_text()) == expected
    table = pq.read_table(out / "compare.parquet").to_pylist()
    assert table == expected
    assert len(list((out / "cells").glob("*.npz"))) == 6


def test_an_interrupted_compare_resumes_with_the_cells_done(tmp_path, monkeypatch, expected):
    out = tmp_path / "cmp"
    original = fleet.write_cell
    calls = []

    def interrupt_at_the_third(*args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return original(*args, **kwargs)

    monkeypatch.setattr(fleet, "write_cell", interrupt_at_the_third)
    assert main(["compare", *GRID, "--out", str(out)]) == 130
    monkeypatch.setattr(fleet, "write_cell", original)
    kept = {p: p.stat().st_mtime_ns for p in (out / "cells").glob("*.npz")}
    assert len(kept) == 2 and not (out / "compare.json").exists()
    assert main(["compare", *GRID, "--out", str(out)]) == 0
    assert {p: p.stat().st_mtime_ns for p in kept} == kept  # read back, not run again
    assert json.loads((out / "compare.json").read_text()) == expected
    assert (out / "xy_s_curve.png").stat().st_size > 10000  # drawn with the cells read back


def scheduler_address(path: Path, timeout: float = 60.0) -> str:
    """The address the scheduler wrote to its scheduler file (once it is complete)."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            return json.loads(path.read_text())["address"]
        except (OSError, ValueError, KeyError):
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def test_a_cluster_of_separate_processes_gives_the_same_table(tmp_path, expected):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        filter(None, [str(REPO), os.environ.get("PYTHONPATH")])))
    dask = str(Path(sys.executable).parent / "dask")  # the venv's `dask` command
    scheduler_file = tmp_path / "scheduler.json"
    processes = [subprocess.Popen(
        [dask, "scheduler", "--host", "127.0.0.1", "--port", "0",
         "--dashboard-address", "127.0.0.1:0", "--scheduler-file", str(scheduler_file)],
        env=env, cwd=tmp_path,
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        address = scheduler_address(scheduler_file)
        assert address.startswith("tcp://127.0.0.1:")
        for _ in range(2):
            processes.append(subprocess.Popen(
                [dask, "worker", address, "--host",
                 "127.0.0.1", "--nthreads", "1", "--no-dashboard"], env=env, cwd=tmp_path,
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        out = tmp_path / "cmp"
        assert main(["compare", *GRID, "--scheduler", address, "--out", str(out)]) == 0
        assert json.loads((out / "compare.json").read_text()) == expected
    finally:
        for process in reversed(processes):
            process.terminate()
        for process in processes:
            process.wait(timeout=30)


def test_tune_writes_loadable_parameters_and_resumes_its_study(tmp_path, capsys, monkeypatch):
    out = tmp_path / "tune"
    arguments = ["tune", "--vehicle", "params", "--plant", "kinematic", "--tracks", "s_curve",
                 "--speeds", "3", "--holdout-speeds", "2", "--duration", "3", "--batch", "2",
                 "--out", str(out)]
    assert main([*arguments, "--trials", "3"]) == 0
    tuned = load_parameter_file(out / "tuned_params.yaml", "controller")
    assert {"state_weights", "horizon_steps", "measurement_filter_time",
            "lateral_jerk_weight"} <= set(tuned)
    rows = pq.read_table(out / "rows.parquet").to_pylist()
    assert [(r["set"], r["speed"]) for r in rows] == [("search", 3.0), ("held-out", 2.0)]
    assert rows[0]["tuned_score"] <= rows[0]["default_score"]  # trial 0 is the default
    report = (out / "report.md").read_text()
    assert "| held-out | s_curve | 2 |" in report and (out / "history.png").is_file()
    assert main([*arguments, "--trials", "4"]) == 0  # resumed: one more trial
    trials = pq.read_table(out / "trials.parquet").to_pylist()
    assert [t["number"] for t in trials] == [0, 1, 2, 3]
    assert all(t["state"] == "COMPLETE" for t in trials)
    capsys.readouterr()
    with monkeypatch.context() as patch:  # a study of other code is refused, not resumed
        patch.setattr(tune, "code_fingerprint", lambda: "an older version")
        assert main([*arguments, "--trials", "5"]) == 2
    assert "study of another setup" in capsys.readouterr().err
    assert len(pq.read_table(out / "trials.parquet")) == 4  # left as it was
    assert main(["tune", "--tracks", "oval", "--out", str(out)]) == 2
    assert "unknown track 'oval'" in capsys.readouterr().err
    space = tmp_path / "space.yaml"
    space.write_text("search: [{name: h, parameter: horizon_steps, low: 30, high: 40, "
                     "type: int}]\n")
    assert main(["tune", "--space", str(space), "--out", str(tmp_path / "t")]) == 2
    assert "h: the value as given, 20, is outside [30, 40]" in capsys.readouterr().err
    space.write_text("search: [{name: w, parameter: state_weights, low: 1, high: 2}]\n")
    assert main(["tune", "--space", str(space), "--out", str(tmp_path / "t")]) == 2
    assert "elements [] do not fit state_weights" in capsys.readouterr().err


def test_replay_check_and_evaluate_a_directory_of_bags(tmp_path, capsys):
    tree = tmp_path / "bags"
    shutil.copytree(DATA / "study3_lockstep" / "bag", tree / "a" / "run1")
    shutil.copytree(DATA / "figure_eight_lockstep" / "bag", tree / "b" / "c" / "run2")
    broken = tree / "b" / "broken"
    shutil.copytree(DATA / "study3_lockstep" / "bag", broken)
    mcap = next(broken.glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    table = tmp_path / "summary.parquet"
    assert main(["replay-check", str(tree), "--table", str(table)]) == 1
    out = capsys.readouterr().out
    assert "| a/run1 | ok | 150 | 150 |" in out and "| b/broken | corrupt |" in out
    assert "3 bags: " in out and "1 corrupt" in out
    rows = pq.read_table(table).to_pylist()
    assert [r["status"] for r in rows] == ["ok", "corrupt", "ok"]
    assert max(r["largest"] for r in rows if r["status"] == "ok") < 1e-6
    assert main(["evaluate", str(tree), "--json", str(tmp_path / "m.json")]) == 1
    metrics = json.loads((tmp_path / "m.json").read_text())
    assert [m["status"] for m in metrics] == ["ok", "corrupt", "ok"]
    assert metrics[2]["cross_track_rms_m"] < 0.01
    shutil.rmtree(broken)
    assert main(["replay-check", str(tree)]) == 0
    (tmp_path / "empty").mkdir()
    assert main(["replay-check", str(tmp_path / "empty")]) == 2  # no bags: today's error
