"""The backlash operator on hand-made sequences (values worked out by hand from
paper-notes §2) and against the reference on random ones."""

import numpy as np
import pytest

import control  # python-control, a test dependency: an independent backlash
import reference
import sandlash


def run(o, **kw):
    b = sandlash.Backlash(**{"m1": 1.0, "m2": 1.0, "d1": 0.5, "d2": 0.5, **kw})
    v, zone = b.apply(o)
    return v, zone.tolist()


def test_each_zone_and_the_memory():
    # up onto the rising line, back inside the band (memory), down onto the falling line
    v, zone = run([0.0, 1.0, 2.0, 1.5, 1.2, -1.0])
    assert zone == [2, 1, 1, 2, 2, 3]
    np.testing.assert_array_equal(v, [0.0, 0.5, 1.5, 1.5, 1.5, -0.5])


def test_memory_holds_until_the_other_side_is_reached():
    # after v = 1.5 the band is (1.0, 2.0): anything inside keeps v, whichever way o moves
    v, zone = run([2.0, 1.9, 1.1, 1.95, 1.05, 0.9])
    assert zone == [1, 2, 2, 2, 2, 3]
    np.testing.assert_array_equal(v[:5], [1.5] * 5)
    assert v[5] == pytest.approx(0.9 + 0.5)


def test_ties_follow_the_table_literally():
    # o exactly on the threshold v/m1 + d1 = 0.5 is not rising (strict >)
    v, zone = run([0.5])
    assert zone == [2] and v[0] == 0.0
    # delta = 0 above the threshold counts as rising
    v, zone = run([0.0, 0.8, 0.8])
    assert zone[1] == 1
    # ... but the second 0.8 sits exactly on the new threshold 0.3 + 0.5: memory
    assert zone[2] == 2 and v[2] == v[1]
    # delta = 0 below the falling threshold engages the falling side (paper-notes §2,
    # changed 2026-12-16): o(0) = -3 falls at once, v = m2 (o + d2) = -2.5, then holds
    v, zone = run([-3.0, -3.0])
    assert zone == [3, 2]
    np.testing.assert_array_equal(v, [-2.5, -2.5])


def test_first_sample_has_delta_zero():
    # o(-1) = o(0): a first sample far above the band is rising, far below it falling
    v, zone = run([3.0])
    assert zone == [1] and v[0] == 2.5
    v, zone = run([-3.0, -3.5])
    assert zone == [3, 3] and v[0] == -2.5 and v[1] == pytest.approx(-3.0)


def _python_control(o, b):
    # python-control's play operator (slope 1, total play b), an implementation
    # independent of ours; it starts with its centre at 0, our v0 = 0
    nl = control.friction_backlash_nonlinearity(b)
    return np.array([float(nl(x)) for x in o])


def test_constant_input_below_the_band_matches_python_control():
    # the case of issue 10 item 12: a constant -0.5 with a play of 0.4 (d1 = d2 = 0.2)
    # engages at once, v = -0.3, as python-control's backlash does; before the tie rule
    # changed it held v0 = 0 for all 600 samples
    o = np.full(600, -0.5)
    v, zone = run(o, d1=0.2, d2=0.2)
    np.testing.assert_allclose(v, _python_control(o, 0.4), rtol=0, atol=1e-15)
    assert zone[0] == 3 and set(zone[1:]) == {2}


@pytest.mark.parametrize("seed", range(5))
def test_random_walks_match_python_control(seed):
    # unit slopes and equal half-widths make ours the play operator: same output at
    # every step, from any start (inside, above or below the band), with repeated
    # samples (delta = 0) included
    rng = np.random.default_rng(seed)
    d = float(rng.uniform(0.05, 0.6))
    o = np.cumsum(rng.normal(0.0, 0.3, 400)) + rng.uniform(-2, 2)
    o = np.round(o, 1)  # rounding to 0.1 makes many exact repeats
    v, _ = run(o, d1=d, d2=d)
    np.testing.assert_allclose(v, _python_control(o, 2 * d), rtol=0, atol=1e-12)


def test_initial_memory_v0():
    # v0 = 1: the band is (0.5, 1.5) from the start
    v, zone = run([1.4, 0.6, 1.6], v0=1.0)
    assert zone == [2, 2, 1]
    assert v[0] == 1.0 and v[2] == pytest.approx(1.1)


def test_unequal_slopes_and_widths():
    b = sandlash.Backlash(m1=0.8, m2=1.25, d1=0.01, d2=0.03, v0=1.0)
    # rising above 1/0.8 + 0.01 = 1.26; after v = 0.8 (1.3 - 0.01) = 1.032 falling below
    # 1.032/1.25 - 0.03 = 0.7956
    v, zone = b.apply([1.0, 1.2, 1.3, 0.80, 0.7])
    assert zone.tolist() == [2, 2, 1, 2, 3]
    assert v[2] == pytest.approx(0.8 * 1.29, abs=1e-15)
    assert v[4] == pytest.approx(1.25 * 0.73, abs=1e-15)


def test_random_sequences_match_the_reference():
    rng = np.random.default_rng(7)
    for _ in range(20):
        params = dict(m1=rng.uniform(0.3, 2), m2=rng.uniform(0.3, 2), d1=rng.uniform(0, 1),
                      d2=rng.uniform(0, 1), v0=rng.uniform(-1, 1))
        o = np.cumsum(rng.normal(size=500)) * 0.3
        o[100:110] = o[99]  # a run of ties
        v, zone = sandlash.Backlash(**params).apply(o)
        rv, rz = reference.backlash(o, **params)
        np.testing.assert_array_equal(zone, rz)
        np.testing.assert_array_equal(v, rv)


@pytest.mark.parametrize("kw, msg", [
    (dict(m1=0.0), "m1 must be > 0"),
    (dict(m2=-1.0), "m2 must be > 0"),
    (dict(d1=-0.1), "d1 must be >= 0"),
    (dict(d2=-1e-9), "d2 must be >= 0"),
    (dict(v0=float("nan")), "v0 must be finite"),
    (dict(m1=float("inf")), "m1 must be finite"),
    (dict(d1="wide"), "d1 must be numeric"),
    (dict(m2=[1.0, 2.0]), "m2 must be a scalar"),
])
def test_invalid_parameters(kw, msg):
    with pytest.raises(ValueError, match=msg):
        sandlash.Backlash(**{"m1": 1.0, "m2": 1.0, "d1": 0.1, "d2": 0.1, **kw})


def test_apply_rejects_bad_input():
    b = sandlash.Backlash(1.0, 1.0, 0.1, 0.1)
    with pytest.raises(ValueError, match="o must be finite"):
        b.apply([0.0, np.nan])
    with pytest.raises(ValueError, match="one-dimensional"):
        b.apply(np.zeros((3, 2)))
