"""The package's two layers, checked on its source with ``ast``.

    application:  cli -> fleet, compare, reproduce, report, stream -> plots, io, scenarios
    domain:       identify, track -> estimators, simulate -> model, inputs, evaluate, frames -> _core

* A domain module never imports an application module, not even inside a function or
  a ``TYPE_CHECKING`` block (every ``import`` node anywhere in a file counts; relative
  imports are resolved). Within a layer the arrows point down too: a module imports
  modules of its own tier and of the tiers below (``plots`` never imports
  ``reproduce``; ``model`` never imports ``estimators``).
* Every module is classified: a new one fails here until it is added to one list.
* No module reaches into another module's private names (``from .x import _y``, even
  within a package) or private members (``obj._name`` that the module never defines).
* Every file write goes through :mod:`sandlash.io`: no other module opens a file for
  writing, renames, creates folders, or saves figures or arrays itself.

``sandlash/__init__.py`` is the curated public API and may import both layers.
"""

from __future__ import annotations

import ast
import pathlib
import re
from typing import Iterator, Optional

import pytest

PACKAGE = pathlib.Path(__file__).resolve().parent.parent / "python" / "sandlash"

# Each layer in tiers, from the top (the architecture's arrows): a module imports its
# own tier and the tiers below it, never one above.
APPLICATION_TIERS = ({"cli"}, {"fleet", "compare", "reproduce", "report", "stream"}, {"plots", "io", "scenarios", "codegen"})
DOMAIN_TIERS = ({"identify", "track"}, {"estimators", "simulate"}, {"model", "inputs", "evaluate", "frames"},
                {"_core", "_checks", "_parallel"})
TIERS = APPLICATION_TIERS + DOMAIN_TIERS
RANK = {name: rank for rank, tier in enumerate(TIERS) for name in tier}
DOMAIN = set().union(*DOMAIN_TIERS)
APPLICATION = set().union(*APPLICATION_TIERS)
PUBLIC_API = "__init__"  # sandlash/__init__.py: may import both
WRITER = "io"  # the one module that writes files

# Calls that write to the file system, by attribute name whatever the receiver
# (Path.write_text, fig.savefig, np.savetxt, array.tofile, image.save, ...).
WRITE_METHODS = {"write_text", "write_bytes", "savefig", "imsave", "save", "savetxt", "savez", "savez_compressed",
                 "tofile", "print_png", "print_figure", "mkdir", "makedirs", "touch", "unlink", "rmdir",
                 "symlink_to", "hardlink_to", "chmod"}
# ... and as functions of these modules.
WRITE_FUNCTIONS = {
    "os": {"replace", "rename", "renames", "remove", "unlink", "rmdir", "removedirs", "mkdir", "makedirs",
           "link", "symlink", "truncate", "write", "chmod", "mkfifo"},
    "shutil": {"copy", "copy2", "copyfile", "copyfileobj", "copytree", "copymode", "copystat", "move", "rmtree",
               "make_archive"},
}
WRITE_FLAGS = {"O_WRONLY", "O_RDWR", "O_CREAT", "O_APPEND", "O_TRUNC"}
WRITE_MODE = re.compile(r"^[rwxabt+U]*[wxa+][rwxabt+U]*$")


def _module_name(path: pathlib.Path) -> tuple[str, bool]:
    """("sandlash.estimators.smooth", is_package) for a file under PACKAGE."""
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    is_package = parts[-1] == "__init__"
    if is_package:
        parts = parts[:-1]
    return ".".join(parts), is_package


def _component(dotted: str) -> Optional[str]:
    """The module of the layer lists that ``dotted`` lies in: "sandlash.identify.batch"
    -> "identify", "sandlash" -> "__init__"; None outside sandlash."""
    parts = dotted.split(".")
    if parts[0] != "sandlash":
        return None
    return parts[1] if len(parts) > 1 else PUBLIC_API


def _files() -> list[pathlib.Path]:
    return sorted(PACKAGE.rglob("*.py"))


def _known_modules() -> set[str]:
    names = {_module_name(p)[0] for p in _files()}
    names |= {f"sandlash.{p.name.split('.')[0]}" for p in PACKAGE.iterdir() if p.suffix in (".so", ".pyd")}
    names.add("sandlash._core")  # the extension, also before it is built
    return names


