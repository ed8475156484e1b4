"""Fleets on Dask (sandlash fleet identify / fleet track) and the fleet report.

Expected values come from the single-record commands run in this process (``sandlash
identify`` on the same records, ``sandlash track`` on the same records joined into one
file), from hashlib, from pyarrow reading the files directly, and from the system's true
backlash. The fleet runs on an embedded LocalCluster of 2 worker processes, and once on
a ``dask scheduler`` with two ``dask worker`` processes started here (tests marked by
the fixture ``external_cluster``).
"""

from __future__ import annotations

import hashlib
import html.parser
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from sandlash import fleet, io, scenarios
from sandlash.cli import main
from sandlash.identify import Structure
from sandlash.identify.records import play

HERE = Path(__file__).resolve().parent
SYSTEM = str(HERE.parent / "examples" / "systems" / "xaxis-identification.toml")
# the true model's parameters (the paper's X axis, as tests/test_identify.py has them)
TRUTH = np.array([0.4084, 0.0943, 0.1589, 0.2581, 0.1119, 0.9895, 0.1486, 0.4981, 0.4771, 0.63])
TRUE_GAP = 0.1119 + 0.1486
STEPS = 400  # a short record: about 2 s of identification


def _simulate(path: Path, seed: int, steps: int = STEPS) -> Path:
    assert main(["simulate", SYSTEM, "--steps", str(steps), "--seed", str(seed), "--out", str(path)]) == 0
    return path


def _csv_to_parquet(src: Path, dst: Path) -> Path:
    """The record's u, y, t as a Parquet file (float64 columns), written with pyarrow."""
    d = io.read_record(src)
    pq.write_table(pa.table({"t": d.t, "u": d.u, "y": d.y[:, 0]}), dst)
    return dst


def _summary(path: Path) -> list[dict]:
    t = pq.read_table(path).to_pydict()
    return [{k: t[k][i] for k in t} for i in range(len(t["axis"]))]


@pytest.fixture(scope="module")
def records(tmp_path_factory):
    """ax1: two records (CSV and Parquet), ax2: one, bad: a record with a text cell."""
    d = tmp_path_factory.mktemp("records")
    _simulate(d / "ax1@a.csv", 3)
    src_b = _simulate(d / "source-b.csv", 4)
    _csv_to_parquet(src_b, d / "ax1@b.parquet")
    _simulate(d / "ax2.csv", 5)
    (d / "bad.csv").write_text("u,y\n1,2\nx,3\n", encoding="utf-8")
    return d


@pytest.fixture(scope="module")
def shared_cluster():
    """A LocalCluster of 2 worker processes for the reruns (--scheduler ADDRESS), which
    saves starting an embedded one per command."""
    import logging

    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None,
                      silence_logs=logging.ERROR) as cluster:
        yield cluster.scheduler_address


@pytest.fixture(scope="module")
def identified(records, tmp_path_factory):
    """fleet identify on the embedded LocalCluster of 2 worker processes."""
    import contextlib
    import io as text_io

    out = tmp_path_factory.mktemp("fleet") / "out"
    paths = [str(records / n) for n in ("ax2.csv", "ax1@b.parquet", "bad.csv", "ax1@a.csv")]
    stdout, stderr = text_io.StringIO(), text_io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        code = main(["fleet", "identify", *paths, "--orders", "2,2", "--out", str(out), "--workers", "2"])
    return dict(out=out, code=code, paths=paths, stdout=stdout.getvalue(), stderr=stderr.getvalue())


# --- axes and records ---------------------------------------------------------------------

@pytest.mark.parametrize("name, axis", [("axis07.csv", "axis07"), ("d/axis07@2026-12-01.parquet", "axis07"),
                                        ("a.b.csv", "a.b"), ("x@y@z.csv", "x"), ("/p/q/r", "r")])
def test_the_axis_is_the_stem_or_the_part_before_the_at(name, axis):
    assert fleet.axis_name(name) == axis


@pytest.mark.parametrize("name", ["@x.csv", ".csv", "d/@2026.parquet"])
def test_a_name_without_an_axis_is_refused_naming_it(name):
    with pytest.raises(fleet.FleetError, match="gives no axis name"):
        fleet.axis_name(name)


