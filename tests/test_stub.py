"""The hand-written stub ``python/sandlash/_core.pyi`` against the built extension
``sandlash._core``: the same public names (classes, functions, constants, exceptions),
the same members on every class, and the same parameter names (and defaults) on every
function, method and constructor, as the binding's ``__text_signature__`` gives them.

Also that the installed package ships the stub and the ``py.typed`` marker next to the
extension: the directory checked is the imported package's own,
``pathlib.Path(sandlash.__file__).parent``, and the stub compared above is the one in
it. With ``maturin develop`` (``make build``), an editable install, that directory is
the source tree ``python/sandlash``; when the package under test was installed from a
wheel it is the wheel's copy in site-packages, which must then equal the source tree's
stub."""

from __future__ import annotations

import ast
import inspect
import pathlib
from typing import Optional

import pytest

import sandlash
from sandlash import _core

# the installed package's directory (the source tree under maturin develop)
PACKAGE = pathlib.Path(sandlash.__file__).resolve().parent
STUB = PACKAGE / "_core.pyi"
SOURCE_STUB = pathlib.Path(__file__).resolve().parent.parent / "python" / "sandlash" / "_core.pyi"


def _stub() -> ast.Module:
    return ast.parse(STUB.read_text(encoding="utf-8"))


def _public(names) -> set[str]:
    return {n for n in names if not n.startswith("_")}


def _stub_names(body: list[ast.stmt]) -> dict[str, ast.AST]:
    """The public names a stub body defines (aliases such as ``F64 = ...`` are the
    stub's own and left out: only annotated names, functions and classes count)."""
    out: dict[str, ast.AST] = {}
    for node in body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            out[node.name] = node
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            out[node.target.id] = node
    return {k: v for k, v in out.items() if not k.startswith("_") or k == "__init__"}


def _params(node: ast.FunctionDef, drop_self: bool) -> list[tuple[str, Optional[str]]]:
    """(name, default source or None) of each parameter of a stub function."""
    args = node.args
    positional = args.posonlyargs + args.args
    defaults: list[Optional[ast.expr]] = [None] * (len(positional) - len(args.defaults)) + list(args.defaults)
    out = [(a.arg, None if d is None else ast.unparse(d)) for a, d in zip(positional, defaults)]
    out += [(a.arg, None if d is None else ast.unparse(d)) for a, d in zip(args.kwonlyargs, args.kw_defaults)]
    if drop_self and out and out[0][0] == "self":
        out = out[1:]
    return out


def _runtime_params(obj) -> list[tuple[str, Optional[str]]]:
    """The same from the binding's ``__text_signature__``, through inspect.signature."""
    sig = getattr(obj, "__text_signature__", None)
    assert sig, f"{obj!r} has no __text_signature__"
    params = list(inspect.signature(obj).parameters.values())
    if params and params[0].name in ("self", "$self"):
        params = params[1:]
    return [(p.name, None if p.default is inspect.Parameter.empty else repr(p.default)) for p in params]


def test_the_stub_and_the_module_define_the_same_public_names():
    stub = _stub_names(_stub().body)
    module = _public(vars(_core))
    assert sorted(module - set(stub)) == [], "defined by sandlash._core but missing from _core.pyi"
    assert sorted(set(stub) - module) == [], "in _core.pyi but not defined by sandlash._core"


def test_every_stub_entry_has_the_kind_of_the_module_entry():
    for name, node in _stub_names(_stub().body).items():
        obj = getattr(_core, name)
        if isinstance(node, ast.ClassDef):
            assert isinstance(obj, type), name
        elif isinstance(node, ast.FunctionDef):
            assert callable(obj) and not isinstance(obj, type), name
        else:
            assert not callable(obj), name


def _stub_functions():
    return [n for n in _stub().body if isinstance(n, ast.FunctionDef)]


@pytest.mark.parametrize("node", _stub_functions(), ids=lambda n: n.name)
def test_function_parameters_match(node):
    assert _params(node, drop_self=False) == _runtime_params(getattr(_core, node.name))


def _stub_classes():
    return [n for n in _stub().body if isinstance(n, ast.ClassDef)]


@pytest.mark.parametrize("node", _stub_classes(), ids=lambda n: n.name)
def test_class_members_and_signatures_match(node):
    cls = getattr(_core, node.name)
    members = _stub_names(node.body)
    if issubclass(cls, BaseException):
        # the exceptions: their bases, no members of their own
        bases = {ast.unparse(b) for b in node.bases}
        assert bases == {c.__name__ for c in cls.__bases__}, node.name
        assert set(members) == set(), node.name
        return
    own = _public(vars(cls))
    stubbed = set(members) - {"__init__"}
    assert sorted(own - stubbed) == [], f"{node.name}: members missing from the stub"
    assert sorted(stubbed - own) == [], f"{node.name}: stub members the class does not have"
    init = members.get("__init__")
    if init is None:
        # a result type: not constructible from Python
        assert getattr(cls, "__text_signature__", None) is None, f"{node.name} has a constructor the stub lacks"
    else:
        assert isinstance(init, ast.FunctionDef)
        assert _params(init, drop_self=True) == _runtime_params(cls), f"{node.name}.__init__"
    for name, member in members.items():
        if name == "__init__":
            continue
        runtime = inspect.getattr_static(cls, name)
        assert isinstance(member, ast.FunctionDef), f"{node.name}.{name}"
        is_property = any(ast.unparse(d) == "property" for d in member.decorator_list)
        if is_property:
            # a getter (getset_descriptor) or a frozen field (member_descriptor): a data
            # descriptor, not callable, without a signature; a method (method_descriptor)
            # is callable and not a data descriptor
            assert inspect.isdatadescriptor(runtime), f"{node.name}.{name} is not a property or field"
            assert not callable(runtime), f"{node.name}.{name} is a method"
            assert getattr(runtime, "__text_signature__", None) is None, f"{node.name}.{name} is a method"
        else:
            assert getattr(runtime, "__text_signature__", None), f"{node.name}.{name} is not a method"
            assert _params(member, drop_self=True) == _runtime_params(getattr(cls, name)), f"{node.name}.{name}"


def test_the_package_ships_the_stub_and_the_typed_marker():
    assert STUB.is_file(), f"no _core.pyi in the installed package {PACKAGE}"
    assert (PACKAGE / "py.typed").is_file(), f"no py.typed in the installed package {PACKAGE}"
    # the stub sits next to the extension it describes
    assert pathlib.Path(_core.__file__).resolve().parent == PACKAGE
    # an installed copy (from a wheel) is the source tree's stub
    if STUB != SOURCE_STUB and SOURCE_STUB.is_file():
        assert STUB.read_bytes() == SOURCE_STUB.read_bytes(), "the installed _core.pyi is not the source tree's"


def test_the_property_check_tells_a_method_from_a_field():
    # what the member check above relies on, on one of each kind
    field = inspect.getattr_static(_core.EstimateResult, "x")
    getter = inspect.getattr_static(_core.CoreFilter, "x")
    method = inspect.getattr_static(_core.CoreFilter, "step")
    assert inspect.isdatadescriptor(field) and not callable(field)
    assert inspect.isdatadescriptor(getter) and not callable(getter)
    assert not inspect.isdatadescriptor(method) and callable(method)
