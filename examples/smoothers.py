"""Filters against their smoothers: RMSE per state against the actual states, mean over
seeded runs, from k = 20 on (the first steps rest on the prior).

    python examples/smoothers.py [--runs 20]

skf and kf are smoothed by RTS along their zone sequence (sandlash.rts), pf and rbpf by
the fixed-lag ancestry smoother (sandlash.fixed_lag, lag 10).
"""

import argparse

import numpy as np

import sandlash
from sandlash.evaluate import rmse

SKIP = 20


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--lag", type=int, default=10)
    args = ap.parse_args()
    for name in ("paper-xaxis", "paper-sim"):
        sc = sandlash.scenarios.get(name)
        names = ["x1_1", "x1_2", "x2_1", "x2_2"]
        print(f"\n{name}: {args.runs} runs (noise seeds 1000 .. {999 + args.runs}), RMSE vs actual states, k >= {SKIP}\n")
        print("| filter | " + " | ".join(names) + " | smoother | " + " | ".join(names) + " |")
        print("|---" * 10 + "|")
        for method, kw in (("skf", {}), ("kf", {}), ("pf", {"particles": 500}), ("rbpf", {"particles": 100})):
            f_err, s_err = [], []
            for r in range(args.runs):
                tr = sandlash.simulate(sc.system, sc.u, seed=1000 + r, x0=sc.x0)
                opts = dict(kw, seed=r) if kw else {}
                est = sandlash.estimate(sc.system, tr.u, tr.y, method, x0=sc.prior_x0, P0=sc.prior_P0, **opts)
                if method in ("skf", "kf"):
                    sm = sandlash.rts(sc.system, tr.u, est)
                else:
                    sm = sandlash.fixed_lag(sc.system, tr.u, tr.y, method, args.lag, x0=sc.prior_x0, P0=sc.prior_P0, **opts)
                f_err.append(rmse(est.x, tr.x, skip=SKIP))
                s_err.append(rmse(sm.x, tr.x, skip=SKIP))
            a, b = np.mean(f_err, axis=0), np.mean(s_err, axis=0)
            label = method + (f":{kw['particles']}" if kw else "")
            print(f"| {label} | " + " | ".join(f"{v:.5f}" for v in a) + f" | {sm.method} | "
                  + " | ".join(f"{v:.5f}" for v in b) + " |")


if __name__ == "__main__":
    main()
