"""File I/O: CSV records and system TOML files -- exact round trips, messages that name
the file and the line or key, and writes that are all or nothing."""

import dataclasses
import os
import re
import sys

import numpy as np
import pytest

import sandlash
from conftest import random_system
from sandlash import io
from sandlash.inputs import InputSpec
from sandlash.io import InputError

if sys.version_info >= (3, 11):
    import tomllib
else:
    import tomli as tomllib


# The paper-sim scenario, written by hand (not by the code under test).
PAPER_SIM_TOML = """\
name = "paper-sim"
description = "hand-written"
dt = 0.1
steps = 1000

[l1]
A = [[0.25, 0.0], [0.1, 0.75]]
B = [0.05, 0.0]
C = [[0.4, 0.5]]

[backlash]
m1 = 0.8
m2 = 1.0
d1 = 0.01
d2 = 0.03

[l2]
A = [[0.5, 0.0], [0.3, 0.4]]
B = [0.9, 0.0]
C = [[0.3, 0.2]]

[noise]
Q = 0.005
R = 0.0002

[prior]
x0 = 0.5
P0 = 1e6

[input]
kind = "sine"
amplitude = 5.0
omega = 0.05
"""


def assert_same_scenario(got, want):
    assert got.system == want.system
    for field in ("u", "x0", "prior_x0", "prior_P0"):
        a, b = getattr(got, field), getattr(want, field)
        assert a.shape == b.shape and np.array_equal(a, b), field
    assert (got.name, got.description, got.steps, got.input) == (want.name, want.description, want.steps, want.input)


# ---------------------------------------------------------------------------------------
# System files: round trips


@pytest.mark.parametrize("fixture", ["paper_sim", "paper_xaxis"])
def test_paper_scenarios_round_trip_through_toml(tmp_path, request, fixture):
    sc = request.getfixturevalue(fixture)
    path = tmp_path / "sys.toml"
    io.write_scenario(path, sc)
    assert_same_scenario(io.load_scenario(path), sc)


def test_hand_written_file_gives_the_paper_system(tmp_path, paper_sim):
    path = tmp_path / "sys.toml"
    path.write_text(PAPER_SIM_TOML)
    sc = io.load_scenario(path)
    assert sc.system == paper_sim.system
    np.testing.assert_array_equal(sc.u, 5.0 * np.sin(0.05 * np.arange(1000)))
    np.testing.assert_array_equal(sc.prior_x0, [0.5] * 4)
    np.testing.assert_array_equal(sc.prior_P0, 1e6 * np.eye(4))
    np.testing.assert_array_equal(sc.x0, np.zeros(4))
    assert sc.input == InputSpec("sine", {"amplitude": 5.0, "omega": 0.05})
    assert sc.system.backlash.v0 == 0.0


def test_defaults_of_a_minimal_file(tmp_path):
    path = tmp_path / "plant-7.toml"
    path.write_text("dt = 0.5\n[l1]\nA = [[0.5]]\nB = [1.0]\nC = [2.0]\n"
                    "[backlash]\nm1 = 1\nm2 = 1\nd1 = 0\nd2 = 0\n"
                    "[l2]\nA = [[0.1]]\nB = [1.0]\nC = [[1.0]]\n[noise]\nQ = [1e-3, 2e-3]\nR = 0.01\n")
    sc = io.load_scenario(path)
    assert (sc.name, sc.description, sc.steps, sc.input) == ("plant-7", "", 0, None)
    assert sc.u.shape == (0,)
    np.testing.assert_array_equal(sc.x0, [0.0, 0.0])
    np.testing.assert_array_equal(sc.prior_x0, [0.0, 0.0])
    np.testing.assert_array_equal(sc.prior_P0, np.eye(2))
    np.testing.assert_array_equal(sc.system.Q, np.diag([1e-3, 2e-3]))
    np.testing.assert_array_equal(sc.system.l1.C, [[2.0]])
    assert sc.system.backlash == sandlash.Backlash(1.0, 1.0, 0.0, 0.0, 0.0)
    assert sc.system.dt == 0.5


