"""Throughput of sandlash fleet identify and fleet track on an embedded Dask LocalCluster.

    .venv/bin/python benchmarks/bench_fleet.py                      # 1 and 2 workers, 2..8 records
    .venv/bin/python benchmarks/bench_fleet.py --workers 1,2 --records 4,8 --steps 400 --track-steps 20000

Records are simulated from examples/systems/xaxis-identification.toml (one record per
axis, a different noise seed each). For each worker count the cluster is started once
(its start-up is timed apart), then fleet identify runs on a fresh output folder for
each record count, then once more on the same folder (every axis skipped: the cost of
the hashes and the bookkeeping alone), then fleet track runs on longer records with the
identified models. Printed: seconds, records per minute, and the fit t = a + b N of the
identification times over the record counts (a: the fixed cost of a run, b: seconds per
record). The figures depend on the machine's load: compare worker counts measured in the
same run.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "python"))

import sandlash  # noqa: E402
from sandlash import fleet, io  # noqa: E402

SYSTEM = ROOT / "examples" / "systems" / "xaxis-identification.toml"


def _records(folder: Path, count: int, steps: int, seed0: int) -> list[str]:
    sc = io.load_scenario(SYSTEM)
    paths = []
    for i in range(count):
        # the system file's input (random binary, one sample per level), each axis its own noise
        u = sc.input.generate(steps)
        traj = sandlash.simulate(sc.system, u, seed=seed0 + i, x0=sc.x0)
        path = folder / f"axis{i:03d}.csv"
        io.write_csv(path, ["t", "u", "y"], [np.arange(steps) * sc.system.dt, traj.u, traj.y[:, 0]])
        paths.append(str(path))
    return paths


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--workers", default="1,2", help="worker counts, e.g. 1,2")
    ap.add_argument("--records", default="2,4,8", help="record counts, e.g. 2,4,8")
    ap.add_argument("--steps", type=int, default=400, help="rows of each identification record")
    ap.add_argument("--track-steps", type=int, default=20000, help="rows of each tracking record")
    args = ap.parse_args()
    workers = [int(w) for w in args.workers.split(",")]
    counts = [int(n) for n in args.records.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp)
        (base / "id").mkdir()
        (base / "tr").mkdir()
        ident = _records(base / "id", max(counts), args.steps, 3)
        track = _records(base / "tr", max(counts), args.track_steps, 5000)
        print(f"{os.cpu_count()} cores; load average {os.getloadavg()[0]:.1f}; identification records of "
              f"{args.steps} rows, tracking records of {args.track_steps} rows")
        options = fleet.IdentifyOptions(orders=(2, 2))
        for w in workers:
            t0 = time.perf_counter()
            with fleet.dask_client(None, w) as client:
                start = time.perf_counter() - t0
                print(f"\n{w} worker{'s' if w > 1 else ''}: cluster start {start:.1f} s")
                times = []
                for n in counts:
                    out = base / f"out-{w}-{n}"
                    t = time.perf_counter()
                    run = fleet.identify_fleet(ident[:n], out, options, client)
                    s = time.perf_counter() - t
                    times.append(s)
                    ok = sum(r["status"] == "ok" for r in run.rows)
                    print(f"  fleet identify, {n:3d} records: {s:6.1f} s, {60 * n / s:6.1f} records/min "
                          f"({ok} ok; task seconds summed {sum(r['seconds'] for r in run.rows):.1f})")
                t = time.perf_counter()
                run = fleet.identify_fleet(ident[:counts[-1]], base / f"out-{w}-{counts[-1]}", options, client)
                print(f"  rerun, {counts[-1]} records all skipped: {time.perf_counter() - t:.2f} s "
                      f"({run.reused} axes reused)")
                if len(counts) > 1:
                    b, a = np.polyfit(counts, times, 1)
                    print(f"  fit: t = {a:.1f} s + {b:.2f} s x records")
                n = counts[-1]
                t = time.perf_counter()
                run = fleet.track_fleet(base / f"out-{w}-{n}" / fleet.MODELS, track[:n], base / f"track-{w}",
                                        fleet.TrackOptions(alarm=0.3), client)
                s = time.perf_counter() - t
                rows = n * args.track_steps
                print(f"  fleet track, {n} records of {args.track_steps} rows: {s:.1f} s, {60 * n / s:.1f} "
                      f"records/min, {rows / s / 1e3:.0f} k rows/s ({run.failed} failed)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
