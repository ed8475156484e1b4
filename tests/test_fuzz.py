"""Property-based tests (hypothesis, issue 10 item 13): the readers on random and
near-valid files, the backlash against the play operator's invariants, the filters over
random stable systems.

Every test is derandomized (the same examples on every run) and bounded in examples, so
that the whole file takes well under 30 s.
"""

from __future__ import annotations

import csv
import io as stdio
import math
import os
import tempfile
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import sandlash
from sandlash import io
from sandlash.model import UnstableBlockWarning

FAST = settings(max_examples=400, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
FEW = settings(max_examples=120, deadline=None, derandomize=True, database=None,
               suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def _file(data: bytes, suffix: str) -> str:
    fd, path = tempfile.mkstemp(suffix=suffix)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    return path


SYSTEM = sandlash.scenarios.paper_sim().system
VALID_CSV = "k,t,u,y\n0,0.0,0.5,0.1\n1,0.1,-0.25,\n2,0.2,1e-3,NaN\n3,0.30000000000000004,2,0.4\n"
VALID_TOML = io.scenario_to_toml(sandlash.scenarios.paper_sim())

# the characters a mutation inserts: the ones every number, separator and quote is made of
ALPHABET = st.sampled_from(list(",\n\r\"'_-+.eE0123456789naifNA \t\x00\u00a0\u0663#=[]{}"))


@st.composite
def mutated(draw, text: str, max_edits: int = 3) -> bytes:
    """A valid file with up to ``max_edits`` edits: a character deleted, inserted or
    replaced, a line repeated or dropped."""
    s = text
    for _ in range(draw(st.integers(1, max_edits))):
        kind = draw(st.sampled_from(["delete", "insert", "replace", "repeat-line", "drop-line"]))
        if kind in ("delete", "insert", "replace"):
            i = draw(st.integers(0, max(len(s) - 1, 0)))
            c = draw(ALPHABET)
            s = s[:i] + ("" if kind == "delete" else c) + s[i + (0 if kind == "insert" else 1):]
        else:
            lines = s.split("\n")
            j = draw(st.integers(0, len(lines) - 1))
            lines = lines[:j + 1] + lines[j:] if kind == "repeat-line" else lines[:j] + lines[j + 1:]
            s = "\n".join(lines)
    return s.encode("utf-8")


def _independent_column(data: bytes, name: str) -> list[float]:
    """The column as Python's csv module and float() read it (the reader must agree
    wherever it accepts a file)."""
    text = data.decode("utf-8-sig")
    rows = [r for r in csv.reader(stdio.StringIO(text, newline=""))]
    while rows and not rows[-1]:
        rows.pop()
    header = [h.strip() for h in rows[0]]
    j = header.index(name)
    return [float(r[j].strip()) if r[j].strip() else math.nan for r in rows[1:]]


def _check_reader(data: bytes) -> None:
    path = _file(data, ".csv")
    try:
        for read in (lambda p: io.read_data(p, SYSTEM), io.read_u, io.read_record):
            try:
                got = read(path)
            except io.InputError as exc:
                assert str(exc).startswith(path) and "\n" not in str(exc), str(exc)
                continue
            u = got if isinstance(got, np.ndarray) else got.u
            assert u.ndim == 1 and u.size >= 1 and np.all(np.isfinite(u))
            np.testing.assert_array_equal(u, _independent_column(data, "u"))
            if not isinstance(got, np.ndarray):
                assert got.y.shape == (u.size, 1) and not np.isinf(got.y).any()
                np.testing.assert_array_equal(got.y[:, 0], _independent_column(data, "y"))
                if got.t is not None:
                    assert np.all(got.t >= 0) and np.all(np.diff(got.t) > 0)
    finally:
        os.unlink(path)


@FAST
@given(st.binary(max_size=300))
def test_csv_readers_on_random_bytes(data):
    """Random bytes: an InputError naming the file, or a record that Python's csv module
    reads the same."""
    _check_reader(data)


@FAST
@given(mutated(VALID_CSV))
def test_csv_readers_on_near_valid_files(data):
    """A valid record with a few edits: an InputError naming the file, or a record equal
    to what Python's csv module and float() read (so no edit is silently misread)."""
    _check_reader(data)


def test_the_valid_csv_itself_reads():
    path = _file(VALID_CSV.encode(), ".csv")
    try:
        d = io.read_data(path, SYSTEM)
        np.testing.assert_array_equal(d.u, [0.5, -0.25, 1e-3, 2.0])
        assert np.isnan(d.y[1, 0]) and np.isnan(d.y[2, 0])
    finally:
        os.unlink(path)


def _check_toml(data: bytes) -> None:
    path = _file(data, ".toml")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UnstableBlockWarning)
            try:
                sc = io.load_scenario(path)
            except io.InputError as exc:
                assert str(exc).startswith(path) and "\n" not in str(exc), str(exc)
                return
        s = sc.system
        assert np.all(np.isfinite(sc.u)) and sc.u.shape == (sc.steps if sc.input is not None else 0,)
        for a in (s.l1.A, s.l2.A, s.Q, s.R, sc.prior_P0, sc.x0, sc.prior_x0):
            assert np.all(np.isfinite(a))
        assert np.min(np.linalg.eigvalsh(s.R)) > 0 and s.dt > 0
        # what loads, writes back and loads again to the same system
        again = _file(io.scenario_to_toml(sc).encode(), ".toml")
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UnstableBlockWarning)
                assert io.load_scenario(again).system == s
        finally:
            os.unlink(again)
    finally:
        os.unlink(path)