def test_an_axis_records_are_in_name_order_and_a_record_twice_is_refused(tmp_path):
    # by file name (plain string order: ISO dates sort by time), then by the whole path
    groups = fleet.group_records(["z/b@2026-12-02.csv", "a/b@2026-12-10.csv", "c.csv", "y/b@2026-12-01.csv",
                                  "a/b@2026-12-02.csv"])
    assert groups == {"b": ["y/b@2026-12-01.csv", "a/b@2026-12-02.csv", "z/b@2026-12-02.csv", "a/b@2026-12-10.csv"],
                      "c": ["c.csv"]}
    f = tmp_path / "a.csv"
    f.write_text("u,y\n0,0\n")
    (tmp_path / "link.csv").symlink_to(f)
    with pytest.raises(fleet.FleetError, match="named twice"):
        fleet.group_records([str(f), str(tmp_path / "link.csv")])
    with pytest.raises(fleet.FleetError, match="no records"):
        fleet.group_records([])


def test_a_parquet_record_reads_as_its_csv(records):
    a = io.read_record(records / "source-b.csv")
    b = fleet.read_record(records / "ax1@b.parquet")
    np.testing.assert_array_equal(a.u, b.u)
    np.testing.assert_array_equal(a.y, b.y)
    np.testing.assert_array_equal(a.t, b.t)


@pytest.mark.parametrize("columns, expect", [
    # (the messages of sandlash.io's record reader, rows counted from 1 as in a CSV's data rows)
    ({"u": [0.0, None, 1.0], "y": [0.0, 0.0, 0.0]}, "row 2, column 'u': empty cell (null); the input u must be a "
                                                    "finite number"),
    ({"u": [0.0, 1.0, np.inf], "y": [0.0, 0.0, 0.0]}, "row 3, column 'u': inf is not finite"),
    ({"u": ["a", "b"], "y": [0.0, 0.0]}, "column 'u': the column holds string values"),
    ({"y": [0.0]}, "missing column 'u' (the input); columns found: y"),
    ({"u": [0.0, 1.0, 2.0], "y": [0.0, 0.0, 0.0], "t": [0.0, 0.02, 0.02]}, "row 3, column 't': t = 0.02 after "
                                                                           "t = 0.02 on row 2: t repeats"),
    ({"u": [0.0, 1.0, 2.0], "y": [0.0, 0.0, 0.0], "k": [0, 1, 3]}, "row 3, column 'k': k = 3 after k = 1"),
    ({"u": [0.0], "y_2": [0.0]}, "y_1 is missing"),
])
def test_a_bad_parquet_record_is_one_line_naming_file_column_and_row(tmp_path, columns, expect):
    path = tmp_path / "r.parquet"
    pq.write_table(pa.table(columns), path)
    with pytest.raises(io.InputError) as err:
        fleet.read_record(path)
    assert str(err.value).startswith(str(path)) and expect in str(err.value) and "\n" not in str(err.value)


def test_a_parquet_record_in_chunks_checks_t_across_the_chunks(tmp_path):
    t = np.arange(10) * 0.02
    t[6] = t[5]  # the second chunk of 3 rows starts at row 6
    path = tmp_path / "r.parquet"
    pq.write_table(pa.table({"u": np.zeros(10), "y": np.zeros(10), "t": t}), path)
    system = scenarios.paper_xaxis().system  # dt = 0.02, one output
    with pytest.raises(io.InputError, match="row 6"):
        list(fleet._record_chunks(str(path), system, 3))
    ok = tmp_path / "ok.parquet"
    pq.write_table(pa.table({"u": np.arange(10.0), "y": np.zeros(10), "t": np.arange(10) * 0.02}), ok)
    chunks = list(fleet._record_chunks(str(ok), system, 3))
    assert [c.start for c in chunks] == [0, 3, 6, 9]
    np.testing.assert_array_equal(np.concatenate([c.columns["u"] for c in chunks]), np.arange(10.0))


