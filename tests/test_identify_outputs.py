"""Identification from the load encoder alone or from the motor and the load encoder
(issue 11, item 2): the structure with o measured, its normalisation, the two-output
likelihood, the fit, and the command line's --outputs."""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np
import pytest

import sandlash
from sandlash import io
from sandlash.cli import main
from sandlash.identify import Structure, check_record, identify, normalise
from sandlash.identify.batch import _nll, fisher_scoring
from sandlash.identify.records import play
from sandlash.inputs import random_binary

ROOT = pathlib.Path(__file__).resolve().parents[1]
MOTOR_LOAD = io.load_scenario(ROOT / "examples" / "systems" / "xaxis-motor-load.toml").system


def _clean(system: sandlash.SandwichSystem, u: np.ndarray) -> np.ndarray:
    """The noise-free output of ``system`` from rest (offsets included)."""
    N = u.shape[0]
    return sandlash.simulate(system, u, w=np.zeros((N, system.n)), r=np.zeros((N, system.p))).y


# --- the structure ---------------------------------------------------------------------


def test_structure_with_the_motor_encoder_round_trips():
    st = Structure(2, 2, p1=1)
    assert st.p == 2 and st.size == 11 and st.noise_size == 4
    assert st.names[-3:] == ("l2.A[1,1]", "l2.B[0]", "l2.B[1]")
    assert st.noise_names == ("noise.q1", "noise.q2", "noise.R[0,0]", "noise.R[1,1]")
    theta = np.array([0.4, 0.1, 0.16, 0.26, 0.11, 0.99, 0.15, 0.5, 0.48, 2.5, 0.63])
    system = st.system(theta, 1e-4, np.diag([1e-4, 1e-3]), dt=0.02, offset=[1.7, -0.5])
    assert system.p1 == 1 and system.p2 == 1
    np.testing.assert_array_equal(system.l1.Cy, system.l1.C)  # the motor row measures o
    assert system.l2.B[0] == 2.5  # B22[0] is a parameter
    np.testing.assert_array_equal(st.theta(system), theta)
    # the core model measures o first and L2's output second, without offset
    u = random_binary(300, seed=1)
    N = u.shape[0]
    traj = sandlash.simulate(system, u, w=np.zeros((N, 4)), r=np.zeros((N, 2)))
    from sandlash import _core
    y = _core.clean_output(st.core_model(theta, np.zeros((4, 4)), np.eye(2)), u, np.zeros(4))
    np.testing.assert_allclose(y[:, 0], traj.o, rtol=0, atol=1e-12)
    np.testing.assert_allclose(y + [1.7, -0.5], traj.y, rtol=0, atol=1e-12)
    # the load-side structure refuses the motor system, and the other way round
    with pytest.raises(ValueError, match=r"outputs \(0, 1\).*system \(1, 1\)"):
        Structure(2, 2).theta(system)
    with pytest.raises(ValueError, match="p1 .* must be 0 or 1"):
        Structure(2, 2, p1=2)
    with pytest.raises(ValueError, match="p1 .* must be 0 or 1"):
        Structure(2, 2, p1=True)
    off = dataclasses.replace(system, l1=sandlash.LinearSubsystem(system.l1.A, system.l1.B, system.l1.C,
                                                                   Cy=[[2.0, 0.0]]))
    with pytest.raises(ValueError, match="motor row is C1"):
        st.theta(off)


def _first_order(cy: float) -> sandlash.SandwichSystem:
    return sandlash.SandwichSystem(
        l1=sandlash.LinearSubsystem([[0.5]], [2.0], [[3.0]], Cy=[[cy]]),
        backlash=sandlash.Backlash(m1=2.0, m2=4.0, d1=0.1, d2=0.2),
        l2=sandlash.LinearSubsystem([[0.8]], [5.0], [[1.5]]),
        Q=0.0, R=np.diag([1e-4, 1e-3]), offset=[0.3, -0.2])


