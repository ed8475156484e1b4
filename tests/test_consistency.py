"""The windowed NIS check every Estimate carries (evaluate.Consistency): its statistics
on chi-square draws (expected values from the chi-square and binomial distributions),
its verdicts on filters whose honesty is known independently (NEES against the truth,
or a filter told the wrong noise), and the chunked monitor against the one-shot call."""

import numpy as np
import pytest

import sandlash
from sandlash import evaluate as ev


def _fake(nis_rows, p=1):
    """An object with the fields nis() reads, whose NIS is the given values: a scalar
    innovation sqrt(value) with S = 1 (p = 1) or a p-vector with S = I."""
    values = np.asarray(nis_rows, dtype=float)
    N = values.size
    nu = np.zeros((N, p))
    nu[:, 0] = np.sqrt(values)
    S = np.broadcast_to(np.eye(p), (N, p, p)).copy()

    class E:
        updated = np.ones(N, dtype=bool)
        innovation = nu
        innovation_cov = S
    return E()


def test_nis_matches_a_plain_loop_with_missing_components():
    rng = np.random.default_rng(3)
    N, p = 200, 3
    nu = rng.normal(size=(N, p))
    A = rng.normal(size=(N, p, p))
    S = A @ A.transpose(0, 2, 1) + 0.5 * np.eye(p)
    nu[rng.random((N, p)) < 0.2] = np.nan
    updated = rng.random(N) < 0.9

    class E:
        pass
    E.updated, E.innovation, E.innovation_cov = updated, nu, S
    expected = np.full(N, np.nan)
    for k in range(N):
        o = ~np.isnan(nu[k])
        if updated[k] and o.any():
            expected[k] = nu[k, o] @ np.linalg.inv(S[k][np.ix_(o, o)]) @ nu[k, o]
    np.testing.assert_allclose(ev.nis(E), expected, rtol=1e-10, equal_nan=True)
    np.testing.assert_array_equal(ev.nis_dof(E), np.where(updated, (~np.isnan(nu)).sum(1), 0))


@pytest.mark.parametrize("p", [1, 2])
def test_chi_square_draws_are_consistent_and_scaled_ones_are_not(p):
    rng = np.random.default_rng(11)
    honest = rng.chisquare(p, size=5000)
    for seed in range(20):
        c = ev.consistency(_fake(np.random.default_rng(seed).chisquare(p, 5000), p))
        assert c.verdict == "consistent", c.message()
    c = ev.consistency(_fake(honest, p))
    assert c.ratio == pytest.approx(1.0, abs=0.05) and c.windows == 50 and c.window == 100
    # NIS three times too large: P understated, every window far above its interval
    over = ev.consistency(_fake(3.0 * honest, p))
    assert over.verdict == "overconfident" and over.high == over.windows
    assert "overconfident" in over.message() and "too small" in over.message()
    under = ev.consistency(_fake(honest / 3.0, p))
    assert under.verdict == "underconfident" and under.low == under.windows


def test_window_count_against_the_binomial_tail():
    # 50 windows, one above its interval: P(>= 1 of 50 at 0.005) = 0.22, no alarm;
    # four above: 2.0e-4 < 1e-3, an alarm
    rng = np.random.default_rng(5)
    base = rng.chisquare(1, size=5000)
    high = 1.0 + np.max(base)  # room above any honest window
    for count, verdict in [(1, "consistent"), (4, "overconfident")]:
        values = base.copy()
        for j in range(count):
            values[j * 100:(j + 1) * 100] = 5.0 * high  # each window sums far above
        c = ev.consistency(_fake(values), window=100)
        assert c.high >= count and c.verdict == verdict, c.message()


def test_too_short_claims_nothing():
    c = ev.consistency(_fake([100.0] * 15))
    assert c.verdict == "too short" and c.ok and "too short" in c.message()


def test_the_monitor_chunked_equals_one_shot():
    values = np.random.default_rng(2).chisquare(2, size=1234) * 1.3
    values[::7] = np.nan
    dof = np.where(np.isnan(values), 0, 2)
    one = ev.NisMonitor(50)
    one.update(values, dof)
    chunked = ev.NisMonitor(50)
    for a in range(0, values.size, 97):
        chunked.update(values[a:a + 97], dof[a:a + 97])
    assert one.result() == chunked.result()


@pytest.fixture(scope="module")
def constant_input():
    # issue 10 item 8: paper-xaxis held at u = 1 for 20 000 steps
    sc = sandlash.scenarios.paper_xaxis()
    traj = sandlash.simulate(sc.system, np.ones(20000), seed=0, x0=sc.x0)
    return sc, traj