def test_a_parquet_table_round_trips_and_a_failed_write_leaves_nothing(tmp_path):
    path = tmp_path / "s.parquet"
    io.write_table_parquet(path, {"a": ["x", None], "b": [1.5, None], "c": np.array([1, 2])},
                           metadata={"sandlash.fleet": "identify"})
    t = pq.read_table(path)
    assert t.to_pydict() == {"a": ["x", None], "b": [1.5, None], "c": [1, 2]}
    assert t.schema.metadata[b"sandlash.fleet"] == b"identify"
    with pytest.raises(ValueError, match="different lengths"):
        io.write_table_parquet(tmp_path / "n.parquet", {"a": [1], "b": [1, 2]})
    schema = pa.schema([("x", pa.float64())])
    with pytest.raises(RuntimeError):
        with io.write_parquet_chunks(tmp_path / "c.parquet", schema) as w:
            w.write({"x": np.arange(3.0)})
            raise RuntimeError("stop")
    assert sorted(os.listdir(tmp_path)) == ["s.parquet"]


# --- fleet identify ---------------------------------------------------------------------------

def test_fleet_identify_writes_a_model_per_axis_and_a_row_per_record(identified, records):
    out = identified["out"]
    assert identified["code"] == 0
    assert sorted(os.listdir(out / "models")) == ["ax1.toml", "ax2.toml"]
    rows = _summary(out / "summary.parquet")
    assert [(r["axis"], os.path.basename(r["record"])) for r in rows] == [
        ("ax1", "ax1@a.csv"), ("ax1", "ax1@b.parquet"), ("ax2", "ax2.csv"), ("bad", "bad.csv")]
    for r in rows:
        assert set(fleet.IDENTIFY_COLUMNS) <= set(r)
        assert r["sha256"] == hashlib.sha256(Path(r["record"]).read_bytes()).hexdigest()
        assert r["worker"].startswith("tcp://127.0.0.1:") and r["seconds"] > 0 and r["reused"] is False
    ok = [r for r in rows if r["axis"] != "bad"]
    assert all(r["status"] == "ok" and r["error"] == "" and r["converged"] is True for r in ok)
    # every row of ax1 carries the one model's figures; the [identified] table says the same
    import tomllib
    for axis in ("ax1", "ax2"):
        table = tomllib.loads((out / "models" / f"{axis}.toml").read_text())["identified"]
        for r in (r for r in ok if r["axis"] == axis):
            assert (r["play_u"], r["play_u_std"], r["fit"]) == (table["play_u"], table["play_u_std"], table["fit"])
    # the play of the true model within 3 standard errors
    truth = play(Structure(2, 2), TRUTH)[0]
    for r in ok:
        assert abs(r["play_u"] - truth) < 3 * r["play_u_std"], r


def test_a_bad_record_is_a_failed_row_naming_the_file_and_the_others_go_on(identified):
    rows = _summary(identified["out"] / "summary.parquet")
    bad = [r for r in rows if r["axis"] == "bad"]
    assert len(bad) == 1 and bad[0]["status"] == "failed" and bad[0]["play_u"] is None
    assert bad[0]["error"].startswith(identified["paths"][2] + ", line 3, column 'u': 'x' is not a number")
    assert "\n" not in bad[0]["error"]
    assert f"sandlash: fleet: failed: {bad[0]['error']}" in identified["stderr"].splitlines()
    assert "4 records failed" not in identified["stdout"] and "1 records failed" in identified["stdout"]


def test_the_fleet_model_is_the_one_identify_makes_from_the_same_records(identified, records, tmp_path):
    # the two-record axis, its records in name order (a, then b, read from Parquet)
    out = tmp_path / "ax1.toml"
    assert main(["identify", "--data", str(records / "ax1@a.csv"), "--data", str(records / "source-b.csv"),
                 "--orders", "2,2", "--out", str(out)]) == 0
    mine = io.load_scenario(identified["out"] / "models" / "ax1.toml").system
    theirs = io.load_scenario(out).system
    assert mine == theirs


