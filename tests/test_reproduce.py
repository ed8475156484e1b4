"""The paper-reproduction job: figures, Monte Carlo tables, determinism."""

from __future__ import annotations

import csv

import numpy as np
import pytest

import sandlash
from sandlash.reproduce import monte_carlo, reproduce

FIGURES = {
    "paper-sim": [
        "fig03_clean_states.png", "fig04_actual_states.png", "fig05_mkf_estimates.png", "fig06_mkf_errors.png",
        "fig07_kf_estimates.png", "fig08_kf_errors.png", "figs_skf_estimates.png", "figs_skf_errors.png",
        "fig09_mse.png", "figs_mse_clean.png",
    ],
    "paper-xaxis": [
        "fig10_input_output.png", "fig11_mkf_estimates.png", "fig12_mkf_errors.png", "fig13_kf_estimates.png",
        "fig14_kf_errors.png", "fig15_backlash_characteristic.png", "figs_skf_estimates.png",
        "figs_skf_errors.png", "figs_mse.png", "figs_mse_clean.png",
    ],
}
STATES = ["x1_1", "x1_2", "x2_1", "x2_2"]


def _check_png(path):
    import matplotlib.image

    data = path.read_bytes()
    assert data.startswith(b"\x89PNG"), path
    assert len(data) > 10_000, f"{path.name}: only {len(data)} bytes"
    img = matplotlib.image.imread(path)
    assert img.shape[0] >= 200 and img.shape[1] >= 300, f"{path.name}: {img.shape}"


