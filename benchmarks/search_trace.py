"""The evidence behind the search's two thresholds (docs/identification.md, the batch
pipeline, steps 2 and 3), on the record of ``bench_identify.py`` (5000 samples of the
random binary input, the X axis with Q = 1e-5 I, R = 1e-4):

* every brief simulation-error fit's cost after 5, 10 and 20 iterations and at its end
  (what ``ABANDON_AFTER`` = 10 rests on);
* every likelihood candidate's simulation cost and its -log L after the six scoring
  iterations of the ranking (what ``CANDIDATE_COST_RATIO`` = 4 rests on).

Both rules are switched off here (no fit abandoned, every distinct fit a candidate)
and every round runs, so that the trace shows what the rules would have dropped:

    python benchmarks/search_trace.py               # two rounds
    python benchmarks/search_trace.py --rounds 3

The last lines summarise: the least final cost, the costs at iteration 10 of the
fits that end within 1.5 times it and of the others, and the candidates above 4
times the least cost with the best -log L any of them reached.
"""

from __future__ import annotations

import argparse
import dataclasses
import warnings

import numpy as np

import sandlash
import sandlash.identify as ident
from sandlash import scenarios
from sandlash.identify import records
from sandlash.inputs import random_binary


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args(argv)
    base = scenarios.paper_xaxis().system
    system = dataclasses.replace(base, Q=1e-5 * np.eye(4), R=1e-4 * np.eye(1))
    u = random_binary(5000, seed=1)
    y = sandlash.simulate(system, u, seed=1).y[:, 0]

    brief: list[tuple[list[float], float]] = []  # (costs per iteration, final cost)
    candidates: list[tuple[float, float]] = []  # (simulation cost, -log L after the ranking's iterations)
    # each fit's cost on the whole record (a brief fit's from records_cost), keyed by
    # its parameters without d1 and d2: a candidate reaches the likelihood with its
    # band centred (records.centred), which moves d1 and d2 alone
    cost_of: dict[bytes, float] = {}
    b = ident.Structure(2, 2).backlash_slice.start
    keep = [i for i in range(ident.Structure(2, 2).size) if i not in (b, b + 2)]

    def key(theta) -> bytes:
        return np.round(np.asarray(theta, dtype=float)[keep], 12).tobytes()
    # (fit_records imports scipy's least_squares when it runs: its callback is traced
    # by wrapping scipy.optimize.least_squares around the brief fits)
    fit_records = records.fit_records

    def traced_fit(*a, **k):
        k["abandon_above"] = np.inf  # the abandon rule off
        trace: list[float] = []
        if k.get("max_evaluations") == 40:
            # watch every iteration with a ceiling never reached
            k["abandon_above"], k["abandon_after"] = 1e300, 1
            import scipy.optimize

            inner = scipy.optimize.least_squares

            def watching(*aa, **kk):
                cb = kk.get("callback")

                def both(intermediate_result):
                    trace.append(2.0 * float(intermediate_result.cost))
                    if cb is not None:
                        cb(intermediate_result)

                kk["callback"] = both
                return inner(*aa, **kk)

            scipy.optimize.least_squares = watching
            try:
                out = fit_records(*a, **k)
            finally:
                scipy.optimize.least_squares = inner
            brief.append((trace, out[0].cost))
        else:
            out = fit_records(*a, **k)
            cost_of[key(out[0].theta)] = out[0].cost  # (a refined fit: the whole record)
        return out

    records_cost = ident.records_cost

    def traced_cost(st, recs, theta, *a, **k):
        out = records_cost(st, recs, theta, *a, **k)
        cost_of[key(theta)] = out[0]
        return out

    prediction_fit = ident.prediction_fit

    def traced_prediction(st, recs, theta, *a, **k):
        out = prediction_fit(st, recs, theta, *a, **k)
        if k.get("max_iterations") == ident.SHORT_ITERATIONS:
            candidates.append((cost_of.get(key(theta), np.nan), out.nll))
        return out

    ident.fit_records, ident.prediction_fit, ident.records_cost = traced_fit, traced_prediction, traced_cost
    ident.CANDIDATE_COST_RATIO = np.inf
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = ident.identify(u, y, (2, 2), dt=base.dt, rounds=args.rounds, stop_early=False)
    finally:
        ident.fit_records, ident.prediction_fit, ident.records_cost = fit_records, prediction_fit, records_cost
    print("brief simulation fits (on the record's first BRIEF_SAMPLES samples): cost after 5, 10, 20 iterations, final")
    for trace, final in brief:
        marks = [f"{trace[i]:9.4g}" if i < len(trace) else "        -" for i in (4, 9, 19)]
        print("  " + " ".join(marks) + f"  {final:9.4g}")
    print("likelihood candidates: simulation cost (whole record), -log L after the ranking's scoring iterations")
    for c, nll in candidates:
        print(f"  {c:9.4g}  {nll:12.3f}")
    least = min(final for _, final in brief)
    good = [t[9] for t, final in brief if final <= 1.5 * least and len(t) > 9]
    bad = [t[9] for t, final in brief if final > 1.5 * least and len(t) > 9]
    print(f"least final cost {least:.5g}; at iteration 10 the fits that end within 1.5 times it: "
          f"{min(good) / least:.2f} .. {max(good) / least:.2f} times it; the others "
          f"{min(bad) / least:.1f} .. {max(bad) / least:.1f} times it")
    least_whole = min(cost_of.values())
    over = [nll for c, nll in candidates if c > 4.0 * least_whole]
    print(f"least cost on the whole record {least_whole:.5g}; candidates above 4 times it: {len(over)} of "
          f"{len(candidates)}, the best of them {min(over) - res.nll:.0f} above the result's -log L {res.nll:.3f}"
          if over else f"no candidate of {len(candidates)} above 4 times the least cost on the whole record")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