def test_normalise_with_the_motor_encoder_by_hand():
    """A first-order case worked by hand: y_1 = 6 x1 = 2 o, so o' = 2 o (c1 = 2) makes
    y_1 = o'; m1' = 1 needs v' = c2 v with c2 = c1 / m1 = 1; then m2' = m2 / m1 = 2,
    d' = c1 d = (0.2, 0.4), x1' = 6 x1 (A11' = 0.5, B11' = 12), x2' = 1.5 x2 (A22' =
    0.8, B22' = 1.5 * 5 / c2 = 7.5)."""
    n = normalise(_first_order(6.0))
    s = n.system
    assert not n.mirrored
    assert s.l1.A[0, 0] == pytest.approx(0.5) and s.l1.B[0] == pytest.approx(12.0)
    np.testing.assert_array_equal(s.l1.C, [[1.0]])
    np.testing.assert_array_equal(s.l1.Cy, [[1.0]])
    assert s.backlash.params == pytest.approx((1.0, 2.0, 0.2, 0.4, 0.0))
    assert s.l2.A[0, 0] == pytest.approx(0.8) and s.l2.B[0] == pytest.approx(7.5)
    np.testing.assert_array_equal(s.offset, [0.3, -0.2])
    np.testing.assert_allclose(n.T, np.diag([6.0, 1.5]))
    np.testing.assert_array_equal(Structure(1, 1, p1=1).theta(s), [0.5, 12.0, 0.2, 2.0, 0.4, 0.8, 7.5])
    # a motor encoder counting the other way (y_1 = -6 x1): o and v reversed, the sides
    # swapped (m1, m2 = 4, 2; d1, d2 = 0.2, 0.1), c1 = 2, c2 = c1 / 4 = 0.5: m2' = 0.5,
    # d' = (0.4, 0.2), x1' = -6 x1 (B11' = -12), B22' = -1.5 * 5 / 0.5 = -15
    m = normalise(_first_order(-6.0))
    assert m.mirrored
    assert m.system.backlash.params == pytest.approx((1.0, 0.5, 0.4, 0.2, 0.0))
    assert m.system.l1.B[0] == pytest.approx(-12.0) and m.system.l2.B[0] == pytest.approx(-15.0)
    u = random_binary(400, seed=2)
    for case in (n, m):
        np.testing.assert_allclose(_clean(case.system, u), _clean(_first_order(6.0 if case is n else -6.0), u),
                                   rtol=0, atol=1e-10)
    with pytest.raises(ValueError, match="not a multiple of C1"):
        normalise(sandlash.SandwichSystem(
            l1=sandlash.LinearSubsystem([[0.0, 1.0], [0.4, 0.1]], [0.16, 0.26], [[1.0, 0.0]], Cy=[[0.0, 1.0]]),
            backlash=MOTOR_LOAD.backlash, l2=MOTOR_LOAD.l2, Q=0.0, R=np.diag([1e-4, 1e-3])))


# --- the two-output likelihood ---------------------------------------------------------


