"""Long records in bounded memory (sandlash.stream): the chunked pipelines write, byte
for byte, what the one-shot functions write, whatever the chunk size; they check a
record as the one-shot reader does, with its messages; they leave no file on an error;
and what they hold does not grow with the record."""

import dataclasses
import os
import tracemalloc

import numpy as np
import pytest

import sandlash
from conftest import random_system
from sandlash import cli, io, plots, stream
from sandlash.evaluate import rmse
from sandlash.inputs import GENERATORS, InputSpec
from sandlash.io import InputError

CHUNKS = (1, 3, 1000)


def _bytes(path):
    with open(path, "rb") as f:
        return f.read()


def _two_output_system(system):
    """The system with a second output (C2's rows swapped), R 2 x 2."""
    C = np.vstack([system.l2.C, system.l2.C[:, ::-1]])
    l2 = sandlash.LinearSubsystem(system.l2.A, system.l2.B, C)
    return dataclasses.replace(system, l2=l2, R=np.array([[2e-4, 5e-5], [5e-5, 3e-4]]))


@pytest.fixture(scope="module")
def record(tmp_path_factory, paper_sim):
    """A simulated record of paper-sim (250 rows) with a few y cells emptied."""
    folder = tmp_path_factory.mktemp("record")
    traj = sandlash.simulate(paper_sim.system, paper_sim.u[:250], seed=3, x0=paper_sim.x0)
    path = folder / "sim.csv"
    io.write_trajectory(path, traj, paper_sim.system)
    lines = _bytes(path).decode().splitlines(keepends=True)
    header = lines[0].rstrip("\n").split(",")
    j = header.index("y")
    for line_no in (2, 7, 8, 100, 251):  # rows k = 0, 5, 6, 98 and the last one
        cells = lines[line_no - 1].rstrip("\n").split(",")
        cells[j] = "" if line_no % 2 else "nan"
        lines[line_no - 1] = ",".join(cells) + "\n"
    path.write_text("".join(lines))
    return path


def _one_shot_estimate(system, data, out, method, x0, P0):
    d = io.read_data(data, system)
    est = sandlash.estimate(system, d.u, d.y, method, x0=x0, P0=P0)
    io.write_estimate(out, est, system, d.t)
    return d, est


@pytest.mark.parametrize("method", sandlash.METHODS)
def test_estimate_file_is_the_one_shot_file_for_every_chunk_size(tmp_path, record, paper_sim, method):
    a = tmp_path / "one_shot.csv"
    d, est = _one_shot_estimate(paper_sim.system, record, a, method, paper_sim.prior_x0, paper_sim.prior_P0)
    assert np.isnan(d.y[[0, 5, 6, 98, 249], 0]).all()  # the missing cells are in the record
    for chunk in CHUNKS:
        b = tmp_path / f"chunked_{chunk}.csv"
        run = stream.estimate_file(paper_sim.system, record, b, method, x0=paper_sim.prior_x0, P0=paper_sim.prior_P0,
                                   chunk_rows=chunk)
        assert _bytes(b) == _bytes(a), (method, chunk)
        assert run.steps == 250 and run.updated == int(est.updated.sum())
        # the RMSE is summed in the one-shot order: the same doubles
        assert np.array_equal(run.rmse_actual, rmse(est.x, d.x, skip=1))
        assert np.array_equal(run.rmse_clean, rmse(est.x, d.x_clean, skip=1))


@pytest.mark.parametrize("method", ["mkf", "ukf", "rbpf"])
def test_estimate_file_with_two_outputs_and_no_time_column(tmp_path, paper_sim, method):
    system = _two_output_system(paper_sim.system)
    traj = sandlash.simulate(system, paper_sim.u[:120], seed=4, x0=paper_sim.x0)
    y = traj.y.copy()
    y[10, 0] = np.nan  # one component missing
    y[11, :] = np.nan  # both missing
    data = tmp_path / "two.csv"
    io.write_csv(data, ["u", "y_1", "y_2"], [traj.u, y[:, 0], y[:, 1]])
    a = tmp_path / "a.csv"
    d, _ = _one_shot_estimate(system, data, a, method, paper_sim.prior_x0, paper_sim.prior_P0)
    assert d.t is None and d.x is None
    for chunk in CHUNKS:
        b = tmp_path / "b.csv"
        run = stream.estimate_file(system, data, b, method, x0=paper_sim.prior_x0, P0=paper_sim.prior_P0,
                                   chunk_rows=chunk)
        assert _bytes(b) == _bytes(a), chunk
        assert run.rmse_actual is None and run.rmse_clean is None


