"""RTS smoothing of the Kalman-type filters, and the NEES / NIS consistency measures."""

import numpy as np
import pytest

import sandlash
from sandlash.evaluate import nees, nis, rmse
from conftest import random_system

RUNS = 12


def test_rts_equals_the_batch_least_squares_solution():
    # independent: on a linear model the smoothed means are the minimiser of the joint
    # negative log posterior, and the smoothed covariances the diagonal blocks of the
    # inverse of its Hessian
    rng = np.random.default_rng(1)
    s = random_system(rng, 2, 2, 1, backlash=sandlash.Backlash(1.0, 1.0, 0.0, 0.0, v0=-1.0))
    N, n = 30, 4
    tr = sandlash.simulate(s, 3 * np.sin(0.05 * np.arange(N)), seed=0)
    P0 = np.eye(n)
    sm = sandlash.rts(s, tr.u, sandlash.estimate(s, tr.u, tr.y, "kf", x0=np.zeros(n), P0=P0))
    A, B, C = s.switched_model().A_kf, s.switched_model().B, s.switched_model().C
    Qi, Ri = np.linalg.inv(s.Q), np.linalg.inv(s.R)
    H = np.zeros((N * n, N * n))
    g = np.zeros(N * n)
    H[:n, :n] += np.linalg.inv(P0)
    for k in range(N - 1):
        J = np.zeros((n, N * n))
        J[:, (k + 1) * n:(k + 2) * n] = np.eye(n)
        J[:, k * n:(k + 1) * n] = -A
        H += J.T @ Qi @ J
        g += J.T @ Qi @ (B * tr.u[k])
    for k in range(1, N):  # y(0) is not used
        J = np.zeros((1, N * n))
        J[:, k * n:(k + 1) * n] = C
        H += J.T @ Ri @ J
        g += J.T @ Ri @ tr.y[k]
    np.testing.assert_allclose(sm.x, np.linalg.solve(H, g).reshape(N, n), rtol=0, atol=1e-10)
    cov = np.linalg.inv(H)
    for k in range(N):
        np.testing.assert_allclose(sm.P[k], cov[k * n:(k + 1) * n, k * n:(k + 1) * n], rtol=0, atol=1e-10)


# With the paper's P0 = 1e6 I the first few smoothed states rest on the data alone and
# are poorly determined (x(0) is barely observable: A's eigenvalues are small); the
# comparison starts once the prior is forgotten.
SKIP = 20


@pytest.mark.parametrize("method, names, per_state", [
    ("skf", ("paper-sim", "paper-xaxis"), True),
    ("kf", ("paper-sim",), True),
    # The KF's model ignores the backlash; on paper-xaxis, where the dead band is large,
    # smoothing with that wrong model improves x2 by more than half but worsens x1:
    # only the total squared error is smaller there.
    ("kf", ("paper-xaxis",), False),
])
def test_smoother_beats_its_filter_on_average(method, names, per_state):
    for sc in map(sandlash.scenarios.get, names):
        f_err, s_err = [], []
        for seed in range(RUNS):
            tr = sandlash.simulate(sc.system, sc.u, seed=100 + seed, x0=sc.x0)
            est = sandlash.estimate(sc.system, tr.u, tr.y, method, x0=sc.prior_x0, P0=sc.prior_P0)
            sm = sandlash.rts(sc.system, tr.u, est)
            assert sm.method == f"{method}+rts"
            # the last step has no future data: smoothed = filtered there
            np.testing.assert_allclose(sm.x[-1], est.x[-1], rtol=0, atol=0)
            f_err.append(rmse(est.x, tr.x, skip=SKIP))
            s_err.append(rmse(sm.x, tr.x, skip=SKIP))
        f_mse, s_mse = np.mean(np.square(f_err), axis=0), np.mean(np.square(s_err), axis=0)
        if per_state:
            assert np.all(s_mse < f_mse), (sc.name, method, s_mse, f_mse)
        else:
            assert s_mse.sum() < f_mse.sum(), (sc.name, method, s_mse, f_mse)


def test_smoothed_covariance_is_smaller():
    sc = sandlash.scenarios.paper_sim()
    tr = sandlash.simulate(sc.system, sc.u, seed=3, x0=sc.x0)
    est = sandlash.estimate(sc.system, tr.u, tr.y, "skf", x0=sc.prior_x0, P0=sc.prior_P0)
    sm = sandlash.rts(sc.system, tr.u, est)
    # Ps(k) <= P(k) in the Loewner order: P(k) - Ps(k) is positive semidefinite
    for k in range(5, 995, 37):
        assert np.linalg.eigvalsh(est.P[k] - sm.P[k]).min() > -1e-12


def test_rts_rejects_other_methods_and_bad_u(paper_sim):
    tr = sandlash.simulate(paper_sim.system, paper_sim.u, seed=0)
    est = sandlash.estimate(paper_sim.system, tr.u, tr.y, "skf")
    with pytest.raises(ValueError, match="u has 10 samples but the estimate has 1000 steps"):
        sandlash.rts(paper_sim.system, tr.u[:10], est)
    sm = sandlash.rts(paper_sim.system, tr.u, est)
    with pytest.raises(ValueError, match="rts smooths the Kalman-type methods"):
        sandlash.rts(paper_sim.system, tr.u, sm)


