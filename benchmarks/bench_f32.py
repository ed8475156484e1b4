"""The f32 firmware build of the filters against the f64 one, on the same record:
examples/c's ``estimate`` built twice (``make -C examples/c`` and ``make -C examples/c
REAL=f32 CAPACITY=max-states-4,max-outputs-1``), run on one simulated record of a
system, and the largest difference of the estimates per state, relative to the
state's range over the record and to the f64 filter's own posterior standard
deviation at each step.

    .venv/bin/python benchmarks/bench_f32.py [--system paper-xaxis] [--steps 5000] [--seed 1]
                                             [--capacity max-states-4,max-outputs-1]

Prints a Markdown table per method and state: max |x_f32 - x_f64|, that over the
state's range (max - min of the simulated true state), and max over k of
|x_f32(k) - x_f64(k)| / std_f64(k); the rows where the zones differ; and the RMS
error against the true state of each build.
"""

from __future__ import annotations

import argparse
import pathlib
import subprocess
import sys
import tempfile

import numpy as np

import sandlash
from sandlash import io, scenarios

ROOT = pathlib.Path(__file__).resolve().parent.parent
METHODS = ("mkf", "skf", "kf", "ukf")


def _run(program: pathlib.Path, method: str, data: pathlib.Path, n: int) -> np.ndarray:
    """The rows of ``estimate METHOD < data``: k, x̂ (n), zone, updated."""
    with open(data) as stdin:
        out = subprocess.run([str(program), method], stdin=stdin, check=True, capture_output=True, text=True).stdout
    table = np.array([[float(c) for c in line.split(",")] for line in out.splitlines()[1:]])
    assert table.shape[1] == n + 3, table.shape
    return table


def main() -> None:
    """Builds both programs, runs them on one record and prints the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--system", default="paper-xaxis")
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--capacity", default="max-states-4,max-outputs-1")
    args = ap.parse_args()
    sc = scenarios.get(args.system) if args.system in scenarios.NAMES else io.load_scenario(args.system)
    s = sc.system
    u = 3.0 * np.sin(0.05 * np.arange(args.steps)) if sc.u.shape[0] < args.steps else sc.u[:args.steps]
    u = np.asarray(u, dtype=float)
    traj = sandlash.simulate(s, u, x0=sc.x0, seed=args.seed)
    y = np.asarray(traj.y, dtype=float).reshape(args.steps, s.p)
    x_true = np.asarray(traj.x, dtype=float).reshape(args.steps, s.n)
    sandlash_cli = pathlib.Path(sys.executable).parent / "sandlash"
    with tempfile.TemporaryDirectory() as tmp:
        header = pathlib.Path(tmp) / "model.h"
        subprocess.run([str(sandlash_cli), "codegen", args.system, "--out", str(header), "--quiet"], check=True,
                       stdout=subprocess.DEVNULL)
        programs = {}
        for real, extra in (("f64", []), ("f32", ["REAL=f32", f"CAPACITY={args.capacity}"])):
            build = pathlib.Path(tmp) / f"build-{real}"
            subprocess.run(["make", "-C", str(ROOT / "examples" / "c"), "--quiet", f"MODEL={header}", f"BUILD={build}",
                            f"SANDLASH={sandlash_cli}", *extra, str(build / "estimate")], check=True,
                           stdout=subprocess.DEVNULL)
            programs[real] = build / "estimate"
        data = pathlib.Path(tmp) / "data.csv"
        names = ["y"] if s.p == 1 else [f"y_{j + 1}" for j in range(s.p)]
        io.write_csv(data, ["u", *names], [u, *y.T])
        rows = {(real, m): _run(prog, m, data, s.n) for real, prog in programs.items() for m in METHODS}
    span = x_true.max(axis=0) - x_true.min(axis=0)
    print(f"{args.system}: n = {s.n}, p = {s.p}, {args.steps} steps (seed {args.seed}); f32 build: "
          f"{args.capacity},f32; f64: the default build\n")
    print("| method | state | max abs diff | / state's range | max diff / f64 std | RMS err f64 | RMS err f32 |")
    print("|---|---|---:|---:|---:|---:|---:|")
    zones = []
    for m in METHODS:
        t64, t32 = rows[("f64", m)], rows[("f32", m)]
        x64, x32 = t64[:, 1:1 + s.n], t32[:, 1:1 + s.n]
        est = sandlash.estimate(s, u, y, m, x0=sc.prior_x0, P0=sc.prior_P0)
        # the f64 program is the Python API's filter (tests/test_ffi_c.py): its std is this one's
        assert np.max(np.abs(est.x - x64) / np.maximum(1.0, np.abs(est.x))) <= 1e-12
        std = np.asarray(est.std, dtype=float)
        diff = np.abs(x32 - x64)
        # row 0 is the prior (the same in both); the std is positive at every later row
        by_std = np.max(diff[1:] / std[1:], axis=0)
        for i, name in enumerate(s.state_names):
            rms64 = np.sqrt(np.mean((x64[1:, i] - x_true[1:, i]) ** 2))
            rms32 = np.sqrt(np.mean((x32[1:, i] - x_true[1:, i]) ** 2))
            print(f"| {m} | {name} | {diff[:, i].max():.2e} | {diff[:, i].max() / span[i]:.2e} | {by_std[i]:.2e} "
                  f"| {rms64:.4g} | {rms32:.4g} |")
        zones.append(f"{m} {int(np.sum(t64[:, 1 + s.n] != t32[:, 1 + s.n]))}")
    print(f"\nrows whose zone differs (of {args.steps}): " + ", ".join(zones))


if __name__ == "__main__":
    main()