def test_a_rerun_skips_the_unchanged_axes_and_redoes_the_changed_ones(identified, records, tmp_path, shared_cluster):
    out = tmp_path / "out"
    shutil.copytree(identified["out"], out)
    before = {r["record"]: r for r in _summary(out / "summary.parquet")}
    stamp = {n: (out / "models" / n).stat().st_mtime_ns for n in ("ax1.toml", "ax2.toml")}
    # the same command: nothing identified again (the rows, their times and the models as they were)
    assert main(["fleet", "identify", *identified["paths"], "--orders", "2,2", "--out", str(out), "--scheduler",
                 shared_cluster]) == 0
    after = {r["record"]: r for r in _summary(out / "summary.parquet")}
    for record, r in after.items():
        if r["axis"] == "bad":  # a failed record has no result: it is tried again
            assert r["reused"] is False and r["status"] == "failed"
            continue
        assert r["reused"] is True and r["seconds"] == before[record]["seconds"] and r["key"] == before[record]["key"]
    assert {n: (out / "models" / n).stat().st_mtime_ns for n in stamp} == stamp
    # ax2's content changes (here: it no longer reads): ax2 alone is redone, its old model removed
    changed = tmp_path / "ax2.csv"
    changed.write_text(Path(identified["paths"][0]).read_text().replace("\n1,", "\n1,x", 1) + "oops\n")
    paths = [str(changed) if p.endswith("ax2.csv") else p for p in identified["paths"]]
    assert main(["fleet", "identify", *paths, "--orders", "2,2", "--out", str(out), "--scheduler", shared_cluster]) == 0
    rows = {r["axis"]: r for r in _summary(out / "summary.parquet")}
    assert rows["ax2"]["status"] == "failed" and rows["ax2"]["reused"] is False and str(changed) in rows["ax2"]["error"]
    assert rows["ax1"]["reused"] is True
    assert sorted(os.listdir(out / "models")) == ["ax1.toml"]


def test_other_options_are_not_reused(identified, tmp_path, shared_cluster):
    out = tmp_path / "out"
    shutil.copytree(identified["out"], out)
    # --outputs 1,1 reads two output columns, which these records lack: every record fails,
    # at once, instead of being taken from the run with --outputs 0,1
    assert main(["fleet", "identify", *identified["paths"], "--orders", "2,2", "--outputs", "1,1", "--out", str(out),
                 "--scheduler", shared_cluster]) == 0
    rows = _summary(out / "summary.parquet")
    assert all(r["status"] == "failed" and r["reused"] is False for r in rows)
    assert any("--outputs 1,1 reads two output columns" in r["error"] for r in rows)
    assert os.listdir(out / "models") == []


# --- fleet track -----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def tracked(identified, records, tmp_path_factory, shared_cluster):
    """fleet track of ax1 (two records), ax2 and ax3 (no model) on the identified models."""
    d = tmp_path_factory.mktemp("track")
    a = _simulate(d / "ax1@2026-12-01.csv", 11, 600)
    b = _simulate(d / "ax1@2026-12-02.csv", 12, 500)
    c = _simulate(d / "ax2.csv", 13, 700)
    orphan = _simulate(d / "ax3.csv", 14, 50)
    out = d / "out"
    code = main(["fleet", "track", "--models", str(identified["out"] / "models"), str(b), str(orphan), str(c), str(a),
                 "--out", str(out), "--alarm", "0.25", "--scheduler", shared_cluster])
    return dict(out=out, code=code, a=a, b=b, c=c, orphan=orphan, dir=d, models=identified["out"] / "models")


def _track_csv(tmp_path: Path, model: Path, record: Path, name: str) -> dict:
    out = tmp_path / f"{name}.csv"
    alarm = main(["track", str(model), "--data", str(record), "--out", str(out), "--alarm", "0.25"])
    assert alarm in (0, 4)  # 4: the alarm fired
    header, cols = io.read_csv(out)
    return {h: np.array([float(v) for v in cols[h]]) for h in header}


