"""The particle filters pf and rbpf: reproducibility, the reduction to a Kalman filter
when the backlash is the identity, missing measurements, the sampling prior, a sanity
check against skf on paper-xaxis, and argument errors."""

import math

import numpy as np
import pytest

import reference
import sandlash
from conftest import random_system
from sandlash import _core
from sandlash.estimators import particle as particle_mod
from sandlash.evaluate import rmse

PARTICLE_METHODS = sandlash.estimators.PARTICLE_METHODS
FIELDS = ("x", "P", "zone", "v", "updated", "innovation", "innovation_cov", "ess")
# Agreement of the core with the plain implementation below, which draws the same
# random numbers but adds in another order (and takes logarithms from Python's math).
REFERENCE_TOL = 1e-9

M64 = (1 << 64) - 1


def plain_ziggurat():
    """The 256-layer ziggurat tables of the standard normal, as the core builds them."""
    r = 3.6541528853610088

    def f(x):
        return math.exp(-0.5 * x * x)

    v = r * f(r) + math.sqrt(math.pi / 2) * math.erfc(r / math.sqrt(2))
    x = [v / f(r), r]
    for i in range(1, 255):
        x.append(math.sqrt(-2.0 * math.log(min(f(x[i]) + v / x[i], 1.0))))
    x.append(0.0)
    return r, x, [0.0] + [f(xi) for xi in x[1:]]


class PlainRng:
    """splitmix64-seeded xoshiro256++ with ziggurat normals, written out plainly: the
    same stream as the core's generator."""

    ZIGGURAT = plain_ziggurat()

    def __init__(self, seed):
        sm, self.s = seed, []
        for _ in range(4):
            sm = (sm + 0x9E3779B97F4A7C15) & M64
            z = sm
            z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & M64
            z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & M64
            self.s.append(z ^ (z >> 31))

    def next_u64(self):
        s = self.s

        def rotl(x, r):
            return ((x << r) | (x >> (64 - r))) & M64

        out = (rotl((s[0] + s[3]) & M64, 23) + s[0]) & M64
        t = (s[1] << 17) & M64
        s[2] ^= s[0]
        s[3] ^= s[1]
        s[1] ^= s[2]
        s[0] ^= s[3]
        s[2] ^= t
        s[3] = rotl(s[3], 45)
        return out

    def uniform(self):
        return (self.next_u64() >> 11) * 2.0**-53

    def normal(self):
        r, xs, fs = self.ZIGGURAT
        while True:
            bits = self.next_u64()
            i, sign = bits & 0xFF, (-1.0 if bits & 0x100 else 1.0)
            x = (bits >> 11) * 2.0**-53 * xs[i]
            if x < xs[i + 1]:
                return sign * x
            if i == 0:
                while True:
                    a = -math.log(1.0 - self.uniform()) / r
                    b = -math.log(1.0 - self.uniform())
                    if 2.0 * b > a * a:
                        return sign * (r + a)
            if fs[i] + self.uniform() * (fs[i + 1] - fs[i]) < math.exp(-0.5 * x * x):
                return sign * x

    def draws(self, count):
        return [self.normal() for _ in range(count)]


