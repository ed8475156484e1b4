"""Online backlash tracking (sandlash.track): the issue's wear criterion, an
independent numpy implementation of the augmented unscented tracker, the reduction to
the ukf, simulate_wear against simulate and against the backlash of tests/reference.py,
input checks, and the `sandlash track` command end to end."""

import dataclasses

import numpy as np
import pytest

import reference
import sandlash
from conftest import TOL, assert_rows_close, reference_args
from sandlash import io
from sandlash.cli import main
from sandlash.track import M2_FLOOR, first_alarm, simulate_wear, track

# The wear scenario (examples/track_wear.py measures it over ten seeds).
N_WEAR = 20000
D2 = 0.1486
START = (0.1119, 0.1486)


def _xaxis(Q, R):
    return dataclasses.replace(sandlash.scenarios.paper_xaxis().system, Q=Q, R=R)


@pytest.fixture(scope="module")
def wear():
    system = _xaxis(1e-5, 1e-4)
    u = sandlash.scenarios.XAXIS_INPUT.generate(N_WEAR)
    d1 = np.linspace(0.11, 0.20, N_WEAR)
    return system, u, d1


@pytest.mark.parametrize("seed", [0, 1])
def test_a_growing_d1_is_followed_within_10_percent_and_the_alarm_is_not_early(wear, paper_xaxis, seed):
    system, u, d1 = wear
    tr = simulate_wear(system, u, d1=d1, d2=D2, seed=seed, x0=paper_xaxis.x0)
    res = track(system, tr.u, tr.y, x0=paper_xaxis.prior_x0, P0=paper_xaxis.prior_P0, d0=START)
    err = np.abs(res.d1 - d1) / d1
    outside = np.flatnonzero(err > 0.10)
    settled = int(outside[-1]) + 1 if outside.size else 0
    # within 10 % of the true d1 at every step after a lag under 1000 steps
    assert settled < 1000 and err[1000:].max() < 0.10
    # the gap crosses 0.30 when d1 = 0.30 - 0.1486: at k = 9200 of 20000
    true_gap = d1 + D2
    cross = int(np.argmax(true_gap > 0.30))
    assert cross == 9200
    alarm = first_alarm(res, 0.30)
    assert alarm is not None and alarm >= cross
    # d2 did not move, and the tracker says so
    assert np.abs(res.d2 - D2)[1000:].max() < 0.01
    assert res.tracked == ("d1", "d2") and np.all(res.m2 == system.backlash.m2) and np.all(res.m2_std == 0)


# ---- an independent, deliberately plain implementation of the tracker ----

def _psd_sqrt(P, rtol=1e-13):
    """Lower-triangular S with S S' = P for a PSD P: Cholesky with a column set to zero
    where its pivot is numerically zero (the augmented P is singular at k = 0)."""
    L = P.shape[0]
    S = np.zeros((L, L))
    tol = rtol * np.max(np.abs(np.diag(P)))
    for j in range(L):
        d = P[j, j] - S[j, :j] @ S[j, :j]
        if d > tol:
            S[j, j] = np.sqrt(d)
            for i in range(j + 1, L):
                S[i, j] = (P[i, j] - S[i, :j] @ S[j, :j]) / S[j, j]
    return S


