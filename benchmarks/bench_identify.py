"""Times the pieces of an identification (docs/identification.md), on one record of
the X axis (5000 samples of the random binary input, Q = 1e-5 I, R = 1e-4):

* the noise-free simulation the simulation-error fits call (``_core.clean_output``),
  against ``sandlash.simulate`` (noisy and clean twin, all signals) in the same run;
* one likelihood evaluation (a ukf run) of the prediction-error fit;
* one whole ``identify`` with its defaults.

    python benchmarks/bench_identify.py
"""

from __future__ import annotations

import dataclasses
import time
import warnings

import numpy as np

import sandlash
from sandlash import scenarios
from sandlash.identify import Structure, identify, simulate_output
from sandlash.identify.batch import Record, _Predictor, default_P0
from sandlash.inputs import random_binary


def best_of(fn, repeat: int = 5, number: int = 20) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t0) / number)
    return min(times)


def main() -> int:
    base = scenarios.paper_xaxis().system
    system = dataclasses.replace(base, Q=1e-5 * np.eye(4), R=1e-4 * np.eye(1))
    st = Structure(2, 2)
    theta = st.theta(base)
    N = 5000
    u = random_binary(N, seed=1)
    traj = sandlash.simulate(system, u, seed=1)
    rec = Record(u, traj.y[:, 0])
    t_clean = best_of(lambda: simulate_output(st, theta, u))
    t_sim = best_of(lambda: sandlash.simulate(system, u, seed=1))
    pred = _Predictor(st, rec, np.zeros(4), default_P0(st, rec))
    z = np.concatenate([theta, np.log([1e-5, 1e-5, 1e-4])])
    t_ukf = best_of(lambda: pred(z), number=5)
    print(f"N = {N} samples")
    print(f"simulate_output (core clean_output)      {t_clean * 1e3:8.3f} ms   {t_clean / N * 1e9:6.0f} ns/sample")
    print(f"sandlash.simulate (baseline, same run)   {t_sim * 1e3:8.3f} ms   ratio {t_sim / t_clean:.1f}x")
    print(f"one likelihood evaluation (ukf)          {t_ukf * 1e3:8.3f} ms   {t_ukf / N * 1e9:6.0f} ns/sample")
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = identify(u, traj.y[:, 0], (2, 2), dt=base.dt)
    print(f"identify (defaults, {res.starts} starts)           {time.perf_counter() - t0:8.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
