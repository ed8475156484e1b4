"""A covariance stays a covariance (issue 10, item 7): paper-xaxis with no process noise
and an almost exact sensor (Q = 0, R = 1e-12) from the paper's prior P0 = 1e6 I. The
Joseph form stopped at steps 37 (mkf), 6 (skf) and 7 (kf) with "innovation covariance
S is not positive definite"; the ukf ran on with an indefinite P. The square-root
filters run 20 000 steps, and every P(k) is symmetric and positive semidefinite to
rounding (its smallest eigenvalue is at least -1e-12 times its largest: the condition
number of P here passes 1e16, beyond what any test on the formed matrix can resolve, so
definiteness itself is checked on the factor, in the Rust tests of the filter). The
agreement with the Joseph form on the default Q and R is test_estimators.py's (the
numpy reference.kalman, to 1e-9)."""

import numpy as np
import pytest

import sandlash
from sandlash import scenarios


@pytest.fixture(scope="module")
def exact_sensor():
    sc = scenarios.paper_xaxis()
    s = sc.system
    system = sandlash.SandwichSystem(l1=s.l1, backlash=s.backlash, l2=s.l2, Q=0.0, R=1e-12, dt=s.dt)
    N = 20_000
    tr = sandlash.simulate(system, np.resize(sc.u, N), seed=1, x0=sc.x0)
    return sc, system, tr


@pytest.mark.parametrize("method", ["mkf", "skf", "kf", "ukf"])
def test_no_process_noise_and_an_exact_sensor_run_20000_steps(exact_sensor, method):
    sc, system, tr = exact_sensor
    est = sandlash.estimate(system, tr.u, tr.y, method, x0=sc.prior_x0, P0=sc.prior_P0)
    P = est.P
    assert np.all(np.isfinite(est.x)) and np.all(np.isfinite(P))
    np.testing.assert_array_equal(P, np.swapaxes(P, 1, 2))
    for k in range(0, len(P), 97):
        lam = np.linalg.eigvalsh(P[k])
        assert lam[0] >= -1e-12 * max(lam[-1], 0.0), f"{method} step {k}: eigenvalues {lam}"
    # the switched filters' model is right here (the ukf's too): noise-free, measured
    # exactly, the estimate of the measured state converges to it
    if method != "kf":
        assert np.max(np.abs(est.x[-1000:, 2] - tr.x[-1000:, 2])) < 1e-6