def reference_track(system, u, y, x0, P0, theta0, theta_var0, q_theta, tracked):
    """The unscented tracker over z = [x; v(k-1); o(k-1); theta_tracked]: 2L sigma
    points z ± sqrt(L) S e_j (weights 1/2L), each running the play operator with its
    own (clipped) parameters, random walk on theta, linear update in the standard form
    P = P- - K S K'. Returns x, P, theta (N x 3), theta_cov (N x 3 x 3), zone."""
    A11, B11, C1 = system.l1.A, system.l1.B, system.l1.C[0]
    A22, B22, C2 = system.l2.A, system.l2.B, system.l2.C
    b = system.backlash
    n1, n, p = system.n1, system.n, system.p
    nt = len(tracked)
    L = n + 2 + nt
    C = np.zeros((p, L))
    C[:, n1:n] = C2
    z = np.concatenate([x0, [b.v0, C1 @ x0[:n1]], np.asarray(theta0)[tracked]])
    P = np.zeros((L, L))
    P[:n, :n] = P0
    P[n + 1, :n] = C1 @ P0[:n1, :]
    P[:n, n + 1] = P[n + 1, :n]
    P[n + 1, n + 1] = C1 @ P0[:n1, :n1] @ C1
    P[n + 2:, n + 2:] = np.diag(np.asarray(theta_var0)[tracked])
    Qz = np.zeros((L, L))
    Qz[:n, :n] = system.Q
    Qz[n + 2:, n + 2:] = np.diag(np.asarray(q_theta)[tracked])

    def params(pt):
        th = list(theta0)
        for j, i in enumerate(tracked):
            th[i] = max(pt[n + 2 + j], 0.0) if i < 2 else max(pt[n + 2 + j], M2_FLOOR * b.m1)
        return th  # d1, d2, m2

    def run_backlash(pt, first):
        # a sigma point runs the play operator; the zone reported is the backlash's
        # (paper-notes §2) at the mean
        d1, d2, m2 = params(pt)
        o = C1 @ pt[:n1]
        o_prev = o if first else pt[n + 1]
        _, zone = reference.backlash_step(o, o_prev, pt[n], b.m1, m2, d1, d2)
        return o, reference.backlash_play(o, pt[n], b.m1, m2, d1, d2), zone

    N = len(u)
    out_x, out_P, out_th, out_thc, out_zone = [], [], [], [], []
    first = True
    for k in range(N):
        S = _psd_sqrt(P)
        pts = [z + np.sqrt(L) * S[:, j] for j in range(L)] + [z - np.sqrt(L) * S[:, j] for j in range(L)]
        out_x.append(z[:n].copy())
        out_P.append(P[:n, :n].copy())
        th = np.array(theta0, dtype=float)
        thc = np.zeros((3, 3))
        for a, i in enumerate(tracked):
            th[i] = z[n + 2 + a]
            for bb, j in enumerate(tracked):
                thc[i, j] = P[n + 2 + a, n + 2 + bb]
        out_th.append(th)
        out_thc.append(thc)
        out_zone.append(run_backlash(z, first)[2])
        if k == N - 1:
            break
        # predict every sigma point through the system of paper-notes §4
        pred = []
        for pt in pts:
            o, v, _ = run_backlash(pt, first)
            x1, x2 = pt[:n1], pt[n1:n]
            pred.append(np.concatenate([A11 @ x1 + B11 * u[k], A22 @ x2 + B22 * v, [v, o], pt[n + 2:]]))
        pred = np.array(pred)
        zbar = pred.mean(axis=0)
        dev = pred - zbar
        Pp = dev.T @ dev / (2 * L) + Qz
        yk = y[k + 1]
        if np.isnan(yk).all():
            z, P = zbar, Pp
        else:
            Sy = C @ Pp @ C.T + system.R
            K = Pp @ C.T @ np.linalg.inv(Sy)
            z = zbar + K @ (yk - C @ zbar)
            P = Pp - K @ Sy @ K.T
            P = 0.5 * (P + P.T)
        first = False
    return (np.array(out_x), np.array(out_P), np.array(out_th), np.array(out_thc), np.array(out_zone))


