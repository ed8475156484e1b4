"""A snapshot of every method's output on paper-sim and paper-xaxis, and a comparison of
two snapshots, to check that a change of the code changes no number.

    python benchmarks/output_snapshot.py save before.npz     # before the change
    python benchmarks/output_snapshot.py save after.npz      # after it
    python benchmarks/output_snapshot.py diff before.npz after.npz

The snapshot holds 199 arrays (184 when identify refuses the record, as its honesty
checks do since issue 10; it then prints why): simulate; mkf, skf, kf, ukf, pf, rbpf (batch), their
RTS and fixed-lag smoothers, three streaming filters; the tracker (with and without
m2); simulate_wear (growing and constant half-widths); identify and recursive_pls on
paper-xaxis. ``diff`` prints every array that is not bit-identical with its largest
absolute and relative difference. Not a test and not a benchmark of speed: a tool for
refactoring (docs/architecture.md, "Rules of the core").
"""

from __future__ import annotations

import sys, warnings
import numpy as np
import sandlash
from sandlash import scenarios


def snapshot() -> dict[str, np.ndarray]:
    """Every array of the runs listed in the module docstring, by name."""

    out = {}
    def put(key, obj, fields):
        for f in fields:
            a = getattr(obj, f, None)
            if a is not None:
                out[f"{key}.{f}"] = np.asarray(a)

    EST = ("x", "P", "zone", "v", "updated", "innovation", "innovation_cov")
    for name in ("paper-sim", "paper-xaxis"):
        sc = scenarios.get(name)
        sysm = sc.system
        tr = sandlash.simulate(sysm, sc.u, seed=3, x0=sc.x0)
        put(f"{name}.sim", tr, ("x", "y", "x_clean", "y_clean", "o", "v", "zone", "w", "r"))
        for m in ("mkf", "skf", "kf", "ukf"):
            e = sandlash.estimate(sysm, tr.u, tr.y, m, x0=sc.prior_x0, P0=sc.prior_P0)
            put(f"{name}.{m}", e, EST)
            if m != "ukf":
                s = sandlash.rts(sysm, tr.u, e)
                put(f"{name}.{m}+rts", s, ("x", "P"))
        for m in ("pf", "rbpf"):
            e = sandlash.estimate(sysm, tr.u, tr.y, m, x0=sc.prior_x0, P0=sc.prior_P0, particles=300, seed=5)
            put(f"{name}.{m}", e, EST)
            s = sandlash.fixed_lag(sysm, tr.u, tr.y, m, 5, x0=sc.prior_x0, P0=sc.prior_P0, particles=200, seed=7)
            put(f"{name}.{m}+fl", s, ("x", "P"))
        # streaming
        for m in ("mkf", "ukf", "rbpf"):
            kw = dict(particles=100, seed=1) if m == "rbpf" else {}
            f = sandlash.StreamingFilter(sysm, m, x0=sc.prior_x0, P0=sc.prior_P0, **kw)
            xs = []
            for k in range(1, 200):
                st = f.step(tr.u[k - 1], tr.y[k])
                xs.append(np.concatenate([np.ravel(st.x), np.ravel(st.P)]))
            out[f"{name}.stream.{m}"] = np.array(xs)
        # tracking
        t = sandlash.track(sysm, tr.u, tr.y, x0=sc.prior_x0)
        put(f"{name}.track", t, ("d1", "d2", "m2", "gap", "gap_std", "x", "P", "zone", "v"))
        t = sandlash.track(sysm, tr.u, tr.y, track_m2=True)
        put(f"{name}.track_m2", t, ("d1", "d2", "m2", "gap", "gap_std", "x", "P"))
        N = len(sc.u)
        w = sandlash.simulate_wear(sysm, sc.u, d1=np.linspace(sysm.backlash.d1, 2 * sysm.backlash.d1 + 0.01, N), seed=2)
        put(f"{name}.wear", w, ("x", "y", "x_clean", "y_clean", "o", "v", "zone"))
        wc = sandlash.simulate_wear(sysm, sc.u, seed=3, x0=sc.x0)
        put(f"{name}.wear_const", wc, ("x", "y", "o", "v", "zone"))

    # identification on the x axis (recursive + batch)
    from sandlash import identify as ident
    sc = scenarios.get("paper-xaxis")
    tr = sandlash.simulate(sc.system, sc.u[:1500] if len(sc.u) > 1500 else sc.u, seed=11)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            res = ident.identify(tr.u, tr.y, (2, 2), dt=sc.system.dt, starts=4, rounds=1, seed=0)
        except ident.IdentificationError as exc:
            # the honesty checks refuse this short record since issue 10: the snapshot
            # then holds everything but the identification (and says so)
            print(f"identify skipped: {exc}", file=sys.stderr)
            return out
    out["xaxis.identify.theta"] = np.asarray(res.theta)
    for f in ("se", "q1", "q2", "r", "noise_se", "fit", "nll", "whiteness", "cov"):
        out[f"xaxis.identify.{f}"] = np.asarray(getattr(res, f))
    out["xaxis.identify.Q"] = res.system.Q; out["xaxis.identify.R"] = res.system.R
    rr = ident.recursive_pls(res.structure, tr.u, tr.y, res.theta, passes=2)
    out["xaxis.recursive.theta"] = rr.theta
    out["xaxis.recursive.history"] = rr.history
    out["xaxis.recursive.rms"] = rr.residual_rms
    return out


def diff(path_a: str, path_b: str) -> int:
    """Prints the arrays of two snapshots that differ; returns how many."""
    a, b = np.load(path_a), np.load(path_b)
    bad = 0
    for k in sorted(set(a) | set(b)):
        if k not in a or k not in b:
            print(f"MISSING {k} in {'the second' if k in a else 'the first'}")
            bad += 1
            continue
        x, y = a[k], b[k]
        if x.shape != y.shape:
            print(f"SHAPE {k}: {x.shape} vs {y.shape}")
            bad += 1
        elif not np.array_equal(x, y, equal_nan=x.dtype.kind == "f"):
            d = float(np.nanmax(np.abs(x.astype(float) - y.astype(float))))
            s = float(np.nanmax(np.abs(x.astype(float))))
            print(f"DIFF {k}: max abs {d:.3g}, relative to the largest entry {d / s if s else float('inf'):.3g}")
            bad += 1
    print(f"{len(a)} arrays, {bad} differ")
    return bad


def main() -> None:
    if len(sys.argv) == 3 and sys.argv[1] == "save":
        out = snapshot()
        np.savez(sys.argv[2], **out)
        print(len(out), "arrays saved to", sys.argv[2])
    elif len(sys.argv) == 4 and sys.argv[1] == "diff":
        diff(sys.argv[2], sys.argv[3])
    else:
        sys.exit(__doc__)


if __name__ == "__main__":
    main()
