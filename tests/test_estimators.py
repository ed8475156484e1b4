"""mkf, skf and kf against the independent reference, reductions, streaming, missing
measurements and errors."""

import numpy as np
import pytest

import reference
import sandlash
from conftest import PAPER_PRIOR_TOL, TOL, assert_rows_close, random_system, reference_args

KEYS = ("x", "P", "v", "innovation", "innovation_cov")


def compare(system, u, y, method, x0, P0, tol=TOL):
    est = sandlash.estimate(system, u, y, method, x0=x0, P0=P0)
    ref = reference.kalman(*reference_args(system), system.Q, system.R, u, y, x0, P0, method)
    np.testing.assert_array_equal(est.zone, ref["zone"], err_msg=f"{method} zone")
    np.testing.assert_array_equal(est.updated, ref["updated"], err_msg=f"{method} updated")
    for key in KEYS:
        per_row = key in ("P", "innovation_cov")  # see assert_rows_close
        assert_rows_close(getattr(est, key), ref[key], tol, f"{method} {key}", per_row=per_row)
    return est


@pytest.mark.parametrize("method", sandlash.PAPER_METHODS)
def test_paper_scenarios_match_the_reference(paper_sim, paper_xaxis, method):
    for sc in (paper_sim, paper_xaxis):
        tr = sandlash.simulate(sc.system, sc.u, seed=21, x0=sc.x0)
        est = compare(sc.system, tr.u, tr.y, method, sc.prior_x0, sc.prior_P0, PAPER_PRIOR_TOL)
        # the same data from a well-conditioned prior agrees to TOL
        compare(sc.system, tr.u, tr.y, method, sc.prior_x0, np.eye(4))
        if method == "mkf":
            # the gate of eq. (14): updated at k+1 exactly when zone(k) is the memory zone
            np.testing.assert_array_equal(est.updated[1:], est.zone[:-1] == 2)
            assert 0 < est.updated.sum() < sc.steps - 1
        else:
            assert est.updated[1:].all() and not est.updated[0]


@pytest.mark.parametrize("method", sandlash.PAPER_METHODS)
def test_random_systems_match_the_reference(method):
    rng = np.random.default_rng(1234)
    for n1 in range(1, 5):
        for n2 in range(1, 5):
            for p in (1, 2):
                s = random_system(rng, n1, n2, p)
                N = 150
                u = 2 * np.sin(0.1 * np.arange(N)) + rng.normal(size=N)
                tr = sandlash.simulate(s, u, seed=int(rng.integers(1 << 30)))
                g = rng.normal(size=(s.n, s.n))
                P0 = g @ g.T + np.eye(s.n)
                compare(s, tr.u, tr.y, method, rng.normal(size=s.n), P0)


def test_identity_backlash_reduces_skf_to_kf():
    # With m1 = m2 = 1 and d1 = d2 = 0 the backlash passes o through, except in the
    # memory zone, which then only occurs on exact ties (delta = 0 with v(k-1) = o(k)).
    # The memory zone's model treats v as a known constant (A21 = 0), so it differs
    # from the KF's in P even when v = o. The first sample has delta = 0: start the
    # memory below ô(0) (v0 = -1 < C1 x̂1(0) = 0) so that it is rising, not a tie.
    rng = np.random.default_rng(5)
    for n1, n2, p in [(2, 2, 1), (1, 3, 2), (4, 1, 1)]:
        s = random_system(rng, n1, n2, p, backlash=sandlash.Backlash(1.0, 1.0, 0.0, 0.0, v0=-1.0))
        tr = sandlash.simulate(s, np.sin(0.05 * np.arange(500)) * 3, seed=1)
        a = sandlash.estimate(s, tr.u, tr.y, "skf", P0=10.0)
        b = sandlash.estimate(s, tr.u, tr.y, "kf", P0=10.0)
        assert 2 not in a.zone
        for key in ("x", "P", "innovation", "innovation_cov"):
            assert_rows_close(getattr(a, key), getattr(b, key), TOL, key, per_row=key in ("P", "innovation_cov"))
        # with m1 = m2 = 1, d = 0 the backlash output is its input: v̂ = ô
        np.testing.assert_allclose(a.v, b.v, rtol=0, atol=1e-9)