@pytest.mark.parametrize("case", ["d1_d2", "d1_d2_m2", "clipped"])
def test_the_core_equals_an_independent_numpy_tracker(paper_xaxis, case):
    system = _xaxis(1e-4, 1e-3)
    N = 400
    u = sandlash.scenarios.XAXIS_INPUT.generate(N)
    tr = simulate_wear(system, u, d1=np.linspace(0.11, 0.16, N), seed=3, x0=paper_xaxis.x0)
    y = tr.y.copy()
    y[150:160] = np.nan
    x0, P0 = np.zeros(4), 0.1 * np.eye(4)
    drift, sd0 = (1e-3, 2e-3, 1e-3), (0.02, 0.01, 0.03)
    theta0 = [0.13, 0.12, 0.95]
    track_m2 = case != "d1_d2"
    if case == "clipped":
        # sigma points of d2 and m2 below 0 (spread sqrt(9) std): the backlash runs
        # them at d2 = 0 and m2 = M2_FLOOR m1
        theta0, sd0 = [0.13, 0.01, 0.05], (0.02, 0.05, 0.05)
    count = 3 if track_m2 else 2
    res = track(system, tr.u, y, drift=drift[:count], d_std0=sd0[:count], track_m2=track_m2, x0=x0, P0=P0,
                d0=theta0[:2], m2_0=theta0[2])
    tracked = list(range(count))
    x, P, th, thc, zone = reference_track(system, tr.u, y, x0, P0, theta0, np.square(sd0), np.square(drift), tracked)
    assert_rows_close(res.x, x, TOL, "x", per_row=False)
    assert_rows_close(res.P, P, TOL, "P", per_row=True)
    assert_rows_close(np.column_stack([res.d1, res.d2, res.m2]), th, TOL, "theta", per_row=False)
    assert_rows_close(res.theta_cov, thc, TOL, "theta_cov", per_row=True)
    np.testing.assert_array_equal(res.zone, zone)
    # the gap and its std follow from the covariance
    assert_rows_close(res.gap, th[:, 0] + th[:, 1], TOL, "gap", per_row=False)
    np.testing.assert_allclose(res.gap_std, np.sqrt(thc[:, 0, 0] + thc[:, 1, 1] + 2 * thc[:, 0, 1]), rtol=1e-8)
    # and something was learnt: the parameters moved off their start
    assert abs(res.d1[-1] - theta0[0]) > 1e-3


def test_with_nothing_to_track_it_is_the_ukf(paper_xaxis):
    # zero prior std and zero drift: d1, d2 are known constants, and the tracker must
    # give the ukf's numbers exactly (prior clipping included)
    sc = paper_xaxis
    tr = sandlash.simulate(sc.system, sc.u[:600], seed=2, x0=sc.x0)
    res = track(sc.system, tr.u, tr.y, drift=0.0, d_std0=0.0, x0=sc.prior_x0, P0=sc.prior_P0)
    est = sandlash.estimate(sc.system, tr.u, tr.y, "ukf", x0=sc.prior_x0, P0=sc.prior_P0)
    assert res.tracked == ()
    for key in ("x", "P", "zone", "v", "updated", "innovation", "innovation_cov"):
        np.testing.assert_array_equal(getattr(res, key), getattr(est, key), err_msg=key)
    assert np.all(res.d1 == sc.system.backlash.d1) and np.all(res.gap_std == 0)


def test_first_alarm_is_the_first_lower_bound_above_the_width(paper_xaxis):
    sc = paper_xaxis
    tr = sandlash.simulate(sc.system, sc.u[:8], seed=0, x0=sc.x0)
    res = track(sc.system, tr.u, tr.y)
    gap = np.array([0.20, 0.31, 0.33, 0.36, 0.40, 0.29, 0.45, 0.50])
    std = np.array([0.01, 0.01, 0.02, 0.02, 0.01, 0.00, 0.10, 0.01])
    made = dataclasses.replace(res, gap=gap, gap_std=std)
    # bounds at 2 sigma: 0.18 0.29 0.29 0.32 0.38 0.29 0.25 0.48 -> first above 0.30 at 3
    assert first_alarm(made, 0.30) == 3
    # at 0 sigma the estimate itself: 0.31 > 0.30 at 1
    assert first_alarm(made, 0.30, sigmas=0) == 1
    assert first_alarm(made, 0.60) is None
    with pytest.raises(ValueError, match="width is nan, expected a finite number"):
        first_alarm(made, float("nan"))
    with pytest.raises(ValueError, match="sigmas is -1.0, expected >= 0"):
        first_alarm(made, 0.3, sigmas=-1)
    with pytest.raises(ValueError, match="result must be a sandlash.track.Track"):
        first_alarm(tr, 0.3)


# ---- simulate_wear ----

def test_simulate_wear_with_constant_d_is_simulate(paper_xaxis):
    sc = paper_xaxis
    u = sc.u[:700]
    x0 = np.array([0.1, -0.2, 0.05, 0.0])
    for system in (sc.system, dataclasses.replace(sc.system, Q=0.0, R=1e-12)):
        a = simulate_wear(system, u, seed=7, x0=x0)
        b = sandlash.simulate(system, u, seed=7, x0=x0)
        # the clean trajectory (w = r = 0), and with the same noise the noisy one
        for key in ("x_clean", "y_clean", "x", "y", "o", "v", "w", "r", "t", "u"):
            np.testing.assert_allclose(getattr(a, key), getattr(b, key), rtol=0, atol=1e-12, err_msg=key)
            # both run the one simulation loop of the core: equal bit for bit, as documented
            np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)
        np.testing.assert_array_equal(a.zone, b.zone)
        assert a.zone.dtype == b.zone.dtype and isinstance(a, sandlash.Trajectory)


