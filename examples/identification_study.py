"""The identification measurements of docs/identification.md.

For each noise level, ``--sets`` seeded data sets of the paper's X axis (N samples of
a random binary input between the paper's extremes, each set with its own input and
noise seed) are identified with orders (2, 2), by the prediction-error criterion (the
default of ``sandlash identify``) and by the simulation error alone. Reported per
parameter: the mean and the largest relative error, the mean standard error, the ratio
of the actual spread to it, and how often the true value lies within two standard
errors; per set: whether d1, d2 are within 3 %, m2 within 2 % and the linear
parameters within 2 %, and the simulation fit on a fresh input (the paper's square
plus sine, 5000 samples, fresh noise). With the offsets estimated (identify's
default) d1 and d2 are held against the centred split and the fresh record's offset
is its mean residual; ``--no-offset`` identifies with y's zero known.

    python examples/identification_study.py --out docs/identification           # 20 sets, both levels
    python examples/identification_study.py --sets 4 --levels 1e-5:1e-4 --out /tmp/quick
    python examples/identification_study.py --information      # input design, see below
    python examples/identification_study.py --coverage 50 --out docs/identification/coverage

``--coverage M`` is the coverage study of the nominal 95 % intervals: M records of
each of two kinds, paper-xaxis with its own noise (Q = 1e-4 I, R = 1e-3), 2000
samples: the paper's square plus sine input with a fresh noise seed, and a random
binary input (a fresh input and noise seed). Each record is identified as ``sandlash
identify`` does (``--starts``, ``--rounds``); a record that identify refuses
(IdentificationError, status 3 on the command line) is counted by its kind of
refusal; for the others, the fraction of records whose true value lies within
estimate +/- 1.96 SE, per parameter. Writes ``coverage.csv`` (one row per record, as
the records finish) and ``coverage.md``.

``--information`` prints, for several inputs of the same range, the standard error of
every parameter that the Fisher information of the prediction-error criterion gives at
the true parameters (Q = 1e-5 I, R = 1e-4, N samples): the smallest standard error an
unbiased estimator can reach on that input, which is how the input was chosen.

Writes ``study.md``, ``study.csv`` (per parameter) and ``sets.csv`` (per data set) in
the output folder and prints the tables.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import dataclasses
import os
import sys
import time
import warnings

import numpy as np

import sandlash
from sandlash import io, scenarios
from sandlash.identify import Structure, fit_ratio, identify, simulate_output
from sandlash.inputs import random_binary

N_VALIDATE = 5000
ST = Structure(2, 2)


def true_theta(system, offsets: bool) -> np.ndarray:
    """The normalised truth; with offsets estimated the record does not determine how
    the band splits into d1 and d2, and identify reports the centred split d1 = d2 =
    (d1 + m2 d2) / (1 + m2), so that is the truth the estimates are held against."""
    truth = ST.theta(system)
    if offsets:
        b = ST.backlash_slice.start
        truth[b] = truth[b + 2] = (truth[b] + truth[b + 1] * truth[b + 2]) / (1.0 + truth[b + 1])
    return truth


def one_set(args: tuple) -> dict:
    from sandlash.identify import IdentificationError

    Q, R, index, N, criterion = args[:5]
    rounds = args[5] if len(args) > 5 else 3
    offsets = args[6] if len(args) > 6 else True
    base = scenarios.paper_xaxis().system
    system = dataclasses.replace(base, Q=Q * np.eye(4), R=R * np.eye(1))
    truth = true_theta(base, offsets)
    u = random_binary(N, seed=1000 + index)
    traj = sandlash.simulate(system, u, seed=2000 + index)
    t0 = time.perf_counter()
    status = "ok"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            res = identify(u, traj.y[:, 0], (2, 2), dt=base.dt, criterion=criterion, seed=index,
                           rounds=rounds, offsets=offsets)
        except IdentificationError as exc:
            # a refused set: its best fit counts in the accuracy figures, without
            # standard errors (so never "within two standard errors")
            status, res = exc.kind, exc.result
        except ValueError as exc:  # no usable fit at all
            return dict(Q=Q, R=R, index=index, criterion=criterion, theta=np.full(ST.size, np.nan),
                        se=np.full(ST.size, np.nan), truth=truth, fit=np.nan, fit_val=np.nan, q1=np.nan, q2=np.nan,
                        r=np.nan, seconds=time.perf_counter() - t0, whiteness=np.nan, status=f"failed: {exc}",
                        starts=0)
    seconds = time.perf_counter() - t0
    u_val = scenarios.XAXIS_INPUT.generate(N_VALIDATE)
    val = sandlash.simulate(system, u_val, seed=3000 + index)
    try:
        y_sim = simulate_output(ST, res.theta, u_val)
        if offsets:
            # the centred split moves the output by a constant (the offset it was
            # identified with): the fresh record's offset is its mean residual
            y_sim = y_sim + float(np.mean(val.y[:, 0] - y_sim))
        fit_val = fit_ratio(val.y[:, 0], y_sim)
    except (ValueError, ArithmeticError):  # a diverged fit's simulation
        fit_val = float("nan")
    return dict(Q=Q, R=R, index=index, criterion=criterion, theta=res.theta, se=res.se, truth=truth,
                fit=res.fit, fit_val=fit_val, q1=res.q1, q2=res.q2, r=res.r, seconds=seconds,
                whiteness=res.whiteness, status=status, starts=res.starts)


def summarise(rows: list[dict], Q: float, R: float, criterion: str) -> tuple[str, list[list]]:
    theta = np.array([r["theta"] for r in rows])
    se = np.array([r["se"] for r in rows])
    truth = rows[0]["truth"]
    rel = (theta - truth) / np.abs(truth)
    z = (theta - truth) / se
    inside = np.abs(z) <= 2.0
    lines = [f"### Q = {Q:g} I, R = {R:g}, criterion {criterion} ({len(rows)} data sets of "
             f"{ROWS_N[0]} samples)", "",
             "| parameter | true | mean estimate | mean rel. error | largest abs. rel. error | mean std. error "
             "(rel.) | spread / std. error | true within 2 SE |",
             "|---|---|---|---|---|---|---|---|"]
    csv_rows = []
    for i, name in enumerate(ST.names):
        spread = float(np.sqrt(np.mean((theta[:, i] - truth[i]) ** 2)))
        ratio = spread / float(np.mean(se[:, i]))
        lines.append(f"| {name} | {truth[i]:g} | {theta[:, i].mean():.5g} | {rel[:, i].mean():+.3%} | "
                     f"{np.max(np.abs(rel[:, i])):.3%} | {np.mean(se[:, i]) / abs(truth[i]):.3%} | {ratio:.2f} | "
                     f"{inside[:, i].sum()}/{len(rows)} |")
        csv_rows.append([Q, R, criterion, name, truth[i], theta[:, i].mean(), rel[:, i].mean(),
                         np.max(np.abs(rel[:, i])), np.mean(se[:, i]), ratio, inside[:, i].mean()])
    b = ST.backlash_slice.start
    d_ok = np.all(np.abs(rel[:, [b, b + 2]]) <= 0.03, axis=1)
    m2_ok = np.abs(rel[:, b + 1]) <= 0.02
    lin = [i for i in range(ST.size) if i not in (b, b + 1, b + 2)]
    lin_ok = np.all(np.abs(rel[:, lin]) <= 0.02, axis=1)
    fits = np.array([r["fit_val"] for r in rows])
    secs = np.array([r["seconds"] for r in rows])
    lines += ["",
              f"* d1 and d2 within 3 %: {d_ok.sum()}/{len(rows)} sets; m2 within 2 %: {m2_ok.sum()}/{len(rows)}; "
              f"the 7 linear parameters within 2 %: {lin_ok.sum()}/{len(rows)}; all at once: "
              f"{(d_ok & m2_ok & lin_ok).sum()}/{len(rows)}",
              f"* true value within two standard errors: {inside.sum()}/{inside.size} = {inside.mean():.1%} of the "
              f"parameter estimates" + (f" ({int(np.sum(~np.isfinite(se)))} of the standard errors are not finite: "
                                        "withheld for a refused set, or a singular information)" if not np.all(np.isfinite(se)) else ""),
              f"* simulation fit on a fresh input (square plus sine, {N_VALIDATE} samples): min {np.nanmin(fits):.4f}, "
              f"mean {np.nanmean(fits):.4f}; at least 0.95 in {(fits >= 0.95).sum()}/{len(rows)} sets",
              f"* time per identification (one core): mean {secs.mean():.1f} s, max {secs.max():.1f} s"]
    refused = [f"set {r['index']} ({r['status']})" for r in rows if r.get("status", "ok") != "ok"]
    lines.append(f"* refused by identify: {len(refused)}/{len(rows)}" + (f" ({', '.join(refused)})" if refused else ""))
    if rows and "starts" in rows[0]:
        st_ = np.array([r["starts"] for r in rows])
        lines.append(f"* starts run (12 a round): {', '.join(f'{int(v)} in {int(np.sum(st_ == v))}' for v in np.unique(st_))}")
    if criterion == "prediction":
        q1 = np.array([r["q1"] for r in rows])
        q2 = np.array([r["q2"] for r in rows])
        rr = np.array([r["r"] for r in rows])
        lines.append(f"* noise from the innovations (true q1 = q2 = {Q:g}, R = {R:g}): q1 median {np.median(q1):.3g} "
                     f"(range {q1.min():.3g} .. {q1.max():.3g}), q2 median {np.median(q2):.3g} "
                     f"({q2.min():.3g} .. {q2.max():.3g}), R median {np.median(rr):.3g} ({rr.min():.3g} .. "
                     f"{rr.max():.3g})")
    return "\n".join(lines) + "\n", csv_rows


ROWS_N = [5000]


def information(N: int) -> str:
    from sandlash.identify import prediction_fit
    from sandlash.identify.batch import Record
    from sandlash.inputs import random_steps

    base = scenarios.paper_xaxis().system
    system = dataclasses.replace(base, Q=1e-5 * np.eye(4), R=1e-4 * np.eye(1))
    truth = ST.theta(base)
    inputs = [("square plus sine (paper-xaxis)", scenarios.XAXIS_INPUT.generate(N)),
              ("random steps, holds 10..100", random_steps(N, min_hold=10, max_hold=100, seed=3)),
              ("random steps, holds 5..50", random_steps(N, min_hold=5, max_hold=50, seed=3)),
              ("random steps, holds 1..10", random_steps(N, min_hold=1, max_hold=10, seed=3)),
              ("random binary, segments 1..10", random_binary(N, max_hold=10, seed=3)),
              ("random binary, segments 1..3", random_binary(N, max_hold=3, seed=3)),
              ("random binary, redrawn every sample", random_binary(N, seed=3))]
    lines = [f"Relative standard error (%) from the Fisher information at the truth, N = {N}, Q = 1e-5 I, "
             "R = 1e-4, all inputs within -1.0931 .. 1.053 V", "",
             "| input | " + " | ".join(ST.names) + " |", "|---|" + "---|" * ST.size]
    for name, u in inputs:
        traj = sandlash.simulate(system, u, seed=1)
        res = prediction_fit(ST, Record(u, traj.y[:, 0]), truth, (1e-5, 1e-5, 1e-4), max_iterations=0)
        rel = 100 * res.theta_se / np.abs(truth)
        lines.append(f"| {name} | " + " | ".join(f"{x:.2f}" for x in rel) + " |")
    return "\n".join(lines) + "\n"


def coverage_one(args: tuple) -> dict:
    kind, index, starts, rounds = args
    from sandlash.identify import IdentificationError

    sc = scenarios.paper_xaxis()
    system = sc.system
    truth = true_theta(system, True)  # identify's default: offsets estimated, the band centred
    u = sc.u if kind == "square-plus-sine" else random_binary(sc.steps, seed=5000 + index)
    y = sandlash.simulate(system, u, seed=6000 + index).y[:, 0]
    t0 = time.perf_counter()
    status, theta, se, why = "ok", np.full(ST.size, np.nan), np.full(ST.size, np.nan), ""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            res = identify(u, y, (2, 2), dt=system.dt, seed=index, starts=starts, rounds=rounds)
            theta, se = res.theta, res.se
        except IdentificationError as exc:
            status, why = exc.kind, str(exc)
            if exc.result is not None:
                theta = exc.result.theta
        except ValueError as exc:
            status, why = "refused", str(exc)
    return dict(kind=kind, index=index, status=status, theta=theta, se=se, truth=truth,
                seconds=time.perf_counter() - t0, why=why)


def coverage(records: int, starts: int, rounds: int, workers: int, out: str) -> str:
    os.makedirs(out, exist_ok=True)
    jobs = [(kind, i, starts, rounds) for i in range(records) for kind in ("square-plus-sine", "random-binary")]
    rows: list[dict] = []
    names = [n.replace("backlash.", "").replace(",", "") for n in ST.names]  # l1.A[10]: no comma in a CSV name
    path = os.path.join(out, "coverage.csv")
    with open(path + ".partial", "w") as f:
        f.write(",".join(["input", "record", "status", "seconds", *names, *[f"se_{n}" for n in names]]) + "\n")
        with cf.ProcessPoolExecutor(max_workers=workers) as pool:
            for row in pool.map(coverage_one, jobs):
                rows.append(row)
                f.write(",".join([row["kind"], str(row["index"]), row["status"], f"{row['seconds']:.1f}",
                                  *[f"{x:.6g}" for x in row["theta"]], *[f"{x:.3g}" for x in row["se"]]]) + "\n")
                f.flush()
                print(f"\r{len(rows)}/{len(jobs)} identifications", end="", file=sys.stderr, flush=True)
    os.replace(path + ".partial", path)
    print(file=sys.stderr)
    command = f"python examples/identification_study.py --coverage {records} --starts {starts} --rounds {rounds} --out {out}"
    return coverage_summary(rows, command, out)


def read_coverage(path: str) -> list[dict]:
    """The rows of a coverage.csv (or of the .partial file of a study still running)."""
    truth = ST.theta(scenarios.paper_xaxis().system)
    k = ST.size
    rows = []
    with open(path) as f:
        next(f)  # the header: input, record, status, seconds, the k parameters, their k SEs
        for line in f:
            c = line.strip().split(",")
            if len(c) != 4 + 2 * k:
                continue  # a line still being written
            rows.append(dict(kind=c[0], index=int(c[1]), status=c[2], seconds=float(c[3]), truth=truth,
                             theta=np.array([float(x) for x in c[4:4 + k]]),
                             se=np.array([float(x) for x in c[4 + k:]])))
    # a file written with the offsets estimated (identify's default since issue 11)
    # holds the centred split, d1 = d2 exactly: its d1, d2 are held against the centred truth
    b = ST.backlash_slice.start
    ok = [r for r in rows if r["status"] == "ok"]  # a diverged fit is not centred
    if ok and all(r["theta"][b] == r["theta"][b + 2] for r in ok):
        centred = true_theta(scenarios.paper_xaxis().system, True)
        for r in rows:
            r["truth"] = centred
    return rows


def coverage_summary(rows: list[dict], command: str, out: str) -> str:
    lines = [f"# Coverage of the nominal 95 % intervals\n\n`{command}`: paper-xaxis (Q = 1e-4 I, R = 1e-3), "
             f"{scenarios.paper_xaxis().steps} samples per record, {len(rows)} records\n"]
    for kind in ("square-plus-sine", "random-binary"):
        rs = [r for r in rows if r["kind"] == kind]
        ok = [r for r in rs if r["status"] == "ok"]
        counts = {s: sum(r["status"] == s for r in rs) for s in ("ok", "not-identifiable", "not-converged",
                                                                 "misfit", "diverged", "refused")}
        secs = np.array([r["seconds"] for r in rs])
        lines.append(f"## {kind} input, {len(rs)} records\n")
        lines.append(f"* returned a model: {counts['ok']}; refused as not identifiable: {counts['not-identifiable']}; "
                     f"not converged: {counts['not-converged']}; no adequate fit (innovations not white): {counts['misfit']}; diverged: {counts['diverged']}; bad record: "
                     f"{counts['refused']}")
        lines.append(f"* time per identification: median {np.median(secs):.0f} s, max {secs.max():.0f} s\n")
        if ok:
            th = np.array([r["theta"] for r in ok])
            se = np.array([r["se"] for r in ok])
            truth = ok[0]["truth"]
            inside = np.abs(th - truth) <= 1.96 * se
            lines.append("| parameter | true | covered (of the returned) | median rel. SE |")
            lines.append("|---|---|---|---|")
            for i, n in enumerate(ST.names):
                lines.append(f"| {n} | {truth[i]:g} | {inside[:, i].sum()}/{len(ok)} = {inside[:, i].mean():.0%} | "
                             f"{np.median(se[:, i] / abs(truth[i])):.1%} |")
            lines.append(f"\nall parameters of a record covered at once: {np.all(inside, axis=1).sum()}/{len(ok)}; "
                         f"all estimates: {inside.sum()}/{inside.size} = {inside.mean():.1%}\n")
            worst = max(ok, key=lambda r: float(np.max(np.abs(r["theta"] - truth) / r["se"])))
            zw = np.abs(worst["theta"] - truth) / worst["se"]
            lines.append(f"the worst returned record: {kind} {worst['index']}, {ST.names[int(np.argmax(zw))]} "
                         f"{zw.max():.1f} standard errors from the truth\n")
    text = "\n".join(lines) + "\n"
    if out:
        os.makedirs(out, exist_ok=True)
        with io.atomic_write(os.path.join(out, "coverage.md")) as f:
            f.write(text)
    return text


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sets", type=int, default=20)
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--levels", default="1e-5:1e-4,1e-4:1e-3", help="Q:R pairs, comma-separated")
    parser.add_argument("--criteria", default="prediction,simulation")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=3, help="identify's rounds of starts (default 3)")
    parser.add_argument("--out")
    parser.add_argument("--no-offset", action="store_true",
                        help="identify with offsets=False (y's zero known; d1, d2 apart); by default the offset is "
                             "estimated and d1, d2 are held against the centred split")
    parser.add_argument("--information", action="store_true", help="only the input-design table")
    parser.add_argument("--coverage", type=int, metavar="M", help="the coverage study, M records of each input")
    parser.add_argument("--starts", type=int, default=12, help="identify's starts per round (default 12)")
    parser.add_argument("--summarise", metavar="CSV", help="the coverage tables of a coverage.csv (or .partial)")
    args = parser.parse_args(argv)
    if args.summarise:
        rows = read_coverage(args.summarise)
        print(coverage_summary(rows, f"python examples/identification_study.py --summarise {args.summarise} "
                                     f"--out {args.out}", args.out))
        return 0
    if args.coverage:
        if not args.out:
            parser.error("--out is required")
        print(coverage(args.coverage, args.starts, args.rounds, args.workers, args.out))
        return 0
    if args.information:
        print(information(args.steps))
        return 0
    if not args.out:
        parser.error("--out is required")
    ROWS_N[0] = args.steps
    levels = [tuple(float(x) for x in pair.split(":")) for pair in args.levels.split(",")]
    criteria = args.criteria.split(",")
    os.makedirs(args.out, exist_ok=True)
    jobs = [(Q, R, i, args.steps, c, args.rounds, not args.no_offset) for (Q, R) in levels for c in criteria
            for i in range(args.sets)]
    results: dict[tuple, list[dict]] = {}
    done = 0
    with cf.ProcessPoolExecutor(max_workers=args.workers) as pool:
        for row in pool.map(one_set, jobs):
            results.setdefault((row["Q"], row["R"], row["criterion"]), []).append(row)
            done += 1
            print(f"\r{done}/{len(jobs)} identifications", end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)
    text = [f"# Identification study\n\n`python examples/identification_study.py --sets {args.sets} "
            f"--steps {args.steps} --levels {args.levels} --criteria {args.criteria} --rounds {args.rounds} "
            f"{'--no-offset ' if args.no_offset else ''}--out {args.out}`\n"]
    csv_rows = []
    for key in [(Q, R, c) for (Q, R) in levels for c in criteria]:
        md, rows = summarise(sorted(results[key], key=lambda r: r["index"]), *key)
        text.append(md)
        csv_rows += rows
    report = "\n".join(text)
    with io.atomic_write(os.path.join(args.out, "study.md")) as f:
        f.write(report)
    cols = list(zip(*csv_rows))
    io.write_csv(os.path.join(args.out, "study.csv"),
                 ["Q", "R", "criterion", "parameter", "true", "mean", "mean_rel_error", "max_abs_rel_error",
                  "mean_se", "spread_over_se", "coverage_2se"], [list(c) for c in cols])
    per_set = [r for key in results for r in sorted(results[key], key=lambda r: r["index"])]
    names = [n.replace("backlash.", "") for n in ST.names]
    io.write_csv(os.path.join(args.out, "sets.csv"),
                 ["Q", "R", "criterion", "set", *names, *[f"se_{n}" for n in names], "fit_fresh_input", "whiteness",
                  "seconds"],
                 [[r["Q"] for r in per_set], [r["R"] for r in per_set], [r["criterion"] for r in per_set],
                  [r["index"] for r in per_set],
                  *[[r["theta"][i] for r in per_set] for i in range(ST.size)],
                  *[[r["se"][i] for r in per_set] for i in range(ST.size)],
                  [r["fit_val"] for r in per_set], [r["whiteness"] for r in per_set], [r["seconds"] for r in per_set]])
    print(report)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