def plain_particle_filter(system, method, u, y, x0, L0, LQ, P, seed, thr):
    """pf / rbpf as the estimators' docstring describes them, one particle at a time.

    The measurement is y = C x + c + r with the whole output matrix C = [[Cy1, 0],
    [0, C2]] (the L1-side rows first) and the offset c: the pf weighs a particle by
    N(y; C x + c, R); the rbpf, whose particle fixes x1, measures x2 through
    H = C[:, n1:] (zero rows for the L1 side) and weighs it by N(y; C [x1; m2-] + c,
    H P2- H' + R).
    """
    n1, n2, n = system.n1, system.n2, system.n
    A11, B11, C1 = system.l1.A, system.l1.B, system.l1.C[0]
    A22, B22 = system.l2.A, system.l2.B
    C, c = system.C, system.offset
    H = C[:, n1:]
    R, b = system.R, system.backlash
    bl = (b.m1, b.m2, b.d1, b.d2)
    rb = method == "rbpf"
    rng = PlainRng(seed)
    X, O, V, Z = np.zeros((P, n)), np.zeros(P), np.zeros(P), np.zeros(P, dtype=int)
    for i in range(P):
        z = np.zeros(n)
        z[:n1 if rb else n] = [rng.normal() for _ in range(n1 if rb else n)]
        X[i] = x0 + L0 @ z
        O[i] = C1 @ X[i, :n1]
        V[i], Z[i] = reference.backlash_step(O[i], O[i], b.v0, *bl)
    P2 = L0[n1:, n1:] @ L0[n1:, n1:].T if rb else np.zeros((n2, n2))
    L11, L21, L22 = LQ[:n1, :n1], LQ[n1:, :n1], LQ[n1:, n1:]
    w = np.full(P, 1.0 / P)
    out = {k: [] for k in FIELDS}

    def record(updated, innov, S):
        mean = w @ X
        D = X - mean
        cov = (w[:, None] * D).T @ D
        cov[n1:, n1:] += P2
        out["x"].append(mean)
        out["P"].append(cov)
        out["v"].append(w @ V)
        out["zone"].append(1 + int(np.argmax([w[Z == z].sum() for z in (1, 2, 3)])))
        out["ess"].append(1.0 / np.sum(w * w))
        out["updated"].append(updated)
        out["innovation"].append(innov)
        out["innovation_cov"].append(S)

    p = system.p
    record(False, np.full(p, np.nan), np.full((p, p), np.nan))
    for k in range(len(u) - 1):
        obs = ~np.isnan(y[k + 1])
        Co, Ho, Ro, yo = C[obs], H[obs], R[np.ix_(obs, obs)], y[k + 1][obs] - c[obs]
        P2p = A22 @ P2 @ A22.T + L22 @ L22.T
        S0 = Ho @ P2p @ Ho.T + Ro if rb else Ro
        if obs.any():
            Sinv = np.linalg.inv(S0)
            if rb:
                K = P2p @ Ho.T @ Sinv
                IKC = np.eye(n2) - K @ Ho
                P2 = IKC @ P2p @ IKC.T + K @ Ro @ K.T
        elif rb:
            P2 = P2p
        loglik = np.zeros(P)
        E = np.zeros((P, int(obs.sum())))
        for i in range(P):
            z = np.array(rng.draws(n1 if rb else n) + [0.0] * (n2 if rb else 0))
            x1 = A11 @ X[i, :n1] + B11 * u[k] + L11 @ z[:n1]
            x2 = A22 @ X[i, n1:] + B22 * V[i] + L21 @ z[:n1] + (0 if rb else L22 @ z[n1:])
            if obs.any():
                E[i] = yo - Co @ np.concatenate([x1, x2])
                loglik[i] = -0.5 * E[i] @ Sinv @ E[i]
                if rb:
                    x2 = x2 + K @ E[i]
            X[i] = np.concatenate([x1, x2])
            o = C1 @ x1
            V[i], Z[i] = reference.backlash_step(o, O[i], V[i], *bl)
            O[i] = o
        innov, S = np.full(p, np.nan), np.full((p, p), np.nan)
        if obs.any():
            e = w @ E
            innov[obs] = e
            S[np.ix_(obs, obs)] = S0 + (w[:, None] * E).T @ E - np.outer(e, e)
            lw = np.log(w) + loglik
            w = np.exp(lw - lw.max())
            w /= w.sum()
        record(bool(obs.any()), innov, S)
        if out["ess"][-1] < thr * P:
            # systematic: the particle whose cumulative weight first reaches (i + u) / P
            u0 = rng.uniform()
            cum = np.cumsum(w)
            idx = [min(int(np.searchsorted(cum, (i + u0) / P)), P - 1) for i in range(P)]
            X, O, V, Z = X[idx], O[idx], V[idx], Z[idx]
            w = np.full(P, 1.0 / P)
    return {k: np.array(v) for k, v in out.items()}