@pytest.mark.parametrize("method", ["mkf", "skf", "kf"])
def test_overconfident_switched_filters_are_flagged(constant_input, method):
    sc, traj = constant_input
    est = sandlash.estimate(sc.system, traj.u, traj.y, method, x0=sc.prior_x0, P0=sc.prior_P0)
    c = est.consistency
    assert c.verdict == "overconfident" and not c.ok
    # the truth says the same: mean NEES far above n = 4
    assert np.nanmean(ev.nees(est, traj.x)[1000:]) > 10.0


def test_an_honest_filter_on_the_same_record_passes(constant_input):
    sc, traj = constant_input
    est = sandlash.estimate(sc.system, traj.u, traj.y, "rbpf", x0=sc.prior_x0, P0=sc.prior_P0, particles=100)
    assert est.consistency.verdict == "consistent", est.consistency.message()
    assert np.nanmean(ev.nees(est, traj.x)[1000:]) < 5.0


def test_exact_linear_model_passes_and_wrong_noise_is_caught():
    # zero play and unit slopes: the backlash is the identity and the kf is exact
    sc = sandlash.scenarios.paper_sim()
    s = sc.system
    lin = sandlash.SandwichSystem(l1=s.l1, backlash=sandlash.Backlash(m1=1.0, m2=1.0, d1=0.0, d2=0.0),
                                  l2=s.l2, Q=s.Q, R=s.R, dt=s.dt)
    u = sandlash.inputs.random_steps(3000, seed=1)
    for seed in range(5):
        traj = sandlash.simulate(lin, u, seed=seed)
        est = sandlash.estimate(lin, traj.u, traj.y, "kf")
        assert est.consistency.verdict == "consistent", est.consistency.message()
    # the same data through a filter that believes R is 100 times smaller
    told = sandlash.SandwichSystem(l1=s.l1, backlash=lin.backlash, l2=s.l2, Q=s.Q, R=s.R / 100.0, dt=s.dt)
    est = sandlash.estimate(told, traj.u, traj.y, "kf")
    assert est.consistency.verdict == "overconfident"
    # ... and 100 times larger
    told = sandlash.SandwichSystem(l1=s.l1, backlash=lin.backlash, l2=s.l2, Q=s.Q * 100.0, R=s.R * 100.0, dt=s.dt)
    assert sandlash.estimate(told, traj.u, traj.y, "kf").consistency.verdict == "underconfident"


@pytest.mark.parametrize("steps", [150, 999, 1001, 4321])
def test_the_default_monitor_in_chunks_is_consistency_of_the_whole(steps):
    # the streaming pipelines feed the default monitor chunk by chunk without knowing
    # the record's length; it must reach the window consistency() picks for the whole
    values = np.random.default_rng(steps).chisquare(1, size=steps) * 1.4
    values[::5] = np.nan
    est = _fake(np.nan_to_num(values, nan=1.0))
    est.updated = ~np.isnan(values)
    whole = ev.consistency(est)
    monitor = ev.NisMonitor()
    nis, dof = ev.nis(est), ev.nis_dof(est)
    for a in range(0, steps, 64):
        monitor.update(nis[a:a + 64], dof[a:a + 64])
    assert monitor.result() == whole


def test_the_command_warns_when_the_filter_is_overconfident(tmp_path, constant_input):
    import subprocess
    import sys

    from sandlash import io, stream

    sc, traj = constant_input
    data = tmp_path / "held.csv"
    io.write_trajectory(data, traj, sc.system)
    # warned: whether the command must print the warning (None: only the check compared)
    for method, warned in [("skf", True), ("ukf", None), ("rbpf", False)]:
        # the chunked pipeline's check is the one-shot Estimate's
        run = stream.estimate_file(sc.system, data, tmp_path / f"{method}.csv", method, x0=sc.prior_x0,
                                   P0=sc.prior_P0, chunk_rows=777)
        one = sandlash.estimate(sc.system, traj.u, traj.y, method, x0=sc.prior_x0, P0=sc.prior_P0).consistency
        assert run.consistency == one
        if warned is None:
            continue
        res = subprocess.run([sys.executable, "-m", "sandlash.cli", "estimate", "paper-xaxis", "--data", str(data),
                              "--method", method, "--out", str(tmp_path / "e.csv")], capture_output=True, text=True)
        assert res.returncode == 0, res.stderr
        lines = [line for line in res.stderr.splitlines() if "warning" in line]
        if warned:
            assert len(lines) == 1 and f"{method} is overconfident" in lines[0] and "understates" in lines[0]
        else:
            assert lines == [], res.stderr
