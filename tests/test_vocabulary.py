"""One vocabulary across the public API: the prior is passed as the keywords ``x0``
and ``P0`` wherever a function takes one, the number of samples is called ``steps``
everywhere, and every method that clips the prior documents ``prior_var_cap``."""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import pytest

import sandlash
from sandlash.identify import identify
from sandlash.identify.batch import Record

KEYWORD = inspect.Parameter.KEYWORD_ONLY

# Every public function that takes an initial state (and its covariance).
TAKES_PRIOR = {
    sandlash.estimate: ("x0", "P0"),
    sandlash.StreamingFilter: ("x0", "P0"),
    sandlash.fixed_lag: ("x0", "P0"),
    sandlash.track: ("x0", "P0"),
    identify: ("x0", "P0"),
    sandlash.simulate: ("x0",),
    sandlash.simulate_wear: ("x0",),
}

# Other words for the number of samples that must not appear as a public parameter
# or attribute name.
OTHER_WORDS = {"N", "n_steps", "nsteps", "n_samples", "num_samples", "num_steps", "length", "n_samples"}


@pytest.mark.parametrize("func", list(TAKES_PRIOR), ids=lambda f: f.__qualname__)
def test_the_prior_is_passed_by_keyword(func):
    params = inspect.signature(func).parameters
    for name in TAKES_PRIOR[func]:
        assert name in params, f"{func.__qualname__} has no {name}"
        assert params[name].kind is KEYWORD, f"{func.__qualname__}: {name} is not keyword-only"
        assert params[name].default is None


def _public_functions():
    for info in pkgutil.walk_packages(sandlash.__path__, "sandlash."):
        if info.name.rsplit(".", 1)[-1].startswith("_"):
            continue
        mod = importlib.import_module(info.name)
        for name in getattr(mod, "__all__", ()):
            obj = getattr(mod, name)
            if inspect.isfunction(obj) or inspect.isclass(obj):
                yield f"{info.name}.{name}", obj


def test_no_other_word_for_the_number_of_samples():
    found = []
    for qualname, obj in _public_functions():
        try:
            names = set(inspect.signature(obj).parameters)
        except (TypeError, ValueError):
            names = set()
        if inspect.isclass(obj):
            names |= {n for n in dir(obj) if not n.startswith("_")}
        bad = names & OTHER_WORDS
        if bad:
            found.append(f"{qualname}: {sorted(bad)}")
    assert not found, found


def test_results_say_steps(paper_sim):
    sc = paper_sim
    traj = sandlash.simulate(sc.system, sc.u[:50], seed=0)
    est = sandlash.estimate(sc.system, traj.u, traj.y, "skf")
    tr = sandlash.track(sc.system, traj.u, traj.y)
    assert traj.steps == est.steps == tr.steps == 50
    assert Record(traj.u, traj.y[:, 0]).steps == 50


@pytest.mark.parametrize("func", [sandlash.estimate, sandlash.StreamingFilter, sandlash.track])
def test_prior_var_cap_is_documented_with_the_ukf(func):
    doc = inspect.getdoc(func) or ""
    assert "prior_var_cap" in doc
    if func is not sandlash.track:
        # the ukf clips its prior too: its documentation must say so
        section = doc[doc.index("prior_var_cap :"):]
        assert "ukf" in section.split("\n\n")[0] or "ukf" in section[:300]