def test_a_single_row_record(tmp_path, paper_sim):
    data = tmp_path / "one.csv"
    data.write_text("u,y\n0.5,0.1\n")
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    _one_shot_estimate(paper_sim.system, data, a, "mkf", None, None)
    run = stream.estimate_file(paper_sim.system, data, b, "mkf")
    assert _bytes(b) == _bytes(a) and run.steps == 1 and run.updated == 0


# ---------------------------------------------------------------------------------------
# The record's checks: each fault, alone in a file, gets the one-shot reader's message.

GOOD = "k,t,u,y\n0,0.0,0.5,0.1\n1,0.1,0.5,0.2\n2,0.2,0.5,0.3\n3,0.3,0.5,0.4\n"

FAULTS = {
    "empty file": "",
    "blank lines only": "\n\n\n",
    "blank line 1": "\nk,t,u,y\n0,0.0,0.5,0.1\n",
    "header of numbers": "1,2,3\n4,5,6\n",
    "unnamed column": "u,,y\n1,2,3\n",
    "column twice": "u,y,u\n1,2,3\n",
    "header over two lines": '"u\nv",y\n1,2\n',
    "row too wide": GOOD + "4,0.4,0.5,0.5,9\n",
    "row too narrow": "k,t,u,y\n0,0.0,0.5,0.1\n1,0.1,0.5\n2,0.2,0.5,0.3\n",
    "blank line between rows": "k,t,u,y\n0,0.0,0.5,0.1\n\n2,0.2,0.5,0.3\n",
    "CSV syntax": 'k,t,u,y\n0,0.0,0.5,0.1\n1,0.1,"0.5"x,0.2\n',
    "not UTF-8": None,  # bytes, below
    "u not a number": "k,t,u,y\n0,0.0,0.5,0.1\n1,0.1,abc,0.2\n2,0.2,0.5,0.3\n",
    "u empty": "k,t,u,y\n0,0.0,0.5,0.1\n1,0.1,,0.2\n",
    "u infinite": "k,t,u,y\n0,0.0,0.5,0.1\n1,0.1,inf,0.2\n",
    "u NaN": "k,t,u,y\n0,0.0,nan,0.1\n",
    "y not a number": "k,t,u,y\n0,0.0,0.5,0.1\n1,0.1,0.5,x\n",
    "y infinite": "k,t,u,y\n0,0.0,0.5,0.1\n1,0.1,0.5,-inf\n",
    "t not a number": "k,t,u,y\n0,0.0,0.5,0.1\n1,?,0.5,0.2\n",
    "no column u": "k,t,y\n0,0.0,0.1\n",
    "no column y": "k,t,u\n0,0.0,0.1\n",
    "y and y_1": "u,y,y_1\n0.5,0.1,0.1\n",
    "header only": "k,t,u,y\n",
    "header and blank lines": "k,t,u,y\n\n\n",
    "bad cell on the last of many lines": "u,y\n" + "0.5,0.1\n" * 2500 + "0.5,1e999\n",
}


def _fault_file(tmp_path, name):
    path = tmp_path / "data.csv"
    if FAULTS[name] is None:
        path.write_bytes(GOOD.encode() + b"4,0.4,\xff\xfe,0.5\n")
    else:
        path.write_text(FAULTS[name])
    return path


def _message(call):
    with pytest.raises(InputError) as info:
        call()
    return str(info.value)


@pytest.mark.parametrize("name", list(FAULTS))
def test_each_fault_gets_the_one_shot_message_and_leaves_no_file(tmp_path, paper_sim, name):
    data = _fault_file(tmp_path, name)
    expected = _message(lambda: io.read_data(data, paper_sim.system))
    assert expected.startswith(str(data))
    out = tmp_path / "est.csv"
    for chunk in CHUNKS:
        got = _message(lambda: stream.estimate_file(paper_sim.system, data, out, "kf", chunk_rows=chunk))
        assert got == expected, chunk
        assert os.listdir(tmp_path) == ["data.csv"]  # no output, no temporary file