def test_two_output_likelihood_and_scoring_against_plain_loops():
    rng = np.random.default_rng(0)
    M, p, m = 50, 2, 3
    e = rng.normal(size=(M, p))
    L = rng.normal(size=(M, p, p))
    S = L @ L.transpose(0, 2, 1) + 0.5 * np.eye(p)
    Je = rng.normal(size=(M, p, m))
    JS = rng.normal(size=(M, p, p, m))
    JS = JS + JS.transpose(0, 2, 1, 3)
    nll = 0.0
    info = np.zeros((m, m))
    grad = np.zeros(m)
    for k in range(M):
        W = np.linalg.inv(S[k])
        nll += 0.5 * (np.log(np.linalg.det(S[k])) + e[k] @ W @ e[k])
        for i in range(m):
            grad[i] += (e[k] @ W @ Je[k, :, i] + 0.5 * np.trace(W @ JS[k, :, :, i])
                        - 0.5 * e[k] @ W @ JS[k, :, :, i] @ W @ e[k])
            for j in range(m):
                info[i, j] += Je[k, :, i] @ W @ Je[k, :, j] + 0.5 * np.trace(W @ JS[k, :, :, i] @ W @ JS[k, :, :, j])
    assert _nll(e, S) == pytest.approx(nll, rel=1e-12)
    got_info, got_grad = fisher_scoring(e, S, Je, JS)
    np.testing.assert_allclose(got_info, info, rtol=1e-10)
    np.testing.assert_allclose(got_grad, grad, rtol=1e-10)
    # one output: the same formulas (the scalar path)
    i1, g1 = fisher_scoring(e[:, :1], S[:, :1, :1], Je[:, :1], JS[:, :1, :1])
    w = 1.0 / S[:, 0, 0]
    np.testing.assert_allclose(i1, np.einsum("k,ki,kj->ij", w, Je[:, 0], Je[:, 0])
                               + 0.5 * np.einsum("k,ki,kj->ij", w * w, JS[:, 0, 0], JS[:, 0, 0]), rtol=1e-12)
    np.testing.assert_allclose(g1, np.einsum("k,ki->i", e[:, 0] * w, Je[:, 0])
                               + 0.5 * np.einsum("k,ki->i", w - e[:, 0] ** 2 * w * w, JS[:, 0, 0]), rtol=1e-12)


# --- identification ----------------------------------------------------------------------

ST_M = Structure(2, 2, p1=1)
ST_L = Structure(2, 2)


@pytest.fixture(scope="module")
def both_encoders():
    """One noisy 1500-sample record of the X axis with a motor encoder (encoder zeros
    1.7 and -0.5), identified from both encoders and from the load encoder alone, each
    from a start 2 % off the truth (one round: the test is of the structure, not of the
    search)."""
    u = random_binary(1500, seed=5)
    y = sandlash.simulate(MOTOR_LOAD, u, seed=1).y
    truth_m = ST_M.theta(normalise(MOTOR_LOAD).system)
    load_only = dataclasses.replace(MOTOR_LOAD, l1=sandlash.LinearSubsystem(MOTOR_LOAD.l1.A, MOTOR_LOAD.l1.B,
                                                                            MOTOR_LOAD.l1.C),
                                    R=MOTOR_LOAD.R[1:, 1:], offset=MOTOR_LOAD.offset[1:])
    truth_l = ST_L.theta(normalise(load_only).system)
    motor = identify(u, y, (2, 2), outputs=(1, 1), dt=0.02, theta0=truth_m * 1.02, rounds=1, keep=1)
    load = identify(u, y[:, 1], (2, 2), dt=0.02, theta0=truth_l * 1.02, rounds=1, keep=1)
    return u, y, truth_m, truth_l, motor, load


def test_two_output_identification_recovers_the_truth(both_encoders):
    u, y, truth, _, res, _ = both_encoders
    # the example system is normalised as the structure says: m1 = 1, Cy1 = C1, and its
    # B22[0] = 1 is now a parameter
    assert truth[ST_M.names.index("l2.B[0]")] == 1.0 and res.outputs == (1, 1)
    assert res.system.p1 == 1 and res.reliable
    b = ST_M.backlash_slice.start
    keep = [i for i in range(ST_M.size) if i not in (b, b + 2)]  # d1, d2: centred (the load's offset)
    z = (res.theta[keep] - truth[keep]) / res.se[keep]
    assert np.all(np.abs(z) < 3.5), dict(zip(np.array(ST_M.names)[keep], z))
    width, true_width = res.theta[b] + res.theta[b + 1] * res.theta[b + 2], truth[b] + truth[b + 1] * truth[b + 2]
    assert abs(res.play_u - play(ST_M, truth)[0]) < 3 * res.play_u_std
    assert abs(width - true_width) < 0.05 * true_width
    # the motor encoder's zero is determined (1.7); the load's moved by the centring
    assert res.offsets[0][0] == pytest.approx(1.7, abs=0.01)
    assert res.play_y[0] == 0.0 and res.play_y[1] == pytest.approx(play(ST_M, truth)[1], rel=0.05)
    # R = diag(1e-4, 1e-3) per output
    assert 0.5e-4 < res.rs[0] < 2e-4 and 0.5e-3 < res.rs[1] < 2e-3
    np.testing.assert_allclose(res.system.R, np.diag(res.rs))
    assert len(res.whiteness_outputs) == 2 and res.whiteness == max(res.whiteness_outputs)