def short_xaxis(sc, steps=300, seed=4):
    tr = sandlash.simulate(sc.system, sc.u[:steps], seed=seed, x0=sc.x0)
    return tr


def assert_same(a, b):
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)


@pytest.mark.parametrize("method", PARTICLE_METHODS)
def test_seeded_runs_repeat_bit_for_bit_in_batch_and_streaming(paper_xaxis, method):
    sc = paper_xaxis
    tr = short_xaxis(sc)
    y = tr.y.copy()
    y[40:45] = np.nan
    kw = dict(particles=150, seed=123)
    a = sandlash.estimate(sc.system, tr.u, y, method, x0=sc.prior_x0, P0=sc.prior_P0, **kw)
    b = sandlash.estimate(sc.system, tr.u, y, method, x0=sc.prior_x0, P0=sc.prior_P0, **kw)
    assert_same(a, b)
    assert a.method == method
    f = sandlash.StreamingFilter(sc.system, method, x0=sc.prior_x0, P0=sc.prior_P0, **kw)
    first = f.state()
    np.testing.assert_array_equal(first.x, a.x[0])
    np.testing.assert_array_equal(first.P, a.P[0])
    assert first.k == 0 and first.ess == a.ess[0] == 150
    for k in range(len(tr.u) - 1):
        st = f.step(tr.u[k], y[k + 1, 0])
        assert st.k == k + 1
        np.testing.assert_array_equal(st.x, a.x[k + 1])
        np.testing.assert_array_equal(st.P, a.P[k + 1])
        assert st.zone == a.zone[k + 1] and st.v == a.v[k + 1] and st.updated == a.updated[k + 1]
        np.testing.assert_array_equal(st.innovation, a.innovation[k + 1])
        np.testing.assert_array_equal(st.innovation_cov, a.innovation_cov[k + 1])
        assert st.ess == a.ess[k + 1]


@pytest.mark.parametrize("method", PARTICLE_METHODS)
def test_core_matches_the_plain_implementation(paper_sim, method):
    rng = np.random.default_rng(3)
    cases = [(paper_sim.system, paper_sim.u[:40], paper_sim.prior_x0, paper_sim.prior_P0, 1)]
    # odd n1 (spare normals), two outputs, one of them sometimes missing, correlated Q
    s = random_system(rng, 1, 3, 2)
    cases.append((s, 2 * np.sin(0.1 * np.arange(40)), rng.normal(size=4), 0.3 * np.eye(4), 2))
    for system, u, x0, P0, seed in cases:
        tr = sandlash.simulate(system, u, seed=seed)
        y = tr.y.copy()
        y[7] = np.nan
        y[::4, 0] = np.nan
        e = sandlash.estimate(system, u, y, method, x0=x0, P0=P0, particles=25, seed=seed, ess_threshold=0.8)
        mean, L0, LQ = particle_mod.core_arguments(system, x0, P0, 1.0)
        ref = plain_particle_filter(system, method, u, y, mean, L0, LQ, 25, seed, 0.8)
        np.testing.assert_array_equal(e.zone, ref["zone"])
        np.testing.assert_array_equal(e.updated, ref["updated"])
        for f in ("x", "P", "v", "innovation", "innovation_cov", "ess"):
            np.testing.assert_allclose(getattr(e, f), ref[f], rtol=REFERENCE_TOL, atol=REFERENCE_TOL, err_msg=f)
        # resampling happened, and not at every step
        assert 0 < np.sum(e.ess < 0.8 * 25) < len(u) - 1


