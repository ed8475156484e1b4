"""Outputs on both sides (issue 11, item 1): y = [Cy1 x1; C2 x2] + c + e, the L1-side
rows first. Every method against an independent implementation or a mathematical
identity, the offset's invariance, and the model's checks."""

import numpy as np
import pytest

import reference
import sandlash
from conftest import TOL, assert_rows_close, random_system, reference_args, reference_outputs, with_l1_rows
from sandlash.estimators import particle as particle_mod
from test_particle import FIELDS, REFERENCE_TOL, plain_particle_filter

KEYS = ("x", "P", "v", "innovation", "innovation_cov")


def motor_and_load(sc, offset=(0.7, -1.3)):
    """A paper scenario's system with a motor encoder (Cy = C1, it measures o) before
    its load output, and an offset on each."""
    return with_l1_rows(sc.system, sc.system.l1.C, offset=offset)


# ---- the model ----

def test_the_output_matrix_and_its_parts(paper_sim):
    s = motor_and_load(paper_sim)
    assert (s.p, s.p1, s.p2) == (2, 1, 1)
    C1, C2 = paper_sim.system.l1.C[0], paper_sim.system.l2.C[0]
    expected = np.array([[C1[0], C1[1], 0.0, 0.0], [0.0, 0.0, C2[0], C2[1]]])
    np.testing.assert_array_equal(s.C, expected)
    np.testing.assert_array_equal(s.switched_model().C, expected)
    np.testing.assert_array_equal(s.offset, [0.7, -1.3])
    # the paper's case: no L1 rows, a zero offset, C = [0, C2]
    p = paper_sim.system
    assert (p.p, p.p1, p.p2) == (1, 0, 1) and p.l1.Cy.shape == (0, 2)
    np.testing.assert_array_equal(p.offset, [0.0])
    np.testing.assert_array_equal(p.C, [[0.0, 0.0, C2[0], C2[1]]])
    # equality and pickling see Cy and the offset
    assert s != with_l1_rows(paper_sim.system, paper_sim.system.l1.C, offset=(0.7, -1.0))
    assert s != with_l1_rows(paper_sim.system, 2 * paper_sim.system.l1.C, offset=(0.7, -1.3))
    import pickle
    assert pickle.loads(pickle.dumps(s)) == s


