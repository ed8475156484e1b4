"""``sandlash``: the command line, a thin layer over the Python API.

    sandlash simulate SYSTEM --steps N --seed S --out sim.csv [--input u.csv]
    sandlash estimate SYSTEM --data data.csv --method mkf|skf|kf|ukf|pf|rbpf --out est.csv [--plot est.png]
    sandlash reproduce paper-sim|paper-xaxis --out DIR [--runs M] [--seed S]
    sandlash info SYSTEM [--toml]
    sandlash identify --data data.csv --orders N1,N2 --out system.toml [--validate other.csv]
    sandlash compare SYSTEM --methods mkf,skf,ukf,pf,rbpf:200 --runs M --seed S --out DIR [--input u.csv]
    sandlash track SYSTEM --data data.csv --out track.csv [--plot gap.png] [--alarm WIDTH]

SYSTEM is a scenario name (paper-sim, paper-xaxis) or the path of a system TOML file
(docs/system-toml.md). Errors print one line on stderr and exit with status 2.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import TYPE_CHECKING, Callable, Optional, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import scenarios
from .estimators import METHODS, estimate
from .evaluate import rmse, rmse_table
from .simulate import simulate

if TYPE_CHECKING:  # pragma: no cover
    from .io import Data

EXIT_USAGE = 2


class CliError(Exception):
    """An error to report in one line with exit status 2."""


def _load_system(spec: str) -> scenarios.Scenario:
    if spec in scenarios.NAMES:
        return scenarios.get(spec)
    if os.path.isfile(spec):
        from . import io

        return io.load_scenario(spec)
    raise CliError(f"unknown system {spec!r}: neither a scenario name ({', '.join(scenarios.NAMES)}) "
                   f"nor an existing file")


def _progress(label: str) -> Callable[[int, int], None]:
    """A progress callback that writes 'label: done/total' on stderr (only on a terminal
    or when SANDLASH_PROGRESS=1)."""
    show = sys.stderr.isatty() or os.environ.get("SANDLASH_PROGRESS") == "1"

    def report(done: int, total: int) -> None:
        if show:
            end = "\n" if done == total else ""
            print(f"\r{label}: {done}/{total}", end=end, file=sys.stderr, flush=True)

    return report


def cmd_simulate(args: argparse.Namespace) -> int:
    from . import io

    _check_output_folders(args.out)
    sc = _load_system(args.system)
    if args.steps is not None and args.steps < 0:
        raise CliError(f"--steps must be >= 0, got {args.steps}")
    if args.input:
        u = io.read_u(args.input)
        if args.steps is not None:
            if args.steps > u.shape[0]:
                raise CliError(f"--steps {args.steps} but {args.input} holds only {u.shape[0]} rows of u")
            u = u[: args.steps]
    else:
        if sc.input is None:
            raise CliError(f"{args.system} defines no [input]; give --input u.csv")
        u = sc.input.generate(sc.steps if args.steps is None else args.steps)
    traj = simulate(sc.system, u, seed=args.seed, x0=sc.x0)
    io.write_trajectory(args.out, traj, sc.system)
    print(f"wrote {args.out}: {traj.steps} steps of {sc.name}, noise seed {args.seed}")
    return 0


def _check_output_folders(*paths: Optional[str]) -> None:
    """Refuses before any work is done when an output file's folder does not exist."""
    for path in paths:
        if path:
            folder = os.path.dirname(os.path.abspath(path))
            if not os.path.isdir(folder):
                raise CliError(f"cannot write {path}: the folder {folder} does not exist")