def test_missing_files_and_folders(tmp_path, paper_sim):
    for path in (tmp_path / "nothing.csv", tmp_path):
        expected = _message(lambda: io.read_data(path, paper_sim.system))
        assert _message(lambda: stream.estimate_file(paper_sim.system, path, tmp_path / "e.csv")) == expected
    assert not (tmp_path / "e.csv").exists()


def test_what_the_one_shot_reader_accepts_the_chunked_one_accepts(tmp_path, paper_sim):
    # a byte-order mark, CRLF line ends, spaces around names and cells, blank lines at
    # the end, quoted cells, extra columns
    text = '\ufeff k , u ,y, note \r\n0," 0.5 ",0.1,a\r\n1,0.25, ,"b,c"\r\n2,-0.5,nan,\r\n\r\n\r\n'
    data = tmp_path / "odd.csv"
    data.write_bytes(text.encode("utf-8"))
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    _one_shot_estimate(paper_sim.system, data, a, "skf", None, None)
    for chunk in (1, 2, 3):
        stream.estimate_file(paper_sim.system, data, b, "skf", chunk_rows=chunk)
        assert _bytes(b) == _bytes(a)


def test_read_u_and_its_messages(tmp_path):
    data = tmp_path / "u.csv"
    data.write_text("t,u\n" + "".join(f"{k},{float(np.sin(k))!r}\n" for k in range(50)))
    for chunk in CHUNKS:
        assert np.array_equal(stream.read_u(data, chunk), io.read_u(data))
    data.write_text("t,u\n0,1\n1,x\n")
    assert _message(lambda: stream.read_u(data, 1)) == _message(lambda: io.read_u(data))
    data.write_text("t,v\n0,1\n")
    assert _message(lambda: stream.read_u(data, 1)) == _message(lambda: io.read_u(data))


# ---------------------------------------------------------------------------------------
# Chunked writing


def test_write_csv_chunks_writes_write_csvs_bytes(tmp_path):
    rng = np.random.default_rng(0)
    cols = [np.arange(10), rng.normal(size=10), rng.normal(size=10) > 0, np.array(["a", "b,c"] * 5, dtype=object)]
    cols[1][3] = np.nan
    io.write_csv(tmp_path / "a.csv", ["k", "x", "flag", "s"], cols)
    with io.write_csv_chunks(tmp_path / "b.csv", ["k", "x", "flag", "s"]) as w:
        for k0 in (0, 1, 4, 9):
            k1 = {0: 1, 1: 4, 4: 9, 9: 10}[k0]
            w.write([c[k0:k1] for c in cols])
    assert _bytes(tmp_path / "b.csv") == _bytes(tmp_path / "a.csv")


def test_write_csv_chunks_leaves_nothing_on_an_error(tmp_path):
    with pytest.raises(RuntimeError):
        with io.write_csv_chunks(tmp_path / "b.csv", ["a"]) as w:
            w.write([np.arange(3)])
            raise RuntimeError("stop")
    assert os.listdir(tmp_path) == []
    with pytest.raises(ValueError, match="appears twice"):
        with io.write_csv_chunks(tmp_path / "b.csv", ["a", "a"]):
            pass
    assert os.listdir(tmp_path) == []


# ---------------------------------------------------------------------------------------
# The plot buffer


def test_plot_buffer_keeps_every_row_of_a_short_stream():
    buf = stream.PlotBuffer(50, {"x": ("var", True)})
    rng = np.random.default_rng(1)
    x, var = rng.normal(size=(50, 2)), rng.uniform(size=(50, 2))
    for k0 in range(0, 50, 7):
        buf.add({"t": np.arange(k0, min(50, k0 + 7)) * 0.5, "x": x[k0:k0 + 7], "var": var[k0:k0 + 7]})
    kept = buf.arrays()
    assert buf.stride == 1 and buf.note() == ""
    assert np.array_equal(kept["x"], x) and np.array_equal(kept["var"], var)
    assert np.array_equal(kept["t"], np.arange(50) * 0.5)