@pytest.mark.parametrize("method", PARTICLE_METHODS)
def test_different_seeds_differ_and_outputs_are_sane(paper_xaxis, method):
    sc = paper_xaxis
    tr = short_xaxis(sc)
    a = sandlash.estimate(sc.system, tr.u, tr.y, method, x0=sc.prior_x0, P0=sc.prior_P0, particles=100, seed=1)
    b = sandlash.estimate(sc.system, tr.u, tr.y, method, x0=sc.prior_x0, P0=sc.prior_P0, particles=100, seed=2)
    assert not np.array_equal(a.x, b.x)
    for e in (a, b):
        assert np.isfinite(e.x).all() and np.isfinite(e.P).all()
        assert set(np.unique(e.zone)) <= {1, 2, 3}
        assert ((e.ess >= 1 - 1e-9) & (e.ess <= 100 + 1e-9)).all()
        assert e.updated[1:].all() and not e.updated[0]
        # P is a covariance: symmetric with a non-negative spectrum
        np.testing.assert_array_equal(e.P, np.transpose(e.P, (0, 2, 1)))
        assert np.linalg.eigvalsh(e.P).min() > -1e-12
        # S includes R
        assert (e.innovation_cov[1:, 0, 0] >= sc.system.R[0, 0]).all()


def identity_backlash_case(seed):
    # m1 = m2 = 1, d1 = d2 = 0: v = o except in the memory zone, which then only
    # happens on exact ties (see tests/test_estimators.py::
    # test_identity_backlash_reduces_skf_to_kf). v0 far below every particle's
    # o(0) makes the first step rising for all of them, so the exact model is the
    # linear cascade of the "kf" method and the Kalman filter is the exact posterior.
    rng = np.random.default_rng(seed)
    s = random_system(rng, 2, 2, 1, backlash=sandlash.Backlash(1.0, 1.0, 0.0, 0.0, v0=-100.0))
    tr = sandlash.simulate(s, np.sin(0.05 * np.arange(400)) * 3, seed=seed)
    x0, P0 = np.zeros(4), 0.5 * np.eye(4)
    kf = sandlash.estimate(s, tr.u, tr.y, "kf", x0=x0, P0=P0)
    return s, tr, x0, P0, kf


def test_pf_approaches_the_kalman_filter_as_particles_grow():
    err = {100: [], 3000: []}
    for seed in (11, 12):
        s, tr, x0, P0, kf = identity_backlash_case(seed)
        for P in err:
            pf = sandlash.estimate(s, tr.u, tr.y, "pf", x0=x0, P0=P0, particles=P, seed=seed)
            assert (pf.zone[1:] == 1).mean() > 0.3 and 2 not in pf.zone
            err[P].append(np.mean(np.abs(pf.x - kf.x)))
    # Monte Carlo error shrinks like 1/sqrt(P): sqrt(30) = 5.5 in theory
    assert np.mean(err[3000]) < 0.4 * np.mean(err[100])


def test_rbpf_matches_the_kalman_filter_with_a_few_hundred_particles():
    for seed in (11, 12):
        s, tr, x0, P0, kf = identity_backlash_case(seed)
        rb = sandlash.estimate(s, tr.u, tr.y, "rbpf", x0=x0, P0=P0, particles=300, seed=seed)
        scale = np.mean(kf.std)
        # the estimate and its uncertainty agree to a small part of the posterior spread
        # (measured over seeds 11-14: at most 0.11 and 0.054), and so do the innovations
        # and their covariance (at most 0.09 of sqrt(R) and 4 %)
        assert np.mean(np.abs(rb.x - kf.x)) < 0.2 * scale
        assert np.mean(np.abs(rb.std - kf.std)) < 0.1 * scale
        assert np.mean(np.abs(rb.innovation[1:] - kf.innovation[1:])) < 0.2 * np.sqrt(s.R[0, 0])
        assert np.mean(np.abs(rb.innovation_cov[1:] / kf.innovation_cov[1:] - 1)) < 0.08


