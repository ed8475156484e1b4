"""The scenarios: what the paper prints, and the choices fixed for the X axis."""

import subprocess
import sys

import numpy as np
import pytest

import sandlash
from sandlash import scenarios


def test_paper_sim_as_printed(paper_sim):
    sc = paper_sim
    s = sc.system
    assert (sc.steps, s.dt, s.n1, s.n2, s.p) == (1000, 0.1, 2, 2, 1)
    np.testing.assert_array_equal(sc.u, 5 * np.sin(0.05 * np.arange(1000)))
    np.testing.assert_array_equal(sc.prior_x0, [0.5] * 4)
    np.testing.assert_array_equal(sc.prior_P0, 1e6 * np.eye(4))
    np.testing.assert_array_equal(sc.x0, 0)
    np.testing.assert_array_equal(s.Q, 0.005 * np.eye(4))
    np.testing.assert_array_equal(s.R, [[0.0002]])
    assert s.backlash == sandlash.Backlash(0.8, 1.0, 0.01, 0.03)


def test_paper_xaxis_matches_eqs_22_to_24_and_the_input_range(paper_xaxis):
    sc = paper_xaxis
    s = sc.system
    np.testing.assert_array_equal(s.l1.A, [[0, 1], [0.4084, 0.0943]])
    np.testing.assert_array_equal(s.l1.B, [0.1589, 0.2581])
    np.testing.assert_array_equal(s.l2.A, [[0, 1], [0.4981, 0.4771]])
    np.testing.assert_array_equal(s.l2.B, [1, 0.63])
    assert s.backlash == sandlash.Backlash(1.0, 0.9895, 0.1119, 0.1486)
    assert s.dt == 0.02
    # "a square wave superimposed on a sine, from -1.0931 V to 1.053 V" (section 5)
    assert sc.u.min() == pytest.approx(-1.0931, abs=1e-12)
    assert sc.u.max() == pytest.approx(1.053, abs=1e-12)
    # the input drives the backlash through all three zones, many times
    tr = sandlash.simulate(s, sc.u, seed=0, x0=sc.x0)
    changes = np.count_nonzero(np.diff(tr.zone))
    assert set(np.unique(tr.zone)) == {1, 2, 3} and changes > 100


def test_get_by_name():
    assert scenarios.get("paper-sim").name == "paper-sim"
    assert scenarios.get("paper-xaxis").steps == 2000
    with pytest.raises(ValueError, match="unknown scenario 'paper'; known: paper-sim, paper-xaxis"):
        scenarios.get("paper")


def test_square_plus_sine_rejects_bad_arguments():
    with pytest.raises(ValueError, match="smaller than half the range of u"):
        sandlash.inputs.square_plus_sine(10, square_amplitude=2.0)


def test_reproduce_command_prints_both_rmse_tables(tmp_path):
    # what `make demo` runs, on a short Monte Carlo
    res = subprocess.run([sys.executable, "-m", "sandlash.cli", "reproduce", "paper-sim", "--out", str(tmp_path),
                          "--runs", "2", "--seed", "3"], capture_output=True, text=True, check=True)
    out = res.stdout
    assert "against the actual" in out and "against the clean" in out
    rows = [line for line in out.splitlines() if line.startswith(("| mkf", "| skf", "| kf"))]
    assert len(rows) >= 6  # three methods, against the actual and the clean states (and more tables)
    table = (tmp_path / "table.md").read_text()
    assert all(row in table for row in rows)
