"""compare's Monte Carlo runs in bounded memory (issue 10, item 6): each run is
simulated, filtered and measured a chunk at a time, and its figures are, to the bit,
the whole-array figures of a one-shot ``simulate`` + ``estimate`` of the same seeds
(computed here with sandlash.evaluate's rmse, nees, nis and numpy's nanmean, the
independent implementation), whatever the chunk size, the number of workers and
whether u comes from memory or a CSV file."""

from __future__ import annotations

import dataclasses
import os
import tempfile
import threading
import warnings
import zlib

import numpy as np
import pytest

import sandlash
from sandlash import io
from sandlash.cli import main
from sandlash.compare import compare, parse_methods
from sandlash.evaluate import RunningNanMean, RunningRmse, nees, nis, rmse

ALL_METHODS = "mkf,skf,kf,ukf,pf:50,rbpf:20"


def _particle_seed(child: np.random.SeedSequence, label: str) -> int:
    # the documented derivation (compare's module docstring: a seed from the run's
    # SeedSequence and the method's label), written out here on its own
    seq = np.random.SeedSequence(entropy=child.entropy, spawn_key=child.spawn_key + (zlib.crc32(label.encode()),))
    return int(seq.generate_state(1, np.uint64)[0] >> np.uint64(1))


def _one_shot(sc, methods, runs, seed, reference):
    """The figures of every run from the whole trajectory and the whole estimate."""
    specs = parse_methods(methods)
    labels = [s.label for s in specs if s.label != reference] + [reference]
    by_label = {s.label: s for s in parse_methods(",".join(labels))}
    out = {k: np.empty((runs, len(labels)) + ((sc.system.n,) if k.startswith("rmse") else ()))
           for k in ("rmse_actual", "rmse_clean", "nees", "nis")}
    for r, child in enumerate(np.random.SeedSequence(seed).spawn(runs)):
        tr = sandlash.simulate(sc.system, sc.u, seed=np.random.default_rng(child), x0=sc.x0)
        for m, label in enumerate(labels):
            spec = by_label[label]
            kw = {}
            if spec.method in ("pf", "rbpf"):
                kw = {"seed": _particle_seed(child, label)}
                if spec.particles:
                    kw["particles"] = spec.particles
            est = sandlash.estimate(sc.system, tr.u, tr.y, spec.method, x0=sc.prior_x0, P0=sc.prior_P0, **kw)
            out["rmse_actual"][r, m] = rmse(est.x, tr.x, skip=1)
            out["rmse_clean"][r, m] = rmse(est.x, tr.x_clean, skip=1)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # an all-NaN mean
                out["nees"][r, m] = np.nanmean(nees(est, tr.x)[1:])
                out["nis"][r, m] = np.nanmean(nis(est)[1:]) if est.updated[1:].any() else np.nan
    return labels, out


def _assert_same_figures(res, labels, want):
    assert list(res.labels) == labels
    for key, a in want.items():
        np.testing.assert_array_equal(getattr(res, key), a, err_msg=key)


def _short(sc, steps):
    return dataclasses.replace(sc, u=np.array(sc.u[:steps]), steps=steps)


def _full_noise(sc):
    """paper-sim with a Q and an R that are not diagonal (the noise is then a matrix
    product, drawn in blocks by NoiseStream)."""
    s = sc.system
    Q = 0.005 * (np.eye(4) + 0.4 * (np.ones((4, 4)) - np.eye(4)))
    system = sandlash.SandwichSystem(l1=s.l1, backlash=s.backlash, l2=s.l2, Q=Q, R=s.R, dt=s.dt)
    return dataclasses.replace(sc, system=system)


@pytest.fixture(scope="module")
def wide_deadband():
    return io.load_scenario(os.path.join(os.path.dirname(__file__), "..", "examples", "systems",
                                         "wide-deadband.toml"))


# ---------------------------------------------------------------------------------------
# The accumulators


