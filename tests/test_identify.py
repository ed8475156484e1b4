"""Identification: the normalisation, the structure, the recursive and the batch
estimators, the identify command and its checks of bad data.

Expected values come from the paper's X-axis model (which the normalised structure
represents exactly), from a plain scipy.signal.lfilter simulation of the difference
equations, or from the equivalence of two models' outputs.
"""

from __future__ import annotations

import dataclasses
import re
import os

import warnings

import numpy as np
import pytest
from scipy.signal import lfilter

import reference
import sandlash
from conftest import TOL, assert_rows_close
from sandlash import io, scenarios
from sandlash.cli import main
from sandlash.identify import (IdentificationError, IdentificationWarning, Structure, check_record, difference_equation,
                               from_difference_equation, identify, normalise, prediction_fit, recursive_pls,
                               simulate_output, simulation_fit)
from sandlash.identify.batch import Record
from sandlash.inputs import InputSpec, random_binary, random_steps

XAXIS = scenarios.paper_xaxis().system
ST = Structure(2, 2)
TRUTH = np.array([0.4084, 0.0943, 0.1589, 0.2581, 0.1119, 0.9895, 0.1486, 0.4981, 0.4771, 0.63])


def clean_output(system: sandlash.SandwichSystem, u: np.ndarray, x0=None) -> np.ndarray:
    return sandlash.simulate(system, u, x0=x0, w=np.zeros((u.shape[0], system.n)),
                             r=np.zeros((u.shape[0], system.p))).y_clean[:, 0]


def noisy(Q: float, R: float) -> sandlash.SandwichSystem:
    return dataclasses.replace(XAXIS, Q=Q * np.eye(4), R=R * np.eye(1))


# --- structure and normalisation -------------------------------------------------------

