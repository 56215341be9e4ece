# SPDX-License-Identifier: Apache-2.0
"""Re-record the golden bags in this directory with the project's own tools.

Each is ``mpc-tracker run --mode lockstep`` (the installed nodes as processes, with the
recorder) of a scenario; its ``bag/`` and the run's own ``metrics.json`` (computed from the
simulator's ground-truth log, not from the bag) are kept here. Run from the repository with
the package built and sourced (``source install/setup.bash``)::

    python test/data/make_golden_bags.py

The tests check that ``replay-check`` passes on these bags and that ``evaluate`` reproduces
the metrics. Re-record them when a change to the controller is meant to change its commands.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
GOLDEN = {  # name: (scenario, simulated seconds)
    "study3_lockstep": ("study3", 15.0),
    "figure_eight_lockstep": ("figure_eight", 15.0),
}


def main() -> int:
    """Record every golden bag; returns the exit code."""
    for name, (scenario, duration) in GOLDEN.items():
        with tempfile.TemporaryDirectory() as temporary:
            out = Path(temporary) / name
            subprocess.run(
                [sys.executable, "-m", "mpc_tracker", "run", "--scenario", scenario,
                 "--mode", "lockstep", "--duration", str(duration), "--out", str(out)],
                check=True,
            )
            target = HERE / name
            shutil.rmtree(target, ignore_errors=True)
            target.mkdir()
            shutil.copytree(out / "bag", target / "bag")
            shutil.copy(out / "metrics.json", target / "metrics.json")
        print(f"recorded {target}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
