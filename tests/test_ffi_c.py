"""The C API from C: ``sandlash codegen`` writes a system's header, ``examples/c``
builds ``estimate`` against the static library with the system's C compiler, and its
output equals ``sandlash.estimate`` (the Python API) to 1e-12 for mkf, skf, kf and ukf
on paper-sim, paper-xaxis and a motor-and-load system with two outputs (p1 = 1).

The static library is built once (``cargo build -p sandlash-ffi --release``, which
the Makefile of examples/c runs) and reused by every model.
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
import re
import shutil
import subprocess
import sys

from typing import Optional

import numpy as np
import pytest

import sandlash
from sandlash import io, scenarios

ROOT = pathlib.Path(__file__).resolve().parent.parent
EXAMPLE = ROOT / "examples" / "c"
SANDLASH = pathlib.Path(sys.executable).parent / "sandlash"
METHODS = ("mkf", "skf", "kf", "ukf")
SYSTEMS = ("paper-sim", "paper-xaxis", str(ROOT / "examples" / "systems" / "xaxis-motor-load.toml"), "identified")
IDS = ["paper-sim", "paper-xaxis", "motor-load", "identified"]
# a system file as `sandlash identify` writes one: paper-xaxis with an output offset, a
# correlated prior whose largest eigenvalue exceeds the ukf's cap of 1 (so the ukf's
# clipped prior matters) and an [identified] table
IDENTIFIED_TABLE = """
[identified]
play_u = 0.012
play_u_std = 0.001
play_y_1 = 0.004
play_y_1_std = 0.0003
fit = 0.97
converged = true
criterion = "prediction-error"
offsets_estimated = true
steps = 2000
"""


def _identified_file(folder: pathlib.Path) -> pathlib.Path:
    sc = scenarios.get("paper-xaxis")
    n = sc.system.n
    P0 = 0.5 * np.eye(n) + 0.9 * np.ones((n, n))
    system = dataclasses.replace(sc.system, offset=np.array([0.123456789012345]))
    sc = dataclasses.replace(sc, name="identified", system=system, prior_P0=P0, prior_x0=np.full(n, 0.01))
    path = folder / "identified.toml"
    path.write_text(io.scenario_to_toml(sc) + IDENTIFIED_TABLE)
    return path

pytestmark = pytest.mark.skipif(shutil.which("cc") is None or shutil.which("make") is None or shutil.which("cargo") is None,
                                reason="no C compiler (cc), make or cargo on PATH: the C example cannot be built")


def _scenario(spec: str, folder: Optional[pathlib.Path] = None) -> scenarios.Scenario:
    if spec == "identified":
        assert folder is not None
        return io.load_scenario(_identified_file(folder))
    return scenarios.get(spec) if spec in scenarios.NAMES else io.load_scenario(spec)


def _codegen(spec: str, out: pathlib.Path, *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(SANDLASH), "codegen", spec, "--out", str(out), *extra], capture_output=True, text=True)


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> dict[str, pathlib.Path]:
    """build/estimate of each system, each in its own build folder."""
    base = tmp_path_factory.mktemp("c")
    programs = {}
    for i, spec in enumerate(SYSTEMS):
        header = base / f"model{i}.h"
        done = _codegen(str(_identified_file(base)) if spec == "identified" else spec, header)
        assert done.returncode == 0, done.stderr
        build = base / f"build{i}"
        make = subprocess.run(["make", "-C", str(EXAMPLE), f"MODEL={header}", f"BUILD={build}", f"SANDLASH={SANDLASH}",
                               str(build / "estimate")], capture_output=True, text=True)
        assert make.returncode == 0, make.stdout + make.stderr
        programs[spec] = build / "estimate"
    return programs


def _record(sc: scenarios.Scenario, steps: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """u and y of a simulation of the scenario, with some y missing."""
    s = sc.system
    rng = np.random.default_rng(seed)
    u = sc.u[:steps] if sc.u.shape[0] >= steps else 3.0 * np.sin(0.05 * np.arange(steps))
    traj = sandlash.simulate(s, u, x0=sc.x0, seed=seed)
    y = np.array(traj.y, dtype=float).reshape(steps, s.p)
    y[rng.random(y.shape) < 0.1] = np.nan
    return np.asarray(u, dtype=float), y


def _write_csv(path: pathlib.Path, u: np.ndarray, y: np.ndarray) -> None:
    """u,y (or u,y_1,..) with a missing y written alternately as an empty cell and nan,
    and an extra column the program must skip."""
    p = y.shape[1]
    names = ["y"] if p == 1 else [f"y_{j + 1}" for j in range(p)]
    lines = ["k,u," + ",".join(names)]
    for k in range(u.shape[0]):
        cells = [("" if k % 2 else "nan") if np.isnan(v) else repr(float(v)) for v in y[k]]
        lines.append(f"{k},{float(u[k])!r}," + ",".join(cells))
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("spec", SYSTEMS, ids=IDS)
def test_c_estimate_equals_the_python_api(built: dict[str, pathlib.Path], spec: str, tmp_path: pathlib.Path) -> None:
    sc = _scenario(spec, tmp_path)
    s = sc.system
    u, y = _record(sc, 300, seed=3)
    data = tmp_path / "data.csv"
    _write_csv(data, u, y)
    header = "k," + ",".join(f"xhat{name[1:]}" for name in s.state_names) + ",zone,updated"
    for method in METHODS:
        with open(data) as stdin:
            done = subprocess.run([str(built[spec]), method], stdin=stdin, capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        lines = done.stdout.splitlines()
        assert lines[0] == header
        table = np.array([[float(c) for c in line.split(",")] for line in lines[1:]])
        est = sandlash.estimate(s, u, y, method, x0=sc.prior_x0, P0=sc.prior_P0)
        assert table.shape == (u.shape[0], s.n + 3)
        np.testing.assert_array_equal(table[:, 0], np.arange(u.shape[0]))
        scale = np.maximum(1.0, np.abs(est.x))
        assert np.max(np.abs(table[:, 1:1 + s.n] - est.x) / scale) <= 1e-12, (spec, method)
        np.testing.assert_array_equal(table[:, 1 + s.n], est.zone)
        np.testing.assert_array_equal(table[:, 2 + s.n], est.updated.astype(float))
        # row 0 is the prior
        np.testing.assert_array_equal(table[0, 1:1 + s.n], sc.prior_x0)
    if spec == "identified":
        assert s.offset[0] == 0.123456789012345 and np.linalg.eigvalsh(sc.prior_P0).max() > 1.0


def test_c_estimate_matches_the_command_line_file(built: dict[str, pathlib.Path], tmp_path: pathlib.Path) -> None:
    """The same columns as ``sandlash estimate --out`` writes, row for row."""
    sim = tmp_path / "sim.csv"
    assert subprocess.run([str(SANDLASH), "simulate", "paper-sim", "--steps", "120", "--seed", "5", "--out", str(sim)],
                          capture_output=True).returncode == 0
    out = tmp_path / "est.csv"
    assert subprocess.run([str(SANDLASH), "estimate", "paper-sim", "--data", str(sim), "--method", "mkf", "--out",
                           str(out)], capture_output=True).returncode == 0
    with open(sim) as stdin:
        done = subprocess.run([str(built["paper-sim"]), "mkf"], stdin=stdin, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    c_lines = done.stdout.splitlines()
    py_lines = out.read_text().splitlines()
    c_head, py_head = c_lines[0].split(","), py_lines[0].split(",")
    assert set(c_head) <= set(py_head)
    for c_row, py_row in zip(c_lines[1:], py_lines[1:], strict=True):
        py = dict(zip(py_head, py_row.split(",")))
        for name, text in zip(c_head, c_row.split(",")):
            assert abs(float(text) - float(py[name])) <= 1e-12 * max(1.0, abs(float(py[name]))), name


def test_c_estimate_refuses_bad_input_with_one_line(built: dict[str, pathlib.Path], tmp_path: pathlib.Path) -> None:
    program = str(built["paper-sim"])
    cases = [("u,y\n0,1\n", "pf", "usage:"),
             ("k,y\n0,1\n", "mkf", "the header has no column u"),
             ("u,z\n0,1\n", "mkf", "the header has no column y"),
             ("u,y\n0,1\n1,x\n", "mkf", "row 1, column y: 'x' is not a finite number or empty/nan"),
             ("u,y\n0,1\n1,-inf\n", "mkf", "row 1, column y: '-inf' is not a finite number"),
             ("u,y\n0,1\n,1\n", "mkf", "row 1, column u: '' is not a finite number"),
             ("u,y\n0,1\n1\n", "mkf", "row 1 has 1 fields, expected 2"),
             ("u,y\n0,1\n1e999,1\n", "mkf", "row 1, column u: '1e999' is not a finite number"),
             ("", "mkf", "standard input is empty")]
    for text, method, expected in cases:
        done = subprocess.run([program, method], input=text, capture_output=True, text=True)
        assert done.returncode == 2, (text, done.stdout)
        assert expected in done.stderr, (text, done.stderr)
        assert len(done.stderr.strip().splitlines()) == 1, done.stderr


def test_codegen_writes_every_constant_at_full_precision(tmp_path: pathlib.Path) -> None:
    """The arrays of the header read back as the system's doubles bit for bit."""
    spec = SYSTEMS[2]
    sc = _scenario(spec)
    out = tmp_path / "axis.h"
    done = _codegen(spec, out, "--prefix", "axis")
    assert done.returncode == 0, done.stderr
    text = out.read_text()
    arrays = {m.group(1): np.array([float(v) for v in m.group(3).split(",")])
              for m in re.finditer(r"static const sandlash_real axis_(\w+)\[(\d+)\] = \{([^}]*)\};", text)}
    scalars = {m.group(1): float(m.group(2)) for m in re.finditer(r"static const sandlash_real axis_(\w+) = ([^;]+);", text)}
    s = sc.system
    expected = {"A11": s.l1.A, "B11": s.l1.B, "C1": s.l1.C[0], "Cy1": s.l1.Cy, "A22": s.l2.A, "B22": s.l2.B,
                "C2": s.l2.C, "offset": s.offset, "Q": s.Q, "R": s.R, "x0": sc.prior_x0, "P0": sc.prior_P0}
    for name, value in expected.items():
        assert arrays[name].tobytes() == np.ascontiguousarray(value, dtype=float).ravel().tobytes(), name
    b = s.backlash
    assert [scalars[k] for k in ("m1", "m2", "d1", "d2", "v0")] == [b.m1, b.m2, b.d1, b.d2, b.v0]
    assert f"#define AXIS_N {s.n}" in text and f"#define AXIS_P1 {s.p1}" in text
    # the ukf's prior: P0 with its eigenvalues clipped to 1 (the package's default cap)
    lam = np.linalg.eigvalsh(arrays["P0_ukf"].reshape(s.n, s.n))
    assert lam.max() <= 1.0 + 1e-12


