"""Simulation against the reference implementation, and the noise it draws."""

import numpy as np
import pytest

import reference
import sandlash
from conftest import TOL, assert_rows_close, random_system, reference_args


def _check_against_reference(system, u, x0, seed):
    tr = sandlash.simulate(system, u, seed=seed, x0=x0)
    ref = reference.simulate(*reference_args(system), u, x0, tr.w, tr.r)
    for key in ("x", "y", "x_clean", "y_clean", "o", "v"):
        assert_rows_close(getattr(tr, key), ref[key], TOL, key, per_row=False)
    np.testing.assert_array_equal(tr.zone, ref["zone"])
    return tr


def test_paper_scenarios_match_the_reference(paper_sim, paper_xaxis):
    for sc in (paper_sim, paper_xaxis):
        tr = _check_against_reference(sc.system, sc.u, sc.x0, seed=5)
        np.testing.assert_allclose(tr.t, np.arange(sc.steps) * sc.system.dt)
        assert set(np.unique(tr.zone)) == {1, 2, 3}


def test_random_systems_match_the_reference():
    rng = np.random.default_rng(11)
    for n1 in range(1, 5):
        for n2 in range(1, 5):
            p = 1 + (n1 + n2) % 2
            s = random_system(rng, n1, n2, p)
            u = np.sin(0.07 * np.arange(300)) * 2 + rng.normal(size=300)
            _check_against_reference(s, u, rng.normal(size=n1 + n2), seed=int(rng.integers(1 << 30)))


def test_clean_trajectory_is_the_noise_free_recursion(paper_sim):
    s = paper_sim.system
    tr = sandlash.simulate(s, paper_sim.u, seed=1, x0=paper_sim.x0)
    quiet = sandlash.simulate(s, paper_sim.u, x0=paper_sim.x0, w=np.zeros((paper_sim.steps, 4)),
                              r=np.zeros((paper_sim.steps, 1)))
    np.testing.assert_array_equal(tr.x_clean, quiet.x)
    np.testing.assert_array_equal(tr.y_clean, quiet.y)
    np.testing.assert_array_equal(quiet.x, quiet.x_clean)
    assert np.max(np.abs(tr.x - tr.x_clean)) > 0.05


def test_seed_repeats_and_differs(paper_sim):
    s, u = paper_sim.system, paper_sim.u
    a = sandlash.simulate(s, u, seed=3)
    b = sandlash.simulate(s, u, seed=3)
    c = sandlash.simulate(s, u, seed=4)
    np.testing.assert_array_equal(a.y, b.y)
    assert not np.array_equal(a.y, c.y)
    g = sandlash.simulate(s, u, seed=np.random.default_rng(3))
    np.testing.assert_array_equal(a.y, g.y)


def test_drawn_noise_has_the_model_covariance():
    rng = np.random.default_rng(2)
    s = random_system(rng, 2, 2, 2)
    N = 200_000
    tr = sandlash.simulate(s, np.zeros(N), seed=9)
    # sample covariance within a few standard errors of Q and R (relative error ~ 1/sqrt(N))
    for noise, cov in ((tr.w, s.Q), (tr.r, s.R)):
        emp = noise.T @ noise / N
        scale = np.sqrt(np.outer(np.diag(cov), np.diag(cov)))
        assert np.max(np.abs(emp - cov) / scale) < 5 * np.sqrt(2.0 / N)


def test_bad_arguments(paper_sim):
    s = paper_sim.system
    with pytest.raises(ValueError, match=r"u\[2\] is nan, expected a finite number"):
        sandlash.simulate(s, [0.0, 1.0, np.nan])
    with pytest.raises(ValueError, match="u must be one-dimensional"):
        sandlash.simulate(s, np.zeros((3, 2)))
    with pytest.raises(ValueError, match=r"x0 must have 4 entries \(n1 \+ n2\), got shape \(3,\)"):
        sandlash.simulate(s, np.zeros(5), x0=[0, 0, 0])
    with pytest.raises(ValueError, match="give both w and r"):
        sandlash.simulate(s, np.zeros(5), w=np.zeros((5, 4)))
    with pytest.raises(ValueError, match=r"w must have shape \(5, 4\)"):
        sandlash.simulate(s, np.zeros(5), w=np.zeros((5, 3)), r=np.zeros(5))
    with pytest.raises(ValueError, match="system must be a sandlash.SandwichSystem"):
        sandlash.simulate("paper-sim", np.zeros(5))
