# SPDX-License-Identifier: Apache-2.0
"""Same problem in both trees? Then per-round medians, the median of rounds and new/old ratios.

python compare_runs.py runs/    (reads runs/*round*_old.json and the matching *_new.json)
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np


def flat(settings, prefix=""):
    """Nested settings as one level of dotted names."""
    out = {}
    if isinstance(settings, dict):
        for key, value in settings.items():
            out.update(flat(value, f"{prefix}{key}."))
    else:
        out[prefix[:-1]] = settings
    return out


def main() -> int:
    """Print each row's per-round medians, the median of the rounds and new / old."""
    folder = Path(sys.argv[1])
    olds = sorted(folder.glob("*round*_old.json"))
    news = sorted(folder.glob("*round*_new.json"))
    old_runs = [json.loads(p.read_text()) for p in olds]
    new_runs = [json.loads(p.read_text()) for p in news]
    old, new = old_runs[0], new_runs[0]
    print("# same problem?")
    for name in old["rows"]:
        a, b = np.array(old["commands"][name]), np.array(new["commands"][name])
        same_iterations = old["iterations"][name] == new["iterations"][name]
        so, sn = flat(old["settings"][name]), flat(new["settings"][name])
        differing = sorted(k for k in set(so) & set(sn) if so[k] != sn[k])
        only_new = sorted(set(sn) - set(so))
        print(f"{name}: max |command new - old| {np.abs(a - b).max():.3g} "
              f"(exactly equal: {np.array_equal(a, b)}), iterations equal: {same_iterations}, "
              f"settings differing {differing}, only in new {only_new}")
    dropped = {tuple(old["rows"][n]["values_dropped"]) for n in old["rows"]}
    dropped_new = {tuple(new["rows"][n]["values_dropped"]) for n in new["rows"]}
    print(f"names the old schema dropped (same in every row: {len(dropped) == 1}): "
          + "; ".join(next(iter(dropped))))
    print(f"names the new schema dropped: {sorted(dropped_new)}")
    for run in old_runs + new_runs:  # commands identical across rounds of one tree too
        for name in old["rows"]:
            ref = old if run in old_runs else new
            assert run["commands"][name] == ref["commands"][name], name
    print("\n# per-round medians of per-step time (ms), old | new, and new/old")
    summary = {}
    for name in old["rows"]:
        o = [r["rows"][name]["step_ms_median"] for r in old_runs]
        n = [r["rows"][name]["step_ms_median"] for r in new_runs]
        ratios = [b / a for a, b in zip(o, n, strict=True)]
        summary[name] = (o, n, ratios)
        print(f"{name:26s} old {' '.join(f'{x:.4f}' for x in o)} | new "
              f"{' '.join(f'{x:.4f}' for x in n)} | ratio {' '.join(f'{x:.3f}' for x in ratios)}")
    print("\n# median of rounds: old, new, new/old of medians, per-round ratio median [min, max]")
    for name, (o, n, ratios) in summary.items():
        print(f"{name:26s} {np.median(o):.4f} {np.median(n):.4f} "
              f"{np.median(n) / np.median(o):.3f}  {np.median(ratios):.3f} "
              f"[{min(ratios):.3f}, {max(ratios):.3f}]")
    print("\n# OSQP's own solve time, median of rounds (ms): old, new")
    for name in old["rows"]:
        o = [r["rows"][name]["osqp_solve_ms_median"] for r in old_runs]
        n = [r["rows"][name]["osqp_solve_ms_median"] for r in new_runs]
        print(f"{name:26s} {np.median(o):.4f} {np.median(n):.4f} {np.median(n) / np.median(o):.3f}")
    print("\n# load average (1 min) at start/end of each process")
    for label, runs in (("old", old_runs), ("new", new_runs)):
        print(label, " ".join(f"{r['loadavg_start'][0]:.2f}/{r['loadavg_end'][0]:.2f}"
                              for r in runs))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
