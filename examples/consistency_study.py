"""When does a filter's covariance understate its error, and does its own innovation
check say so? (issue 10 item 8)

    python examples/consistency_study.py [--seeds 5]

For each case and method: the mean NEES from step min(1000, N / 5) on against the truth (n = 4
for an honest filter; the filter cannot compute it), the RMSE and the mean reported std
of x2_1 over the same steps, and what the filter's own windowed NIS check
(`Estimate.consistency`, no truth) says: mean NIS / p and the verdict, over noise
seeds 0 .. seeds-1 (the verdict column counts the records flagged overconfident).

Cases: paper-xaxis held at u = 1 for 20 000 steps (the backlash sits in its memory
zone after the first steps; the issue's case), paper-xaxis and paper-sim with their
own inputs. Particle filters: rbpf with 200 particles.
"""

from __future__ import annotations

import argparse

import numpy as np

import sandlash
from sandlash import evaluate as ev

METHODS = ("mkf", "skf", "kf", "ukf", "rbpf")


def cases():
    xa = sandlash.scenarios.paper_xaxis()
    yield "paper-xaxis, u = 1, 20 000 steps", xa, np.ones(20000)
    yield "paper-xaxis, its input", xa, xa.u
    sim = sandlash.scenarios.paper_sim()
    yield "paper-sim, its input", sim, sim.u


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    args = parser.parse_args()
    print("| case | method | mean NEES (n = 4) | RMSE x2_1 | mean std x2_1 | mean NIS / p | flagged overconfident |")
    print("|---|---|---|---|---|---|---|")
    for name, sc, u in cases():
        skip = min(1000, len(u) // 5)
        for method in METHODS:
            nees, rmse, std, ratio, flagged = [], [], [], [], 0
            for seed in range(args.seeds):
                traj = sandlash.simulate(sc.system, u, seed=seed, x0=sc.x0)
                est = sandlash.estimate(sc.system, traj.u, traj.y, method, x0=sc.prior_x0, P0=sc.prior_P0)
                nees.append(np.nanmean(ev.nees(est, traj.x)[skip:]))
                rmse.append(ev.rmse(est.x, traj.x, skip)[2])
                std.append(np.mean(est.std[skip:, 2]))
                ratio.append(est.consistency.ratio)
                flagged += est.consistency.verdict == "overconfident"
            f = ev.format_sig
            print(f"| {name} | {method} | {f(np.mean(nees), 3)} | {f(np.mean(rmse), 3)} | {f(np.mean(std), 3)} "
                  f"| {f(np.mean(ratio), 3)} | {flagged} of {args.seeds} |")


if __name__ == "__main__":
    main()
