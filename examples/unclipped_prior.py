"""What the prior clipping of ukf and pf saves: the paper's P0 = 1e6 I given to them
unclipped (prior_var_cap = 1e7) against the default cap of 1.0.

    python examples/unclipped_prior.py

For paper-sim and paper-xaxis and noise seeds 0, 1, 2: the ratio of each state's RMSE
over k = 1 .. N-1 (unclipped / clipped), the same over the second half of the record,
the largest |x1 error| unclipped (and clipped), and for the pf the effective sample
size after the first steps. The figures quoted in docs/estimators.md ("The methods").
"""

from __future__ import annotations

import numpy as np

import sandlash


def main() -> None:
    for name in ("paper_sim", "paper_xaxis"):
        sc = getattr(sandlash.scenarios, name)()
        N = len(sc.u)
        for seed in (0, 1, 2):
            traj = sandlash.simulate(sc.system, sc.u, x0=sc.x0, seed=seed)
            for method in ("ukf", "pf"):
                runs = {}
                for cap in (None, 1e7):
                    est = sandlash.estimate(sc.system, traj.u, traj.y, method, x0=sc.prior_x0, P0=sc.prior_P0,
                                            prior_var_cap=cap)
                    err = est.x - traj.x
                    runs[cap] = (np.sqrt((err[1:] ** 2).mean(0)), np.abs(err[1:, :2]).max(),
                                 np.sqrt((err[N // 2:] ** 2).mean(0)), est)
                line = (f"{name} N={N} seed {seed} {method}: RMSE ratio {np.round(runs[1e7][0] / runs[None][0], 1)} "
                        f"second half {np.round(runs[1e7][2] / runs[None][2], 2)} "
                        f"max |x1 error| {runs[1e7][1]:.3g} (clipped {runs[None][1]:.3g})")
                if method == "pf":
                    line += f" ess at k = 1..5 {np.round(runs[1e7][3].ess[1:6], 1)}"
                print(line)


if __name__ == "__main__":
    main()
