"""Reproduction of the paper's figures and of a Monte Carlo accuracy table.

``reproduce("paper-sim", "docs/figures/paper-sim", runs=50, seed=0)`` writes the
analogues of the paper's Figs. 3-9 (for "paper-xaxis": Figs. 10-15, on simulated data)
for one noise realisation, then a Monte Carlo table of the RMSE per state, against the
actual (noisy) states and against the clean (noise-free) states, as ``table.md`` and
``table.csv``. Which figures the paper has, with their titles and file names, is
decided here (:func:`paper_sim_figures`, :func:`paper_xaxis_figures`); :mod:`sandlash.plots`
draws them and :mod:`sandlash.io` writes every file.

Noise seeds
-----------
The figures use ``simulate(system, u, seed=seed, x0=...)`` with the plain int ``seed``.
Monte Carlo run r uses ``numpy.random.default_rng(SeedSequence(seed).spawn(runs)[r])``.
So the single run of the figures is *not* one of the Monte Carlo runs.

Error measures
--------------
RMSE per state over k = 1 .. N-1 (k = 0 is the filters' prior, not an estimate from
data), :func:`sandlash.evaluate.rmse` with ``skip=1``. The MSE over time is the mean
over runs of (x̂(k) - x(k))^2 per k and state, for k = 0 .. N-1.
"""

from __future__ import annotations

import concurrent.futures
import csv
import dataclasses
import math
from io import StringIO
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Mapping, Optional, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import plots
from . import scenarios as _scenarios
from ._parallel import run_ordered
from .estimators import PAPER_METHODS, Estimate, estimate
from .evaluate import format_sig, rmse
from .io import PathLike, atomic_folder, check_output_folder, write_text
from .scenarios import Scenario
from .simulate import Trajectory, simulate

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = ["MonteCarloResult", "ReproduceResult", "monte_carlo", "reproduce", "paper_sim_figures",
           "paper_xaxis_figures", "REFERENCES", "FIGURES", "XAXIS_UNITS", "output_names"]

Progress = Optional[Callable[[int, int], None]]

# The two references every error is measured against.
REFERENCES = ("actual", "clean")
_REFERENCE_TITLES = {
    "actual": "RMSE against the actual (noisy) states",
    "clean": "RMSE against the clean (noise-free) states",
}

# The figures reproduce() writes, per scenario, in the order written.
FIGURES = {
    "paper-sim": (
        "fig03_clean_states.png", "fig04_actual_states.png",
        "fig05_mkf_estimates.png", "fig06_mkf_errors.png",
        "fig07_kf_estimates.png", "fig08_kf_errors.png",
        "figs_skf_estimates.png", "figs_skf_errors.png",
        "fig09_mse.png", "figs_mse_clean.png",
    ),
    "paper-xaxis": (
        "fig10_input_output.png",
        "fig11_mkf_estimates.png", "fig12_mkf_errors.png",
        "fig13_kf_estimates.png", "fig14_kf_errors.png",
        "fig15_backlash_characteristic.png",
        "figs_skf_estimates.png", "figs_skf_errors.png",
        "figs_mse.png", "figs_mse_clean.png",
    ),
}


# The units of the paper-xaxis states (paper, section 5), written into the figures' labels.
XAXIS_UNITS = {"x1_1": "motor angle, rad", "x1_2": "no physical meaning", "x2_1": "table speed, mm/s",
               "x2_2": "no physical meaning"}


def _readonly(a: ArrayLike) -> NDArray[np.float64]:
    a = np.ascontiguousarray(a, dtype=np.float64)
    a.setflags(write=False)
    return a


