"""DataFrames and records: to_frame() has the columns and the numbers of the CSV files
the commands write, and a sandlash.Record (from arrays, a DataFrame or a file) gives
simulate, estimate, track and identify what its u, y and t are."""

from __future__ import annotations

import math
import os
import sys

import numpy as np
import pytest

import sandlash
from sandlash import io
from sandlash.cli import main
from sandlash.identify import identify

pd = pytest.importorskip("pandas")

EXAMPLES = os.path.join(os.path.dirname(__file__), "..", "examples", "systems")


def _csv_numbers(path):
    """Each column of a CSV file as floats (an empty cell as NaN)."""
    header, cols = io.read_csv(path)
    return header, {name: np.array([float(c) if c else math.nan for c in cols[name]]) for name in header}


def _assert_frame_is_file(frame, path):
    """The frame has the file's columns, in its order, and the same numbers."""
    header, cols = _csv_numbers(path)
    assert list(frame.columns) == header
    for name in header:
        np.testing.assert_array_equal(frame[name].to_numpy(dtype=float), cols[name], err_msg=name)


@pytest.fixture
def sim_file(tmp_path, capsys):
    path = tmp_path / "sim.csv"
    assert main(["simulate", "paper-sim", "--steps", "300", "--seed", "2", "--out", str(path)]) == 0
    capsys.readouterr()
    return path


def test_trajectory_frame_is_what_simulate_writes(sim_file, paper_sim):
    sc = paper_sim
    traj = sandlash.simulate(sc.system, sc.input.generate(300), seed=2, x0=sc.x0)
    frame = traj.to_frame(sc.system)
    _assert_frame_is_file(frame, sim_file)
    # the integers stay integers: the step and the zone
    assert frame["k"].dtype.kind == "i" and frame["zone"].dtype.kind == "i"
    np.testing.assert_array_equal(frame["k"], np.arange(300))
    np.testing.assert_array_equal(frame["zone"], traj.zone)


def test_estimate_frame_is_what_estimate_writes(sim_file, tmp_path, capsys, paper_sim):
    sc = paper_sim
    out = tmp_path / "est.csv"
    assert main(["estimate", "paper-sim", "--data", str(sim_file), "--method", "skf", "--out", str(out)]) == 0
    data = io.read_data(sim_file, sc.system)
    est = sandlash.estimate(sc.system, data.u, data.y, "skf", x0=sc.prior_x0, P0=sc.prior_P0)
    frame = est.to_frame(sc.system, t=data.t)
    _assert_frame_is_file(frame, out)
    assert frame["updated"].dtype == bool
    # without t the time is k dt
    np.testing.assert_allclose(est.to_frame(sc.system)["t"], np.arange(300) * sc.system.dt, rtol=0, atol=1e-12)


@pytest.fixture
def worn_file(tmp_path, paper_sim):
    """A record of paper-sim whose d1 grows from 0.01 to 0.4 (a wearing gear)."""
    sc = paper_sim
    traj = sandlash.simulate_wear(sc.system, sc.input.generate(300), d1=np.linspace(0.01, 0.4, 300), seed=2,
                                  x0=sc.x0)
    path = tmp_path / "worn.csv"
    io.write_trajectory(path, traj, sc.system)
    return path


@pytest.mark.parametrize("m2", [False, True])
def test_track_frame_is_what_track_writes(worn_file, tmp_path, capsys, paper_sim, m2):
    sc = paper_sim
    out = tmp_path / "track.csv"
    argv = ["track", "paper-sim", "--data", str(worn_file), "--out", str(out), "--drift", "3e-3",
            "--alarm", "0.1"] + (["--track-m2"] if m2 else [])
    status = main(argv)
    data = io.read_data(worn_file, sc.system)
    tr = sandlash.track(sc.system, data.u, data.y, x0=sc.prior_x0, P0=sc.prior_P0, drift=3e-3, track_m2=m2)
    frame = tr.to_frame(alarm=0.1)
    _assert_frame_is_file(frame, out)
    assert ("m2" in frame.columns) is m2
    # the gap passes the width within the record, so the alarm column changes
    first = sandlash.first_alarm(tr, 0.1)
    assert first is not None and 0 < first < 300
    np.testing.assert_array_equal(frame["alarm"], np.arange(300) >= first)
    assert frame["alarm"].dtype == bool
    assert status == 4  # the alarm fired
    # no width, no alarm column
    assert "alarm" not in tr.to_frame().columns


def test_polars_frames_have_the_same_columns(paper_sim):
    pl = pytest.importorskip("polars")
    sc = paper_sim
    traj = sandlash.simulate(sc.system, sc.input.generate(50), seed=0, x0=sc.x0)
    frame = traj.to_frame(sc.system, polars=True)
    assert isinstance(frame, pl.DataFrame)
    expected = traj.to_frame(sc.system)
    assert frame.columns == list(expected.columns)
    for name in frame.columns:
        np.testing.assert_array_equal(frame[name].to_numpy(), expected[name].to_numpy())
    rec = sandlash.Record.from_frame(frame)
    np.testing.assert_array_equal(rec.u, traj.u)
    np.testing.assert_array_equal(rec.y, traj.y)


