"""Long records through the command line: wall time and peak memory of `simulate`,
`estimate` (kf and mkf) and `track` at 1, 5 and 20 million rows (sandlash.stream).

    .venv/bin/python benchmarks/bench_stream.py [--rows 1e6,5e6,2e7] [--scratch DIR]
        [--max-seconds 900] [--baseline-rows 1e6]

Each command runs as a child process; its peak resident memory is the child's
``ru_maxrss`` (``os.wait4``), its time the wall clock. The record is what
``sandlash simulate paper-sim --steps N`` writes (k, t, u, y, the states, the clean
states, o, v, zone: 15 columns, about 300 bytes a row), written once per length into
the scratch folder (default ``$TMPDIR/sandlash-bench-stream``, never the repository)
and read by the others; a later run reuses it (and times simulate into a second file,
deleted after). A length whose slowest command would, at the rate measured on the
shorter ones, take longer than ``--max-seconds`` is not run: its predicted time is
printed instead (``--commands`` runs only some). ``--baseline-rows`` also times the one-shot path the command used
before it streamed (read_data, estimate, write_estimate in one process) at that length,
for the ratio.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ONE_SHOT = """
import sys
import numpy as np
import sandlash
from sandlash import io
sc = sandlash.scenarios.get("paper-sim")
d = io.read_data(sys.argv[1], sc.system)
est = sandlash.estimate(sc.system, d.u, d.y, sys.argv[3], x0=sc.prior_x0, P0=sc.prior_P0)
t = d.t if d.t is not None else np.arange(d.u.shape[0], dtype=np.float64) * sc.system.dt
io.write_estimate(sys.argv[2], est, sc.system, t)
"""


JOBS = [("simulate", None), ("estimate --method kf", "kf"), ("estimate --method mkf", "mkf"), ("track", None)]


def measure(argv: list[str]) -> tuple[float, float]:
    """Runs a child process; returns (wall seconds, peak RSS in MB)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    err = proc.stderr.read().decode() if proc.stderr else ""
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} failed ({proc.returncode}): {err.strip()}")
    return wall, usage.ru_maxrss / 1024.0  # kB on Linux


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", default="1e6,5e6,2e7", help="record lengths, comma-separated")
    ap.add_argument("--scratch", default=os.path.join(tempfile.gettempdir(), "sandlash-bench-stream"))
    ap.add_argument("--max-seconds", type=float, default=900.0, help="skip a command predicted to take longer")
    ap.add_argument("--baseline-rows", type=float, default=1e6, help="one-shot baseline length (0: none)")
    ap.add_argument("--commands", default="simulate,kf,mkf,track", help="which of simulate, kf, mkf, track")
    args = ap.parse_args()
    commands = set(args.commands.split(","))
    scratch = Path(args.scratch)
    scratch.mkdir(parents=True, exist_ok=True)
    cli = [sys.executable, "-m", "sandlash.cli"]
    rates: dict[str, float] = {}  # seconds per row, from the last length run
    table = []

    def row(N: int, what: str, wall: float, rss: float) -> None:
        table.append((N, what, f"{wall:.1f}", f"{rss:.0f}", f"{N / wall / 1e3:.0f}"))
        print(f"{N:>10}  {what:<28} {wall:8.1f} s {rss:8.0f} MB {N / wall / 1e3:8.0f} k rows/s", flush=True)

    for N in (int(float(r)) for r in args.rows.split(",")):
        record = scratch / f"paper-sim-{N}.csv"
        jobs = [(what, method) for what, method in JOBS if what.split()[-1] in commands]

        def skip(what: str) -> bool:
            if what in rates and rates[what] * N > args.max_seconds:
                seconds = rates[what] * N
                table.append((N, what, f"~{seconds:.0f} (predicted, not run)", "-", f"{1 / rates[what] / 1e3:.0f}"))
                print(f"{N:>10}  {what:<28} not run: about {seconds:.0f} s at the rate of the shorter record", flush=True)
                return True
            return False

        if not record.exists() or ("simulate" in commands and not skip("simulate")):
            target = record if not record.exists() else scratch / "simulate-out.csv"
            wall, rss = measure(cli + ["simulate", "paper-sim", "--steps", str(N), "--seed", "1", "--out", str(target)])
            row(N, "simulate", wall, rss)
            rates["simulate"] = wall / N
            if target != record:
                target.unlink()
        out = scratch / "out.csv"
        for what, method in jobs:
            if what == "simulate" or skip(what):
                continue
            if method is not None:
                argv = cli + ["estimate", "paper-sim", "--data", str(record), "--method", method, "--out", str(out)]
            else:
                argv = cli + ["track", "paper-sim", "--data", str(record), "--out", str(out), "--alarm", "0.5"]
            wall, rss = measure(argv)
            row(N, what, wall, rss)
            rates[what] = wall / N
        out.unlink(missing_ok=True)
        if args.baseline_rows and N == int(args.baseline_rows):
            wall, rss = measure([sys.executable, "-c", ONE_SHOT, str(record), str(out), "kf"])
            row(N, "one-shot estimate kf (before)", wall, rss)
            out.unlink()

    print()
    print("| rows | command | wall time (s) | peak RSS (MB) | k rows/s |")
    print("|---:|---|---:|---:|---:|")
    for N, what, wall, rss, rate in table:
        print(f"| {N:,} | {what} | {wall} | {rss} | {rate} |")


if __name__ == "__main__":
    main()