@pytest.mark.parametrize("chunk", [1, 7, 64, 1000, 5000])
def test_plot_buffer_keeps_the_range_of_each_group_of_rows(chunk):
    # min/max decimation, checked against groups formed here from the whole stream
    N, cap = 5000, 301
    rng = np.random.default_rng(2)
    t = np.arange(N) * 0.1
    x = np.cumsum(rng.normal(size=(N, 2)), axis=0)
    x[1234, 1] = 1e6  # a single peak is kept whatever the grouping
    sd = rng.uniform(0.1, 1.0, size=(N, 2))
    y = np.sin(0.5 * np.arange(N))  # period 12.6: every s-th sample would alias
    y[700] = np.nan  # a missing value does not blank its group
    buf = stream.PlotBuffer(cap, {"x": ("sd", False)})
    for k0 in range(0, N, chunk):
        buf.add({"t": t[k0:k0 + chunk], "x": x[k0:k0 + chunk], "sd": sd[k0:k0 + chunk], "y": y[k0:k0 + chunk]})
    kept = buf.arrays()
    s = buf.stride
    assert s & (s - 1) == 0 and s > 1
    groups = [np.arange(a, min(N, a + s)) for a in range(1, N, s)]  # row 0 alone, then s rows each
    assert (cap - 1) // 4 < len(groups) <= (cap - 1) // 2  # as many groups as fit
    assert kept["t"].shape[0] == 1 + 2 * len(groups) <= cap
    assert kept["t"][0] == 0.0 and np.array_equal(kept["x"][0], x[0]) and np.array_equal(kept["sd"][0], sd[0])
    lo, hi = kept["x"][1::2], kept["x"][2::2]
    for g, rows in enumerate(groups):
        assert kept["t"][1 + 2 * g] == t[rows[0]] and kept["t"][2 + 2 * g] == t[rows[-1]]
        assert np.array_equal(lo[g], x[rows].min(axis=0)) and np.array_equal(hi[g], x[rows].max(axis=0))
        assert kept["y"][1 + 2 * g] == np.nanmin(y[rows]) and kept["y"][2 + 2 * g] == np.nanmax(y[rows])
        # the band's lower edge of the low row and upper edge of the high row are the group's extremes
        edge_lo = (x[rows] - 2 * sd[rows]).min(axis=0)
        edge_hi = (x[rows] + 2 * sd[rows]).max(axis=0)
        np.testing.assert_allclose(lo[g] - 2 * kept["sd"][1 + 2 * g], edge_lo, rtol=0, atol=1e-12)
        np.testing.assert_allclose(hi[g] + 2 * kept["sd"][2 + 2 * g], edge_hi, rtol=0, atol=1e-12)
    assert kept["x"][:, 1].max() == 1e6
    assert buf.note() == f" (min and max of every {s} of {N} samples)"


def test_plot_of_a_short_record_is_the_one_shot_figure(tmp_path, record, paper_sim):
    d, est = _one_shot_estimate(paper_sim.system, record, tmp_path / "a.csv", "mkf", paper_sim.prior_x0,
                                paper_sim.prior_P0)
    fig = plots.estimate_figure(d.t, est, paper_sim.system, truth=d.x, clean=d.x_clean, title="paper-sim: mkf")
    plots.save_figure(fig, tmp_path / "a.png", clear=True)
    run = stream.estimate_file(paper_sim.system, record, tmp_path / "b.csv", "mkf", x0=paper_sim.prior_x0,
                               P0=paper_sim.prior_P0, plot=tmp_path / "b.png", title="paper-sim: mkf", chunk_rows=7)
    assert run.plot_stride == 1
    assert _bytes(tmp_path / "b.png") == _bytes(tmp_path / "a.png")


def test_plot_of_a_long_record_is_drawn_from_a_bounded_buffer(tmp_path, record, paper_sim):
    run = stream.estimate_file(paper_sim.system, record, tmp_path / "b.csv", "kf", plot=tmp_path / "b.png",
                               chunk_rows=10, plot_rows=64)
    assert run.plot_stride == 16  # room for 31 groups of rows 1..249: 16 of 16 rows (32 of 8 would not fit)
    assert _bytes(tmp_path / "b.png")[:8] == b"\x89PNG\r\n\x1a\n"


# ---------------------------------------------------------------------------------------
# Memory