@pytest.mark.parametrize("name", ["paper-sim", "paper-xaxis"])
def test_simulate_wear_equals_the_plain_loop_of_the_reference(name):
    # the core's recursion with per-step half-widths against tests/reference.py's loop
    # (the one simulate_wear ran in Python), with the same noise, noisy and clean twin
    sc = sandlash.scenarios.get(name)
    N = 1500
    u = sc.u[:N] if sc.u.shape[0] >= N else np.resize(sc.u, N)
    b = sc.system.backlash
    d1 = np.linspace(b.d1, 3 * b.d1 + 0.05, N)
    d2 = b.d2 * (1 + 0.5 * np.sin(np.arange(N) / 40))
    tr = simulate_wear(sc.system, u, d1=d1, d2=d2, seed=4, x0=sc.x0)
    ref = reference.simulate_wear(*reference_args(sc.system)[:8], d1, d2, b.v0, u, sc.x0, tr.w, tr.r)
    for key in ("x", "y", "x_clean", "y_clean", "o", "v"):
        assert_rows_close(getattr(tr, key), ref[key], TOL, key, per_row=False)
    np.testing.assert_array_equal(tr.zone, ref["zone"])


def test_simulate_wear_runs_the_backlash_with_the_half_widths_of_each_step(paper_xaxis):
    sc = paper_xaxis
    N = 2000
    u = sandlash.scenarios.XAXIS_INPUT.generate(N)
    d1 = np.linspace(0.0, 0.4, N)
    d2 = 0.3 + 0.1 * np.sin(np.arange(N) / 50)
    tr = simulate_wear(sc.system, u, d1=d1, d2=d2, seed=1)
    b = sc.system.backlash
    # the backlash of tests/reference.py, step by step with d1[k], d2[k] on the noisy o
    v_prev, o_prev = b.v0, tr.o[0]
    for k in range(N):
        v, zone = reference.backlash_step(tr.o[k], o_prev, v_prev, b.m1, b.m2, d1[k], d2[k])
        assert (v, zone) == (tr.v[k], tr.zone[k]), f"step {k}"
        v_prev, o_prev = v, tr.o[k]
    # and the linear blocks around it: o = C1 x1, y = C2 x2 + r, x(k+1) from x(k), u, v, w
    s = sc.system
    np.testing.assert_allclose(tr.o, tr.x[:, :2] @ s.l1.C[0], atol=1e-14)
    np.testing.assert_allclose(tr.y, tr.x[:, 2:] @ s.l2.C.T + tr.r, atol=1e-14)
    x1n = tr.x[:-1, :2] @ s.l1.A.T + np.outer(u[:-1], s.l1.B) + tr.w[:-1, :2]
    x2n = tr.x[:-1, 2:] @ s.l2.A.T + np.outer(tr.v[:-1], s.l2.B) + tr.w[:-1, 2:]
    np.testing.assert_allclose(tr.x[1:], np.hstack([x1n, x2n]), atol=1e-12)
    assert len(np.unique(tr.zone)) == 3


# ---- input checks ----

