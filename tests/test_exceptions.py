"""The binding's exceptions and result objects across a process boundary: what a worker
process (multiprocessing, Dask) sends back is pickled, and an exception is pickled by
reference to its class, ``<__module__>.<__qualname__>``. The exceptions must therefore
name the module they can be imported from, ``sandlash._core``, and come back as the same
class with the same message. The objects of ``sandlash._core`` either pickle to equal
fields or refuse with a TypeError that names them (the model and the streaming filters
and tracker pickle; the result objects do not: the domain layer copies their arrays into
its own frozen dataclasses)."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import sandlash
from sandlash import _core, scenarios

EXCEPTIONS = ("DimensionError", "NonFiniteError", "InvalidParameterError", "NumericalError", "DivergenceError")


@pytest.mark.parametrize("name", EXCEPTIONS)
def test_each_exception_names_the_importable_module(name):
    cls = getattr(_core, name)
    assert cls.__module__ == "sandlash._core"
    assert cls.__qualname__ == name
    # the package's public name is the same class
    assert getattr(sandlash, name) is cls


@pytest.mark.parametrize("protocol", [2, pickle.HIGHEST_PROTOCOL])
@pytest.mark.parametrize("name", EXCEPTIONS)
def test_each_exception_pickles_to_the_same_type_and_message(name, protocol):
    cls = getattr(_core, name)
    err = cls("A11 has 3 entries, expected 4")
    back = pickle.loads(pickle.dumps(err, protocol=protocol))
    assert type(back) is cls
    assert str(back) == str(err) == "A11 has 3 entries, expected 4"
    assert back.args == err.args


def _raise_dimension():
    sc = scenarios.paper_sim()
    n = sc.system.n
    _core.estimate(sc.system.core_model, "mkf", np.zeros(5), np.zeros((5, 1)), np.zeros(n - 1), np.eye(n))


def _raise_non_finite():
    sc = scenarios.paper_sim()
    n = sc.system.n
    u = np.zeros(5)
    u[2] = np.nan
    _core.estimate(sc.system.core_model, "mkf", u, np.zeros((5, 1)), np.zeros(n), np.eye(n))


def _raise_invalid():
    sc = scenarios.paper_sim()
    n = sc.system.n
    eye = np.eye(n)
    _core.particle_estimate(sc.system.core_model, "pf", np.zeros(5), np.zeros((5, 1)), np.zeros(n), eye,
                            np.linalg.cholesky(sc.system.Q), 0, 1, 0.5)


@pytest.mark.parametrize(
    "raise_it, cls",
    [(_raise_dimension, _core.DimensionError), (_raise_non_finite, _core.NonFiniteError),
     (_raise_invalid, _core.InvalidParameterError)],
    ids=["DimensionError", "NonFiniteError", "InvalidParameterError"],
)
def test_an_error_raised_by_the_core_pickles(raise_it, cls):
    with pytest.raises(cls) as info:
        raise_it()
    err = info.value
    back = pickle.loads(pickle.dumps(err))
    assert type(back) is cls
    assert str(back) == str(err) and str(err)


def _results():
    """One object of each result class of ``sandlash._core``, made by the core."""
    sc = scenarios.paper_sim()
    sysm = sc.system
    cm = sysm.core_model
    n, p = sysm.n, sysm.p
    u = np.ascontiguousarray(sc.u[:20], dtype=float)
    y = np.zeros((20, p))
    x0, p0 = np.zeros(n), np.eye(n)
    lq = np.linalg.cholesky(sysm.Q)
    return {
        "CoreModel": cm,
        "SwitchedMatrices": cm.switched(),
        "BacklashResult": _core.backlash_apply(sysm.backlash.params, np.linspace(0.0, 1.0, 5)),
        "SimulateResult": _core.simulate(cm, u, x0, np.zeros((20, n)), np.zeros((20, p))),
        "EstimateResult": _core.estimate(cm, "mkf", u, y, x0, p0),
        "TrackResult": _core.track(cm, u, y, x0, p0, (sysm.backlash.d1, sysm.backlash.d2, sysm.backlash.m2),
                                   np.diag([1e-4, 1e-4, 0.0]), (1e-6, 1e-6, 0.0), False),
        "CoreFilter": _core.CoreFilter(cm, "mkf", x0, p0),
        "CoreParticleFilter": _core.CoreParticleFilter(cm, "pf", x0, p0, lq, 10, 1, 0.5),
        "CoreTracker": _core.CoreTracker(cm, x0, p0, (sysm.backlash.d1, sysm.backlash.d2, sysm.backlash.m2),
                                         np.diag([1e-4, 1e-4, 0.0]), (1e-6, 1e-6, 0.0), False),
        "SimulationState": _core.SimulationState(x0, x0, float("nan"), 0.0, float("nan"), 0.0),
        # n1 = n2 = 1: 2 n1 + 2 n2 + 2 regression parameters
        "RecursivePlsResult": _core.recursive_pls(1, 1, u, np.sin(u), np.full(6, 0.1), 1, 100.0, 1.0, 0.01),
    }


def test_result_objects_pickle_or_refuse_with_a_type_error():
    results = _results()
    classes = {k for k, v in vars(_core).items() if isinstance(v, type) and not issubclass(v, BaseException)}
    assert set(results) == classes, "every class of sandlash._core is checked here"
    for name, obj in results.items():
        assert type(obj).__name__ == name
        assert type(obj).__module__ == "sandlash._core", name
        try:
            data = pickle.dumps(obj)
        except TypeError as e:
            # refused, naming the class
            assert f"sandlash._core.{name}" in str(e), (name, str(e))
            continue
        back = pickle.loads(data)
        assert type(back) is type(obj), name
        for field in dir(obj):
            if not field.startswith("_") and not callable(getattr(obj, field)):
                np.testing.assert_array_equal(getattr(back, field), getattr(obj, field), err_msg=f"{name}.{field}")