def _linear_system(rng, p=1):
    # identity backlash, memory below ô(0) = 0: skf is then the exact Kalman filter
    return random_system(rng, 2, 2, p, backlash=sandlash.Backlash(1.0, 1.0, 0.0, 0.0, v0=-1.0))


@pytest.mark.parametrize("p", [1, 2])
def test_skf_is_consistent_on_a_linear_system(p):
    rng = np.random.default_rng(40 + p)
    s = _linear_system(rng, p)
    ne, ni = [], []
    for seed in range(20):
        u = 3 * np.sin(0.05 * np.arange(600))
        x0 = rng.normal(size=4)
        tr = sandlash.simulate(s, u, seed=seed, x0=x0)
        # the prior N(0, I) is the distribution x0 was drawn from: the filter is exact
        est = sandlash.estimate(s, tr.u, tr.y, "skf", x0=np.zeros(4), P0=np.eye(4))
        ne.append(nees(est, tr.x))
        ni.append(nis(est)[1:])
    # E[NEES] = n = 4 and E[NIS] = p for the exact filter; 20 x 600 samples
    assert abs(np.mean(ne) / 4 - 1) < 0.06
    assert abs(np.mean(ni) / p - 1) < 0.06


def test_nees_and_nis_by_hand(paper_xaxis):
    sc = paper_xaxis
    tr = sandlash.simulate(sc.system, sc.u, seed=1, x0=sc.x0)
    y = tr.y.copy()
    y[7] = np.nan
    est = sandlash.estimate(sc.system, tr.u, y, "mkf", x0=sc.prior_x0, P0=sc.prior_P0)
    a, b = nees(est, tr.x), nis(est)
    for k in (1, 50, 400):
        e = est.x[k] - tr.x[k]
        assert a[k] == pytest.approx(float(e @ np.linalg.inv(est.P[k]) @ e), rel=1e-9)
    for k in np.flatnonzero(est.updated)[:20]:
        v = est.innovation[k]
        assert b[k] == pytest.approx(float(v @ np.linalg.inv(est.innovation_cov[k]) @ v), rel=1e-9)
    assert np.isnan(b[~est.updated]).all() and np.isnan(b[7])
    with pytest.raises(ValueError, match="truth has shape"):
        nees(est, tr.x[:, :3])


# The fixed-lag particle smoother: each method and scenario over seeded runs, from k = 20
# on. The bootstrap pf resamples almost every step on paper-sim (R is small against Q),
# so its ancestry collapses within a few steps: there only the total squared error is
# smaller (x2_2 is about as good as the filter's), everywhere else every state is.
@pytest.mark.parametrize("method, particles, name, per_state", [
    ("rbpf", 100, "paper-xaxis", True),
    ("rbpf", 100, "paper-sim", True),
    ("pf", 500, "paper-xaxis", True),
    ("pf", 500, "paper-sim", False),
])
def test_fixed_lag_smoother_beats_its_filter(method, particles, name, per_state):
    sc = sandlash.scenarios.get(name)
    f_err, s_err = [], []
    for seed in range(6):
        tr = sandlash.simulate(sc.system, sc.u, seed=200 + seed, x0=sc.x0)
        est = sandlash.estimate(sc.system, tr.u, tr.y, method, x0=sc.prior_x0, P0=sc.prior_P0, particles=particles, seed=seed)
        sm = sandlash.fixed_lag(sc.system, tr.u, tr.y, method, 10, x0=sc.prior_x0, P0=sc.prior_P0,
                                particles=particles, seed=seed)
        assert sm.method == f"{method}+lag10"
        # the smoother runs the same filter: its zone and update sequence are the filter's
        np.testing.assert_array_equal(sm.zone, est.zone)
        np.testing.assert_array_equal(sm.updated, est.updated)
        f_err.append(rmse(est.x, tr.x, skip=SKIP))
        s_err.append(rmse(sm.x, tr.x, skip=SKIP))
    f_mse, s_mse = np.mean(np.square(f_err), axis=0), np.mean(np.square(s_err), axis=0)
    if per_state:
        assert np.all(s_mse < f_mse), (s_mse, f_mse)
    else:
        assert s_mse.sum() < f_mse.sum(), (s_mse, f_mse)


def test_fixed_lag_checks_its_arguments(paper_sim):
    tr = sandlash.simulate(paper_sim.system, paper_sim.u[:50], seed=0)
    with pytest.raises(ValueError, match="fixed_lag smooths the particle filters pf, rbpf, not 'skf'"):
        sandlash.fixed_lag(paper_sim.system, tr.u, tr.y, "skf")
    with pytest.raises(ValueError, match="lag must be an integer >= 1"):
        sandlash.fixed_lag(paper_sim.system, tr.u, tr.y, "pf", 0)
    # a lag longer than the record: every estimate uses all the data
    sm = sandlash.fixed_lag(paper_sim.system, tr.u, tr.y, "rbpf", 80, particles=50)
    assert np.isfinite(sm.x).all() and sm.x.shape == (50, 4)