def test_random_two_output_system_round_trips_exactly(tmp_path):
    rng = np.random.default_rng(7)
    system = random_system(rng, 3, 2, 2, dt=0.013)
    spec = InputSpec("sine", {"amplitude": float(rng.uniform(1, 3)), "omega": float(rng.uniform(0.01, 0.1)),
                              "phase": float(rng.uniform(0, 1)), "offset": -0.1})
    sc = sandlash.scenarios.Scenario(
        name="random 'p=2' \"plant\"", system=system, u=spec.generate(60), x0=rng.normal(size=5),
        prior_x0=rng.normal(size=5), prior_P0=np.diag(rng.uniform(0.5, 2.0, size=5)), steps=60,
        description="line one\nline two\ttab, ünïcode", input=spec)
    path = tmp_path / "random.toml"
    io.write_scenario(path, sc)
    assert_same_scenario(io.load_scenario(path), sc)
    # written for humans: a full Q and R as matrices, a diagonal P0 as its diagonal
    doc = tomllib.loads(path.read_text(encoding="utf-8"))
    assert np.array(doc["noise"]["Q"]).shape == (5, 5) and np.array(doc["noise"]["R"]).shape == (2, 2)
    assert np.array(doc["prior"]["P0"]).shape == (5,)
    assert np.array(doc["l2"]["C"]).shape == (2, 2)


def test_multiples_of_identity_are_written_as_numbers(paper_sim):
    doc = tomllib.loads(io.scenario_to_toml(paper_sim))
    assert doc["noise"]["Q"] == 0.005 and doc["noise"]["R"] == 0.0002 and doc["prior"]["P0"] == 1e6


def test_a_scenario_whose_u_cannot_be_written_is_refused(paper_sim):
    no_generator = dataclasses.replace(paper_sim, input=None, u=np.ones(3))
    with pytest.raises(ValueError, match="no input generator"):
        io.scenario_to_toml(no_generator)
    altered = dataclasses.replace(paper_sim, u=paper_sim.u + 1.0)
    with pytest.raises(ValueError, match="not what its input"):
        io.scenario_to_toml(altered)


# ---------------------------------------------------------------------------------------
# System files: bad input


def toml_case(tmp_path, text):
    path = tmp_path / "sys.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("edit, message", [
    (("[l1]\n", "[l1]\nD = [[1.0]]\n"), "sys.toml: unknown key 'l1.D' (expected one of A, B, C, Cy, continuous)"),
    (("dt = 0.1\n", "dt = 0.1\ndtt = 0.1\n"), "sys.toml: unknown key 'dtt' (expected one of name,"),
    (("omega = 0.05\n", "omega = 0.05\nfrequency = 1.0\n"), "sys.toml: unknown key 'input.frequency'"),
    (("d2 = 0.03\n", ""), "sys.toml: missing key 'backlash.d2'"),
    (("dt = 0.1\n", ""), "sys.toml: missing key 'dt'"),
    (("[noise]\nQ = 0.005\nR = 0.0002\n", ""), "sys.toml: missing table [noise]"),
    (("m1 = 0.8", "m1 = -1"), "sys.toml: backlash.m1 must be > 0, got -1.0"),
    (("C = [[0.3, 0.2]]", "C = [[0.3, 0.2, 0.1]]"), "sys.toml: l2.C has 3 columns but l2.A is 2x2"),
    (("Q = 0.005", "Q = [0.005, 0.005]"), "sys.toml: noise.Q has 2 diagonal entries but the system needs 4"),
    (("x0 = 0.5", "x0 = [0.5, 0.5]"), "sys.toml: prior.x0 has 2 entries but the system has n1 + n2 = 4"),
    (("steps = 1000", "steps = 1000.5"), "sys.toml: steps must be an integer >= 0, got the number 1000.5"),
    (("steps = 1000", 'steps = "1000"'), "sys.toml: steps must be an integer >= 0, got the string '1000'"),
    (("steps = 1000", "steps = -1"), "sys.toml: steps must be an integer >= 0"),
    (("steps = 1000\n", ""), "sys.toml: missing key 'steps'"),
    (('kind = "sine"', 'kind = "triangle"'), "sys.toml: input.kind: unknown input kind 'triangle'; known: sine, "
                                             "square-plus-sine"),
    (("d1 = 0.01", 'd1 = "0.01"'), "sys.toml: backlash.d1 must be a number, got the string '0.01'"),
    (("B = [0.05, 0.0]", 'B = [0.05, "x"]'), "sys.toml: l1.B, entry 2 must be a number, got the string 'x'"),
    (("A = [[0.25, 0.0], [0.1, 0.75]]", "A = [[0.25, 0.0], [0.1]]"), "sys.toml: l1.A: row 2 has 1 entry but row 1 has 2"),
    (("R = 0.0002", "R = 0.0"), "sys.toml: noise.R must be positive definite"),
    (("dt = 0.1", "dt = -0.1"), "sys.toml: dt must be > 0"),
    (("[l2]\n", "[l2]\nsteps = 3\n"), "sys.toml: unknown key 'l2.steps'.*top-level key"),
])
def test_bad_system_files_name_the_file_and_key(tmp_path, edit, message):
    old, new = edit
    assert old in PAPER_SIM_TOML
    path = toml_case(tmp_path, PAPER_SIM_TOML.replace(old, new, 1))
    with pytest.raises(InputError, match=re.escape(message) if ".*" not in message else message):
        io.load_scenario(path)


