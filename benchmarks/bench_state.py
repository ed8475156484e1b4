"""The streaming filter's chunk run against its step loop, and what a checkpoint costs.

    python benchmarks/bench_state.py [--scenario paper-xaxis] [--steps 20000]

For each method, on one simulated record: time per step of ``StreamingFilter.step``
called row by row from Python (the baseline), of ``StreamingFilter.run`` over the record
in chunks of ``--chunk`` rows, and of one ``estimate()`` over the whole record (best of
``--repeat``; the ratio is step loop / chunked run, in the same process). Then, after
the record, the checkpoint's size, and the time to take it, restore it
(``StreamingFilter.from_checkpoint``), pickle and unpickle the filter, and
``copy.deepcopy`` it.
"""

from __future__ import annotations

import argparse
import copy
import pickle
import platform
import time

import sandlash
from sandlash.compare import parse_methods


def best(fn, repeat: int) -> float:
    t = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        t = min(t, time.perf_counter() - t0)
    return t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="paper-xaxis")
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--chunk", type=int, default=8192)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--methods", default="mkf,skf,kf,ukf,rbpf:200,pf:1000")
    args = ap.parse_args()
    sc = sandlash.scenarios.get(args.scenario)
    u = sc.input.generate(args.steps)
    tr = sandlash.simulate(sc.system, u, seed=0, x0=sc.x0)
    N = args.steps
    print(f"{sc.name}, {N} steps, chunks of {args.chunk}, {platform.machine()}, Python {platform.python_version()}; "
          f"best of {args.repeat}")
    print(f"{'method':<10} {'step loop':>12} {'chunked run':>12} {'estimate':>12} {'ratio':>7}   "
          f"{'checkpoint':>10} {'take':>9} {'restore':>9} {'pickle':>9} {'deepcopy':>9}")
    for spec in parse_methods(args.methods):
        kw = {"particles": spec.particles} if spec.particles else {}

        def make():
            return sandlash.StreamingFilter(sc.system, spec.method, x0=sc.prior_x0, P0=sc.prior_P0, **kw)

        def loop():
            f = make()
            for k in range(N - 1):
                f.step(tr.u[k], tr.y[k + 1])

        def chunked():
            f = make()
            for a in range(1, N, args.chunk):
                b = min(a + args.chunk, N)
                f.run(tr.u[a - 1:b - 1], tr.y[a:b])

        t_loop = best(loop, args.repeat) / (N - 1)
        t_run = best(chunked, args.repeat) / (N - 1)
        t_est = best(lambda: sandlash.estimate(sc.system, tr.u, tr.y, spec.method, x0=sc.prior_x0, P0=sc.prior_P0,
                                               **kw), args.repeat) / N
        f = make()
        f.run(tr.u[:-1], tr.y[1:])
        data = f.checkpoint()
        t_take = best(f.checkpoint, args.repeat)
        t_restore = best(lambda: sandlash.StreamingFilter.from_checkpoint(data, sc.system), args.repeat)
        t_pickle = best(lambda: pickle.loads(pickle.dumps(f)), args.repeat)
        t_copy = best(lambda: copy.deepcopy(f), args.repeat)
        print(f"{spec.label:<10} {t_loop * 1e6:>9.2f} us {t_run * 1e6:>9.2f} us {t_est * 1e6:>9.2f} us "
              f"{t_loop / t_run:>6.1f}x   {len(data):>8} B {t_take * 1e6:>6.0f} us {t_restore * 1e6:>6.0f} us "
              f"{t_pickle * 1e6:>6.0f} us {t_copy * 1e6:>6.0f} us")


if __name__ == "__main__":
    main()
