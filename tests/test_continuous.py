"""Continuous-time blocks (issue 11, item 7): LinearSubsystem.from_statespace and
to_statespace, and `continuous = true` in a system file.

Expected values come from the exact zero-order-hold discretisations of systems whose
matrix exponential is known in closed form: a first-order lag K / (tau s + 1) gives
a = exp(-dt / tau), b = K (1 - a); a double integrator gives Ad = [[1, dt], [0, 1]],
Bd = [dt^2 / 2, dt].
"""

import textwrap

import control
import numpy as np
import pytest
import scipy.signal as signal

import sandlash
from sandlash import io

TAU, K, DT = 0.5, 2.0, 0.1
A_LAG = np.exp(-DT / TAU)


def test_a_first_order_lag_from_scipy_and_python_control_is_the_exact_zoh():
    for sys in (signal.StateSpace([[-1 / TAU]], [[K / TAU]], [[1.0]], [[0.0]]),
                signal.TransferFunction([K], [TAU, 1.0]),
                control.ss([[-1 / TAU]], [[K / TAU]], [[1.0]], [[0.0]])):
        block = sandlash.LinearSubsystem.from_statespace(sys, DT)
        # the same DC gain, and the exact pole; the state's scale is the realisation's
        assert block.A[0, 0] == pytest.approx(A_LAG, rel=1e-14)
        gain = (block.C @ np.linalg.solve(np.eye(1) - block.A, block.B))[0]
        assert gain == pytest.approx(K, rel=1e-13)


def test_a_double_integrator_is_the_exact_zoh():
    block = sandlash.LinearSubsystem.from_statespace(control.ss([[0, 1], [0, 0]], [[0], [1]], [[1, 0]], [[0]]), DT)
    np.testing.assert_allclose(block.A, [[1.0, DT], [0.0, 1.0]], atol=1e-15)
    np.testing.assert_allclose(block.B, [DT ** 2 / 2, DT], rtol=1e-14)
    np.testing.assert_array_equal(block.C, [[1.0, 0.0]])


def test_a_discrete_system_is_taken_as_it_is_and_round_trips():
    block = sandlash.scenarios.paper_xaxis().system.l2
    ss = block.to_statespace(0.02)
    assert ss.dt == 0.02
    assert sandlash.LinearSubsystem.from_statespace(ss) == block
    assert sandlash.LinearSubsystem.from_statespace(ss, dt=0.02) == block
    dss = control.ss(block.A, block.B[:, None], block.C, np.zeros((1, 1)), 0.02)
    assert sandlash.LinearSubsystem.from_statespace(dss) == block


@pytest.mark.parametrize("sys, dt, match", [
    (signal.StateSpace([[-1.0]], [[1.0]], [[1.0]], [[0.5]]), DT, "direct feedthrough"),
    (signal.StateSpace([[-1.0, 0], [0, -2]], [[1.0, 0], [0, 1]], [[1.0, 1.0]], [[0.0, 0.0]]), DT, "2 inputs"),
    (signal.StateSpace([[-1.0]], [[1.0]], [[1.0]], [[0.0]]), None, "continuous: give dt"),
    (signal.StateSpace([[0.5]], [[1.0]], [[1.0]], [[0.0]], dt=0.1), 0.2, "discrete with dt = 0.1"),
    (signal.StateSpace([[-1.0]], [[1.0]], [[1.0]], [[0.0]]), -1.0, "dt must be"),
])
def test_bad_systems_are_refused_by_name(sys, dt, match):
    with pytest.raises(ValueError, match=match):
        sandlash.LinearSubsystem.from_statespace(sys, dt, name="l1")
    with pytest.raises(ValueError, match="method must be 'zoh'"):
        sandlash.LinearSubsystem.from_statespace(signal.StateSpace([[-1.0]], [[1.0]], [[1.0]], [[0.0]]), DT,
                                                 method="tustin")
    with pytest.raises(TypeError, match="scipy.signal StateSpace"):
        sandlash.LinearSubsystem.from_statespace(([[-1.0]], [[1.0]], [[1.0]]), DT)


SYSTEM = """\
    name = "lag-in-the-loop"
    dt = {dt}

    [l1]
    A = [[{a1}]]
    B = [{b1}]
    C = [1.0]
    {cont}

    [backlash]
    m1 = 1.0
    m2 = 1.0
    d1 = 0.1
    d2 = 0.1

    [l2]
    A = [[0.9]]
    B = [0.1]
    C = [1.0]

    [noise]
    Q = [1e-6, 1e-6]
    R = 1e-4
"""


def test_a_system_file_block_in_continuous_time_is_discretised_with_dt(tmp_path):
    cont = tmp_path / "cont.toml"
    cont.write_text(textwrap.dedent(SYSTEM.format(dt=DT, a1=-1 / TAU, b1=K / TAU, cont="continuous = true")))
    disc = tmp_path / "disc.toml"
    disc.write_text(textwrap.dedent(SYSTEM.format(dt=DT, a1=A_LAG, b1=K * (1 - A_LAG), cont="")))
    a, b = io.load_scenario(cont).system, io.load_scenario(disc).system
    np.testing.assert_allclose(a.l1.A, b.l1.A, rtol=1e-14)
    np.testing.assert_allclose(a.l1.B, b.l1.B, rtol=1e-13)
    assert a.l2 == b.l2
    # the file written back holds the discrete block
    again = tmp_path / "again.toml"
    io.write_text(again, io.scenario_to_toml(io.load_scenario(cont)))
    assert "continuous" not in again.read_text()
    np.testing.assert_array_equal(io.load_scenario(again).system.l1.A, a.l1.A)


def test_a_bad_continuous_flag_names_the_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(textwrap.dedent(SYSTEM.format(dt=DT, a1=-1.0, b1=1.0, cont='continuous = "yes"')))
    with pytest.raises(io.InputError, match=r"l1\.continuous must be true or false"):
        io.load_scenario(bad)