def test_toml_syntax_error_gives_the_parser_message_and_file(tmp_path):
    line = PAPER_SIM_TOML.splitlines().index("m2 = 1.0") + 1
    path = toml_case(tmp_path, PAPER_SIM_TOML.replace("m2 = 1.0", "m2 = = 1.0"))
    with pytest.raises(InputError, match=rf"sys\.toml: TOML syntax error: .*line {line}\b") as info:
        io.load_scenario(path)
    assert info.value.path == str(path)


def test_missing_system_file(tmp_path):
    with pytest.raises(InputError, match=r"nope\.toml: no such file"):
        io.load_scenario(tmp_path / "nope.toml")


# ---------------------------------------------------------------------------------------
# CSV records


def test_trajectory_round_trips_exactly_with_missing_measurements(tmp_path, paper_sim):
    sc = paper_sim
    traj = sandlash.simulate(sc.system, sc.u[:300], seed=3, x0=sc.x0)
    y = traj.y.copy()
    y[[5, 6, 100], 0] = np.nan
    traj = dataclasses.replace(traj, y=y)
    path = tmp_path / "sim.csv"
    io.write_trajectory(path, traj, sc.system)
    header, cols = io.read_csv(path)
    assert header == ["k", "t", "u", "y", "x1_1", "x1_2", "x2_1", "x2_2",
                      "clean_x1_1", "clean_x1_2", "clean_x2_1", "clean_x2_2", "o", "v", "zone"]
    assert cols["y"][5] == "" and cols["k"][:3] == ["0", "1", "2"]
    data = io.read_data(path, sc.system)
    np.testing.assert_array_equal(data.u, traj.u)
    np.testing.assert_array_equal(data.t, traj.t)
    assert data.y.shape == (300, 1) and np.array_equal(data.y, y, equal_nan=True)
    np.testing.assert_array_equal(data.x, traj.x)
    np.testing.assert_array_equal(data.x_clean, traj.x_clean)
    np.testing.assert_array_equal(np.array(cols["zone"], dtype=int), traj.zone)
    np.testing.assert_array_equal(io.read_u(path), traj.u)


def test_two_output_trajectory_round_trips(tmp_path):
    rng = np.random.default_rng(11)
    system = random_system(rng, 2, 3, 2)
    traj = sandlash.simulate(system, rng.normal(size=80), seed=1)
    path = tmp_path / "sim2.csv"
    io.write_trajectory(path, traj, system)
    header, _ = io.read_csv(path)
    assert header[3:5] == ["y_1", "y_2"] and "x2_3" in header and "clean_x2_3" in header
    data = io.read_data(path, system)
    np.testing.assert_array_equal(data.y, traj.y)
    np.testing.assert_array_equal(data.x, traj.x)
    np.testing.assert_array_equal(data.x_clean, traj.x_clean)


