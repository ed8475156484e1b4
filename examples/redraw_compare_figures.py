"""Redraws compare's two figures (efficiency.png, cost_accuracy.png) from the
compare.csv and compare.md of a finished compare, without running it again.

    python examples/redraw_compare_figures.py docs/estimators/paper-sim [FOLDER...]

The figures depend on the methods' mean RMSE over the runs (efficiency) and on the
median time per step, both of which compare.csv holds; the scenario's name, the
number of runs and of samples N come from compare.md's first line. What is drawn is
what compare would draw from the same runs: the drawing code is the same
(sandlash.plots), only the Monte Carlo (minutes for a 20000-particle reference, and
timings that differ on each run) is not repeated.
"""

from __future__ import annotations

import csv
import re
import sys
from pathlib import Path

import numpy as np

from sandlash import plots
from sandlash.compare import CompareResult


def read_result(folder: Path) -> CompareResult:
    """The CompareResult whose figures a compare folder holds: one pseudo-run whose RMSE
    and time per step are the means and medians the CSV reports."""
    md = folder / "compare.md"
    first = md.read_text(encoding="utf-8").splitlines()[0]
    m = re.match(r"(?P<name>[^:]+): (?P<runs>\d+) Monte Carlo runs .*N = (?P<steps>\d+); reference for the "
                 r"efficiency: `(?P<reference>[^`]+)`", first)
    if m is None:
        raise SystemExit(f"{md}: line 1: expected '<scenario>: <runs> Monte Carlo runs ..., N = <steps>; "
                         f"reference for the efficiency: `<method>`', got {first!r}")
    with open(folder / "compare.csv", newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    labels = list(dict.fromkeys(r["method"] for r in rows))
    states = list(dict.fromkeys(r["state"] for r in rows))
    if labels[-1] != m["reference"]:
        raise SystemExit(f"{folder / 'compare.csv'}: the last method is {labels[-1]!r}, expected the reference "
                         f"{m['reference']!r}")
    steps = int(m["steps"])
    by = {(r["method"], r["state"]): r for r in rows}
    rmse = np.array([[float(by[label, s]["rmse_actual_mean"]) for s in states] for label in labels])
    clean = np.array([[float(by[label, s]["rmse_clean_mean"]) for s in states] for label in labels])
    first_state = [by[label, states[0]] for label in labels]
    return CompareResult(
        scenario_name=m["name"], labels=tuple(labels), reference=m["reference"], state_names=tuple(states),
        runs=int(m["runs"]), seed=int(rows[0]["seed"]), steps=steps, rmse_actual=rmse[None], rmse_clean=clean[None],
        nees=np.array([[float(r["nees_mean"]) for r in first_state]]),
        nis=np.array([[float(r["nis_mean"]) for r in first_state]]),
        seconds=np.array([[float(r["ns_per_step"]) * steps / 1e9 for r in first_state]]))


def main(argv: list[str]) -> None:
    if not argv:
        raise SystemExit(__doc__)
    for folder in map(Path, argv):
        result = read_result(folder)
        for name, figure in (("efficiency.png", plots.efficiency_figure), ("cost_accuracy.png",
                                                                            plots.cost_accuracy_figure)):
            plots.save_figure(figure(result), folder / name, clear=True)
            print(f"wrote {folder / name}")


if __name__ == "__main__":
    main(sys.argv[1:])