def test_the_motor_encoder_narrows_the_play(both_encoders):
    """The same record: with o measured play_u's interval is narrower than from the
    load encoder alone (the load alone sees L1 and the play only through L2)."""
    *_, truth_m, truth_l, motor, load = both_encoders
    assert play(ST_M, truth_m)[0] == pytest.approx(play(ST_L, truth_l)[0], rel=1e-9)  # one play, two structures
    assert motor.play_u_std < load.play_u_std
    assert abs(load.play_u - play(ST_L, truth_l)[0]) < 3 * load.play_u_std


def test_the_identified_table_with_two_outputs_reads_back(both_encoders, tmp_path):
    res = both_encoders[4]
    path = io.write_identified(tmp_path / "m.toml", res, dt_source="--dt")
    text = path.read_text()
    assert "offsets_y_1 = [" in text and "offsets_y_2 = [" in text and "play_y_2 = " in text
    assert "B22[0] free" in text
    back = io.load_scenario(path)
    assert back.system.p1 == 1
    np.testing.assert_allclose(back.system.l2.B, res.system.l2.B)


def test_outputs_that_are_refused():
    u = random_binary(400, seed=4)
    y = _clean(MOTOR_LOAD, u)
    with pytest.raises(ValueError, match=r"motor encoder alone .* never sees the backlash"):
        identify(u, y[:, 0], (2, 2), outputs=(1, 0))
    with pytest.raises(ValueError, match=r"outputs must be \(0, 1\) .* or \(1, 1\)"):
        identify(u, y, (2, 2), outputs=(2, 1))
    with pytest.raises(ValueError, match=r"y has 1 column; outputs \(1, 1\) read 2 columns"):
        identify(u, y[:, 1], (2, 2), outputs=(1, 1))
    with pytest.raises(ValueError, match=r"y has 2 columns; outputs \(0, 1\) read one output column"):
        identify(u, y, (2, 2))
    part = y.copy()
    part[7, 0] = np.nan
    with pytest.raises(ValueError, match="rig.csv: row 7 has one output missing"):
        check_record(u, part, ST_M, source="rig.csv")
    from sandlash.identify import recursive_pls
    with pytest.raises(ValueError, match="recursive estimator handles the load encoder alone"):
        recursive_pls(ST_M, u, y, np.zeros(ST_M.size))


def test_identify_command_outputs_errors(tmp_path, capsys):
    u = random_binary(400, seed=5)
    y = _clean(MOTOR_LOAD, u)
    t = 0.02 * np.arange(u.shape[0])
    two = tmp_path / "two.csv"
    io.write_csv(two, ["t", "u", "y_1", "y_2"], [t, u, y[:, 0], y[:, 1]])
    one = tmp_path / "one.csv"
    io.write_csv(one, ["t", "u", "y"], [t, u, y[:, 1]])
    out = tmp_path / "m.toml"

    def run(*args: str) -> str:
        try:
            code = main(["identify", "--orders", "2,2", "--out", str(out), *args])
        except SystemExit as exc:  # a bad option value: argparse's usage error
            code = exc.code
        assert code == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1, err
        return err

    assert ("one.csv has the output column y; --outputs 1,1 reads two output columns, y_1 (the motor encoder) and "
            "y_2 (the load encoder)") in run("--data", str(one), "--outputs", "1,1")
    assert ("two.csv has the output columns y_1, y_2; --outputs 0,1 reads one output column, y (the load encoder)"
            in run("--data", str(two)))
    assert "the motor encoder alone" in run("--data", str(two), "--outputs", "1,0")
    assert "expected 0,1 (the load encoder) or 1,1" in run("--data", str(two), "--outputs", "2,1")
    assert "expected two counts P1,P2" in run("--data", str(two), "--outputs", "1")
    assert "--validate" not in run("--data", str(two), "--outputs", "1,1", "--validate", str(one))
    assert not out.exists()
    gap = tmp_path / "gap.csv"
    io.write_csv(gap, ["u", "y_1", "y_3"], [u, y[:, 0], y[:, 1]])
    assert "y_2 is missing" in run("--data", str(gap), "--outputs", "1,1", "--dt", "0.02")