def test_estimate_csv_has_the_documented_header(tmp_path, paper_sim):
    sc = paper_sim
    traj = sandlash.simulate(sc.system, sc.u[:100], seed=0, x0=sc.x0)
    est = sandlash.estimate(sc.system, traj.u, traj.y, "mkf", x0=sc.prior_x0, P0=sc.prior_P0)
    path = tmp_path / "est.csv"
    io.write_estimate(path, est, sc.system, traj.t)
    header, cols = io.read_csv(path)
    assert header == ["k", "t", "xhat1_1", "xhat1_2", "xhat2_1", "xhat2_2",
                      "std1_1", "std1_2", "std2_1", "std2_2", "zone", "v", "updated"]
    assert set(cols["updated"]) <= {"0", "1"}
    np.testing.assert_array_equal(np.array(cols["updated"], dtype=int), est.updated.astype(int))
    np.testing.assert_array_equal(np.array(cols["std1_1"], dtype=float), np.sqrt(est.P[:, 0, 0]))
    np.testing.assert_array_equal(np.array(cols["xhat2_2"], dtype=float), est.x[:, 3])
    np.testing.assert_array_equal(np.array(cols["t"], dtype=float), traj.t)


def test_write_csv_formats(tmp_path):
    path = tmp_path / "f.csv"
    io.write_csv(path, ["f", "i", "b", "s"], [[0.1, np.nan, 1e-300], np.array([1, -2, 3], dtype=np.int8),
                                              [True, False, True], ["a", "b,c", ""]])
    assert path.read_text() == 'f,i,b,s\n0.1,1,1,a\n,-2,0,"b,c"\n1e-300,3,1,\n'


def test_p1_accepts_y_1_and_spaces_in_the_header(tmp_path, paper_sim):
    path = tmp_path / "d.csv"
    path.write_text("u, y_1\n1.5, 2\n-0.25,\n")
    data = io.read_data(path, paper_sim.system)
    np.testing.assert_array_equal(data.u, [1.5, -0.25])
    assert np.array_equal(data.y, [[2.0], [np.nan]], equal_nan=True)
    assert (data.t, data.x, data.x_clean) == (None, None, None)


GOOD_CSV = "t,u,y\n0.0,1.0,0.5\n0.1,2.0,0.25\n0.2,3.0,0.125\n"


@pytest.mark.parametrize("text, pattern", [
    ("t,y\n0,1\n", r"d\.csv, line 1: missing column 'u' \(the input\); columns found: t, y"),
    ("t,u\n0,1\n", r"d\.csv, line 1: missing column 'y' .*columns found: t, u"),
    (GOOD_CSV.replace("2.0", "abc"), r"d\.csv, line 3, column 'u': 'abc' is not a number"),
    (GOOD_CSV.replace("2.0", "inf"), r"d\.csv, line 3, column 'u': 'inf' is not finite"),
    (GOOD_CSV.replace("2.0", "nan"), r"d\.csv, line 3, column 'u': 'nan' is not finite"),
    (GOOD_CSV.replace("2.0", ""), r"d\.csv, line 3, column 'u': empty cell"),
    (GOOD_CSV.replace("0.125", "-inf"), r"d\.csv, line 4, column 'y': '-inf' is not finite"),
    (GOOD_CSV.replace("0.125", "x"), r"d\.csv, line 4, column 'y': 'x' is not a number"),
    (GOOD_CSV.replace("0.1,", "zero,"), r"d\.csv, line 3, column 't': 'zero' is not a number"),
    (GOOD_CSV.replace("0.1,2.0,0.25", "0.1,2.0,0.25,9"), r"d\.csv, line 3: the row has 4 cells but the header "
                                                         r"\(line 1\) has 3 columns"),
    (GOOD_CSV.replace("0.1,2.0,0.25", "0.1,2.0"), r"d\.csv, line 3: the row has 2 cells"),
    (GOOD_CSV.replace("0.1,2.0,0.25\n", "\n"), r"d\.csv, line 3: the row is empty"),
    ("", r"d\.csv: the file is empty"),
    ("\n\n", r"d\.csv: the file is empty"),
    ("t,u,y\n", r"d\.csv: no data rows"),
    ("0.0,1.0,0.5\n0.1,2.0,0.25\n", r"d\.csv, line 1: no header"),
    ("t,u,u\n0,1,2\n", r"d\.csv, line 1: column name 'u' appears twice \(columns 2 and 3\)"),
    ("t,,y\n0,1,2\n", r"d\.csv, line 1: column 2 of the header has no name"),
    ("u,y,y_1\n0,1,2\n", r"d\.csv, line 1: both 'y' and 'y_1'"),
])
def test_bad_records_name_the_file_line_and_column(tmp_path, paper_sim, text, pattern):
    path = tmp_path / "d.csv"
    path.write_text(text)
    with pytest.raises(InputError, match=pattern):
        io.read_data(path, paper_sim.system)


