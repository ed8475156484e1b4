"""The -log L, the starts and the CPU time of ``identify`` on each data set of the
identification study's first table (examples/identification_study.py: the paper's X
axis, Q = 1e-5 I, R = 1e-4, 5000 samples of a random binary input per set, the same
seeds), one line per set, to compare two versions of the search on the same records:

    PYTHONPATH=/path/to/old/python taskset -c 1 python benchmarks/identify_sets.py --out old.csv
    taskset -c 1 python benchmarks/identify_sets.py --out new.csv
    python benchmarks/identify_sets.py --compare old.csv new.csv

(add ``--no-offset`` to the first two for y's zero known; ``--input
square-plus-sine`` identifies the paper's own input instead, 5000 samples, the same
noise seeds). The CPU time is this process's (identify runs on one thread).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import sys
import time
import warnings

import numpy as np


def run(sets: int, offsets: bool, out: str, kind: str = "random-binary") -> int:
    import sandlash
    from sandlash import scenarios
    from sandlash.identify import IdentificationError, identify
    from sandlash.inputs import random_binary, square_plus_sine

    base = scenarios.paper_xaxis().system
    system = dataclasses.replace(base, Q=1e-5 * np.eye(4), R=1e-4 * np.eye(1))
    rows = []
    print(f"# {sandlash.__file__}", file=sys.stderr)
    for index in range(sets):
        # the study's records (examples/identification_study.py, one_set)
        u = random_binary(5000, seed=1000 + index) if kind == "random-binary" else square_plus_sine(5000)
        y = sandlash.simulate(system, u, seed=2000 + index).y[:, 0]
        c0 = time.process_time()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                res = identify(u, y, (2, 2), dt=base.dt, seed=index, rounds=3, offsets=offsets)
                status = "ok"
            except IdentificationError as exc:
                res, status = exc.result, exc.kind
        rows.append(dict(set=index, nll=f"{res.nll:.4f}", starts=res.starts,
                         cpu=f"{time.process_time() - c0:.2f}", status=status))
        print(",".join(str(v) for v in rows[-1].values()), file=sys.stderr)
    with open(out, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return 0


def compare(a_path: str, b_path: str) -> int:
    def read(path: str) -> list[dict]:
        with open(path, newline="") as fh:
            return list(csv.DictReader(fh))

    a, b = read(a_path), read(b_path)
    print(f"| set | -log L, {a_path} | starts | CPU | -log L, {b_path} | starts | CPU | difference |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|")
    diffs = []
    for x, y in zip(a, b):
        d = float(y["nll"]) - float(x["nll"])
        diffs.append(d)
        print(f"| {x['set']} | {float(x['nll']):.2f} | {x['starts']} | {x['cpu']} s | {float(y['nll']):.2f} | "
              f"{y['starts']} | {y['cpu']} s | {d:+.2f} |")
    diffs_ = np.array(diffs)
    print(f"\nthe second lower in {int((diffs_ < 0).sum())} sets (by up to {-diffs_.min():.2f}), higher in "
          f"{int((diffs_ > 0).sum())} (by up to {diffs_.max():.2f}); CPU per set "
          f"{np.mean([float(x['cpu']) for x in a]):.2f} s against {np.mean([float(y['cpu']) for y in b]):.2f} s")
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--sets", type=int, default=20)
    parser.add_argument("--no-offset", action="store_true", help="y's zero known (identify's offsets=False)")
    parser.add_argument("--input", choices=("random-binary", "square-plus-sine"), default="random-binary")
    parser.add_argument("--out", default="identify_sets.csv")
    parser.add_argument("--compare", nargs=2, metavar=("A.csv", "B.csv"))
    args = parser.parse_args()
    if args.compare:
        return compare(*args.compare)
    return run(args.sets, not args.no_offset, args.out, args.input)


if __name__ == "__main__":
    raise SystemExit(main())
