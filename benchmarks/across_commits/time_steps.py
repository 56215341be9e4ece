# SPDX-License-Identifier: Apache-2.0
"""Time LtvMpc.solve per step on recorded problems, with whichever mpc_tracker PYTHONPATH gives.

Uses only names both trees have (params.resolve, params.SCHEMA_BY_NAME,
control.mpc.LtvMpc / MpcSettings.from_parameters, MpcResult.command / .solve_time_s /
.iterations). Each row: its values resolved by this tree's schema (names it does not know
or refuses are dropped and listed), one untimed pass (its commands kept for the
cross-tree check), then ``passes`` timed passes interleaved across rows, a fresh controller
each pass.

    PYTHONPATH=<tree> python time_steps.py problems.pkl out.json [passes]
    (env ROWS=name,name: only those rows; CLOCK=thread: time.thread_time per step)
"""

from __future__ import annotations

import dataclasses
import json
import os
import pickle
import sys
import time
from pathlib import Path

import numpy as np

import mpc_tracker
from mpc_tracker.control.mpc import LtvMpc, MpcSettings
from mpc_tracker.params import SCHEMA_BY_NAME, resolve


def jsonable(value):
    """``value`` with dataclasses and arrays as JSON types."""
    if dataclasses.is_dataclass(value):
        return {f.name: jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, (tuple, list, np.ndarray)):
        return [jsonable(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return float(value)
    return value


def solve(controller: LtvMpc, p: dict):
    """One recorded problem solved by this tree's controller."""
    return controller.solve(p["state"], p["reference_states"], p["reference_inputs"],
                            p["previous_command"], p["elapsed"], p["disturbance"])


def main() -> int:
    """Time every row's problems, passes interleaved; write the JSON."""
    rows = pickle.loads(Path(sys.argv[1]).read_bytes())
    if os.environ.get("ROWS"):  # optional: only these rows (comma-separated names)
        rows = {name: rows[name] for name in os.environ["ROWS"].split(",")}
    # optional CLOCK=thread: CPU time of this thread (time.thread_time) instead of wall time
    clock = time.thread_time if os.environ.get("CLOCK") == "thread" else time.perf_counter
    out = Path(sys.argv[2])
    passes = int(sys.argv[3]) if len(sys.argv) > 3 else 8
    load_start = os.getloadavg()
    settings, dropped, report = {}, {}, {}
    for name, row in rows.items():
        known, dropped[name] = {}, []
        for key, value in row["values"].items():  # each name this schema knows and accepts
            try:
                if key not in SCHEMA_BY_NAME:
                    raise ValueError("unknown")
                resolve({key: value})
                known[key] = value
            except ValueError as error:
                dropped[name].append(f"{key}: {str(error)[:60]}")
        settings[name] = MpcSettings.from_parameters(resolve(known))
    # Untimed pass: commands for the cross-tree check, and the warm-up.
    commands, iterations = {}, {}
    for name, row in rows.items():
        controller = LtvMpc(settings[name])
        results = [solve(controller, p) for p in row["problems"]]
        commands[name] = [r.command.tolist() for r in results]
        iterations[name] = [int(r.iterations) for r in results]
        closed = row["closed_loop_commands"]
        report[name] = {"steps": len(results),
                        "statuses": sorted({str(r.status) for r in results}),
                        "matches_recording": None if closed is None else
                        float(np.abs(np.array(commands[name]) - np.asarray(closed)).max())}
    step_s = {name: [] for name in rows}
    osqp_s = {name: [] for name in rows}
    pass_medians = {name: [] for name in rows}
    for _ in range(passes):
        for name, row in rows.items():
            controller = LtvMpc(settings[name])
            this_pass = []
            for p in row["problems"]:
                started = clock()
                result = solve(controller, p)
                this_pass.append(clock() - started)
                osqp_s[name].append(result.solve_time_s)
            step_s[name] += this_pass
            pass_medians[name].append(1e3 * float(np.median(this_pass)))
    for name in rows:
        report[name].update({
            "step_ms_median": 1e3 * float(np.median(step_s[name])),
            "step_ms_p90": 1e3 * float(np.percentile(step_s[name], 90)),
            "osqp_solve_ms_median": 1e3 * float(np.median(osqp_s[name])),
            "pass_medians_ms": pass_medians[name],
            "iterations_median": float(np.median(iterations[name])),
            "values_dropped": dropped[name],
        })
    document = {"tree": str(Path(mpc_tracker.__file__).resolve().parent.parent),
                "clock": clock.__name__,
                "passes": passes, "loadavg_start": load_start, "loadavg_end": os.getloadavg(),
                "rows": report, "commands": commands, "iterations": iterations,
                "settings": {n: jsonable(s) for n, s in settings.items()}}
    out.write_text(json.dumps(document) + "\n")
    print(f"{document['tree']}: " + ", ".join(
        f"{n} {r['step_ms_median']:.4f}" for n, r in report.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
