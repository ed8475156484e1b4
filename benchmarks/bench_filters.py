"""Time per step of sandlash's filters through the Python API, against filterpy.

Runs ``sandlash.estimate(..., method)`` on 10^6 steps of paper-sim and, in the same
run, filterpy's ``KalmanFilter`` predict/update loop on the same data (the linear
cascade model of the "kf" method, which is what filterpy can express), and prints ns
per step for both and their ratio. filterpy is installed by ``make bench`` only.

    python benchmarks/bench_filters.py [--steps N] [--filterpy-steps M] [--repeat R]

filterpy is timed on the first M steps (default: all N) and reported per step.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

import sandlash


def best_of(repeat: int, fn) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def filterpy_loop(system, u, y, x0, P0, steps: int) -> np.ndarray:
    from filterpy.kalman import KalmanFilter

    sm = system.switched_model()
    kf = KalmanFilter(dim_x=system.n, dim_z=system.p, dim_u=1)
    kf.F = sm.A_kf.copy()
    kf.B = sm.B.reshape(-1, 1).copy()
    kf.H = sm.C.copy()
    kf.Q = system.Q.copy()
    kf.R = system.R.copy()
    kf.x = x0.reshape(-1, 1).copy()
    kf.P = P0.copy()
    out = np.empty((steps, system.n))
    out[0] = x0
    for k in range(steps - 1):
        kf.predict(u=u[k])
        kf.update(y[k + 1])
        out[k + 1] = kf.x[:, 0]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=1_000_000)
    ap.add_argument("--filterpy-steps", type=int, default=None)
    ap.add_argument("--repeat", type=int, default=5, help="sandlash runs per method (best is reported)")
    args = ap.parse_args()
    N = args.steps
    M = args.filterpy_steps or N

    sc = sandlash.scenarios.paper_sim()
    u = 5.0 * np.sin(0.05 * np.arange(N))
    tr = sandlash.simulate(sc.system, u, seed=0, x0=sc.x0)
    print(f"paper-sim, N = {N} steps; {platform.processor() or platform.machine()}, "
          f"Python {platform.python_version()}, numpy {np.__version__}")

    results = {}
    for method in sandlash.PAPER_METHODS:
        dt = best_of(args.repeat, lambda: sandlash.estimate(sc.system, tr.u, tr.y, method, x0=sc.prior_x0, P0=sc.prior_P0))
        results[method] = dt / N * 1e9
        print(f"sandlash {method:<4} {results[method]:10.1f} ns/step   (best of {args.repeat}, whole estimate() call)")

    t0 = time.perf_counter()
    xf = filterpy_loop(sc.system, tr.u, tr.y, sc.prior_x0, sc.prior_P0, M)
    fp = (time.perf_counter() - t0) / M * 1e9
    print(f"filterpy KalmanFilter {fp:10.1f} ns/step   (one run of {M} steps, predict + update)")

    # the same estimates: filterpy's KF and sandlash's kf are the same filter
    ref = sandlash.estimate(sc.system, tr.u[:M], tr.y[:M], "kf", x0=sc.prior_x0, P0=sc.prior_P0)
    diff = float(np.max(np.abs(ref.x - xf)))
    print(f"check: max |x_kf(sandlash) - x(filterpy)| = {diff:.2e}")
    print()
    for method, ns in results.items():
        print(f"ratio filterpy / sandlash {method:<4}: {fp / ns:8.1f}x")


if __name__ == "__main__":
    main()
