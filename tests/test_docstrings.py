"""Every public function, method and class of sandlash has a numpydoc docstring whose
Parameters section names and describes each of its parameters and whose Returns (or
Yields) section describes what comes back; checked with numpydoc's own validator, so
the rules are numpydoc's, not ours (with one addition: numpydoc's own PR07 also where
its validator skips it, see ``_undescribed``).

"Public" is what a module lists in ``__all__``: its functions, its classes, and the
public methods and properties of those classes. A function without parameters needs no
Parameters section; one that returns None needs no Returns section (numpydoc's rules).

A class is validated the way numpydoc validates one: its docstring against the
signature of its constructor. A dataclass's constructor takes its fields, so a
dataclass documents its fields under Parameters (numpydoc counts only that section for
PR01; an Attributes section does not document a constructor argument). A property
needs a docstring that says what it is (numpydoc asks no Parameters or Returns there).
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import pytest

numpydoc_validate = pytest.importorskip("numpydoc.validate")

import sandlash  # noqa: E402

# numpydoc's error codes that this project enforces: a docstring exists (GL08), every
# parameter is documented (PR01) and described (PR07), no parameter documented that
# does not exist (PR02), a Returns section exists where something is returned (RT01)
# and each value in it is described (RT03), and the sections are numpydoc's and in its
# order (GL06, GL07).
ENFORCED = {"GL08", "PR01", "PR02", "PR07", "RT01", "RT03", "GL06", "GL07"}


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
            elif inspect.isclass(obj) and obj.__module__.startswith("sandlash"):
                # the class itself: its docstring against its constructor's parameters
                # (exceptions too: a docstring that says when they are raised)
                found.add(f"{obj.__module__}.{obj.__qualname__}")
                if issubclass(obj, BaseException):
                    continue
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
    assert "sandlash.estimators.StreamingFilter" in PUBLIC
    assert "sandlash.simulate.Trajectory" in PUBLIC
    assert len(PUBLIC) > 40


def _missing(result: dict) -> list[str]:
    return [f"{code}: {message}" for code, message in result["errors"] if code in ENFORCED]


def _undescribed(obj: object) -> list[str]:
    """PR07 where numpydoc's validator does not look, in its own terms: it skips the
    description check of a parameter whose type is a set of options (``{"a", "b"}``),
    and it has no check for a Yields entry without a description."""
    doc = numpydoc_validate.Validator(numpydoc_validate.get_doc_object(obj))
    out = [f'PR07: Parameter "{name}" has no description'
           for name, (_, desc) in doc.doc_all_parameters.items() if not "".join(desc).strip()]
    out += [f"YD: Yields entry {entry.name or entry.type!r} has no description"
            for entry in doc.yields if not "".join(entry.desc).strip()]
    return out


@pytest.mark.parametrize("qualname", PUBLIC)
def test_numpydoc_sections(qualname: str) -> None:
    obj = numpydoc_validate.Validator._load_obj(qualname)
    if isinstance(obj, property):
        # a property documents what it is; numpydoc asks for no Parameters/Returns there
        assert (obj.__doc__ or "").strip(), f"{qualname} has no docstring"
        return
    result = numpydoc_validate.validate(qualname)
    problems = list(dict.fromkeys(_missing(result) + _undescribed(obj)))
    assert not problems, f"{qualname}:\n  " + "\n  ".join(problems)
