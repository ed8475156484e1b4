"""The Jacobian of fit_records' simulation error (issue 11, item 6): one forward-mode
run of the clean output per record along the parameters, the record's x(0) and the
memory's lambda, the offsets' columns analytic. Checked against central differences of
the residual itself, at points away from the backlash's switchings."""

from __future__ import annotations

import numpy as np
import pytest

import sandlash
from sandlash import scenarios
from sandlash.identify import Structure
from sandlash.identify.batch import Record
from sandlash.identify.records import Start, _records_problem, fit_records, rest_start
from sandlash.inputs import random_binary

ST = Structure(2, 2)
ST_M = Structure(2, 2, p1=1)
TRUTH = ST.theta(scenarios.paper_xaxis().system)
# a motor-encoder model (B22[0] free), the one tests/test_identify_outputs.py uses
THETA_M = np.array([0.4, 0.1, 0.16, 0.26, 0.11, 0.99, 0.15, 0.5, 0.48, 2.5, 0.63])
N = 300


def _records(st: Structure, theta: np.ndarray, count: int, offset: np.ndarray) -> list[Record]:
    """``count`` noisy records of the model ``theta`` (each its own input), ``offset``
    added, a few samples missing (with two outputs, single entries too)."""
    R = 1e-4 * np.eye(st.p)
    system = st.system(theta, 1e-5, R, dt=0.02)
    out = []
    for i in range(count):
        u = random_binary(N, seed=10 + i)
        y = sandlash.simulate(system, u, seed=20 + i).y.copy() + offset
        y[3 + i::41] = np.nan
        if st.p == 1:
            y = y[:, 0]
        else:
            y[17 + i::53, 1] = np.nan  # the load encoder alone missing
        out.append(Record(u, y))
    return out


def _starts(st: Structure, theta: np.ndarray, records: list[Record], offset: np.ndarray,
            lams: list[float], o0: list[float]) -> list[Start]:
    """Starts near the records' rest starts, L1's output o(0) = ``o0`` (None: twice the
    o(0) past which the band is empty, hi - lo = (m2 - 1) o + d1 + m2 d2 < 0) and v(-1)
    at the fraction ``lam`` across the band (lo where the band is empty)."""
    rng = np.random.default_rng(4)
    d1, m2, d2 = theta[st.backlash_slice]
    out = []
    for rec, lam, o in zip(records, lams, o0):
        if o is None:
            o = -2.0 * (d1 + m2 * d2) / (m2 - 1.0)
        s = rest_start(st, theta, rec.u, rec.y, offset if st.p > 1 else float(offset[0]))
        x0 = s.x0 * (1.0 + 0.05 * rng.standard_normal(s.x0.shape))
        x0[0] = o
        lo, hi = o - d1, m2 * (o + d2)
        c = offset + 0.01 * rng.standard_normal(offset.shape)
        out.append(Start(x0, lo + lam * max(hi - lo, 0.0), float(c[0]) if st.p == 1 else c))
    return out


def _central(f, x: np.ndarray) -> np.ndarray:
    J = np.empty((f(x).shape[0], x.shape[0]))
    for i in range(x.shape[0]):
        h = 1e-6 * max(abs(x[i]), 0.1)
        xp, xm = x.copy(), x.copy()
        xp[i] += h
        xm[i] -= h
        J[:, i] = (f(xp) - f(xm)) / (2 * h)
    return J


CASES = [
    # structure, parameters, offsets, fixed, o(0) per record (None: where the band is
    # empty), lambda per record
    (ST, TRUTH, True, False, [0.3, -0.8, None], [0.3, 0.7, 0.5]),
    (ST, TRUTH, False, False, [0.3, -0.8], [0.6, 0.2]),
    (ST, TRUTH, True, True, [0.3, None], [0.4, 0.5]),
    (ST_M, THETA_M, True, False, [0.3, -0.8], [0.3, 0.7]),
    (ST_M, THETA_M, False, False, [0.5, 0.1, -0.4], [0.5, 0.25, 0.8]),
    (ST_M, THETA_M, True, True, [0.3, -0.8], [0.3, 0.7]),
]


@pytest.mark.parametrize("st, theta, offsets, fixed, o0, lams", CASES)
def test_the_jacobian_equals_central_differences_of_the_residual(st, theta, offsets, fixed, o0, lams):
    """Every column (parameters, each record's x(0), lambda and offsets) equals central
    differences of the weighted residual of the finite samples to 1e-6 of the column's
    largest entry, at parameters 1 % off the records' model; a record's start columns
    are zero in the other records' rows."""
    offset = np.array([0.4, -1.3])[-st.p:] if offsets else np.zeros(st.p)
    records = _records(st, theta, len(o0), offset)
    point = theta * (1.0 + 0.01 * np.random.default_rng(1).standard_normal(theta.shape))
    starts = _starts(st, point, records, offset, lams, o0)
    prob = _records_problem(st, records, point, starts, offsets=offsets, fixed=fixed)
    assert callable(prob.jac)
    x = prob.p
    J = prob.jac(x)
    D = _central(prob.residual, x)
    assert J.shape == D.shape
    scale = np.max(np.abs(D), axis=0)
    assert np.all(scale > 0) or (None in o0)  # only an empty band's lambda has no effect
    np.testing.assert_array_less(np.max(np.abs(J - D), axis=0), 1e-6 * scale + 1e-12)
    # block sparsity, exactly
    k = 0 if fixed else st.size
    n = st.n1 + st.n2
    per = n + 1 + st.p * int(offsets)
    rows = np.cumsum([0] + [int(np.isfinite(r.y).sum()) for r in records])
    for r in range(len(records)):
        cols = slice(k + r * per, k + (r + 1) * per)
        outside = np.ones(rows[-1], dtype=bool)
        outside[rows[r]:rows[r + 1]] = False
        assert np.all(J[outside, cols] == 0.0)
    for r, o in enumerate(o0):
        if o is None:  # lambda moves nothing when the band is empty
            assert np.all(J[:, k + r * per + n] == 0.0)