def test_xaxis_model_is_exactly_the_normalised_structure():
    assert ST.names == ("l1.A[1,0]", "l1.A[1,1]", "l1.B[0]", "l1.B[1]", "backlash.d1", "backlash.m2",
                        "backlash.d2", "l2.A[1,0]", "l2.A[1,1]", "l2.B[1]")
    np.testing.assert_array_equal(ST.theta(XAXIS), TRUTH)
    back = ST.system(TRUTH, XAXIS.Q, XAXIS.R, dt=XAXIS.dt)
    assert back == XAXIS
    # normalising it changes nothing
    norm = normalise(XAXIS)
    np.testing.assert_allclose(ST.theta(norm.system), TRUTH, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(norm.T, np.eye(4), atol=1e-15)


def test_difference_equation_matches_the_state_space_block():
    rng = np.random.default_rng(0)
    for n in (1, 2, 3):
        alpha = np.poly(rng.uniform(-0.8, 0.8, n))[1:] * -1
        beta = rng.normal(size=n)
        A, B = from_difference_equation(alpha, beta)
        a2, b2 = difference_equation(A, B)
        np.testing.assert_allclose(a2, alpha, atol=1e-14)
        np.testing.assert_allclose(b2, beta, atol=1e-14)
        s = rng.normal(size=200)
        x = np.zeros(n)
        z = np.empty(200)
        for k in range(200):
            z[k] = x[0]
            x = A @ x + B * s[k]
        expected = lfilter(np.concatenate([[0.0], beta]), np.concatenate([[1.0], -alpha]), s)
        np.testing.assert_allclose(z, expected, atol=1e-12)


def _disguise(system: sandlash.SandwichSystem, c1: float, c2: float, seed: int) -> sandlash.SandwichSystem:
    """The same u -> y behaviour in another basis and with other gain splits."""
    rng = np.random.default_rng(seed)
    T1 = rng.normal(size=(system.n1, system.n1)) + 2 * np.eye(system.n1)
    T2 = rng.normal(size=(system.n2, system.n2)) + 2 * np.eye(system.n2)
    l1, l2, b = system.l1, system.l2, system.backlash
    # o' = c1 o, v' = c2 v (c1, c2 > 0)
    A11 = T1 @ l1.A @ np.linalg.inv(T1)
    B11 = T1 @ l1.B
    C1 = c1 * l1.C @ np.linalg.inv(T1)
    A22 = T2 @ l2.A @ np.linalg.inv(T2)
    B22 = T2 @ l2.B / c2
    C2 = l2.C @ np.linalg.inv(T2)
    bl = sandlash.Backlash(m1=b.m1 * c2 / c1, m2=b.m2 * c2 / c1, d1=c1 * b.d1, d2=c1 * b.d2, v0=c2 * b.v0)
    return sandlash.SandwichSystem((A11, B11, C1), bl, (A22, B22, C2), Q=0.0, R=1e-3, dt=system.dt)


@pytest.mark.parametrize("c1, c2, seed", [(2.5, 0.3, 0), (0.4, 7.0, 1)])
def test_normalise_recovers_the_xaxis_parameters_from_a_disguised_model(c1, c2, seed):
    disguised = _disguise(XAXIS, c1, c2, seed)
    u = random_binary(800, seed=seed)
    np.testing.assert_allclose(clean_output(disguised, u), clean_output(XAXIS, u), atol=1e-9)
    norm = normalise(disguised)
    np.testing.assert_allclose(ST.theta(norm.system), TRUTH, rtol=1e-9)
    np.testing.assert_allclose(clean_output(norm.system, u), clean_output(disguised, u), atol=1e-9)


def test_normalise_paper_sim_keeps_input_output_behaviour_and_maps_states():
    sc = scenarios.paper_sim()
    norm = normalise(sc.system)
    assert norm.system.backlash.m1 == 1.0 and norm.system.l2.B[0] == 1.0
    assert not norm.mirrored
    u = sc.u
    x0 = np.array([0.1, 0.2, 0.05, 0.3])  # o(0) = 0.14 starts the backlash on its rising line
    a = sandlash.simulate(sc.system, u, x0=x0, w=np.zeros((1000, 4)), r=np.zeros((1000, 1)))
    b = sandlash.simulate(norm.system, u, x0=norm.T @ x0, w=np.zeros((1000, 4)), r=np.zeros((1000, 1)))
    np.testing.assert_allclose(b.y_clean, a.y_clean, atol=1e-10)
    np.testing.assert_allclose(b.x_clean, a.x_clean @ norm.T.T, atol=1e-10)
    # Q maps with the states
    np.testing.assert_allclose(norm.system.Q, norm.T @ sc.system.Q @ norm.T.T, rtol=1e-12)


def test_normalise_mirrors_when_the_first_markov_parameter_of_l2_is_negative():
    l2 = sandlash.LinearSubsystem(XAXIS.l2.A, -XAXIS.l2.B, XAXIS.l2.C)
    bl = sandlash.Backlash(m1=0.7, m2=1.3, d1=0.05, d2=0.2)
    system = sandlash.SandwichSystem(XAXIS.l1, bl, l2, Q=0.0, R=1e-3)
    norm = normalise(system)
    assert norm.mirrored
    b = norm.system.backlash
    # sides swap: the new rising side is the old falling one (and the scale is set by m1' = 1)
    assert b.m1 == 1.0
    assert b.m2 == pytest.approx(0.7 / 1.3, rel=1e-12)
    assert b.d2 / b.d1 == pytest.approx(0.05 / 0.2, rel=1e-12)
    u = random_binary(800, seed=4)
    np.testing.assert_allclose(clean_output(norm.system, u), clean_output(system, u), atol=1e-9)


def test_normalise_refuses_what_it_cannot_normalise():
    with pytest.raises(ValueError, match="first Markov parameter"):
        normalise(sandlash.SandwichSystem(XAXIS.l1, XAXIS.backlash, (XAXIS.l2.A, [0.0, 1.0], [[1.0, 0.0]]),
                                          Q=0.0, R=1e-3))
    with pytest.raises(ValueError, match="l1 is not observable"):
        normalise(sandlash.SandwichSystem(([[0.5, 0.0], [0.0, 0.3]], [1.0, 1.0], [[1.0, 0.0]]), XAXIS.backlash,
                                          XAXIS.l2, Q=0.0, R=1e-3))
    two = scenarios.paper_xaxis().system
    two = sandlash.SandwichSystem(two.l1, two.backlash, (two.l2.A, two.l2.B, np.eye(2)), Q=0.0, R=np.eye(2))
    with pytest.raises(ValueError, match="one output"):
        normalise(two)
    with pytest.raises(ValueError, match="not in observer form"):
        ST.theta(scenarios.paper_sim().system)


# --- the estimators on noise-free data -------------------------------------------------

def test_simulate_output_is_the_clean_output_of_simulate():
    u = random_binary(3000, seed=9)
    theta = TRUTH * (1 + 0.1 * np.random.default_rng(4).uniform(-1, 1, TRUTH.shape))
    system = ST.system(theta, 1e-3, 1e-3)
    traj = sandlash.simulate(system, u, seed=1)
    np.testing.assert_array_equal(simulate_output(ST, theta, u), traj.y_clean[:, 0])


def test_recursive_pls_recovers_a_noise_free_system_from_a_nearby_start():
    u = random_binary(5000, seed=1)
    y = clean_output(XAXIS, u)
    rng = np.random.default_rng(3)
    start = TRUTH * (1 + 0.3 * rng.uniform(-1, 1, TRUTH.shape))
    res = recursive_pls(ST, u, y, start)
    np.testing.assert_allclose(res.theta, TRUTH, rtol=1e-6)
    assert res.residual_rms[-1] < 1e-6 * np.std(y)
    assert res.history.shape == (6 * 5000, ST.size)


def test_simulation_fit_recovers_a_noise_free_system():
    u = random_binary(3000, seed=2)
    y = clean_output(XAXIS, u)
    rng = np.random.default_rng(5)
    start = TRUTH * (1 + 0.2 * rng.uniform(-1, 1, TRUTH.shape))
    res = simulation_fit(ST, Record(u, y), start)
    np.testing.assert_allclose(res.theta, TRUTH, rtol=1e-7)
    assert res.fit > 1 - 1e-7


@pytest.mark.filterwarnings("ignore:the record. the filter's innovations are not white")
def test_identify_from_seeded_starts_recovers_a_noise_free_system():
    # (noise-free data: the ukf's innovations are its own approximation error, not
    # white noise, so the whiteness warning is expected here)
    u = random_binary(3000, seed=3)
    y = clean_output(XAXIS, u)
    res = identify(u, y, (2, 2), criterion="simulation", starts=8, keep=2, dt=0.02)
    # the offset (0 here) is estimated, so the band comes back centred: everything else,
    # d1 + m2 d2 and the offset in that split to rounding
    keep = [i for i in range(ST.size) if i not in (4, 6)]
    np.testing.assert_allclose(res.theta[keep], TRUTH[keep], rtol=1e-6)
    from sandlash.identify.records import dc_gains
    d = (TRUTH[4] + TRUTH[5] * TRUTH[6]) / (1 + TRUTH[5])
    assert res.theta[4] == res.theta[6] == pytest.approx(d, rel=1e-6)
    assert res.offsets[0] == pytest.approx((d - TRUTH[4]) * dc_gains(ST, TRUTH)[1], rel=1e-5)
    assert res.system.dt == 0.02


def test_prediction_fit_on_noisy_data_is_within_its_standard_errors():
    """Q = 1e-5 I, R = 1e-4 as in the issue; 3000 samples; from a start 5 % off."""
    u = random_binary(3000, seed=6)
    traj = sandlash.simulate(noisy(1e-5, 1e-4), u, seed=60)
    start = TRUTH * (1 + 0.05 * np.random.default_rng(1).uniform(-1, 1, TRUTH.shape))
    y = traj.y[:, 0].copy()
    y[1000:1100] = np.nan  # missing samples: the filter only predicts there
    res = prediction_fit(ST, Record(u, y), start, (1e-5, 1e-5, 1e-4))
    assert res.converged
    assert res.innovation.shape == (3000 - 1 - 100,)
    z = (res.theta - TRUTH) / res.theta_se
    assert np.all(np.abs(z) < 4), z
    assert np.all(res.theta_se / np.abs(TRUTH) < 0.05)
    # the noise variances come out of the innovations
    assert 0.5e-4 < res.r < 2e-4
    assert 0.5e-5 < res.q1 < 2e-5


def test_prediction_fit_takes_the_start_from_its_first_forward_mode_run():
    """The start's -log L comes from the first scoring step's forward-mode run (one
    run for both): the same number as the plain unscented filter gives there, to
    rounding, and one filter run the fewer (max_iterations=0: the information at the
    start, from one run)."""
    from sandlash.identify.batch import Likelihood, default_P0, parameter_bounds

    u = random_binary(1500, seed=6)
    y = sandlash.simulate(noisy(1e-5, 1e-4), u, seed=61).y[:, 0]
    start = TRUTH * (1 + 0.05 * np.random.default_rng(2).uniform(-1, 1, TRUTH.shape))
    noise = (1e-5, 1e-5, 1e-4)
    res = prediction_fit(ST, Record(u, y), start, noise, max_iterations=0)
    z = np.concatenate([np.clip(start, *parameter_bounds(ST)), np.log(noise)])
    plain = Likelihood(ST, Record(u, y), np.zeros(4), default_P0(ST, Record(u, y)))(z)
    assert res.nll == pytest.approx(plain, rel=1e-12, abs=1e-8)
    assert res.evaluations == 1 and np.all(np.isfinite(res.cov[:ST.size, :ST.size]))
    # floor: a start already below it is where the fit stops, as it is
    low = prediction_fit(ST, Record(u, y), start, noise, floor=np.inf)
    assert low.iterations == 0 and not low.converged and low.information is None
    assert low.nll == pytest.approx(plain, rel=1e-12, abs=1e-8) and np.all(np.isnan(low.cov))
    # and one above it does not stop there: it iterates and lowers -log L
    high = prediction_fit(ST, Record(u, y), start, noise, floor=plain - 1.0, max_iterations=3)
    assert high.iterations >= 1 and high.nll < plain


def test_simulation_standard_errors_at_a_bound_and_a_singular_information():
    from sandlash.identify import _simulation_se
    from sandlash.identify.batch import inverse_information

    theta = TRUTH.copy()
    theta[ST.backlash_slice.start] = 0.0  # d1 = 0: the difference must not step below it
    u = random_binary(1500, seed=8)
    traj = sandlash.simulate(ST.system(theta, 1e-6, 1e-5), u, seed=3)
    se, cov = _simulation_se(ST, Record(u, traj.y[:, 0]), theta)
    assert np.all(np.isfinite(se)) and np.all(se > 0)
    # the inverse: a regular matrix is inverted, a singular one gives inf
    rng = np.random.default_rng(0)
    J = rng.normal(size=(50, 4))
    np.testing.assert_allclose(inverse_information(J.T @ J), np.linalg.inv(J.T @ J), rtol=1e-10)
    J[:, 3] = J[:, 0] + J[:, 1]
    assert np.all(np.isinf(inverse_information(J.T @ J)))


@pytest.mark.parametrize("Q, R, missing", [(1e-5, 1e-4, False), (1e-4, 1e-3, True), (0.0, 1e-12, True)])
def test_recursive_pls_in_the_core_equals_the_plain_loop_of_the_reference(Q, R, missing):
    # a paper-xaxis record with noise (and every 97th sample missing), three passes
    # from a start 20 % off: the core's recursion against tests/reference.py's loop
    u = random_binary(3000, seed=2)
    y = sandlash.simulate(noisy(Q, R), u, seed=5).y[:, 0].copy()
    if missing:
        y[::97] = np.nan
    start = TRUTH * (1 + 0.2 * np.random.default_rng(1).uniform(-1, 1, TRUTH.shape))
    progress = []
    res = recursive_pls(ST, u, y, start, passes=3, progress=lambda done, total: progress.append((done, total)))
    theta, history, rms = reference.recursive_pls(ST.n1, ST.n2, u, y, start, passes=3)
    assert progress == [(1, 3), (2, 3), (3, 3)]
    assert_rows_close(res.theta[None, :], theta[None, :], TOL, "theta", per_row=False)
    assert_rows_close(res.history, history, TOL, "history", per_row=False)
    assert_rows_close(res.residual_rms[None, :], rms[None, :], TOL, "residual_rms", per_row=False)


def test_recursive_pls_checks_its_inputs():
    u = random_binary(1000, seed=1)
    y = clean_output(XAXIS, u)
    with pytest.raises(ValueError, match="y has 999 rows but u has 1000"):
        recursive_pls(ST, u, y[:-1], TRUTH)
    unstable = TRUTH.copy()
    unstable[7:9] = [0.6, 0.6]
    with pytest.raises(ValueError, match="unstable L2"):
        recursive_pls(ST, u, y, unstable)
    with pytest.raises(ValueError, match="theta must have 10 entries"):
        recursive_pls(ST, u, y, TRUTH[:5])


def test_read_record_takes_the_output_columns(tmp_path):
    two = tmp_path / "two.csv"
    io.write_csv(two, ["u", "y_1", "y_2"], [[0.0, 1.0], [0.0, 1.0], [0.0, 2.0]])
    np.testing.assert_array_equal(io.read_record(two).y, [[0.0, 0.0], [1.0, 2.0]])  # y_1 (L1 side) first
    gap = tmp_path / "gap.csv"
    io.write_csv(gap, ["u", "y_1", "y_3"], [[0.0, 1.0], [0.0, 1.0], [0.0, 2.0]])
    with pytest.raises(io.InputError, match="y_2 is missing"):
        io.read_record(gap)
    both = tmp_path / "both.csv"
    io.write_csv(both, ["u", "y", "y_1"], [[0.0, 1.0], [0.0, 1.0], [0.0, 2.0]])
    with pytest.raises(io.InputError, match="keep one of them"):
        io.read_record(both)
    ok = tmp_path / "ok.csv"
    io.write_csv(ok, ["t", "u", "y_1"], [[0.0, 0.5], [1.0, 2.0], [3.0, float("nan")]])
    rec = io.read_record(ok)
    np.testing.assert_array_equal(rec.u, [1.0, 2.0])
    assert rec.y.shape == (2, 1) and np.isnan(rec.y[1, 0])


# --- the command line -------------------------------------------------------------------

def test_identify_command_round_trips_through_estimate(tmp_path, capsys):
    sc = io.load_scenario(os.path.join(os.path.dirname(__file__), "..", "examples", "systems",
                                       "xaxis-identification.toml"))
    data = tmp_path / "data.csv"
    assert main(["simulate", os.path.join(os.path.dirname(__file__), "..", "examples", "systems",
                                          "xaxis-identification.toml"), "--steps", "2500", "--seed", "3",
                 "--out", str(data)]) == 0
    # validation: a fresh input (the paper's square plus sine), same noise
    u_val = tmp_path / "u.csv"
    io.write_csv(u_val, ["u"], [scenarios.XAXIS_INPUT.generate(2000)])
    val = tmp_path / "val.csv"
    assert main(["simulate", os.path.join(os.path.dirname(__file__), "..", "examples", "systems",
                                          "xaxis-identification.toml"), "--input", str(u_val), "--seed", "4",
                 "--out", str(val)]) == 0
    out = tmp_path / "id.toml"
    capsys.readouterr()
    png = tmp_path / "fit.png"
    assert main(["identify", "--data", str(data), "--orders", "2,2", "--out", str(out), "--validate", str(val),
                 "--plot", str(png)]) == 0
    assert png.stat().st_size > 10000
    text = capsys.readouterr().out
    assert "backlash.d1" in text and "std err" in text and "simulation fit on" in text
    fit_val = float(text.split(f"simulation fit on {val}: ")[1].split()[0])
    assert fit_val > 0.95
    model = io.load_scenario(out)
    assert model.system.dt == pytest.approx(sc.system.dt, rel=1e-12)
    assert model.system.backlash.m1 == 1.0 and model.system.l2.B[0] == 1.0
    theta = ST.theta(model.system)
    keep = [i for i in range(ST.size) if i not in (4, 6)]  # the offset hides the band's split: it is centred
    np.testing.assert_allclose(theta[keep], TRUTH[keep], rtol=0.05)
    assert theta[4] == theta[6]
    # the [identified] table and the printout agree, one line each
    import tomllib
    table = tomllib.loads(out.read_text())["identified"]
    from sandlash.identify.records import play
    assert table["play_u"] == pytest.approx(play(ST, theta)[0], rel=1e-9)
    assert abs(table["play_u"] - play(ST, TRUTH)[0]) < 3 * table["play_u_std"]
    assert table["converged"] is True and table["dt_source"] == "t column of data.csv"
    assert table["records"] == [str(data)] and len(table["offsets"]) == 1
    assert f"play referred to the input: play_u = {table['play_u']:.6g} +/- " in text
    assert f"lost motion at output 1: play_y_1 = {table['play_y_1']:.6g} +/- " in text
    assert "dt = 0.02 (t column of data.csv)" in text and "converged: yes" in text
    # compare takes it as it is, with the record's input
    capsys.readouterr()
    assert main(["compare", str(out), "--input", str(val), "--methods", "skf,ukf", "--reference", "rbpf:100",
                 "--runs", "2", "--out", str(tmp_path / "cmp")]) == 0
    assert "ukf" in capsys.readouterr().out
    assert (tmp_path / "cmp" / "compare.md").exists()
    est = tmp_path / "est.csv"
    assert main(["estimate", str(out), "--data", str(val), "--method", "ukf", "--out", str(est)]) == 0
    header, cols = io.read_csv(est)
    assert "xhat2_1" in header
    # the identified model's filter tracks the speed y = x2_1 of the validation record
    truth = io.read_data(val, model.system).x
    x21 = np.array([float(v) for v in cols["xhat2_1"]])
    assert np.sqrt(np.mean((x21[1:] - truth[1:, 2]) ** 2)) < 0.1


def test_identify_command_errors_leave_no_file(tmp_path, capsys):
    out = tmp_path / "id.toml"
    short = tmp_path / "short.csv"
    io.write_csv(short, ["u", "y"], [np.linspace(0, 1, 50), np.linspace(0, 2, 50)])
    assert main(["identify", "--data", str(short), "--orders", "2,2", "--out", str(out), "--dt", "0.02"]) == 2
    err = capsys.readouterr().err
    assert "short.csv has 50 samples" in err and "at least 200" in err
    assert not out.exists()
    bad = tmp_path / "bad.csv"
    bad.write_text("u,y\n0.1,0.2\nabc,0.3\n")
    assert main(["identify", "--data", str(bad), "--orders", "2,2", "--out", str(out), "--dt", "0.02"]) == 2
    err = capsys.readouterr().err
    assert "bad.csv, line 3, column 'u'" in err
    assert main(["identify", "--data", str(short), "--orders", "2,2", "--out", str(out), "--plot",
                 str(tmp_path / "nowhere" / "fit.png"), "--dt", "0.02"]) == 2
    assert "does not exist" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["identify", "--data", str(bad), "--orders", "2", "--out", str(out)])
    assert exc.value.code == 2
    assert "N1,N2" in capsys.readouterr().err
    assert not out.exists()


