"""Every public function and method of sandlash has a numpydoc docstring with a
Parameters section that names each of its parameters and a Returns (or Yields)
section; checked with numpydoc's own validator, so the rules are numpydoc's, not ours.

"Public" is what a module lists in ``__all__``: its functions, and the public methods
and properties of its classes. A function without parameters needs no Parameters
section; one that returns None needs no Returns section (numpydoc's rules).
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import pytest

numpydoc_validate = pytest.importorskip("numpydoc.validate")

import sandlash  # noqa: E402

# numpydoc's error codes that this project enforces: a docstring exists (GL08), every
# parameter is documented (PR01), no parameter documented that does not exist (PR02),
# a Returns section exists where something is returned (RT01), and the sections are
# numpydoc's and in its order (GL06, GL07).
ENFORCED = {"GL08", "PR01", "PR02", "RT01", "GL06", "GL07"}


def _modules() -> list[str]:
    names = ["sandlash"]
    for info in pkgutil.walk_packages(sandlash.__path__, "sandlash."):
        if info.name.rsplit(".", 1)[-1].startswith("_"):
            continue
        names.append(info.name)
    return names


def _public_callables() -> list[str]:
    found: set[str] = set()
    for modname in _modules():
        mod = importlib.import_module(modname)
        for name in getattr(mod, "__all__", ()):
            obj = getattr(mod, name)
            if inspect.isfunction(obj):
                # the name where it is defined, so that a re-export is checked once
                found.add(f"{obj.__module__}.{obj.__qualname__}")
            elif inspect.isclass(obj) and obj.__module__.startswith("sandlash") \
                    and not issubclass(obj, BaseException):
                for attr, member in vars(obj).items():
                    if attr.startswith("_"):
                        continue
                    if inspect.isfunction(member) or isinstance(member, (property, classmethod, staticmethod)):
                        found.add(f"{obj.__module__}.{obj.__qualname__}.{attr}")
    return sorted(found)


PUBLIC = _public_callables()


def test_there_is_something_to_check() -> None:
    # A broken walk (no __all__ found) would make every test below vacuous.
    assert "sandlash.estimators.estimate" in PUBLIC
    assert "sandlash.track.track" in PUBLIC
    assert len(PUBLIC) > 40


def _missing(result: dict) -> list[str]:
    return [f"{code}: {message}" for code, message in result["errors"] if code in ENFORCED]


@pytest.mark.parametrize("qualname", PUBLIC)
def test_numpydoc_sections(qualname: str) -> None:
    obj = numpydoc_validate.Validator._load_obj(qualname)
    if isinstance(obj, property):
        # a property documents what it is; numpydoc asks for no Parameters/Returns there
        assert (obj.__doc__ or "").strip(), f"{qualname} has no docstring"
        return
    result = numpydoc_validate.validate(qualname)
    problems = _missing(result)
    assert not problems, f"{qualname}:\n  " + "\n  ".join(problems)
