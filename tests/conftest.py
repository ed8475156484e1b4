"""Shared test helpers. Tolerances are defined here, once."""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))

import reference  # noqa: E402  (the independent numpy implementation)
import sandlash  # noqa: E402

# Agreement between the core and the independent reference implementation: relative to
# the magnitude of the quantity at each time step (P starts at 1e6 in the paper).
TOL = 1e-10
# The same comparison on the paper's scenarios, whose prior P0 = 1e6 I makes the first
# updates ill-conditioned (cond P ~ 1e9 on paper-xaxis): there any double-precision
# filter carries rounding errors of a few 1e-10. Measured: the core and the reference
# each differ from an 80-bit extended-precision run by up to 3.8e-10 at k = 5 on
# paper-xaxis (skf, seed 21), and from each other by up to 1.5e-10.
PAPER_PRIOR_TOL = 1e-9
# Tables printed in the paper carry few digits; the check values of section 4 are exact
# decimal products and must match to this.
PAPER_TOL = 1e-12


def assert_rows_close(actual, expected, tol=TOL, what="", per_row=True):
    """Normwise relative agreement, ignoring entries that are NaN in both:

    * ``per_row=True``: max_i |a[k,i] - b[k,i]| <= tol * max(1, max_i |b[k,i]|) at every
      time step k -- for covariances, whose size changes by orders of magnitude along a
      run (P starts at 1e6 I in the paper);
    * ``per_row=False``: max |a - b| <= tol * max(1, max |b|) over the whole array --
      for signals and estimates, whose scale is the signal's amplitude.
    """
    a = np.asarray(actual, dtype=float)
    b = np.asarray(expected, dtype=float)
    assert a.shape == b.shape, f"{what}: shape {a.shape} != {b.shape}"
    both_nan = np.isnan(a) & np.isnan(b)
    assert np.array_equal(np.isnan(a), np.isnan(b)), f"{what}: NaN pattern differs"
    a = np.where(both_nan, 0.0, a).reshape(a.shape[0], -1)
    b = np.where(both_nan, 0.0, b).reshape(b.shape[0], -1)
    if per_row:
        scale = np.maximum(1.0, np.max(np.abs(b), axis=1))
    else:
        scale = np.full(b.shape[0], max(1.0, float(np.max(np.abs(b), initial=0.0))))
    err = np.max(np.abs(a - b), axis=1) / scale
    k = int(np.argmax(err))
    assert err[k] <= tol, f"{what}: row {k} differs by {err[k]:.3g} (relative), tolerance {tol}"


def reference_args(system):
    """The positional model arguments of the reference functions."""
    b = system.backlash
    return (system.l1.A, system.l1.B, system.l1.C[0], system.l2.A, system.l2.B, system.l2.C,
            b.m1, b.m2, b.d1, b.d2, b.v0)


def random_system(rng, n1, n2, p, *, backlash=None, dt=1.0):
    """A random stable sandwich system (spectral radii below 0.95)."""

    def stable(n):
        a = rng.normal(size=(n, n))
        return a * (rng.uniform(0.3, 0.95) / max(np.max(np.abs(np.linalg.eigvals(a))), 1e-9))

    if backlash is None:
        backlash = sandlash.Backlash(m1=rng.uniform(0.5, 1.5), m2=rng.uniform(0.5, 1.5),
                                     d1=rng.uniform(0.0, 0.3), d2=rng.uniform(0.0, 0.3),
                                     v0=rng.uniform(-0.1, 0.1))
    n = n1 + n2
    g = rng.normal(size=(n, n))
    Q = 1e-3 * (g @ g.T) / n
    h = rng.normal(size=(p, p))
    R = 1e-2 * (h @ h.T + p * np.eye(p)) / p
    return sandlash.SandwichSystem(
        l1=sandlash.LinearSubsystem(stable(n1), rng.normal(size=n1), rng.normal(size=(1, n1))),
        backlash=backlash,
        l2=sandlash.LinearSubsystem(stable(n2), rng.normal(size=n2), rng.normal(size=(p, n2))),
        Q=Q, R=R, dt=dt,
    )


def with_l1_rows(system, Cy, offset=None, R=None):
    """``system`` with measured rows ``Cy`` over x1 (a motor encoder) added before its
    L2 rows, and the output offset ``offset`` (default zeros). R covers all outputs:
    the one given, or block-diagonal, 0.01 on each new row and the system's R after."""
    Cy = np.atleast_2d(np.asarray(Cy, dtype=float))
    p1 = Cy.shape[0]
    if R is None:
        R = np.zeros((p1 + system.p, p1 + system.p))
        R[:p1, :p1] = 0.01 * np.eye(p1)
        R[p1:, p1:] = system.R
    l1 = sandlash.LinearSubsystem(system.l1.A, system.l1.B, system.l1.C, Cy=Cy)
    return sandlash.SandwichSystem(l1, system.backlash, system.l2, system.Q, R, dt=system.dt, offset=offset)


def reference_outputs(system):
    """The keyword arguments of the reference functions for the L1-side rows and the
    offset of ``system``."""
    return dict(Cy1=system.l1.Cy, offset=system.offset)


@pytest.fixture(scope="session")
def paper_sim():
    return sandlash.scenarios.paper_sim()


@pytest.fixture(scope="session")
def paper_xaxis():
    return sandlash.scenarios.paper_xaxis()
