"""Records that start anywhere: the play referred to the input from paper-xaxis-style
records (random binary input, Q = 1e-5 I, R = 1e-4) that start at rest, and from the
same kind of record started in motion (the first CUT samples of a longer simulation
cut off) with 1.7 added to y (an encoder's zero). One JSON line per identification:
the play with its standard error, the truth, z = (estimate - truth) / std, and the z
of every parameter the record determines (all but the split of the band into d1, d2
when offsets are estimated), for the coverage of the nominal 95 % intervals.

    python examples/identification_records.py --seeds 0-9 --modes rest,motion [--rounds 1]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
import warnings

import numpy as np

import sandlash
from sandlash import scenarios
from sandlash.inputs import random_binary

TRUTH = np.array([0.4084, 0.0943, 0.1589, 0.2581, 0.1119, 0.9895, 0.1486, 0.4981, 0.4771, 0.63])
CUT = 700
OFFSET = 1.7


def record(seed: int, mode: str, steps: int) -> tuple[np.ndarray, np.ndarray]:
    system = dataclasses.replace(scenarios.paper_xaxis().system, Q=1e-5 * np.eye(4), R=1e-4 * np.eye(1))
    u = random_binary(steps + CUT, seed=100 + seed)
    y = sandlash.simulate(system, u, seed=200 + seed).y[:, 0]
    if mode == "rest":
        return u[:steps], y[:steps]
    return u[CUT:], y[CUT:] + OFFSET


def true_play(theta: np.ndarray) -> float:
    d1, m2, d2 = theta[4:7]
    A = np.array([[0.0, 1.0], theta[0:2]])
    g1 = float(np.linalg.solve(np.eye(2) - A, theta[2:4])[0])
    return 2.0 * (d1 + m2 * d2) / ((1.0 + m2) * g1)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="0-4")
    ap.add_argument("--modes", default="rest,motion")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--old", action="store_true", help="the pipeline before issue 11 (no play property)")
    args = ap.parse_args()
    a, _, b = args.seeds.partition("-")
    seeds = range(int(a), int(b or a) + 1)
    from sandlash.identify import IdentificationError, identify

    truth = true_play(TRUTH)
    for mode in args.modes.split(","):
        for seed in seeds:
            u, y = record(seed, mode, args.steps)
            t = time.time()
            row: dict = dict(mode=mode, seed=seed, truth=truth)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                try:
                    res = identify(u, y, (2, 2), dt=0.02, rounds=args.rounds, seed=seed)
                    status = "ok"
                except IdentificationError as exc:
                    res, status = exc.result, f"refused: {exc.kind}"
            row.update(status=status, seconds=round(time.time() - t, 1))
            if res is not None:
                play = true_play(res.theta) if args.old else res.play_u
                row["play_u"] = play
                if not args.old and status == "ok":
                    row["play_u_std"] = res.play_u_std
                    row["z_play"] = (play - truth) / res.play_u_std
                    keep = [i for i in range(10) if i not in (4, 6)]  # not d1, d2 (the split)
                    row["z_theta"] = [float((res.theta[i] - TRUTH[i]) / res.se[i]) for i in keep]
                    row["offsets"] = list(res.offsets)
            print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