@pytest.mark.parametrize("name, runs", [("paper-sim", 3), ("paper-xaxis", 2)])
def test_reproduce_writes_every_figure_and_both_tables(tmp_path, name, runs):
    out = tmp_path / "out" / name  # created by reproduce, parents included
    calls = []
    res = reproduce(name, out, runs=runs, seed=1, progress=lambda d, t: calls.append((d, t)))
    assert calls == [(i + 1, runs) for i in range(runs)]
    assert res.scenario_name == name and res.out_dir == out
    assert res.figures == [out / f for f in FIGURES[name]]
    for f in FIGURES[name]:
        _check_png(out / f)
    # nothing but the figures and the two tables, and no temporary files left behind
    assert sorted(p.name for p in out.iterdir()) == sorted(FIGURES[name] + ["table.csv", "table.md"])

    assert res.table_md == out / "table.md" and res.table_csv == out / "table.csv"
    md = res.table_md.read_text(encoding="utf-8")
    assert md == res.table_markdown
    assert "RMSE against the actual (noisy) states" in md and "RMSE against the clean (noise-free) states" in md
    assert f"{runs} runs" in md and "SeedSequence(1)" in md
    for method in ("mkf", "skf", "kf"):
        rows = [line for line in md.splitlines() if line.startswith(f"| {method} | ") and "±" in line]
        assert len(rows) == 2 and all(row.count("±") == 4 for row in rows)

    with open(res.table_csv, newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ["reference", "method", "state", "mean", "std", "runs", "seed"]
    assert len(rows) == 3 * 4 * 2
    assert {(r["reference"], r["method"], r["state"]) for r in rows} == {
        (ref, m, s) for ref in ("actual", "clean") for m in ("mkf", "skf", "kf") for s in STATES}
    assert all(r["runs"] == str(runs) and r["seed"] == "1" for r in rows)
    mc = res.result
    got = {(r["reference"], r["method"], r["state"]): (float(r["mean"]), float(r["std"])) for r in rows}
    for i, m in enumerate(mc.methods):
        for j, s in enumerate(STATES):
            assert got["actual", m, s] == (mc.rmse_actual[:, i, j].mean(), mc.rmse_actual[:, i, j].std(ddof=1))
            assert got["clean", m, s] == (mc.rmse_clean[:, i, j].mean(), mc.rmse_clean[:, i, j].std(ddof=1))


def test_monte_carlo_does_not_depend_on_workers_and_repeats(paper_xaxis):
    a = monte_carlo(paper_xaxis, runs=4, seed=7, workers=1)
    b = monte_carlo(paper_xaxis, runs=4, seed=7, workers=2)
    c = monte_carlo(paper_xaxis, runs=4, seed=7, workers=2)
    for other in (b, c):
        for field in ("rmse_actual", "rmse_clean", "mse_time_actual", "mse_time_clean", "update_fraction"):
            np.testing.assert_array_equal(getattr(a, field), getattr(other, field), err_msg=field)
        assert a.table_rows() == other.table_rows() and a.to_markdown() == other.to_markdown()
    d = monte_carlo(paper_xaxis, runs=4, seed=8)
    assert not np.array_equal(a.rmse_actual, d.rmse_actual)


def test_monte_carlo_equals_runs_computed_by_hand(paper_sim):
    sc, runs, seed = paper_sim, 3, 5
    mc = monte_carlo(sc, runs=runs, seed=seed)
    assert mc.rmse_actual.shape == (runs, 3, 4) and mc.mse_time_clean.shape == (3, sc.steps, 4)
    assert mc.methods == ("mkf", "skf", "kf") and mc.state_names == tuple(STATES)
    i = mc.methods.index("kf")
    by_hand_actual, by_hand_clean, se = [], [], []
    for child in np.random.SeedSequence(seed).spawn(runs):
        traj = sandlash.simulate(sc.system, sc.u, seed=np.random.default_rng(child), x0=sc.x0)
        est = sandlash.estimate(sc.system, traj.u, traj.y, "kf", x0=sc.prior_x0, P0=sc.prior_P0)
        by_hand_actual.append(sandlash.evaluate.rmse(est.x, traj.x, skip=1))
        by_hand_clean.append(sandlash.evaluate.rmse(est.x, traj.x_clean, skip=1))
        se.append((est.x - traj.x) ** 2)
    np.testing.assert_array_equal(mc.rmse_actual[:, i], by_hand_actual)
    np.testing.assert_array_equal(mc.rmse_clean[:, i], by_hand_clean)
    rows = {(r["reference"], r["state"]): r for r in mc.table_rows() if r["method"] == "kf"}
    for j, s in enumerate(STATES):
        assert rows["actual", s]["mean"] == pytest.approx(np.mean([r[j] for r in by_hand_actual]), rel=1e-14)
        assert rows["clean", s]["std"] == pytest.approx(np.std([r[j] for r in by_hand_clean], ddof=1), rel=1e-12)
    np.testing.assert_allclose(mc.mse_time_actual[i], np.mean(se, axis=0), rtol=1e-14, atol=0)


def test_one_run_has_no_spread_and_bad_arguments_are_refused(paper_sim):
    mc = monte_carlo(paper_sim, methods=("skf",), runs=1, seed=0, workers=1)
    assert all(np.isnan(r["std"]) for r in mc.table_rows()) and len(mc.table_rows()) == 8
    assert "± n/a" in mc.to_markdown()
    for kw, match in (({"runs": 0}, "runs"), ({"workers": 0}, "workers"), ({"methods": ("ukf",)}, "method"),
                      ({"seed": -1}, "seed")):
        with pytest.raises(ValueError, match=match):
            monte_carlo(paper_sim, **kw)
    with pytest.raises(ValueError, match="paper-sim"):
        reproduce("paper", "unused")


def test_the_tables_numbers_have_four_significant_digits():
    from sandlash.evaluate import format_sig

    cases = {0.0040859: "0.004086", 12.3456: "12.35", 5.2891e-6: "5.289e-06", 0.0: "0", float("nan"): "n/a",
             float("inf"): "inf", -0.099996: "-0.1000", 9.99996: "10.00", 123456.7: "123457", 1e6: "1.000e+06",
             0.0001: "0.0001000", -2.5e-5: "-2.500e-05"}
    assert {x: format_sig(x) for x in cases} == cases
    assert format_sig(3.14159, digits=2) == "3.1" and format_sig(3.14159e-7, digits=1) == "3e-07"
    with pytest.raises(ValueError, match="digits"):
        format_sig(1.0, digits=0)
