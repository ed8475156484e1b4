"""The held start's wrong answer, and what identify does on its record now
(docs/identification.md, "Limits"): on the coverage study's square-plus-sine record 0
(paper-xaxis, Q = 1e-4 I, R = 1e-3, 2000 samples, noise seed 6000) the first round's
best simulation fit is a wrong model (L1's last row near [-0.27, 1.06], true [0.41,
0.09]) that explains the record with a transient of its own start. Until 2026-12-16
every likelihood fit filtered the record from that start, and identify returned the
wrong model 146 standard errors from the truth (with --no-offset; 44 with offsets),
white and passing every check. This prints:

* the first round's best simulation fit and its start;
* what identify returns (``--no-offset``, so that every fit filters y itself): now
  each candidate filters from its own start, and identify reaches the deeper optimum
  near the truth and refuses the record as not determining L1;
* the likelihood fit from the truth filtered from the truth's own start (at rest, no
  offset), for comparison: identify's -log L is within a few tenths of it.

    python examples/identification_held_start.py
"""

from __future__ import annotations

import warnings

import numpy as np

import sandlash
import sandlash.identify as ident
from sandlash import scenarios
from sandlash.identify import IdentificationError, Structure, prediction_fit
from sandlash.identify.batch import Record


def main() -> int:
    sc = scenarios.paper_xaxis()
    system = sc.system
    u = sc.u
    y = sandlash.simulate(system, u, seed=6000).y[:, 0]
    st = Structure(2, 2)
    truth = st.theta(system)
    held = {}
    one_round = ident._one_round

    def traced(*a, **k):
        out = one_round(*a, **k)
        held.setdefault("fit", (out[0].theta, out[1][0]))
        return out

    ident._one_round = traced
    warnings.simplefilter("ignore")
    try:
        try:
            res = ident.identify(u, y, (2, 2), dt=system.dt, seed=0, offsets=False)
            status = "returned"
        except IdentificationError as exc:
            res, status = exc.result, f"refused ({exc.kind})"
    finally:
        ident._one_round = one_round
    theta, start = held["fit"]
    np.set_printoptions(precision=4, suppress=True)
    print(f"truth                         {truth}")
    print(f"round 1's best simulation fit {theta}, v(-1) {start.v0:.4f}, x(0) {start.x0}")
    print(f"identify {status}: -log L {res.nll:.2f}, whiteness {res.whiteness:.3f}")
    print(f"  theta                       {res.theta}")
    print(f"  standard errors             {res.se}")
    z = (res.theta - truth) / res.se
    print(f"  largest distance from the truth: {np.nanmax(np.abs(z)):.0f} standard errors")
    P0 = 1e-4 * float(np.var(y)) * np.eye(4)  # identify's default prior spread
    own = Record(u, y, x0=np.zeros(4), P0=P0, v0=0.0)
    fit = prediction_fit(st, [own], truth, (1e-4, 1e-4, 1e-3), x0=np.zeros(4), P0=P0)
    print(f"from the truth's own start: -log L {fit.nll:.2f} (converged {fit.converged}), whiteness "
          f"{ident._whiteness(fit.innovation, fit.innovation_var):.3f}")
    print(f"  theta                       {fit.theta}")
    print(f"  {res.nll - fit.nll:.2f} below identify's result on the same data")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
