"""The model records: the paper's check values and every validation error."""

import numpy as np
import pytest

import reference
import sandlash
from conftest import PAPER_TOL, random_system


def test_paper_sim_switched_model_matches_the_printed_values(paper_sim):
    sm = paper_sim.system.switched_model()
    # paper section 4, eq. (20) and the lines after it (paper-notes §3)
    np.testing.assert_allclose(sm.A1[2], [0.288, 0.36, 0.5, 0.0], rtol=0, atol=PAPER_TOL)
    np.testing.assert_allclose(sm.A3[2], [0.36, 0.45, 0.5, 0.0], rtol=0, atol=PAPER_TOL)
    np.testing.assert_allclose(sm.eta1, [0, 0, -0.0072, 0], rtol=0, atol=PAPER_TOL)
    np.testing.assert_allclose(sm.eta3, [0, 0, 0.027, 0], rtol=0, atol=PAPER_TOL)
    # the rest of the structure: eqs. (9)-(11)
    A11 = np.array([[0.25, 0], [0.1, 0.75]])
    A22 = np.array([[0.5, 0], [0.3, 0.4]])
    for A in sm.A:
        np.testing.assert_array_equal(A[:2, :2], A11)
        np.testing.assert_array_equal(A[:2, 2:], 0)
        np.testing.assert_array_equal(A[2:, 2:], A22)
    np.testing.assert_array_equal(sm.A2[2:, :2], 0)
    np.testing.assert_array_equal(sm.B, [0.05, 0, 0, 0])
    np.testing.assert_array_equal(sm.C, [[0, 0, 0.3, 0.2]])
    np.testing.assert_array_equal(sm.eta2, [0, 0, 0.9, 0])
    # the KF's cascade with v = o: A21 = B22 C1 = [[0.36, 0.45], [0, 0]]
    np.testing.assert_allclose(sm.A_kf[2:, :2], [[0.36, 0.45], [0, 0]], atol=PAPER_TOL)


def test_switched_model_matches_the_reference_on_random_systems():
    rng = np.random.default_rng(3)
    for n1, n2, p in [(1, 1, 1), (3, 2, 2), (4, 4, 1), (2, 3, 2)]:
        s = random_system(rng, n1, n2, p)
        sm = s.switched_model()
        b = s.backlash
        ref = reference.switched_matrices(s.l1.A, s.l1.B, s.l1.C[0], s.l2.A, s.l2.B, s.l2.C,
                                          b.m1, b.m2, b.d1, b.d2)
        for key in ("A1", "A2", "A3", "B", "C", "eta1", "eta2", "eta3", "A_kf"):
            np.testing.assert_allclose(getattr(sm, key), ref[key], rtol=1e-15, atol=1e-15, err_msg=key)


def test_noise_covariance_forms(paper_sim):
    s = paper_sim.system
    kw = dict(l1=s.l1, backlash=s.backlash, l2=s.l2, dt=s.dt)
    a = sandlash.SandwichSystem(Q=0.005, R=2e-4, **kw)
    b = sandlash.SandwichSystem(Q=[0.005] * 4, R=[2e-4], **kw)
    c = sandlash.SandwichSystem(Q=0.005 * np.eye(4), R=[[2e-4]], **kw)
    assert a == b == c
    np.testing.assert_array_equal(a.Q, 0.005 * np.eye(4))
    # a singular but semidefinite Q is allowed
    sandlash.SandwichSystem(Q=[0.0, 0.0, 1e-3, 1e-3], R=1e-3, **kw)


def test_records_are_frozen(paper_sim):
    s = paper_sim.system
    with pytest.raises(AttributeError):
        s.dt = 2.0
    with pytest.raises(ValueError):
        s.Q[0, 0] = 1.0  # read-only array
    with pytest.raises(AttributeError):
        s.backlash.d1 = 0.5


def test_tuples_are_accepted_for_the_blocks(paper_sim):
    s = paper_sim.system
    t = sandlash.SandwichSystem((s.l1.A, s.l1.B, s.l1.C), s.backlash, (s.l2.A, s.l2.B, s.l2.C), s.Q, s.R, s.dt)
    assert t == s