@pytest.mark.parametrize("method", PARTICLE_METHODS)
def test_missing_measurements_leave_the_weights_alone(paper_sim, method):
    sc = paper_sim
    tr = sandlash.simulate(sc.system, sc.u[:300], seed=3, x0=sc.x0)
    y = tr.y.copy()
    missing = np.zeros(300, dtype=bool)
    missing[[5, 6, 7, 100, 299]] = True
    missing[150:190] = True
    y[missing] = np.nan
    e = sandlash.estimate(sc.system, tr.u, y, method, x0=sc.prior_x0, P0=sc.prior_P0, particles=100, seed=0)
    assert not e.updated[missing].any() and e.updated[1:][~missing[1:]].all()
    assert np.isnan(e.innovation[missing]).all() and np.isnan(e.innovation_cov[missing]).all()
    assert np.isfinite(e.innovation[1:][~missing[1:]]).all()
    for k in np.flatnonzero(missing):
        # no reweighting: the ESS is the previous one, or the full cloud after resampling
        assert e.ess[k] == e.ess[k - 1] or np.isclose(e.ess[k], 100)
    # no measurement at all: the weights never move and no particle is resampled
    none = sandlash.estimate(sc.system, tr.u, np.full(300, np.nan), method, x0=sc.prior_x0, P0=sc.prior_P0,
                             particles=50, seed=0)
    assert not none.updated.any()
    np.testing.assert_allclose(none.ess, 50, rtol=1e-12)


def test_partly_missing_outputs_use_the_observed_ones():
    rng = np.random.default_rng(17)
    s = random_system(rng, 2, 2, 2)
    tr = sandlash.simulate(s, 2 * np.sin(0.1 * np.arange(200)), seed=3)
    y = tr.y.copy()
    y[::3, 0] = np.nan
    y[::5, 1] = np.nan
    for method in PARTICLE_METHODS:
        e = sandlash.estimate(s, tr.u, y, method, P0=0.5, particles=100, seed=1)
        part = np.isnan(y[:, 0]) ^ np.isnan(y[:, 1])
        assert e.updated[1:][part[1:]].all()
        assert np.isnan(e.innovation[np.isnan(y)]).all()
        assert np.isfinite(e.innovation[1:][~np.isnan(y[1:])]).all()


def test_the_prior_is_clipped_and_the_first_row_is_the_cloud(paper_xaxis):
    sc = paper_xaxis
    tr = short_xaxis(sc, steps=5)
    P = 4000
    # the paper's P0 = 1e6 I is clipped to the cap (default 1) ...
    e = sandlash.estimate(sc.system, tr.u, tr.y, "pf", x0=sc.prior_x0, P0=sc.prior_P0, particles=P, seed=5)
    np.testing.assert_allclose(e.P[0], np.eye(4), atol=0.1)
    assert np.abs(e.x[0] - sc.prior_x0).max() < 5 / np.sqrt(P)
    assert not np.array_equal(e.x[0], sc.prior_x0)  # the cloud's mean, not x0
    # ... to a chosen cap; a prior below the cap is used as it is
    e = sandlash.estimate(sc.system, tr.u, tr.y, "pf", x0=sc.prior_x0, P0=sc.prior_P0, particles=P, seed=5,
                          prior_var_cap=0.25)
    np.testing.assert_allclose(e.P[0], 0.25 * np.eye(4), atol=0.025)
    P0 = np.diag([0.1, 0.02, 0.05, 0.01])
    e = sandlash.estimate(sc.system, tr.u, tr.y, "rbpf", x0=sc.prior_x0, P0=P0, particles=P, seed=5)
    np.testing.assert_allclose(e.P[0], P0, atol=0.01)
    # the clipping itself
    P0 = np.array([[4.0, 1.0], [1.0, 0.5]])
    lam, V = np.linalg.eigh(P0)
    np.testing.assert_allclose(particle_mod.sampling_prior(P0, 1.0), V @ np.diag(np.minimum(lam, 1.0)) @ V.T)


