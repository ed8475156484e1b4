"""Records in and out through Arrow: `sandlash estimate --method kf` on a long u, y
record, CSV and Parquet, against the code before Arrow (the base commit) in the same run.

    .venv/bin/python benchmarks/bench_io.py [--rows 2e6] [--base add3ff6] [--scratch DIR]
        [--skip-base]

The record is paper-sim simulated for ``--rows`` steps, its columns u and y written by
``sandlash.io.write_csv`` (``record.csv``) and as Parquet (``record.parquet``) into the
scratch folder (default ``$TMPDIR/sandlash-bench-io``). Each command runs as a child
process, timed by the wall clock:

* ``before``: the package's Python source at ``--base`` (``git archive``), with this
  build's extension module copied beside it (the Rust core is unchanged), on
  ``PYTHONPATH``: the pure-Python CSV reader and ``repr`` writer.
* ``after``: this tree, CSV in and out, and Parquet in and out.

It also times reading alone (``sandlash.io.read_column_chunks`` over u and y, the
streaming commands' reader) in rows per second, before and after. The table is printed
in Markdown (docs/io.md quotes it).
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

READ = """
import sys, time
from sandlash import io
path = sys.argv[1]
t0 = time.perf_counter()
rows = 0
for chunk in io.read_column_chunks(path, lambda t: [io.ColumnSpec("u", False, "the input u"),
                                                    io.ColumnSpec("y", True, "a measurement")]):
    rows += chunk.rows
print(rows, time.perf_counter() - t0)
"""


def base_tree(commit: str, scratch: Path) -> Path:
    """The package's Python source at ``commit`` with this build's extension module:
    the folder to put on PYTHONPATH."""
    import sandlash._core as core

    dest = scratch / f"base-{commit}"
    if not (dest / "sandlash").is_dir():
        tmp = scratch / f".base-{commit}.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", commit, "python/sandlash"], check=True,
                                 capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(tmp)], input=archive, check=True)
        shutil.copy2(core.__file__, tmp / "python" / "sandlash" / Path(core.__file__).name)
        shutil.rmtree(dest, ignore_errors=True)
        os.rename(tmp / "python", dest)
        shutil.rmtree(tmp, ignore_errors=True)
    return dest


PEAK_MB: dict[str, float] = {}  # each case's child's peak resident memory


def run(argv: list[str], env: dict[str, str]) -> tuple[float, str]:
    """Runs a child process; (wall seconds, its stdout). Its peak resident memory
    (``ru_maxrss`` from ``os.wait4``) is kept in PEAK_MB["last"]."""
    t0 = time.perf_counter()
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        proc = subprocess.Popen(argv, env=env, stdout=out, stderr=err)
        _, status, usage = os.wait4(proc.pid, 0)
        seconds = time.perf_counter() - t0
        out.seek(0)
        err.seek(0)
        code = os.waitstatus_to_exitcode(status)
        if code != 0:
            raise SystemExit(f"{' '.join(argv)} failed ({code}):\n{err.read().decode()}")
        PEAK_MB["last"] = usage.ru_maxrss / 1024.0
        return seconds, out.read().decode()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=float, default=2e6)
    ap.add_argument("--base", default="add3ff6", help="the commit timed as 'before'")
    ap.add_argument("--scratch", type=Path, default=Path(tempfile.gettempdir()) / "sandlash-bench-io")
    ap.add_argument("--skip-base", action="store_true", help="time only this tree")
    args = ap.parse_args()
    rows = int(args.rows)

    import numpy as np

    import sandlash
    from sandlash import io

    scratch = args.scratch
    scratch.mkdir(parents=True, exist_ok=True)
    csv_in, pq_in = scratch / f"record-{rows}.csv", scratch / f"record-{rows}.parquet"
    if not csv_in.exists() or not pq_in.exists():
        sc = sandlash.scenarios.get("paper-sim")
        u = np.resize(sc.u, rows)
        traj = sandlash.simulate(sc.system, u, seed=1, x0=sc.x0)
        io.write_csv(csv_in, ["u", "y"], [traj.u, traj.y[:, 0]])
        io.write_csv(pq_in, ["u", "y"], [traj.u, traj.y[:, 0]])
    env_after = dict(os.environ, PYTHONPATH=str(ROOT / "python"))
    cli = [sys.executable, "-c", "import sys; from sandlash.cli import main; sys.exit(main())"]
    est = ["estimate", "paper-sim", "--method", "kf"]
    results: list[tuple[str, float, str, float]] = []

    if not args.skip_base:
        base = base_tree(args.base, scratch)
        env_before = dict(os.environ, PYTHONPATH=str(base))
        check = subprocess.run([sys.executable, "-c", "import sandlash; print(sandlash.__file__)"], env=env_before,
                               capture_output=True, text=True, check=True).stdout.strip()
        assert check.startswith(str(base)), check
        seconds, out = run([sys.executable, "-c", READ, str(csv_in)], env_before)
        results.append(("before: read u, y (CSV, Python parser)", float(out.split()[1]), "read", PEAK_MB["last"]))
        seconds, _ = run(cli + est + ["--data", str(csv_in), "--out", str(scratch / "before.csv")], env_before)
        results.append(("before: estimate --method kf, CSV in, CSV out", seconds, "estimate", PEAK_MB["last"]))

    seconds, out = run([sys.executable, "-c", READ, str(csv_in)], env_after)
    results.append(("after: read u, y (CSV, Arrow)", float(out.split()[1]), "read", PEAK_MB["last"]))
    seconds, out = run([sys.executable, "-c", READ, str(pq_in)], env_after)
    results.append(("after: read u, y (Parquet)", float(out.split()[1]), "read", PEAK_MB["last"]))
    seconds, _ = run(cli + est + ["--data", str(csv_in), "--out", str(scratch / "after.csv")], env_after)
    results.append(("after: estimate --method kf, CSV in, CSV out", seconds, "estimate", PEAK_MB["last"]))
    seconds, _ = run(cli + est + ["--data", str(pq_in), "--out", str(scratch / "after.parquet")], env_after)
    results.append(("after: estimate --method kf, Parquet in, Parquet out", seconds, "estimate", PEAK_MB["last"]))
    if not args.skip_base:
        same = (scratch / "before.csv").read_bytes() == (scratch / "after.csv").read_bytes()
        print(f"the estimates written before and after are {'byte for byte the same' if same else 'DIFFERENT'}")
        (scratch / "before.csv").unlink()

    print(f"\n{rows} rows of u, y (paper-sim); {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} cores; Python {platform.python_version()}\n")
    base_of = {kind: s for name, s, kind, _ in results if name.startswith("before")}
    print("| case | seconds | rows per second | vs before | peak memory |")
    print("|---|---:|---:|---:|---:|")
    for name, s, kind, mb in results:
        ratio = f"{base_of[kind] / s:.1f}x" if kind in base_of else ""
        print(f"| {name} | {s:.2f} | {rows / s:,.0f} | {ratio} | {mb:.0f} MB |")


if __name__ == "__main__":
    main()