def cmd_estimate(args: argparse.Namespace) -> int:
    from . import io

    _check_output_folders(args.out, args.plot)
    sc = _load_system(args.system)
    data = io.read_data(args.data, sc.system)
    est = estimate(sc.system, data.u, data.y, args.method, x0=sc.prior_x0, P0=sc.prior_P0)
    t = data.t if data.t is not None else np.arange(data.u.shape[0], dtype=np.float64) * sc.system.dt
    if args.plot:
        # the figure first: a failure leaves no output at all
        from . import plots

        fig = plots.estimate_figure(t, est, sc.system, truth=data.x, clean=data.x_clean,
                                    title=f"{sc.name}: {args.method}")
        plots.save_figure(fig, args.plot, clear=True)
    io.write_estimate(args.out, est, sc.system, t)
    updated = int(est.updated.sum())
    print(f"wrote {args.out}: {args.method} on {data.u.shape[0]} steps, measurement update at {updated} of them")
    names = sc.system.state_names
    if data.u.shape[0] > 1:
        for label, truth in (("actual", data.x), ("clean", data.x_clean)):
            if truth is not None:
                err = rmse(est.x, truth, skip=1)
                print()
                print(rmse_table({args.method: err}, names, f"RMSE against the {label} states (k = 1 .. N-1)"))
    if args.plot:
        print(f"wrote {args.plot}")
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    from .reproduce import reproduce

    if args.scenario not in scenarios.NAMES:
        raise CliError(f"unknown scenario {args.scenario!r}; known: {', '.join(scenarios.NAMES)}")
    if args.runs < 1:
        raise CliError(f"--runs must be >= 1, got {args.runs}")
    res = reproduce(args.scenario, args.out, runs=args.runs, seed=args.seed,
                    progress=_progress(f"{args.scenario} Monte Carlo runs"))
    print(res.result.to_markdown())
    print()
    print(f"wrote {len(res.figures)} figures and {res.table_md.name} (these tables, the MSE over time "
          f"windows and the drawn run), {res.table_csv.name} to {res.out_dir}")
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from .compare import compare, write_report

    sc = _load_system(args.system)
    if args.input:
        import dataclasses

        from . import io

        u = io.read_u(args.input)
        sc = dataclasses.replace(sc, u=u, steps=u.shape[0], input=None)
    if sc.u.shape[0] < 2:
        raise CliError(f"{args.system} defines no input to simulate (an [input] and steps); give --input u.csv "
                       "(a CSV with a column u, such as the record a model was identified from)")
    res = compare(sc, args.methods, runs=args.runs, seed=args.seed, reference=args.reference,
                  progress=_progress(f"{sc.name} Monte Carlo runs"), workers=args.workers)
    paths = write_report(res, args.out)
    print(res.to_markdown())
    print(f"wrote {', '.join(p.name for p in paths)} to {args.out}")
    return 0


def cmd_track(args: argparse.Namespace) -> int:
    import math

    from . import io
    from .track import DEFAULT_DRIFT, first_alarm, track

    _check_output_folders(args.out, args.plot)
    drift = DEFAULT_DRIFT if args.drift is None else args.drift
    if not (math.isfinite(drift) and drift >= 0):
        raise CliError(f"--drift must be a finite number >= 0 (a standard deviation per step), got {drift}")
    if args.alarm is not None and not math.isfinite(args.alarm):
        raise CliError(f"--alarm must be a finite number (a gap width in units of o), got {args.alarm}")
    if not (math.isfinite(args.alarm_sigmas) and args.alarm_sigmas >= 0):
        raise CliError(f"--alarm-sigmas must be a finite number >= 0, got {args.alarm_sigmas}")
    sc = _load_system(args.system)
    data = io.read_data(args.data, sc.system)
    res = track(sc.system, data.u, data.y, drift=drift, track_m2=args.track_m2, x0=sc.prior_x0, P0=sc.prior_P0)
    t = data.t if data.t is not None else res.t
    alarm = first_alarm(res, args.alarm, args.alarm_sigmas) if args.alarm is not None else None
    bound = f"gap - {args.alarm_sigmas:g} std"
    if args.plot:
        # the figure first: a failure leaves no output at all
        from . import plots

        fig = plots.track_figure(res, width=args.alarm, alarm=alarm, t=t,
                                 title=f"{sc.name}: tracked backlash gap d1 + d2, drift {drift:g} per step"
                                       + (f", alarm when {bound} > {args.alarm:g}" if args.alarm is not None else ""))
        plots.save_figure(fig, args.plot, clear=True)
    N = res.steps
    header = ["k", "t", "d1", "d1_std", "d2", "d2_std"]
    columns: list[NDArray[np.generic]] = [np.arange(N), t, res.d1, res.d1_std, res.d2, res.d2_std]
    if args.track_m2:
        header += ["m2", "m2_std"]
        columns += [res.m2, res.m2_std]
    header += ["gap", "gap_std"]
    columns += [res.gap, res.gap_std]
    if args.alarm is not None:
        header.append("alarm")
        columns.append((np.arange(N) >= alarm) if alarm is not None else np.zeros(N, dtype=bool))
    io.write_csv(args.out, header, columns)
    print(f"wrote {args.out}: backlash tracked over {N} steps ({', '.join(res.tracked) or 'nothing'} as states, "
          f"drift {drift:g} per step)")
    line = f"final gap d1 + d2 = {res.gap[-1]:.5f} ± {res.gap_std[-1]:.5f} (d1 = {res.d1[-1]:.5f} ± " \
           f"{res.d1_std[-1]:.5f}, d2 = {res.d2[-1]:.5f} ± {res.d2_std[-1]:.5f})"
    if args.alarm is not None:
        if alarm is None:
            line += f"; {bound} never exceeded the alarm width {args.alarm:g}"
        else:
            line += f"; {bound} exceeded the alarm width {args.alarm:g} at step {alarm}, t = {t[alarm]:g} s"
    print(line)
    if args.plot:
        print(f"wrote {args.plot}")
    return 0