def test_two_output_system_needs_every_output_column(tmp_path):
    system = random_system(np.random.default_rng(0), 2, 2, 2)
    path = tmp_path / "d.csv"
    path.write_text("u,y_1\n1,2\n")
    with pytest.raises(InputError, match=r"d\.csv, line 1: missing column 'y_2' \(the system has p = 2"):
        io.read_data(path, system)


def test_read_u_rules(tmp_path):
    path = tmp_path / "u.csv"
    path.write_text("u,other\n1,x\n2,y\n\n\n")  # blank lines at the end are ignored
    np.testing.assert_array_equal(io.read_u(path), [1.0, 2.0])
    path.write_text("u\n1\n\n2\n")  # a blank line between rows is not a sample
    with pytest.raises(InputError, match=r"u\.csv, line 3: the row is empty"):
        io.read_u(path)
    path.write_text("v\n1\n")
    with pytest.raises(InputError, match=r"u\.csv, line 1: missing column 'u'.*columns found: v"):
        io.read_u(path)
    with pytest.raises(InputError, match=r"none\.csv: no such file"):
        io.read_u(tmp_path / "none.csv")


def test_a_single_column_with_a_missing_value_round_trips(tmp_path):
    path = tmp_path / "y.csv"
    io.write_csv(path, ["y"], [[1.0, np.nan, 3.0]])
    assert io.read_csv(path) == (["y"], {"y": ["1.0", "", "3.0"]})


# ---------------------------------------------------------------------------------------
# Atomic writes


class Boom(RuntimeError):
    pass


def test_atomic_write_leaves_nothing_when_it_fails(tmp_path):
    target = tmp_path / "out.csv"
    with pytest.raises(Boom):
        with io.atomic_write(target) as f:
            f.write("half a file")
            raise Boom
    assert os.listdir(tmp_path) == []


def test_atomic_write_keeps_an_existing_file_when_it_fails(tmp_path):
    target = tmp_path / "out.csv"
    target.write_text("old content\n")
    with pytest.raises(Boom):
        with io.atomic_write(target, "wb") as f:
            f.write(b"new")
            raise Boom
    assert target.read_text() == "old content\n"
    assert os.listdir(tmp_path) == ["out.csv"]
    # a failing writer (a column that cannot be formatted) leaves it untouched too
    with pytest.raises(ValueError):
        io.write_csv(target, ["a", "b"], [[1.0, 2.0], [1.0]])
    assert target.read_text() == "old content\n" and os.listdir(tmp_path) == ["out.csv"]


def test_atomic_write_replaces_and_gives_normal_permissions(tmp_path):
    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    target = tmp_path / "new.txt"
    with io.atomic_write(target) as f:
        f.write("line\n")
    assert target.read_bytes() == b"line\n"
    assert os.stat(target).st_mode & 0o777 == os.stat(plain).st_mode & 0o777
    os.chmod(target, 0o640)
    with io.atomic_write(target) as f:
        f.write("second\n")
    assert target.read_text() == "second\n" and os.stat(target).st_mode & 0o777 == 0o640
    assert sorted(os.listdir(tmp_path)) == ["new.txt", "plain.txt"]