def imports(source: str, module: str, is_package: bool) -> Iterator[tuple[int, str, Optional[str]]]:
    """(line, the module imported, the name imported from it or None) for every import
    in the source, anywhere in it, relative imports resolved against ``module``."""
    package = module if is_package else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name, None
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            for alias in node.names:
                yield node.lineno, target, alias.name
        elif isinstance(node, ast.Call):
            # importlib.import_module("sandlash.x") / __import__("sandlash.x")
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else ""
            if name in ("import_module", "__import__"):
                arg = node.args[0] if node.args else None
                if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                    yield node.lineno, arg.value, None
                else:
                    yield node.lineno, "<dynamic import>", None


def layer_violations(source: str, path: str, module: str, is_package: bool,
                     known: set[str]) -> list[str]:
    """Every import of ``source`` that breaks the layers or touches another module's
    private name, as "path:line: what"."""
    own = _component(module)
    found = []
    for line, target, name in imports(source, module, is_package):
        where = f"{path}:{line}"
        if target == "<dynamic import>":
            if own in DOMAIN:
                found.append(f"{where}: a dynamic import, which this check cannot follow")
            continue
        comp = _component(target)
        if comp is None:
            continue
        full = f"{target}.{name}" if name else target
        if comp == PUBLIC_API and name and name != "*":
            # `from sandlash import x` / `from . import x` at the top: x is the module
            comp, target, name = name, full, None
            if full not in known:
                found.append(f"{where}: imports {comp!r} from the sandlash package; import it from the module "
                             f"that defines it")
                continue
        elif comp == PUBLIC_API and own in DOMAIN:
            found.append(f"{where}: a domain module imports the package sandlash itself (its __init__ imports "
                         f"the application layer)")
            continue
        if comp not in DOMAIN | APPLICATION:
            found.append(f"{where}: imports {full}, which is in neither layer")
            continue
        what = target + (f" ({name})" if name else "")
        if own in DOMAIN and comp in APPLICATION:
            found.append(f"{where}: domain module {module} imports application module {what}")
        elif own in RANK and RANK[comp] < RANK[own]:
            found.append(f"{where}: {module} imports {what}, a tier above it ({', '.join(sorted(TIERS[RANK[comp]]))} "
                         f"over {', '.join(sorted(TIERS[RANK[own]]))})")
        if name and name.startswith("_") and not name.startswith("__") and full not in known and target != module:
            found.append(f"{where}: imports the private name {name} of {target}")
    return found


def private_access_violations(source: str, path: str) -> list[str]:
    """Every ``obj._name`` in ``source`` whose private name the module itself never
    defines (as a function, class, assignment target, attribute it sets, or a
    ``__slots__`` entry): a reach into another module's object, as "path:line: what"."""
    tree = ast.parse(source)
    defined: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            defined.add(node.name)
        elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
            defined.add(node.attr)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            defined.add(node.id)
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value.startswith("_"):
            defined.add(node.value)  # __slots__ = ("_f", ...)
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__") \
                and node.attr not in defined:
            found.append(f"{path}:{node.lineno}: {ast.unparse(node)} reaches into another module's private member")
    return found


def _mode_args(node: ast.Call, first: int) -> list[ast.AST]:
    args = list(node.args[first:first + 1])
    args += [k.value for k in node.keywords if k.arg == "mode"]
    return args


def _writes_mode(args: list[ast.AST]) -> bool:
    return any(isinstance(a, ast.Constant) and isinstance(a.value, str) and WRITE_MODE.match(a.value) for a in args)


def _names(node: ast.AST) -> set[str]:
    return {n.attr if isinstance(n, ast.Attribute) else n.id for n in ast.walk(node)
            if isinstance(n, (ast.Attribute, ast.Name))}


