"""Nothing lost, nothing silently wrong (issue 10, items 1, 2, 3, 4, 5 and 11).

Every case here was tried by hand first; each asserts the behaviour a user relies on:
an output never destroys an input, a device is written into and never replaced, an
interrupted run leaves no temporary file or half-built folder, sizes are refused before
anything is allocated, and every refusal is one line naming the place and what was
expected.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
import warnings

import numpy as np
import pytest

import sandlash
from sandlash import io
from sandlash.cli import main
from sandlash.model import FieldTypeError, UnstableBlockWarning


def run(argv, capsys):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


def listing(folder) -> list[str]:
    return sorted(os.listdir(folder))


@pytest.fixture(autouse=True)
def devices_are_never_renamed_over(monkeypatch):
    """A regression of item 2 run as root would replace /dev/null or /dev/full with a
    regular file for every process on the machine: here a rename onto /dev or /proc
    fails the test instead of happening."""
    for name in ("replace", "rename"):
        real = getattr(os, name)

        def guarded(src, dst, *a, _real=real, **kw):
            if os.path.abspath(os.fspath(dst)).startswith(("/dev/", "/proc/")):
                raise AssertionError(f"renamed a file onto {dst}")
            return _real(src, dst, *a, **kw)

        monkeypatch.setattr(os, name, guarded)


GUARD = ("import os\n"
         "for _n in ('replace', 'rename'):\n"
         "    def _g(s, d, *a, _r=getattr(os, _n), **k):\n"
         "        assert not os.path.abspath(os.fspath(d)).startswith(('/dev/', '/proc/')), d\n"
         "        return _r(s, d, *a, **k)\n"
         "    setattr(os, _n, _g)\n"
         "import sys, sandlash.cli\n"
         "sys.exit(sandlash.cli.main(sys.argv[1:]))\n")


@pytest.fixture
def record(tmp_path, capsys):
    """A simulated paper-sim record d.csv of 40 steps, and its bytes."""
    path = tmp_path / "d.csv"
    assert run(["simulate", "paper-sim", "--steps", 40, "--out", path], capsys)[0] == 0
    return path, path.read_bytes()


# ---------------------------------------------------------------------------------------
# 1. An output never destroys an input

def _same_file_cases(tmp_path, d):
    toml = tmp_path / "sys.toml"
    toml.write_text(io.scenario_to_toml(sandlash.scenarios.paper_sim()))
    u = tmp_path / "u.csv"
    io.write_csv(u, ["u"], [np.linspace(-1, 1, 30)])
    hard = tmp_path / "hard.csv"
    os.link(d, hard)
    sym = tmp_path / "sym.csv"
    os.symlink(d, sym)
    return {
        "estimate --out = --data": (["estimate", "paper-sim", "--data", d, "--out", d], d),
        "estimate --plot = --data": (["estimate", "paper-sim", "--data", d, "--out", tmp_path / "e.csv",
                                      "--plot", tmp_path / "d.png"], None),
        "estimate --out = a hard link of --data": (["estimate", "paper-sim", "--data", d, "--out", hard], d),
        "estimate --data a symbolic link of --out": (["estimate", "paper-sim", "--data", sym, "--out", d], d),
        "estimate --out = SYSTEM": (["estimate", toml, "--data", d, "--out", toml], toml),
        "simulate --out = --input": (["simulate", "paper-sim", "--input", u, "--out", u], u),
        "simulate --out = SYSTEM": (["simulate", toml, "--out", toml], toml),
        "identify --out = --data": (["identify", "--data", d, "--orders", "2,2", "--out", d], d),
        "identify --out = --validate": (["identify", "--data", d, "--orders", "2,2", "--validate", u, "--out", u], u),
        "track --out = --data": (["track", "paper-sim", "--data", d, "--out", d], d),
    }


@pytest.mark.parametrize("case", ["estimate --out = --data", "estimate --out = a hard link of --data",
                                  "estimate --data a symbolic link of --out", "estimate --out = SYSTEM",
                                  "simulate --out = --input", "simulate --out = SYSTEM", "identify --out = --data",
                                  "identify --out = --validate", "track --out = --data"])
def test_an_output_that_is_an_input_is_refused_and_the_input_kept(tmp_path, capsys, record, case):
    d, _ = record
    argv, victim = _same_file_cases(tmp_path, d)[case]
    before = victim.read_bytes()
    files = listing(tmp_path)
    code, out, err = run(argv, capsys)
    line = one_error_line(err)
    assert code == 2 and "is the same file as input" in line and "must not overwrite" in line, line
    assert victim.read_bytes() == before
    assert listing(tmp_path) == files  # nothing written, no temporary file


def test_plot_and_out_the_same_file_is_refused(tmp_path, capsys, record):
    d, _ = record
    x = tmp_path / "x.png"
    code, _, err = run(["estimate", "paper-sim", "--data", d, "--out", x, "--plot", x], capsys)
    assert code == 2 and "--plot" in one_error_line(err) and "same file as output --out" in err
    assert not x.exists()
    # a plot named like the data: refused by its suffix before anything is compared
    code, _, err = run(["estimate", "paper-sim", "--data", d, "--out", tmp_path / "e.csv", "--plot", d], capsys)
    assert code == 2 and "expected a file name ending in .png" in one_error_line(err)
    assert d.read_bytes() == record[1]


def test_a_plot_that_is_a_link_to_the_data_is_refused(tmp_path, capsys, record):
    d, data = record
    link = tmp_path / "fig.png"
    os.symlink(d, link)
    code, _, err = run(["estimate", "paper-sim", "--data", d, "--out", tmp_path / "e.csv", "--plot", link], capsys)
    assert code == 2 and "same file as input --data" in one_error_line(err)
    assert d.read_bytes() == data


def test_an_input_inside_an_output_folder_is_refused(tmp_path, capsys):
    out = tmp_path / "cmp"
    out.mkdir()
    u = out / "compare.csv"  # named like a file of the report, so the folder check alone would let it pass
    io.write_csv(u, ["u"], [np.zeros(30)])
    code, _, err = run(["compare", "paper-sim", "--input", u, "--methods", "kf", "--reference", "kf", "--runs", 1,
                        "--out", out], capsys)
    assert code == 2 and "lies in the output folder" in one_error_line(err)
    assert io.read_u(u).shape == (30,)


def test_distinct_outputs_with_a_link_elsewhere_still_work(tmp_path, capsys, record):
    d, data = record
    est = tmp_path / "est.csv"
    est.write_text("old\n")
    link = tmp_path / "est-link.csv"
    os.symlink(est, link)
    code, _, err = run(["estimate", "paper-sim", "--data", d, "--out", link], capsys)
    assert code == 0, err
    # the link is followed: the file it names is replaced, the link itself stays a link
    assert os.path.islink(link) and est.read_text().startswith("k,t,")
    assert d.read_bytes() == data


# ---------------------------------------------------------------------------------------
# 2. A device is not a file

@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="no /dev/full")
def test_dev_full_is_one_error_line_and_stays_a_device(tmp_path, capsys, record):
    d, _ = record
    code, _, err = run(["estimate", "paper-sim", "--data", d, "--out", "/dev/full"], capsys)
    assert code == 2 and one_error_line(err) == "sandlash: error: cannot write /dev/full: No space left on device"
    assert os.path.exists("/dev/full") and not os.path.isfile("/dev/full")


@pytest.mark.skipif(not os.path.exists("/dev/null"), reason="no /dev/null")
def test_dev_null_is_written_into(tmp_path, capsys, record):
    d, _ = record
    code, _, err = run(["estimate", "paper-sim", "--data", d, "--out", "/dev/null"], capsys)
    assert code == 0, err
    assert not os.path.isfile("/dev/null")
    assert not [n for n in os.listdir("/dev") if n.startswith(".null.")]  # no temporary file left in /dev


def test_dash_is_standard_output_and_the_messages_go_to_stderr(tmp_path, capsys, record):
    d, _ = record
    code, out, err = run(["estimate", "paper-sim", "--data", d, "--out", "-", "--method", "kf"], capsys)
    assert code == 0
    assert out.startswith("k,t,xhat1_1") and len(out.splitlines()) == 41
    assert "RMSE" in err and "RMSE" not in out
    sc = sandlash.scenarios.paper_sim()
    data = io.read_data(d, sc.system)
    est = sandlash.estimate(sc.system, data.u, data.y, "kf", x0=sc.prior_x0, P0=sc.prior_P0)
    first = out.splitlines()[5].split(",")
    assert float(first[2]) == est.x[4, 0]


@pytest.mark.skipif(not os.path.exists("/dev/stdout"), reason="no /dev/stdout")
def test_dev_stdout_in_a_subprocess(tmp_path, record):
    d, _ = record
    res = subprocess.run([sys.executable, "-c", GUARD, "estimate", "paper-sim", "--data", str(d),
                          "--out", "/dev/stdout"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("k,t,") and len(res.stdout.splitlines()) == 41
    assert "wrote /dev/stdout" in res.stderr
    res = subprocess.run([sys.executable, "-c", GUARD, "simulate", "paper-sim", "--steps", "5",
                          "--out", "-"], capture_output=True, text=True)
    lines = res.stdout.splitlines()
    assert res.returncode == 0 and lines[0].startswith("k,t,u,y") and len(lines) == 6


def test_two_outputs_to_standard_output_are_refused(tmp_path, capsys, record):
    d, _ = record
    code, _, err = run(["estimate", "paper-sim", "--data", d, "--out", "-", "--plot", "-"], capsys)
    assert code == 2 and "both are standard output" in one_error_line(err)


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
def test_a_fifo_is_written_into(tmp_path, record):
    d, _ = record
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_bytes()))
    reader.start()
    res = subprocess.run([sys.executable, "-m", "sandlash.cli", "estimate", "paper-sim", "--data", str(d),
                          "--out", str(fifo)], capture_output=True, text=True, timeout=120)
    reader.join(60)
    assert res.returncode == 0, res.stderr
    assert got and got[0].startswith(b"k,t,") and len(got[0].splitlines()) == 41
    assert listing(tmp_path) == ["d.csv", "pipe"] and not os.path.isfile(fifo)


def test_atomic_write_of_a_folder_names_it(tmp_path):
    with pytest.raises(IsADirectoryError, match=f"cannot write {tmp_path}: it is a folder"):
        with io.atomic_write(tmp_path) as f:
            f.write("x")
    assert listing(tmp_path) == []


# ---------------------------------------------------------------------------------------
# 3. Interrupted runs leave nothing

def _wait_for(predicate, proc, seconds=120.0):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if predicate():
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.005)
    return False


def _default_sigint():
    # a job started in the background (`make test &`, some CI runners) inherits SIGINT
    # ignored, and a Python started so never turns Ctrl-C into KeyboardInterrupt (as
    # the shell intends); the command is tested as a terminal runs it
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _cli(*argv):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "sandlash.cli", *map(str, argv)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, preexec_fn=_default_sigint)


@pytest.fixture(scope="module")
def long_record(tmp_path_factory):
    folder = tmp_path_factory.mktemp("long")
    path = folder / "long.csv"
    sc = sandlash.scenarios.paper_sim()
    traj = sandlash.simulate(sc.system, sc.input.generate(60_000), seed=3, x0=sc.x0)
    io.write_trajectory(path, traj, sc.system)
    return path


@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_during_estimate_leaves_no_temporary_file(tmp_path, long_record, sig, code):
    out = tmp_path / "est.csv"
    proc = _cli("estimate", "paper-sim", "--data", long_record, "--method", "kf", "--out", out)
    started = _wait_for(lambda: any(n.startswith(".est.csv.") for n in os.listdir(tmp_path)), proc)
    if not started:
        proc.kill()
        pytest.fail(f"no temporary file appeared: {proc.communicate()}")
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err
    assert len(err.strip().splitlines()) == 1 and signal.Signals(sig).name in err
    assert listing(tmp_path) == []


@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_during_reproduce_leaves_no_folder(tmp_path, sig, code):
    out = tmp_path / "figs"
    proc = _cli("reproduce", "paper-sim", "--out", out, "--runs", 400)
    started = _wait_for(lambda: any(n.startswith(".figs.") for n in os.listdir(tmp_path)), proc)
    if not started:
        proc.kill()
        pytest.fail(f"no hidden folder appeared: {proc.communicate()}")
    time.sleep(0.2)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == code, err
    assert listing(tmp_path) == []


def test_reproduce_writes_its_folder_and_refuses_a_foreign_one(tmp_path, capsys):
    out = tmp_path / "figs"
    assert run(["reproduce", "paper-sim", "--out", out, "--runs", 2], capsys)[0] == 0
    names = listing(out)
    assert names == sorted(sandlash.reproduce.output_names("paper-sim"))
    assert listing(tmp_path) == ["figs"]
    # a folder holding something else is refused before any work, and kept as it was
    (out / "notes.txt").write_text("mine")
    code, _, err = run(["reproduce", "paper-sim", "--out", out, "--runs", 2], capsys)
    assert code == 2 and "'notes.txt'" in one_error_line(err) and "replaced whole" in err
    assert (out / "notes.txt").read_text() == "mine" and len(listing(out)) == len(names) + 1


def test_a_previous_report_is_replaced_whole(tmp_path, capsys):
    out = tmp_path / "cmp"
    argv = ["compare", "paper-sim", "--methods", "kf", "--reference", "skf", "--workers", 1, "--out", out]
    assert run(argv + ["--runs", 2], capsys)[0] == 0
    first = (out / "compare.md").read_text()
    assert run(argv + ["--runs", 3, "--seed", 5], capsys)[0] == 0
    assert listing(out) == sorted(sandlash.compare.REPORT_FILES) and (out / "compare.md").read_text() != first
    assert listing(tmp_path) == ["cmp"]  # nothing left beside it (the old folder, the building one)


def test_reproduce_into_a_file_is_one_clear_line(tmp_path, capsys):
    f = tmp_path / "f"
    f.write_text("keep")
    code, _, err = run(["reproduce", "paper-sim", "--out", f, "--runs", 1], capsys)
    assert code == 2 and "is a file, not a folder" in one_error_line(err) and "Errno" not in err
    assert f.read_text() == "keep"


def test_compare_report_folder_appears_whole(tmp_path, capsys):
    out = tmp_path / "sub" / "cmp"
    code, _, err = run(["compare", "paper-sim", "--methods", "kf", "--reference", "skf", "--runs", 2, "--workers", 1,
                        "--out", out], capsys)
    assert code == 0, err
    assert listing(out) == sorted(sandlash.compare.REPORT_FILES)
    assert listing(out.parent) == ["cmp"]


def test_atomic_folder_leaves_nothing_when_the_block_fails(tmp_path):
    target = tmp_path / "out"
    with pytest.raises(RuntimeError):
        with io.atomic_folder(target, ["a.txt"]) as building:
            io.write_text(building / "a.txt", "half")
            raise RuntimeError("stop")
    assert listing(tmp_path) == []
    target.mkdir()
    io.write_text(target / "a.txt", "old")
    with pytest.raises(KeyboardInterrupt):
        with io.atomic_folder(target, ["a.txt"]) as building:
            io.write_text(building / "a.txt", "new")
            raise KeyboardInterrupt
    assert listing(tmp_path) == ["out"] and (target / "a.txt").read_text() == "old"


# ---------------------------------------------------------------------------------------
# 4 (Python). An unstable block warns

def _unstable():
    return sandlash.SandwichSystem(l1=([[0.25, 0.0], [0.1, 2.75]], [1.0, 0.0], [[1.0, 0.0]]),
                                   backlash=sandlash.Backlash(1.0, 1.0, 0.1, 0.1),
                                   l2=([[0.5]], [1.0], [[1.0]]), Q=1e-4, R=1e-3)


def test_a_block_with_spectral_radius_above_one_warns_naming_it():
    with pytest.warns(UnstableBlockWarning, match=r"l1\.A has spectral radius 2\.75 > 1") as caught:
        _unstable()
    w = [c.message for c in caught if isinstance(c.message, UnstableBlockWarning)][0]
    assert w.block == "l1" and w.radius == pytest.approx(2.75, rel=1e-12)
    # stable blocks, and an integrator (radius exactly 1), do not warn
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sandlash.scenarios.paper_sim()
        sandlash.SandwichSystem(l1=([[1.0]], [1.0], [[1.0]]), backlash=sandlash.Backlash(1.0, 1.0, 0.1, 0.1),
                                l2=([[0.5]], [1.0], [[1.0]]), Q=1e-4, R=1e-3)


def test_loading_an_unstable_system_file_warns_in_one_line(tmp_path):
    text = io.scenario_to_toml(sandlash.scenarios.paper_sim()).replace("[0.1, 0.75]", "[0.1, 2.75]")
    path = tmp_path / "unstable.toml"
    path.write_text(text)
    with pytest.warns(UnstableBlockWarning, match="l1.A"):
        io.load_scenario(path)
    res = subprocess.run([sys.executable, "-m", "sandlash.cli", "info", str(path)], capture_output=True, text=True)
    warned = [line for line in res.stderr.splitlines() if "warning" in line]
    assert warned == ["sandlash: warning: l1.A has spectral radius 2.75 > 1: the block is unstable, its states grow "
                      "without bound (a long simulation overflows, a filter diverges)"], res.stderr


# ---------------------------------------------------------------------------------------
# 5. Sizes are checked

def test_a_huge_steps_is_one_line_before_allocating(tmp_path, capsys):
    code, _, err = run(["simulate", "paper-sim", "--steps", 10 ** 11, "--out", tmp_path / "s.csv"], capsys)
    # simulate streams, so memory is no limit; the output's file system is, checked first
    line = one_error_line(err)
    assert code == 2 and "--steps 100000000000 (100000000000 rows of 8 columns" in line, line
    assert "would write at least 1.6 TB, more than the" in line
    text = io.scenario_to_toml(sandlash.scenarios.paper_sim()).replace("steps = 1000", "steps = 100000000000")
    toml = tmp_path / "big.toml"
    toml.write_text(text)
    code, _, err = run(["simulate", toml, "--out", tmp_path / "s.csv"], capsys)
    assert code == 2 and one_error_line(err).startswith(f"sandlash: error: {toml}: steps = 100000000000")
    assert listing(tmp_path) == ["big.toml"]
    with pytest.raises(MemoryError, match="needs 1.6 TB"):
        sandlash.inputs.sine(10 ** 11)


def test_a_huge_particle_count_is_one_line(tmp_path, capsys):
    code, _, err = run(["compare", "paper-sim", "--methods", "pf:100000000000", "--reference", "kf", "--runs", 1,
                        "--out", tmp_path / "c"], capsys)
    assert code == 2 and "particles" in one_error_line(err)


# ---------------------------------------------------------------------------------------
# 11. Clear errors everywhere: each case tried, with the text its one line must hold

def _toml(tmp_path, old, new, name="s.toml"):
    text = io.scenario_to_toml(sandlash.scenarios.paper_sim())
    assert old in text
    path = tmp_path / name
    path.write_text(text.replace(old, new))
    return path


def _edit_record(path, column, rows_values):
    lines = path.read_text().splitlines()
    j = lines[0].split(",").index(column)
    for row, value in rows_values:
        cells = lines[row + 1].split(",")
        cells[j] = value
        lines[row + 1] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")


CLEAR = {
    # case: (build argv from tmp_path and the record d, text the line holds)
    "--out a folder": (lambda t, d: ["estimate", "paper-sim", "--data", d, "--out", t],
                       "is a folder; expected a file name"),
    "--seed -1": (lambda t, d: ["simulate", "paper-sim", "--seed", -1, "--out", t / "s.csv"],
                  "argument --seed: expected an integer >= 0, got '-1' (see sandlash simulate --help)"),
    "SYSTEM a folder": (lambda t, d: ["simulate", t, "--out", t / "s.csv"], "is a folder; expected a scenario name"),
    "Q with a tiny negative variance": (lambda t, d: ["simulate", _toml(t, "Q = 0.005", "Q = [0.005, 0.005, 0.005, "
                                                                                       "-1e-30]"),
                                                      "--out", t / "s.csv"], "noise.Q[3, 3] is -1e-30"),
    "usage error": (lambda t, d: ["estimate", "paper-sim", "--data", d],
                    "sandlash estimate: error: the following arguments are required: --out (see sandlash estimate "
                    "--help)"),
    "omega = -1e308": (lambda t, d: ["simulate", _toml(t, "omega = 0.05", "omega = -1e308"), "--out", t / "s.csv"],
                       "input: sine with these parameters gives non-finite values of u"),
    "k going backwards": (lambda t, d: (_edit_record(d, "k", [(5, "3")]),
                                        ["estimate", "paper-sim", "--data", d, "--out", t / "e.csv"])[1],
                          "line 7, column 'k': k = 3 after k = 4 on line 6: k goes backwards"),
    "k repeating": (lambda t, d: (_edit_record(d, "k", [(5, "4")]),
                                  ["estimate", "paper-sim", "--data", d, "--out", t / "e.csv"])[1], "k repeats"),
    "k skipping": (lambda t, d: (_edit_record(d, "k", [(5, "6")]),
                                 ["estimate", "paper-sim", "--data", d, "--out", t / "e.csv"])[1], "k skips 1 step"),
    "t negative": (lambda t, d: (_edit_record(d, "t", [(0, "-0.1")]),
                                 ["estimate", "paper-sim", "--data", d, "--out", t / "e.csv"])[1],
                   "line 2, column 't': t = -0.1 is negative"),
    "t disagreeing with dt": (lambda t, d: ["estimate", "paper-xaxis", "--data", d, "--out", t / "e.csv"],
                              "but the system's sample time dt is 0.02"),
    "t going backwards": (lambda t, d: (_edit_record(d, "t", [(3, "0.1")]),
                                        ["estimate", "paper-sim", "--data", d, "--out", t / "e.csv"])[1],
                          "t = 0.1 after t = 0.2 on line 4: t goes backwards"),
    "1_000 in a CSV": (lambda t, d: (_edit_record(d, "u", [(2, "1_000")]),
                                     ["estimate", "paper-sim", "--data", d, "--out", t / "e.csv"])[1],
                       "line 4, column 'u': '1_000' is not a number (write it without the digit separator '_')"),
    "non-ASCII digits in a CSV": (lambda t, d: (_edit_record(d, "u", [(2, "\u0663")]),
                                                ["estimate", "paper-sim", "--data", d, "--out", t / "e.csv"])[1],
                                  "line 4, column 'u': '\u0663' is not a number"),
    "1_000 in a TOML": (lambda t, d: ["simulate", _toml(t, "steps = 1000", "steps = 1_000"), "--out", t / "s.csv"],
                        "line 5: 1_000: digit separators '_' are not accepted"),
    "1_000 as --steps": (lambda t, d: ["simulate", "paper-sim", "--steps", "1_000", "--out", t / "s.csv"],
                         "argument --steps: expected an integer >= 1, got '1_000'"),
    "--plot p.xyz": (lambda t, d: ["estimate", "paper-sim", "--data", d, "--out", t / "e.csv", "--plot", t / "p.xyz"],
                     "expected a file name ending in .png"),
    "--alarm -1": (lambda t, d: ["track", "paper-sim", "--data", d, "--out", t / "t.csv", "--alarm", -1],
                   "argument --alarm: expected a finite number >= 0, got '-1'"),
    "--alarm nan": (lambda t, d: ["track", "paper-sim", "--data", d, "--out", t / "t.csv", "--alarm", "nan"],
                    "argument --alarm: expected a finite number >= 0, got 'nan'"),
    "--drift inf": (lambda t, d: ["track", "paper-sim", "--data", d, "--out", t / "t.csv", "--drift", "inf"],
                    "--drift must be a finite number >= 0"),
    "--drift 1_0": (lambda t, d: ["track", "paper-sim", "--data", d, "--out", t / "t.csv", "--drift", "1_0"],
                    "argument --drift: expected a number, got '1_0'"),
    "simulate --steps 0": (lambda t, d: ["simulate", "paper-sim", "--steps", 0, "--out", t / "s.csv"],
                           "argument --steps: expected an integer >= 1, got '0'"),
    "steps = 0 in a TOML": (lambda t, d: ["simulate", _toml(t, "steps = 1000", "steps = 0"), "--out", t / "s.csv"],
                            "nothing to simulate"),
    "--runs 0": (lambda t, d: ["reproduce", "paper-sim", "--runs", 0, "--out", t / "r"],
                 "argument --runs: expected an integer >= 1"),
    "--workers 0": (lambda t, d: ["compare", "paper-sim", "--workers", 0, "--out", t / "r"],
                    "argument --workers: expected an integer >= 1"),
    "--starts 0": (lambda t, d: ["identify", "--data", d, "--orders", "2,2", "--starts", 0, "--out", t / "m.toml"],
                   "argument --starts: expected an integer >= 1"),
    "--dt 0": (lambda t, d: ["identify", "--data", d, "--orders", "2,2", "--dt", 0, "--out", t / "m.toml"],
               "argument --dt: expected a finite number > 0"),
    "unknown method": (lambda t, d: ["estimate", "paper-sim", "--data", d, "--method", "ekf", "--out", t / "e.csv"],
                       "argument --method: invalid choice: 'ekf'"),
    "missing --data file": (lambda t, d: ["estimate", "paper-sim", "--data", t / "nope.csv", "--out", t / "e.csv"],
                            "nope.csv: no such file"),
    "--data a folder": (lambda t, d: ["estimate", "paper-sim", "--data", t, "--out", t / "e.csv"],
                        "--data " + "{t} is a folder; expected a file"),
    "output folder missing": (lambda t, d: ["estimate", "paper-sim", "--data", d, "--out", t / "no" / "e.csv"],
                              "the folder"),
    "--out ''": (lambda t, d: ["estimate", "paper-sim", "--data", d, "--out", ""],
                 "--out is an empty name; expected a file name"),
    "--out ending in /": (lambda t, d: ["estimate", "paper-sim", "--data", d, "--out", f"{t}/new/"],
                          "ends as a folder's name does"),
    "--out the input with a / appended": (lambda t, d: ["estimate", "paper-sim", "--data", d, "--out", f"{d}/"],
                                          "ends as a folder's name does"),
    "--data a binary file": (lambda t, d: ((t / "b.csv").write_bytes(b"\x89PNG\r\n\x1a\n\x00"),
                                           ["estimate", "paper-sim", "--data", t / "b.csv", "--out", t / "e.csv"])[1],
                             "is not a text file (expected UTF-8 CSV)"),
    "--data an empty file": (lambda t, d: ((t / "z.csv").write_bytes(b""),
                                           ["estimate", "paper-sim", "--data", t / "z.csv", "--out", t / "e.csv"])[1],
                             "the file is empty"),
    "SYSTEM a binary file": (lambda t, d: ((t / "b.toml").write_bytes(b"\xff\xfe\x00"),
                                           ["simulate", t / "b.toml", "--out", t / "s.csv"])[1],
                             "is not a text file (expected UTF-8 TOML)"),
    "reproduce --out /dev/null": (lambda t, d: ["reproduce", "paper-sim", "--out", "/dev/null"],
                                  "--out /dev/null: expected a folder name"),
    "compare a particle count on a Kalman reference": (lambda t, d: ["compare", "paper-sim", "--reference", "ukf:10",
                                                                     "--out", t / "c"],
                                                       "only pf, rbpf take a particle count"),
    "--alarm 1e400": (lambda t, d: ["track", "paper-sim", "--data", d, "--out", t / "t.csv", "--alarm", "1e400"],
                      "expected a finite number >= 0, got '1e400'"),
    "unknown command": (lambda t, d: ["frobnicate"], "invalid choice: 'frobnicate'"),
    "no command": (lambda t, d: [], "the following arguments are required: COMMAND (see sandlash --help)"),
    "--steps beyond int64": (lambda t, d: ["simulate", "paper-sim", "--steps", "99999999999999999999999",
                                           "--out", t / "s.csv"], "would write at least 1.6e+09 PB"),
}


@pytest.mark.parametrize("case", list(CLEAR))
def test_each_bad_input_is_one_clear_line_and_leaves_nothing(tmp_path, capsys, record, case):
    d, _ = record
    if case == "t disagreeing with dt":  # paper-sim's record (dt 0.1) given to paper-xaxis (dt 0.02)
        pass
    build, expect = CLEAR[case]
    argv = build(tmp_path, d)
    before = listing(tmp_path)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # no numpy warning may come before the error
        try:
            code, out, err = run(argv, capsys)
        except SystemExit as exc:  # argparse's usage errors
            code = exc.code
            out, err = capsys.readouterr()
    line = one_error_line(err)
    assert code == 2, err
    assert line.startswith(("sandlash: error: ", "sandlash ")) and expect.format(t=tmp_path) in line, line
    assert "Traceback" not in err and "Errno" not in line and "usage:" not in err
    assert listing(tmp_path) == before


# The Python API: the same misuses, each a clear exception naming the field

def test_backlash_refuses_strings_booleans_and_complex_naming_the_field():
    for bad, what in (("0.1", "a string"), (True, "a boolean"), (0.1 + 0j, "complex")):
        with pytest.raises(TypeError, match=rf"^d1 must be .*{what}"):
            sandlash.Backlash(m1=1.0, m2=1.0, d1=bad, d2=0.1)
    with pytest.raises(FieldTypeError, match="l1.B must be numeric"):
        sandlash.LinearSubsystem([[0.5]], ["x"], [1.0], name="l1")
    # a FieldTypeError is a ValueError too, as every other refusal of a model's fields
    with pytest.raises(ValueError, match="m2"):
        sandlash.Backlash(m1=1.0, m2="1", d1=0.1, d2=0.1)


def test_complex_u_is_refused_not_truncated(paper_sim):
    u = paper_sim.u[:50].astype(complex) + 1j
    for call in (lambda: sandlash.simulate(paper_sim.system, u, seed=0),
                 lambda: sandlash.estimate(paper_sim.system, u, np.zeros(50), "kf")):
        with pytest.raises(ValueError, match="u must be real, got complex values"):
            call()
    with pytest.raises(ValueError, match="y must be real"):
        sandlash.estimate(paper_sim.system, paper_sim.u[:50], np.zeros(50) + 0j, "kf")


def test_a_masked_y_entry_is_a_missing_measurement_and_a_masked_u_is_refused(paper_sim):
    sc = paper_sim
    traj = sandlash.simulate(sc.system, sc.u[:80], seed=2, x0=sc.x0)
    mask = np.zeros(80, dtype=bool)
    mask[[5, 6, 40]] = True
    y_masked = np.ma.masked_array(traj.y[:, 0], mask=mask)
    y_nan = traj.y[:, 0].copy()
    y_nan[mask] = np.nan
    got = sandlash.estimate(sc.system, traj.u, y_masked, "skf", x0=sc.prior_x0, P0=sc.prior_P0)
    want = sandlash.estimate(sc.system, traj.u, y_nan, "skf", x0=sc.prior_x0, P0=sc.prior_P0)
    np.testing.assert_array_equal(got.x, want.x)
    assert not got.updated[mask].any()
    with pytest.raises(ValueError, match="u is a masked array with 3 masked entries"):
        sandlash.estimate(sc.system, np.ma.masked_array(traj.u, mask=mask), traj.y, "skf")
    # a masked array with nothing masked is just its data
    np.testing.assert_array_equal(sandlash.simulate(sc.system, np.ma.masked_array(traj.u), seed=2, x0=sc.x0).y,
                                  traj.y)


def test_strings_and_booleans_as_a_signal_are_refused(paper_sim):
    with pytest.raises(ValueError, match="u must be numeric, got text"):
        sandlash.simulate(paper_sim.system, ["0.1", "0.2"], seed=0)
    with pytest.raises(ValueError, match="u must be numeric, got booleans"):
        sandlash.simulate(paper_sim.system, np.array([True, False]), seed=0)


def test_steps_of_the_wrong_type_are_refused():
    for bad in (True, "10", 2.5, -1, float("nan")):
        with pytest.raises(ValueError, match="steps must be a non-negative integer"):
            sandlash.inputs.sine(bad)


def test_the_tolerances_of_the_record_checks_accept_what_simulate_writes(tmp_path, paper_xaxis):
    """The time column as simulate writes it (repr of k dt) passes the dt check over a long
    record, where the rounding of t grows with k."""
    traj = sandlash.simulate(paper_xaxis.system, paper_xaxis.input.generate(20_000), seed=0, x0=paper_xaxis.x0)
    path = tmp_path / "x.csv"
    io.write_trajectory(path, traj, paper_xaxis.system)
    data = io.read_data(path, paper_xaxis.system)
    np.testing.assert_array_equal(data.t, traj.t)


def test_none_is_refused_not_read_as_nan(paper_sim):
    with pytest.raises(ValueError, match="u must be numeric, got None"):
        sandlash.simulate(paper_sim.system, None, seed=0)
    with pytest.raises(ValueError, match="u must be numeric, got None"):
        sandlash.simulate(paper_sim.system, [0.1, None], seed=0)
    with pytest.raises(FieldTypeError, match="m1 must be numeric .* got None"):
        sandlash.Backlash(None, 1.0, 0.0, 0.0)


@pytest.mark.parametrize("call, message", [
    (lambda: sandlash.inputs.square_plus_sine(10, square_period=1e308), "square_period must be an integer >= 2"),
    (lambda: sandlash.inputs.random_steps(10, max_hold=1e300), "max_hold must be an integer >= 1"),
    (lambda: sandlash.inputs.random_steps(10, seed=2 ** 70), "seed must be a non-negative integer"),
    (lambda: sandlash.inputs.random_binary(10, min_hold=True), "min_hold must be an integer >= 1"),
])
def test_generator_parameters_beyond_int64_name_the_parameter(call, message):
    """numpy's integers stop at int64: before, these raised OverflowError or numpy's
    'high is out of bounds for int64' without naming the parameter."""
    with pytest.raises(ValueError, match=message):
        call()


def test_a_system_file_with_a_huge_generator_parameter_names_the_key(tmp_path):
    text = io.scenario_to_toml(sandlash.scenarios.paper_xaxis())
    assert "square_period = 400" in text
    path = tmp_path / "x.toml"
    path.write_text(text.replace("square_period = 400", "square_period = 4000000000000000000000"))
    with pytest.raises(io.InputError, match=r"x\.toml: input\.square_period must be an integer >= 2"):
        io.load_scenario(path)


def test_two_quick_sigterms_still_leave_nothing(tmp_path, long_record):
    """The first SIGTERM starts the cleanup; a second one while it runs is ignored (it
    must not interrupt the deleting of the temporary file)."""
    out = tmp_path / "est.csv"
    proc = _cli("estimate", "paper-sim", "--data", long_record, "--method", "kf", "--out", out)
    if not _wait_for(lambda: any(n.startswith(".est.csv.") for n in os.listdir(tmp_path)), proc):
        proc.kill()
        pytest.fail(f"no temporary file appeared: {proc.communicate()}")
    proc.send_signal(signal.SIGTERM)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert listing(tmp_path) == []
