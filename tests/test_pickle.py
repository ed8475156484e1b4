"""What a fleet task (or any worker process) sends or gets back pickles whole: systems,
scenarios, results, running filters and trackers, identification results and errors, the
fleet's options and task results. A running filter or tracker, unpickled, continues bit
for bit as the original does (the reference: the original itself, run on the same
samples), also after a trip through another process.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import multiprocessing
import pickle
from pathlib import Path

import cloudpickle
import numpy as np
import pytest

import sandlash
from sandlash import _core, fleet, io, scenarios
from sandlash.identify import IdentificationError, identify
from sandlash.track import StreamingTracker

DUMPERS = {"pickle": pickle.dumps, "cloudpickle": cloudpickle.dumps}


@pytest.fixture(scope="module")
def xaxis():
    sc = scenarios.paper_xaxis()
    traj = sandlash.simulate(sc.system, sc.u[:600], seed=4, x0=sc.x0)
    return sc, traj


def _round_trip(obj, how):
    return pickle.loads(DUMPERS[how](obj))


def _same_arrays(a, b):
    """Every field of two frozen dataclasses equal (arrays bit for bit, NaN where NaN)."""
    assert type(a) is type(b)
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y, err_msg=f.name)
        elif dataclasses.is_dataclass(x):
            _same_arrays(x, y)
        else:
            assert x == y, f.name


@pytest.mark.parametrize("how", DUMPERS)
def test_systems_and_scenarios_round_trip_and_simulate_alike(xaxis, how):
    sc, traj = xaxis
    sc.system.switched_model()  # the cached core model exists: it is rebuilt, not pickled
    system = _round_trip(sc.system, how)
    assert system == sc.system
    again = sandlash.simulate(system, traj.u, seed=4, x0=sc.x0)
    np.testing.assert_array_equal(again.y, traj.y)
    scenario = _round_trip(sc, how)
    assert scenario.system == sc.system and scenario.name == sc.name
    np.testing.assert_array_equal(scenario.u, sc.u)
    model = _round_trip(sc.system.core_model, how)
    assert isinstance(model, _core.CoreModel)


@pytest.mark.parametrize("how", DUMPERS)
def test_results_round_trip_whole(xaxis, how):
    sc, traj = xaxis
    est = sandlash.estimate(sc.system, traj.u, traj.y, "mkf", x0=sc.prior_x0, P0=sc.prior_P0)
    back = _round_trip(est, how)
    for name in ("x", "P", "zone", "v", "updated", "innovation", "innovation_cov"):
        np.testing.assert_array_equal(getattr(back, name), getattr(est, name), err_msg=name)
    assert back.method == est.method
    _same_arrays(_round_trip(traj, how), traj)
    tr = sandlash.track(sc.system, traj.u, traj.y)
    _same_arrays(_round_trip(tr, how), tr)
    data = io.Data(u=traj.u, y=traj.y, t=None, x=None, x_clean=None)
    back_data = _round_trip(data, how)
    np.testing.assert_array_equal(back_data.y, data.y)


@pytest.mark.parametrize("how", DUMPERS)
def test_unpickled_arrays_stay_read_only_as_made(xaxis, how):
    # numpy's pickle drops an array's read-only flag: the frozen results restore it
    sc, traj = xaxis
    objects = [traj, sandlash.estimate(sc.system, traj.u, traj.y, "kf"), sandlash.track(sc.system, traj.u, traj.y),
               sc, sc.system, sc.system.l1, sc.system.switched_model(),
               io.Data(u=traj.u, y=traj.y, t=None, x=None, x_clean=None),
               sandlash.SimulationState.start(sc.system, sc.x0)]
    for obj in objects:
        back = _round_trip(obj, how)
        arrays = {k: v for k, v in vars(back).items() if isinstance(v, np.ndarray)}
        assert arrays, type(obj).__name__
        for name, a in arrays.items():
            assert not a.flags.writeable, f"{type(obj).__name__}.{name}"
            with pytest.raises(ValueError, match="read-only"):
                a.flat[0] = 0


@pytest.mark.parametrize("method", ["skf", "ukf", "rbpf"])
@pytest.mark.parametrize("how", DUMPERS)
def test_a_running_filter_unpickled_continues_bit_for_bit(xaxis, method, how):
    sc, traj = xaxis
    options = {"particles": 64, "seed": 3} if method == "rbpf" else {}
    f = sandlash.StreamingFilter(sc.system, method, x0=sc.prior_x0, P0=sc.prior_P0, **options)
    f.run(traj.u[:299], traj.y[1:300])
    g = _round_trip(f, how)
    a, b = f.run(traj.u[299:599], traj.y[300:600]), g.run(traj.u[299:599], traj.y[300:600])
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.P, b.P)


@pytest.mark.parametrize("how", DUMPERS)
def test_a_running_tracker_unpickled_continues_bit_for_bit(xaxis, how):
    sc, traj = xaxis
    t = StreamingTracker(sc.system, track_m2=True)
    t.run(traj.u[:299], traj.y[1:300])
    s = _round_trip(t, how)
    a, b = t.run(traj.u[299:599], traj.y[300:600]), s.run(traj.u[299:599], traj.y[300:600])
    _same_arrays(a, b)


def _continue(f: sandlash.StreamingFilter, u: np.ndarray, y: np.ndarray):
    """Runs in another process: continue the filter that was sent, send back both."""
    return f.run(u, y).x, f


def test_a_filter_sent_to_another_process_continues_there_and_comes_back(xaxis):
    sc, traj = xaxis
    f = sandlash.StreamingFilter(sc.system, "mkf", x0=sc.prior_x0, P0=sc.prior_P0)
    f.run(traj.u[:199], traj.y[1:200])
    there = pickle.loads(pickle.dumps(f))
    with concurrent.futures.ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        x_there, back = pool.submit(_continue, there, traj.u[199:399], traj.y[200:400]).result()
    np.testing.assert_array_equal(x_there, f.run(traj.u[199:399], traj.y[200:400]).x)
    # what came back goes on as the original does
    np.testing.assert_array_equal(back.run(traj.u[399:599], traj.y[400:600]).x,
                                  f.run(traj.u[399:599], traj.y[400:600]).x)


@pytest.mark.parametrize("how", DUMPERS)
def test_an_identification_and_its_error_round_trip(how):
    sc = io.load_scenario(Path(__file__).resolve().parent.parent / "examples" / "systems" /
                          "xaxis-identification.toml")
    u = sc.u[:400]
    y = sandlash.simulate(sc.system, u, seed=3, x0=sc.x0).y
    res = identify(u, y, (2, 2), dt=0.02, starts=6, rounds=1)
    back = _round_trip(res, how)
    np.testing.assert_array_equal(back.theta, res.theta)
    np.testing.assert_array_equal(back.se, res.se)
    assert back.system == res.system and back.play_u == res.play_u and back.fit == res.fit
    for a, b in zip(back.initial, res.initial, strict=True):
        np.testing.assert_array_equal(a.x0, b.x0)
        assert (a.v0, a.offset) == (b.v0, b.offset)
    err = _round_trip(IdentificationError("rig.csv: not determined", "not-identifiable", ("backlash.d2",), "flat",
                                          res), how)
    assert (str(err), err.kind, err.parameters, err.reason) == ("rig.csv: not determined", "not-identifiable",
                                                                ("backlash.d2",), "flat")
    assert err.result.play_u == res.play_u


@pytest.mark.parametrize("how", DUMPERS)
def test_the_core_errors_round_trip_with_their_type_and_message(how):
    for name in ("DimensionError", "NonFiniteError", "InvalidParameterError", "NumericalError", "DivergenceError"):
        exc = getattr(_core, name)("u[3] is nan")
        back = _round_trip(exc, how)
        assert type(back) is type(exc) and str(back) == "u[3] is nan"


@pytest.mark.parametrize("how", DUMPERS)
def test_a_fleet_task_arguments_and_results_round_trip(tmp_path, how):
    options = fleet.IdentifyOptions(orders=(2, 2), outputs=(1, 1), dt=0.01, starts=3)
    assert _round_trip(options, how) == options
    track_options = fleet.TrackOptions(alarm=0.3, alarm_sigmas=1.5, track_m2=True)
    assert _round_trip(track_options, how) == track_options
    bad = tmp_path / "ax1.csv"
    bad.write_text("u,y\n1,2\n", encoding="utf-8")
    result = fleet.identify_axis("ax1", [str(bad)], options)
    assert result["rows"][0]["status"] == "failed" and str(bad) in result["rows"][0]["error"]
    assert _round_trip(result, how) == result
    row = fleet.track_axis("ax1", [str(bad)], str(tmp_path / "none.toml"), str(tmp_path / "t.parquet"), track_options)
    assert row["status"] == "failed" and "no model for the axis ax1" in row["error"]
    assert _round_trip(row, how) == row