@pytest.mark.parametrize("count", [0, 1, 5, 7, 8, 9, 127, 128, 129, 130, 1000, 8191, 8192, 8193, 100_003])
def test_running_nanmean_is_numpys_nanmean_to_the_bit(count):
    rng = np.random.default_rng(count)
    a = rng.standard_normal(count) * 10.0 ** rng.uniform(-4, 4, count)
    a[rng.random(count) < 0.1] = np.nan
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        want = np.nanmean(a)
    for chunk in (1, 3, 128, 1000, max(count, 1)):
        if chunk == 1 and count > 10_000:
            continue
        m = RunningNanMean(count)
        for i in range(0, count, chunk):
            m.add(a[i:i + chunk])
        got = m.mean()
        assert got == want or (np.isnan(got) and np.isnan(want)), (count, chunk, got, want)


def test_running_nanmean_counts():
    m = RunningNanMean(3)
    m.add([np.nan, np.nan])
    with pytest.raises(ValueError, match="2 values given of the 3 announced"):
        m.mean()
    m.add([np.nan])
    assert np.isnan(m.mean())  # all NaN: NaN, as np.nanmean (without its warning)
    with pytest.raises(ValueError, match="more than the 3 values announced"):
        m.add([1.0])
    with pytest.raises(ValueError, match="count must be an integer >= 0"):
        RunningNanMean(-1)


def test_running_rmse_is_rmse_to_the_bit():
    rng = np.random.default_rng(5)
    for n in (2, 4, 7):
        x, t = rng.standard_normal((5000, n)), rng.standard_normal((5000, n)) * 10.0 ** rng.uniform(-3, 3, (5000, n))
        want = rmse(x, t)
        for chunk in (1, 7, 1000, 5000):
            acc = RunningRmse(n)
            for i in range(0, 5000, chunk):
                acc.add(x[i:i + chunk], t[i:i + chunk])
            np.testing.assert_array_equal(acc.rmse(), want)
    with pytest.raises(ValueError, match="numpy sums a single column pairwise"):
        RunningRmse(1)
    with pytest.raises(ValueError, match="no rows left to average"):
        RunningRmse(2).rmse()


def test_nees_of_a_step_does_not_depend_on_the_other_steps():
    # a singular P at one step used to send every step through another formula
    rng = np.random.default_rng(1)
    N, n = 50, 4
    A = rng.standard_normal((N, n, n))
    P = A @ A.transpose(0, 2, 1) + 1e-3 * np.eye(n)
    P[17] = 0.0
    e = rng.standard_normal((N, n))
    est = sandlash.Estimate(method="kf", x=e, P=P, zone=np.zeros(N, dtype=np.int8), v=np.zeros(N),
                            updated=np.ones(N, dtype=bool), innovation=np.zeros((N, 1)),
                            innovation_cov=np.ones((N, 1, 1)))
    whole = nees(est, np.zeros((N, n)))
    assert np.isnan(whole[17]) and np.isfinite(np.delete(whole, 17)).all()
    ok = np.arange(N) != 17
    clean = sandlash.Estimate(method="kf", x=e[ok], P=P[ok], zone=np.zeros(N - 1, dtype=np.int8), v=np.zeros(N - 1),
                              updated=np.ones(N - 1, dtype=bool), innovation=np.zeros((N - 1, 1)),
                              innovation_cov=np.ones((N - 1, 1, 1)))
    np.testing.assert_array_equal(whole[ok], nees(clean, np.zeros((N - 1, n))))
    # and by hand, e' P^-1 e
    np.testing.assert_allclose(whole[ok], [v @ np.linalg.inv(M) @ v for v, M in zip(e[ok], P[ok])], rtol=1e-9)


