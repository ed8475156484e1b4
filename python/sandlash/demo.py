"""The main job of ``make demo``: simulate paper-sim, run mkf, skf and kf, print the RMSE
of each state against the actual (noisy) and the clean trajectory."""

from __future__ import annotations

import argparse

from . import scenarios
from .estimators import METHODS, estimate
from .evaluate import rmse, rmse_table
from .simulate import simulate


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sandlash.demo", description=__doc__)
    parser.add_argument("--scenario", default="paper-sim", choices=scenarios.NAMES)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    sc = scenarios.get(args.scenario)
    traj = simulate(sc.system, sc.u, seed=args.seed, x0=sc.x0)
    names = [f"x1_{i + 1}" for i in range(sc.system.n1)] + [f"x2_{i + 1}" for i in range(sc.system.n2)]
    actual, clean = {}, {}
    for method in METHODS:
        est = estimate(sc.system, traj.u, traj.y, method, sc.prior_x0, sc.prior_P0)
        # k = 0 is the prior, not an estimate from data: leave it out
        actual[method] = rmse(est.x, traj.x, skip=1)
        clean[method] = rmse(est.x, traj.x_clean, skip=1)
    print(f"{sc.name}: {sc.description}")
    print(f"N = {sc.steps} steps, noise seed {args.seed}, RMSE over k = 1 .. N-1\n")
    print(rmse_table(actual, names, "RMSE against the actual (noisy) states"))
    print()
    print(rmse_table(clean, names, "RMSE against the clean (noise-free) states"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