def test_where_the_simulation_diverges_the_jacobian_is_its_differences():
    """At parameters whose simulation overflows (L1's pole at 30), the residual is its
    1e150 constant and the Jacobian falls back to differences of it: zero, finite."""
    records = _records(ST, TRUTH, 2, np.zeros(1))
    starts = _starts(ST, TRUTH, records, np.zeros(1), [0.5, 0.5], [0.3, 0.3])
    prob = _records_problem(ST, records, TRUTH, starts, offsets=True, fixed=False)
    x = prob.p.copy()
    x[1] = 30.0  # l1.A[1,1]
    assert np.all(prob.residual(x) == 1e150)
    J = prob.jac(x)
    assert J.shape == (prob.residual(x).shape[0], x.shape[0]) and np.all(J == 0.0)


def test_orders_past_the_core_directions_take_differences():
    """Structure(8, 8): 34 parameters + 16 states + lambda are more directions than one
    forward-mode run carries (32), so the fit takes scipy's '2-point'."""
    st = Structure(8, 8)
    u = random_binary(50, seed=1)
    rec = Record(u, np.zeros(50))
    theta = np.zeros(st.size)
    theta[st.backlash_slice] = (0.1, 1.0, 0.1)
    prob = _records_problem(st, [rec], theta, [Start(np.zeros(16), 0.0, 0.0)], offsets=True, fixed=False)
    assert prob.jac == "2-point"


def test_an_unknown_jacobian_is_refused():
    rec = _records(ST, TRUTH, 1, np.zeros(1))[0]
    with pytest.raises(ValueError, match="jacobian must be 'forward' or '2-point'"):
        fit_records(ST, [rec], TRUTH, [Start(np.zeros(4), 0.0, 0.0)], jacobian="exact")


def test_a_column_below_rounding_is_zero_and_the_fit_still_recovers_the_truth():
    """A slow ramp up (tests/test_identify.py's, its first half), noise-free, from rest:
    L1's second initial state moves o(k) by pole^k, decayed to ~1e-25 before the
    backlash first moves, so its column is zero as differences see it (an exact 1e-25
    column would make least_squares' x_scale="jac" scale it by 1e25 and wreck the
    steps: the fit stayed 2 % off). The fit from 2 % off recovers the seven linear
    parameters and d1 (the falling side never engages: m2, d2 are free)."""
    system = scenarios.paper_xaxis().system
    u = (np.linspace(0, 1, 1200) + 0.02 * random_binary(1200, u_min=-1, u_max=1, seed=1))[:600]
    y = sandlash.simulate(system, u, w=np.zeros((u.size, 4)), r=np.zeros((u.size, 1))).y[:, 0]
    theta0 = TRUTH * 1.02
    start = rest_start(ST, theta0, u, y, 0.0)
    prob = _records_problem(ST, [Record(u, y)], theta0, [start], offsets=False, fixed=False)
    J = prob.jac(prob.p)
    D = _central(prob.residual, prob.p)
    assert np.all(D[:, ST.size + 1] == 0.0) and np.all(J[:, ST.size + 1] == 0.0)
    res, _ = fit_records(ST, [Record(u, y)], theta0, [start], offsets=False)
    keep = [0, 1, 2, 3, 4, 7, 8, 9]
    np.testing.assert_allclose(res.theta[keep], TRUTH[keep], rtol=1e-6)
    assert res.cost < 1e-12 * float(np.sum(y ** 2))


@pytest.mark.parametrize("st, theta, offset", [(ST, TRUTH, np.array([0.3])), (ST_M, THETA_M, np.array([0.2, -0.4]))])
def test_records_cost_is_the_sum_of_squared_simulation_errors(st, theta, offset):
    """records_cost against the simulation error summed by hand over the observed
    samples (with two outputs each divided by its spread over the records, as
    fit_records weighs them), and fit_records' own cost at its result."""
    from sandlash.identify.records import records_cost, simulate_record

    records = _records(st, theta, 2, offset)
    starts = _starts(st, theta, records, offset, [0.3, 0.6], [0.2, -0.5])
    pooled = np.vstack([r.y.reshape(N, -1) for r in records])
    scale = np.nanstd(pooled, axis=0) if st.p > 1 else np.ones(1)
    total, spread = 0.0, 0.0
    for rec, s in zip(records, starts):
        y = rec.y.reshape(N, -1)
        e = (simulate_record(st, theta, rec.u, s).reshape(N, -1) - y) / scale
        total += float(np.nansum(e ** 2))
        spread += float(np.nansum(((y - np.nanmean(y, axis=0)) / scale) ** 2))
    cost, fit = records_cost(st, records, theta, starts)
    assert cost == pytest.approx(total, rel=1e-9)
    assert fit == pytest.approx(1.0 - np.sqrt(total / spread), rel=1e-9)
    res, fitted = fit_records(st, records, theta, starts, max_evaluations=5)
    assert records_cost(st, records, res.theta, fitted)[0] == pytest.approx(res.cost, rel=1e-9)