@pytest.mark.parametrize("kwargs, match", [
    ({"drift": -1e-4}, r"drift\[0\] \(d1\) is -0.0001, expected >= 0"),
    ({"drift": (1e-4, float("nan"))}, r"drift\[1\] \(d2\) is nan, expected a finite number"),
    ({"drift": (1e-4, 1e-4, 1e-4)}, r"drift must be a number or 2 numbers \(d1, d2\), got shape \(3,\)"),
    ({"drift": "abc"}, "drift must be a number or 2 numbers"),
    ({"d_std0": (0.1,)}, r"d_std0 must be a number or 2 numbers \(d1, d2\), got shape \(1,\)"),
    ({"d_std0": (0.1, 0.1, 0.1), "track_m2": True, "drift": (1e-4, 1e-4)},
     r"drift must be a number or 3 numbers \(d1, d2, m2\)"),
    ({"d0": (0.1, -0.1)}, r"d0\[1\] \(d2\) is -0.1, expected a finite number >= 0"),
    ({"d0": (0.1,)}, r"d0 must be two numbers \(d1, d2\), got shape \(1,\)"),
    ({"m2_0": 0.0}, "m2_0 is 0.0, expected > 0"),
    ({"m2_0": float("inf")}, "m2_0 is inf, expected a finite number"),
    ({"track_m2": "yes"}, "track_m2 must be True or False"),
    ({"prior_var_cap": 0.0}, "prior_var_cap must be a finite number > 0"),
    ({"x0": [0.0, 0.0]}, r"x0 must have 4 entries"),
])
def test_track_refuses_bad_arguments(paper_xaxis, kwargs, match):
    sc = paper_xaxis
    u, y = sc.u[:50], np.zeros(50)
    with pytest.raises(ValueError, match=match):
        track(sc.system, u, y, **kwargs)


def test_track_refuses_bad_data(paper_xaxis):
    sc = paper_xaxis
    u, y = sc.u[:50].copy(), np.zeros(50)
    with pytest.raises(ValueError, match="system must be a sandlash.SandwichSystem"):
        track(sc, u, y)
    with pytest.raises(ValueError, match="y has 49 rows but u has 50 samples"):
        track(sc.system, u, y[:49])
    u[7] = np.nan
    with pytest.raises(ValueError, match=r"u\[7\] is nan, expected a finite number"):
        track(sc.system, u, y)
    y[3] = np.inf
    with pytest.raises(ValueError, match=r"y\[3, 0\] is inf"):
        track(sc.system, sc.u[:50], y)


@pytest.mark.parametrize("kwargs, match", [
    ({"d1": np.zeros(10)}, r"d1 must be a number or an array of length N = 50 \(one per step\), got shape \(10,\)"),
    ({"d2": -0.1}, r"d2\[0\] is -0.1, expected a finite number >= 0"),
    ({"d1": np.r_[np.zeros(20), np.nan, np.zeros(29)]}, r"d1\[20\] is nan, expected a finite number"),
    ({"d1": "wide"}, "d1 must be a number or an array of 50 numbers"),
    ({"x0": np.zeros(3)}, "x0 must have 4 entries"),
])
def test_simulate_wear_refuses_bad_arguments(paper_xaxis, kwargs, match):
    with pytest.raises(ValueError, match=match):
        simulate_wear(paper_xaxis.system, paper_xaxis.u[:50], **kwargs)
    with pytest.raises(ValueError, match="system must be a sandlash.SandwichSystem"):
        simulate_wear(paper_xaxis, paper_xaxis.u[:50])


# ---- the command line ----

@pytest.fixture(scope="module")
def wear_csv(tmp_path_factory, paper_xaxis):
    """A record of paper-xaxis (its own Q, R) with d1 growing 0.11 -> 0.30 over 6000
    steps: the gap crosses 0.35 at step 5987 * (0.35 - 0.2586) / 0.19 = 2880."""
    sc = paper_xaxis
    N = 6000
    u = sandlash.scenarios.XAXIS_INPUT.generate(N)
    tr = simulate_wear(sc.system, u, d1=np.linspace(0.11, 0.30, N), d2=D2, seed=4, x0=sc.x0)
    path = tmp_path_factory.mktemp("track") / "wear.csv"
    io.write_trajectory(path, tr, sc.system)
    return path, tr