# --- bad data ---------------------------------------------------------------------------

def test_bad_records_are_refused_with_the_reason():
    u = random_binary(1000, seed=0)
    y = clean_output(XAXIS, u)
    with pytest.raises(ValueError, match="constant"):
        check_record(np.full(1000, 0.3), y, ST)
    with pytest.raises(ValueError, match="the output y is constant"):
        check_record(u, np.zeros(1000), ST)
    with pytest.raises(ValueError, match="not persistently exciting of order 5"):
        check_record(np.sin(0.1 * np.arange(1000)), y, ST)
    with pytest.raises(ValueError, match="120 samples"):
        check_record(u[:120], y[:120], ST)
    with pytest.raises(ValueError, match=r"u\[7\] is nan"):
        uu = u.copy()
        uu[7] = np.nan
        check_record(uu, y, ST)
    yy = y.copy()
    yy[::3] = np.nan
    with pytest.warns(IdentificationWarning, match="334 of 1000 samples of y are missing"):
        rec = check_record(u, yy, ST)
    assert np.isnan(rec.y).sum() == 334
    yy[::2] = np.nan
    with pytest.raises(ValueError, match="at most half"):
        check_record(u, yy, ST)
    with pytest.raises(ValueError, match="one output"):
        check_record(u, np.column_stack([y, y]), ST)


def test_missing_samples_are_left_out_of_the_fit():
    u = random_binary(3000, seed=2)
    y = clean_output(XAXIS, u).copy()
    y[100:400] = np.nan
    start = TRUTH * (1 + 0.05 * np.random.default_rng(2).uniform(-1, 1, TRUTH.shape))
    res = simulation_fit(ST, Record(u, y), start)
    np.testing.assert_allclose(res.theta, TRUTH, rtol=1e-7)


def _ramp_record() -> tuple[np.ndarray, np.ndarray]:
    # a slow ramp up: the backlash is on its rising side only
    u = np.linspace(0, 1, 1200) + 0.02 * random_binary(1200, u_min=-1, u_max=1, seed=1)
    return u, clean_output(XAXIS, u)


def test_a_record_that_never_reverses_does_not_determine_the_falling_side():
    u, y = _ramp_record()
    with pytest.raises(IdentificationError, match=r"backlash.m2, backlash.d2 are not determined by this record: the "
                                                  r"input never engages the falling side") as exc:
        identify(u, y, (2, 2), criterion="simulation", theta0=TRUTH * 1.02, offsets=False)
    err = exc.value
    assert err.kind == "not-identifiable" and err.parameters == ("backlash.m2", "backlash.d2")
    # the best fit travels with the error, its standard errors withheld everywhere
    res = err.result
    assert res is not None and not res.reliable and res.undetermined == err.parameters
    assert np.all(np.isnan(res.se)) and np.all(np.isnan(res.noise_se))
    table = res.table()
    assert "withheld" in table and "never engages the falling side" in table.splitlines()[-1]
    assert not any(ch.isdigit() for line in table.splitlines()[1:-1] for ch in line.split()[-1])


def test_the_backlash_sides_are_counted_from_each_records_estimated_start():
    from sandlash.identify import _sides
    from sandlash.identify.records import Start

    # the input rests at 0; the start holds L1 at its steady state for u = 1 and the
    # memory on the rising line there, so o decays from C1 x1(0) and the falling side
    # engages though u never moves: a plain loop (tests/reference.py) counts the samples
    A11, B11, (d1, m2, d2), _, _ = ST.split(TRUTH)
    x1 = np.linalg.solve(np.eye(2) - A11, B11)
    start = Start(np.concatenate([x1, np.zeros(2)]), float(x1[0] - d1), 0.0)
    u = np.zeros(300)
    o, x = np.empty(u.size), x1.copy()
    for k in range(u.size):
        o[k] = x[0]
        x = A11 @ x + B11 * u[k]
    _, zone = reference.backlash(o, 1.0, m2, d1, d2, v0=start.v0)
    expected = (int(np.sum(zone == 1)), int(np.sum(zone == 3)))
    assert expected[1] > 0
    assert _sides(ST, TRUTH, [Record(u, np.zeros(u.size))], [start]) == expected
    assert _sides(ST, TRUTH, [Record(u, np.zeros(u.size))]) == (0, 0)  # at rest nothing moves


