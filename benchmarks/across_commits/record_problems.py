# SPDX-License-Identifier: Apache-2.0
"""Record the control problems benchmarks/speed.py times, once, to a pickle both trees can read.

Run with the tree whose speed.py builds the rows (one with ACTUATED_CONSTANTS, 8222305 or
later), e.g. from the repository with a worktree NEW of the newer commit:

    source .venv/bin/activate
    PYTHONPATH=NEW python benchmarks/across_commits/record_problems.py \
        NEW/benchmarks/speed.py problems.pkl

The pickle holds plain dicts of numpy arrays / floats / None (no mpc_tracker classes), and the
parameter values of each row, so a tree with other classes can replay them.
"""

from __future__ import annotations

import importlib.util
import pickle
import sys
from pathlib import Path

import numpy as np


def load_speed(path: Path):
    """benchmarks/speed.py of the given tree, as a module."""
    spec = importlib.util.spec_from_file_location("speed_bench", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["speed_bench"] = module
    spec.loader.exec_module(module)
    return module


def plain(problem) -> dict:
    """A recorded problem as plain arrays, readable by a tree with other classes."""
    def arr(x):
        return None if x is None else np.array(x, dtype=float)
    return {"state": arr(problem.state), "reference_states": arr(problem.reference_states),
            "reference_inputs": arr(problem.reference_inputs),
            "previous_command": arr(problem.previous_command),
            "elapsed": problem.elapsed, "disturbance": arr(problem.disturbance)}


def main() -> int:
    """Record every row of the bench once and pickle it."""
    speed = load_speed(Path(sys.argv[1]))
    out = Path(sys.argv[2])
    from mpc_tracker.commands.common import load_values
    from mpc_tracker.control.mpc import MpcSettings

    values = load_values(None)  # the study's default robot parameters
    options = speed.BenchmarkOptions()  # speed.py's full options: 60 s per horizon, 20 s actuated
    rows = {}
    for horizon in options.horizons:
        _, problems, commands = speed.record_problems(values, horizon, options.duration)
        rows[f"study3_N{horizon}"] = {
            "values": dict(values, horizon_steps=horizon),
            "problems": [plain(p) for p in problems], "closed_loop_commands": commands}
    run_values, recorded, commands = speed.record_vehicle_problems(values,
                                                                   options.actuated_duration)
    for name, overrides in speed.ACTUATED_VARIANTS.items():
        variant_values = dict(run_values, **overrides)
        settings = MpcSettings.from_parameters(variant_values)
        problems = speed.variant_problems(settings, recorded)
        rows[f"actuated_N{speed.ACTUATED_HORIZON}_{name}"] = {
            "values": variant_values, "problems": [plain(p) for p in problems],
            "closed_loop_commands": commands if name == "vehicle" else None}
    for name, row in rows.items():
        print(f"{name}: {len(row['problems'])} problems, state size "
              f"{row['problems'][0]['state'].size}")
    out.write_bytes(pickle.dumps(rows))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
