"""Time per step of the filters called from C (examples/c/build/bench, through
include/sandlash.h and the static library) against the Python API
(``sandlash.estimate``, one call over the whole record, and ``StreamingFilter.step``,
one call per sample), in the same run on the same record; and the state sizes.

    .venv/bin/python benchmarks/bench_c.py [--steps 20000] [--repeats 5] [--system paper-sim]

Builds examples/c first (``make -C examples/c``: the static library in release, then
cc -O2). Prints a Markdown table: ns per step of each and the ratios.
"""

from __future__ import annotations

import argparse
import pathlib
import subprocess
import sys
import tempfile
import time

import numpy as np

import sandlash
from sandlash import io, scenarios

ROOT = pathlib.Path(__file__).resolve().parent.parent
METHODS = ("mkf", "skf", "kf", "ukf")


def main() -> None:
    """Builds the C benchmark, runs it and the Python API on one record, prints the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--system", default="paper-sim")
    args = ap.parse_args()
    sc = scenarios.get(args.system) if args.system in scenarios.NAMES else io.load_scenario(args.system)
    s = sc.system
    u = 5.0 * np.sin(0.05 * np.arange(args.steps)) if sc.u.shape[0] < args.steps else sc.u[:args.steps]
    traj = sandlash.simulate(s, u, x0=sc.x0, seed=1)
    y = np.asarray(traj.y, dtype=float).reshape(args.steps, s.p)
    sandlash_cli = pathlib.Path(sys.executable).parent / "sandlash"
    with tempfile.TemporaryDirectory() as tmp:
        header = pathlib.Path(tmp) / "model.h"
        subprocess.run([str(sandlash_cli), "codegen", args.system, "--out", str(header), "--quiet"], check=True,
                       stdout=subprocess.DEVNULL)
        build = pathlib.Path(tmp) / "build"
        subprocess.run(["make", "-C", str(ROOT / "examples" / "c"), "--quiet", f"MODEL={header}", f"BUILD={build}",
                        f"SANDLASH={sandlash_cli}", str(build / "bench")], check=True, stdout=subprocess.DEVNULL)
        data = pathlib.Path(tmp) / "data.csv"
        names = ["y"] if s.p == 1 else [f"y_{j + 1}" for j in range(s.p)]
        io.write_csv(data, ["u", *names], [u, *y.T])
        with open(data) as stdin:
            out = subprocess.run([str(build / "bench"), str(args.repeats)], stdin=stdin, check=True,
                                 capture_output=True, text=True).stdout
    c = {k: float(v) for k, v in (line.split() for line in out.splitlines())}
    print(f"{args.system}: n = {s.n}, p = {s.p}, {args.steps} steps, best of {args.repeats}")
    print(f"state sizes: model {int(c['model_bytes'])} B, filter buffer for mkf/skf/kf {int(c['switched_bytes'])} B, "
          f"for ukf {int(c['ukf_bytes'])} B, for any method or the tracker {int(c['filter_bytes'])} B\n")
    print("| method | C step (ns) | Python `estimate` (ns/step) | Python `StreamingFilter.step` (ns/step) "
          "| estimate / C | step / C |")
    print("|---|---:|---:|---:|---:|---:|")
    for method in METHODS:
        best = np.inf
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            sandlash.estimate(s, u, y, method, x0=sc.prior_x0, P0=sc.prior_P0)
            best = min(best, time.perf_counter() - t0)
        batch = 1e9 * best / (args.steps - 1)
        f = sandlash.StreamingFilter(s, method, x0=sc.prior_x0, P0=sc.prior_P0)
        n_stream = min(args.steps - 1, 5000)
        t0 = time.perf_counter()
        for k in range(1, n_stream + 1):
            f.step(u[k - 1], y[k])
        stream = 1e9 * (time.perf_counter() - t0) / n_stream
        cs = c[method]
        print(f"| {method} | {cs:.0f} | {batch:.0f} | {stream:.0f} | {batch / cs:.2f} | {stream / cs:.1f} |")


if __name__ == "__main__":
    main()