def test_lower_factor_handles_singular_matrices():
    for Q in (np.diag([1e-4, 0.0, 2e-4, 0.0]), np.outer([1.0, 2.0, 0.0, -1.0], [1.0, 2.0, 0.0, -1.0]),
              np.zeros((3, 3)), np.array([[2.0, 1.0], [1.0, 2.0]])):
        L = particle_mod.lower_factor(Q, "Q")
        np.testing.assert_array_equal(L, np.tril(L))
        np.testing.assert_allclose(L @ L.T, Q, rtol=0, atol=1e-14 * max(1.0, np.abs(Q).max()))
    # a system whose Q is singular runs through both filters
    sc = sandlash.scenarios.paper_sim()
    s = sandlash.SandwichSystem(sc.system.l1, sc.system.backlash, sc.system.l2,
                                Q=np.diag([0.005, 0.0, 0.005, 0.0]), R=sc.system.R)
    tr = sandlash.simulate(s, sc.u[:100], seed=1, x0=sc.x0)
    for method in PARTICLE_METHODS:
        e = sandlash.estimate(s, tr.u, tr.y, method, x0=sc.prior_x0, P0=sc.prior_P0, particles=50)
        assert np.isfinite(e.x).all()


def test_rbpf_is_no_worse_than_skf_on_paper_xaxis(paper_xaxis):
    # A sanity check, not a benchmark: over five noise seeds the RMSE of rbpf with 200
    # particles against the actual states is at most skf's on every state, after the
    # first second (50 steps). The first steps measure the priors rather than the
    # filters: paper-xaxis starts the filters at x̂(0) = x(0) = 0, and skf, whose
    # estimate starts in the memory zone where x1 is decoupled from the data, keeps
    # x̂1 on the exact initial value however large its P0; the particle filters sample
    # x1(0) from the clipped prior (variance 1) and need about 20 steps to pin it down.
    # Over the whole run that transient makes rbpf's x1 RMSE about 4 % larger than
    # skf's; from step 20 on the two agree on x1 and rbpf is about 18 % better on x2.
    skip = 50
    sc = paper_xaxis
    errs = {"skf": [], "rbpf": []}
    for seed in range(5):
        tr = sandlash.simulate(sc.system, sc.u, seed=seed, x0=sc.x0)
        skf = sandlash.estimate(sc.system, tr.u, tr.y, "skf", x0=sc.prior_x0, P0=sc.prior_P0)
        rb = sandlash.estimate(sc.system, tr.u, tr.y, "rbpf", x0=sc.prior_x0, P0=sc.prior_P0, particles=200, seed=seed)
        errs["skf"].append(rmse(skf.x, tr.x, skip=skip))
        errs["rbpf"].append(rmse(rb.x, tr.x, skip=skip))
    skf, rb = np.mean(errs["skf"], axis=0), np.mean(errs["rbpf"], axis=0)
    # On x1 the data say little (skf's x̂1 is already as good as a 2000-particle rbpf's),
    # so there the two tie up to the Monte Carlo error of 200 particles (measured: 0.2 %);
    # on x2 rbpf is clearly better.
    assert (rb[:2] <= 1.01 * skf[:2]).all(), f"rbpf {rb} vs skf {skf}"
    assert (rb[2:] <= 0.9 * skf[2:]).all(), f"rbpf {rb} vs skf {skf}"


def test_ess_of_kalman_methods_is_nan(paper_sim):
    sc = paper_sim
    tr = sandlash.simulate(sc.system, sc.u[:20], seed=0, x0=sc.x0)
    e = sandlash.estimate(sc.system, tr.u, tr.y, "skf", x0=sc.prior_x0, P0=sc.prior_P0)
    assert e.ess.shape == (20,) and np.isnan(e.ess).all()
    f = sandlash.StreamingFilter(sc.system, "mkf", x0=sc.prior_x0, P0=sc.prior_P0)
    assert np.isnan(f.step(tr.u[0], tr.y[1]).ess)
    # one particle: a noisy simulation that never resamples
    e = sandlash.estimate(sc.system, tr.u, tr.y, "pf", x0=sc.prior_x0, P0=sc.prior_P0, particles=1)
    assert (e.ess == 1).all() and (e.P == 0).all()