def write_violations(source: str, path: str) -> list[str]:
    """Every place in ``source`` that writes to the file system, as "path:line: what"."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            mods = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
            if any(m.split(".")[0] == "tempfile" for m in mods):
                found.append(f"{path}:{node.lineno}: uses tempfile")
            continue
        if not isinstance(node, ast.Call):
            continue
        f = node.func
        where = f"{path}:{node.lineno}"
        if isinstance(f, ast.Name):
            if f.id == "open" and _writes_mode(_mode_args(node, 1)):
                found.append(f"{where}: open() for writing")
            continue
        if not isinstance(f, ast.Attribute):
            continue
        receiver = f.value.id if isinstance(f.value, ast.Name) else None
        if f.attr == "open":
            if receiver == "os":
                flags = _names(node.args[1]) if len(node.args) > 1 else set()
                to_devnull = bool(node.args) and isinstance(node.args[0], ast.Attribute) \
                    and node.args[0].attr == "devnull"
                if flags & WRITE_FLAGS and not to_devnull:
                    found.append(f"{where}: os.open() for writing")
            elif _writes_mode(_mode_args(node, 0) + list(node.args[1:2])):
                found.append(f"{where}: .open() for writing")
        elif receiver == "tempfile":
            found.append(f"{where}: tempfile.{f.attr}()")
        elif receiver in WRITE_FUNCTIONS:
            if f.attr in WRITE_FUNCTIONS[receiver]:
                found.append(f"{where}: {receiver}.{f.attr}()")
        elif f.attr in WRITE_METHODS and receiver != "io":  # io.write_text(...) is the way
            found.append(f"{where}: .{f.attr}() writes to the file system")
    return found


def _source(path: pathlib.Path) -> str:
    return path.read_text(encoding="utf-8")


def _rel(path: pathlib.Path) -> str:
    return str(path.relative_to(PACKAGE.parent.parent))


def test_the_walk_finds_the_package():
    # a broken walk would make every check below vacuous
    names = {_module_name(p)[0] for p in _files()}
    assert {"sandlash", "sandlash.model", "sandlash.io", "sandlash.plots", "sandlash.track",
            "sandlash.estimators.smooth", "sandlash.identify.batch"} <= names
    assert len(names) >= 20


def test_every_module_is_classified():
    unknown = sorted(f"{_rel(p)}: module {_component(_module_name(p)[0])!r} is in neither layer (add it to "
                     f"DOMAIN or APPLICATION in tests/test_layers.py)"
                     for p in _files() if _component(_module_name(p)[0]) not in DOMAIN | APPLICATION | {PUBLIC_API})
    assert not unknown, "\n".join(unknown)
    assert not DOMAIN & APPLICATION


def test_no_domain_module_imports_the_application():
    known = _known_modules()
    found = []
    for path in _files():
        module, is_package = _module_name(path)
        found += layer_violations(_source(path), _rel(path), module, is_package, known)
    assert not found, "\n".join(found)


def test_no_module_reaches_into_another_modules_private_members():
    found = []
    for path in _files():
        found += private_access_violations(_source(path), _rel(path))
    assert not found, "\n".join(found)


@pytest.mark.parametrize("source, expect", [
    ("def f(system):\n    return system._core_model\n", "system._core_model"),
    ("def f(s):\n    return s._f.weights()\n", "s._f"),
    ("class A:\n    def g(self):\n        return self._x\n", "self._x"),
])
def test_the_private_access_check_catches(source, expect):
    found = private_access_violations(source, "m.py")
    assert any(expect in f for f in found), found


@pytest.mark.parametrize("source", [
    "class A:\n    __slots__ = ('_f',)\n    def g(self, other):\n        return self._f, other._f\n",
    "class A:\n    def __init__(self):\n        self._x = 1\n    def g(self):\n        return self._x\n",
    "def _helper():\n    pass\nimport m\nm._helper = _helper\n",
])
def test_the_private_access_check_lets_pass(source):
    assert private_access_violations(source, "m.py") == []


def test_only_io_writes_files():
    found = []
    for path in _files():
        if _component(_module_name(path)[0]) != WRITER:
            found += write_violations(_source(path), _rel(path))
    assert not found, "\n".join(found)


# The checks themselves, on sources made up to break the rules: each must be caught.

KNOWN = {"sandlash", "sandlash.model", "sandlash.plots", "sandlash.io", "sandlash.track", "sandlash.reproduce",
         "sandlash.identify", "sandlash.identify.batch", "sandlash._core", "sandlash.estimators",
         "sandlash.estimators.particle", "sandlash.compare", "sandlash._checks", "sandlash.cli", "sandlash.scenarios"}


@pytest.mark.parametrize("module, is_package, source, expect", [
    ("sandlash.track", False, "def f():\n    from . import plots\n", "track.py:2: domain module"),
    ("sandlash.track", False, "def f():\n    from .plots import COLORS\n", "imports application module sandlash.plots"),
    ("sandlash.identify", True, "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                                "    from ..scenarios import Scenario\n", ":3: domain module sandlash.identify"),
    ("sandlash.identify.batch", False, "import sandlash.io\n", "imports application module sandlash.io"),
    ("sandlash.estimators.smooth", False, "from .. import io\n", "imports application module sandlash.io"),
    ("sandlash.model", False, "import importlib\nimportlib.import_module('sandlash.reproduce')\n",
     "imports application module sandlash.reproduce"),
    ("sandlash.model", False, "from sandlash import simulate_wear\n", "import it from the module"),
    ("sandlash.model", False, "from . import newthing\n", "import it from the module"),
    ("sandlash.model", False, "import sandlash.newthing.sub\n", "in neither layer"),
    ("sandlash.compare", False, "from .reproduce import _sig4\n", "private name _sig4 of sandlash.reproduce"),
    ("sandlash.identify", True, "from .batch import _bounds\n", "private name _bounds of sandlash.identify.batch"),
    ("sandlash.plots", False, "def f():\n    from .reproduce import FIGURES\n", "a tier above it"),
    ("sandlash.io", False, "from . import cli\n", "a tier above it"),
    ("sandlash.model", False, "from .estimators import Estimate\n", "a tier above it"),
])
def test_the_layer_check_catches(module, is_package, source, expect):
    path = module.replace(".", "/") + ("/__init__.py" if is_package else ".py")
    found = layer_violations(source, path, module, is_package, KNOWN)
    assert any(expect in f for f in found), found


@pytest.mark.parametrize("module, is_package, source", [
    ("sandlash.track", False, "from . import _checks, _core\nfrom .estimators import particle as _particle\n"),
    ("sandlash.plots", False, "from .io import write_png\nfrom . import scenarios\nfrom .model import Backlash\n"),
    ("sandlash.cli", False, "from . import compare, io, plots, track\nfrom .reproduce import reproduce\n"),
    ("sandlash", True, "from . import plots, track\nfrom .model import Backlash\n"),
    ("sandlash.estimators.particle", False, "from .. import _core\nimport numpy as np\n"),
])
def test_the_layer_check_lets_pass(module, is_package, source):
    path = module.replace(".", "/") + ("/__init__.py" if is_package else ".py")
    assert layer_violations(source, path, module, is_package, KNOWN) == []


@pytest.mark.parametrize("source", [
    "open(p, 'w')", "open(p, mode='ab')", "open(p, 'r+')", "pathlib.Path(p).open('w')", "p.write_text('x')",
    "p.write_bytes(b'')", "fig.savefig(p)", "np.savetxt(p, a)", "np.save(p, a)", "a.tofile(p)", "img.save(p)",
    "os.replace(a, b)", "os.rename(a, b)", "os.makedirs(d)", "p.mkdir(parents=True)", "shutil.copy(a, b)",
    "import tempfile", "from tempfile import mkstemp", "os.open(p, os.O_WRONLY | os.O_CREAT)", "os.remove(p)",
])
def test_the_write_check_catches(source):
    assert write_violations(f"def f():\n    {source}\n", "x.py"), source


@pytest.mark.parametrize("source", [
    "open(p)", "open(p, 'rb')", "open(p, encoding='utf-8')", "os.open(os.devnull, os.O_WRONLY)", "text.replace('a', 'b')",
    "io.write_text(p, t)", "io.write_png(p, a)", "sys.stdout.write(t)", "os.path.isdir(p)",
])
def test_the_write_check_lets_pass(source):
    assert write_violations(f"def f():\n    {source}\n", "x.py") == [], source
