"""How far the recursive pseudo-linear least squares gets, for docs/identification.md.

The paper's X axis, N = 5000 samples of a random binary input; the recursion
(`sandlash.identify.recursive_pls`, default settings: 6 passes, p0 = 1, forgetting
0.999) started from the true parameters perturbed by a uniform factor 1 +- delta per
parameter (10 seeded starts per delta, unstable starts skipped), and from the seeded
ARX-based starts that `identify` uses. Reported: how many end within 1e-6 (relative,
every parameter) of the truth, and the median of the largest relative error.

    python examples/recursive_study.py
"""

from __future__ import annotations

import dataclasses

import numpy as np

import sandlash
from sandlash import scenarios
from sandlash.identify import Structure, recursive_pls
from sandlash.identify import _starts as seeded_starts
from sandlash.identify.batch import Record, check_stable
from sandlash.inputs import random_binary

ST = Structure(2, 2)


def starts(truth: np.ndarray, delta: float, count: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < count:
        th = truth * (1 + delta * rng.uniform(-1, 1, truth.shape))
        try:
            check_stable(ST, th)
        except ValueError:
            continue
        out.append(th)
    return out


def main() -> int:
    base = scenarios.paper_xaxis().system
    truth = ST.theta(base)
    N = 5000
    u = random_binary(N, seed=1)
    print("| data | start | converged to 1e-6 | median largest rel. error |")
    print("|---|---|---|---|")
    for label, Q, R in (("noise-free", 0.0, 0.0), ("Q = 1e-5 I, R = 1e-4", 1e-5, 1e-4),
                        ("Q = 1e-4 I, R = 1e-3", 1e-4, 1e-3)):
        system = dataclasses.replace(base, Q=Q * np.eye(4), R=max(R, 1e-12) * np.eye(1))
        traj = sandlash.simulate(system, u, seed=7)
        y = traj.y_clean[:, 0] if Q == 0 else traj.y[:, 0]
        groups = [(f"truth x (1 +- {d:g})", starts(truth, d, 10, 11)) for d in (0.1, 0.3)]
        groups.append(("12 seeded ARX starts of identify", seeded_starts(ST, Record(u, y), 12,
                                                                          np.random.default_rng(0))))
        for name, group in groups:
            errs = []
            for th0 in group:
                res = recursive_pls(ST, u, y, th0)
                err = np.max(np.abs(res.theta - truth) / np.abs(truth))
                errs.append(err if np.isfinite(err) else np.inf)
            errs = np.array(errs)
            print(f"| {label} | {name} | {(errs < 1e-6).sum()}/{len(errs)} | {np.median(errs):.2g} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