def _build(**over):
    base = dict(
        l1=([[0.25, 0.0], [0.1, 0.75]], [0.05, 0.0], [[0.4, 0.5]]),
        backlash=sandlash.Backlash(0.8, 1.0, 0.01, 0.03),
        l2=([[0.5, 0.0], [0.3, 0.4]], [0.9, 0.0], [[0.3, 0.2]]),
        Q=0.005, R=2e-4, dt=0.1,
    )
    base.update(over)
    return sandlash.SandwichSystem(**base)


A2 = [[0.5, 0.0], [0.3, 0.4]]


@pytest.mark.parametrize("over, msg", [
    (dict(l2=(A2, [0.9, 0.0], [[0.3, 0.2, 0.1]])), r"l2\.C has 3 columns but l2\.A is 2x2"),
    (dict(l2=(A2, [0.9, 0.0, 1.0], [[0.3, 0.2]])), r"l2\.B has 3 rows but l2\.A is 2x2"),
    (dict(l1=([[0.25, 0.0]], [0.05], [[0.4]])), r"l1\.A must be a non-empty square matrix, got shape 1x2"),
    (dict(l1=([[0.25, 0.0], [0.1, 0.75]], [[0.05, 1.0], [0.0, 1.0]], [[0.4, 0.5]])), r"l1\.B must be a column"),
    (dict(l1=([[0.25, 0.0], [0.1, 0.75]], [0.05, 0.0], [[0.4, 0.5], [1.0, 0.0]])), r"l1\.C must have one row"),
    (dict(l2=([[0.5, np.nan], [0.3, 0.4]], [0.9, 0.0], [[0.3, 0.2]])), r"l2\.A must be finite, but entry \(0, 1\)"),
    (dict(l1=([[0.25, 0.0], [0.1, 0.75]], ["a", 0.0], [[0.4, 0.5]])), r"l1\.B must be numeric"),
    (dict(l1="not a block"), r"l1 must be a sandlash\.LinearSubsystem or an \(A, B, C\) tuple"),
    (dict(backlash=(0.8, 1.0, 0.01, 0.03)), r"backlash must be a sandlash\.Backlash"),
    (dict(Q=np.eye(3)), r"Q is 3x3 but the system needs 4x4"),
    (dict(Q=[1.0, 1.0]), r"Q has 2 diagonal entries but the system needs 4"),
    (dict(Q=[[1, 0.5, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]), r"Q must be symmetric"),
    (dict(Q=np.diag([1.0, 1.0, -0.1, 1.0])), r"Q must be positive semidefinite; its smallest eigenvalue is -0\.1"),
    (dict(Q=np.inf), r"Q must be finite"),
    (dict(R=0.0), r"R must be positive definite; its smallest eigenvalue is 0"),
    (dict(R=-1.0), r"R must be positive definite"),
    (dict(R=np.eye(2)), r"R is 2x2 but the system needs 1x1"),
    (dict(dt=0.0), r"dt must be > 0"),
    (dict(dt=np.nan), r"dt must be finite"),
])
def test_validation_errors_name_the_field(over, msg):
    with pytest.raises(ValueError, match=msg):
        _build(**over)


def test_linear_subsystem_alone():
    s = sandlash.LinearSubsystem([[0.5]], [[1.0]], [2.0])
    assert (s.n, s.p) == (1, 1) and s.B.shape == (1,) and s.C.shape == (1, 1)
    with pytest.raises(ValueError, match=r"^C has 2 columns but A is 1x1"):
        sandlash.LinearSubsystem([[0.5]], [1.0], [1.0, 2.0])


def test_capacity_limits():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match=r"n1 \+ n2 = 17 states, at most 16"):
        random_system(rng, 9, 8, 1)
    with pytest.raises(ValueError, match=r"l2\.C has 5 rows \(outputs\), at most 4"):
        random_system(rng, 1, 2, 5)


def test_a_system_pickles_after_its_core_model_was_built(paper_xaxis):
    # a system goes to worker processes: the binding's cached model must not travel
    import pickle

    sc = paper_xaxis
    system = sc.system
    before = sandlash.estimate(system, sc.u[:100], np.zeros(100), "skf")  # builds system.core_model
    copy = pickle.loads(pickle.dumps(system))
    assert copy == system and "core_model" not in vars(copy)
    after = sandlash.estimate(copy, sc.u[:100], np.zeros(100), "skf")
    np.testing.assert_array_equal(after.x, before.x)