def test_identify_command_exits_3_with_one_line_when_the_record_does_not_determine_the_model(tmp_path, capsys):
    u, y = _ramp_record()
    data = tmp_path / "ramp.csv"
    io.write_csv(data, ["u", "y"], [u, y])
    out = tmp_path / "id.toml"
    assert main(["identify", "--data", str(data), "--orders", "2,2", "--out", str(out), "--criterion", "simulation",
                 "--starts", "4", "--rounds", "1", "--dt", "0.02", "--no-offset"]) == 3
    err = [line for line in capsys.readouterr().err.splitlines() if not line.startswith("sandlash: warning")]
    assert len(err) == 1, err
    assert err[0].startswith(f"sandlash: identify: {data}: ")
    # from random starts the fit, free along what the falling side leaves undetermined
    # and along the record's start, may stop before converging, or (its start
    # estimated) engage the falling side at a few samples only: status 3 all the same
    assert ("not determined by this record" in err[0] and "backlash.d2" in err[0]) or "did not converge" in err[0]
    assert not out.exists()


def test_non_finite_data_names_the_record_and_the_sample():
    u = random_binary(1000, seed=0)
    y = clean_output(XAXIS, u)
    uu = u.copy()
    uu[12] = np.inf
    with pytest.raises(ValueError, match=r"rig.csv: u\[12\] is inf"):
        check_record(uu, y, ST, source="rig.csv")
    yy = y.copy()
    yy[40] = -np.inf
    with pytest.raises(ValueError, match=r"rig.csv: y\[40, 0\] is -inf"):
        identify(u, yy, (2, 2), source="rig.csv")


def test_an_unstable_or_diverging_model_is_named():
    from sandlash.identify import _divergence

    unstable = TRUTH.copy()
    unstable[7:9] = [0.6, 0.6]  # L2 poles 1.13 and -0.53
    assert "identified L2 is unstable (a pole of modulus 1.1" in _divergence(ST, unstable, np.zeros(5))
    y = np.array([0.0, 1.0, np.inf, np.nan])
    assert _divergence(ST, TRUTH, y) == "the identified model's simulation of the record is not finite from step 2 on"
    assert _divergence(ST, TRUTH, np.zeros(4)) == ""


def _informative_fit():
    u = random_binary(2000, seed=11)
    y = sandlash.simulate(noisy(1e-4, 1e-3), u, seed=12).y[:, 0]
    rec = Record(u, y)
    return rec, prediction_fit(ST, rec, TRUTH, (1e-4, 1e-4, 1e-3))


def test_standard_errors_are_checked_against_the_likelihood(monkeypatch):
    """On an informative record the converged fit's intervals stand (-log L rises by
    about 2 at two standard errors); the same fit with standard errors 30 times too
    small is caught (and replaced by the information from central differences, which
    the likelihood supports; caught for good when there is no step to try), as is a
    second optimum within 1.92 of -log L
    but more than two standard errors away, while one 3 higher is not a rival."""
    import sandlash.identify as ident
    from sandlash.identify import _undetermined

    rec, best = _informative_fit()
    assert best.converged
    x0, P0 = np.zeros(4), 1e-4 * np.nanvar(rec.y) * np.eye(4)
    names, reason, cov = _undetermined(ST, rec, best, [best], x0, P0)
    assert names == [] and reason == ""
    np.testing.assert_array_equal(cov, best.cov)
    shrunk = dataclasses.replace(best, cov=best.cov / 900.0)
    names, reason, cov = _undetermined(ST, rec, shrunk, [shrunk], x0, P0)
    assert names == []
    np.testing.assert_allclose(np.sqrt(np.diag(cov)), np.sqrt(np.diag(best.cov)), rtol=0.2)
    monkeypatch.setattr(ident, "FD_STEPS", ())  # no central-difference step to try
    names, reason, _ = _undetermined(ST, rec, shrunk, [shrunk], x0, P0)
    assert set(names) == set(ST.names) and "rises by only" in reason
    monkeypatch.undo()
    i = ST.names.index("l2.B[1]")
    away = best.theta.copy()
    away[i] += 3 * best.theta_se[i]
    near = dataclasses.replace(best, theta=away, nll=best.nll + 0.5)
    names, reason, _ = _undetermined(ST, rec, best, [best, near], x0, P0)
    assert names == ["l2.B[1]"] and "another optimum, -log L only 0.5 higher (inside this parameter's 95 % likelihood interval), has l2.B[1]" in reason
    # a converged optimum within the 95 % region of all 13 parameters (11.2) is a
    # rival too; one beyond it, or a point that is not an optimum beyond 1.92, is not
    joint = dataclasses.replace(near, nll=best.nll + 5.0, converged=True)
    names, reason, _ = _undetermined(ST, rec, best, [best, joint], x0, P0)
    assert names == ["l2.B[1]"] and "region of all the parameters" in reason
    for other in (dataclasses.replace(joint, nll=best.nll + 12.0), dataclasses.replace(joint, converged=False)):
        assert _undetermined(ST, rec, best, [best, other], x0, P0)[0] == []


# --- the likelihood's core entry points and their forward-mode derivatives ----------------

def _short_record(N: int = 600):
    u = random_binary(N, seed=21)
    y = sandlash.simulate(noisy(1e-4, 1e-3), u, seed=22).y[:, 0].copy()
    y[::37] = np.nan  # a few missing samples: the update is skipped there
    return Record(u, y)


def _z_near_truth():
    z = np.concatenate([TRUTH, np.log([1e-4, 2e-4, 1e-3])])
    return z * (1.0 + 0.01 * np.random.default_rng(3).standard_normal(z.size))


def test_the_lean_ukf_run_gives_the_estimates_innovations_bit_for_bit():
    from sandlash import _core
    from sandlash.identify.batch import _Predictor, default_P0

    rec = _short_record()
    pred = _Predictor(ST, rec, np.zeros(4), default_P0(ST, rec))
    z = _z_near_truth()
    (u, y, x0, P0, v0), = pred.records  # one record: its u, y (N, 1), prior and v(-1)
    out = _core.estimate(pred._model(z, v0), "ukf", u, y, x0, P0)
    e, S = pred(z)  # (M, p), (M, p, p): p = 1 here
    np.testing.assert_array_equal(e, out.innovation[out.updated])
    np.testing.assert_array_equal(S, out.innovation_cov[out.updated])
    assert e.shape[0] == int(np.sum(np.isfinite(rec.y[1:])))


def test_forward_mode_sensitivities_match_central_differences():
    """e, S of the tangent run equal the ukf's to rounding, and de/dz, dS/dz and the
    gradient of -log L equal central differences of the ukf's own runs (a smooth
    case: 1 % from the truth, Q > 0)."""
    from sandlash.identify.batch import Likelihood, _Predictor, default_P0

    rec = _short_record()
    x0, P0 = np.zeros(4), default_P0(ST, rec)
    pred = _Predictor(ST, rec, x0, P0)
    z = _z_near_truth()
    every = np.arange(z.size)
    e0, S0 = pred(z)  # one output: the (M, 1) and (M, 1, 1) arrays as (M,)
    e0, S0 = e0[:, 0], S0[:, 0, 0]
    e, S, Je, JS = pred.sensitivities(z, every)
    e, S, Je, JS = e[:, 0], S[:, 0, 0], Je[:, 0, :], JS[:, 0, 0, :]
    np.testing.assert_allclose(e, e0, rtol=0, atol=1e-12 * np.max(np.abs(e0)))
    np.testing.assert_allclose(S, S0, rtol=1e-11)
    f = Likelihood(ST, rec, x0, P0)
    grad = Je.T @ (e / S) + 0.5 * JS.T @ (1.0 / S - e * e / S ** 2)
    for i in every:
        h = 1e-6 * max(abs(z[i]), 1e-2)
        zp, zm = z.copy(), z.copy()
        zp[i] += h
        zm[i] -= h
        (ep, Sp), (em, Sm) = pred(zp), pred(zm)
        ep, Sp, em, Sm = ep[:, 0], Sp[:, 0, 0], em[:, 0], Sm[:, 0, 0]
        np.testing.assert_allclose(Je[:, i], (ep - em) / (2 * h), rtol=1e-4, atol=1e-6 * np.max(np.abs(Je[:, i])))
        np.testing.assert_allclose(JS[:, i], (Sp - Sm) / (2 * h), rtol=1e-4, atol=1e-6 * np.max(np.abs(JS[:, i])))
        fd = (f(zp) - f(zm)) / (2 * h)
        assert abs(grad[i] - fd) <= 1e-4 * abs(fd) + 1e-3, (ST.names + ("q1", "q2", "R"))[min(i, 12)]


def test_forward_mode_simulation_jacobian_matches_central_differences():
    from sandlash import _core
    from sandlash.identify.batch import model_tangents

    u = random_binary(500, seed=4)
    theta = TRUTH * 1.01
    every = np.arange(ST.size)
    model = ST.core_model(theta, np.zeros((4, 4)), np.eye(1))
    y, dy = _core.clean_output_tangent(model, u, np.zeros(4), model_tangents(ST, theta, every, 4))
    np.testing.assert_allclose(y[:, 0], simulate_output(ST, theta, u), rtol=1e-12, atol=1e-14)
    for i in every:
        h = 1e-7 * abs(theta[i])
        tp, tm = theta.copy(), theta.copy()
        tp[i] += h
        tm[i] -= h
        fd = (simulate_output(ST, tp, u) - simulate_output(ST, tm, u)) / (2 * h)
        np.testing.assert_allclose(dy[:, 0, i], fd, rtol=1e-5, atol=1e-7 * np.max(np.abs(fd)))


