"""Records through Arrow: Parquet in and out for every command (named by ``.parquet``),
the same numbers as the CSV files; a bad Parquet record gets one line naming the file,
the row and the column; the streamed Parquet file is the one-shot one; the CSV reader
parsed by Arrow hands over to the Python parser where it is in doubt, and the numbers it
writes are repr's text."""

import csv
import os

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import sandlash
from sandlash import cli, io, stream
from sandlash.io import InputError

XAXIS = os.path.join(os.path.dirname(__file__), "..", "examples", "systems", "xaxis-identification.toml")
DT = io.load_scenario(XAXIS).system.dt


def _csv_columns(path):
    """A CSV file's columns by the csv module and float(), an empty cell as NaN."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    return {h: np.array([float(r[j]) if r[j] != "" else np.nan for r in body]) for j, h in enumerate(header)}


def _parquet_columns(path):
    table = pq.read_table(path)
    return {name: table.column(name).to_numpy(zero_copy_only=False).astype(float) for name in table.column_names}


def _same(a, b):
    assert list(a) == list(b)
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)  # NaN where NaN, else the same doubles


def _message(call):
    with pytest.raises(InputError) as info:
        call()
    return str(info.value)


@pytest.fixture(scope="module")
def records(tmp_path_factory):
    """A simulated x-axis record as CSV and as Parquet (written by simulate)."""
    folder = tmp_path_factory.mktemp("records")
    for name in ("sim.csv", "sim.parquet"):
        assert cli.main(["simulate", XAXIS, "--steps", "700", "--seed", "3", "--out", str(folder / name)]) == 0
    return folder


def test_simulate_writes_the_same_record_as_parquet(records):
    _same(_parquet_columns(records / "sim.parquet"), _csv_columns(records / "sim.csv"))
    schema = pq.read_schema(records / "sim.parquet")
    assert schema.field("k").type == pa.int64() and schema.field("zone").type == pa.int64()
    assert schema.field("u").type == pa.float64()


def test_simulate_estimate_track_take_and_write_parquet(tmp_path, records):
    u = records / "sim.parquet"
    for ext in ("csv", "parquet"):
        assert cli.main(["simulate", XAXIS, "--input", str(records / f"sim.{ext}"), "--seed", "5", "--out",
                         str(tmp_path / f"again.{ext}")]) == 0
        assert cli.main(["estimate", XAXIS, "--data", str(records / f"sim.{ext}"), "--method", "mkf", "--out",
                         str(tmp_path / f"est.{ext}")]) == 0
        assert cli.main(["track", XAXIS, "--data", str(records / f"sim.{ext}"), "--out",
                         str(tmp_path / f"track.{ext}")]) == 0
    for name in ("again", "est", "track"):
        _same(_parquet_columns(tmp_path / f"{name}.parquet"), _csv_columns(tmp_path / f"{name}.csv"))
    assert u.exists()


def test_identify_and_validate_read_parquet(tmp_path, records, capsys):
    """identify (with --validate) gives the same answer from the CSV and the Parquet
    record: the same written file, or (a 700-sample record may not determine the
    model) the same refusal."""
    outcomes = []
    for ext in ("csv", "parquet"):
        data = records / f"sim.{ext}"
        out = tmp_path / f"id_{ext}.toml"
        code = cli.main(["identify", "--data", str(data), "--orders", "2,2", "--out", str(out), "--validate",
                         str(data)])
        err = capsys.readouterr().err
        assert code in (0, 3), err
        text = out.read_text() if code == 0 else err.strip().splitlines()[-1]
        outcomes.append((code, text.replace(f"sim.{ext}", "sim.*")))
    assert outcomes[0] == outcomes[1]


def test_the_one_shot_readers_read_parquet(records):
    system = io.load_scenario(XAXIS).system
    for read in (lambda p: io.read_data(p, system), io.read_record):
        a, b = read(records / "sim.csv"), read(records / "sim.parquet")
        for field in ("u", "y", "t", "x", "x_clean"):
            va, vb = getattr(a, field), getattr(b, field)
            assert (va is None) == (vb is None)
            if va is not None:
                np.testing.assert_array_equal(va, vb)
    np.testing.assert_array_equal(io.read_u(records / "sim.parquet"), io.read_u(records / "sim.csv"))
    assert stream.u_file(records / "sim.parquet")[0] == 700


@pytest.mark.parametrize("method", ["kf", "rbpf"])
def test_streamed_parquet_is_the_one_shot_parquet(tmp_path, records, method):
    system = io.load_scenario(XAXIS).system
    d = io.read_data(records / "sim.parquet", system)
    est = sandlash.estimate(system, d.u, d.y, method)
    io.write_estimate(tmp_path / "one.parquet", est, system, d.t)
    one = pq.read_table(tmp_path / "one.parquet")
    for chunk in (1, 3, 1000):
        stream.estimate_file(system, records / "sim.parquet", tmp_path / "b.parquet", method, chunk_rows=chunk)
        assert pq.read_table(tmp_path / "b.parquet").equals(one), chunk
    # and it holds what the CSV file holds
    io.write_estimate(tmp_path / "one.csv", est, system, d.t)
    _same(_parquet_columns(tmp_path / "one.parquet"), _csv_columns(tmp_path / "one.csv"))


def _table(path, columns):
    pq.write_table(pa.table(columns), path)
    return path


BAD = {
    "u NaN": ({"u": [0.5, float("nan"), 0.5], "y": [0.1, 0.2, 0.3]},
              "row 2, column 'u': nan is not finite; the input u must be a finite number"),
    "u null": ({"u": pa.array([0.5, 0.5, None], pa.float64()), "y": [0.1, 0.2, 0.3]},
               "row 3, column 'u': empty cell (null); the input u must be a finite number"),
    "y infinite": ({"u": [0.5, 0.5, 0.5], "y": [0.1, float("-inf"), 0.3]},
                   "row 2, column 'y': -inf is not finite; a measurement must be a finite number or an empty cell "
                   "(missing)"),
    "u strings": ({"u": ["0.5", "x", "0.5"], "y": [0.1, 0.2, 0.3]},
                  "column 'u': the column holds string values; the input u must be numbers (floating point or "
                  "integer)"),
    "no y": ({"u": [0.5], "v": [0.1]}, "missing column 'y' (the measured output; 'y_1' is accepted too); columns "
                                       "found: u, v"),
    "k skips": ({"k": [0, 1, 3], "u": [0.5] * 3, "y": [0.1] * 3},
                "row 3, column 'k': k = 3 after k = 1 on row 2: k skips 1 step; expected one row per step"),
    "k floats": ({"k": [0.0, 1.0], "u": [0.5] * 2, "y": [0.1] * 2},
                 "column 'k': the column holds double values; k must be integers >= 0"),
    "t backwards": ({"t": [0.0, DT, DT / 2], "u": [0.5] * 3, "y": [0.1] * 3},
                    f"row 3, column 't': t = {DT / 2!r} after t = {DT!r} on row 2: t goes backwards"),
    "no rows": ({"u": pa.array([], pa.float64()), "y": pa.array([], pa.float64())},
                "no data rows after the header"),
}


@pytest.mark.parametrize("name", list(BAD))
def test_a_bad_parquet_record_gets_one_line_naming_the_row_and_column(tmp_path, name):
    system = io.load_scenario(XAXIS).system
    columns, expected = BAD[name]
    path = _table(tmp_path / "bad.parquet", columns)
    for call in (lambda: io.read_data(path, system), lambda: io.read_record(path),
                 lambda: stream.estimate_file(system, path, tmp_path / "e.parquet", "kf", chunk_rows=1)):
        message = _message(call)
        assert message.startswith(f"{path}") and "\n" not in message
        assert expected in message, message
    assert not (tmp_path / "e.parquet").exists()


def test_an_error_across_parquet_batches_names_the_row(tmp_path):
    u = np.zeros(5000)
    u[4321] = np.nan
    path = _table(tmp_path / "long.parquet", {"u": u, "y": np.zeros(5000)})
    system = io.load_scenario(XAXIS).system
    message = _message(lambda: stream.estimate_file(system, path, tmp_path / "e.csv", "kf", chunk_rows=1000))
    assert message == f"{path}, row 4322, column 'u': nan is not finite; the input u must be a finite number"


def test_a_file_that_is_not_parquet(tmp_path):
    path = tmp_path / "x.parquet"
    path.write_text("u,y\n1,2\n")
    assert _message(lambda: io.read_u(path)).startswith(f"{path}: not readable as Parquet: ")
    assert _message(lambda: io.read_u(tmp_path / "none.parquet")) == f"{tmp_path / 'none.parquet'}: no such file"


def test_a_failed_run_leaves_no_parquet_file(tmp_path, records):
    system = io.load_scenario(XAXIS).system
    path = _table(tmp_path / "bad.parquet", {"u": np.r_[np.zeros(3000), np.nan], "y": np.zeros(3001)})
    with pytest.raises(InputError):
        stream.estimate_file(system, path, tmp_path / "e.parquet", "kf", chunk_rows=100)
    assert sorted(os.listdir(tmp_path)) == ["bad.parquet"]


# ---------------------------------------------------------------------------------------
# CSV through Arrow

def test_the_written_numbers_are_repr_text(tmp_path):
    values = [0.0, -0.0, 1.0, -2.5, 0.1, 1 / 3, 1e-4, 9.99e-5, 1e-5, 1.5e-7, 1e-6, 9e-7, 1.1e-4, 123456789.0,
              1e10, 12345678901.5, 1e15, 1e16, 1.2345e17, 1e300, 5e-324, 2.0 ** 60, float("inf"), float("-inf"),
              float("nan"), 1.7976931348623157e308]
    rng = np.random.default_rng(5)
    values += list(rng.standard_normal(2000) * 10.0 ** rng.integers(-12, 20, 2000))
    a = np.array(values)
    k = np.arange(a.size)
    flags = a > 0
    io.write_csv(tmp_path / "a.csv", ["k", "v", "positive"], [k, a, flags])
    expected = "k,v,positive\n" + "".join(f"{i},{'' if v != v else repr(v)},{1 if f else 0}\n"
                                          for i, v, f in zip(k.tolist(), a.tolist(), flags.tolist()))
    assert (tmp_path / "a.csv").read_text() == expected
    # a lone empty cell is quoted, as the csv module writes it (a blank line is no row)
    io.write_csv(tmp_path / "b.csv", ["y"], [np.array([1.0, np.nan])])
    assert (tmp_path / "b.csv").read_text() == 'y\n1.0\n""\n'


def test_a_clean_csv_file_is_read_by_arrow_alone(tmp_path, monkeypatch):
    path = tmp_path / "u.csv"
    u = np.sin(np.arange(3000) / 7.0)
    io.write_csv(path, ["k", "u", "y"], [np.arange(3000), u, np.where(np.arange(3000) % 5, u, np.nan)])

    def python_parser(*args, **kwargs):
        raise AssertionError("the Python parser was asked")

    monkeypatch.setattr(io, "_python_column_chunks", python_parser)
    chunks = list(io.read_column_chunks(path, lambda t: [io.ColumnSpec("u", False, "u"),
                                                         io.ColumnSpec("y", True, "y")], 1000))
    assert [c.start for c in chunks] == [0, 1000, 2000] and [c.rows for c in chunks] == [1000] * 3
    np.testing.assert_array_equal(np.concatenate([c.columns["u"] for c in chunks]), u)


@pytest.mark.parametrize("odd", ['"0.5"', " 0.5 ", "+0.5", "5e-1", ".5"])
def test_the_python_parser_reads_on_where_arrow_doubts(tmp_path, odd):
    # a quoted cell deep in the file: Arrow yields the chunks before it, the Python
    # parser the rest; the numbers are the one-shot reader's
    lines = ["u,y"] + [f"{k / 10!r},{k / 100!r}" for k in range(2500)]
    lines[2200] = f"{odd},0.1"
    path = tmp_path / "odd.csv"
    path.write_text("\n".join(lines) + "\n")
    system = io.load_scenario(XAXIS).system
    want = io.read_data(path, system)
    for chunk in (1, 700, 5000):
        got = list(io.read_column_chunks(path, lambda t: io.data_columns(t, system, path)[0], chunk))
        assert [c.start for c in got] == list(range(0, 2500, chunk))
        np.testing.assert_array_equal(np.concatenate([c.columns["u"] for c in got]), want.u)
        np.testing.assert_array_equal(np.concatenate([c.columns["y"] for c in got]), want.y[:, 0])
    assert want.u[2199] == 0.5


def test_a_fault_after_many_clean_chunks_names_its_line(tmp_path):
    path = tmp_path / "late.csv"
    path.write_text("u,y\n" + "0.5,0.1\n" * 4000 + "0.5,abc\n" + "0.5,0.1\n" * 10)
    expected = f"{path}, line 4002, column 'y': 'abc' is not a number; a measurement must be a finite number or " \
               f"an empty cell (missing)"
    system = io.load_scenario(XAXIS).system
    assert _message(lambda: io.read_data(path, system)) == expected
    assert _message(lambda: list(io.read_column_chunks(path, lambda t: io.data_columns(t, system, path)[0],
                                                       1000))) == expected


def test_compare_takes_a_parquet_input(tmp_path, paper_sim):
    import dataclasses

    from sandlash.compare import compare

    u = np.round(np.random.default_rng(4).uniform(-5, 5, 600), 6)
    path = tmp_path / "u.parquet"
    io.write_csv(path, ["k", "u"], [np.arange(u.shape[0]), u])
    from_file = compare(paper_sim, "kf", runs=1, seed=1, reference="mkf", input_file=path, chunk_rows=250)
    in_memory = compare(dataclasses.replace(paper_sim, u=u, steps=u.shape[0]), "kf", runs=1, seed=1, reference="mkf")
    assert from_file.steps == 600
    np.testing.assert_array_equal(from_file.rmse_actual, in_memory.rmse_actual)


CELLS = ["0.5", "-1", "1e-3", "2.", ".5", "+0.5", " 0.25 ", "", "nan", "NaN", "inf", "-inf", "x", "1_0", '"0.5"',
         "1e999", "007", "0x1", "1d5"]


@pytest.mark.parametrize("seed", range(40))
def test_arrow_and_the_python_parser_agree_on_any_small_file(tmp_path, seed):
    # random files of random cells (numbers, spaces, quotes, empty, not numbers),
    # sometimes a k column, a blank line or a short row: the same chunks, or the same
    # message, as the Python parser alone gives
    rng = np.random.default_rng(seed)
    rows = int(rng.integers(1, 40))
    with_k = bool(rng.integers(0, 2))
    lines = ["k,u,y" if with_k else "u,y"]
    quoted = rng.random() < 0.5  # half the files without any quote, so that Arrow may read them alone
    for i in range(rows):
        u = CELLS[int(rng.integers(0, 7))] if rng.random() < 0.97 else CELLS[int(rng.integers(0, len(CELLS)))]
        y = CELLS[int(rng.integers(0, 10))] if rng.random() < 0.97 else CELLS[int(rng.integers(0, len(CELLS)))]
        k = str(i + (1 if rng.random() < 0.01 else 0))
        if not quoted:
            u, y = u.replace('"', ""), y.replace('"', "")
        lines.append(",".join(([k] if with_k else []) + [u, y]))
    if rng.random() < 0.1:
        lines.insert(int(rng.integers(1, len(lines) + 1)), "")
    if rng.random() < 0.1:
        lines[int(rng.integers(1, len(lines)))] = "0.5"
    path = tmp_path / "f.csv"
    path.write_text("\n".join(lines) + "\n")
    specs = [io.ColumnSpec("u", False, "the input u"), io.ColumnSpec("y", True, "a measurement")]
    chunk = int(rng.integers(1, 8))

    def read(reader):
        try:
            return [(c.start, {k: v.tolist() for k, v in c.columns.items()}) for c in reader()], None
        except InputError as exc:
            return None, str(exc)

    fast = read(lambda: io.read_column_chunks(path, lambda t: specs, chunk))
    python = read(lambda: io._python_column_chunks(path, specs, chunk, False, None))
    assert repr(fast) == repr(python)  # repr: NaN equal to NaN
