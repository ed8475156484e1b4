"""Divergence is an error that names the step (issue 10, item 4): a system whose L1 is
unstable, simulated until its state overflows, and every estimator and the tracker run
on data that drive them past the range of a float, stop with one line naming the run,
the quantity, the step and the spectral radii, as a DivergenceError (a NumericalError,
so an ArithmeticError)."""

import re

import numpy as np
import pytest

import sandlash
from sandlash import _core, scenarios

# L1's spectral radius is 2.75 (a lower-triangular A11: its eigenvalues are 0.25, 2.75)
UNSTABLE_A11 = [[0.25, 0.0], [0.1, 2.75]]


def _unstable():
    s = scenarios.paper_sim().system
    return sandlash.SandwichSystem(l1=sandlash.LinearSubsystem(UNSTABLE_A11, s.l1.B, s.l1.C), backlash=s.backlash,
                                   l2=s.l2, Q=s.Q, R=s.R, dt=s.dt)


def _first_overflow(system, u):
    """The first k at which the noise-free state x(k) is not finite: the plain float64
    recursion x1(k+1) = A11 x1(k) + B11 u(k) from x(0) = 0 (x1 alone decides: L1 feeds
    L2 through a backlash whose output grows no faster than its input)."""
    A, B = np.asarray(system.l1.A), np.asarray(system.l1.B).ravel()
    x = np.zeros(2)
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(len(u)):
            if not np.all(np.isfinite(x)):
                return k
            x = A @ x + B * u[k]
    return None


def _message(err):
    text = str(err)
    assert "\n" not in text
    return text


def test_simulate_of_an_unstable_system_names_the_step_and_the_spectral_radius():
    s = _unstable()
    N = 1000
    u = np.ones(N)
    k_expected = _first_overflow(s, u)
    assert k_expected is not None and 600 < k_expected < N
    zeros_w, zeros_r = np.zeros((N, s.n)), np.zeros((N, s.p))
    with pytest.raises(sandlash.DivergenceError) as info:
        sandlash.simulate(s, u, w=zeros_w, r=zeros_r)
    text = _message(info.value)
    m = re.fullmatch(r"simulate: the state became non-finite at step (\d+) \(an entry overflowed to infinity\); "
                     r"the system is unstable \(L1's spectral radius 2\.75\)", text)
    assert m, text
    assert int(m.group(1)) == k_expected
    assert isinstance(info.value, sandlash.NumericalError) and isinstance(info.value, ArithmeticError)
    # with noise (seeded) it still stops, within a few steps of the noise-free one
    with pytest.raises(sandlash.DivergenceError, match=r"^simulate: the state became non-finite at step \d+"):
        sandlash.simulate(s, u, seed=1)
    # the clean output alone (what identification evaluates) stops the same way
    with pytest.raises(_core.DivergenceError, match=rf"^simulate: the state became non-finite at step {k_expected} "):
        _core.clean_output(s.core_model, u, np.zeros(s.n))


def test_a_stable_system_far_out_names_the_data():
    # L1 and L2 stable, a start at 1.7e308 and an input of 1e308: x1_2(1) = 0.1 x1_1(0)
    # + 0.75 x1_2(0) = 1.445e308 is finite, x1_1(1) = 0.25 x1_1(0) + 0.05 u(0) too, but
    # x2_1(1) = 0.5 x2_1(0) + 0.9 v(0) with v(0) = 0.8 (o(0) - d1), o(0) = 0.9 * 1.7e308
    # = 1.53e308: 0.85e308 + 1.1e308 > 1.8e308 overflows at step 1; the system is not
    # unstable -- the message says so
    s = scenarios.paper_sim().system
    u = np.full(50, 1e308)
    with pytest.raises(sandlash.DivergenceError) as info:
        sandlash.simulate(s, u, w=np.zeros((50, s.n)), r=np.zeros((50, s.p)), x0=np.full(4, 1.7e308))
    text = _message(info.value)
    assert re.fullmatch(r"simulate: the state became non-finite at step 1 \(an entry overflowed to "
                        r"infinity\); L1 and L2 are not unstable \(spectral radii 0\.75 and 0\.5\): the input, the "
                        r"data or the prior drove it there", text), text


class _Data:
    def __init__(self, u, y):
        self.u, self.y = u, y


def _diverging_data(s, N=1000, measured=600):
    """u and y of the unstable system: y finite for 600 steps (the state reaches about
    1e260), then missing (NaN), as the cells of a record after its overflow are. With
    measurements the filters follow the data; without them they predict with the
    unstable model, which overflows within some 80 steps."""
    u = np.ones(N)
    tr = sandlash.simulate(s, u[:measured], seed=2)
    assert np.all(np.isfinite(tr.y))
    y = np.full((N, s.p), np.nan)
    y[:measured] = tr.y
    return _Data(u, y)


@pytest.mark.parametrize("method", ["mkf", "skf", "kf", "ukf", "pf", "rbpf"])
def test_every_estimator_on_diverging_data_names_the_step(method):
    s = _unstable()
    tr = _diverging_data(s)
    kw = {"particles": 50, "seed": 0} if method in ("pf", "rbpf") else {}
    with pytest.raises(sandlash.DivergenceError) as info:
        sandlash.estimate(s, tr.u, tr.y, method, **kw)
    text = _message(info.value)
    m = re.fullmatch(rf"{method}: the (estimate|covariance|particle states|particle weights) became non-finite at "
                     rf"step (\d+) \(an entry (overflowed to infinity|became NaN)\); the model is unstable "
                     rf"\(L1's spectral radius 2\.75\)", text)
    assert m, text
    assert 0 < int(m.group(2)) < len(tr.u)


@pytest.mark.parametrize("method", ["mkf", "kf", "ukf"])
def test_a_streaming_filter_that_diverges_is_left_as_it_was(method):
    s = _unstable()
    tr = _diverging_data(s)
    f = sandlash.StreamingFilter(s, method)
    before = None
    with pytest.raises(sandlash.DivergenceError, match=rf"^{method}: "):
        for k in range(1, len(tr.u)):
            before = f.state()
            f.step(tr.u[k - 1], tr.y[k])
    after = f.state()
    assert after.k == before.k
    np.testing.assert_array_equal(after.x, before.x)
    np.testing.assert_array_equal(after.P, before.P)
    assert np.all(np.isfinite(after.x)) and np.all(np.isfinite(after.P))


def test_track_on_diverging_data_names_the_step():
    s = _unstable()
    tr = _diverging_data(s)
    with pytest.raises(sandlash.DivergenceError) as info:
        sandlash.track(s, tr.u, tr.y)
    text = _message(info.value)
    assert re.fullmatch(r"track: the (estimate|covariance) became non-finite at step \d+ \(an entry (overflowed to "
                        r"infinity|became NaN)\); the model is unstable \(L1's spectral radius 2\.75\)", text), text


def test_the_kf_on_huge_data_from_a_stable_model_names_the_data():
    # a stable model and measurements of 1e300 and beyond: the estimate overflows
    s = scenarios.paper_sim().system
    y = np.full((40, 1), 1e300)
    y[20:] = 1.7e308
    with pytest.raises(sandlash.DivergenceError, match=r"^kf: the (estimate|covariance) became non-finite at step "
                       r"\d+ .*L1 and L2 are not unstable"):
        sandlash.estimate(s, np.zeros(40), y, "kf")