def test_bad_shapes_name_the_field(paper_sim):
    s = paper_sim.system
    with pytest.raises(ValueError, match=r"^l1\.Cy must be a p1 x 2 matrix \(rows over the block's 2 states\), "
                                         r"got shape 1x3$"):
        sandlash.LinearSubsystem(s.l1.A, s.l1.B, s.l1.C, name="l1", Cy=[[1.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match=r"^offset must be a number or a vector of 2 \(one value per output\), got shape 3$"):
        with_l1_rows(s, s.l1.C, offset=[0.0, 1.0, 2.0])
    with pytest.raises(ValueError, match=r"^l2\.Cy must be empty"):
        l2 = sandlash.LinearSubsystem(s.l2.A, s.l2.B, s.l2.C, Cy=s.l2.C)
        sandlash.SandwichSystem(s.l1, s.backlash, l2, s.Q, s.R)
    with pytest.raises(ValueError, match=r"^R is 3x3 but the system needs 2x2$"):
        # R covers all p = 2 outputs
        l1 = sandlash.LinearSubsystem(s.l1.A, s.l1.B, s.l1.C, Cy=s.l1.C)
        sandlash.SandwichSystem(l1, s.backlash, s.l2, s.Q, np.eye(3))
    # a scalar offset is the same on every output; zeros of any length are no offset,
    # so that dataclasses.replace with another number of outputs keeps working
    np.testing.assert_array_equal(with_l1_rows(s, s.l1.C, offset=0.5).offset, [0.5, 0.5])
    np.testing.assert_array_equal(with_l1_rows(s, s.l1.C, offset=[0.0]).offset, [0.0, 0.0])
    import dataclasses
    two = dataclasses.replace(s, l1=sandlash.LinearSubsystem(s.l1.A, s.l1.B, s.l1.C, Cy=s.l1.C), R=np.eye(2))
    assert two.p == 2 and two.offset.shape == (2,)
    with pytest.raises(ValueError, match=r"^l1\.Cy and l2\.C have 5 rows \(outputs\) together, at most 4"):
        with_l1_rows(s, np.ones((4, 2)))


# ---- simulation ----

def test_simulate_matches_the_reference(paper_sim):
    rng = np.random.default_rng(5)
    cases = [motor_and_load(paper_sim)]
    for n1, n2, p1, p2 in ((1, 2, 1, 1), (3, 2, 2, 2), (2, 3, 1, 2)):
        base = random_system(rng, n1, n2, p2)
        cases.append(with_l1_rows(base, rng.normal(size=(p1, n1)), offset=rng.normal(size=p1 + p2)))
    for s in cases:
        u = 2 * np.sin(0.07 * np.arange(300))
        x0 = rng.normal(size=s.n)
        tr = sandlash.simulate(s, u, seed=3, x0=x0)
        ref = reference.simulate(*reference_args(s), u, x0, tr.w, tr.r, **reference_outputs(s))
        for key in ("x", "y", "x_clean", "y_clean", "o", "v"):
            assert_rows_close(getattr(tr, key), ref[key], TOL, key, per_row=False)
        np.testing.assert_array_equal(tr.zone, ref["zone"])


def test_simulate_with_an_offset_is_the_same_record_shifted(paper_xaxis):
    sc = paper_xaxis
    c = np.array([1.7, -0.4])
    with_c, without = motor_and_load(sc, offset=c), motor_and_load(sc, offset=(0.0, 0.0))
    a = sandlash.simulate(with_c, sc.u, seed=9, x0=sc.x0)
    b = sandlash.simulate(without, sc.u, seed=9, x0=sc.x0)
    for key in ("x", "x_clean", "o", "v", "zone", "w", "r"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)
    scale = np.max(np.abs(a.y))
    np.testing.assert_allclose(a.y - c, b.y, rtol=0, atol=4e-16 * scale)
    np.testing.assert_allclose(a.y_clean - c, b.y_clean, rtol=0, atol=4e-16 * scale)
    # the motor encoder measures o (Cy = C1): its clean output is o_clean + c_1
    o_clean = a.x_clean[:, :sc.system.n1] @ sc.system.l1.C[0]
    np.testing.assert_allclose(a.y_clean[:, 0], o_clean + c[0], rtol=0, atol=1e-14 * scale)


# ---- the Kalman filters, against the plain loop ----

@pytest.mark.parametrize("method", sandlash.PAPER_METHODS)
def test_kalman_filters_match_the_reference(paper_sim, method):
    rng = np.random.default_rng(17)
    cases = [(motor_and_load(paper_sim), paper_sim.u[:300], paper_sim.x0)]
    base = random_system(rng, 2, 2, 1)
    # correlated R between the motor and the load rows
    R = np.array([[0.02, 0.006], [0.006, 0.015]])
    cases.append((with_l1_rows(base, rng.normal(size=(1, 2)), offset=[3.0, -2.0], R=R),
                  2 * np.sin(0.05 * np.arange(300)), np.zeros(4)))
    base = random_system(rng, 3, 2, 2)
    cases.append((with_l1_rows(base, rng.normal(size=(2, 3)), offset=rng.normal(size=4)),
                  2 * np.sin(0.05 * np.arange(300)), np.zeros(5)))
    for s, u, x0 in cases:
        tr = sandlash.simulate(s, u, seed=2, x0=x0)
        y = tr.y.copy()
        y[50:60, 0] = np.nan     # the motor encoder missing
        y[80:85] = np.nan        # everything missing
        P0 = 0.5 * np.eye(s.n)
        est = sandlash.estimate(s, u, y, method, x0=np.zeros(s.n), P0=P0)
        ref = reference.kalman(*reference_args(s), s.Q, s.R, u, y, np.zeros(s.n), P0, method,
                               **reference_outputs(s))
        np.testing.assert_array_equal(est.zone, ref["zone"])
        np.testing.assert_array_equal(est.updated, ref["updated"])
        for key in KEYS:
            assert_rows_close(getattr(est, key), ref[key], TOL, f"{method} {key}",
                              per_row=key in ("P", "innovation_cov"))


def test_the_motor_rows_inform_the_filter(paper_xaxis):
    # not a reference check but the reason for the rows: a fine motor encoder (R_11 =
    # 1e-6, measuring o = x1_1 on the x axis) pins x1_1, which the load output alone
    # leaves to within about 0.015 (measured: 0.0010 against 0.0154 over the record)
    sc = paper_xaxis
    s = with_l1_rows(sc.system, sc.system.l1.C, R=np.diag([1e-6, sc.system.R[0, 0]]))
    tr = sandlash.simulate(s, sc.u, seed=1, x0=sc.x0)
    both = sandlash.estimate(s, tr.u, tr.y, "skf", x0=sc.prior_x0, P0=sc.prior_P0)
    load = sandlash.estimate(sc.system, tr.u, tr.y[:, 1:], "skf", x0=sc.prior_x0, P0=sc.prior_P0)
    err = lambda e: np.sqrt(np.mean((e.x[20:] - tr.x[20:]) ** 2, axis=0))
    assert err(both)[0] < 0.2 * err(load)[0]
    assert (err(both) < err(load)).all()


# ---- the unscented filter ----

def test_ukf_with_motor_rows_equals_the_kalman_filter_on_a_linear_model():
    # m1 = m2 = 1, d = 0, v0 far below every sigma point's o: the backlash never
    # leaves one side, v = o, the model is the kf's linear cascade and the unscented
    # transform is exact, so the ukf's numbers are the kf's, L1 rows and offset included
    rng = np.random.default_rng(8)
    for p1, p2 in ((1, 1), (2, 1), (1, 2)):
        base = random_system(rng, 2, 2, p2, backlash=sandlash.Backlash(1.0, 1.0, 0.0, 0.0, v0=-1e6))
        s = with_l1_rows(base, rng.normal(size=(p1, 2)), offset=rng.normal(size=p1 + p2))
        tr = sandlash.simulate(s, 3 * np.sin(0.05 * np.arange(400)), seed=p1)
        y = tr.y.copy()
        y[30:40, 0] = np.nan
        a = sandlash.estimate(s, tr.u, y, "ukf", x0=np.zeros(4), P0=0.5)
        b = sandlash.estimate(s, tr.u, y, "kf", x0=np.zeros(4), P0=0.5)
        for key in ("x", "innovation"):
            assert_rows_close(getattr(a, key), getattr(b, key), TOL, key, per_row=False)
        for key in ("P", "innovation_cov"):
            assert_rows_close(getattr(a, key), getattr(b, key), TOL, key, per_row=True)


# ---- the particle filters ----

@pytest.mark.parametrize("method", particle_mod.PARTICLE_METHODS)
def test_particle_filters_match_the_plain_implementation(paper_sim, method):
    rng = np.random.default_rng(31)
    cases = [(motor_and_load(paper_sim), paper_sim.u[:40], paper_sim.prior_x0, paper_sim.prior_P0, 1)]
    base = random_system(rng, 2, 2, 1)
    R = np.array([[0.02, 0.006], [0.006, 0.015]])  # correlated motor and load noise
    cases.append((with_l1_rows(base, rng.normal(size=(1, 2)), offset=[2.0, -1.0], R=R),
                  2 * np.sin(0.1 * np.arange(40)), rng.normal(size=4), 0.3 * np.eye(4), 2))
    for system, u, x0, P0, seed in cases:
        tr = sandlash.simulate(system, u, seed=seed)
        y = tr.y.copy()
        y[7] = np.nan
        y[::4, 0] = np.nan
        e = sandlash.estimate(system, u, y, method, x0=x0, P0=P0, particles=25, seed=seed, ess_threshold=0.8)
        mean, L0, LQ = particle_mod.core_arguments(system, x0, P0, 1.0)
        ref = plain_particle_filter(system, method, u, y, mean, L0, LQ, 25, seed, 0.8)
        np.testing.assert_array_equal(e.zone, ref["zone"])
        np.testing.assert_array_equal(e.updated, ref["updated"])
        for f in ("x", "P", "v", "innovation", "innovation_cov", "ess"):
            np.testing.assert_allclose(getattr(e, f), ref[f], rtol=REFERENCE_TOL, atol=REFERENCE_TOL, err_msg=f)


def test_rbpf_weights_use_the_motor_rows():
    # Only the motor encoder is observed (the load's output missing throughout): the
    # rbpf's Kalman part on x2 then gets no measurement, and everything it learns
    # comes through the particles' weights N(y_1; Cy1 x1 + c_1, R_11). With the
    # backlash never leaving one side the exact posterior is the kf's: the rbpf with a
    # few hundred particles comes close to it, and a filter that ignored the motor
    # rows would stay at the prediction (checked: its x1 error is several times larger)
    rng = np.random.default_rng(12)
    base = random_system(rng, 2, 2, 1, backlash=sandlash.Backlash(1.0, 1.0, 0.0, 0.0, v0=-100.0))
    s = with_l1_rows(base, rng.normal(size=(1, 2)), offset=[0.4, -0.2])
    tr = sandlash.simulate(s, 3 * np.sin(0.05 * np.arange(300)), seed=12)
    y = tr.y.copy()
    y[:, 1] = np.nan
    x0, P0 = np.zeros(4), 0.5 * np.eye(4)
    kf = sandlash.estimate(s, tr.u, y, "kf", x0=x0, P0=P0)
    rb = sandlash.estimate(s, tr.u, y, "rbpf", x0=x0, P0=P0, particles=400, seed=3)
    blind = sandlash.estimate(s, tr.u, np.full_like(y, np.nan), "kf", x0=x0, P0=P0)
    scale = np.mean(kf.std[:, :2])
    assert np.mean(np.abs(rb.x[:, :2] - kf.x[:, :2])) < 0.2 * scale
    assert np.mean(np.abs(rb.std[:, :2] - kf.std[:, :2])) < 0.1 * scale
    # the motor rows carry information: without them the estimate is far off
    assert np.mean(np.abs(blind.x[:, :2] - kf.x[:, :2])) > 3 * np.mean(np.abs(rb.x[:, :2] - kf.x[:, :2]))
    assert rb.updated[1:].all()


def test_rbpf_matches_the_kalman_filter_with_both_encoders():
    rng = np.random.default_rng(11)
    base = random_system(rng, 2, 2, 1, backlash=sandlash.Backlash(1.0, 1.0, 0.0, 0.0, v0=-100.0))
    s = with_l1_rows(base, rng.normal(size=(1, 2)), offset=[1.0, 2.0])
    tr = sandlash.simulate(s, 3 * np.sin(0.05 * np.arange(300)), seed=11)
    x0, P0 = np.zeros(4), 0.5 * np.eye(4)
    kf = sandlash.estimate(s, tr.u, tr.y, "kf", x0=x0, P0=P0)
    rb = sandlash.estimate(s, tr.u, tr.y, "rbpf", x0=x0, P0=P0, particles=300, seed=11)
    scale = np.mean(kf.std)
    assert np.mean(np.abs(rb.x - kf.x)) < 0.2 * scale
    assert np.mean(np.abs(rb.std - kf.std)) < 0.1 * scale
    assert np.mean(np.abs(rb.innovation_cov[1:] / kf.innovation_cov[1:] - 1)) < 0.08


# ---- the offset: (system with c, y) is (system without, y - c) for every method ----

ALL = ("mkf", "skf", "kf", "ukf", "pf", "rbpf")


def _close(a, b, what):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert np.array_equal(np.isnan(a), np.isnan(b)), what
    scale = max(1.0, float(np.nanmax(np.abs(b))))
    np.testing.assert_allclose(np.nan_to_num(a), np.nan_to_num(b), rtol=0, atol=1e-12 * scale, err_msg=what)


def test_every_method_sees_y_minus_the_offset(paper_xaxis):
    sc = paper_xaxis
    c = np.array([1.7, -0.9])
    with_c, without = motor_and_load(sc, offset=c), motor_and_load(sc, offset=(0.0, 0.0))
    tr = sandlash.simulate(with_c, sc.u[:400], seed=4, x0=sc.x0)
    y = tr.y.copy()
    y[100:110, 1] = np.nan
    kw = dict(x0=sc.prior_x0, P0=sc.prior_P0)
    for m in ALL:
        extra = dict(particles=100, seed=2) if m in ("pf", "rbpf") else {}
        a = sandlash.estimate(with_c, tr.u, y, m, **kw, **extra)
        b = sandlash.estimate(without, tr.u, y - c, m, **kw, **extra)
        for key in ("x", "P", "zone", "v", "innovation", "innovation_cov"):
            _close(getattr(a, key), getattr(b, key), f"{m} {key}")
        if m in ("mkf", "skf", "kf"):
            sa, sb = sandlash.rts(with_c, tr.u, a), sandlash.rts(without, tr.u, b)
            _close(sa.x, sb.x, f"{m}+rts x")
        if m in ("pf", "rbpf"):
            fa = sandlash.fixed_lag(with_c, tr.u, y, m, 5, **kw, particles=50, seed=1)
            fb = sandlash.fixed_lag(without, tr.u, y - c, m, 5, **kw, particles=50, seed=1)
            _close(fa.x, fb.x, f"{m}+fixed_lag x")
    ta = sandlash.track(with_c, tr.u, y, x0=sc.prior_x0)
    tb = sandlash.track(without, tr.u, y - c, x0=sc.prior_x0)
    for key in ("d1", "d2", "gap", "gap_std", "x", "P"):
        _close(getattr(ta, key), getattr(tb, key), f"track {key}")
    # streaming, a step at a time
    f = sandlash.StreamingFilter(with_c, "skf", x0=sc.prior_x0, P0=sc.prior_P0)
    g = sandlash.StreamingFilter(without, "skf", x0=sc.prior_x0, P0=sc.prior_P0)
    for k in range(50):
        _close(f.step(tr.u[k], y[k + 1]).x, g.step(tr.u[k], y[k + 1] - c).x, "stream x")


# ---- the system file ----

MOTOR_LOAD_TOML = """\
dt = 0.02

[l1]
A = [[0.0, 1.0], [0.4084, 0.0943]]
B = [0.1589, 0.2581]
C = [1.0, 0.0]
Cy = [1.0, 0.0]

[backlash]
m1 = 1.0
m2 = 0.9895
d1 = 0.1119
d2 = 0.1486

[l2]
A = [[0.0, 1.0], [0.4981, 0.4771]]
B = [1.0, 0.63]
C = [[1.0, 0.0]]

[output]
offset = [1.7, -0.5]

[noise]
Q = 0.0001
R = [0.0001, 0.001]
"""


def test_a_hand_written_system_file_with_motor_rows_and_an_offset(tmp_path):
    from sandlash import io

    path = tmp_path / "axis.toml"
    path.write_text(MOTOR_LOAD_TOML)
    sc = io.load_scenario(path)
    s = sc.system
    assert (s.p, s.p1, s.p2) == (2, 1, 1)
    np.testing.assert_array_equal(s.l1.Cy, [[1.0, 0.0]])
    np.testing.assert_array_equal(s.offset, [1.7, -0.5])
    np.testing.assert_array_equal(s.R, np.diag([1e-4, 1e-3]))
    np.testing.assert_array_equal(s.C, [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
    # written back and read again: the same system, Cy and offset included
    again = tmp_path / "again.toml"
    io.write_scenario(again, sc)
    assert io.load_scenario(again).system == s
    text = again.read_text()
    assert "Cy = [[1.0, 0.0]]" in text and "[output]\noffset = [1.7, -0.5]" in text
    # the example file is this system with the paper's prior, initial state and input
    from pathlib import Path

    ex = io.load_scenario(Path(__file__).parent.parent / "examples" / "systems" / "xaxis-motor-load.toml")
    assert ex.system == s


def test_a_file_without_the_new_keys_is_written_as_before(paper_sim):
    from sandlash import io

    text = io.scenario_to_toml(paper_sim)
    assert "Cy" not in text and "[output]" not in text


@pytest.mark.parametrize("edit, message", [
    (("Cy = [1.0, 0.0]", "Cy = [1.0, 0.0, 0.0]"),
     "axis.toml: l1.Cy must be a p1 x 2 matrix (rows over the block's 2 states), got shape 1x3"),
    (("offset = [1.7, -0.5]", "offset = [1.7, -0.5, 0.0]"),
     "axis.toml: output.offset has 3 entries but the system has p = 2 outputs (1 over l1.Cy, 1 over l2.C); "
     "expected a number or a vector of 2"),
    (("offset = [1.7, -0.5]", "offset = [[1.7, -0.5]]"), "axis.toml: output.offset is a 1x2 matrix"),
    (("offset = [1.7, -0.5]", 'offset = "zero"'), "axis.toml: output.offset must be a number, got the string"),
    (("offset = [1.7, -0.5]", "zero = 1.0"), "axis.toml: unknown key 'output.zero' (expected one of offset)"),
    (("R = [0.0001, 0.001]", "R = [0.0001, 0.001, 0.01]"), "axis.toml: noise.R has 3 diagonal entries but the system "
                                                             "needs 2"),
    (("[l2]\n", "[l2]\nCy = [1.0, 0.0]\n"), "axis.toml: unknown key 'l2.Cy' (expected one of A, B, C, continuous)"),
])
def test_bad_output_keys_name_the_key(tmp_path, edit, message):
    from sandlash import io

    old, new = edit
    assert old in MOTOR_LOAD_TOML
    path = tmp_path / "axis.toml"
    path.write_text(MOTOR_LOAD_TOML.replace(old, new, 1))
    with pytest.raises(io.InputError) as info:
        io.load_scenario(path)
    text = str(info.value)
    assert "\n" not in text and text.startswith(str(path)), text
    assert message in text, text


# ---- the command line ----

def test_cli_simulates_and_estimates_a_motor_and_load_axis(tmp_path, capsys):
    from pathlib import Path

    from sandlash import io
    from sandlash.cli import main

    system_file = Path(__file__).parent.parent / "examples" / "systems" / "xaxis-motor-load.toml"
    sim, est = tmp_path / "sim.csv", tmp_path / "est.csv"
    assert main(["simulate", str(system_file), "--seed", "2", "--out", str(sim)]) == 0
    header, cols = io.read_csv(sim)
    assert header[:5] == ["k", "t", "u", "y_1", "y_2"]
    sc = io.load_scenario(system_file)
    data = io.read_data(sim, sc.system)
    # the streamed simulation is the one-shot one, bit for bit
    traj = sandlash.simulate(sc.system, sc.u, seed=2, x0=sc.x0)
    np.testing.assert_array_equal(data.y, traj.y)
    np.testing.assert_array_equal(data.x, traj.x)
    # y_1 is the motor encoder: o + 1.7 + r_1 (R_11 = 1e-4: |r_1| < 6 sigma = 0.06)
    o = np.array([float(v) for v in cols["o"]])
    assert np.max(np.abs(data.y[:, 0] - o - 1.7)) < 0.06
    # y_2 the load: x2_1 - 0.5 + r_2 (R_22 = 1e-3)
    assert np.max(np.abs(data.y[:, 1] - data.x[:, 2] + 0.5)) < 6 * np.sqrt(1e-3)
    for method in ("skf", "ukf"):
        assert main(["estimate", str(system_file), "--data", str(sim), "--method", method, "--out", str(est)]) == 0
        api = sandlash.estimate(sc.system, data.u, data.y, method, x0=sc.prior_x0, P0=sc.prior_P0)
        _, ecols = io.read_csv(est)
        for i, name in enumerate(["xhat1_1", "xhat1_2", "xhat2_1", "xhat2_2"]):
            np.testing.assert_array_equal([float(v) for v in ecols[name]], api.x[:, i])
    capsys.readouterr()
    # a record with only y (one column) for this two-output system is refused, one line
    bad = tmp_path / "bad.csv"
    bad.write_text("u,y\n0.0,1.0\n0.1,1.1\n")
    assert main(["estimate", str(system_file), "--data", str(bad), "--method", "skf", "--out", str(est)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "y_1 .. y_2" in err, err


# ---- checkpoints, pickling, compare ----

@pytest.mark.parametrize("method", ("skf", "ukf", "rbpf"))
def test_a_checkpoint_keeps_the_motor_rows_and_the_offset(paper_xaxis, method):
    import copy
    import pickle

    sc = paper_xaxis
    s = motor_and_load(sc)
    tr = sandlash.simulate(s, sc.u[:120], seed=6, x0=sc.x0)
    kw = dict(particles=40, seed=3) if method == "rbpf" else {}
    f = sandlash.StreamingFilter(s, method, x0=sc.prior_x0, P0=sc.prior_P0, **kw)
    f.run(tr.u[:59], tr.y[1:60])
    data = f.checkpoint()
    g = sandlash.StreamingFilter.from_checkpoint(data, s)
    a, b = f.run(tr.u[59:119], tr.y[60:120]), g.run(tr.u[59:119], tr.y[60:120])
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.P, b.P)
    # a checkpoint is for its model: another offset, or no motor rows, is refused by name
    with pytest.raises(ValueError, match="output offset"):
        sandlash.StreamingFilter.from_checkpoint(data, motor_and_load(sc, offset=(0.7, -1.0)))
    with pytest.raises(ValueError, match="Cy1"):
        sandlash.StreamingFilter.from_checkpoint(data, with_l1_rows(sc.system, [[0.5, 0.0]], offset=(0.7, -1.3)))
    # the core model pickles with its rows and offset
    cm = pickle.loads(pickle.dumps(s.core_model))
    np.testing.assert_array_equal(cm.switched().C, s.C)
    assert copy.deepcopy(s) == s


def test_compare_runs_on_a_motor_and_load_axis(tmp_path, capsys):
    from sandlash import io
    from sandlash.cli import main

    path = tmp_path / "axis.toml"
    # a short record: the paper's x axis input for 300 samples
    path.write_text(MOTOR_LOAD_TOML.replace("dt = 0.02\n", "dt = 0.02\nsteps = 300\n") + """
[input]
kind = "square-plus-sine"
""")
    out = tmp_path / "cmp"
    assert main(["compare", str(path), "--methods", "skf,kf", "--reference", "ukf", "--runs", "2",
                 "--workers", "1", "--out", str(out)]) == 0
    capsys.readouterr()
    header, cols = io.read_csv(out / "compare.csv")
    assert "skf" in cols[header[0]] and "ukf" in cols[header[0]]
    # the innovations are two-dimensional: a consistent filter's mean NIS is near p = 2
    nis = [h for h in header if "nis" in h.lower()]
    assert nis, header
    row = cols[header[0]].index("ukf")
    assert 1.0 < float(cols[nis[0]][row]) < 4.0
