"""Command-line habits: --version, progress bars only on a terminal, --quiet, --json
summaries whose numbers are the results', and track --alarm's exit status 4."""

from __future__ import annotations

import io as text_io
import json
import math
import os
import pty
import select
import subprocess
import sys
from importlib import metadata

import numpy as np
import pytest

import sandlash
from sandlash import cli, io
from sandlash.cli import main

EXAMPLES = os.path.join(os.path.dirname(__file__), "..", "examples", "systems")


@pytest.fixture(autouse=True)
def no_forced_progress(monkeypatch):
    monkeypatch.delenv("SANDLASH_PROGRESS", raising=False)


def _same(json_value, value):
    """A JSON number against the result's: equal as doubles (NaN written as null)."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return json_value is None
    return json_value == value


def test_version_prints_the_installed_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out == f"sandlash {metadata.version('sandlash')}\n"
    assert metadata.version("sandlash").count(".") >= 2  # X.Y.Z


# --- progress ----------------------------------------------------------------------------

class _FakeStream(text_io.StringIO):
    def __init__(self, tty: bool) -> None:
        super().__init__()
        self.tty = tty

    def isatty(self) -> bool:
        return self.tty


def test_progress_bars_only_on_a_terminal_and_never_when_quiet():
    assert cli.progress_wanted(stream=_FakeStream(True)) is True
    assert cli.progress_wanted(stream=_FakeStream(False)) is False
    assert cli.progress_wanted(quiet=True, stream=_FakeStream(True)) is False
    shown = _FakeStream(True)
    with cli.ProgressBars("runs", cli.progress_wanted(stream=shown), stream=shown) as bars:
        for done in range(1, 4):
            bars(done, 3)
        assert "runs:" in shown.getvalue() and "3/3" in shown.getvalue()
    hidden = _FakeStream(False)
    with cli.ProgressBars("runs", cli.progress_wanted(stream=hidden), stream=hidden) as bars:
        bars(1, 3)
        bars.stage("starts", 1, 2)
    assert hidden.getvalue() == ""


def test_a_new_stage_starts_a_new_bar():
    shown = _FakeStream(True)
    with cli.ProgressBars("identify", True, stream=shown) as bars:
        bars.stage("simulation error, starts", 1, 2)
        bars.stage("simulation error, starts", 2, 2)
        bars.stage("prediction error", 1, 1)
    text = shown.getvalue()
    assert "identify, simulation error, starts" in text and "2/2" in text
    assert "identify, prediction error" in text and "1/1" in text


COMPARE = ["compare", "paper-sim", "--methods", "kf", "--reference", "kf", "--runs", "2", "--workers", "1"]


def test_no_bar_when_stderr_is_not_a_terminal(tmp_path, capsys):
    # the test harness' stderr is no terminal
    assert main(COMPARE + ["--out", str(tmp_path / "cmp")]) == 0
    assert capsys.readouterr().err == ""


def test_a_bar_when_stderr_is_a_terminal_and_none_with_quiet(tmp_path):
    def run(extra):
        master, slave = pty.openpty()
        try:
            proc = subprocess.Popen([sys.executable, "-m", "sandlash.cli"] + COMPARE + ["--out", str(tmp_path / "c")]
                                    + extra, stdout=subprocess.DEVNULL, stderr=slave, stdin=subprocess.DEVNULL,
                                    env={k: v for k, v in os.environ.items() if k != "SANDLASH_PROGRESS"})
            os.close(slave)
            chunks = []
            while True:
                ready, _, _ = select.select([master], [], [], 60)
                if not ready:
                    break
                try:
                    data = os.read(master, 4096)
                except OSError:  # the child closed its end
                    break
                if not data:
                    break
                chunks.append(data)
            assert proc.wait(timeout=60) == 0
        finally:
            os.close(master)
        return b"".join(chunks).decode("utf-8", "replace")

    drawn = run([])
    assert "paper-sim Monte Carlo runs" in drawn and "/2" in drawn
    assert run(["--quiet"]) == ""


def test_quiet_prints_nothing_on_stderr(tmp_path, capsys, monkeypatch):
    # the messages go to stderr where the data goes to standard output
    assert main(["simulate", "paper-sim", "--steps", "50", "--out", "-"]) == 0
    out, err = capsys.readouterr()
    assert "wrote -: 50 steps" in err and out.startswith("k,t,u,y,")
    assert main(["simulate", "paper-sim", "--steps", "50", "--out", "-", "--quiet"]) == 0
    quiet_out, quiet_err = capsys.readouterr()
    assert quiet_err == "" and quiet_out == out
    # bars forced onto any stream (SANDLASH_PROGRESS=1), and silenced
    monkeypatch.setenv("SANDLASH_PROGRESS", "1")
    assert main(COMPARE + ["--out", str(tmp_path / "cmp")]) == 0
    assert "paper-sim Monte Carlo runs" in capsys.readouterr().err
    assert main(COMPARE + ["--out", str(tmp_path / "cmp"), "--quiet"]) == 0
    assert capsys.readouterr().err == ""
    # a warning: a system whose L1 is unstable loads with one
    assert main(["info", "paper-sim", "--toml"]) == 0
    unstable = tmp_path / "unstable.toml"
    unstable.write_text(capsys.readouterr().out.replace("[0.25, 0.0]", "[1.05, 0.0]"))
    assert main(["info", str(unstable)]) == 0
    assert "sandlash: warning: l1.A has spectral radius 1.05 > 1" in capsys.readouterr().err
    assert main(["info", str(unstable), "--quiet"]) == 0
    assert capsys.readouterr().err == ""


# --- --json -------------------------------------------------------------------------------

def test_compare_json_holds_the_results_figures(tmp_path, capsys, monkeypatch):
    import sandlash.compare as compare_module

    got = []
    real = compare_module.compare
    monkeypatch.setattr(compare_module, "compare", lambda *a, **k: got.append(real(*a, **k)) or got[-1])
    assert main(COMPARE[:-4] + ["--runs", "2", "--methods", "kf,skf", "--out", str(tmp_path / "cmp"), "--json"]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1  # one JSON object, nothing else
    summary = json.loads(out)
    res = got[0]
    assert summary["command"] == "compare" and summary["methods"] == list(res.labels)
    assert summary["states"] == list(res.state_names) and summary["runs"] == 2 and summary["steps"] == res.steps
    assert len(summary["rows"]) == len(res.rows())
    for row, expected in zip(summary["rows"], res.rows()):
        assert set(row) == set(expected)
        for key, value in expected.items():
            assert _same(row[key], value), (key, row[key], value)
    # the RMSE of a row is the mean over runs of the result's array
    m, j = res.labels.index("skf"), 2
    row = next(r for r in summary["rows"] if r["method"] == "skf" and r["state"] == res.state_names[j])
    assert row["rmse_actual_mean"] == float(res.rmse_actual[:, m, j].mean())
    assert summary["files"] == ["compare.md", "compare.csv", "efficiency.png", "cost_accuracy.png"]


def test_identify_json_holds_the_results_figures(tmp_path, capsys, monkeypatch):
    import sandlash.identify as identify_module

    data = tmp_path / "rig.csv"
    assert main(["simulate", os.path.join(EXAMPLES, "xaxis-identification.toml"), "--steps", "600", "--seed", "3",
                 "--out", str(data)]) == 0
    got = []
    real = identify_module.identify
    monkeypatch.setattr(identify_module, "identify", lambda *a, **k: got.append(real(*a, **k)) or got[-1])
    monkeypatch.setenv("SANDLASH_PROGRESS", "1")  # the stages' bars, drawn on any stream
    capsys.readouterr()
    out_toml = tmp_path / "id.toml"
    assert main(["identify", "--data", str(data), "--orders", "2,2", "--out", str(out_toml), "--criterion",
                 "simulation", "--starts", "2", "--rounds", "1", "--json"]) == 0
    out, err = capsys.readouterr()
    assert "identify, simulation error, starts" in err
    summary = json.loads(out)
    res = got[0]
    assert summary["play_u"] == res.play_u and summary["play_u_std"] == res.play_u_std
    assert summary["fit"] == res.fit and summary["converged"] is res.converged is True
    assert summary["play_y"] == list(res.play_y) and summary["whiteness"] == res.whiteness
    assert summary["dt"] == 0.02 and summary["dt_source"] == "t column of rig.csv"
    assert [v["value"] for v in summary["parameters"].values()] == list(res.theta)
    assert [v["std"] for v in summary["parameters"].values()] == list(res.se)
    assert list(summary["parameters"]) == list(res.names)
    assert summary["offsets"] == {str(data): list(np.asarray(res.initial[0].offset).reshape(-1))}
    # and the same figures as the system file's [identified] table
    import tomllib
    table = tomllib.loads(out_toml.read_text())["identified"]
    assert table["play_u"] == summary["play_u"] and table["fit"] == summary["fit"]


def test_track_json_and_the_alarm_exit_status(tmp_path, capsys, paper_sim):
    sc = paper_sim
    traj = sandlash.simulate_wear(sc.system, sc.input.generate(300), d1=np.linspace(0.01, 0.4, 300), seed=2,
                                  x0=sc.x0)
    data = tmp_path / "worn.csv"
    io.write_trajectory(data, traj, sc.system)
    tr = sandlash.track(sc.system, traj.u, traj.y, x0=sc.prior_x0, P0=sc.prior_P0, drift=3e-3)
    first = sandlash.first_alarm(tr, 0.1)
    assert first is not None and 0 < first < 299
    base = ["track", "paper-sim", "--data", str(data), "--out", str(tmp_path / "tr.csv"), "--drift", "3e-3"]

    assert main(base + ["--alarm", "0.1", "--json"]) == cli.EXIT_ALARM == 4
    summary = json.loads(capsys.readouterr().out)
    assert summary["alarm"] == {"width": 0.1, "sigmas": 2.0, "fired": True, "step": first, "t": float(traj.t[first])}
    latest = summary["latest"]
    assert latest["step"] == 299 and latest["t"] == float(traj.t[-1])
    for name in ("gap", "gap_std", "d1", "d1_std", "d2", "d2_std"):
        assert latest[name] == float(getattr(tr, name)[-1]), name
    assert summary["tracked"] == ["d1", "d2"] and "m2" not in latest

    # the alarm never fires: status 0, and the text summary says so
    assert main(base + ["--alarm", "5"]) == 0
    assert "never exceeded the alarm width 5" in capsys.readouterr().out
    assert json.loads((main(base + ["--alarm", "5", "--json"]), capsys.readouterr().out)[1])["alarm"]["fired"] is False
    # no alarm asked: status 0, no alarm in the summary
    assert main(base + ["--json"]) == 0
    assert json.loads(capsys.readouterr().out)["alarm"] is None
    # an alarm in text mode exits 4 as well
    assert main(base + ["--alarm", "0.1"]) == 4
    assert f"at step {first}," in capsys.readouterr().out


def test_json_with_data_on_standard_output_is_refused(tmp_path, capsys):
    sim = tmp_path / "sim.csv"
    assert main(["simulate", "paper-sim", "--steps", "50", "--out", str(sim)]) == 0
    capsys.readouterr()
    assert main(["track", "paper-sim", "--data", str(sim), "--out", "-", "--json"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and "--json prints the summary on standard output" in err


def test_help_documents_the_alarm_status(capsys):
    with pytest.raises(SystemExit):
        main(["track", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "exits with status 4" in text
    with pytest.raises(SystemExit):
        main(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "4 track --alarm: the alarm fired" in text and "--version" in text