def test_tangent_entry_points_name_a_bad_argument():
    from sandlash import _core
    from sandlash.identify.batch import model_tangents

    model = ST.core_model(TRUTH, np.zeros((4, 4)), np.eye(1))
    t = list(model_tangents(ST, TRUTH, np.arange(3), 4))
    t[5] = np.zeros((3, 3))  # db22 with n2 + 1 entries a direction
    with pytest.raises(_core.DimensionError, match="db22 has 9 entries, expected 6"):
        _core.clean_output_tangent(model, np.zeros(10), np.zeros(4), tuple(t))
    with pytest.raises(_core.DimensionError, match="tangents must be a tuple of 11 arrays"):
        _core.clean_output_tangent(model, np.zeros(10), np.zeros(4), tuple(t[:3]))


# --- inputs for identification ----------------------------------------------------------

def test_random_inputs_are_repeatable_and_in_range():
    a = random_steps(3000, u_min=-1, u_max=2, min_hold=3, max_hold=7, seed=5)
    np.testing.assert_array_equal(a, random_steps(3000, u_min=-1, u_max=2, min_hold=3, max_hold=7, seed=5))
    assert a.min() >= -1 and a.max() <= 2
    change = np.flatnonzero(np.diff(a)) + 1
    holds = np.diff(np.concatenate([[0], change]))
    assert holds.min() >= 3 and holds.max() <= 7
    b = random_binary(3000, seed=1)
    assert set(np.unique(b)) == {-1.0931, 1.053}
    # switching every sample at random: about half the steps change level
    assert 0.45 < np.mean(np.diff(b) != 0) < 0.55
    spec = InputSpec("random-binary", {"seed": 1})
    np.testing.assert_array_equal(spec.generate(3000), b)
    with pytest.raises(ValueError, match="max_hold"):
        random_steps(10, min_hold=5, max_hold=2)


def test_identify_takes_the_filter_prior_as_estimate_does():
    """x0 and P0 reach the prediction-error stage: the documented default (the
    record's estimated start, 1e-4 var(y) I about it), given explicitly, gives the same
    fit bit for bit; another P0 is the one used; a bad one is refused by name."""
    u = random_binary(1000, seed=6)
    y = sandlash.simulate(noisy(1e-5, 1e-4), u, seed=61).y[:, 0]
    kw = dict(theta0=TRUTH, rounds=1, keep=1, offsets=False)
    default = identify(u, y, (2, 2), **kw)
    expect_P0 = 1e-4 * np.nanvar(y) * np.eye(4)  # the documented default, 1e-4 var(y) I
    np.testing.assert_allclose(default.prior_P0, expect_P0, rtol=1e-12)
    np.testing.assert_array_equal(default.prior_x0, default.initial[0].x0)
    same = identify(u, y, (2, 2), x0=default.prior_x0, P0=default.prior_P0, **kw)
    np.testing.assert_array_equal(same.theta, default.theta)
    other = identify(u, y, (2, 2), x0=[0.01, 0.0, 0.0, 0.0], P0=0.5, **kw)
    np.testing.assert_array_equal(other.prior_P0, 0.5 * np.eye(4))
    np.testing.assert_array_equal(other.prior_x0, [0.01, 0.0, 0.0, 0.0])
    assert not np.array_equal(other.nll, default.nll)
    # the prior travels into the scenario (and so the system file) made from the result
    sc = scenarios.from_identification(other)
    np.testing.assert_array_equal(sc.prior_x0, other.prior_x0)
    np.testing.assert_array_equal(sc.prior_P0, other.prior_P0)
    # prediction_fit takes the prior as estimate does: a scalar P0 is that times I
    scalar = prediction_fit(ST, Record(u, y), TRUTH, (1e-5, 1e-5, 1e-4), P0=0.5, max_iterations=1)
    matrix = prediction_fit(ST, Record(u, y), TRUTH, (1e-5, 1e-5, 1e-4), P0=0.5 * np.eye(4), max_iterations=1)
    np.testing.assert_array_equal(scalar.theta, matrix.theta)
    with pytest.raises(ValueError, match="x0"):
        prediction_fit(ST, Record(u, y), TRUTH, (1e-5, 1e-5, 1e-4), x0=[1.0])
    with pytest.raises(ValueError, match="P0"):
        identify(u, y, (2, 2), P0=np.eye(3), **kw)
    with pytest.raises(ValueError, match="x0"):
        identify(u, y, (2, 2), x0=[0.0, 1.0], **kw)


@pytest.mark.parametrize("seed", [0, 5])
def test_the_issues_paper_xaxis_record_is_covered_or_refused(tmp_path, capsys, seed):
    # issue 10 item 9: `sandlash simulate paper-xaxis --seed 1` (the paper's X axis, its
    # square-plus-sine input, 2000 samples) used to give l2.A[1,0] = -0.16 +/- 0.054
    # (true 0.4981) with exit status 0. identify must now either return intervals that
    # hold the paper's true parameters or exit with status 3 and one line
    data = tmp_path / "d.csv"
    assert main(["simulate", "paper-xaxis", "--seed", "1", "--out", str(data)]) == 0
    out = tmp_path / "a.toml"
    status = main(["identify", "--data", str(data), "--orders", "2,2", "--out", str(out), "--seed", str(seed)])
    err = [line for line in capsys.readouterr().err.splitlines() if not line.startswith("sandlash: warning")]
    if status == 3:
        assert len(err) == 1 and "not determined by this record" in err[0], err
        assert not out.exists()
        return
    assert status == 0
    system = io.load_scenario(str(out)).system
    theta = ST.theta(system)
    se = {}
    for line in out.read_text().splitlines():  # the table as comments: "#   name  estimate  std err"
        cells = line[1:].split() if line.startswith("#") else []
        if len(cells) == 3 and cells[0] in ST.names:
            se[cells[0]] = float(cells[2])
    sd = np.array([se[n] for n in ST.names])
    keep = [i for i in range(ST.size) if i not in (4, 6)]  # the band's split is centred (an offset hides it)
    assert np.all(np.abs(theta - TRUTH)[keep] <= 1.96 * sd[keep]), (theta, sd)
    import tomllib
    from sandlash.identify.records import play
    table = tomllib.loads(out.read_text())["identified"]
    assert abs(table["play_u"] - play(ST, TRUTH)[0]) <= 1.96 * table["play_u_std"]


# --- records that start anywhere, several records, the play (issue 11, items 3-5) -----

def _in_motion(seed: int, steps: int, offset: float, cut: int = 500, system=None):
    """A record of the X axis cut out of a longer one (so it starts in motion, L2 far
    from rest, the backlash somewhere in its band), with ``offset`` added to y."""
    u = random_binary(steps + cut, seed=seed)
    system = XAXIS if system is None else system
    if system is XAXIS:
        y = clean_output(XAXIS, u)
    else:
        y = sandlash.simulate(system, u, seed=seed + 1).y[:, 0]
    return u[cut:], y[cut:] + offset


def _gain(theta_block_row, B) -> float:
    """DC gain of an observer-form block by summing its impulse response (plain loop)."""
    alpha, beta = difference_equation(np.array([[0.0, 1.0], theta_block_row]), np.asarray(B))
    impulse = np.zeros(5000)
    impulse[0] = 1.0
    return float(lfilter(np.concatenate([[0.0], beta]), np.concatenate([[1.0], -alpha]), impulse).sum())


def test_the_play_is_the_band_width_referred_to_the_input_and_the_output_lost_motion():
    from sandlash.identify.records import play

    g1 = _gain(TRUTH[0:2], TRUTH[2:4])
    theta = TRUTH.copy()
    theta[5] = 1.0  # m2 = 1: the play referred to the input is (d1 + d2) / G1(1)
    play_u, play_y = play(ST, theta)
    assert play_u == pytest.approx((theta[4] + theta[6]) / g1, rel=1e-9)
    # the lost motion at the output: the steady outputs at u = 0 reached from below and
    # from above differ by it (the model's own simulation, held long enough to settle)
    for th in (theta, TRUTH):
        system = ST.system(th, 0.0, 1e-4)
        ramp = np.concatenate([np.linspace(0.0, 2.0, 200), np.linspace(2.0, 0.0, 400), np.full(3000, 0.0),
                               np.linspace(0.0, -2.0, 400), np.linspace(-2.0, 0.0, 400), np.full(3000, 0.0)])
        y = clean_output(system, ramp)
        from_above, from_below = y[3599], y[-1]
        assert from_above - from_below == pytest.approx(play(ST, th)[1], rel=1e-6)
    # with m2 != 1 play_u is the width of the centred band, 2 (d1 + m2 d2) / (1 + m2), over G1
    d1, m2, d2 = TRUTH[4:7]
    assert play(ST, TRUTH)[0] == pytest.approx(2 * (d1 + m2 * d2) / ((1 + m2) * g1), rel=1e-9)


