"""Time per step of every estimator through the Python API, one at a time.

    python benchmarks/bench_estimators.py [--scenario paper-xaxis] [--steps 20000]

Each method runs on the same simulated record (the scenario's input generated for
``--steps`` samples); the reference particle filter pf:20000 on the first 2000 steps
only. Best of ``--repeat`` whole ``estimate()`` calls divided by the number of steps;
one thread (``sandlash compare`` runs two and reports the same, less precisely).
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

import sandlash
from sandlash.compare import parse_methods


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="paper-xaxis")
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--methods", default="mkf,skf,kf,ukf,rbpf:100,rbpf:200,rbpf:500,pf:1000,pf:20000")
    args = ap.parse_args()
    sc = sandlash.scenarios.get(args.scenario)
    u = sc.input.generate(args.steps)
    tr = sandlash.simulate(sc.system, u, seed=0, x0=sc.x0)
    print(f"{sc.name}, {platform.machine()}, Python {platform.python_version()}; best of {args.repeat}")
    for spec in parse_methods(args.methods):
        n = min(args.steps, 2000) if (spec.particles or 0) >= 5000 else args.steps
        kw = {"particles": spec.particles} if spec.particles else {}
        best = float("inf")
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            sandlash.estimate(sc.system, tr.u[:n], tr.y[:n], spec.method, x0=sc.prior_x0, P0=sc.prior_P0, **kw)
            best = min(best, time.perf_counter() - t0)
        ns = best / n * 1e9
        shown = f"{ns / 1000:9.2f} µs" if ns >= 1000 else f"{ns:9.0f} ns"
        print(f"{spec.label:<10} {shown} per step   ({n} steps)")


if __name__ == "__main__":
    main()