def _peak_bytes(call):
    tracemalloc.start()
    try:
        call()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_what_the_pipeline_holds_does_not_grow_with_the_record(tmp_path, paper_sim):
    # the same rows, 4x as many of them: the peak of Python allocations stays put (the
    # one-shot path's grows fourfold)
    peaks = []
    for N in (3000, 12000):
        traj = sandlash.simulate(paper_sim.system, np.resize(paper_sim.u, N), seed=1, x0=paper_sim.x0)
        data = tmp_path / f"d{N}.csv"
        io.write_csv(data, ["u", "y"], [traj.u, traj.y[:, 0]])
        peaks.append(_peak_bytes(lambda: stream.estimate_file(paper_sim.system, data, tmp_path / "e.csv", "kf",
                                                              chunk_rows=500)))
    assert peaks[1] < 1.3 * peaks[0], peaks


# ---------------------------------------------------------------------------------------
# The command line


def test_cli_estimate_writes_the_one_shot_file(tmp_path, record, paper_sim, capsys):
    a = tmp_path / "a.csv"
    _one_shot_estimate(paper_sim.system, record, a, "mkf", paper_sim.prior_x0, paper_sim.prior_P0)
    assert cli.main(["estimate", "paper-sim", "--data", str(record), "--method", "mkf", "--out",
                     str(tmp_path / "b.csv")]) == 0
    assert _bytes(tmp_path / "b.csv") == _bytes(a)
    out = capsys.readouterr().out
    assert "mkf on 250 steps" in out and "RMSE against the actual states" in out