def test_two_output_forward_mode_derivatives_match_central_differences():
    """With the motor encoder (p = 2): e (M, 2), S (M, 2, 2) of the tangent run equal the
    ukf's to rounding, their derivatives along every entry of z (the two log r_j
    included) equal central differences of the ukf's own runs, and so does the clean
    simulation's forward-mode Jacobian that simulation_fit uses (a short record, 1 %
    from the truth, Q > 0)."""
    from sandlash import _core
    from sandlash.identify.batch import Record, _Predictor, model_tangents, default_P0, simulate_output

    st = Structure(2, 2, p1=1)
    theta = np.array([0.4, 0.1, 0.16, 0.26, 0.11, 0.99, 0.15, 0.5, 0.48, 2.5, 0.63])
    system = st.system(theta, 1e-4, np.diag([1e-4, 1e-3]), dt=0.02)
    u = random_binary(300, seed=3)
    y = sandlash.simulate(system, u, seed=5).y.copy()
    y[5::41] = np.nan  # a few rows missing (identify refuses a row with one output missing)
    rec = Record(u, y)
    pred = _Predictor(st, rec, np.zeros(4), default_P0(st, rec))
    z = np.concatenate([theta, np.log([1e-4, 2e-4, 1e-4, 1e-3])])
    z = z * (1.0 + 0.01 * np.random.default_rng(7).standard_normal(z.size))
    every = np.arange(z.size)
    e0, S0 = pred(z)
    e, S, Je, JS = pred.sensitivities(z, every)
    M = 299 - 8  # the updates of k = 1 .. N-1 (at k = 0 the prior is the estimate), less the 8 missing
    assert e.shape == e0.shape == (M, 2) and S.shape == (M, 2, 2)
    assert Je.shape == (M, 2, z.size) and JS.shape == (M, 2, 2, z.size)
    np.testing.assert_allclose(e, e0, rtol=0, atol=1e-12 * np.max(np.abs(e0)))
    np.testing.assert_allclose(S, S0, rtol=1e-11, atol=1e-14 * np.max(np.abs(S0)))
    for i in every:
        h = 1e-6 * max(abs(z[i]), 1e-2)
        zp, zm = z.copy(), z.copy()
        zp[i] += h
        zm[i] -= h
        (ep, Sp), (em, Sm) = pred(zp), pred(zm)
        fe, fS = (ep - em) / (2 * h), (Sp - Sm) / (2 * h)
        np.testing.assert_allclose(Je[..., i], fe, rtol=1e-4, atol=1e-6 * np.max(np.abs(fe)) + 1e-12)
        np.testing.assert_allclose(JS[..., i], fS, rtol=1e-4, atol=1e-6 * np.max(np.abs(fS)) + 1e-15)
    # the clean simulation's Jacobian (both outputs)
    tt = z[:st.size]
    model = st.core_model(tt, np.zeros((4, 4)), np.eye(2))
    yc, dy = _core.clean_output_tangent(model, u, np.zeros(4), model_tangents(st, tt, np.arange(st.size), 4))
    np.testing.assert_allclose(yc, simulate_output(st, tt, u), rtol=1e-12, atol=1e-14)
    for i in range(st.size):
        h = 1e-7 * abs(tt[i])
        tp, tm = tt.copy(), tt.copy()
        tp[i] += h
        tm[i] -= h
        fd = (simulate_output(st, tp, u) - simulate_output(st, tm, u)) / (2 * h)
        np.testing.assert_allclose(dy[..., i], fd, rtol=1e-5, atol=1e-7 * np.max(np.abs(fd)))