def _fmt(a: ArrayLike) -> str:
    return np.array2string(np.asarray(a), precision=6, suppress_small=False, max_line_width=100)


def cmd_info(args: argparse.Namespace) -> int:
    sc = _load_system(args.system)
    if args.toml:
        from . import io

        sys.stdout.write(io.scenario_to_toml(sc))
        return 0
    s = sc.system
    b = s.backlash
    sm = s.switched_model()
    lines = [
        f"{sc.name}: {sc.description}",
        f"n1 = {s.n1}, n2 = {s.n2}, p = {s.p}, dt = {s.dt}, steps = {sc.steps}",
        f"input: {sc.input.kind} {dict(sc.input.params)}" if sc.input else "input: none (give one with --input)",
        "",
        "L1:  x1(k+1) = A11 x1(k) + B11 u(k),  o(k) = C1 x1(k)",
        f"A11 =\n{_fmt(s.l1.A)}", f"B11 = {_fmt(s.l1.B)}", f"C1  = {_fmt(s.l1.C[0])}",
        "",
        f"backlash: m1 = {b.m1}, m2 = {b.m2}, d1 = {b.d1}, d2 = {b.d2}, v0 = {b.v0}",
        "",
        "L2:  x2(k+1) = A22 x2(k) + B22 v(k),  y(k) = C2 x2(k)",
        f"A22 =\n{_fmt(s.l2.A)}", f"B22 = {_fmt(s.l2.B)}", f"C2  =\n{_fmt(s.l2.C)}",
        "",
        f"Q =\n{_fmt(s.Q)}", f"R =\n{_fmt(s.R)}",
        f"prior: x0 = {_fmt(sc.prior_x0)}", f"P0 =\n{_fmt(sc.prior_P0)}",
        "",
        "switched model x(k+1) = A_i x(k) + B u(k) + eta_i, y(k) = C x(k)  (eqs. 8-11):",
    ]
    for i, (A, eta) in enumerate(((sm.A1, sm.eta1), (sm.A2, None), (sm.A3, sm.eta3)), start=1):
        lines.append(f"A{i} =\n{_fmt(A)}")
        lines.append(f"eta{i} = {_fmt(eta)}" if eta is not None else f"eta2 = {_fmt(sm.eta2)} * v(k-1)")
    lines += [f"B = {_fmt(sm.B)}", f"C =\n{_fmt(sm.C)}", f"A_kf (backlash as identity) =\n{_fmt(sm.A_kf)}"]
    print("\n".join(lines))
    return 0


