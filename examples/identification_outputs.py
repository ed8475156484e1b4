"""Identification from the load encoder alone and from the motor and the load encoder,
on one record (docs/identification.md, "With the motor encoder").

One noisy random binary record of examples/systems/xaxis-motor-load.toml (the X axis
with a motor encoder y_1 = o and encoder zeros 1.7 and -0.5) is identified twice: with
``outputs=(1, 1)`` from both columns and with the default ``(0, 1)`` from the load
column alone, each from a start 2 % off the truth (normalised as its structure says)
and one round, as the fixture of tests/test_identify_outputs.py does. Prints the play
referred to the input with its standard error, the time, and both tables against the
truth.

    .venv/bin/python examples/identification_outputs.py [--samples 1500] [--seed 5]
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import time

import numpy as np

import sandlash
from sandlash import io
from sandlash.identify import Structure, identify, normalise
from sandlash.identify.records import play
from sandlash.inputs import random_binary


def main() -> None:
    """Runs the comparison and prints it."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=1500, help="record length (default 1500)")
    parser.add_argument("--seed", type=int, default=5, help="seed of the input (the noise's is 1; default 5)")
    args = parser.parse_args()
    root = pathlib.Path(__file__).resolve().parent
    system = io.load_scenario(root / "systems" / "xaxis-motor-load.toml").system
    st_m, st_l = Structure(2, 2, p1=1), Structure(2, 2)
    u = random_binary(args.samples, seed=args.seed)
    y = sandlash.simulate(system, u, seed=1).y
    truth_m = st_m.theta(normalise(system).system)
    load_only = dataclasses.replace(system, l1=sandlash.LinearSubsystem(system.l1.A, system.l1.B, system.l1.C),
                                    R=system.R[1:, 1:], offset=system.offset[1:])
    truth_l = st_l.theta(normalise(load_only).system)
    runs = []
    for label, st, truth, yy, outputs in (("motor + load", st_m, truth_m, y, (1, 1)),
                                          ("load alone", st_l, truth_l, y[:, 1], (0, 1))):
        t0 = time.perf_counter()
        res = identify(u, yy, (2, 2), outputs=outputs, dt=0.02, theta0=truth * 1.02, rounds=1, keep=1)
        runs.append((label, st, truth, res, time.perf_counter() - t0))
    print(f"true play_u = {play(st_m, truth_m)[0]:.5f} ({args.samples} samples)")
    for label, st, truth, res, seconds in runs:
        z = np.abs(res.play_u - play(st, truth)[0]) / res.play_u_std
        print(f"{label:13s} play_u = {res.play_u:.5f} +/- {res.play_u_std:.5f} ({z:.2f} standard errors from the "
              f"truth), whiteness {', '.join(f'{w:.3f}' for w in res.whiteness_outputs)}, {seconds:.1f} s")
    print(f"the load encoder alone gives a {runs[1][3].play_u_std / runs[0][3].play_u_std:.2f} times wider interval")
    for label, st, truth, res, _ in runs:
        print(f"\n{label}:\n{res.table(truth)}")


if __name__ == "__main__":
    main()