def test_argument_errors(paper_sim):
    s = paper_sim.system
    u, y = np.zeros(10), np.zeros((10, 1))
    bad = [
        (dict(particles=0), r"particles must be between 1 and 1000000, got 0"),
        (dict(particles=_core.MAX_PARTICLES + 1), r"particles must be between 1 and 1000000"),
        (dict(particles=2.5), r"particles must be an integer, got 2.5"),
        (dict(particles=True), r"particles must be an integer, got True"),
        (dict(seed=-1), r"seed must be an integer in \[0, 2\*\*64\), got -1"),
        (dict(seed=2**64), r"seed must be an integer in \[0, 2\*\*64\)"),
        (dict(seed=1.0), r"seed must be an integer, got 1.0"),
        (dict(ess_threshold=0.0), r"ess_threshold must be in \(0, 1\], got 0.0"),
        (dict(ess_threshold=1.5), r"ess_threshold must be in \(0, 1\], got 1.5"),
        (dict(ess_threshold=np.nan), r"ess_threshold must be in \(0, 1\], got nan"),
        (dict(ess_threshold="half"), r"ess_threshold must be a number, got 'half'"),
        (dict(prior_var_cap=0.0), r"prior_var_cap must be a finite number > 0, got 0.0"),
        (dict(prior_var_cap=np.inf), r"prior_var_cap must be a finite number > 0, got inf"),
    ]
    for method in PARTICLE_METHODS:
        for kw, msg in bad:
            with pytest.raises(ValueError, match=msg):
                sandlash.estimate(s, u, y, method, **kw)
            with pytest.raises(ValueError, match=msg):
                sandlash.StreamingFilter(s, method, **kw)
    # numpy integers are integers
    sandlash.estimate(s, u, y, "pf", particles=np.int64(5), seed=np.uint64(2**63))
    for method in sandlash.KALMAN_METHODS:
        with pytest.raises(ValueError, match=f"particles, seed: only the particle filters pf and rbpf take "
                                             f"these arguments, not method '{method}'"):
            sandlash.estimate(s, u, y, method, particles=10, seed=1)
        with pytest.raises(ValueError, match="ess_threshold: only the particle filters pf and rbpf take this"):
            sandlash.StreamingFilter(s, method, ess_threshold=0.5)
    with pytest.raises(ValueError, match="method must be one of mkf, skf, kf, ukf, pf, rbpf; got 'ppf'"):
        sandlash.estimate(s, u, y, "ppf")


def test_core_checks_its_particle_arguments(paper_sim):
    m = paper_sim.system.core_model
    u, y, x0, eye = np.zeros(3), np.zeros((3, 1)), np.zeros(4), np.eye(4)
    lq = np.sqrt(0.005) * eye
    ok = _core.particle_estimate(m, "pf", u, y, x0, eye, lq, 10, 0, 0.5)
    assert ok.ess is not None and ok.ess.shape == (3,)
    with pytest.raises(sandlash.InvalidParameterError, match="LQ must be a factor of Q"):
        _core.particle_estimate(m, "pf", u, y, x0, eye, eye, 10, 0, 0.5)
    with pytest.raises(sandlash.InvalidParameterError, match="L0 must be lower triangular"):
        _core.particle_estimate(m, "rbpf", u, y, x0, np.ones((4, 4)), lq, 10, 0, 0.5)
    with pytest.raises(sandlash.InvalidParameterError, match="particles must be between 1 and 1000000"):
        _core.particle_estimate(m, "pf", u, y, x0, eye, lq, 0, 0, 0.5)
    with pytest.raises(sandlash.InvalidParameterError, match=r"ess_threshold must be in \(0, 1\]"):
        _core.CoreParticleFilter(m, "rbpf", x0, eye, lq, 10, 0, 0.0)
    with pytest.raises(sandlash.DimensionError, match="y has 2 entries, expected 3"):
        _core.particle_estimate(m, "pf", u, y[:2], x0, eye, lq, 10, 0, 0.5)
    with pytest.raises(sandlash.NonFiniteError, match="u has a non-finite entry at flat index 1"):
        _core.particle_estimate(m, "pf", np.array([0.0, np.nan, 0.0]), y, x0, eye, lq, 10, 0, 0.5)
    with pytest.raises(ValueError, match="method must be one of 'pf', 'rbpf'"):
        _core.particle_estimate(m, "kf", u, y, x0, eye, lq, 10, 0, 0.5)