def test_the_centred_split_is_the_same_model():
    """Moving the band by s in v (d1 + s, d2 - s / m2), the offsets by s G2(1), v(-1)
    and L2's state with it changes no output: the split is not in the data once an
    offset is estimated. The covariance is carried over by the map's Jacobian."""
    from sandlash.identify.records import Start, centred, dc_gains, play, simulate_record

    u, _ = _in_motion(7, 600, 0.0)
    start = Start(np.array([0.2, -0.1, 1.5, 1.2]), 0.3, 1.7)
    theta, cov, (moved,) = centred(ST, TRUTH, np.eye(ST.size), [start])
    assert theta[4] == theta[6] == pytest.approx((TRUTH[4] + TRUTH[5] * TRUTH[6]) / (1 + TRUTH[5]), rel=1e-12)
    assert np.allclose(simulate_record(ST, theta, u, moved), simulate_record(ST, TRUTH, u, start), atol=1e-9)
    assert moved.offset - start.offset == pytest.approx((theta[4] - TRUTH[4]) * dc_gains(ST, TRUTH)[1], rel=1e-12)
    np.testing.assert_allclose(play(ST, theta), play(ST, TRUTH), rtol=1e-12)  # the plays do not move
    assert cov[4, 4] == pytest.approx(cov[6, 6]) and cov[4, 6] == pytest.approx(cov[4, 4])


def test_a_record_in_motion_with_an_offset_gives_back_its_start():
    """Noise-free: a record cut from a longer one (L2 far from rest), 1.7 added to y,
    fitted from a start 5 % off. Without an offset the whole model comes back; with
    one, all but the band's split, and d1 + m2 d2. (To 0.2 %, not to rounding: the
    simulation error has kinks in the start, where the first samples change zone, and
    the fit may stop on one; the error left is far below any noise's.)"""
    from sandlash.identify.records import fit_records, rest_start, simulate_record

    start = TRUTH * (1 + 0.05 * np.random.default_rng(3).uniform(-1, 1, TRUTH.shape))
    u, y = _in_motion(4, 1500, 0.0)
    from_rest = np.sum((simulate_output(ST, TRUTH, u) - y) ** 2)  # the at-rest model misses the start
    res, (s,) = fit_records(ST, [Record(u, y)], start, [rest_start(ST, start, u, y, 0.0)], offsets=False)
    np.testing.assert_allclose(res.theta, TRUTH, rtol=2e-3)
    assert s.offset == 0.0 and res.cost < 1e-3 * from_rest
    y_off = y + 1.7
    res, (s,) = fit_records(ST, [Record(u, y_off)], start, [rest_start(ST, start, u, y_off, 1.0)])
    keep = [i for i in range(ST.size) if i not in (4, 6)]
    np.testing.assert_allclose(res.theta[keep], TRUTH[keep], rtol=2e-3)
    d1, m2, d2 = res.theta[4:7]
    assert d1 + m2 * d2 == pytest.approx(TRUTH[4] + TRUTH[5] * TRUTH[6], rel=2e-3)
    assert np.sqrt(np.mean((simulate_record(ST, res.theta, u, s) - y_off) ** 2)) < 2e-3


def test_the_likelihood_of_several_records_is_the_sum_of_theirs():
    from sandlash.identify.batch import Likelihood

    sysn = noisy(1e-5, 1e-4)
    a = Record(*_in_motion(1, 400, 0.0, system=sysn), x0=np.array([0.1, 0.0, 1.0, 1.0]), P0=1e-3 * np.eye(4), v0=0.05)
    b = Record(*_in_motion(2, 300, 0.0, system=sysn))
    z = np.concatenate([TRUTH, np.log([1e-5, 1e-5, 1e-4])])
    x0, P0 = np.zeros(4), 1e-4 * np.eye(4)
    both = Likelihood(ST, [a, b], x0, P0)(z)
    assert both == pytest.approx(Likelihood(ST, a, x0, P0)(z) + Likelihood(ST, b, x0, P0)(z), rel=1e-12)
    # a record's own prior is the one used: a's, given in the record, not the argument
    assert Likelihood(ST, a, x0, P0)(z) != Likelihood(ST, Record(a.u, a.y), x0, P0)(z)


def test_identify_from_two_records_in_motion_with_offsets():
    """Two short noisy records cut from longer ones, offsets 1.7 and -0.4: one model,
    each record's offset, the play referred to the input within its interval."""
    from sandlash.identify.records import play

    sysn = noisy(1e-5, 1e-4)
    (u1, y1), (u2, y2) = _in_motion(21, 1000, 1.7, system=sysn), _in_motion(22, 800, -0.4, system=sysn)
    res = identify([u1, u2], [y1, y2], (2, 2), dt=0.02, theta0=TRUTH * 1.02, rounds=1, keep=1,
                   source=["a.csv", "b.csv"])
    assert res.sources == ("a.csv", "b.csv") and len(res.initial) == 2 and res.steps == 1800
    true_u = play(ST, TRUTH)[0]
    assert abs(res.play_u - true_u) < 3 * res.play_u_std and res.play_u_std < 0.02 * true_u
    assert res.theta[4] == res.theta[6]  # the centred split
    # the offsets, in the centred split: 1.7 and -0.4 moved by s G2(1)
    from sandlash.identify.records import dc_gains
    s = (TRUTH[4] + TRUTH[5] * TRUTH[6]) / (1 + TRUTH[5]) - TRUTH[4]
    shift = s * dc_gains(ST, TRUTH)[1]
    np.testing.assert_allclose(res.offsets, [1.7 + shift, -0.4 + shift], atol=0.1)
    with pytest.raises(ValueError, match="u holds 2 records and y 1"):
        identify([u1, u2], [y1], (2, 2))


def test_a_record_that_never_reverses_is_refused():
    u = np.cumsum(np.random.default_rng(0).uniform(0.0, 0.01, 1000))  # rising all the way, persistently exciting
    with pytest.raises(ValueError, match="rig.csv: the input u never reverses its direction"):
        check_record(u, clean_output(XAXIS, u), ST, source="rig.csv")
    few = np.concatenate([np.linspace(0, 1, 300), np.linspace(1, 0, 300), np.linspace(0, 1, 400)])
    few = few + 0.001 * np.sin(0.37 * np.arange(1000) ** 1.5)
    with pytest.warns(IdentificationWarning, match="reverses its direction only"):
        check_record(np.round(np.linspace(0, 1, 1000) ** 0.5 * 40) / 40 * np.sign(np.sin(np.arange(1000) / 150)),
                     clean_output(XAXIS, few), ST)