@FEW
@given(st.binary(max_size=300))
def test_toml_loader_on_random_bytes(data):
    """Random bytes: an InputError naming the file (never another exception)."""
    _check_toml(data)


@FAST
@given(mutated(VALID_TOML))
def test_toml_loader_on_near_valid_files(data):
    """The paper-sim system file with a few edits: an InputError naming the file, or a
    scenario with finite values that writes back and loads to the same system."""
    _check_toml(data)


# ---------------------------------------------------------------------------------------
# The backlash

finite = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)
slope = st.floats(0.1, 5.0)
width = st.floats(0.0, 2.0)


@st.composite
def inputs(draw):
    """o: random values with stretches held constant (delta = 0) and exact repeats."""
    values = draw(st.lists(finite, min_size=1, max_size=40))
    holds = draw(st.lists(st.integers(1, 3), min_size=len(values), max_size=len(values)))
    return np.repeat(np.array(values), holds)


@FAST
@given(inputs(), slope, slope, width, width, finite)
def test_backlash_step_invariants(o, m1, m2, d1, d2, v0):
    """Invariants of every step, for any slopes and widths (and for either tie rule at
    delta = 0: the table's, where only the rising side engages at delta = 0, and the
    play operator's, where either side may):

    * the output is one of three: zone 1 gives the rising line m1 (o - d1), zone 3 the
      falling line m2 (o + d2), zone 2 holds v(k-1);
    * a line engages only when o lies beyond it: zone 1 needs o > v(k-1)/m1 + d1 (so v
      rises), zone 3 needs o < v(k-1)/m2 - d2 (so v falls);
    * v moves only with o: zone 1 needs delta = o(k) - o(k-1) >= 0, zone 3 delta <= 0
      (o(-1) = o(0));
    * o moving strictly beyond a line engages it: delta > 0 with o > v(k-1)/m1 + d1 is
      zone 1, delta < 0 with o < v(k-1)/m2 - d2 is zone 3.
    """
    v, zone = sandlash.Backlash(m1=m1, m2=m2, d1=d1, d2=d2, v0=v0).apply(o)
    assert v.shape == o.shape and set(np.unique(zone)) <= {1, 2, 3} and np.all(np.isfinite(v))
    v_prev = np.concatenate([[v0], v[:-1]])
    delta = np.diff(o, prepend=o[0])
    rising, memory, falling = zone == 1, zone == 2, zone == 3
    np.testing.assert_array_equal(v[rising], m1 * (o[rising] - d1))
    np.testing.assert_array_equal(v[falling], m2 * (o[falling] + d2))
    np.testing.assert_array_equal(v[memory], v_prev[memory])
    upper = v_prev / m1 + d1
    lower = v_prev / m2 - d2
    assert np.all(o[rising] > upper[rising]) and np.all(delta[rising] >= 0)
    assert np.all(o[falling] < lower[falling]) and np.all(delta[falling] <= 0)
    tol = 1e-12 * (1.0 + np.abs(v_prev))
    assert np.all(v[rising] >= v_prev[rising] - tol[rising])
    assert np.all(v[falling] <= v_prev[falling] + tol[falling])
    assert np.all(rising[(delta > 0) & (o > upper)])
    assert np.all(falling[(delta < 0) & (o < lower)])


@FAST
@given(inputs(), slope, width, width, finite)
def test_backlash_is_the_play_operator_once_engaged(o, m, d1, d2, v0):
    """With parallel lines (m1 = m2 = m) the backlash is the play operator: from the
    first step at which a line engages on, o stays in the band and

        v(k) = min(max(v(k-1), m (o(k) - d1)), m (o(k) + d2)),

    so v lies in the envelope [m (o - d1), m (o + d2)], a constant o holds v, and v is
    monotone in o (non-decreasing while o rises, non-increasing while it falls). Before
    that first engagement v holds v0. (The tie rule at delta = 0 only decides whether
    an o(0) outside the band engages at k = 0 or at the first move; both satisfy this.)
    """
    v, zone = sandlash.Backlash(m1=m, m2=m, d1=d1, d2=d2, v0=v0).apply(o)
    engaged = np.flatnonzero(zone != 2)
    first = int(engaged[0]) if engaged.size else o.size
    np.testing.assert_array_equal(v[:first], v0)
    scale = 1e-12 * (1.0 + np.abs(v) + m * np.abs(o))
    for k in range(first, o.size):
        v_prev = v0 if k == 0 else v[k - 1]
        expect = min(max(v_prev, m * (o[k] - d1)), m * (o[k] + d2))
        assert abs(v[k] - expect) <= scale[k], (k, v[k], expect)
        assert m * (o[k] - d1) - scale[k] <= v[k] <= m * (o[k] + d2) + scale[k]
        if k >= 1:
            step = o[k] - o[k - 1]
            if step == 0:
                assert v[k] == v[k - 1]
            assert (v[k] - v[k - 1]) * step >= 0


