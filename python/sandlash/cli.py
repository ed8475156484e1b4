"""``sandlash``: the command line, a thin layer over the Python API.

    sandlash simulate SYSTEM --steps N --seed S --out sim.csv [--input u.csv]
    sandlash estimate SYSTEM --data data.csv --method mkf|skf|kf|ukf|pf|rbpf --out est.csv [--plot est.png]
    sandlash reproduce paper-sim|paper-xaxis --out DIR [--runs M] [--seed S]
    sandlash info SYSTEM [--toml]
    sandlash compare SYSTEM --methods mkf,skf,ukf,pf,rbpf:200 --runs M --seed S --out DIR

SYSTEM is a scenario name (paper-sim, paper-xaxis) or the path of a system TOML file
(docs/system-toml.md). Errors print one line on stderr and exit with status 2.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Optional, Sequence

import numpy as np

from . import scenarios
from .estimators import METHODS, estimate
from .evaluate import rmse, rmse_table
from .simulate import simulate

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


def _state_names(system) -> list[str]:
    return [f"x1_{i + 1}" for i in range(system.n1)] + [f"x2_{i + 1}" for i in range(system.n2)]


def _progress(label: str):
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
    print(f"wrote {args.out}: {traj.n_steps} steps of {sc.name}, noise seed {args.seed}")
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
    est = estimate(sc.system, data.u, data.y, args.method, sc.prior_x0, sc.prior_P0)
    t = data.t if data.t is not None else np.arange(data.u.shape[0]) * sc.system.dt
    if args.plot:
        # the figure first: a failure leaves no output at all
        from . import plots

        plots.plot_estimate(args.plot, t, est, sc.system, truth=data.x, clean=data.x_clean,
                            title=f"{sc.name}: {args.method}")
    io.write_estimate(args.out, est, sc.system, t)
    updated = int(est.updated.sum())
    print(f"wrote {args.out}: {args.method} on {data.u.shape[0]} steps, measurement update at {updated} of them")
    names = _state_names(sc.system)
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
    if sc.u.shape[0] < 2:
        raise CliError(f"{args.system} defines no input to simulate (an [input] and steps)")
    res = compare(sc, args.methods, runs=args.runs, seed=args.seed, reference=args.reference,
                  progress=_progress(f"{sc.name} Monte Carlo runs"), workers=args.workers)
    paths = write_report(res, args.out)
    print(res.to_markdown())
    print(f"wrote {', '.join(p.name for p in paths)} to {args.out}")
    return 0


def _fmt(a: np.ndarray) -> str:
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
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("info", help="print a system and its switched model",
                       description="Print SYSTEM and its switched model; with --toml write it as a system file "
                                   "to standard output.")
    p.add_argument("system", metavar="SYSTEM")
    p.add_argument("--toml", action="store_true", help="print as a system TOML file")
    p.set_defaults(func=cmd_info)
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
