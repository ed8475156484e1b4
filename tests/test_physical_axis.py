"""examples/physical_axis.py, the physically simulated axis of issue 11 (item 8), checked
against mathematics and independent computations: the exact ZOH discretisation of the
linear axis (scipy.signal, from transfer functions or a state space written here), a
plain-loop play operator on an independently computed motor angle, the closed-form free
response of the position loop, the Ornstein-Uhlenbeck autocorrelation and the stationary
variance of the load from a Lyapunov equation."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy import linalg, signal

HERE = os.path.dirname(os.path.abspath(__file__))
SCRIPT = os.path.join(HERE, "..", "examples", "physical_axis.py")


def _load():
    spec = importlib.util.spec_from_file_location("physical_axis", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["physical_axis"] = mod  # dataclasses look their module up by name
    spec.loader.exec_module(mod)
    return mod


pa = _load()

# the linear axis: no play, no quantisation, no disturbance
LINEAR = dataclasses.replace(pa.DEFAULT, delta=0.0, counts_m=0, counts_l=0, sigma_l=0.0, sigma_m=0.0, substeps=20)


def _steps(count: int, seed: int, hold: int = 15) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.repeat(rng.uniform(-2, 2, count // hold + 1), hold)[:count]


# scipy warns that the ZOH numerator's leading coefficients are tiny (they are: zero in exact arithmetic)
@pytest.mark.filterwarnings("ignore::scipy.signal.BadCoefficients")
def test_zero_play_matches_the_zoh_discretisation_of_the_transfer_functions():
    pr = LINEAR
    u = _steps(400, 1)
    rec = pa.simulate_axis(u, pr)
    # motor: K_p / (J_m s^2 + (K_d + b_m) s + K_p); load from the gear's output angle:
    # (c s + k) / (J_l s^2 + (c + b_l) s + k), the gear dividing by n
    motor = ([pr.K_p], [pr.J_m, pr.K_d + pr.b_m, pr.K_p])
    load = (np.polymul(motor[0], [pr.c / pr.n, pr.k / pr.n]), np.polymul(motor[1], [pr.J_l, pr.c + pr.b_l, pr.k]))
    for (num, den), got in ((motor, rec.theta), (load, rec.x)):
        dnum, dden, ddt = signal.cont2discrete((num, den), pr.dt, method="zoh")
        _, want = signal.dlsim((np.squeeze(dnum), dden, ddt), u)
        np.testing.assert_allclose(got, np.squeeze(want), rtol=0, atol=1e-9)
    # the play output is the motor angle through the gear
    np.testing.assert_allclose(rec.p, rec.theta / pr.n, rtol=0, atol=1e-14)


def test_the_sampled_motor_is_exactly_second_order():
    # u is held over the sample, so u -> theta is the ZOH of a second-order system: an
    # ARX(2, 2) fits it exactly, with the poles exp(s dt) of the loop's s
    pr = pa.DEFAULT
    s = np.roots([pr.J_m, pr.K_d + pr.b_m, pr.K_p])
    want = np.sort_complex(np.exp(s * pr.dt))
    for name, fits in pa.sampled_order_fits(pr, samples=600).items():
        fit, poles = fits["L1"]
        assert fit > 99.9999, name
        np.testing.assert_allclose(np.sort_complex(poles), want, atol=1e-7)
        assert 90.0 < fits["L2"][0] < 100.0            # L2 nearly so (the gear moves inside the sample)


def test_zero_play_with_the_reaction_torque_matches_a_state_space_written_here():
    pr = dataclasses.replace(LINEAR, reaction=1.0)
    u = _steps(300, 2)
    rec = pa.simulate_axis(u, pr)
    n, r = pr.n, pr.reaction
    # state [theta, omega, x, xdot]; shaft torque k (theta/n - x) + c (omega/n - xdot)
    shaft = np.array([pr.k / n, pr.c / n, -pr.k, -pr.c])
    A = np.zeros((4, 4))
    A[0, 1] = 1.0
    A[1] = -r / n * shaft / pr.J_m
    A[1, 0] -= pr.K_p / pr.J_m
    A[1, 1] -= (pr.K_d + pr.b_m) / pr.J_m
    A[2, 3] = 1.0
    A[3] = shaft / pr.J_l
    A[3, 3] -= pr.b_l / pr.J_l
    B = np.array([[0.0], [pr.K_p / pr.J_m], [0.0], [0.0]])
    C = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]])
    Ad, Bd, Cd, Dd, _ = signal.cont2discrete((A, B, C, np.zeros((2, 1))), pr.dt, method="zoh")
    _, want, _ = signal.dlsim((Ad, Bd, Cd, Dd, pr.dt), u)
    np.testing.assert_allclose(rec.theta, want[:, 0], rtol=0, atol=1e-10)
    np.testing.assert_allclose(rec.x, want[:, 1], rtol=0, atol=1e-10)
    # and the coupling matters: without it the load differs
    free = pa.simulate_axis(u, LINEAR)
    assert np.max(np.abs(free.x - rec.x)) > 1e-3


def _overdamped(**kw):
    # a loop of damping 1.2: a monotone input gives a monotone motor angle (no overshoot
    # that would reverse the gear)
    K_d = 2 * 1.2 * math.sqrt(pa.DEFAULT.K_p * pa.DEFAULT.J_m) - pa.DEFAULT.b_m
    base = dict(K_d=K_d, counts_m=0, counts_l=0, sigma_l=0.0, sigma_m=0.0, substeps=20)
    base.update(kw)
    return dataclasses.replace(pa.DEFAULT, **base)


def _ramp_hold(levels, ramp=200, hold=600):
    u = [np.full(hold, levels[0])]
    for a, b in zip(levels[:-1], levels[1:]):
        u.append(np.linspace(a, b, ramp + 1)[1:])
        u.append(np.full(hold, b))
    return np.concatenate(u)


def test_slow_reversal_shows_the_play_at_the_load_and_none_at_the_motor():
    pr = _overdamped()
    ramp, hold = 200, 600
    u = _ramp_hold([0.0, 1.0, 2.0, 1.0], ramp, hold)
    rec = pa.simulate_axis(u, pr)
    below = hold + ramp + hold - 1          # the end of the hold at 1.0, reached from below
    above = len(u) - 1                      # the end of the last hold, at 1.0 from above
    assert abs(rec.y_motor[below] - 1.0) < 1e-6 and abs(rec.y_motor[above] - 1.0) < 1e-6
    assert abs(rec.y_motor[above] - rec.y_motor[below]) < 1e-6            # no lost motion at the motor
    lost = rec.y_load[above] - rec.y_load[below]
    assert abs(lost - 2 * pr.delta) < 1e-6                                  # the physical play
    assert abs(lost * pr.n / pr.g1 - pr.play_u) < 1e-5                      # referred to u
    assert pr.play_u == pytest.approx(2 * pr.n * pr.delta)
    # on the way down from 2.0 the load stays put until the motor has come back by the
    # play (2 n delta), then follows it on the other flank
    top = 3 * hold + 2 * ramp - 1
    down = np.arange(top, len(u))
    inside = down[rec.theta[down] > rec.theta[top] - pr.play_u * pr.g1 + 1e-4]
    outside = down[rec.theta[down] < rec.theta[top] - pr.play_u * pr.g1 - 1e-4]
    assert inside.size > 20 and outside.size > 20
    assert np.all(rec.p[inside] == rec.p[top])
    np.testing.assert_allclose(rec.p[outside], rec.theta[outside] / pr.n + pr.delta, atol=1e-12)


def _play_operator(a, p0, delta):
    """The play operator, a plain loop: p follows a within [a - delta, a + delta]."""
    p = np.empty_like(a)
    cur = p0
    for i, ai in enumerate(a):
        cur = min(max(cur, ai - delta), ai + delta)
        p[i] = cur
    return p


def test_the_play_switches_inside_the_sample():
    # reaction 0: the motor is a linear system of u alone; its angle on a grid 25
    # times finer than the simulator's sub-steps (ZOH of the transfer function) through
    # a plain-loop play operator gives the play's output, which must be what the
    # simulator has at the sample instants; the play operator run on the sampled angle
    # alone is visibly off
    pr = dataclasses.replace(pa.DEFAULT, counts_m=0, counts_l=0, sigma_l=0.0, substeps=20)
    F = 25 * pr.substeps
    u = _steps(400, 3, hold=9)
    rec = pa.simulate_axis(u, pr)
    # the loop as a state space [theta, omega], propagated from sample to sample, and
    # inside each sample on the fine grid in closed form (u held)
    A = np.array([[0.0, 1.0], [-pr.K_p / pr.J_m, -(pr.K_d + pr.b_m) / pr.J_m]])
    B = np.array([[0.0], [pr.K_p / pr.J_m]])
    fine_maps = [signal.cont2discrete((A, B, np.eye(2), np.zeros((2, 1))), j * pr.dt / F, method="zoh")[:2]
                 for j in range(1, F + 1)]
    Phi = np.array([np.eye(2)] + [m[0] for m in fine_maps[:-1]])          # tau = 0 .. (F-1) dt / F
    Gam = np.array([np.zeros(2)] + [m[1][:, 0] for m in fine_maps[:-1]])
    Ad, Bd = fine_maps[-1][0], fine_maps[-1][1][:, 0]
    xs = np.zeros((u.size, 2))
    for k in range(1, u.size):
        xs[k] = Ad @ xs[k - 1] + Bd * u[k - 1]
    fine = (np.einsum("jab,kb->kja", Phi, xs) + Gam[None, :, :] * u[:, None, None])[:, :, 0].reshape(-1)
    p_fine = _play_operator(fine / pr.n, 0.0, pr.delta)[::F]
    np.testing.assert_allclose(rec.theta, fine[::F], atol=1e-9)
    reversals = np.flatnonzero(np.diff(np.sign(np.diff(fine))) != 0).size
    assert reversals > 20
    err = np.max(np.abs(rec.p - p_fine))
    assert err < 1e-7                                            # 1e-5 of the play
    p_sampled = _play_operator(rec.theta / pr.n, 0.0, pr.delta)
    assert np.max(np.abs(rec.p - p_sampled)) > 1e-3              # 5 % of the play
    # the play output never leaves its band
    assert np.all(np.abs(rec.theta / pr.n - rec.p) <= pr.delta * (1 + 1e-12))


def test_encoders_are_quantised_and_offsets_shift_only_their_columns():
    pr = dataclasses.replace(pa.DEFAULT, substeps=10)
    u = _steps(300, 4)
    a = pa.simulate_axis(u, pr, seed=5)
    b = pa.simulate_axis(u, pr, seed=5, offsets=(1.7, -0.4))
    for y, truth, res, off in ((b.y_motor, b.theta, pr.res_m, 1.7), (b.y_load, b.x, pr.res_l, -0.4)):
        counts = (y - off) / res
        np.testing.assert_allclose(counts, np.round(counts), rtol=0, atol=1e-6)
        below = truth - (y - off)
        assert np.all(below >= -1e-9) and np.all(below < res + 1e-9)  # a count is the floor
        assert np.unique(np.round(counts)).size > 50
    assert pr.res_m == pytest.approx(2 * math.pi / 2 ** 14) and pr.res_l == pytest.approx(2 * math.pi / 2 ** 16)
    np.testing.assert_allclose(b.y_motor - a.y_motor, 1.7, rtol=0, atol=1e-12)
    np.testing.assert_allclose(b.y_load - a.y_load, -0.4, rtol=0, atol=1e-12)
    for name in ("theta", "omega", "p", "x", "xdot", "tau_l", "u"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


def test_the_seed_fixes_the_disturbance():
    pr = dataclasses.replace(pa.DEFAULT, substeps=10)
    u = _steps(200, 6)
    a, b, c = (pa.simulate_axis(u, pr, seed=s) for s in (7, 7, 8))
    for name in ("y_motor", "y_load", "theta", "p", "x", "tau_l"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert not np.array_equal(a.tau_l, c.tau_l)
    assert np.max(np.abs(a.x - c.x)) > 1e-5
    # the motor sees no disturbance by default (reaction 0, sigma_m 0): the same motor
    assert np.array_equal(a.theta, c.theta)
    # causal and one stream: a shorter record is the start of a longer one (across the
    # blocks in which the disturbance is drawn)
    longer = _steps(1500, 6)
    full, part = pa.simulate_axis(longer, pr, seed=7), pa.simulate_axis(longer[:1100], pr, seed=7)
    for name in ("y_load", "x", "tau_l"):
        assert np.array_equal(getattr(full, name)[:1100], getattr(part, name)), name


def test_the_disturbance_is_first_order_filtered_noise_and_drives_the_load_as_stated():
    pr = dataclasses.replace(pa.DEFAULT, counts_m=0, counts_l=0, substeps=5)
    N = 20000
    rec = pa.simulate_axis(np.zeros(N), pr, seed=11)
    tau = rec.tau_l
    assert np.std(tau) == pytest.approx(pr.sigma_l, rel=0.1)
    c = tau - tau.mean()
    for lag in (1, 2, 4, 8):
        rho = np.dot(c[:-lag], c[lag:]) / np.dot(c, c)
        assert abs(rho - math.exp(-lag * pr.dt / pr.T_d)) < 0.05, lag
    # at rest the motor stays at 0 and the teeth apart (gap 0), so the load is the linear
    # system J_l x'' = -k x - (c + b_l) x' + tau driven by the OU torque; its stationary
    # variance solves A P + P A' + Q = 0 on [x, x', tau]
    assert np.all(rec.theta == 0) and np.all(rec.p == 0)
    A = np.array([[0, 1, 0], [-pr.k / pr.J_l, -(pr.c + pr.b_l) / pr.J_l, 1 / pr.J_l], [0, 0, -1 / pr.T_d]])
    Q = np.diag([0, 0, 2 * pr.sigma_l ** 2 / pr.T_d])
    P = linalg.solve_continuous_lyapunov(A, -Q)
    assert np.var(rec.x) == pytest.approx(P[0, 0], rel=0.25)
    assert np.var(rec.xdot) == pytest.approx(P[1, 1], rel=0.25)


def test_a_record_started_in_motion_keeps_its_velocity_and_play_memory():
    pr = dataclasses.replace(pa.DEFAULT, counts_m=0, counts_l=0, sigma_l=0.0, substeps=20)
    th0, om0, u0 = 0.5, 2.0, 1.0
    init = pa.AxisState(theta=th0, omega=om0, gap=-0.004, x=0.04, xdot=0.5)
    rec = pa.simulate_axis(np.full(100, u0), pr, initial=init)
    assert rec.omega[0] == om0 and rec.xdot[0] == 0.5 and rec.initial.gap == pytest.approx(-0.004, abs=1e-15)
    assert rec.p[0] == pytest.approx(th0 / pr.n + 0.004, abs=1e-15)
    # the motor's response in closed form: theta - u = e^{-s t} (A cos w t + B sin w t)
    wn = math.sqrt(pr.K_p / pr.J_m)
    zeta = (pr.K_d + pr.b_m) / (2 * math.sqrt(pr.K_p * pr.J_m))
    s, w = zeta * wn, wn * math.sqrt(1 - zeta ** 2)
    A0 = th0 - u0
    B0 = (om0 + s * A0) / w

    def theta(t):
        return u0 + np.exp(-s * t) * (A0 * np.cos(w * t) + B0 * np.sin(w * t))

    np.testing.assert_allclose(rec.theta, theta(rec.t), atol=1e-9)
    # the gear stays where its memory put it until the motor has crossed the gap
    # (theta / n - p0 = delta), then it is driven
    t_fine = np.linspace(0, rec.t[-1], 200001)
    crossed = t_fine[np.flatnonzero(theta(t_fine) / pr.n - rec.p[0] > pr.delta)[0]]
    before = rec.t < crossed - 1e-4
    assert before.sum() >= 2 and np.all(rec.p[before] == rec.p[0])
    after = rec.t > crossed + 1e-4
    assert after.sum() > 50 and np.all(rec.p[after] > rec.p[0] + 1e-3)


def test_the_motion_preroll_starts_the_record_moving_with_the_teeth_in_contact():
    pr = dataclasses.replace(pa.DEFAULT, substeps=10)
    pre = pa.motion_preroll(pr)
    rec = pa.simulate_axis(_steps(100, 8), pr, preroll=pre)
    assert rec.initial.omega > 3.0 and abs(rec.initial.xdot) > 0.1
    assert rec.initial.gap == pytest.approx(pr.delta, abs=1e-12)
    assert rec.initial.theta == rec.theta[0] and rec.t[0] == 0.0


def test_the_growing_play_follows_its_law_in_the_physics():
    lin = pa.wear_law(1001, 0.01, 0.5)
    assert lin[0] == 0.01 and lin[-1] == pytest.approx(0.015)
    np.testing.assert_allclose(np.diff(lin), 0.005 / 1000, rtol=1e-9)
    step = pa.wear_law(1000, 0.01, 0.5, kind="step", at=0.5)
    assert np.all(step[:500] == 0.01) and np.all(step[500:] == pytest.approx(0.015))
    # a reversal before the step measures 2 delta0, one after it 2 delta0 (1 + G)
    pr = _overdamped()
    first = np.concatenate([_ramp_hold([0.0, 1.0, 2.0, 1.0]), np.full(800, 1.0)])     # 3800 samples
    second = _ramp_hold([1.0, 0.0, 1.0, 2.0, 1.0])                                     # 3800 samples
    u = np.concatenate([first, second])
    delta = pa.wear_law(u.size, pr.delta, 0.5, kind="step", at=0.5)
    assert np.flatnonzero(np.diff(delta))[0] + 1 == first.size
    rec = pa.simulate_axis(u, pr, delta=delta)
    np.testing.assert_allclose(rec.play_u, 2 * pr.n * delta / pr.g1)
    np.testing.assert_allclose(rec.play_physical, 2 * delta)
    s0 = first.size
    early = rec.y_load[s0 - 1] - rec.y_load[1399]              # 1.0 from above minus 1.0 from below
    late = rec.y_load[-1] - rec.y_load[s0 + 2199]
    assert early == pytest.approx(2 * 0.01, abs=1e-6)
    assert late == pytest.approx(2 * 0.015, abs=1e-6)


def _files(folder):
    return sorted(os.listdir(folder))


def test_the_cli_writes_the_record_and_its_truth(tmp_path):
    out = tmp_path / "rec.csv"
    assert pa.main(["--out", str(out), "--samples", "300", "--seed", "3", "--start", "motion",
                    "--offsets", "1.7,-0.4", "--wear", "0.5", "--substeps", "10"]) == 0
    assert _files(tmp_path) == ["rec.csv", "rec.truth.json"]
    lines = out.read_text().splitlines()
    assert lines[0] == "t,u,y_1,y_2" and len(lines) == 301
    data = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
    np.testing.assert_allclose(np.diff(data[:, 0]), 0.005, rtol=0, atol=1e-12)
    assert data[0, 0] == 0.0
    truth = json.loads((tmp_path / "rec.truth.json").read_text())
    assert truth["play_u"] == pytest.approx(0.2) and truth["play_u_last"] == pytest.approx(0.3)
    assert truth["play_physical"] == pytest.approx(0.02)
    assert truth["columns"] == {"y_1": "motor encoder", "y_2": "load encoder"}
    assert truth["play_y"] == {"y_1": 0.0, "y_2": pytest.approx(0.02)}
    assert truth["offsets"] == {"motor_encoder": 1.7, "load_encoder": -0.4}
    assert truth["initial"]["omega"] > 3.0 and truth["start"] == "motion"
    # the motor column is the motor encoder: integer counts above the offset
    counts = (data[:, 2] - 1.7) / (2 * math.pi / 2 ** 14)
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
    one = tmp_path / "load.csv"
    assert pa.main(["--out", str(one), "--samples", "50", "--outputs", "0,1", "--input", "square-plus-sine",
                    "--substeps", "5"]) == 0
    assert one.read_text().splitlines()[0] == "t,u,y"
    assert json.loads((tmp_path / "load.truth.json").read_text())["play_y"] == {"y": pytest.approx(0.02)}


def test_the_cli_reads_u_from_a_file(tmp_path):
    src = tmp_path / "u.csv"
    src.write_text("k,u\n" + "".join(f"{k},{0.5 * (k // 20 % 2)}\n" for k in range(60)))
    out = tmp_path / "r.csv"
    assert pa.main(["--out", str(out), "--samples", "60", "--input", str(src), "--substeps", "5"]) == 0
    u = [float(line.split(",")[1]) for line in out.read_text().splitlines()[1:]]
    assert u == [0.5 * (k // 20 % 2) for k in range(60)]


@pytest.mark.parametrize("args, says", [
    (["--samples", "0"], "--samples"),
    (["--dt", "0"], "--dt"),
    (["--seed", "-1"], "--seed"),
    (["--start", "sideways"], "--start"),
    (["--offsets", "1,2,3"], "--offsets"),
    (["--offsets", "a"], "--offsets"),
    (["--wear", "-0.1"], "--wear"),
    (["--wear", "step:x"], "--wear"),
    (["--outputs", "0,0"], "--outputs"),
    (["--outputs", "1,2"], "--outputs"),
    (["--input", "nonesuch"], "--input"),
    (["--reaction", "2"], "--reaction"),
    (["--substeps", "0"], "--substeps"),
    (["--disturbance", "-1"], "--disturbance"),
    (["--td", "0"], "--td"),
    (["--samples", "many"], "--samples"),
])
def test_a_bad_argument_is_one_line_exit_2_and_no_file(tmp_path, capsys, args, says):
    assert pa.main(["--out", str(tmp_path / "rec.csv")] + args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and says in err, err
    assert _files(tmp_path) == []


def test_a_bad_input_file_names_its_line(tmp_path, capsys):
    src = tmp_path / "u.csv"
    src.write_text("u\n0.1\nabc\n")
    assert pa.main(["--out", str(tmp_path / "rec.csv"), "--samples", "2", "--input", str(src)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "line 3" in err and str(src) in err
    assert _files(tmp_path) == ["u.csv"]


def test_the_script_exits_2_on_a_usage_error(tmp_path):
    res = subprocess.run([sys.executable, SCRIPT, "--out", str(tmp_path / "r.csv"), "--bogus"],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "--bogus" in res.stderr
    assert _files(tmp_path) == []