def test_identify_command_sample_time_and_records_errors(tmp_path, capsys):
    u, y = _in_motion(3, 400, 0.0)
    out = tmp_path / "m.toml"
    plain = tmp_path / "rig.csv"
    io.write_csv(plain, ["u", "y"], [u, y])
    assert main(["identify", "--data", str(plain), "--orders", "2,2", "--out", str(out)]) == 2
    assert "rig.csv has no column t: give the sample time with --dt" in capsys.readouterr().err
    t = np.arange(400) * 0.02
    t[250] += 0.004
    uneven = tmp_path / "uneven.csv"
    io.write_csv(uneven, ["t", "u", "y"], [t, u, y])
    assert main(["identify", "--data", str(uneven), "--orders", "2,2", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "uneven.csv, line 252: the column t is not evenly spaced" in err[0]
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    io.write_csv(a, ["t", "u", "y"], [np.arange(400) * 0.02, u, y])
    io.write_csv(b, ["t", "u", "y"], [np.arange(400) * 0.01, u, y])
    assert main(["identify", "--data", str(a), "--data", str(b), "--orders", "2,2", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "b.csv has the sample time 0.01" in err and "a.csv has 0.02" in err
    ramp = tmp_path / "ramp.csv"
    io.write_csv(ramp, ["t", "u", "y"], [np.arange(400) * 0.02, np.cumsum(np.random.default_rng(1).uniform(0, 1, 400)),
                                         y])
    assert main(["identify", "--data", str(ramp), "--orders", "2,2", "--out", str(out)]) == 2
    assert "ramp.csv: the input u never reverses its direction" in capsys.readouterr().err
    assert not out.exists()


def test_the_identified_table_is_read_back_and_checked(tmp_path):
    base = io.scenario_to_toml(scenarios.paper_xaxis())
    good = tmp_path / "good.toml"
    good.write_text(base + '\n[identified]\nplay_u = 0.32\nplay_u_std = 0.0015\nplay_y_1 = 12.1\nplay_y_1_std = 0.1\n'
                           'fit = 0.99\nconverged = true\ncriterion = "prediction"\ndt_source = "--dt"\n'
                           'records = ["a.csv"]\noffsets = [1.7]\noffsets_estimated = true\nsteps = 2000\n')
    assert io.load_scenario(good).system.backlash.d1 == scenarios.paper_xaxis().system.backlash.d1
    for line, message in (("play_q = 1", "unknown key 'identified.play_q'"),
                          ("converged = 1", "identified.converged must be true or false"),
                          ("offsets = [1.7, \"x\"]", "identified.offsets, entry 2 must be a number"),
                          ("play_y_1 = \"wide\"", "identified.play_y_1 must be a number")):
        bad = tmp_path / "bad.toml"
        bad.write_text(base + f"\n[identified]\n{line}\n")
        with pytest.raises(io.InputError, match=re.escape(message)):
            io.load_scenario(bad)


def test_the_likelihood_fit_never_runs_the_filter_on_an_unstable_model(monkeypatch):
    """A trial point of the scoring's line search with a pole outside the unit circle
    is refused before the filter runs (on two of the coverage study's first three
    square-plus-sine records the search accepted an L1 pole of modulus 22.6 and 51,
    whose forward-mode run then raised DivergenceError out of identify), and a
    forward-mode run that fails ends the fit, not converged, instead of raising."""
    from sandlash import _core
    from sandlash.identify import batch

    rec = _short_record()
    seen = []
    plain = batch._Predictor.__call__

    def watched(self, zz):
        seen.append(zz.copy())
        return plain(self, zz)

    monkeypatch.setattr(batch._Predictor, "__call__", watched)
    # a start on the edge of stability: L1's poles at modulus 0.995 (A11's last row
    # [-0.99, 1.99] has the double pole 0.995), so the damped steps cross the edge
    theta = TRUTH.copy()
    theta[0], theta[1] = -0.990025, 1.99
    batch.prediction_fit(ST, rec, theta, (1e-4, 2e-4, 1e-3), max_iterations=8)
    assert seen
    for zz in seen:
        A11, _, _, A22, _ = ST.split(zz[:ST.size])
        assert max(np.max(np.abs(np.linalg.eigvals(A11))), np.max(np.abs(np.linalg.eigvals(A22)))) < 1.0

    def diverging(self, zz, idx):
        raise _core.DivergenceError("ukf: the estimate became non-finite at step 187")

    monkeypatch.setattr(batch._Predictor, "sensitivities", diverging)
    res = batch.prediction_fit(ST, rec, TRUTH, (1e-4, 2e-4, 1e-3))
    assert not res.converged and res.information is None
    assert np.all(np.isnan(res.cov))


def test_an_identification_error_survives_a_trip_to_a_worker_process():
    """A refusal raised in a worker (concurrent.futures, Dask) comes back whole: the
    default pickling of an exception re-calls it with its message alone, which lacked
    ``kind``, and the pool then broke (BrokenProcessPool) instead of reporting."""
    import concurrent.futures as cf
    import pickle

    exc = IdentificationError("the record: no adequate model", "misfit", ("l2.A[1,0]",), "not white")
    back = pickle.loads(pickle.dumps(exc))
    assert (str(back), back.kind, back.parameters, back.reason, back.result) == \
        ("the record: no adequate model", "misfit", ("l2.A[1,0]",), "not white", None)
    with cf.ProcessPoolExecutor(max_workers=1) as pool:
        with pytest.raises(IdentificationError) as caught:
            pool.submit(_refuse_in_a_worker).result()
    assert caught.value.kind == "not-converged" and caught.value.parameters == ("backlash.d1",)


def _refuse_in_a_worker():
    raise IdentificationError("a record: did not converge", "not-converged", ("backlash.d1",), "stalled")


# --- the search: candidates, abandoned starts, rounds that stop -------

def test_a_brief_fit_far_above_the_least_cost_is_abandoned():
    """fit_records stops a fit still above ``abandon_above`` after ``abandon_after``
    iterations (not converged, far fewer evaluations than its budget), and leaves
    one below it alone."""
    from sandlash.identify.records import Start, fit_records

    u = random_binary(600, seed=8)
    rec = Record(u, clean_output(XAXIS, u))
    start = [Start(np.zeros(4), 0.0, 0.0)]
    far = TRUTH * np.array([0.5, 2.0, 1.5, 0.6, 1.8, 1.0, 0.4, 0.3, 1.2, 1.5])
    free, _ = fit_records(ST, [rec], far, start, max_evaluations=40)
    stopped, _ = fit_records(ST, [rec], far, start, max_evaluations=40, abandon_above=1e-12, abandon_after=3)
    assert stopped.evaluations < free.evaluations and not stopped.converged
    # a ceiling it never reaches: the callback watches and lets the fit run as without it
    kept, _ = fit_records(ST, [rec], far, start, max_evaluations=40, abandon_above=1e300, abandon_after=3)
    assert kept.evaluations == free.evaluations and kept.cost == free.cost


def test_a_round_confirms_its_best_only_from_two_different_starts():
    """_confirmed: the best fit white and at least two starts' fits at its optimum
    (within CONFIRMING_SE = 0.25 standard errors in every parameter, whatever their
    -log L: each filtered from its own start); two fits of one start (a brief fit and
    its refinement) confirm nothing, nor does a fit elsewhere or a best fit whose
    innovations are not white. With offsets the band is compared centred: a fit whose
    d1, d2 split differs (by a shift of the band, which the offset absorbs) at the same
    d1 + m2 d2 is the same model."""
    from sandlash.identify import _confirmed
    from sandlash.identify.batch import PredictionResult

    rng = np.random.default_rng(0)
    e = rng.standard_normal(2000)
    cov = np.diag(np.full(13, 1e-4))

    def fit(theta, nll, innovation=e):
        return PredictionResult(theta=np.array(theta), q1=1e-5, q2=1e-5, r=1e-4, cov=cov, nll=nll,
                                innovation=innovation, innovation_var=np.ones_like(innovation), iterations=5,
                                converged=True)

    best = fit(TRUTH, -100.0)
    near = fit(TRUTH + 5e-4, -99.95)      # 0.05 SE away, 0.05 higher: the same optimum
    far = fit(TRUTH + 0.05, -99.95)       # 5 SE away: another optimum
    limit = 6 / np.sqrt(e.size)
    assert _confirmed(best, [(best, (0, 3)), (near, (0, 7))], limit)
    assert not _confirmed(best, [(best, (0, 3)), (near, (0, 3))], limit)  # one start
    assert _confirmed(best, [(best, (0, 3)), (near, (1, 3))], limit)      # start 3 of another round
    assert not _confirmed(best, [(best, (0, 3)), (far, (0, 7))], limit)
    assert _confirmed(best, [(best, (0, 3)), (fit(TRUTH + 2e-3, -80.0), (0, 7))], limit)  # 0.2 SE, another start's nll
    assert not _confirmed(best, [(best, (0, 3)), (fit(TRUTH + 3e-3, -100.0), (0, 7))], limit)  # 0.3 SE
    # the same band d1 + m2 d2 split otherwise: the same model only where the offsets are estimated
    b = ST.backlash_slice.start
    split = TRUTH.copy()
    split[b] += 0.01
    split[b + 2] -= 0.01 / TRUTH[b + 1]
    assert _confirmed(best, [(best, (0, 3)), (fit(split, -90.0), (0, 7))], limit, ST, True)
    assert not _confirmed(best, [(best, (0, 3)), (fit(split, -90.0), (0, 7))], limit, ST, False)
    stalled = dataclasses.replace(best, converged=False)
    assert not _confirmed(stalled, [(stalled, (0, 3)), (near, (0, 7))], limit)  # the best did not converge
    ar = np.empty(2000)
    ar[0] = e[0]
    for k in range(1, 2000):
        ar[k] = 0.5 * ar[k - 1] + e[k]
    coloured = fit(TRUTH, -100.0, ar)
    assert not _confirmed(coloured, [(coloured, (0, 3)), (fit(TRUTH, -100.0, ar), (0, 7))], limit)


def test_the_search_stops_after_a_round_that_confirms_and_all_rounds_overrides_it(monkeypatch, tmp_path):
    """identify asks _confirmed after each round and stops when it says so
    (stop_early, the default), runs every round with stop_early=False without asking,
    and the command's --all-rounds passes stop_early=False."""
    import sandlash.identify as ident

    u = random_binary(600, seed=3)
    y = sandlash.simulate(noisy(1e-5, 1e-4), u, seed=3).y[:, 0]
    asked = []

    def starts_run(**k) -> int:  # a refusal too says how many starts it ran
        try:
            return identify(u, y, (2, 2), starts=2, rounds=2, **k).starts
        except IdentificationError as exc:
            return exc.result.starts

    monkeypatch.setattr(ident, "_confirmed", lambda *a: asked.append(1) or True)
    assert starts_run() == 2 and len(asked) == 1

    def never(*a):
        raise AssertionError("_confirmed asked with stop_early=False")

    monkeypatch.setattr(ident, "_confirmed", never)
    assert starts_run(stop_early=False) == 4

    seen = {}

    def fake(*a, **k):
        seen.update(k)
        raise IdentificationError("the record: stopped here", "not-converged")

    monkeypatch.setattr(ident, "identify", fake)  # the command imports it when it runs
    data = tmp_path / "d.csv"
    io.write_csv(data, ["u", "y"], [u, y])
    for flag, expected in (([], True), (["--all-rounds"], False)):
        assert main(["identify", "--data", str(data), "--orders", "2,2", "--dt", "0.02", "--out",
                     str(tmp_path / "m.toml"), *flag]) == 3
        assert seen["stop_early"] is expected


def test_identify_holds_blas_to_one_thread_and_restores_it(monkeypatch):
    """identify's linear algebra is on tall, narrow matrices, where LAPACK's threads
    cost far more than they give (docs/identification.md, "Limits"): it runs with
    BLAS held to one thread (threadpoolctl), and the caller's setting comes back."""
    threadpoolctl = pytest.importorskip("threadpoolctl")
    import sandlash.identify as ident

    def threads():
        return [i["num_threads"] for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas"]

    seen = []

    class Stop(Exception):
        pass

    def probe(*args, **kwargs):
        seen.append(threads())
        raise Stop

    monkeypatch.setattr(ident, "_split_records", probe)
    with threadpoolctl.threadpool_limits(limits=2, user_api="blas"):
        before = threads()
        with pytest.raises(Stop):
            identify(np.zeros(10), np.zeros(10), (2, 2))
        after = threads()
    assert seen and all(n == 1 for n in seen[0])
    assert after == before


def test_a_wrong_models_start_no_longer_holds_the_likelihood_to_it():
    """The coverage study's square-plus-sine record 0 (paper-xaxis, 2000 samples, noise
    seed 6000): the first round's best simulation fit is a wrong model (L1's last row
    near [-0.2, 1.0], true [0.41, 0.09]) that explains the record with a transient of
    its own start. When every likelihood fit filtered the record from that start,
    identify returned a model 44 (offsets estimated) to 146 (no offsets) standard
    errors from the truth, white and passing every check. Each candidate now filters
    from its own start: identify reaches the deeper optimum near the truth (-log L
    within 1 of the truth's own fit, about -5302.7, where the wrong model's is about
    -5293.7 to -5294.4) and says the record does not determine L1 (the same without
    offsets: examples/identification_held_start.py)."""
    sc = scenarios.paper_xaxis()
    y = sandlash.simulate(sc.system, sc.u, seed=6000).y[:, 0]
    for offsets in (True,):  # identify's default (44 standard errors off before)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                res = identify(sc.u, y, (2, 2), dt=sc.system.dt, seed=0, offsets=offsets)
            except IdentificationError as exc:
                assert exc.kind == "not-identifiable" and exc.result is not None
                res = exc.result
            else:  # returned: then its intervals must hold
                truth = ST.theta(sc.system)
                z = (res.theta - truth) / res.se
                keep = [i for i in range(ST.size) if not offsets or i not in (4, 6)]
                assert np.all(np.abs(z[keep]) < 4), z
        assert res.nll < -5301.5, res.nll
        assert res.theta[0] > 0 and res.theta[1] < 0.8  # not the wrong model's L1


def test_overlapping_identifications_keep_the_blas_limit_until_the_last_ends(monkeypatch):
    """The BLAS limit is process-wide: with two identify calls overlapping in threads,
    one limit is set by the first to start and restored once, by the last to end
    (each call setting and restoring its own would lift it under a call still running,
    or leave it behind). threadpoolctl's limiter is replaced by one that records."""
    import threading

    threadpoolctl = pytest.importorskip("threadpoolctl")
    import sandlash.identify as ident

    events: list[str] = []

    class Recorder:
        def __init__(self, limits=None, user_api=None):
            assert (limits, user_api) == (1, "blas")
            events.append("limit")

        def restore_original_limits(self):
            events.append("restore")

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.restore_original_limits()

    class Stop(Exception):
        pass

    inside = threading.Barrier(2)
    first_left = threading.Event()

    def probe(*args, **kwargs):
        inside.wait(timeout=30)
        if threading.current_thread().name == "second":
            first_left.wait(timeout=30)
            events.append("second still running")
        raise Stop

    def run(name):
        try:
            identify(np.zeros(10), np.zeros(10), (2, 2))
        except Stop:
            pass
        if name == "first":
            first_left.set()

    monkeypatch.setattr(threadpoolctl, "threadpool_limits", Recorder)
    monkeypatch.setattr(ident, "_split_records", probe)
    a = threading.Thread(target=run, args=("first",), name="first")
    b = threading.Thread(target=run, args=("second",), name="second")
    a.start(), b.start()
    a.join(timeout=60), b.join(timeout=60)
    assert events == ["limit", "second still running", "restore"]


def test_a_record_that_starts_at_rest_at_a_distant_level_is_identified():
    """An axis held at rest at input level 10 before its record starts, then driven by
    a random binary input of +/-1: its states start far from any the record's input
    drives them to (L2's near 375, where the input keeps them within about +/-9), a
    real transient the start must be free to explain. A soft bound on x(0) at 10
    times the states' range refused this record (review of 2026-12-16); identify
    returns it with the seven linear parameters and the play referred to the input
    within 3 standard errors."""
    pre = np.full(3000, 10.0)
    u = np.concatenate([pre, random_binary(3000, seed=10)])
    y = sandlash.simulate(XAXIS, u, seed=1).y[3000:, 0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = identify(u[3000:], y, (2, 2), dt=0.02)
    linear = [0, 1, 2, 3, 7, 8, 9]
    z = (res.theta[linear] - TRUTH[linear]) / res.se[linear]
    assert np.all(np.abs(z) < 3), z
    from sandlash.identify.records import play

    assert abs(res.play_u - play(ST, TRUTH)[0]) < 3 * res.play_u_std


def test_the_brief_fits_run_on_the_first_samples_and_every_cost_on_the_whole_record(monkeypatch):
    """Records longer than twice BRIEF_SAMPLES: each start's brief fit sees the first
    BRIEF_SAMPLES samples (shared by the records in proportion to their lengths),
    the refined fits the whole records; the result still recovers the truth."""
    import sandlash.identify as ident
    from sandlash.identify import BRIEF_SAMPLES, _brief_records
    from sandlash.identify.records import simulate_record

    shares = _brief_records([Record(np.zeros(3000), np.zeros(3000)), Record(np.zeros(1000), np.zeros(1000))])
    assert [r.steps for r in shares] == [int(np.ceil(3000 * BRIEF_SAMPLES / 4000)),
                                         int(np.ceil(1000 * BRIEF_SAMPLES / 4000))]
    short = [Record(np.zeros(2 * BRIEF_SAMPLES), np.zeros(2 * BRIEF_SAMPLES))]
    assert _brief_records(short) is short
    # the shares count observed samples: a record whose first 1000 are missing
    gap = np.zeros(5000)
    gap[:1000] = np.nan
    (cut,) = _brief_records([Record(np.zeros(5000), gap)])
    assert cut.steps == 1000 + BRIEF_SAMPLES and int(np.isfinite(cut.y).sum()) == BRIEF_SAMPLES
    # many short records, each share its whole record: the records themselves
    many = [Record(np.zeros(100), np.zeros(100)) for _ in range(40)]
    assert _brief_records(many) is many
    u = random_binary(4000, seed=21)
    y = sandlash.simulate(noisy(1e-5, 1e-4), u, seed=22).y[:, 0]
    seen: list[tuple[int, int, float]] = []
    measured: list[tuple[int, float, float]] = []
    real, real_cost = ident.fit_records, ident.records_cost

    def spy(st, recs, theta, starts, **kw):
        res, fitted = real(st, recs, theta, starts, **kw)
        seen.append((sum(r.steps for r in recs), kw.get("max_evaluations", 400), res.cost))
        return res, fitted

    def spy_cost(st, recs, theta, starts, **kw):
        cost, fit = real_cost(st, recs, theta, starts, **kw)
        # the same cost summed by hand: the simulation error over the whole record
        (rec,), (s,) = recs, starts
        e = simulate_record(st, theta, rec.u, s) - rec.y
        measured.append((rec.steps, cost, float(e @ e)))
        return cost, fit

    ranked: list[float] = []
    real_noise0 = ident._noise0

    def spy_noise0(st, recs, sim, starts):
        ranked.append(sim.cost)
        return real_noise0(st, recs, sim, starts)

    monkeypatch.setattr(ident, "fit_records", spy)
    monkeypatch.setattr(ident, "records_cost", spy_cost)
    monkeypatch.setattr(ident, "_noise0", spy_noise0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = identify(u, y, (2, 2), dt=0.02)
    brief = [s for s in seen if s[1] == 40]
    assert len(brief) == res.starts and all(s[0] == BRIEF_SAMPLES for s in brief)
    assert all(s[0] == 4000 for s in seen if s[1] != 40) and any(s[1] != 40 for s in seen)
    # each brief fit measured once more, on the whole record, and that cost is what
    # the likelihood's candidates start from (their noise from cost / samples)
    assert len(measured) == len(brief) and all(m[0] == 4000 for m in measured)
    for _, cost, by_hand in measured:
        assert cost == pytest.approx(by_hand, rel=1e-9)
    whole = {round(m[1], 9) for m in measured} | {round(s[2], 9) for s in seen if s[1] != 40}
    assert ranked and all(round(c, 9) in whole for c in ranked)
    assert not any(round(c, 9) in {round(s[2], 9) for s in brief} for c in ranked)
    # (with the offset estimated the record sees d1 + m2 d2, not its split: the rest)
    keep = [i for i in range(ST.size) if i not in (4, 6)]
    assert np.all(np.abs(res.theta - TRUTH)[keep] < 4 * res.se[keep]), (res.theta - TRUTH) / res.se
