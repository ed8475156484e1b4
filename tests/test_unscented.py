"""The augmented unscented filter (ukf): exact on a linear model, streaming equals
batch, missing data, and better than skf where the dead band matters."""

import numpy as np
import pytest

import sandlash
from sandlash.evaluate import rmse
from conftest import TOL, assert_rows_close, random_system


def test_equals_the_kalman_filter_on_a_linear_model():
    # m1 = m2 = 1, d = 0 and a memory far below every sigma point's o: every sigma point
    # is always rising or falling, so v = o, the model is linear and the unscented
    # transform is exact; the ukf must then give the KF's numbers
    rng = np.random.default_rng(8)
    for p in (1, 2):
        s = random_system(rng, 2, 2, p, backlash=sandlash.Backlash(1.0, 1.0, 0.0, 0.0, v0=-1e6))
        tr = sandlash.simulate(s, 3 * np.sin(0.05 * np.arange(400)), seed=p)
        a = sandlash.estimate(s, tr.u, tr.y, "ukf", x0=np.zeros(4), P0=0.5)
        b = sandlash.estimate(s, tr.u, tr.y, "kf", x0=np.zeros(4), P0=0.5)
        for key in ("x", "innovation"):
            assert_rows_close(getattr(a, key), getattr(b, key), TOL, key, per_row=False)
        for key in ("P", "innovation_cov"):
            assert_rows_close(getattr(a, key), getattr(b, key), TOL, key, per_row=True)


def test_streaming_equals_batch_and_missing_data(paper_xaxis):
    sc = paper_xaxis
    tr = sandlash.simulate(sc.system, sc.u, seed=4, x0=sc.x0)
    y = tr.y.copy()
    y[100:130] = np.nan
    est = sandlash.estimate(sc.system, tr.u, y, "ukf", x0=sc.prior_x0, P0=sc.prior_P0)
    assert not est.updated[100:130].any() and est.updated[131:].all()
    f = sandlash.StreamingFilter(sc.system, "ukf", x0=sc.prior_x0, P0=sc.prior_P0)
    for k in range(400):
        st = f.step(tr.u[k], y[k + 1, 0])
        np.testing.assert_array_equal(st.x, est.x[k + 1])
        np.testing.assert_array_equal(st.P, est.P[k + 1])
        assert st.zone == est.zone[k + 1] and st.v == est.v[k + 1]


def test_prior_is_clipped_and_the_cap_is_checked(paper_sim):
    sc = paper_sim
    tr = sandlash.simulate(sc.system, sc.u, seed=0, x0=sc.x0)
    est = sandlash.estimate(sc.system, tr.u, tr.y, "ukf", x0=sc.prior_x0, P0=sc.prior_P0)
    np.testing.assert_allclose(est.P[0], np.eye(4))  # 1e6 I clipped to the default cap 1.0
    est = sandlash.estimate(sc.system, tr.u, tr.y, "ukf", x0=sc.prior_x0, P0=sc.prior_P0, prior_var_cap=0.25)
    np.testing.assert_allclose(est.P[0], 0.25 * np.eye(4))
    with pytest.raises(ValueError, match="prior_var_cap must be a finite number > 0"):
        sandlash.estimate(sc.system, tr.u, tr.y, "ukf", prior_var_cap=0.0)
    with pytest.raises(ValueError, match="particles: only the particle filters"):
        sandlash.estimate(sc.system, tr.u, tr.y, "ukf", particles=10)


def test_beats_skf_on_the_output_states_of_paper_xaxis(paper_xaxis):
    # the dead band is large against the signal there: the zone is uncertain near
    # every reversal, which the skf ignores and the ukf carries
    sc = paper_xaxis
    u_err, s_err = [], []
    for seed in range(6):
        tr = sandlash.simulate(sc.system, sc.u, seed=seed, x0=sc.x0)
        u_err.append(rmse(sandlash.estimate(sc.system, tr.u, tr.y, "ukf", x0=sc.prior_x0, P0=sc.prior_P0).x, tr.x, skip=50))
        s_err.append(rmse(sandlash.estimate(sc.system, tr.u, tr.y, "skf", x0=sc.prior_x0, P0=sc.prior_P0).x, tr.x, skip=50))
    u_err, s_err = np.mean(u_err, axis=0), np.mean(s_err, axis=0)
    assert np.all(u_err[2:] < 0.9 * s_err[2:])
    assert np.all(u_err[:2] < 1.01 * s_err[:2])