def test_cli_track_writes_the_api_numbers_and_the_alarm(tmp_path, capsys, paper_xaxis, wear_csv):
    data, tr = wear_csv
    out, png = tmp_path / "track.csv", tmp_path / "gap.png"
    code = main(["track", "paper-xaxis", "--data", str(data), "--out", str(out), "--plot", str(png),
                 "--alarm", "0.35"])
    stdout = capsys.readouterr().out
    assert code == 4  # the alarm fired (the output complete)
    sc = paper_xaxis
    api = track(sc.system, tr.u, tr.y, x0=sc.prior_x0, P0=sc.prior_P0)
    alarm = first_alarm(api, 0.35)
    assert alarm is not None and alarm > 2880
    header, cols = io.read_csv(out)
    assert header == ["k", "t", "d1", "d1_std", "d2", "d2_std", "gap", "gap_std", "alarm"]
    for name in ("d1", "d1_std", "d2", "d2_std", "gap", "gap_std"):
        np.testing.assert_array_equal(np.array(cols[name], dtype=float), getattr(api, name), err_msg=name)
    np.testing.assert_array_equal(np.array(cols["t"], dtype=float), tr.t)
    flag = np.array(cols["alarm"], dtype=int)
    assert flag[:alarm].sum() == 0 and flag[alarm:].all()
    lines = stdout.strip().splitlines()
    summary = next(line for line in lines if line.startswith("final gap"))
    assert f"{api.gap[-1]:.5f} ± {api.gap_std[-1]:.5f}" in summary
    assert f"at step {alarm}, t = {tr.t[alarm]:g} s" in summary
    assert png.read_bytes()[:4] == b"\x89PNG" and f"wrote {png}" in stdout

    # m2 too, and a width never reached
    code = main(["track", "paper-xaxis", "--data", str(data), "--out", str(out), "--track-m2", "--alarm", "1.0",
                 "--drift", "5e-5"])
    stdout = capsys.readouterr().out
    assert code == 0 and "never exceeded the alarm width 1" in stdout
    header, cols = io.read_csv(out)
    assert header == ["k", "t", "d1", "d1_std", "d2", "d2_std", "m2", "m2_std", "gap", "gap_std", "alarm"]
    assert set(cols["alarm"]) == {"0"}
    api = track(sc.system, tr.u, tr.y, x0=sc.prior_x0, P0=sc.prior_P0, track_m2=True, drift=5e-5)
    np.testing.assert_array_equal(np.array(cols["m2"], dtype=float), api.m2)

    # without --alarm there is no alarm column
    assert main(["track", "paper-xaxis", "--data", str(data), "--out", str(out)]) == 0
    assert "alarm" not in io.read_csv(out)[0]
    assert "gap - 2 std" not in capsys.readouterr().out


@pytest.mark.parametrize("case", ["nan_u", "missing_y", "no_folder", "plot_folder", "bad_drift", "bad_sigmas",
                                  "unknown_system"])
def test_cli_track_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, case):
    good = tmp_path / "good.csv"
    assert main(["simulate", "paper-xaxis", "--steps", "60", "--out", str(good)]) == 0
    capsys.readouterr()
    out = tmp_path / "track.csv"
    data = good
    extra = []
    system = "paper-xaxis"
    if case == "nan_u":
        lines = good.read_text().splitlines()
        col = lines[0].split(",").index("u")
        cells = lines[8].split(",")
        cells[col] = "nan"
        lines[8] = ",".join(cells)
        data = tmp_path / "bad.csv"
        data.write_text("\n".join(lines) + "\n")
        expect = "line 9"
    elif case == "missing_y":
        lines = good.read_text().splitlines()
        keep = [i for i, h in enumerate(lines[0].split(",")) if h != "y"]
        data = tmp_path / "bad.csv"
        data.write_text("\n".join(",".join(l.split(",")[i] for i in keep) for l in lines) + "\n")
        expect = "'y'"
    elif case == "no_folder":
        out = tmp_path / "nowhere" / "track.csv"
        expect = "does not exist"
    elif case == "plot_folder":
        extra = ["--plot", str(tmp_path / "nowhere" / "gap.png")]
        expect = "does not exist"
    elif case == "bad_drift":
        extra = ["--drift", "-1"]
        expect = "--drift must be a finite number >= 0"
    elif case == "bad_sigmas":
        extra = ["--alarm", "0.3", "--alarm-sigmas", "nan"]
        expect = "--alarm-sigmas must be a finite number >= 0"
    else:
        system = "paper-yaxis"
        expect = "unknown system 'paper-yaxis'"
    code = main(["track", system, "--data", str(data), "--out", str(out)] + extra)
    captured = capsys.readouterr()
    assert code == 2
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("sandlash: error:") and expect in err[0], err
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted({"good.csv", data.name})
