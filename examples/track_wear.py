"""Tracking a growing backlash on the paper's X axis: how closely, how late, and when
the alarm comes.

    python examples/track_wear.py [--seeds 10] [--drifts 2e-5,5e-5,1e-4,2e-4,5e-4] [--plot docs/figures/tracking/gap.png]

The wear scenario (issue 5): paper-xaxis (sandlash.scenarios.paper_xaxis()) with its
square-plus-sine input, N = 20000 steps (400 s), d1 growing linearly from 0.11 to
0.20 over the run (np.linspace(0.11, 0.20, N)), d2 fixed at its nominal 0.1486, the
tracker started from the nominal d1 = 0.1119, d2 = 0.1486 and the scenario's prior for
x. Two noise levels: Q = 1e-5 I, R = 1e-4 (the issue's) and Q = 1e-4 I, R = 1e-3.
Noise seeds 0 .. seeds-1 (sandlash.simulate_wear).

Printed per run, at the default drift (sandlash.track.DEFAULT_DRIFT): the largest
relative error of d1 from step 1000 on, the first step after which it stays within
10 %, the largest error of d2 (and with --track-m2 of m2) from step 1000 on, the RMS of the normalised gap error
(gap - true gap) / gap_std from step 1000 on (about 1 for a consistent tracker), the
true step at which the gap d1 + d2 crosses the alarm width (0.30 by default) and the
alarm step of sandlash.first_alarm (lower 2-sigma bound above the width). Then the
same summarised over the seeds for every drift of --drifts: the tradeoff between lag
and noise.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

import sandlash
from sandlash import plots
from sandlash.track import DEFAULT_DRIFT, first_alarm, simulate_wear, track

N = 20000
LAG = 1000
LEVELS = ((1e-5, 1e-4), (1e-4, 1e-3))
D2 = 0.1486
START = (0.1119, 0.1486)


def wear_system(Q: float, R: float) -> sandlash.SandwichSystem:
    return dataclasses.replace(sandlash.scenarios.paper_xaxis().system, Q=Q, R=R)


def true_d1(steps: int = N) -> np.ndarray:
    return np.linspace(0.11, 0.20, steps)


def measure(res, d1: np.ndarray, width: float, sigmas: float, m2: float) -> dict:
    err = np.abs(res.d1 - d1) / d1
    outside = np.flatnonzero(err > 0.10)
    gap = d1 + D2
    z = (res.gap - gap) / res.gap_std
    crossed = np.flatnonzero(gap > width)
    return {
        "max_rel": float(err[LAG:].max()),
        "settle": int(outside[-1] + 1) if outside.size else 0,
        "d2_err": float(np.abs(res.d2 - D2)[LAG:].max()),
        "m2_err": float(np.abs(res.m2 - m2)[LAG:].max()),
        "z_rms": float(np.sqrt(np.mean(z[LAG:] ** 2))),
        "cross": int(crossed[0]) if crossed.size else None,
        "alarm": first_alarm(res, width, sigmas),
    }


def fmt_step(k) -> str:
    return "none" if k is None else str(k)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=10, help="noise seeds 0 .. SEEDS-1 (default 10)")
    ap.add_argument("--drifts", default="2e-5,5e-5,1e-4,2e-4,5e-4",
                    help="random-walk stds per step to compare (default 2e-5,5e-5,1e-4,2e-4,5e-4)")
    ap.add_argument("--width", type=float, default=0.30, help="alarm width of the gap (default 0.30)")
    ap.add_argument("--sigmas", type=float, default=2.0, help="alarm bound, standard deviations (default 2)")
    ap.add_argument("--track-m2", action="store_true", help="also track m2")
    ap.add_argument("--plot", help="draw seed 0 at the first noise level, default drift, to this PNG")
    args = ap.parse_args()
    drifts = [float(s) for s in args.drifts.split(",")]
    sc = sandlash.scenarios.paper_xaxis()
    u = sandlash.scenarios.XAXIS_INPUT.generate(N)
    d1 = true_d1()
    print(f"paper-xaxis, N = {N}, d1 0.11 -> 0.20 linearly, d2 = {D2}; tracker from d1 = {START[0]}, "
          f"d2 = {START[1]}; alarm width {args.width}, {args.sigmas:g} sigma; track_m2 = {args.track_m2}; "
          f"seeds 0 .. {args.seeds - 1}")
    for Q, R in LEVELS:
        system = wear_system(Q, R)
        records = [simulate_wear(system, u, d1=d1, d2=D2, seed=s, x0=sc.x0) for s in range(args.seeds)]
        print(f"\n### Q = {Q:g} I, R = {R:g}: every seed at the default drift {DEFAULT_DRIFT:g}\n")
        m2_head = " max abs. error of m2, k >= 1000 |" if args.track_m2 else ""
        print("| seed | max rel. error of d1, k >= 1000 | within 10 % from step | max abs. error of d2, k >= 1000 |"
              + m2_head + " RMS of (gap error / gap_std), k >= 1000 | true crossing | alarm | alarm - crossing |")
        print("|---" * (9 if args.track_m2 else 8) + "|")
        summary = {}
        for drift in sorted(set(drifts + [DEFAULT_DRIFT])):
            rows = []
            t_track = 0.0
            for s, tr in enumerate(records):
                t0 = time.perf_counter()
                res = track(system, tr.u, tr.y, drift=drift, track_m2=args.track_m2, x0=sc.prior_x0,
                            P0=sc.prior_P0, d0=START)
                t_track += time.perf_counter() - t0
                m = measure(res, d1, args.width, args.sigmas, system.backlash.m2)
                rows.append(m)
                if drift == DEFAULT_DRIFT:
                    delay = "" if m["alarm"] is None or m["cross"] is None else str(m["alarm"] - m["cross"])
                    m2_cell = f" {m['m2_err']:.4f} |" if args.track_m2 else ""
                    print(f"| {s} | {m['max_rel']:.4f} | {m['settle']} | {m['d2_err']:.4f} |{m2_cell} {m['z_rms']:.2f} | "
                          f"{fmt_step(m['cross'])} | {fmt_step(m['alarm'])} | {delay} |")
                    if args.plot and s == 0 and (Q, R) == LEVELS[0]:
                        alarm = m["alarm"]
                        fig = plots.track_figure(res, width=args.width, alarm=alarm, truth=d1 + D2,
                                                 title=f"paper-xaxis wear: d1 0.11 -> 0.20, Q = {Q:g} I, "
                                                       f"R = {R:g}, seed 0, drift {drift:g} per step")
                        plots.save_figure(fig, args.plot, clear=True)
            summary[drift] = (rows, t_track / (len(records) * N))
        print(f"\n### Q = {Q:g} I, R = {R:g}: the drift tradeoff over {args.seeds} seeds\n")
        print("| drift per step | worst max rel. error of d1, k >= 1000 | latest step into 10 % | worst d2 error "
              "| median RMS of gap error / gap_std | early alarms | median alarm - crossing | latest alarm - crossing "
              "| µs per step |")
        print("|---|---|---|---|---|---|---|---|---|")
        for drift, (rows, per_step) in summary.items():
            delays = [r["alarm"] - r["cross"] for r in rows if r["alarm"] is not None and r["cross"] is not None]
            early = sum(1 for r in rows if r["alarm"] is not None and r["cross"] is not None and r["alarm"] < r["cross"])
            missed = sum(1 for r in rows if r["alarm"] is None)
            med = f"{int(np.median(delays))}" if delays else "n/a"
            late = f"{max(delays)}" if delays else "n/a"
            if missed:
                late += f" ({missed} never)"
            mark = " (default)" if drift == DEFAULT_DRIFT else ""
            print(f"| {drift:g}{mark} | {max(r['max_rel'] for r in rows):.4f} | {max(r['settle'] for r in rows)} | "
                  f"{max(r['d2_err'] for r in rows):.4f} | {np.median([r['z_rms'] for r in rows]):.2f} | "
                  f"{early} of {len(rows)} | {med} | {late} | {per_step * 1e6:.1f} |")
    if args.plot:
        print(f"\nwrote {args.plot}")


if __name__ == "__main__":
    main()