def _orders(text: str) -> tuple[int, int]:
    parts = text.split(",")
    try:
        n1, n2 = (int(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected two orders N1,N2 such as 2,2, got {text!r}") from None
    if n1 < 1 or n2 < 1:
        raise argparse.ArgumentTypeError(f"orders must be >= 1, got {text!r}")
    return n1, n2


def _sample_time(data: Data, path: str, given: Optional[float]) -> float:
    if given is not None:
        if not given > 0:
            raise CliError(f"--dt must be > 0, got {given}")
        return float(given)
    if data.t is None or data.t.shape[0] < 2:
        return 1.0
    steps = np.diff(data.t)
    # the mean step, to 12 significant digits (the file's times carry rounding)
    dt = float(f"{(data.t[-1] - data.t[0]) / (data.t.shape[0] - 1):.12g}")
    if not dt > 0 or np.max(np.abs(steps - dt)) > 1e-6 * dt:
        raise CliError(f"{path}: the column t is not evenly spaced (steps {steps.min():g} .. {steps.max():g}); "
                       "give the sample time with --dt")
    return dt


def cmd_identify(args: argparse.Namespace) -> int:
    import warnings

    from . import io
    from .identify import IdentificationError, fit_ratio, identify, simulate_output, white_limit

    _check_output_folders(args.out, args.plot)
    data = io.read_record(args.data)
    dt = _sample_time(data, args.data, args.dt)
    validation = io.read_record(args.validate) if args.validate else None
    if validation is not None and validation.t is not None and validation.t.shape[0] > 1:
        dt_val = _sample_time(validation, args.validate, None)
        if abs(dt_val - dt) > 1e-6 * dt:
            raise CliError(f"{args.validate} has the sample time {dt_val:g}, {args.data} has {dt:g}: the model "
                           "cannot be validated on a record sampled differently")
    show = sys.stderr.isatty() or os.environ.get("SANDLASH_PROGRESS") == "1"

    def report(stage: str, done: int, total: int) -> None:
        if show:
            end = "\n" if done == total else ""
            print(f"\ridentify, {stage}: {done}/{total}", end=end, file=sys.stderr, flush=True)

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            result = identify(data.u, data.y, args.orders, dt=dt, criterion=args.criterion, starts=args.starts,
                              rounds=args.rounds, seed=args.seed, source=args.data, progress=report)
        except IdentificationError as exc:
            # the record does not determine the model (or the fit did not converge):
            # no file, one line, status 3 (bad input is status 2)
            for w in caught:
                print(f"sandlash: warning: {w.message}", file=sys.stderr)
            caught.clear()
            print(f"sandlash: identify: {exc}", file=sys.stderr)
            return 3  # the record does not determine the model: not a usage error (2)
        finally:
            for w in caught:
                print(f"sandlash: warning: {w.message}", file=sys.stderr)
    name = args.name or os.path.splitext(os.path.basename(args.data))[0]
    text = io.identification_to_toml(result, name=name,
                                     description=f"identified by sandlash identify from "
                                                 f"{os.path.basename(args.data)} ({data.u.shape[0]} samples)")
    fit_val = None
    if validation is not None:
        y_val = simulate_output(result.structure, result.theta, validation.u)
        bad = np.flatnonzero(~np.isfinite(y_val))
        if bad.size:
            raise CliError(f"{args.validate}: the identified model's simulation is not finite from row {int(bad[0])} "
                           "on; it cannot be validated on this record")
        fit_val = fit_ratio(validation.y[:, 0], y_val)
    if args.plot:
        # the figure first: a failure leaves no output at all
        from . import plots

        records = []
        for path, rec, fit in ((args.data, data, result.fit), (args.validate, validation, fit_val)):
            if rec is None:
                continue
            traj = simulate(result.system, rec.u, w=np.zeros((rec.u.shape[0], result.system.n)),
                            r=np.zeros((rec.u.shape[0], 1)))
            t = rec.t if rec.t is not None else np.arange(rec.u.shape[0]) * dt
            records.append(dict(name=os.path.basename(path), t=t, y=rec.y[:, 0], y_sim=traj.y_clean[:, 0], fit=fit,
                                o=traj.o, v=traj.v))
        fig = plots.identification_figure(records, result.system.backlash,
                                          title=f"identified from {os.path.basename(args.data)}: orders "
                                                f"{args.orders[0]},{args.orders[1]}, criterion {result.criterion}")
        plots.save_figure(fig, args.plot, clear=True)
    io.write_text(args.out, text)
    print(f"identified orders {args.orders[0]},{args.orders[1]} from {args.data} ({data.u.shape[0]} samples, "
          f"{result.starts} starts, criterion {result.criterion})")
    print()
    print(result.table())
    print()
    print(f"simulation fit on {args.data}: {result.fit:.4f}")
    print(f"innovations of the ukf on the model: largest |autocorrelation| at lags 1..20 {result.whiteness:.3f} "
          f"(the check: below 6 / sqrt(N) = {white_limit(result.steps):.3f})")
    if fit_val is not None:
        print(f"simulation fit on {args.validate}: {fit_val:.4f}")
    print(f"wrote {args.out}")
    if args.plot:
        print(f"wrote {args.plot}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sandlash",
        description="State estimation for sandwich systems with backlash (L1 -> backlash -> L2).",
        epilog="SYSTEM is a scenario name (" + ", ".join(scenarios.NAMES) + ") or a system TOML file.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser("simulate", help="simulate a system and write its record as CSV",
                       description="Simulate SYSTEM (noisy and clean) and write k, t, u, y, the states, "
                                   "the clean states, o, v and zone as CSV.")
    p.add_argument("system", metavar="SYSTEM")
    p.add_argument("--steps", type=int, help="number of steps (default: the system's steps, or all of --input)")
    p.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    p.add_argument("--out", required=True, help="output CSV")
    p.add_argument("--input", help="CSV with a column u to use instead of the system's input")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("estimate", help="estimate the states from a CSV of u and y",
                       description="Run a filter on the columns u and y (or y_1 .. y_p) of a CSV. An empty or "
                                   "NaN y cell is a missing measurement. When the file also holds the true "
                                   "states (as simulate writes them) the RMSE of each state is printed.")
    p.add_argument("system", metavar="SYSTEM")
    p.add_argument("--data", required=True, help="CSV with u and y")
    p.add_argument("--method", choices=METHODS, default="mkf", help="filter (default mkf)")
    p.add_argument("--out", required=True, help="output CSV of the estimates")
    p.add_argument("--plot", help="also draw the estimates to this PNG")
    p.set_defaults(func=cmd_estimate)

    p = sub.add_parser("reproduce", help="the paper's figures and a Monte Carlo RMSE table",
                       description="Write the analogues of the paper's figures (PNG) and the RMSE table "
                                   "(Markdown and CSV) over Monte Carlo runs, and print the table.")
    p.add_argument("scenario", metavar="SCENARIO", help=" or ".join(scenarios.NAMES))
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--runs", type=int, default=50, help="Monte Carlo runs (default 50)")
    p.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("compare", help="Monte Carlo comparison of estimators",
                       description="Simulate SYSTEM --runs times and run every method on each record: RMSE per "
                                   "state (actual and clean), efficiency against a reference particle filter, "
                                   "mean NEES and NIS, time per step. Writes compare.md, compare.csv and figures.")
    p.add_argument("system", metavar="SYSTEM")
    p.add_argument("--methods", default="mkf,skf,kf,ukf,rbpf:200",
                   help="comma-separated, a particle count after a colon (default mkf,skf,kf,ukf,rbpf:200)")
    p.add_argument("--runs", type=int, default=50, help="Monte Carlo runs (default 50)")
    p.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    p.add_argument("--reference", default="pf:20000", help="the method of efficiency 1.0 (default pf:20000)")
    p.add_argument("--workers", type=int, default=2, help="worker threads (default 2)")
    p.add_argument("--input", help="CSV with a column u to simulate with instead of the system's input")
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("info", help="print a system and its switched model",
                       description="Print SYSTEM and its switched model; with --toml write it as a system file "
                                   "to standard output.")
    p.add_argument("system", metavar="SYSTEM")
    p.add_argument("--toml", action="store_true", help="print as a system TOML file")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("track", help="track a growing backlash (d1, d2) online from a CSV of u and y",
                       description="Track the backlash half-widths d1 and d2 (and with --track-m2 the falling "
                                   "slope m2) of SYSTEM as slowly drifting states, with an unscented filter, "
                                   "from the columns u and y of a CSV. Writes k, t, d1, d1_std, d2, d2_std, "
                                   "(m2, m2_std), gap = d1 + d2 (the dead band at v = 0) and gap_std per step, "
                                   "and with --alarm a column alarm (1 from the first step whose lower bound "
                                   "gap - SIGMAS gap_std exceeds WIDTH on). See docs/identification.md.")
    p.add_argument("system", metavar="SYSTEM")
    p.add_argument("--data", required=True, help="CSV with u and y")
    p.add_argument("--out", required=True, help="output CSV of the tracked parameters")
    p.add_argument("--plot", help="also draw the gap over time to this PNG")
    p.add_argument("--alarm", type=float, metavar="WIDTH", help="alarm width of the gap (units of o)")
    p.add_argument("--alarm-sigmas", type=float, default=2.0, metavar="SIGMAS",
                   help="the alarm's lower bound lies SIGMAS standard deviations below the gap (default 2)")
    p.add_argument("--drift", type=float, metavar="STD",
                   help="random-walk standard deviation per step of d1, d2 (and m2) "
                        "(default sandlash.track.DEFAULT_DRIFT = 1e-4)")
    p.add_argument("--track-m2", action="store_true", help="also track m2")
    p.set_defaults(func=cmd_track)

    p = sub.add_parser("identify", help="identify a system from a CSV of u and y",
                       description="Identify the sandwich model (L1 of order N1, backlash, L2 of order N2; "
                                   "normalised m1 = 1, B22[0] = 1, observer form) from the columns u and y of a "
                                   "CSV that starts at rest, write it as a system TOML that estimate and compare "
                                   "take, and print every parameter with its standard error. Exits with status 3, "
                                   "writing nothing, when the record does not determine some parameters or the "
                                   "fit does not converge (the line says which and why).")
    p.add_argument("--data", required=True, help="CSV with u and y (and t)")
    p.add_argument("--orders", required=True, type=_orders, metavar="N1,N2", help="orders of L1 and L2, e.g. 2,2")
    p.add_argument("--out", required=True, help="output system TOML")
    p.add_argument("--validate", help="CSV of another record: print the model's simulation fit on it")
    p.add_argument("--criterion", choices=("prediction", "simulation"), default="prediction",
                   help="last stage: likelihood of the ukf's innovations (default) or simulation error")
    p.add_argument("--starts", type=int, default=12, help="seeded starting models per round (default 12)")
    p.add_argument("--rounds", type=int, default=3,
                   help="at most this many rounds of starts, another only while the fit fails its whiteness "
                        "check (default 3)")
    p.add_argument("--seed", type=int, default=0, help="seed of the starting models (default 0)")
    p.add_argument("--dt", type=float, help="sample time (default: from the column t, else 1)")
    p.add_argument("--name", help="name written into the system file (default: the data file's name)")
    p.add_argument("--plot", help="also draw the fit (and the validation fit) and the identified backlash to this PNG")
    p.set_defaults(func=cmd_identify)
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except BrokenPipeError:
        # the reader went away (e.g. `sandlash info paper-sim | head`): stop quietly
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    except (CliError, ValueError, OSError, ArithmeticError) as exc:
        message = str(exc) or type(exc).__name__
        if isinstance(exc, OSError) and exc.filename and str(exc.filename) not in message:
            message = f"{exc.filename}: {message}"
        print(f"sandlash: error: {message}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("sandlash: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
