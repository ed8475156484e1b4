"""The profile-likelihood rises behind identify's quadratic check (issue 10, item 9).

For one record of the coverage study (``identification_study.py --coverage``: the
paper's X axis, 2000 samples, Q = 1e-4 I, R = 1e-3; the square-plus-sine input or a
random binary one), identify it as the study does, then print, for every parameter,
how far -log L rises at theta_i -/+ 2 SE_i with every other parameter and the noise
refitted (20 scoring iterations from where the quadratic model says the profile
runs). A quadratic likelihood rises by 2; identify withholds a standard error whose
rise is below 1.5 (``QUADRATIC_LEAST``). To see the rises of a record that identify
now refuses, run it with ``--least 0`` (the check off):

    python examples/identification_profile.py --input random-binary --record 28
    python examples/identification_profile.py --input square-plus-sine --record 34 --least 0
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np

import sandlash
import sandlash.identify as ident
from sandlash import scenarios
from sandlash.identify import Structure, identify, prediction_fit
from sandlash.identify.batch import Record
from sandlash.inputs import random_binary

ST = Structure(2, 2)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--input", choices=("square-plus-sine", "random-binary"), default="random-binary")
    parser.add_argument("--record", type=int, default=28)
    parser.add_argument("--least", type=float, default=ident.QUADRATIC_LEAST,
                        help="the check's threshold while identifying (0: off)")
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore")
    sc = scenarios.paper_xaxis()
    system, idx = sc.system, args.record
    truth = ST.theta(system)
    # the coverage study's record (examples/identification_study.py, coverage_one)
    u = sc.u if args.input == "square-plus-sine" else random_binary(sc.steps, seed=5000 + idx)
    y = sandlash.simulate(system, u, seed=6000 + idx).y[:, 0]
    ident.QUADRATIC_LEAST = args.least
    res = identify(u, y, (2, 2), dt=system.dt, seed=idx)
    print(f"{args.input} record {idx}: (theta - truth) / se = " + " ".join(f"{z:+.1f}" for z in (res.theta - truth) / res.se))
    z0 = np.concatenate([res.theta, np.log([res.q1, res.q2, res.r])])
    for i, name in enumerate(ST.names):
        rises = []
        for sign in (-2.0, 2.0):
            zz = z0 + sign * res.cov[:, i] / np.sqrt(res.cov[i, i])
            free = np.ones(zz.shape[0], dtype=bool)
            free[i] = False
            q1, q2, r = (float(v) for v in np.exp(zz[ST.size:]))
            p = prediction_fit(ST, Record(u, y), zz[:ST.size], (q1, q2, r), free=free, max_iterations=20)
            rises.append(p.nll - res.nll)
        print(f"{name:12s} profile rise at -2 SE {rises[0]:5.2f}, at +2 SE {rises[1]:5.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