def test_spooled_column_reads_back_from_threads():
    rng = np.random.default_rng(2)
    pieces = [rng.standard_normal(k) for k in (0, 5, 8192, 3, 10_000)]
    want = np.concatenate(pieces)
    with io.spool_column(pieces) as column:
        assert column.rows == want.shape[0]
        got: dict[int, np.ndarray] = {}

        def read(rows: int) -> None:
            got[rows] = np.concatenate(list(column.chunks(rows)))

        threads = [threading.Thread(target=read, args=(r,)) for r in (1000, 4096, 7)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        for a in got.values():
            np.testing.assert_array_equal(a, want)
        assert column.read(want.shape[0] - 2, 10).shape == (2,)


# ---------------------------------------------------------------------------------------
# compare against the one-shot figures


def test_compare_is_the_one_shot_figures_for_all_six_methods(paper_sim):
    sc = _short(paper_sim, 400)
    labels, want = _one_shot(sc, ALL_METHODS, runs=2, seed=3, reference="pf:80")
    res = compare(sc, ALL_METHODS, runs=2, seed=3, reference="pf:80", workers=1)
    _assert_same_figures(res, labels, want)
    assert res.steps == 400 and res.seconds.shape == (2, 7) and np.all(res.seconds > 0)


def test_compare_is_the_one_shot_figures_with_a_full_noise_covariance(paper_sim):
    sc = _short(_full_noise(paper_sim), 300)
    labels, want = _one_shot(sc, "mkf,ukf,rbpf:20", runs=2, seed=1, reference="kf")
    _assert_same_figures(compare(sc, "mkf,ukf,rbpf:20", runs=2, seed=1, reference="kf", chunk_rows=64), labels, want)


def test_compare_is_the_one_shot_figures_where_a_particle_cloud_collapses(wide_deadband):
    # pf:40 on this record has steps with a singular P (NaN NEES, left out of the mean)
    sc = _short(wide_deadband, 200)
    labels, want = _one_shot(sc, "pf:40", runs=1, seed=7, reference="kf")
    child = np.random.SeedSequence(7).spawn(1)[0]
    tr = sandlash.simulate(sc.system, sc.u, seed=np.random.default_rng(child), x0=sc.x0)
    est = sandlash.estimate(sc.system, tr.u, tr.y, "pf", x0=sc.prior_x0, P0=sc.prior_P0, particles=40,
                            seed=_particle_seed(child, "pf:40"))
    assert np.isnan(nees(est, tr.x)[1:]).any()
    for chunk in (3, 50, 8192):
        _assert_same_figures(compare(sc, "pf:40", runs=1, seed=7, reference="kf", chunk_rows=chunk), labels, want)


def test_compare_does_not_depend_on_chunk_size_or_workers(paper_sim):
    sc = _short(paper_sim, 120)
    base = compare(sc, ALL_METHODS, runs=3, seed=9, reference="pf:60", workers=1)
    for chunk, workers in ((1, 1), (3, 2), (1000, 3), (sandlash.io.CHUNK_ROWS, 3)):
        res = compare(sc, ALL_METHODS, runs=3, seed=9, reference="pf:60", workers=workers, chunk_rows=chunk)
        for key in ("rmse_actual", "rmse_clean", "nees", "nis"):
            np.testing.assert_array_equal(getattr(res, key), getattr(base, key), err_msg=f"{key}, chunk {chunk}")


def test_compare_of_a_record_longer_than_a_chunk_is_the_one_shot_figures(paper_xaxis):
    # N = 20 000 (three chunks of 8192 rows), u repeated from paper-xaxis's input
    N = 20_000
    sc = dataclasses.replace(paper_xaxis, u=np.resize(paper_xaxis.u, N), steps=N)
    labels, want = _one_shot(sc, "skf", runs=1, seed=2, reference="kf")
    _assert_same_figures(compare(sc, "skf", runs=1, seed=2, reference="kf"), labels, want)


def test_compare_input_file_is_the_in_memory_input(tmp_path, paper_sim):
    rng = np.random.default_rng(4)
    u = np.round(rng.uniform(-5, 5, 9000), 6)  # > CHUNK_ROWS rows, printed and read back exactly
    path = tmp_path / "u.csv"
    io.write_csv(path, ["k", "u"], [np.arange(u.shape[0]), u])
    sc = dataclasses.replace(paper_sim, u=u, steps=u.shape[0])
    from_file = compare(paper_sim, "kf,rbpf:10", runs=2, seed=1, reference="mkf", input_file=path, chunk_rows=5000)
    in_memory = compare(sc, "kf,rbpf:10", runs=2, seed=1, reference="mkf")
    assert from_file.steps == 9000
    for key in ("rmse_actual", "rmse_clean", "nees", "nis"):
        np.testing.assert_array_equal(getattr(from_file, key), getattr(in_memory, key), err_msg=key)


def test_compare_refuses_a_record_too_short_or_not_finite(tmp_path, paper_sim):
    with pytest.raises(ValueError, match="holds 1 sample; a comparison needs at least 2"):
        compare(_short(paper_sim, 1), "kf", runs=1, reference="mkf")
    u = np.array(paper_sim.u[:10])
    u[6] = np.inf
    with pytest.raises(ValueError, match=r"u\[6\] is inf, expected a finite number"):
        compare(dataclasses.replace(paper_sim, u=u, steps=10), "kf", runs=1, reference="mkf")
    path = tmp_path / "one.csv"
    path.write_text("u\n0.5\n")
    with pytest.raises(ValueError, match="one.csv: the column u holds 1 sample"):
        compare(paper_sim, "kf", runs=1, reference="mkf", input_file=path)
    with pytest.raises(ValueError, match="chunk_rows must be an integer >= 1"):
        compare(paper_sim, "kf", runs=1, reference="mkf", chunk_rows=0)


# ---------------------------------------------------------------------------------------
# The command


def test_cli_compare_input_bad_cell_on_a_late_row(tmp_path, capsys, monkeypatch):
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))  # where the column would be spooled
    u = tmp_path / "u.csv"
    u.write_text("u\n" + "0.25\n" * 20000 + "0.2.5\n" + "0.25\n" * 10)
    out = tmp_path / "cmp"
    code = main(["compare", "paper-sim", "--input", str(u), "--methods", "kf", "--reference", "mkf", "--runs", "2",
                 "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and err[0].startswith(f"sandlash: error: {u}") and "line 20002" in err[0] and "'u'" in err[0]
    assert not out.exists() and sorted(os.listdir(tmp_path)) == ["tmp", "u.csv"]
    assert os.listdir(scratch) == []


def test_cli_compare_input_writes_the_report_of_the_streamed_runs(tmp_path, capsys, paper_sim):
    u = np.round(5 * np.sin(0.05 * np.arange(3000)) + 0.1, 9)
    path = tmp_path / "u.csv"
    io.write_csv(path, ["u"], [u])
    assert main(["compare", "paper-sim", "--input", str(path), "--methods", "kf", "--reference", "mkf", "--runs", "2",
                 "--workers", "1", "--out", str(tmp_path / "cmp")]) == 0
    assert "N = 3000" in capsys.readouterr().out
    header, cols = io.read_csv(tmp_path / "cmp" / "compare.csv")
    sc = dataclasses.replace(paper_sim, u=io.read_u(path), steps=3000)
    labels, want = _one_shot(sc, "kf", runs=2, seed=0, reference="mkf")
    got = np.array([float(v) for v in cols["rmse_actual_mean"]]).reshape(2, 4)
    np.testing.assert_array_equal(got, want["rmse_actual"].mean(axis=0))
    assert [float(v) for v in cols["nees_mean"][::4]] == [float(np.nanmean(want["nees"][:, m])) for m in range(2)]


def test_compare_input_from_a_fifo_is_read_once(tmp_path, paper_sim):
    # a pipe can be read once only: the column is spooled from that one reading
    u = np.round(np.linspace(-4, 4, 500), 6)
    fifo = tmp_path / "u.fifo"
    os.mkfifo(fifo)

    def feed() -> None:
        with open(fifo, "w") as f:
            f.write("u\n" + "".join(f"{v!r}\n" for v in u.tolist()))

    writer = threading.Thread(target=feed)
    writer.start()
    try:
        res = compare(paper_sim, "kf", runs=2, seed=4, reference="mkf", input_file=fifo)
    finally:
        writer.join()
    labels, want = _one_shot(dataclasses.replace(paper_sim, u=u, steps=500), "kf", runs=2, seed=4, reference="mkf")
    _assert_same_figures(res, labels, want)