def test_fleet_track_of_one_record_is_sandlash_track(tracked, tmp_path):
    # as sandlash track, fleet track exits 4 when an alarm fired on some axis
    rows = _summary(tracked["out"] / "summary.parquet")
    assert tracked["code"] == (4 if any(r["status"] == "ok" and r["alarm"] for r in rows) else 0)
    expected = _track_csv(tmp_path, tracked["models"] / "ax2.toml", tracked["c"], "ax2")
    got = pq.read_table(tracked["out"] / "tracks" / "ax2.parquet").to_pydict()
    for name in ("k", "t", "d1", "d1_std", "d2", "d2_std", "gap", "gap_std"):
        np.testing.assert_array_equal(np.asarray(got[name], dtype=float), expected[name], err_msg=name)
    np.testing.assert_array_equal(np.asarray(got["alarm"], dtype=float), expected["alarm"])
    row = {r["axis"]: r for r in _summary(tracked["out"] / "summary.parquet")}["ax2"]
    first = int(np.argmax(expected["alarm"] > 0))
    assert expected["alarm"][first] == 1
    assert (row["alarm"], row["alarm_step"], row["alarm_row"], row["alarm_time"]) == (True, first, first,
                                                                                      expected["t"][first])
    assert (row["play"], row["play_std"]) == (expected["gap"][-1], expected["gap_std"][-1])
    assert row["steps"] == 700 and row["status"] == "ok"
    # the tracked gap is the true one, within its band
    assert abs(row["play"] - TRUE_GAP) < 4 * row["play_std"] + 0.01


def test_an_axis_records_are_tracked_in_name_order_as_one_log(tracked, tmp_path):
    # the two days joined into one file (k and t dropped: one log), tracked by sandlash track
    a, b = io.read_record(tracked["a"]), io.read_record(tracked["b"])
    joined = tmp_path / "joined.csv"
    io.write_csv(joined, ["u", "y"], [np.concatenate([a.u, b.u]), np.concatenate([a.y[:, 0], b.y[:, 0]])])
    expected = _track_csv(tmp_path, tracked["models"] / "ax1.toml", joined, "ax1")
    got = pq.read_table(tracked["out"] / "tracks" / "ax1.parquet").to_pydict()
    for name in ("k", "d1", "d1_std", "d2", "d2_std", "gap", "gap_std"):
        np.testing.assert_array_equal(np.asarray(got[name], dtype=float), expected[name], err_msg=name)
    names = [os.path.basename(r) for r in got["record"]]
    assert names == ["ax1@2026-12-01.csv"] * 600 + ["ax1@2026-12-02.csv"] * 500
    assert got["row"] == list(range(600)) + list(range(500))
    np.testing.assert_array_equal(got["t"], np.concatenate([a.t, b.t]))  # each record's own t
    row = {r["axis"]: r for r in _summary(tracked["out"] / "summary.parquet")}["ax1"]
    assert (row["records"], row["steps"]) == (2, 1100)
    assert row["first_record"] == str(tracked["a"]) and row["last_record"] == str(tracked["b"])


def test_a_record_without_a_model_is_a_failed_row(tracked):
    rows = _summary(tracked["out"] / "summary.parquet")
    assert [r["axis"] for r in rows] == ["ax1", "ax2", "ax3"]
    ax3 = rows[2]
    assert ax3["status"] == "failed" and ax3["play"] is None
    assert ax3["error"].startswith(f"{tracked['orphan']}: no model for the axis ax3 (expected the system file "
                                   f"{tracked['models'] / 'ax3.toml'}")
    assert sorted(os.listdir(tracked["out"] / "tracks")) == ["ax1.parquet", "ax2.parquet"]


