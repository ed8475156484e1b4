"""Why identify misses the truth on the paper-xaxis record (issue 10, item 9).

The record: ``sandlash simulate paper-xaxis --seed S`` (the paper's X-axis model, its
square-plus-sine input, 2000 samples, Q = 1e-4 I, R = 1e-3). Each experiment tests one
hypothesis and prints its figures (docs/identification.md, "When a record does not
determine the model", quotes them):

* excitation: how often the true backlash is on each side, how much of the input's
  power lies where L2's fast pole (-0.507) shows, and the Cramér-Rao bound (inverse
  Fisher information at the truth) on this record against a random binary input of the
  same length, range and noise;
* the profile likelihood of l2.A[1,0] (all other parameters and the noise refitted at
  each fixed value): how far a likelihood-ratio interval reaches against the 2-SE one;
* the criterion: where the simulation-error fit and the prediction-error fit go when
  started at the truth;
* smoothness: the unscented filter's -log L along l2.A[1,0] at fine steps (jumps
  stop a derivative-based optimiser and spoil finite-difference information);
* the starts: how the simulation error ranks seed 0's twelve starts, and which
  likelihood optimum each reaches;
* starts: ``identify`` with several seeds, what it returns or why it refuses.

    python examples/identification_diagnosis.py                  # record seed 1
    python examples/identification_diagnosis.py --record-seed 5 --identify-seeds 0,5
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

import sandlash
from sandlash import scenarios
from sandlash.identify import IdentificationError, Structure, identify, prediction_fit, simulation_fit
from sandlash.identify.batch import Record, default_P0
from sandlash.inputs import random_binary

ST = Structure(2, 2)


def zones(theta: np.ndarray, u: np.ndarray) -> tuple[int, int, int, int]:
    from sandlash.identify import _sides

    rising, falling = _sides(ST, theta, u)
    A11, B11, _, _, _ = ST.split(theta)
    x = np.zeros(2)
    o = np.empty(u.shape[0])
    for k in range(u.shape[0]):
        o[k] = x[0]
        x = A11 @ x + B11 * u[k]
    d = np.sign(np.diff(o))
    d = d[d != 0]
    return rising, falling, u.shape[0] - rising - falling, int(np.sum(d[1:] != d[:-1]))


def high_power(u: np.ndarray, above: float = np.pi / 2) -> float:
    """Fraction of the (mean-removed) input's power at frequencies above ``above`` rad/sample."""
    spec = np.abs(np.fft.rfft(u - u.mean())) ** 2
    w = np.linspace(0, np.pi, spec.shape[0])
    return float(spec[w > above].sum() / spec.sum())


def crlb(system: sandlash.SandwichSystem, u: np.ndarray, seed: int) -> tuple[np.ndarray, float, np.ndarray]:
    truth = ST.theta(system)
    y = sandlash.simulate(system, u, seed=seed).y[:, 0]
    res = prediction_fit(ST, Record(u, y), truth, (system.Q[0, 0], system.Q[2, 2], system.R[0, 0]),
                         max_iterations=0)
    k = ST.size
    cov = res.cov[:k, :k]
    info = np.linalg.inv(cov)
    scale = np.sqrt(np.diag(info))
    lam, vec = np.linalg.eigh(info / np.outer(scale, scale))
    return res.theta_se / np.abs(truth), float(lam[-1] / lam[0]), vec[:, 0]


