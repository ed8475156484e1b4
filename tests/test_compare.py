"""The Monte Carlo comparison: method parsing, what it computes, the report and the CLI."""

import numpy as np
import pytest

import sandlash
from sandlash.cli import main
from sandlash.compare import compare, parse_methods, write_report
from sandlash.evaluate import nees, rmse


def test_parse_methods():
    specs = parse_methods("mkf, skf,rbpf:50,pf")
    assert [(s.label, s.method, s.particles) for s in specs] == [
        ("mkf", "mkf", None), ("skf", "skf", None), ("rbpf:50", "rbpf", 50), ("pf", "pf", None)]
    for bad, msg in [("mkf,ekf", "unknown method 'ekf'"), ("skf:10", "only pf, rbpf take a particle count"),
                     ("pf:0", "positive integer"), ("pf:x", "positive integer"), ("mkf,,kf", "empty method"),
                     ("kf,kf", "distinct")]:
        with pytest.raises(ValueError, match=msg):
            parse_methods(bad)


def test_compare_computes_what_it_says(paper_sim):
    sc = paper_sim
    res = compare(sc, "mkf,ukf,rbpf:30", runs=2, seed=5, reference="skf", workers=2)
    assert res.labels == ("mkf", "ukf", "rbpf:30", "skf") and res.reference == "skf"
    # run 0 recomputed by hand from the documented seeding
    child = np.random.SeedSequence(5).spawn(2)[0]
    tr = sandlash.simulate(sc.system, sc.u, seed=np.random.default_rng(child), x0=sc.x0)
    est = sandlash.estimate(sc.system, tr.u, tr.y, "ukf", x0=sc.prior_x0, P0=sc.prior_P0)
    np.testing.assert_allclose(res.rmse_actual[0, 1], rmse(est.x, tr.x, skip=1), rtol=1e-12)
    np.testing.assert_allclose(res.rmse_clean[0, 1], rmse(est.x, tr.x_clean, skip=1), rtol=1e-12)
    assert res.nees[0, 1] == pytest.approx(np.mean(nees(est, tr.x)[1:]), rel=1e-12)
    # efficiency of mkf from RMSEs recomputed by hand for both runs
    by_hand = {}
    for r, ch in enumerate(np.random.SeedSequence(5).spawn(2)):
        t = sandlash.simulate(sc.system, sc.u, seed=np.random.default_rng(ch), x0=sc.x0)
        for m in ("mkf", "skf"):
            e = sandlash.estimate(sc.system, t.u, t.y, m, x0=sc.prior_x0, P0=sc.prior_P0)
            by_hand.setdefault(m, []).append(rmse(e.x, t.x, skip=1))
    want = np.mean(by_hand["skf"], axis=0) / np.mean(by_hand["mkf"], axis=0)
    np.testing.assert_allclose(res.efficiency()[0], want, rtol=1e-12)
    # workers do not change the numbers (only the timings)
    again = compare(sc, "mkf,ukf,rbpf:30", runs=2, seed=5, reference="skf", workers=1)
    np.testing.assert_array_equal(again.rmse_actual, res.rmse_actual)
    assert np.all(res.ns_per_step > 0)


def test_report_files(tmp_path, paper_xaxis):
    res = compare(paper_xaxis, "mkf,skf", runs=2, reference="kf")
    paths = write_report(res, tmp_path / "cmp")
    assert [p.name for p in paths] == ["compare.md", "compare.csv", "efficiency.png", "cost_accuracy.png"]
    md = (tmp_path / "cmp" / "compare.md").read_text()
    assert "| skf |" in md and "mean NEES" in md
    from sandlash import io

    header, cols = io.read_csv(tmp_path / "cmp" / "compare.csv")
    assert header[:3] == ["method", "state", "rmse_actual_mean"] and len(cols["method"]) == 3 * 4
    for p in paths[2:]:
        assert p.read_bytes()[:4] == b"\x89PNG" and p.stat().st_size > 10_000


def test_cli_compare(tmp_path, capsys):
    code = main(["compare", "paper-sim", "--methods", "mkf,ukf", "--reference", "skf", "--runs", "2",
                 "--out", str(tmp_path / "c")])
    out, err = capsys.readouterr()
    assert code == 0 and "Efficiency" in out and (tmp_path / "c" / "compare.md").exists()
    code = main(["compare", "paper-sim", "--methods", "mkf,bogus", "--runs", "2", "--out", str(tmp_path / "d")])
    out, err = capsys.readouterr()
    assert code == 2 and "unknown method 'bogus'" in err and not (tmp_path / "d").exists()
