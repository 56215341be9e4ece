# SPDX-License-Identifier: Apache-2.0
"""Fleet-scale runs on Dask, measured: they depend on the machine and its load.

compare of the full plants grid with 1 and 2 workers (both orders, results identical cell by
cell), tune with held-out rows, and replay-check of a directory of 200 bags. Not a test: prints
(and writes) the measured numbers. Run it on a quiet machine: other load takes cores from the
2-worker run first.

    python benchmarks/fleet.py --out runs/fleet [--only scaling,tune,bags]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # mpc_tracker from this tree (cell files are read back)


def cli(*arguments: str) -> tuple[float, subprocess.CompletedProcess]:
    """Run ``mpc-tracker`` in a fresh interpreter; its wall time (s) and result."""
    started = time.perf_counter()
    result = subprocess.run([sys.executable, "-m", "mpc_tracker", *arguments], cwd=REPO,
                            capture_output=True, text=True)
    return time.perf_counter() - started, result


# The full plants grid of "On vehicles it was not built on": ST plants of vehicles 1-3 x 3 tracks
# x 3 speeds x 3 controllers = 81 cells (with the lateral limit the baselines were tuned with).
SCALING_GRID = ["compare", "--plants", "st", "--vehicles", "1,2,3",
                "--tracks", "lane_change,s_curve,circle", "--speeds", "4,8,12",
                "--noise", "0.02", "--delay", "0.1"]
SCALING_CELLS = 81


def scaling(out: Path) -> dict:
    """The full plants grid with 1 and 2 local workers, both orders (1, 2, then 2, 1).

    Each pair's ratio of wall times: of the whole command (a fresh interpreter: imports,
    cluster start, cells, figures, tables, cluster close) and of the command without its
    cluster start (as the command's last stderr line reports it). Every run's cells, records
    and arrays, and its compare.json and compare.parquet, must equal the first run's.
    """
    import numpy as np
    import pyarrow.parquet as pq

    from mpc_tracker.analysis.fleet import read_cell

    params = _lateral4(out)
    report: dict = {"cells": SCALING_CELLS, "command": " ".join(
        ["mpc-tracker", *SCALING_GRID, "--params", str(params), "--workers", "N"]), "pairs": []}
    reference = None
    identical = True
    for number, order in enumerate(((1, 2), (2, 1))):
        pair: dict = {"order": list(order), "load_average_before": os.getloadavg()}
        for workers in order:
            target = out / f"compare_{number}_{workers}"
            shutil.rmtree(target, ignore_errors=True)
            machine, ours = _machine_cpu_s(), _our_cpu_s()
            seconds, result = cli(*SCALING_GRID, "--params", str(params),
                                  "--workers", str(workers), "--out", str(target))
            ours, machine = _our_cpu_s() - ours, _machine_cpu_s() - machine
            assert result.returncode == 0, result.stderr[-2000:]
            timing = _timing(result.stderr)
            pair[f"{workers}_workers"] = {
                "wall_s": round(seconds, 2), **timing,
                "wall_without_cluster_start_s": round(seconds - timing["cluster start"], 2),
                # Cores the command got, and cores the rest of the machine used meanwhile.
                "cores_ours": round(ours / seconds, 2),
                "cores_others": round(max(machine - ours, 0.0) / seconds, 2)}
            cells = {path.name: read_cell(path) for path in (target / "cells").glob("*.npz")}
            tables = (json.loads((target / "compare.json").read_text()),
                      pq.read_table(target / "compare.parquet").to_pylist())
            assert len(cells) == SCALING_CELLS and len(tables[0]) == SCALING_CELLS
            if reference is None:
                reference = cells, tables
            else:
                identical &= tables == reference[1] and cells.keys() == reference[0].keys()
                identical &= all(_same_cell(cells[k], reference[0][k], np) for k in cells)
        pair["load_average_after"] = os.getloadavg()
        one, two = pair["1_workers"], pair["2_workers"]
        pair["speedup"] = round(one["wall_s"] / two["wall_s"], 2)
        pair["speedup_without_cluster_start"] = round(
            one["wall_without_cluster_start_s"] / two["wall_without_cluster_start_s"], 2)
        report["pairs"].append(pair)
        print(f"pair {order}: 1 worker {one['wall_s']:.1f} s, 2 workers {two['wall_s']:.1f} s, "
              f"x{pair['speedup']:.2f} (without cluster start x"
              f"{pair['speedup_without_cluster_start']:.2f}); load "
              f"{pair['load_average_before'][0]:.2f} -> {pair['load_average_after'][0]:.2f}; "
              f"cores used by the command {one['cores_ours']:.2f} and {two['cores_ours']:.2f}, "
              f"by others meanwhile {one['cores_others']:.2f} and {two['cores_others']:.2f}",
              flush=True)
    report["identical"] = identical
    print(f"cells, compare.json and compare.parquet identical in all 4 runs: {identical}")
    return report


def _our_cpu_s() -> float:
    """CPU seconds of this process's finished children and theirs (the command, its workers)."""
    import resource

    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _machine_cpu_s() -> float:
    """CPU seconds the whole machine has been busy since boot, every core (Linux)."""
    try:
        fields = Path("/proc/stat").read_text().splitlines()[0].split()[1:]
    except OSError:
        return float("nan")
    jiffies = [int(value) for value in fields]
    idle = jiffies[3] + jiffies[4]  # idle, iowait
    return (sum(jiffies[:8]) - idle) / os.sysconf("SC_CLK_TCK")


def _lateral4(out: Path) -> Path:
    """A parameter file with the lateral limit the baselines were tuned with (4 m/s^2)."""
    params = out / "lateral4.yaml"
    params.write_text("/**:\n  ros__parameters:\n    lateral_acceleration_limit: 4.0\n")
    return params


def _timing(stderr: str) -> dict[str, float]:
    """The command's last stderr line (``cluster start 2.1 s, cells 40.2 s, ...``), by part."""
    line = [line for line in stderr.splitlines() if line.startswith("cluster start")][-1]
    parts = [part.rsplit(" ", 2) for part in line.split(", ")]
    return {what: float(seconds) for what, seconds, _ in parts}


def _same_cell(one: tuple | None, other: tuple | None, np) -> bool:
    """Two cells' records and arrays are equal (arrays bit for bit)."""
    if one is None or other is None:
        return False
    return one[0] == other[0] and one[1].keys() == other[1].keys() and all(
        np.array_equal(one[1][name], other[1][name]) for name in one[1])


def tune(out: Path) -> dict:
    """12 trials for vehicle 2 on the ST plant; search and held-out objectives.

    Searched: lane_change and s_curve at 4 and 8 m/s; held out: circle (every speed) and 6 m/s.
    """
    target = out / "tune"
    shutil.rmtree(target, ignore_errors=True)
    params = _lateral4(out)
    seconds, result = cli("tune", "--vehicle", "2", "--plant", "st", "--params", str(params),
                          "--tracks", "lane_change,s_curve", "--speeds", "4,8",
                          "--holdout-tracks", "circle", "--holdout-speeds", "6",
                          "--trials", "12", "--seed", "0", "--out", str(target))
    assert result.returncode == 0, result.stderr[-2000:]
    objective = [line for line in result.stdout.splitlines() if line.startswith("objective")]
    return {"wall_s": round(seconds, 1), "objective": objective[0], "stdout": result.stdout}


def bags(out: Path, count: int = 200) -> dict:
    """``count`` bags through replay-check DIR with 1 and 2 workers.

    The bags are short simulate runs and copies of them; one is cut in half (corrupt).
    """
    tree = out / "bags"
    shutil.rmtree(tree, ignore_errors=True)
    sources = []
    for scenario in ("study1", "study2", "study3", "s_curve"):
        run = out / "bag_sources" / scenario
        if not (run / "bag").is_dir():
            _, result = cli("simulate", "--scenario", scenario, "--duration", "3",
                            "--out", str(run))
            assert result.returncode == 0, result.stderr[-2000:]
        sources.append(run / "bag")
    for number in range(count):
        shutil.copytree(sources[number % len(sources)], tree / f"robot_{number % 10}" /
                        f"run_{number:03d}")
    corrupt = next((tree / "robot_7" / "run_007").glob("*.mcap"))
    corrupt.write_bytes(corrupt.read_bytes()[: corrupt.stat().st_size // 2])
    report: dict = {"bags": count, "load_average_before": os.getloadavg()}
    for workers in (1, 2):
        seconds, result = cli("replay-check", str(tree), "--workers", str(workers))
        assert result.returncode == 1, result.stderr[-2000:]
        summary = result.stdout.strip().splitlines()[-1]
        report[f"{workers}_workers"] = {"wall_s": round(seconds, 1),
                                        "bags_per_s": round(count / seconds, 2),
                                        "summary": summary}
        report["corrupt_rows"] = [line for line in result.stdout.splitlines()
                                  if "| corrupt |" in line]
    report["load_average_after"] = os.getloadavg()
    return report


def main() -> int:
    """Run the chosen parts; write OUT/fleet.json."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=Path, default=REPO / "runs" / "fleet")
    parser.add_argument("--only", default="scaling,tune,bags")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    results = {}
    for name in args.only.split(","):
        results[name] = {"scaling": scaling, "tune": tune, "bags": bags}[name](args.out)
        print(json.dumps({name: results[name]}, indent=2, default=str), flush=True)
    (args.out / "fleet.json").write_text(json.dumps(results, indent=2, default=str) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