def test_codegen_refuses_with_one_line(tmp_path: pathlib.Path) -> None:
    done = _codegen("paper-sim", tmp_path / "a.h", "--prefix", "9lives")
    assert done.returncode == 2 and "--prefix '9lives': expected a C identifier" in done.stderr
    done = _codegen("no-such-system", tmp_path / "a.h")
    assert done.returncode == 2 and "unknown system 'no-such-system'" in done.stderr
    done = _codegen("paper-sim", tmp_path / "missing" / "a.h")
    assert done.returncode == 2 and "does not exist" in done.stderr
    assert not (tmp_path / "a.h").exists()
    assert len(done.stderr.strip().splitlines()) == 1
    assert _codegen("paper-sim", pathlib.Path(os.devnull)).returncode == 0
    # an output that is the input is refused before any work, the input untouched
    system = tmp_path / "axis.toml"
    system.write_text(io.scenario_to_toml(scenarios.get("paper-xaxis")))
    before = system.read_bytes()
    done = _codegen(str(system), system)
    assert done.returncode == 2 and "is the same file as input SYSTEM" in done.stderr, done.stderr
    assert system.read_bytes() == before
    # standard output
    done = subprocess.run([str(SANDLASH), "codegen", "paper-sim", "--out", "-"], capture_output=True, text=True)
    assert done.returncode == 0 and done.stdout.startswith("/* sandlash_model: ") and done.stderr == ""
    assert done.stdout.rstrip().endswith("#endif /* SANDLASH_MODEL_H */")


def test_the_c_api_refuses_bad_input_as_c_sees_it(built: dict[str, pathlib.Path]) -> None:
    """examples/c/check.c: NULL, small and misaligned buffers, uninitialised states, an
    unknown method, a non-finite prior, wrong lengths, and the tracker (its config
    struct laid out as the header says), each with the expected status and message."""
    build = built["paper-sim"].parent
    header = build.parent / "model0.h"  # paper-sim's, from the fixture
    make = subprocess.run(["make", "-C", str(EXAMPLE), f"MODEL={header}", f"BUILD={build}", f"SANDLASH={SANDLASH}",
                           str(build / "check")], capture_output=True, text=True)
    assert make.returncode == 0, make.stdout + make.stderr
    done = subprocess.run([str(build / "check")], capture_output=True, text=True)
    lines = done.stdout.splitlines()
    assert done.returncode == 0 and all(line.startswith("ok ") for line in lines), done.stdout
    assert len(lines) == 21