@pytest.mark.parametrize("method", sandlash.PAPER_METHODS)
def test_streaming_equals_batch(paper_xaxis, method):
    sc = paper_xaxis
    tr = sandlash.simulate(sc.system, sc.u, seed=8, x0=sc.x0)
    y = tr.y.copy()
    y[50:60] = np.nan
    est = sandlash.estimate(sc.system, tr.u, y, method, x0=sc.prior_x0, P0=sc.prior_P0)
    f = sandlash.StreamingFilter(sc.system, method, x0=sc.prior_x0, P0=sc.prior_P0)
    first = f.state()
    np.testing.assert_array_equal(first.x, est.x[0])
    assert first.zone == est.zone[0] and first.k == 0
    for k in range(sc.steps - 1):
        st = f.step(tr.u[k], y[k + 1, 0])
        assert st.k == k + 1
        np.testing.assert_array_equal(st.x, est.x[k + 1])
        np.testing.assert_array_equal(st.P, est.P[k + 1])
        assert st.zone == est.zone[k + 1] and st.v == est.v[k + 1] and st.updated == est.updated[k + 1]
        np.testing.assert_array_equal(st.innovation, est.innovation[k + 1])
        np.testing.assert_array_equal(st.innovation_cov, est.innovation_cov[k + 1])