@FAST
@given(inputs(), slope, width, width, finite, finite)
def test_the_backlash_commutes_with_a_shift(o, m, d1, d2, v0, c):
    """Shifting o by c and v0 by m c shifts v by m c (parallel lines: the play operator
    is translation-invariant); the zones are the same wherever no rounding tie decides."""
    b = sandlash.Backlash(m1=m, m2=m, d1=d1, d2=d2, v0=v0)
    v, zone = b.apply(o)
    v2, zone2 = sandlash.Backlash(m1=m, m2=m, d1=d1, d2=d2, v0=v0 + m * c).apply(o + c)
    tol = 1e-9 * (1.0 + np.abs(v) + m * abs(c))
    assume(np.all(zone == zone2))  # an exact tie may fall either way after rounding
    assert np.all(np.abs(v2 - (v + m * c)) <= tol)


# ---------------------------------------------------------------------------------------
# The filters over random stable systems

@st.composite
def stable_systems(draw):
    """A random system: A11, A22 with spectral radius < 1, random B and C, Q = L L^T
    (positive semidefinite, possibly singular), R positive definite, a random backlash,
    and a random input of a few dozen samples."""
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 32 - 1)))
    n1, n2, p = draw(st.integers(1, 3)), draw(st.integers(1, 3)), draw(st.integers(1, 2))

    def block(n):
        A = rng.normal(size=(n, n))
        radius = float(np.max(np.abs(np.linalg.eigvals(A))))
        return A * (draw(st.floats(0.0, 0.95)) / max(radius, 1e-12))

    n = n1 + n2
    L = rng.normal(size=(n, draw(st.integers(1, n)))) * draw(st.floats(1e-4, 1.0))
    ridge = draw(st.sampled_from([0.0, 1e-6, 1e-2]))  # 0: Q singular whenever L has fewer columns than n
    M = rng.normal(size=(p, p))
    R = M @ M.T + draw(st.floats(1e-3, 1.0)) * np.eye(p)
    system = sandlash.SandwichSystem(
        l1=(block(n1), rng.normal(size=n1), rng.normal(size=(1, n1))),
        backlash=sandlash.Backlash(m1=draw(slope), m2=draw(slope), d1=draw(width), d2=draw(width)),
        l2=(block(n2), rng.normal(size=n2), rng.normal(size=(p, n2))),
        Q=L @ L.T + ridge * np.eye(n), R=R)
    u = rng.normal(size=draw(st.integers(2, 40))) * draw(st.floats(0.1, 5.0))
    return system, u, int(rng.integers(0, 1000)), ridge > 0


@FEW
@given(stable_systems())
def test_filters_keep_P_symmetric_positive_definite_and_finite(case):
    """mkf, skf, kf and ukf on a random stable system: every estimate and covariance is
    finite and every P symmetric. With Q positive definite every P is positive definite
    (its Cholesky factor exists): P0 = I and R > 0 keep it so. With a singular Q, P may
    be singular in exact arithmetic (the memory zone's A = diag(A11, A22) can be
    singular too: P(k+1|k) = A P A^T + Q loses rank), so there it is positive
    semidefinite to rounding: its smallest eigenvalue is >= -1e-10 of its largest."""
    system, u, seed, q_definite = case
    traj = sandlash.simulate(system, u, seed=seed)
    for method in ("mkf", "skf", "kf", "ukf"):
        est = sandlash.estimate(system, traj.u, traj.y, method, P0=1.0)
        assert np.all(np.isfinite(est.x)) and np.all(np.isfinite(est.P)), method
        for k, P in enumerate(est.P):
            scale = max(1.0, float(np.max(np.abs(P))))
            assert np.max(np.abs(P - P.T)) <= 1e-12 * scale, (method, k)
            if q_definite:
                np.linalg.cholesky(P)  # raises unless positive definite
            else:
                lam = np.linalg.eigvalsh(0.5 * (P + P.T))
                assert lam[0] >= -1e-10 * max(lam[-1], 1e-300), (method, k, lam)
