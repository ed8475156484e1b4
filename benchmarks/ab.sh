#!/usr/bin/env bash
# Times the filters of two builds in the same session, alternated (rounds of base, new):
#   benchmarks/ab.sh /path/to/base-venv/bin/python [rounds]
# The base build is, e.g., a wheel of an earlier commit in its own venv:
#   git worktree add /tmp/base REV && python3 -m venv /tmp/base-venv &&
#   /tmp/base-venv/bin/pip install maturin filterpy && (cd /tmp/base && /tmp/base-venv/bin/maturin build --release -o w) &&
#   /tmp/base-venv/bin/pip install /tmp/base/w/*.whl
# Both run this tree's benchmark scripts; "new" is .venv (make bench installs filterpy there).
set -euo pipefail
cd "$(dirname "$0")/.."
base=${1:?usage: benchmarks/ab.sh BASE_PYTHON [ROUNDS]}
rounds=${2:-2}
for round in $(seq 1 "$rounds"); do
  for which in base new; do
    if [ "$which" = base ]; then py=$base; else py=.venv/bin/python; fi
    echo "=== round $round: $which ($("$py" -c 'import os, sandlash; print(os.path.dirname(sandlash.__file__))'))"
    "$py" benchmarks/bench_filters.py --steps 1000000 --filterpy-steps 100000 --repeat 5
    "$py" benchmarks/bench_estimators.py --steps 20000 --repeat 3
  done
done