def test_cli_estimate_error_on_a_late_line_leaves_no_file(tmp_path, capsys):
    data = tmp_path / "d.csv"
    data.write_text("u,y\n" + "0.5,0.1\n" * 70000 + "0.5,zz\n")
    assert cli.main(["estimate", "paper-sim", "--data", str(data), "--out", str(tmp_path / "e.csv")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    expected = _message(lambda: io.read_data(data, sandlash.scenarios.paper_sim().system))
    assert "line 70002, column 'y'" in expected
    assert err == [f"sandlash: error: {expected}"]
    assert sorted(os.listdir(tmp_path)) == ["d.csv"]


# ---------------------------------------------------------------------------------------
# Inputs and noise a chunk at a time

SPECS = [InputSpec("sine", {"amplitude": 5.0, "omega": 0.05}), InputSpec("sine", {"phase": 0.3, "offset": -1}),
         InputSpec("square-plus-sine", {}), InputSpec("square-plus-sine", {"square_period": 7, "sine_period": 3.5}),
         InputSpec("random-steps", {"seed": 4}), InputSpec("random-steps", {"min_hold": 1, "max_hold": 3, "seed": 9}),
         InputSpec("random-binary", {}), InputSpec("random-binary", {"min_hold": 2, "max_hold": 40, "seed": 2})]


def test_every_input_generator_has_a_chunked_form():
    assert {s.kind for s in SPECS} == set(GENERATORS)


@pytest.mark.parametrize("spec", SPECS, ids=lambda s: s.kind)
def test_input_chunks_are_the_generated_input(spec):
    for steps in (0, 1, 997):
        whole = spec.generate(steps)
        for chunk in CHUNKS:
            parts = list(stream.input_chunks(spec, steps, chunk))
            assert all(p.shape[0] <= chunk for p in parts)
            got = np.concatenate(parts) if parts else np.zeros(0)
            assert np.array_equal(got, whole), (steps, chunk)


def test_input_chunks_check_the_parameters_as_generate_does():
    spec = InputSpec("random-steps", {"min_hold": 5, "max_hold": 2})
    with pytest.raises(ValueError) as expected:
        spec.generate(10)
    with pytest.raises(ValueError) as got:
        list(stream.input_chunks(spec, 10))
    assert str(got.value) == str(expected.value)


@pytest.mark.parametrize("diagonal", [True, False])
def test_noise_stream_is_the_one_shot_draw(paper_sim, diagonal):
    # diagonal Q and R (paper-sim), and full ones, with blocks smaller than the record
    system = paper_sim.system if diagonal else random_system(np.random.default_rng(5), 2, 3, 2)
    N = 2500
    w, r = _draw(system, N, 11)
    for chunk in CHUNKS:
        noise = stream.NoiseStream(system, N, 11, block=1024)
        parts = [noise.take(min(chunk, N - k0)) for k0 in range(0, N, chunk)]
        assert np.array_equal(np.vstack([p[0] for p in parts]), w), chunk
        assert np.array_equal(np.vstack([p[1] for p in parts]), r), chunk
    with pytest.raises(ValueError, match="more rows"):
        noise.take(1)


def _draw(system, N, seed):
    from sandlash.simulate import draw_noise

    return draw_noise(system, N, seed)


# ---------------------------------------------------------------------------------------
# Simulate


def _one_shot_simulation(system, u, seed, x0, path):
    traj = sandlash.simulate(system, u, seed=seed, x0=x0)
    io.write_trajectory(path, traj, system)
    return traj


@pytest.mark.parametrize("spec", [SPECS[0], SPECS[5]], ids=["sine", "random-steps"])
def test_simulate_file_is_the_one_shot_file_for_every_chunk_size(tmp_path, paper_sim, spec):
    N = 1500
    _one_shot_simulation(paper_sim.system, spec.generate(N), 7, paper_sim.x0, tmp_path / "a.csv")
    for chunk in CHUNKS:
        run = stream.simulate_file(paper_sim.system, tmp_path / "b.csv", stream.input_chunks(spec, N, chunk), N,
                                   seed=7, x0=paper_sim.x0, chunk_rows=chunk)
        assert run.steps == N
        assert _bytes(tmp_path / "b.csv") == _bytes(tmp_path / "a.csv"), chunk


@pytest.mark.parametrize("N", [1024 * 4 + 1, 1024 * 5 - 1, 1024 * 2])
def test_simulate_file_with_full_noise_covariances_and_two_outputs(tmp_path, monkeypatch, N):
    # Q and R not diagonal: the noise goes through the matrix product in blocks (of
    # 1024 rows here); the record spans several, so the blocks' products must be the
    # one-shot product's rows
    monkeypatch.setattr(stream, "NOISE_BLOCK", 1024)
    system = random_system(np.random.default_rng(8), 2, 2, 2)
    u = np.sin(0.01 * np.arange(N))
    _one_shot_simulation(system, u, 3, None, tmp_path / "a.csv")
    stream.simulate_file(system, tmp_path / "b.csv", [u[:10], u[10:3001], u[3001:]], N, seed=3, chunk_rows=700)
    assert _bytes(tmp_path / "b.csv") == _bytes(tmp_path / "a.csv")


def test_simulate_file_of_no_steps_and_of_too_short_an_input(tmp_path, paper_sim):
    _one_shot_simulation(paper_sim.system, np.zeros(0), 0, None, tmp_path / "a.csv")
    stream.simulate_file(paper_sim.system, tmp_path / "b.csv", [], 0)
    assert _bytes(tmp_path / "b.csv") == _bytes(tmp_path / "a.csv")
    with pytest.raises(ValueError, match="the input holds 5 samples, 6 were to be simulated"):
        stream.simulate_file(paper_sim.system, tmp_path / "c.csv", [np.zeros(5)], 6)
    with pytest.raises(ValueError, match=r"u\[3\] is inf"):
        stream.simulate_file(paper_sim.system, tmp_path / "c.csv", [np.array([0, 0, 0, np.inf])], 4, chunk_rows=2)
    assert not (tmp_path / "c.csv").exists()


def test_cli_simulate_writes_the_one_shot_file(tmp_path, paper_sim, capsys):
    _one_shot_simulation(paper_sim.system, paper_sim.u, 5, paper_sim.x0, tmp_path / "a.csv")
    assert cli.main(["simulate", "paper-sim", "--seed", "5", "--out", str(tmp_path / "b.csv")]) == 0
    assert _bytes(tmp_path / "b.csv") == _bytes(tmp_path / "a.csv")
    assert f"{paper_sim.u.shape[0]} steps of paper-sim" in capsys.readouterr().out


def test_cli_simulate_with_an_input_file(tmp_path, paper_sim, capsys):
    u = InputSpec("random-binary", {"seed": 1}).generate(400)
    io.write_csv(tmp_path / "u.csv", ["t", "u"], [np.arange(400) * 0.1, u])
    _one_shot_simulation(paper_sim.system, io.read_u(tmp_path / "u.csv")[:300], 2, paper_sim.x0, tmp_path / "a.csv")
    assert cli.main(["simulate", "paper-sim", "--input", str(tmp_path / "u.csv"), "--steps", "300", "--seed", "2",
                     "--out", str(tmp_path / "b.csv")]) == 0
    assert _bytes(tmp_path / "b.csv") == _bytes(tmp_path / "a.csv")
    capsys.readouterr()
    assert cli.main(["simulate", "paper-sim", "--input", str(tmp_path / "u.csv"), "--steps", "401",
                     "--out", str(tmp_path / "c.csv")]) == 2
    assert capsys.readouterr().err.strip() == f"sandlash: error: --steps 401 but {tmp_path / 'u.csv'} holds only " \
                                              f"400 rows of u"
    (tmp_path / "u.csv").write_text("u\n1\n2\nx\n")
    expected = _message(lambda: io.read_u(tmp_path / "u.csv"))
    assert cli.main(["simulate", "paper-sim", "--input", str(tmp_path / "u.csv"), "--out", str(tmp_path / "c.csv")]) == 2
    assert capsys.readouterr().err.strip() == f"sandlash: error: {expected}"
    assert not (tmp_path / "c.csv").exists()


# ---------------------------------------------------------------------------------------
# Track


def _one_shot_track(system, data, out, *, drift, track_m2, alarm, sigmas, x0, P0):
    """What `sandlash track` wrote before it streamed: sandlash.track on the whole
    record, first_alarm, and the columns written at once."""
    d = io.read_data(data, system)
    res = sandlash.track(system, d.u, d.y, drift=drift, track_m2=track_m2, x0=x0, P0=P0)
    t = d.t if d.t is not None else res.t
    first = sandlash.first_alarm(res, alarm, sigmas) if alarm is not None else None
    N = res.steps
    header = ["k", "t", "d1", "d1_std", "d2", "d2_std"]
    columns = [np.arange(N), t, res.d1, res.d1_std, res.d2, res.d2_std]
    if track_m2:
        header += ["m2", "m2_std"]
        columns += [res.m2, res.m2_std]
    header += ["gap", "gap_std"]
    columns += [res.gap, res.gap_std]
    if alarm is not None:
        header.append("alarm")
        columns.append((np.arange(N) >= first) if first is not None else np.zeros(N, dtype=bool))
    io.write_csv(out, header, columns)
    return res, first


@pytest.fixture(scope="module")
def wear_record(tmp_path_factory, paper_sim):
    """300 rows of paper-sim with d1 growing from 0.01 to 0.4 (a wearing gear)."""
    path = tmp_path_factory.mktemp("wear") / "wear.csv"
    N = 300
    traj = sandlash.simulate_wear(paper_sim.system, paper_sim.u[:N], d1=np.linspace(0.01, 0.4, N), seed=3,
                                  x0=paper_sim.x0)
    io.write_trajectory(path, traj, paper_sim.system)
    return path


@pytest.mark.parametrize("track_m2,alarm", [(False, None), (True, 0.05), (False, 10.0)])
def test_track_file_is_the_one_shot_file_for_every_chunk_size(tmp_path, wear_record, paper_sim, track_m2, alarm):
    kw = dict(drift=2e-3, track_m2=track_m2, x0=paper_sim.prior_x0, P0=paper_sim.prior_P0)
    a = tmp_path / "a.csv"
    res, first = _one_shot_track(paper_sim.system, wear_record, a, alarm=alarm, sigmas=2.0, **kw)
    if alarm == 0.05:
        assert first is not None and 200 < first < 299  # raised late in the record: the column turns to 1
    for chunk in CHUNKS:
        run = stream.track_file(paper_sim.system, wear_record, tmp_path / "b.csv", alarm=alarm, chunk_rows=chunk, **kw)
        assert _bytes(tmp_path / "b.csv") == _bytes(a), chunk
        assert run.alarm == first and run.steps == 300
        assert run.last["gap"] == res.gap[-1] and run.last["d2_std"] == res.d2_std[-1]
        assert run.tracked == res.tracked
        if first is not None:
            assert run.alarm_time == io.read_data(wear_record, paper_sim.system).t[first]


def test_track_plot_of_a_short_record_is_the_one_shot_figure(tmp_path, record, paper_sim):
    kw = dict(drift=1e-3, track_m2=False, x0=paper_sim.prior_x0, P0=paper_sim.prior_P0)
    res, first = _one_shot_track(paper_sim.system, record, tmp_path / "a.csv", alarm=0.05, sigmas=2.0, **kw)
    t = io.read_data(record, paper_sim.system).t
    plots.save_figure(plots.track_figure(res, width=0.05, alarm=first, t=t, title="gap"), tmp_path / "a.png",
                      clear=True)
    run = stream.track_file(paper_sim.system, record, tmp_path / "b.csv", alarm=0.05, plot=tmp_path / "b.png",
                            title="gap", chunk_rows=9, **kw)
    assert run.plot_stride == 1
    assert _bytes(tmp_path / "b.png") == _bytes(tmp_path / "a.png")
    run = stream.track_file(paper_sim.system, record, tmp_path / "c.csv", alarm=0.05, plot=tmp_path / "c.png",
                            title="gap", chunk_rows=9, plot_rows=100, **kw)
    assert run.plot_stride == 8 and _bytes(tmp_path / "c.csv") == _bytes(tmp_path / "a.csv")


def test_cli_track_error_in_the_record_leaves_no_file(tmp_path, capsys):
    data = tmp_path / "d.csv"
    data.write_text("u,y\n" + "0.5,0.1\n" * 100 + "0.5\n")
    expected = _message(lambda: io.read_data(data, sandlash.scenarios.paper_sim().system))
    assert cli.main(["track", "paper-sim", "--data", str(data), "--out", str(tmp_path / "t.csv")]) == 2
    assert capsys.readouterr().err.strip() == f"sandlash: error: {expected}"
    assert sorted(os.listdir(tmp_path)) == ["d.csv"]


def test_cli_simulate_with_an_input_from_a_pipe(tmp_path, paper_sim, capsys):
    # a pipe can be read once: its column is held (8 bytes a row) rather than read twice
    import threading

    u = InputSpec("sine", {"omega": 0.2}).generate(500)
    io.write_csv(tmp_path / "u.csv", ["u"], [u])
    _one_shot_simulation(paper_sim.system, u, 1, paper_sim.x0, tmp_path / "a.csv")
    fifo = tmp_path / "u.fifo"
    os.mkfifo(fifo)
    text = _bytes(tmp_path / "u.csv")

    def feed():
        with open(fifo, "wb") as f:
            f.write(text)

    writer = threading.Thread(target=feed)
    writer.start()
    try:
        assert cli.main(["simulate", "paper-sim", "--input", str(fifo), "--seed", "1", "--out",
                         str(tmp_path / "b.csv")]) == 0
    finally:
        writer.join(timeout=10)
    assert _bytes(tmp_path / "b.csv") == _bytes(tmp_path / "a.csv")


@pytest.mark.parametrize("fault, column, expected", [
    ("k repeats", "k", "k repeats"),
    ("k goes backwards", "k", "k goes backwards"),
    ("t goes backwards", "t", "t goes backwards"),
])
def test_the_order_checks_see_across_chunk_boundaries(tmp_path, fault, column, expected):
    # the fault sits exactly on the boundary between chunks of 3 rows (rows 3 and 4,
    # lines 4 and 5): each chunk alone is in order
    sc = sandlash.scenarios.paper_sim()
    dt = sc.system.dt
    k = list(range(8))
    t = [i * dt for i in range(8)]
    if fault == "k repeats":
        k[3:] = [2, 3, 4, 5, 6]
    elif fault == "k goes backwards":
        k[3:] = [1, 2, 3, 4, 5]
    else:
        t[3:] = [t[1], t[2], t[3], t[4], t[5]]
    text = "k,t,u,y\n" + "".join(f"{a},{b!r},0.5,0.1\n" for a, b in zip(k, t))
    data = tmp_path / "d.csv"
    data.write_text(text)
    with pytest.raises(InputError, match=expected) as info:
        stream.estimate_file(sc.system, data, tmp_path / "e.csv", "kf", chunk_rows=3)
    assert f"line 5, column '{column}'" in str(info.value) and "on line 4" in str(info.value)
    assert sorted(os.listdir(tmp_path)) == ["d.csv"]
    # the one-shot reader says the same
    with pytest.raises(InputError, match=expected):
        io.read_data(data, sc.system)
