"""`sandlash compare --input u.csv` on long records: wall time and peak memory of the
streamed Monte Carlo runs at 1, 5 and 20 million rows, against the whole-array path
compare used before (issue 10, item 6).

    .venv/bin/python benchmarks/bench_compare_stream.py [--rows 1e6,5e6,2e7]
        [--scratch DIR] [--max-seconds 900] [--baseline-rows 1e5,2e5,1e6]
        [--methods kf] [--reference kf] [--runs 1] [--workers 1]

The command timed is

    sandlash compare paper-sim --input u.csv --methods kf --reference kf --runs 1 \\
        --workers 1 --out DIR

(the cheapest meaningful comparison: one filter, which is its own reference; the
options change it), as a child process: its peak resident memory is the child's ``ru_maxrss`` (``os.wait4``),
its time the wall clock. ``u.csv`` is one column ``u = 5 sin(0.05 k)`` (paper-sim's
input, repeated), written once per length into the scratch folder (default
``$TMPDIR/sandlash-bench-compare``, never the repository) and reused by a later run.

The baseline is the path compare took before it streamed, in one child process: the
column read whole (``stream.read_u``), the whole trajectory simulated, every method's
whole ``estimate``, then ``rmse``, ``nees``, ``nis`` over the whole arrays. It is run
at ``--baseline-rows`` lengths; its memory grows linearly with N, so the bytes per row
are the slope between the two longest baseline lengths, and the line through them
gives the baseline's memory at any N (printed for each length of ``--rows``).

A length whose streamed command would, at the rate of the shorter ones, take longer
than ``--max-seconds`` is not run: its predicted time is printed instead.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BEFORE = """
import sys, time
import numpy as np
import sandlash
from sandlash import stream
from sandlash.compare import parse_methods
from sandlash.evaluate import nees, nis, rmse
sc = sandlash.scenarios.get("paper-sim")
u = stream.read_u(sys.argv[1])
methods, reference = parse_methods(sys.argv[2]), parse_methods(sys.argv[3])[0]
specs = [s for s in methods if s.label != reference.label] + [reference]
child = np.random.SeedSequence(0).spawn(1)[0]
traj = sandlash.simulate(sc.system, u, seed=np.random.default_rng(child), x0=sc.x0)
for spec in specs:
    est = spec.run(sc, traj, 1)
    print(spec.label, rmse(est.x, traj.x, skip=1), rmse(est.x, traj.x_clean, skip=1),
          np.nanmean(nees(est, traj.x)[1:]), np.nanmean(nis(est)[1:]))
"""


def measure(argv: list[str]) -> tuple[float, float]:
    """Runs a child process; returns (wall seconds, peak RSS in MB)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    code = os.waitstatus_to_exitcode(status)
    err = proc.stderr.read().decode() if proc.stderr else ""
    if code != 0:
        raise SystemExit(f"{' '.join(argv)} failed ({code}): {err.strip()}")
    return wall, usage.ru_maxrss / 1024.0  # kB on Linux


WRITE_U = """
import sys
import numpy as np
path, rows = sys.argv[1], int(sys.argv[2])
with open(path, "w") as f:
    f.write("u\\n")
    for k0 in range(0, rows, 1 << 20):
        u = 5.0 * np.sin(0.05 * np.arange(k0, min(rows, k0 + (1 << 20))))
        f.write("\\n".join(map(repr, u.tolist())) + "\\n")
"""


def write_u(path: Path, rows: int) -> None:
    """u = 5 sin(0.05 k), k = 0 .. rows-1, one column, written by a child process (a
    child's peak RSS counts the pages it shares with this process when it is forked,
    so this one stays small)."""
    tmp = path.with_suffix(".part")
    subprocess.run([sys.executable, "-c", WRITE_U, str(tmp), str(rows)], check=True)
    tmp.replace(path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", default="1e6,5e6,2e7", help="record lengths of the streamed command, comma-separated")
    ap.add_argument("--scratch", default=os.path.join(tempfile.gettempdir(), "sandlash-bench-compare"))
    ap.add_argument("--max-seconds", type=float, default=900.0, help="skip a length predicted to take longer")
    ap.add_argument("--baseline-rows", default="1e5,2e5,1e6",
                    help="lengths of the whole-array baseline, comma-separated (the last two give its slope)")
    ap.add_argument("--methods", default="kf")
    ap.add_argument("--reference", default="kf")
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--workers", type=int, default=1)
    args = ap.parse_args()
    scratch = Path(args.scratch)
    scratch.mkdir(parents=True, exist_ok=True)
    cli = [sys.executable, "-m", "sandlash.cli"]
    table: list[tuple[str, ...]] = []

    def record(N: int) -> Path:
        path = scratch / f"u-{N}.csv"
        if not path.exists():
            write_u(path, N)
        return path

    def row(N: int, what: str, wall: float, rss: float) -> None:
        table.append((f"{N:,}", what, f"{wall:.1f}", f"{rss:.0f}"))
        print(f"{N:>10}  {what:<40} {wall:8.1f} s {rss:8.0f} MB", flush=True)

    baseline: list[tuple[int, float]] = []
    for N in sorted(int(float(r)) for r in args.baseline_rows.split(",") if r.strip() and float(r) > 0):
        wall, rss = measure([sys.executable, "-c", BEFORE, str(record(N)), args.methods, args.reference])
        row(N, "before: whole arrays", wall, rss)
        baseline.append((N, rss))

    rate = None  # seconds per row of the streamed command, from the last length run
    for N in (int(float(r)) for r in args.rows.split(",")):
        if rate is not None and rate * N > args.max_seconds:
            table.append((f"{N:,}", "streamed", f"~{rate * N:.0f} (predicted, not run)", "-"))
            print(f"{N:>10}  streamed: not run, about {rate * N:.0f} s at the rate of the shorter record", flush=True)
            continue
        out = scratch / "cmp"
        shutil.rmtree(out, ignore_errors=True)
        wall, rss = measure(cli + ["compare", "paper-sim", "--input", str(record(N)), "--methods", args.methods,
                                   "--reference", args.reference, "--runs", str(args.runs),
                                   "--workers", str(args.workers), "--out", str(out)])
        row(N, "streamed", wall, rss)
        rate = wall / N
        shutil.rmtree(out, ignore_errors=True)

    if len(baseline) >= 2:
        (n0, m0), (n1, m1) = baseline[-2], baseline[-1]
        slope = (m1 - m0) / (n1 - n0)
        print(f"\nbefore: {slope * 1024 * 1024:.0f} bytes a row (slope between {n0:,} and {n1:,} rows)")
        for N in (int(float(r)) for r in args.rows.split(",")):
            predicted = m1 + slope * (N - n1)
            if N != n1:
                table.append((f"{N:,}", "before: whole arrays (extrapolated)", "-", f"~{predicted:.0f}"))

    print()
    print("| rows | path | wall time (s) | peak RSS (MB) |")
    print("|---:|---|---:|---:|")
    for cells in table:
        print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
