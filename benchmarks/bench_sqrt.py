"""Time per step of mkf, skf, kf and ukf on paper-xaxis (whole estimate() call, best of
R), for the square-root covariance of issue 10 item 7. Run it with two builds in
alternation (base, new, base, new) and compare ratios within the run:

    for py in BASE_PYTHON .venv/bin/python BASE_PYTHON .venv/bin/python; do
        $py benchmarks/bench_sqrt.py --steps 200000 --repeat 5; done
"""

import argparse
import time

import numpy as np

import sandlash
from sandlash import scenarios

ap = argparse.ArgumentParser()
ap.add_argument("--steps", type=int, default=200_000)
ap.add_argument("--repeat", type=int, default=5)
a = ap.parse_args()
sc = scenarios.paper_xaxis()
tr = sandlash.simulate(sc.system, np.resize(sc.u, a.steps), seed=0, x0=sc.x0)
row = []
for m in ("mkf", "skf", "kf", "ukf"):
    best = np.inf
    for _ in range(a.repeat):
        t0 = time.perf_counter()
        sandlash.estimate(sc.system, tr.u, tr.y, m, x0=sc.prior_x0, P0=sc.prior_P0)
        best = min(best, time.perf_counter() - t0)
    row.append(f"{m} {1e9 * best / a.steps:7.1f} ns")
print(sandlash.__file__.split("/python/")[0], " | ".join(row))