@pytest.mark.parametrize("method", sandlash.PAPER_METHODS)
def test_missing_measurements_only_predict(paper_sim, method):
    sc = paper_sim
    tr = sandlash.simulate(sc.system, sc.u, seed=2, x0=sc.x0)
    y = tr.y.copy()
    missing = np.zeros(sc.steps, dtype=bool)
    missing[[5, 6, 7, 100, 500, 999]] = True
    missing[200:260] = True
    y[missing] = np.nan
    est = compare(sc.system, tr.u, y, method, sc.prior_x0, sc.prior_P0, PAPER_PRIOR_TOL)
    assert not est.updated[missing].any()
    assert np.isnan(est.innovation[missing]).all()
    # a step without a measurement is a pure prediction with the model of zone(k-1)
    sm = sc.system.switched_model()
    for k in np.flatnonzero(missing):
        j = k - 1
        if method == "kf":
            A, eta = sm.A_kf, 0.0
        else:
            i = est.zone[j]
            A = sm.A[i - 1]
            eta = sm.eta2 * est.v[j] if i == 2 else (sm.eta1 if i == 1 else sm.eta3)
        np.testing.assert_allclose(est.x[k], A @ est.x[j] + sm.B * sc.u[j] + eta, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(est.P[k], A @ est.P[j] @ A.T + sc.system.Q, rtol=1e-12, atol=1e-12)
    assert np.isfinite(est.x).all()


def test_partly_missing_outputs_use_the_observed_ones():
    rng = np.random.default_rng(17)
    s = random_system(rng, 2, 3, 2)
    tr = sandlash.simulate(s, 2 * np.sin(0.1 * np.arange(300)), seed=3)
    y = tr.y.copy()
    y[::3, 0] = np.nan
    y[::5, 1] = np.nan
    for method in sandlash.PAPER_METHODS:
        est = compare(s, tr.u, y, method, np.zeros(5), np.eye(5))
        part = np.isnan(y[:, 0]) ^ np.isnan(y[:, 1])
        # where one output is missing the update still happens (for skf and kf)
        if method != "mkf":
            assert est.updated[1:][part[1:]].all()
        assert np.isnan(est.innovation[np.isnan(y)]).all()


def test_all_missing_is_open_loop_prediction(paper_sim):
    sc = paper_sim
    y = np.full(sc.steps, np.nan)
    est = sandlash.estimate(sc.system, sc.u, y, "skf", x0=sc.prior_x0, P0=1.0)
    assert not est.updated.any()
    # open loop: x̂ follows the switched model of its own zone sequence from x̂(0)
    sm = sc.system.switched_model()
    x = sc.prior_x0.copy()
    for k in range(sc.steps - 1):
        i = est.zone[k]
        eta = sm.eta2 * est.v[k] if i == 2 else (sm.eta1 if i == 1 else sm.eta3)
        x = sm.A[i - 1] @ x + sm.B * sc.u[k] + eta
        np.testing.assert_allclose(est.x[k + 1], x, rtol=1e-12, atol=1e-12)


def test_defaults_and_std(paper_sim):
    sc = paper_sim
    tr = sandlash.simulate(sc.system, sc.u, seed=0)
    est = sandlash.estimate(sc.system, tr.u, tr.y[:, 0])  # 1-D y, default method mkf
    assert est.method == "mkf"
    np.testing.assert_array_equal(est.x[0], np.zeros(4))
    np.testing.assert_array_equal(est.P[0], np.eye(4))
    np.testing.assert_allclose(est.std, np.sqrt(np.diagonal(est.P, axis1=1, axis2=2)))
    with pytest.raises(ValueError):
        est.x[0, 0] = 1.0


def test_estimate_errors(paper_sim):
    s, u = paper_sim.system, np.zeros(10)
    y = np.zeros((10, 1))
    with pytest.raises(ValueError, match="method must be one of mkf, skf, kf, ukf, pf, rbpf; got 'ekf'"):
        sandlash.estimate(s, u, y, "ekf")
    with pytest.raises(ValueError, match=r"y has 9 rows but u has 10 samples"):
        sandlash.estimate(s, u, y[:9])
    with pytest.raises(ValueError, match=r"y must have shape \(N, 1\) for a system with 1 output"):
        sandlash.estimate(s, u, np.zeros((10, 2)))
    with pytest.raises(ValueError, match=r"y\[3, 0\] is inf, expected a finite number or NaN"):
        bad = y.copy()
        bad[3] = np.inf
        sandlash.estimate(s, u, bad)
    with pytest.raises(ValueError, match=r"u\[4\] is nan"):
        bad = u.copy()
        bad[4] = np.nan
        sandlash.estimate(s, bad, y)
    with pytest.raises(ValueError, match=r"x0 must have 4 entries"):
        sandlash.estimate(s, u, y, x0=[1.0, 2.0])
    with pytest.raises(ValueError, match=r"P0 must be positive semidefinite"):
        sandlash.estimate(s, u, y, P0=-1.0)
    with pytest.raises(ValueError, match=r"P0 is 3x3 but the system needs 4x4"):
        sandlash.estimate(s, u, y, P0=np.eye(3))
    f = sandlash.StreamingFilter(s, "kf")
    with pytest.raises(ValueError, match=r"y_next must have 1 value\(s\), got 2"):
        f.step(0.0, [1.0, 2.0])
    with pytest.raises(ValueError, match="u_k is nan"):
        f.step(np.nan, 0.0)
    with pytest.raises(ValueError, match="method must be one of"):
        sandlash.StreamingFilter(s, "MKF")


def test_core_errors_map_to_their_own_exceptions(paper_sim):
    from sandlash import _core
    m = paper_sim.system.core_model
    with pytest.raises(sandlash.DimensionError, match="y has 3 entries, expected 2"):
        _core.estimate(m, "kf", np.zeros(2), np.zeros((3, 1)), np.zeros(4), np.eye(4))
    with pytest.raises(sandlash.NonFiniteError, match="u has a non-finite entry at flat index 0"):
        _core.estimate(m, "kf", np.array([np.nan, 0.0]), np.zeros((2, 1)), np.zeros(4), np.eye(4))
    with pytest.raises(sandlash.InvalidParameterError, match="P0 must be symmetric"):
        P0 = np.eye(4)
        P0[0, 1] = 1.0
        _core.estimate(m, "kf", np.zeros(2), np.zeros((2, 1)), np.zeros(4), P0)
    assert issubclass(sandlash.DimensionError, ValueError)
    assert issubclass(sandlash.NumericalError, ArithmeticError)


def test_the_switched_model_of_each_zone(paper_sim):
    sm = paper_sim.system.switched_model()
    for zone, (A, eta) in {1: (sm.A1, sm.eta1), 3: (sm.A3, sm.eta3)}.items():
        got_A, got_eta = sm.for_zone(zone, 7.0)
        assert got_A is A and got_eta is eta
    A, eta = sm.for_zone(2, 0.5)
    assert A is sm.A2
    np.testing.assert_array_equal(eta, 0.5 * sm.eta2)
    assert sm.for_zone(0, 0.5) == (sm.A_kf, 0.0)
    with pytest.raises(ValueError, match="zone must be 0, 1, 2 or 3, got 4"):
        sm.for_zone(4, 0.0)


def test_streaming_particle_accessors_and_their_refusal_for_the_kalman_methods(paper_sim):
    s = paper_sim.system
    f = sandlash.StreamingFilter(s, "rbpf", particles=50, seed=3)
    for k in range(30):
        f.step(paper_sim.u[k], 0.01 * k)
    states, w = f.particle_states, f.weights
    assert states.shape == (50, s.n) and w.shape == (50,)
    assert abs(w.sum() - 1.0) < 1e-12
    assert f.ancestors.shape == (50,) and isinstance(f.resampled, bool)
    assert f.conditional_cov.shape == (s.n2, s.n2)
    # after a step that did not resample, the estimate is the weighted cloud (x2 of
    # rbpf: the mixture mean of the m2)
    k = 30
    while f.resampled and k < 80:
        f.step(paper_sim.u[k], 0.01 * k)
        k += 1
    assert not f.resampled
    np.testing.assert_allclose(f.state().x, f.weights @ f.particle_states, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="conditional_cov: only rbpf"):
        _ = sandlash.StreamingFilter(s, "pf", particles=10).conditional_cov
    kf = sandlash.StreamingFilter(s, "kf")
    for name in ("particle_states", "weights", "ancestors", "resampled", "conditional_cov"):
        with pytest.raises(ValueError, match=f"{name}: only the particle filters pf, rbpf"):
            getattr(kf, name)