def test_without_pandas_to_frame_says_what_to_install(monkeypatch, paper_sim):
    sc = paper_sim
    traj = sandlash.simulate(sc.system, sc.input.generate(5), seed=0)
    monkeypatch.setitem(sys.modules, "pandas", None)  # import pandas now fails
    with pytest.raises(ImportError, match=r"pip install pandas \(or sandlash\[pandas\]\)"):
        traj.to_frame(sc.system)


# --- Record -------------------------------------------------------------------------------

def test_a_record_from_a_frame_gives_the_api_the_arrays(sim_file, paper_sim):
    sc = paper_sim
    frame = pd.read_csv(sim_file)
    rec = sandlash.Record.from_frame(frame)
    data = io.read_data(sim_file, sc.system)
    np.testing.assert_array_equal(rec.u, data.u)
    np.testing.assert_array_equal(rec.y, data.y)
    np.testing.assert_array_equal(rec.t, data.t)
    assert rec.dt == pytest.approx(sc.system.dt, rel=1e-12) and rec.steps == 300 and rec.p == 1

    est = sandlash.estimate(sc.system, rec, method="mkf", x0=sc.prior_x0, P0=sc.prior_P0)
    ref = sandlash.estimate(sc.system, data.u, data.y, "mkf", x0=sc.prior_x0, P0=sc.prior_P0)
    np.testing.assert_array_equal(est.x, ref.x)
    np.testing.assert_array_equal(est.P, ref.P)

    traj = sandlash.simulate(sc.system, rec, seed=5, x0=sc.x0)
    np.testing.assert_array_equal(traj.y, sandlash.simulate(sc.system, data.u, seed=5, x0=sc.x0).y)

    tr = sandlash.track(sc.system, rec, x0=sc.prior_x0, P0=sc.prior_P0)
    ref_tr = sandlash.track(sc.system, data.u, data.y, x0=sc.prior_x0, P0=sc.prior_P0)
    np.testing.assert_array_equal(tr.gap, ref_tr.gap)
    np.testing.assert_array_equal(tr.t, data.t)  # the record's own time


def test_a_record_from_named_columns_of_a_frame_and_a_file(tmp_path):
    sc = io.load_scenario(os.path.join(EXAMPLES, "xaxis-motor-load.toml"))
    system = sc.system
    assert system.p == 2
    u = sc.input.generate(200) if sc.input is not None else np.sin(np.arange(200) / 10)
    traj = sandlash.simulate(system, u, seed=1, x0=sc.x0)
    t0 = 100.0  # a record need not start at 0
    frame = pd.DataFrame({"time": t0 + traj.t, "cmd": traj.u, "motor": traj.y[:, 0], "load": traj.y[:, 1],
                          "other": np.zeros(200)})
    frame.loc[7, "load"] = np.nan  # a missing measurement
    rec = sandlash.Record.from_frame(frame, u="cmd", y=["motor", "load"], t="time", name="axis07")
    assert rec.name == "axis07" and rec.p == 2
    np.testing.assert_array_equal(rec.u, traj.u)
    np.testing.assert_array_equal(rec.y[:, 0], traj.y[:, 0])
    assert np.isnan(rec.y[7, 1]) and rec.y[8, 1] == traj.y[8, 1]
    assert rec.dt == pytest.approx(system.dt, rel=1e-9)
    y = traj.y.copy()
    y[7, 1] = np.nan
    est = sandlash.estimate(system, rec, method="skf", x0=sc.prior_x0, P0=sc.prior_P0)
    np.testing.assert_array_equal(est.x, sandlash.estimate(system, traj.u, y, "skf", x0=sc.prior_x0,
                                                           P0=sc.prior_P0).x)
    # the same columns from a file
    path = tmp_path / "axis07.csv"
    io.write_csv(path, list(frame.columns), [frame[c].to_numpy() for c in frame.columns])
    from_file = sandlash.Record.from_file(path, u="cmd", y=["motor", "load"], t="time")
    assert from_file.name == str(path)
    for field in ("u", "y", "t"):
        np.testing.assert_array_equal(getattr(from_file, field), getattr(rec, field))
    # and back to a frame, with the CSV names
    back = rec.to_frame()
    assert list(back.columns) == ["t", "u", "y_1", "y_2"]
    np.testing.assert_array_equal(back["y_2"].to_numpy(), rec.y[:, 1])


def test_from_file_finds_the_columns_read_record_finds(sim_file):
    rec = sandlash.Record.from_file(sim_file)
    data = io.read_record(sim_file)
    np.testing.assert_array_equal(rec.u, data.u)
    np.testing.assert_array_equal(rec.y, data.y)
    np.testing.assert_array_equal(rec.t, data.t)


