"""A 10^6-step run of each deterministic filter on paper-sim, from the paper's P0 = 1e6 I, keeps P
finite, symmetric and positive definite."""

import numpy as np
import pytest

import sandlash

STEPS = 1_000_000


@pytest.fixture(scope="module")
def long_record():
    sc = sandlash.scenarios.paper_sim()
    u = 5.0 * np.sin(0.05 * np.arange(STEPS))
    tr = sandlash.simulate(sc.system, u, seed=2024, x0=sc.x0)
    return sc, tr


@pytest.mark.parametrize("method", sandlash.KALMAN_METHODS)
def test_covariance_stays_healthy(long_record, method):
    sc, tr = long_record
    est = sandlash.estimate(sc.system, tr.u, tr.y, method, x0=sc.prior_x0, P0=sc.prior_P0)
    P = est.P
    assert np.isfinite(P).all() and np.isfinite(est.x).all()
    # exactly symmetric: the core computes one triangle and mirrors it
    assert np.array_equal(P, np.swapaxes(P, 1, 2))
    # positive definite at every step (checked on a stride and on the last 1000 steps)
    for block in (P[::997], P[-1000:]):
        assert np.linalg.eigvalsh(block).min() > 0
    # and bounded: the system is stable, so even the long unupdated stretches of mkf
    # keep P of the order of Q / (1 - rho^2)
    assert np.max(np.abs(P[-1])) < 10.0