@dataclasses.dataclass(frozen=True)
class MonteCarloResult:
    """What :func:`monte_carlo` returns. Arrays are read-only.

    Each parameter is also the field of that name.

    Parameters
    ----------
    rmse_actual : ndarray, shape (runs, methods, n)
        RMSE per run, method and state against the actual (noisy) states, over
        k = 1 .. N-1.
    rmse_clean : ndarray, shape (runs, methods, n)
        The same against the clean (noise-free) states.
    mse_time_actual : ndarray, shape (methods, N, n)
        The mean over runs of (x̂(k) - x(k))^2, for k = 0 .. N-1.
    mse_time_clean : ndarray, shape (methods, N, n)
        The same against the clean states.
    methods : tuple of str
        The methods, in the order of the method axis.
    state_names : tuple of str
        The states' names ``x1_1 .. x2_n2``, in the order of the state axis.
    runs : int
        The number of Monte Carlo runs.
    seed : int
        The root seed of the SeedSequence the runs' noise was drawn from.
    update_fraction : ndarray, shape (runs, methods), optional
        The fraction of steps k = 1 .. N-1 at which the measurement update was
        applied (mkf: the steps gated open by eq. 14); NaN for N = 1. None leaves the
        line on it out of :meth:`to_markdown`.
    scenario_name : str, default ""
        The scenario's name ("" if unknown).
    dt : float, default 1.0
        The sample time in seconds, for the time axis.
    """

    rmse_actual: NDArray[np.float64]
    rmse_clean: NDArray[np.float64]
    mse_time_actual: NDArray[np.float64]
    mse_time_clean: NDArray[np.float64]
    methods: tuple[str, ...]
    state_names: tuple[str, ...]
    runs: int
    seed: int
    update_fraction: Optional[NDArray[np.float64]] = None
    scenario_name: str = ""
    dt: float = 1.0

    @property
    def steps(self) -> int:
        """N, the length of each run."""
        return int(self.mse_time_actual.shape[1])

    def _rmse(self, reference: str) -> NDArray[np.float64]:
        if reference not in REFERENCES:
            raise ValueError(f"reference must be one of {', '.join(REFERENCES)}; got {reference!r}")
        return self.rmse_actual if reference == "actual" else self.rmse_clean

    def mean(self, reference: str = "actual") -> NDArray[np.float64]:
        """The mean RMSE over runs.

        Parameters
        ----------
        reference : {"actual", "clean"}
            Against the actual (noisy) or the clean states.

        Returns
        -------
        (methods, n) ndarray
            The RMSE per method and state, averaged over the runs.
        """
        return self._rmse(reference).mean(axis=0)

    def std(self, reference: str = "actual") -> NDArray[np.float64]:
        """The sample standard deviation (ddof=1) of the RMSE over runs.

        Parameters
        ----------
        reference : {"actual", "clean"}
            Against the actual (noisy) or the clean states.

        Returns
        -------
        (methods, n) ndarray
            The standard deviation per method and state; NaN when runs == 1.
        """
        r = self._rmse(reference)
        if r.shape[0] < 2:
            return np.full(r.shape[1:], np.nan)
        return r.std(axis=0, ddof=1)

    def table_rows(self) -> list[dict]:
        """The table as rows.

        Returns
        -------
        list of dict
            One per (reference, method, state): ``reference`` ("actual" or "clean"),
            ``method``, ``state``, ``mean`` and ``std`` of the RMSE over runs.
        """
        rows = []
        for ref in REFERENCES:
            mean, std = self.mean(ref), self.std(ref)
            for i, method in enumerate(self.methods):
                for j, state in enumerate(self.state_names):
                    rows.append({"reference": ref, "method": method, "state": state,
                                 "mean": float(mean[i, j]), "std": float(std[i, j])})
        return rows

    def to_markdown(self) -> str:
        """Two Markdown tables (against the actual and the clean states), one row per
        method, one column per state, cells ``mean ± std`` of the RMSE over runs with 4
        significant digits; and the fraction of steps with a measurement update.

        Returns
        -------
        str
            A header line (scenario, runs, seeds, N, dt), the two tables, and, when
            ``update_fraction`` is known, a line with each method's mean (min, max)
            update fraction.
        """
        N = self.steps
        name = f"{self.scenario_name}: " if self.scenario_name else ""
        lines = [
            f"{name}Monte Carlo over {self.runs} runs, noise seeds "
            f"`numpy.random.SeedSequence({self.seed}).spawn({self.runs})`, N = {N} steps "
            f"(dt = {self.dt:g} s). Cells: mean ± sample std (ddof = 1) over runs of the "
            f"RMSE per state over k = 1 .. {N - 1}.",
            "",
        ]
        for ref in REFERENCES:
            mean, std = self.mean(ref), self.std(ref)
            lines.append(f"**{_REFERENCE_TITLES[ref]}**")
            lines.append("")
            lines.append("| method | " + " | ".join(self.state_names) + " |")
            lines.append("|---|" + "---|" * len(self.state_names))
            for i, method in enumerate(self.methods):
                cells = [f"{format_sig(mean[i, j])} ± {format_sig(std[i, j])}" for j in range(len(self.state_names))]
                lines.append(f"| {method} | " + " | ".join(cells) + " |")
            lines.append("")
        if self.update_fraction is not None:
            f = self.update_fraction
            parts = [f"{m} {format_sig(f[:, i].mean())} (min {format_sig(f[:, i].min())}, max {format_sig(f[:, i].max())})"
                     for i, m in enumerate(self.methods)]
            lines.append(f"Fraction of steps k = 1 .. {N - 1} with a measurement update, mean over runs: "
                         + "; ".join(parts) + ".")
            lines.append("")
        return "\n".join(lines)

    def mse_summary(self, windows: Sequence[float] = (1.0, 10.0)) -> list[dict]:
        """The MSE over time (mean over runs) averaged over time windows, per
        reference, method and state: ``(0, w1]``, ``(w1, w2]``, ..., ``(w_last, end]``
        in seconds (k >= 1 only).

        Parameters
        ----------
        windows : sequence of float, default (1.0, 10.0)
            The window edges in seconds, increasing.

        Returns
        -------
        list of dict
            With reference, method, state, window (a label such as "0-1 s") and mse.
        """
        t = np.arange(self.steps) * self.dt
        edges = [0.0, *windows, math.inf]
        rows = []
        for ref, mse in (("actual", self.mse_time_actual), ("clean", self.mse_time_clean)):
            for i, method in enumerate(self.methods):
                for j, state in enumerate(self.state_names):
                    for a, b in zip(edges[:-1], edges[1:]):
                        sel = (t > a + 1e-12) & (t <= b + 1e-12)
                        sel[0] = False
                        if not sel.any():
                            continue
                        label = f"{a:g}-{b:g} s" if math.isfinite(b) else f"{a:g}-{t[-1]:g} s"
                        rows.append({"reference": ref, "method": method, "state": state,
                                     "window": label, "mse": float(mse[i, sel, j].mean())})
        return rows

    def mse_summary_markdown(self, windows: Sequence[float] = (1.0, 10.0)) -> str:
        """:meth:`mse_summary` as Markdown tables, one per reference.

        Parameters
        ----------
        windows : sequence of float, default (1.0, 10.0)
            The window edges in seconds, increasing.

        Returns
        -------
        str
            A header line, then for the actual and the clean states a table with one
            row per (method, state) and one column per time window, 4 significant
            digits.
        """
        rows = self.mse_summary(windows)
        labels = list(dict.fromkeys(r["window"] for r in rows))
        lines = [f"MSE over time (mean over the {self.runs} runs of (x̂ - x)^2 at each k), averaged over "
                 "time windows (k >= 1), 4 significant digits.", ""]
        for ref in REFERENCES:
            lines.append(f"**MSE against the {'actual (noisy)' if ref == 'actual' else 'clean (noise-free)'} "
                         "states, by time window**")
            lines.append("")
            lines.append("| method | state | " + " | ".join(labels) + " |")
            lines.append("|---|---|" + "---|" * len(labels))
            for method in self.methods:
                for state in self.state_names:
                    vals = {r["window"]: r["mse"] for r in rows
                            if r["reference"] == ref and r["method"] == method and r["state"] == state}
                    lines.append(f"| {method} | {state} | " + " | ".join(format_sig(vals[w]) for w in labels) + " |")
            lines.append("")
        return "\n".join(lines)

    def to_csv(self, path: PathLike) -> Path:
        """Writes :meth:`table_rows` as CSV (columns reference, method, state, mean, std,
        runs, seed; full precision), atomically.

        Parameters
        ----------
        path : str or os.PathLike
            The CSV file to write; its folder must exist.

        Returns
        -------
        pathlib.Path
            ``path``.
        """
        buf = StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["reference", "method", "state", "mean", "std", "runs", "seed"])
        for r in self.table_rows():
            w.writerow([r["reference"], r["method"], r["state"], repr(r["mean"]), repr(r["std"]),
                        self.runs, self.seed])
        return write_text(path, buf.getvalue())