def test_the_documented_example_is_the_paper_system(tmp_path, paper_sim):
    doc = os.path.join(os.path.dirname(__file__), os.pardir, "docs", "system-toml.md")
    with open(doc, encoding="utf-8") as f:
        text = f.read()
    example = text.split("```toml\n", 1)[1].split("```", 1)[0]
    path = tmp_path / "example.toml"
    path.write_text(example, encoding="utf-8")
    assert_same_scenario(io.load_scenario(path), paper_sim)


def test_write_text_png_and_make_folder(tmp_path):
    folder = io.make_folder(tmp_path / "a" / "b")
    assert folder == tmp_path / "a" / "b" and folder.is_dir()
    assert io.make_folder(folder) == folder  # an existing folder is fine
    text = "é\r\nno newline translation"
    assert io.write_text(folder / "t.md", text) == folder / "t.md"
    assert (folder / "t.md").read_bytes() == text.encode("utf-8")
    rgb = np.zeros((20, 30, 3), dtype=np.uint8)
    rgb[5:10, :, 0] = 255
    png = io.write_png(folder / "i.png", rgb, colors=4)
    import matplotlib.image

    img = matplotlib.image.imread(png)
    assert png.read_bytes()[:4] == b"\x89PNG" and img.shape[:2] == (20, 30)
    assert img[7, 3, 0] == 1.0 and img[0, 0, 0] == 0.0
    with pytest.raises(ValueError, match="uint8"):
        io.write_png(folder / "bad.png", rgb.astype(float))
    assert sorted(os.listdir(folder)) == ["i.png", "t.md"]


def test_an_identified_model_as_a_system_file(tmp_path, paper_xaxis):
    class Identified:  # what io needs of an Identification
        structure = dataclasses.make_dataclass("S", ["n1", "n2", "p1", "p"])(2, 2, 0, 1)
        criterion = "prediction"
        fit = 0.987654
        system = paper_xaxis.system
        prior_x0 = np.zeros(4)
        prior_P0 = 1e-2 * np.eye(4)
        steps = 1234
        play_u, play_u_std, play_y, play_y_std = 0.32, 0.0015, [12.1], [0.09]
        converged, sources, initial, offsets_estimated = True, ("rig.csv",), (), True

        def table(self):
            return "parameter  estimate  std err\na11        0.5       0.01"

    text = io.identification_to_toml(Identified(), name="axis", description="from rig.csv")
    lines = text.splitlines()
    assert lines[0] == "# sandlash system file (docs/system-toml.md)"
    assert lines[1] == ("# identified with orders (2, 2), criterion prediction, normalised m1 = 1, B22[0] = 1 "
                        "(docs/identification.md)")
    assert lines[2:5] == ["# simulation fit on the record 0.9877; standard errors:",
                          "#   parameter  estimate  std err", "#   a11        0.5       0.01"]
    body, _, identified = "\n".join(lines[5:]).partition("\n\n# what the identification found")
    assert body + "\n" == io.scenario_to_toml(sandlash.scenarios.from_identification(
        Identified(), "axis", "from rig.csv")).split("\n", 1)[1]
    import tomllib
    assert tomllib.loads(text)["identified"] == dict(play_u=0.32, play_u_std=0.0015, play_y_1=12.1, play_y_1_std=0.09,
                                                     fit=0.987654, converged=True, criterion="prediction",
                                                     records=["rig.csv"], offsets_estimated=True, steps=1234)
    path = io.write_identified(tmp_path / "axis.toml", Identified(), name="axis", description="from rig.csv")
    assert path.read_text(encoding="utf-8") == text
    sc = io.load_scenario(path)
    assert sc.system == paper_xaxis.system and sc.name == "axis" and sc.description == "from rig.csv"
    assert sc.steps == 1234 and sc.input is None and sc.u.size == 0
    np.testing.assert_array_equal(sc.prior_P0, 1e-2 * np.eye(4))
    np.testing.assert_array_equal(sc.prior_x0, np.zeros(4))
