#!/bin/bash
# The controller step of two checkouts on the same recorded problems, interleaved: one process
# of each tree per round (in ORDER), ROUNDS rounds, each a fresh process timing PROBLEMS with
# PASSES passes (time_steps.py), then the summary (compare_runs.py).
#
#   OLD=/path/to/old/checkout NEW=/path/to/new/checkout PROBLEMS=problems.pkl \
#     benchmarks/across_commits/run_rounds.sh OUTDIR [ROUNDS] [PASSES] ["old new" | "new old"]
#
# PROBLEMS comes from record_problems.py; the repository's .venv is used unless VENV is set.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
out=${1:?usage: run_rounds.sh OUTDIR [ROUNDS] [PASSES] [ORDER]}; rounds=${2:-8}; passes=${3:-8}
order=${4:-"old new"}
: "${OLD:?set OLD to the old checkout}" "${NEW:?set NEW to the new checkout}"
: "${PROBLEMS:?set PROBLEMS to record_problems.py's pickle}"
mkdir -p "$out"
source "${VENV:-$here/../../.venv}/bin/activate"
for r in $(seq -w 1 "$rounds"); do
  for side in $order; do
    tree=$OLD; [ "$side" = new ] && tree=$NEW
    echo "round $r $side load $(cut -d' ' -f1-3 /proc/loadavg)" | tee -a "$out/load.log"
    PYTHONPATH=$tree python "$here/time_steps.py" "$PROBLEMS" "$out/round${r}_${side}.json" \
      "$passes"
  done
done
echo "end load $(cut -d' ' -f1-3 /proc/loadavg)" | tee -a "$out/load.log"
python "$here/compare_runs.py" "$out" | tee "$out/summary.txt"