def profile(rec: Record, start: np.ndarray, noise: tuple[float, float, float], index: int,
            values: np.ndarray) -> list[tuple[float, float, bool]]:
    """-log L with theta[index] held at each value, everything else refitted; each fit
    starts from the previous one (values are walked outwards from the start), with
    theta[index + 1] moved the other way so that their sum (which L2's slow pole near
    1 pins down) is kept: moving l2.A[1,0] alone would make L2 unstable."""
    free = np.ones(ST.size + 3, dtype=bool)
    free[index] = False
    out = []
    centre = start[index]
    for side in (values[values >= centre], values[values < centre][::-1]):
        th, nz = start.copy(), noise
        for value in side:
            th = th.copy()
            th[index + 1] -= value - th[index]
            th[index] = value
            try:
                r = prediction_fit(ST, rec, th, nz, free=free, max_iterations=80)
            except ValueError:
                break
            out.append((float(value), r.nll, r.converged))
            th, nz = r.theta, (r.q1, r.q2, r.r)
    return sorted(out)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--record-seed", type=int, default=1)
    parser.add_argument("--identify-seeds", default="0,5")
    parser.add_argument("--no-profile", action="store_true")
    args = parser.parse_args(argv)
    sc = scenarios.paper_xaxis()
    system, u = sc.system, sc.u
    truth = ST.theta(system)
    y = sandlash.simulate(system, u, seed=args.record_seed, x0=sc.x0).y[:, 0]
    rec = Record(u, y)
    N = u.shape[0]
    print(f"record: paper-xaxis, noise seed {args.record_seed}, N = {N}, Q = 1e-4 I, R = 1e-3\n")

    print("## excitation")
    rising, falling, memory, reversals = zones(truth, u)
    print(f"true backlash: rising {rising}, falling {falling}, memory {memory} samples; o reverses "
          f"{reversals} times")
    ub = random_binary(N, seed=3)
    for name, uu in (("square plus sine (the record)", u), ("random binary, same N and range", ub)):
        rel, cond, weakest = crlb(system, uu, args.record_seed)
        print(f"{name}: input power above pi/2 rad/sample {high_power(uu):.2%}; relative CRLB at the truth (%):")
        print("   " + "  ".join(f"{n} {100 * r:.1f}" for n, r in zip(ST.names, rel)))
        print(f"   condition of the scaled information {cond:.3g}; weakest direction "
              + " ".join(f"{n}:{c:+.2f}" for n, c in zip(ST.names, weakest) if abs(c) > 0.2))
    print()

    print("## the criterion, started at the truth")
    sim = simulation_fit(ST, rec, truth)
    print("simulation error from the truth: " + " ".join(f"{x:.4g}" for x in sim.theta) + f"  (cost {sim.cost:.4g})")
    t0 = time.perf_counter()
    pe = prediction_fit(ST, rec, truth, (1e-4, 1e-4, 1e-3))
    print(f"prediction error from the truth: converged {pe.converged} after {pe.iterations} iterations "
          f"({time.perf_counter() - t0:.1f} s), -log L {pe.nll:.2f}")
    print("   theta " + " ".join(f"{x:.4g}" for x in pe.theta))
    print("   se    " + " ".join(f"{x:.2g}" for x in pe.theta_se))
    z = (pe.theta - truth) / pe.theta_se
    print("   (theta - truth) / se " + " ".join(f"{x:+.2f}" for x in z))
    print()

    print("## smoothness of -log L along l2.A[1,0] around that optimum")
    from sandlash.identify.batch import _nll, _Predictor

    pred = _Predictor(ST, rec, np.zeros(4), default_P0(ST, rec))
    zopt = np.concatenate([pe.theta, np.log([pe.q1, pe.q2, pe.r])])
    i = ST.names.index("l2.A[1,0]")
    steps = np.arange(-200, 201) * 1e-6
    f = np.array([_nll(*pred(np.where(np.arange(zopt.size) == i, zopt + s, zopt))) for s in steps])
    # a smooth -log L has second differences that follow its curvature (about
    # constant over 4e-4); a jump of size J shows as a deviation of about J
    second = np.diff(f, 2)
    trend = np.median(second)
    dev = np.abs(second - trend)
    print(f"401 points 1e-6 apart: second differences {trend:.3g} (the curvature); their largest deviation from "
          f"that {dev.max():.3g}, {int(np.sum(dev > 1e-3))} deviations above 1e-3 (each a jump of -log L of "
          "about that size)")
    ses = []
    for h in (1e-7, 1e-6, 1e-5):
        other = prediction_fit(ST, rec, pe.theta, (pe.q1, pe.q2, pe.r), max_iterations=0, fd_step=h)
        ses.append(f"{other.theta_se[i]:.3g} (step {h:g})")
    print("the standard error of l2.A[1,0] there from central differences of relative step 1e-7, 1e-6, 1e-5: "
          + ", ".join(ses))
    print()

    if not args.no_profile:
        print("## profile likelihood of l2.A[1,0] (others and the noise refitted)")
        t0 = time.perf_counter()
        values = np.round(np.arange(-0.4, 0.95, 0.1), 3)
        prof = profile(rec, pe.theta, (pe.q1, pe.q2, pe.r), i, np.sort(np.append(values, pe.theta[i])))
        best = min(p[1] for p in prof)
        for value, nll, conv in prof:
            print(f"   l2.A[1,0] = {value:+.3f}: -log L - min = {nll - best:6.2f}{'' if conv else '  (not converged)'}")
        inside = [v for v, nll, _ in prof if nll - best <= 1.92]
        print(f"likelihood-ratio 95 % set (-log L within 1.92 of the least) spans {min(inside):+.2f} .. "
              f"{max(inside):+.2f}; the 2-SE interval of the fit from the truth "
              f"{pe.theta[i] - 2 * pe.theta_se[i]:+.2f} .. {pe.theta[i] + 2 * pe.theta_se[i]:+.2f} "
              f"({time.perf_counter() - t0:.0f} s)")
        print()

    print("## the starts of seed 0: their simulation-error rank and the likelihood each reaches")
    from sandlash.identify import _starts, simulate_output

    fits = []
    for th in _starts(ST, rec, 12, np.random.default_rng(0)):
        brief = simulation_fit(ST, rec, th, max_evaluations=40)
        s2 = float(np.var(simulate_output(ST, brief.theta, u) - y))
        try:
            p = prediction_fit(ST, rec, brief.theta, (0.01 * s2, 0.04 * s2, 0.1 * s2))
        except ValueError:
            continue
        fits.append((brief.cost, p.nll, p.theta[i]))
    for rank, (cost, nll, a10) in enumerate(sorted(fits), start=1):
        print(f"   simulation-error rank {rank:2d} (cost {cost:.3f}): -log L {nll:9.2f}, l2.A[1,0] {a10:+.3f}")
    print()

    print("## identify from seeded starts")
    for s in (int(x) for x in args.identify_seeds.split(",")):
        t0 = time.perf_counter()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                res = identify(u, y, (2, 2), dt=0.02, seed=s)
                line = (f"returned: -log L {res.nll:.2f}, l2.A[1,0] = {res.theta[i]:.4g} +/- {res.se[i]:.2g}, "
                        f"converged {res.converged}")
            except IdentificationError as exc:
                line = f"refused (status 3): {exc}"
        print(f"seed {s} ({time.perf_counter() - t0:.0f} s): {line}")
        for w in caught:
            print(f"   warning: {str(w.message)[:160]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
