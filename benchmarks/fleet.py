# SPDX-License-Identifier: Apache-2.0
"""Fleet-scale runs on Dask, measured: they depend on the machine and its load.

compare with 1 and 2 workers, tune with held-out rows, and replay-check of a directory of 200
bags. Not a test: prints (and writes) the measured numbers.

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


def cli(*arguments: str) -> tuple[float, subprocess.CompletedProcess]:
    """Run ``mpc-tracker`` in a fresh interpreter; its wall time (s) and result."""
    started = time.perf_counter()
    result = subprocess.run([sys.executable, "-m", "mpc_tracker", *arguments], cwd=REPO,
                            capture_output=True, text=True)
    return time.perf_counter() - started, result


def scaling(out: Path) -> dict:
    """The same plants grid with 1 and 2 local workers; identical records."""
    grid = ["compare", "--plants", "kinematic,ks,st", "--vehicles", "2",
            "--tracks", "s_curve,lane_change,circle", "--speeds", "4",
            "--noise", "0.02", "--delay", "0.1"]
    report: dict = {"cells": 27, "load_average_before": os.getloadavg()}
    records = {}
    for workers in (1, 2):
        target = out / f"compare_{workers}"
        shutil.rmtree(target, ignore_errors=True)
        seconds, result = cli(*grid, "--workers", str(workers), "--out", str(target))
        assert result.returncode == 0, result.stderr[-2000:]
        report[f"wall_s_{workers}_workers"] = round(seconds, 2)
        records[workers] = json.loads((target / "compare.json").read_text())
    report["identical"] = records[1] == records[2]
    report["speedup"] = round(report["wall_s_1_workers"] / report["wall_s_2_workers"], 2)
    report["load_average_after"] = os.getloadavg()
    return report


def tune(out: Path) -> dict:
    """12 trials for vehicle 2 on the ST plant; search and held-out objectives.

    Searched: lane_change and s_curve at 4 and 8 m/s; held out: circle (every speed) and 6 m/s.
    """
    target = out / "tune"
    shutil.rmtree(target, ignore_errors=True)
    params = out / "lateral4.yaml"  # the lateral limit the baselines were tuned with
    params.write_text("/**:\n  ros__parameters:\n    lateral_acceleration_limit: 4.0\n")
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