def test_a_track_rerun_skips_what_is_unchanged_and_redoes_a_changed_model(tracked, tmp_path, shared_cluster):
    out = tmp_path / "out"
    shutil.copytree(tracked["out"], out)
    models = tmp_path / "models"
    shutil.copytree(tracked["models"], models)
    args = ["fleet", "track", "--models", str(models), str(tracked["a"]), str(tracked["b"]), str(tracked["c"]),
            "--out", str(out), "--alarm", "0.25", "--scheduler", shared_cluster]
    assert main(args) in (0, 4)  # (4: an alarm fired) other models (another path): everything tracked again
    first = {r["axis"]: r for r in _summary(out / "summary.parquet")}
    assert not any(r["reused"] for r in first.values())
    assert main(args) in (0, 4)
    again = {r["axis"]: r for r in _summary(out / "summary.parquet")}
    assert again["ax1"]["reused"] and again["ax2"]["reused"] and again["ax1"]["seconds"] == first["ax1"]["seconds"]
    text = (models / "ax2.toml").read_text()
    (models / "ax2.toml").write_text(text + "\n# edited: another content, the same model\n")
    assert main(args) in (0, 4)
    last = {r["axis"]: r for r in _summary(out / "summary.parquet")}
    assert last["ax1"]["reused"] and not last["ax2"]["reused"]


# --- bad input: one line, exit status 2 ---------------------------------------------------------

def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("case", ["models folder missing", "unreachable scheduler", "record twice",
                                  "report of a folder without summary", "compare on an unreachable scheduler",
                                  "workers with a scheduler", "report into a file not .html"])
def test_bad_fleet_input_is_one_line_and_exit_status_2(case, tmp_path, capsys, monkeypatch, records):
    monkeypatch.setattr(fleet, "CONNECT_TIMEOUT", 1.0)
    rec = str(records / "ax2.csv")
    port = _free_port()
    args, expect = {
        "models folder missing": (["fleet", "track", "--models", str(tmp_path / "nope"), rec, "--out",
                                   str(tmp_path / "o")], f"--models {tmp_path / 'nope'} does not exist"),
        "unreachable scheduler": (["fleet", "identify", rec, "--orders", "2,2", "--out", str(tmp_path / "o"),
                                   "--scheduler", f"tcp://127.0.0.1:{port}"],
                                  f"cannot reach the Dask scheduler tcp://127.0.0.1:{port} (waited 1 s"),
        "record twice": (["fleet", "identify", rec, rec, "--orders", "2,2", "--out", str(tmp_path / "o")],
                         "is named twice"),
        "report of a folder without summary": (["report", str(tmp_path)], f"{tmp_path}: holds no summary.parquet"),
        "compare on an unreachable scheduler": (["compare", "paper-sim", "--methods", "kf", "--reference", "kf",
                                                 "--runs", "1", "--out", str(tmp_path / "c"), "--scheduler",
                                                 f"tcp://127.0.0.1:{port}"], "cannot reach the Dask scheduler"),
        "workers with a scheduler": (["fleet", "identify", rec, "--orders", "2,2", "--out", str(tmp_path / "o"),
                                      "--scheduler", f"tcp://127.0.0.1:{port}", "--workers", "2"],
                                     "--workers sets the embedded local cluster's size"),
        "report into a file not .html": (["report", str(tmp_path), "--out", str(tmp_path / "o")],
                                         f"--out {tmp_path / 'o'}: expected a file name ending in .html"),
    }[case]
    t0 = time.monotonic()
    assert main(args) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("sandlash: error: ") and expect in err[0], err
    assert time.monotonic() - t0 < 30
    assert not (tmp_path / "o").exists() and not (tmp_path / "c").exists()