def _one_run(scenario: Scenario, methods: Sequence[str], child: np.random.SeedSequence) -> tuple[
        NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    system = scenario.system
    traj = simulate(system, scenario.u, seed=np.random.default_rng(child), x0=scenario.x0)
    m, N, n = len(methods), traj.steps, system.n
    r_act, r_cln = np.empty((m, n)), np.empty((m, n))
    se_act, se_cln = np.empty((m, N, n)), np.empty((m, N, n))
    upd = np.empty(m)
    for i, method in enumerate(methods):
        est = estimate(system, traj.u, traj.y, method, x0=scenario.prior_x0, P0=scenario.prior_P0)
        r_act[i] = rmse(est.x, traj.x, skip=1)
        r_cln[i] = rmse(est.x, traj.x_clean, skip=1)
        se_act[i] = (est.x - traj.x) ** 2
        se_cln[i] = (est.x - traj.x_clean) ** 2
        upd[i] = float(np.mean(est.updated[1:])) if N > 1 else math.nan
    return r_act, r_cln, se_act, se_cln, upd


def monte_carlo(scenario: Scenario, methods: Sequence[str] = ("mkf", "skf", "kf"), runs: int = 50,
                seed: int = 0, progress: Progress = None, workers: int = 2,
                executor: Optional[concurrent.futures.Executor] = None) -> MonteCarloResult:
    """Monte Carlo over noise realisations of one scenario.

    Run r simulates with ``numpy.random.default_rng(SeedSequence(seed).spawn(runs)[r])``
    and runs every method on its u and y with the scenario's prior.

    Parameters
    ----------
    scenario : Scenario
        What is simulated and estimated: its system, input ``u``, true initial state
        ``x0`` and the filters' prior ``prior_x0``, ``prior_P0``.
    methods : sequence of {"mkf", "skf", "kf"}
        The paper's filters to run, distinct and at least one; default all three.
    runs : int >= 1
        The number of simulated records (noise realisations), default 50.
    seed : int >= 0
        The root of the SeedSequence whose r-th child draws run r's noise; default 0.
    progress : callable(done, total), optional
        Called in the calling thread after each run finishes, with the number of runs
        done and ``runs``; None reports nothing.
    workers : int >= 1
        Threads (the filters release the GIL). The result does not depend on it.
    executor : concurrent.futures.Executor, optional
        Runs the runs instead of the threads, e.g. a Dask cluster's
        (``distributed.Client.get_executor()``): the scenario and each run's seed are
        pickled to its workers. The result does not depend on it.

    Returns
    -------
    MonteCarloResult
        RMSE per run, method and state against the actual and the clean states, the
        MSE over time (mean over runs), and each run's update fraction.
    """
    if not isinstance(scenario, Scenario):
        raise ValueError(f"scenario must be a sandlash.scenarios.Scenario, got {type(scenario).__name__}")
    methods = tuple(methods)
    if not methods:
        raise ValueError("methods must not be empty")
    for m in methods:
        if m not in PAPER_METHODS:
            raise ValueError(f"method must be one of {', '.join(PAPER_METHODS)}; got {m!r}")
    if len(set(methods)) != len(methods):
        raise ValueError(f"methods must be distinct, got {methods}")
    if isinstance(runs, bool) or int(runs) != runs or runs < 1:
        raise ValueError(f"runs must be an integer >= 1, got {runs!r}")
    if isinstance(workers, bool) or int(workers) != workers or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    runs, workers, seed = int(runs), int(workers), int(seed)

    children = np.random.SeedSequence(seed).spawn(runs)
    scenario.system.switched_model()  # build the cached core model before threads share it
    results = run_ordered(lambda child: _one_run(scenario, methods, child), children, workers, progress,
                          executor=executor)

    # stack in run order, so that the result does not depend on the completion order
    r_act = np.stack([res[0] for res in results])
    r_cln = np.stack([res[1] for res in results])
    mse_act = np.stack([res[2] for res in results]).mean(axis=0)
    mse_cln = np.stack([res[3] for res in results]).mean(axis=0)
    upd = np.stack([res[4] for res in results])
    return MonteCarloResult(
        rmse_actual=_readonly(r_act), rmse_clean=_readonly(r_cln),
        mse_time_actual=_readonly(mse_act), mse_time_clean=_readonly(mse_cln),
        methods=methods, state_names=scenario.system.state_names, runs=runs, seed=seed,
        update_fraction=_readonly(upd), scenario_name=scenario.name, dt=float(scenario.system.dt),
    )


@dataclasses.dataclass(frozen=True)
class ReproduceResult:
    """What :func:`reproduce` returns.

    Each parameter is also the field of that name.

    Parameters
    ----------
    scenario_name : str
        The scenario reproduced, "paper-sim" or "paper-xaxis".
    out_dir : pathlib.Path
        The output folder.
    figures : list of pathlib.Path
        The PNG files written, in the order of :data:`FIGURES` [scenario_name].
    table_markdown : str
        The text of ``table.md``: the Monte Carlo tables, the MSE by time window and
        the single run's RMSE and zone statistics.
    table_csv : pathlib.Path
        The file ``table.csv`` (:meth:`MonteCarloResult.to_csv`).
    table_md : pathlib.Path
        The file ``table.md``.
    result : MonteCarloResult
        The Monte Carlo run behind the table and the MSE figures.
    """

    scenario_name: str
    out_dir: Path
    figures: list
    table_markdown: str
    table_csv: Path
    table_md: Path
    result: MonteCarloResult


def reproduce(name: str, out_dir: PathLike, runs: int = 50, seed: int = 0, progress: Progress = None,
              *, workers: int = 2, executor: Optional[concurrent.futures.Executor] = None) -> ReproduceResult:
    """Writes the paper's figures for one scenario and a Monte Carlo RMSE table.

    Parameters
    ----------
    name : {"paper-sim", "paper-xaxis"}
        The scenario whose figures are drawn.
    out_dir : path
        The folder to write: the PNGs listed in :data:`FIGURES` [name], ``table.md``
        and ``table.csv`` (:func:`output_names`). It is built in a hidden folder beside
        it and renamed into place when complete, so it appears whole or not at all (an
        error or an interruption leaves no trace). An existing folder is replaced
        whole, and only when it holds nothing but these files (a previous run's
        output); missing parent folders are created.
    runs : int
        Monte Carlo runs for the table and the MSE-over-time figures.
    seed : int
        Noise seed of the single run drawn in the figures (``simulate(..., seed=seed)``)
        and root of the Monte Carlo SeedSequence.
    progress : callable(done, total), optional
        Passed to :func:`monte_carlo`.
    workers : int, default 2
        Threads for the Monte Carlo (:func:`monte_carlo`); the result does not depend
        on it.
    executor : concurrent.futures.Executor, optional
        Runs the Monte Carlo runs instead (:func:`monte_carlo`).

    Returns
    -------
    ReproduceResult
        The paths of the figures and tables written, the text of ``table.md`` and the
        Monte Carlo result.

    Raises
    ------
    FileExistsError
        ``out_dir`` is a file, or a folder holding anything else than the files above
        (checked before any work is done).
    """
    if name not in FIGURES:
        raise ValueError(f"reproduce knows the scenarios {', '.join(FIGURES)}; got {name!r}")
    sc = _scenarios.get(name)
    names = output_names(name)
    check_output_folder(out_dir, names)  # before the work, not after it
    out = Path(out_dir)
    with atomic_folder(out_dir, names) as building:
        mc = monte_carlo(sc, PAPER_METHODS, runs=runs, seed=seed, progress=progress, workers=workers,
                         executor=executor)

        traj = simulate(sc.system, sc.u, seed=seed, x0=sc.x0)
        ests = {m: estimate(sc.system, traj.u, traj.y, m, x0=sc.prior_x0, P0=sc.prior_P0) for m in PAPER_METHODS}
        draw = paper_sim_figures if name == "paper-sim" else paper_xaxis_figures
        drawn = draw(sc, traj, ests, mc, seed=seed)
        if list(drawn) != list(FIGURES[name]):
            raise RuntimeError(f"the figures drawn ({list(drawn)}) are not the ones listed for {name} "
                               f"({list(FIGURES[name])})")
        for file, fig in drawn.items():
            plots.save_figure(fig, building / file, clear=True)

        single = _single_run_markdown(sc, traj, ests, seed)
        text = (f"# Monte Carlo table: {name}\n\n"
                f"Reproduce with `sandlash reproduce {name} --out {out_dir} --runs {runs} --seed {seed}`.\n\n"
                + mc.to_markdown() + "\n" + mc.mse_summary_markdown() + "\n" + single)
        write_text(building / "table.md", text)
        mc.to_csv(building / "table.csv")
    return ReproduceResult(scenario_name=name, out_dir=out, figures=[out / file for file in drawn],
                           table_markdown=text, table_csv=out / "table.csv", table_md=out / "table.md", result=mc)


def output_names(name: str) -> list[str]:
    """The files :func:`reproduce` writes into its folder for a scenario.

    Parameters
    ----------
    name : {"paper-sim", "paper-xaxis"}
        The scenario.

    Returns
    -------
    list of str
        The figures of :data:`FIGURES` [name], then ``table.md`` and ``table.csv``.
    """
    return [*FIGURES[name], "table.md", "table.csv"]


def _single_run_markdown(sc: Scenario, traj: Trajectory, ests: Mapping[str, Estimate], seed: int) -> str:
    """The RMSE of the single run drawn in the figures, and its zone statistics."""
    names = sc.system.state_names
    lines = [f"**The single run drawn in the figures** (`simulate(..., seed={seed})`): RMSE over "
             f"k = 1 .. {traj.steps - 1}", "",
             "| reference | method | " + " | ".join(names) + " | update fraction |",
             "|---|---|" + "---|" * (len(names) + 1)]
    for ref, x in (("actual", traj.x), ("clean", traj.x_clean)):
        for m, est in ests.items():
            r = rmse(est.x, x, skip=1)
            lines.append(f"| {ref} | {m} | " + " | ".join(format_sig(v) for v in r)
                         + f" | {format_sig(float(np.mean(est.updated[1:])))} |")
    zone = traj.zone
    mz = ests["mkf"].zone if "mkf" in ests else None
    lines.append("")
    frac = ", ".join(f"zone {z}: {format_sig(float(np.mean(zone == z)))}" for z in (1, 2, 3))
    lines.append(f"Backlash zones of the simulated (noisy) system over k = 0 .. {traj.steps - 1}: {frac}.")
    if mz is not None:
        frac = ", ".join(f"zone {z}: {format_sig(float(np.mean(mz == z)))}" for z in (1, 2, 3))
        agree = float(np.mean(mz == zone))
        lines.append(f"Zones of the MKF's own backlash (on ô = C1 x̂1): {frac}; equal to the true zone at "
                     f"{format_sig(agree)} of the steps.")
    clean_zone = sc.system.backlash.apply(traj.x_clean[:, : sc.system.n1] @ sc.system.l1.C[0])[1]
    lines.append("Zones of the clean (noise-free) system: "
                 + ", ".join(f"zone {z}: {format_sig(float(np.mean(clean_zone == z)))}" for z in (1, 2, 3))
                 + (f"; the MKF's zone equals the clean system's zone at {format_sig(float(np.mean(mz == clean_zone)))}"
                    " of the steps." if mz is not None else "."))
    close = ", ".join(f"{m} {format_sig(float(np.mean(np.max(np.abs(est.x - traj.x_clean), axis=1)[1:] < 1e-9)))}"
                      for m, est in ests.items())
    lines.append(f"Fraction of the steps k = 1 .. {traj.steps - 1} at which the estimate equals the clean state "
                 f"to 1e-9 in every component: {close}.")
    lines.append("")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------
# The paper's figures: which ones, with which titles (plots draws them)

def _estimate_series(traj: Trajectory, est: Estimate, method: str) -> list[dict]:
    return [
        {"x": traj.x, "label": "actual (noisy) state", "color": plots.COLORS["actual"], "lw": 0.7, "alpha": 0.45},
        {"x": traj.x_clean, "label": "clean (noise-free) state", "color": plots.COLORS["clean"], "lw": 1.1},
        {"x": est.x, "label": f"{plots.SHORT_NAMES[method]} estimate", "color": plots.COLORS[method], "lw": 1.1,
         "ls": "--"},
    ]


def _method_pair(name_est: str, name_err: str, t: NDArray[np.float64], traj: Trajectory,
                 ests: Mapping[str, Estimate], method: str, names: Sequence[str],
                 units: Optional[Mapping[str, str]], where: str, seed: int) -> dict[str, "Figure"]:
    """A method's estimates over the clean states, and its estimation errors."""
    est = ests[method]
    frac = float(np.mean(est.updated[1:]))
    extra = f"; measurement update at {100 * frac:.1f}% of the steps" if method == "mkf" else ""
    long_name = plots.LONG_NAMES[method]
    return {
        name_est: plots.states_figure(t, _estimate_series(traj, est, method), names,
                                      f"{where}: {long_name} estimates (dashed) over the clean states (solid), "
                                      f"noise seed {seed}{extra}", units),
        name_err: plots.errors_figure(t, est.x, traj.x_clean, traj.x, names,
                                      f"{where}: {long_name} estimation errors, noise seed {seed}", units),
    }


def _mse_pair(name_actual: str, name_clean: str, mc: MonteCarloResult, names: Sequence[str],
              units: Optional[Mapping[str, str]], where: str) -> dict[str, "Figure"]:
    """The Monte Carlo MSE over time against the actual and against the clean states."""
    t = np.arange(mc.steps, dtype=np.float64) * mc.dt
    seeds = f"SeedSequence({mc.seed}).spawn({mc.runs})"
    return {
        name_actual: plots.mse_figure(t, mc.mse_time_actual, mc.methods, names,
                                      f"{where}: MSE over time against the actual (noisy) state, mean over "
                                      f"{mc.runs} Monte Carlo runs ({seeds})", units),
        name_clean: plots.mse_figure(t, mc.mse_time_clean, mc.methods, names,
                                     f"{where}: MSE over time against the clean (noise-free) state, mean over "
                                     f"{mc.runs} Monte Carlo runs ({seeds})", units),
    }


def paper_sim_figures(sc: Scenario, traj: Trajectory, ests: Mapping[str, Estimate], mc: MonteCarloResult,
                      seed: int) -> dict[str, "Figure"]:
    """The analogues of the paper's Figs. 3-9 for the paper-sim scenario.

    Parameters
    ----------
    sc : Scenario
        The paper-sim scenario.
    traj : Trajectory
        The single run drawn, ``simulate(sc.system, sc.u, seed=seed, x0=sc.x0)``.
    ests : dict of str to Estimate
        The estimates of "mkf", "kf" and "skf" on ``traj``.
    mc : MonteCarloResult
        The Monte Carlo runs of the MSE-over-time figures.
    seed : int
        The noise seed of ``traj``, named in the titles.

    Returns
    -------
    dict of str to matplotlib.figure.Figure
        The figures by file name, in the order of :data:`FIGURES` ["paper-sim"].
    """
    names = sc.system.state_names
    t = traj.t
    where = "paper-sim"
    figures = {
        "fig03_clean_states.png": plots.states_figure(
            t, [{"x": traj.x_clean, "label": "clean (noise-free) state", "color": plots.COLORS["clean"]}], names,
            f"{where} (cf. paper Fig. 3): states of the noise-free system, u(k) = 5 sin(0.05 k)"),
        "fig04_actual_states.png": plots.states_figure(
            t, [{"x": traj.x, "label": "actual (noisy) state", "color": "tab:brown", "lw": 0.8}], names,
            f"{where} (cf. paper Fig. 4): states of the noisy system, Q = 0.005 I, R = 0.0002, noise seed {seed}"),
    }
    figures.update(_method_pair("fig05_mkf_estimates.png", "fig06_mkf_errors.png", t, traj, ests, "mkf", names,
                                None, f"{where} (cf. Figs. 5-6)", seed))
    figures.update(_method_pair("fig07_kf_estimates.png", "fig08_kf_errors.png", t, traj, ests, "kf", names,
                                None, f"{where} (cf. Figs. 7-8)", seed))
    figures.update(_method_pair("figs_skf_estimates.png", "figs_skf_errors.png", t, traj, ests, "skf", names,
                                None, f"{where} (our added method)", seed))
    figures.update(_mse_pair("fig09_mse.png", "figs_mse_clean.png", mc, names, None, f"{where} (cf. Fig. 9)"))
    return figures


def paper_xaxis_figures(sc: Scenario, traj: Trajectory, ests: Mapping[str, Estimate], mc: MonteCarloResult,
                        seed: int) -> dict[str, "Figure"]:
    """The analogues of the paper's Figs. 10-15 for the paper-xaxis scenario, on
    simulated data (the stage's measured records are not public).

    Parameters
    ----------
    sc : Scenario
        The paper-xaxis scenario (or a system like it; the units of
        :data:`XAXIS_UNITS` are written when it has n1 = n2 = 2).
    traj : Trajectory
        The single run drawn, ``simulate(sc.system, sc.u, seed=seed, x0=sc.x0)``.
    ests : dict of str to Estimate
        The estimates of "mkf", "kf" and "skf" on ``traj``.
    mc : MonteCarloResult
        The Monte Carlo runs of the MSE-over-time figures.
    seed : int
        The noise seed of ``traj``, named in the titles.

    Returns
    -------
    dict of str to matplotlib.figure.Figure
        The figures by file name, in the order of :data:`FIGURES` ["paper-xaxis"].
    """
    names = sc.system.state_names
    t = traj.t
    units = XAXIS_UNITS if sc.system.n1 == 2 and sc.system.n2 == 2 else None
    where = "paper-xaxis, simulated data (the stage's measured records are not public)"
    figures = {
        "fig10_input_output.png": plots.input_output_figure(
            t, traj.u, traj.y, f"{where} (cf. Fig. 10): input and output, noise seed {seed}", y_clean=traj.y_clean),
    }
    figures.update(_method_pair("fig11_mkf_estimates.png", "fig12_mkf_errors.png", t, traj, ests, "mkf", names,
                                units, f"{where} (cf. Figs. 11-12)", seed))
    figures.update(_method_pair("fig13_kf_estimates.png", "fig14_kf_errors.png", t, traj, ests, "kf", names,
                                units, f"{where} (cf. Figs. 13-14)", seed))
    mkf = ests["mkf"]
    o_hat = mkf.x[:, : sc.system.n1] @ sc.system.l1.C[0]
    figures["fig15_backlash_characteristic.png"] = plots.backlash_figure(
        o_hat, mkf.v, traj.o, traj.v, sc.system.backlash,
        f"{where} (cf. Fig. 15): backlash characteristic, noise seed {seed}",
        # v = m1 (o - d1) with m1 = 1 (and m2 = 0.9895) dimensionless: v is an angle in rad too
        o_label="backlash input o = C1 x1 = x1_1, motor angle (rad)", v_label="backlash output v (rad)")
    figures.update(_method_pair("figs_skf_estimates.png", "figs_skf_errors.png", t, traj, ests, "skf", names,
                                units, f"{where} (our added method)", seed))
    figures.update(_mse_pair("figs_mse.png", "figs_mse_clean.png", mc, names, units, where))
    return figures