def test_pandas_missing_values_are_missing_measurements():
    frame = pd.DataFrame({"u": [0.0, 1.0, 2.0], "y": pd.array([0.5, None, 1.5], dtype="Float64")})
    rec = sandlash.Record.from_frame(frame)
    assert rec.t is None and rec.dt is None
    assert np.isnan(rec.y[1, 0]) and rec.y[2, 0] == 1.5


def test_identify_takes_records_and_their_sample_time(tmp_path, capsys):
    toml = os.path.join(EXAMPLES, "xaxis-identification.toml")
    path = tmp_path / "rig.csv"
    assert main(["simulate", toml, "--steps", "600", "--seed", "3", "--out", str(path)]) == 0
    data = io.read_record(path)
    theta0 = np.array([0.4084, 0.0943, 0.1589, 0.2581, 0.1119, 0.9895, 0.1486, 0.4981, 0.4771, 0.63])
    rec = sandlash.Record.from_file(path, name="rig")
    got = identify(rec, orders=(2, 2), criterion="simulation", theta0=theta0)
    ref = identify(data.u, data.y, (2, 2), criterion="simulation", theta0=theta0, dt=0.02, source="rig")
    np.testing.assert_array_equal(got.theta, ref.theta)
    assert got.system.dt == pytest.approx(0.02, rel=1e-12)  # from t, not the default 1.0
    assert got.sources == ("rig",)
    # a dt that disagrees with t is refused, naming both
    with pytest.raises(ValueError, match=r"dt = 0.05 disagrees with the t of rig, which steps by 0.02"):
        identify(rec, orders=(2, 2), dt=0.05, theta0=theta0)


def test_record_refusals_name_the_column_and_the_row(tmp_path, paper_sim):
    frame = pd.DataFrame({"t": [0.0, 0.1, 0.2], "u": [0.0, 1.0, 2.0], "y_1": [0.0, 1.0, 2.0]})
    with pytest.raises(ValueError, match=r"no column 'cmd' \(the input\); the frame has 't', 'u', 'y_1'"):
        sandlash.Record.from_frame(frame, u="cmd")
    with pytest.raises(ValueError, match=r"no column 'load' \(a measured output\); the frame has 't', 'u', 'y_1'"):
        sandlash.Record.from_frame(frame, y=["y_1", "load"])
    with pytest.raises(ValueError, match=r"no column 'y' .*the frame has 't', 'u'$"):
        sandlash.Record.from_frame(frame[["t", "u"]])
    text = frame.astype({"u": object})
    text.loc[1, "u"] = "fast"
    with pytest.raises(ValueError, match=r"the column 'u' \(the input\), row 1: 'fast' is not a number"):
        sandlash.Record.from_frame(text)
    nan_u = frame.copy()
    nan_u.loc[2, "u"] = np.nan
    with pytest.raises(ValueError, match=r"the column 'u' \(the input\), row 2: nan is not a finite number"):
        sandlash.Record.from_frame(nan_u)
    back = frame.copy()
    back.loc[2, "t"] = 0.05
    with pytest.raises(ValueError, match=r"t\[2\] = 0.05 after t\[1\] = 0.1: expected t to rise"):
        sandlash.Record.from_frame(back)
    # a file: the same missing column, with the file's columns
    path = tmp_path / "r.csv"
    io.write_csv(path, ["t", "u", "y"], [[0.0, 0.1], [1.0, 2.0], [0.5, 0.6]])
    with pytest.raises(io.InputError, match=r"r.csv, line 1: missing column 'cmd' \(the input\); columns found: t, "
                                            r"u, y"):
        sandlash.Record.from_file(path, u="cmd")
    # the record's t against the system's sample time (paper-sim: dt = 0.1)
    sc = paper_sim
    rec = sandlash.Record(np.zeros(3), np.zeros(3), t=[0.0, 0.2, 0.4], name="slow")
    with pytest.raises(ValueError, match=r"slow: t steps by 0.2, but the system's sample time dt is 0.1"):
        sandlash.estimate(sc.system, rec, method="kf")
    with pytest.raises(ValueError, match=r"slow: t steps by 0.2"):
        sandlash.simulate(sc.system, rec)
    uneven = sandlash.Record(np.zeros(3), np.zeros(3), t=[0.0, 0.1, 0.3], name="uneven")
    with pytest.raises(ValueError, match=r"uneven: t is not evenly spaced: it steps by 0.1 to row 1 but by 0.2 to row 2"):
        uneven.dt
    # y twice, and the method given where y goes
    ok = sandlash.Record(np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match=r"carries its own y; leave y out \(to choose the method, pass it by "
                                         r"keyword: method='kf'\)"):
        sandlash.estimate(sc.system, ok, "kf")
    with pytest.raises(ValueError, match=r"y is missing"):
        sandlash.track(sc.system, np.zeros(3))