def test_fleet_track_does_not_replace_the_summary_of_fleet_identify(identified, tracked, capsys, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(identified["out"], out)
    before = (out / "summary.parquet").read_bytes()
    assert main(["fleet", "track", "--models", str(out / "models"), str(tracked["c"]), "--out", str(out),
                 "--workers", "1"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err == [f"sandlash: error: {out / 'summary.parquet'} is the summary of fleet identify; fleet track would "
                   f"replace it: give fleet track another --out folder"]
    assert (out / "summary.parquet").read_bytes() == before and not (out / "tracks").exists()


# --- the report ----------------------------------------------------------------------------------

class _Page(html.parser.HTMLParser):
    """The tables (class -> rows of (row attributes, [(data-value, text)])), the images'
    sources and every href/src."""

    def __init__(self):
        super().__init__()
        self.tables, self.images, self.links, self.text = {}, [], [], []
        self._table = self._row = self._cell = None
        self._section = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        for k in ("href", "src"):
            if k in a:
                self.links.append(a[k])
        if tag == "section":
            self._section = a.get("id")
        elif tag == "table":
            self._table = self.tables.setdefault(f"{self._section}/{a['class']}", [])
        elif tag == "tr" and self._table is not None:
            self._row = (a, [])
        elif tag in ("td", "th") and self._row is not None:
            self._cell = [a.get("data-value"), ""]
        elif tag == "img":
            self.images.append(a["src"])

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self._row[1].append(tuple(self._cell))
            self._cell = None
        elif tag == "tr" and self._row is not None:
            if self._row[1] and self._row[1][0][0] is not None:  # not the header
                self._table.append(self._row)
            self._row = None
        elif tag == "table":
            self._table = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell[1] += data
        self.text.append(data)


def test_the_report_page_holds_the_summaries(identified, tracked, tmp_path):
    page_path = tmp_path / "report.html"
    assert main(["report", str(identified["out"]), str(tracked["out"]), "--out", str(page_path)]) == 0
    page = _Page()
    page.feed(page_path.read_text(encoding="utf-8"))
    # self-contained: every source is an embedded PNG, no other reference
    assert len(page.images) == 3 and all(s.startswith("data:image/png;base64,") for s in page.images)
    import base64
    for s in page.images:
        assert base64.b64decode(s.split(",", 1)[1])[:8] == b"\x89PNG\r\n\x1a\n"
    assert all(link.startswith("data:") for link in page.links)
    # identified play: one row per axis that has a model, the values of the summary
    ident = _summary(identified["out"] / "summary.parquet")
    rows = page.tables["identify-0/play"]
    assert [r[0]["data-axis"] for r in rows] == ["ax1", "ax2"]
    for attrs, cells in rows:
        mine = [r for r in ident if r["axis"] == attrs["data-axis"]]
        assert int(cells[1][0]) == len(mine)
        assert float(cells[2][0]) == mine[0]["play_u"] and float(cells[3][0]) == mine[0]["play_u_std"]
        assert cells[2][1] == f"{mine[0]['play_u']:.4g}"
    # tracked play and alarms
    track = {r["axis"]: r for r in _summary(tracked["out"] / "summary.parquet")}
    alarms = page.tables["track-1/alarms"]
    assert sorted(r[0]["data-axis"] for r in alarms) == sorted(a for a, r in track.items() if r["alarm"])
    assert alarms, "the 0.25 width is below the true gap: the alarm fires"
    for attrs, cells in alarms:
        r = track[attrs["data-axis"]]
        assert (int(cells[1][0]), float(cells[2][0]), cells[3][0], int(cells[4][0])) == \
            (r["alarm_step"], r["alarm_time"], r["alarm_record"], r["alarm_row"])
    play_rows = {r[0]["data-axis"]: r[1] for r in page.tables["track-1/play"]}
    assert set(play_rows) == {"ax1", "ax2"}
    for axis, cells in play_rows.items():
        assert (float(cells[3][0]), float(cells[4][0])) == (track[axis]["play"], track[axis]["play_std"])
    # the failed records and their errors, from both folders
    failed = page.tables["failed/failed"]
    got = {(r[0]["data-axis"], r[1][4][1]) for r in failed}
    want = {(r["axis"], r["error"]) for r in ident if r["status"] != "ok"} | \
        {(a, r["error"]) for a, r in track.items() if r["status"] != "ok"}
    assert got == want and len(failed) == 2


def test_the_default_report_is_written_into_the_folder(tracked, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(tracked["out"], out)
    assert main(["report", str(out)]) == 0
    text = (out / "report.html").read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>") and "Tracked play and alarms" in text


# --- on a cluster started here: dask scheduler and two dask worker processes -----------------------

@pytest.fixture(scope="module")
def external_cluster(tmp_path_factory):
    dask = shutil.which("dask", path=os.path.dirname(sys.executable)) or shutil.which("dask")
    if dask is None:
        pytest.fail("the dask command (distributed's) is not installed next to this Python")
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    logs = tmp_path_factory.mktemp("dask")
    procs = []

    def start(*args):
        log = open(logs / f"{len(procs)}.log", "w")
        procs.append((subprocess.Popen([dask, *args], stdout=log, stderr=subprocess.STDOUT, cwd=logs), log))

    try:
        start("scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard")
        for _ in range(2):
            start("worker", address, "--host", "127.0.0.1", "--nthreads", "1", "--no-dashboard", "--no-nanny")
        from distributed import Client

        deadline = time.monotonic() + 60
        while True:
            try:
                with Client(address, timeout=5) as client:
                    client.wait_for_workers(2, timeout=max(1, deadline - time.monotonic()))
                    workers = sorted(client.scheduler_info()["workers"])
                break
            except (OSError, TimeoutError):
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)
        yield address, workers
    finally:
        for proc, log in reversed(procs):
            proc.terminate()
        for proc, log in procs:
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            log.close()


def test_fleet_track_runs_on_an_existing_cluster(external_cluster, tracked, tmp_path):
    address, workers = external_cluster
    assert len(workers) == 2
    out = tmp_path / "out"
    assert main(["fleet", "track", "--models", str(tracked["models"]), str(tracked["a"]), str(tracked["b"]),
                 str(tracked["c"]), str(tracked["orphan"]), "--out", str(out), "--alarm", "0.25", "--scheduler",
                 address]) == tracked["code"]  # the same exit status (4 where an alarm fired) as on the embedded one
    rows = {r["axis"]: r for r in _summary(out / "summary.parquet")}
    local = {r["axis"]: r for r in _summary(tracked["out"] / "summary.parquet")}
    assert {r["worker"] for r in rows.values()} <= set(workers)
    for axis in ("ax1", "ax2"):  # the same numbers as on the embedded cluster
        for c in ("play", "play_std", "alarm_step", "alarm_time", "steps"):
            assert rows[axis][c] == local[axis][c]
        assert pq.read_table(out / "tracks" / f"{axis}.parquet").equals(
            pq.read_table(tracked["out"] / "tracks" / f"{axis}.parquet"))
    assert rows["ax3"]["status"] == "failed"


@pytest.mark.parametrize("with_input", [False, True])
def test_compare_on_a_cluster_gives_the_figures_of_the_threads(external_cluster, tmp_path, with_input):
    address, _ = external_cluster
    common = ["compare", "paper-sim", "--methods", "mkf,kf", "--reference", "skf", "--runs", "3", "--seed", "2"]
    if with_input:  # the column is spooled into an unnamed file here: the cluster gets its numbers
        u = tmp_path / "u.csv"
        io.write_csv(u, ["u"], [np.sin(0.05 * np.arange(300))])
        common += ["--input", str(u)]
    assert main(common + ["--out", str(tmp_path / "threads")]) == 0
    assert main(common + ["--out", str(tmp_path / "dask"), "--scheduler", address]) == 0
    header, a = io.read_csv(tmp_path / "threads" / "compare.csv")
    _, b = io.read_csv(tmp_path / "dask" / "compare.csv")
    figures = [h for h in header if "rmse" in h or "nees" in h or "nis" in h or "efficiency" in h]
    assert figures
    for h in figures:
        assert a[h] == b[h], h


def test_fleet_track_json_is_the_summary(tracked, tmp_path, shared_cluster, capsys):
    """--json prints the run's summary as one JSON object whose rows are the summary
    file's (NaN as null), and --quiet leaves stderr without bars or warnings."""
    import json

    out = tmp_path / "out"
    code = main(["fleet", "track", "--models", str(tracked["models"]), str(tracked["a"]), str(tracked["c"]),
                 "--out", str(out), "--alarm", "0.25", "--scheduler", shared_cluster, "--json", "--quiet"])
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    rows = _summary(out / "summary.parquet")
    assert summary["command"] == "fleet track" and summary["axes"] == len(rows) == 2
    assert code == (4 if summary["alarms"] else 0)
    by_axis = {r["axis"]: r for r in summary["rows"]}
    for r in rows:
        for key in ("play", "play_std", "alarm_step"):
            value = r[key]
            expected = None if isinstance(value, float) and value != value else value
            assert by_axis[r["axis"]][key] == expected
    assert captured.err == ""
