"""Monte Carlo comparison of estimators: accuracy, efficiency, consistency and cost.

``compare(scenario, ["mkf", "skf", "ukf", "rbpf:200"], runs=50)`` simulates ``runs``
noise realisations and runs every method on each. Per method and state it reports

* RMSE over k = 1 .. N-1 against the actual and the clean states (mean and std over runs);
* efficiency: RMSE of a reference particle filter with many particles (default 20 000)
  divided by the method's RMSE, against the actual states. The reference approximates
  the Bayes-optimal estimate for the exact model, so 1.0 means as good as the data allow;
* mean NEES (x̂ - x)' P^-1 (x̂ - x) against the actual states (n for an honest P) and
  mean NIS (p for honest innovations);
* time per step: the wall clock of the method's filter over the record (made, then
  run chunk by chunk) divided by N (median over runs).

A method is written ``name`` or ``name:particles`` (``pf:1000``, ``rbpf:200``). Particle
methods get a seed derived from the run's SeedSequence and the method's label, so
everything repeats, whatever else is compared alongside.

**Bounded memory.** A run never holds its whole record: it is simulated
:data:`sandlash.io.CHUNK_ROWS` rows at a time (:func:`sandlash.simulate_chunk`, with the
noise of the one-shot draw from :class:`sandlash.stream.NoiseStream`), every method's
:class:`sandlash.StreamingFilter` steps over the same chunk, and the figures are
accumulated across chunks (:class:`sandlash.evaluate.RunningRmse`, and
:class:`sandlash.evaluate.RunningNanMean` for the NEES and NIS means, which reproduce
numpy's summation order). Every figure is therefore, to the bit, what ``rmse``,
``nees`` and ``nis`` of :mod:`sandlash.evaluate` give on the whole trajectory of
``simulate(system, u, seed=default_rng(child), x0=x0)`` and the whole ``estimate`` of
each method (tests/test_compare_stream.py), whatever the chunk size and the number of
workers. The input is the scenario's ``u`` or, with ``input_file``, a CSV column, which
is parsed once into an unnamed temporary file (8 bytes a row) that each run reads in
chunks: a run holds about one chunk of every array, so memory grows with the workers
and particles, not with N or the runs. (Parsing the CSV costs about 1.2 µs a row, more
than simulating and running a Kalman filter over it, so it is not repeated per run;
advancing all runs together over one reading instead would hold every run's noise
block and particle clouds at once, and report no run done until the end.)
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import time
import zlib
from pathlib import Path
from typing import Callable, Optional, Sequence, Union

import numpy as np
from numpy.typing import NDArray

from . import io, plots, stream
from ._parallel import run_ordered
from .estimators import PARTICLE_METHODS, Estimate, StreamingFilter, estimate
from .evaluate import RunningNanMean, RunningRmse, format_sig, nees, nis
from .io import PathLike, atomic_folder, write_csv, write_text
from .scenarios import Scenario
from .simulate import SimulationState, Trajectory, simulate_chunk

__all__ = ["MethodSpec", "parse_methods", "compare", "CompareResult", "REFERENCE", "REPORT_FILES", "write_report"]

REFERENCE = "pf:20000"

#: The files :func:`write_report` writes into its folder, in the order it returns them.
REPORT_FILES = ("compare.md", "compare.csv", "efficiency.png", "cost_accuracy.png")


@dataclasses.dataclass(frozen=True)
class MethodSpec:
    """A method with its options: ``label`` as written, ``method`` for
    :func:`sandlash.estimate`, ``particles`` for the particle methods.

    Made by :func:`parse_methods`; each parameter is also the field of that name.

    Parameters
    ----------
    label : str
        The method as written, e.g. ``"rbpf:200"``; names it in tables and seeds its
        particle filter.
    method : str
        The method's name for :func:`sandlash.estimate`, one of
        :data:`sandlash.METHODS`.
    particles : int, optional
        The particle count written after the colon; None for the Kalman methods and
        for a particle method written without one (it then gets
        :func:`sandlash.estimate`'s default).
    """

    label: str
    method: str
    particles: Optional[int] = None

    def run(self, scenario: Scenario, traj: Trajectory, seed: int) -> Estimate:
        """Runs the method on a simulated record with the scenario's prior.

        Parameters
        ----------
        scenario : Scenario
            The system and its prior.
        traj : Trajectory
            The record (its u and y are used).
        seed : int
            The seed of a particle method (ignored by the others).

        Returns
        -------
        Estimate
            The method's estimate over the whole record, from the scenario's
            ``prior_x0`` and ``prior_P0``.
        """
        return estimate(scenario.system, traj.u, traj.y, self.method, x0=scenario.prior_x0, P0=scenario.prior_P0,
                        **self._options(seed))

    def filter(self, scenario: Scenario, seed: int) -> StreamingFilter:
        """The method as a streaming filter from the scenario's prior.

        Parameters
        ----------
        scenario : Scenario
            The system and its prior.
        seed : int
            The seed of a particle method (ignored by the others).

        Returns
        -------
        StreamingFilter
            Standing at k = 0 (``prior_x0``, ``prior_P0``); stepped over a record it
            gives rows 1.. of :meth:`run` on it, bit for bit.
        """
        return StreamingFilter(scenario.system, self.method, x0=scenario.prior_x0, P0=scenario.prior_P0,
                               **self._options(seed))

    def _options(self, seed: int) -> dict:
        if self.method not in PARTICLE_METHODS:
            return {}
        return {"particles": self.particles, "seed": seed} if self.particles else {"seed": seed}


def parse_methods(text: Union[str, Sequence[str]]) -> list[MethodSpec]:
    """Method specs from their written form.

    Parameters
    ----------
    text : str or sequence of str
        ``"mkf,skf,rbpf:200"``, or a list of such items: a method name, and for the
        particle methods optionally a colon and the particle count.

    Returns
    -------
    list of MethodSpec
        One per item, in the order written.

    Raises
    ------
    ValueError
        For an empty or unknown name, a particle count on a Kalman method or one that
        is not a positive integer, and for a method listed twice.
    """
    from .estimators import METHODS

    items = [t.strip() for t in text.split(",")] if isinstance(text, str) else [str(t).strip() for t in text]
    specs = []
    for item in items:
        if not item:
            raise ValueError(f"empty method name in {text!r}")
        name, _, count = item.partition(":")
        if name not in METHODS:
            raise ValueError(f"unknown method {name!r} in {item!r}; known: {', '.join(METHODS)}")
        particles = None
        if count:
            if name not in PARTICLE_METHODS:
                raise ValueError(f"{item!r}: only {', '.join(PARTICLE_METHODS)} take a particle count")
            if not count.isdigit() or int(count) < 1:
                raise ValueError(f"{item!r}: the particle count must be a positive integer")
            particles = int(count)
        specs.append(MethodSpec(label=item, method=name, particles=particles))
    labels = [s.label for s in specs]
    if len(set(labels)) != len(labels):
        raise ValueError(f"methods must be distinct, got {', '.join(labels)}")
    return specs


@dataclasses.dataclass(frozen=True)
class CompareResult:
    """Per-run figures of :func:`compare`, arrays indexed (run, method[, state]); the
    reference is the last method.

    Each parameter is also the field of that name. R = ``runs``, M = the number of
    methods with the reference, n = the number of states.

    Parameters
    ----------
    scenario_name : str
        The name of the scenario that was simulated.
    labels : tuple of str
        The methods as written, in the order of the method axis; the reference last
        (once, even when it was listed among the methods).
    reference : str
        The reference's label, whose RMSE defines efficiency 1.0.
    state_names : tuple of str
        The states' names, in the order of the state axis.
    runs : int
        The number of Monte Carlo runs R.
    seed : int
        The root of the SeedSequence the runs' noise was drawn from.
    steps : int
        The number of samples N of each run.
    rmse_actual : ndarray, shape (R, M, n)
        RMSE over k = 1 .. N-1 against the actual (noisy) states.
    rmse_clean : ndarray, shape (R, M, n)
        RMSE over k = 1 .. N-1 against the clean states.
    nees : ndarray, shape (R, M)
        Mean NEES over k = 1 .. N-1 against the actual states.
    nis : ndarray, shape (R, M)
        Mean NIS over k = 1 .. N-1; NaN for a run without any update.
    seconds : ndarray, shape (R, M)
        Wall-clock time of each run's filter, made and run over the record, in
        seconds.
    """

    scenario_name: str
    labels: tuple[str, ...]
    reference: str
    state_names: tuple[str, ...]
    runs: int
    seed: int
    steps: int
    rmse_actual: NDArray[np.float64]
    rmse_clean: NDArray[np.float64]
    nees: NDArray[np.float64]
    nis: NDArray[np.float64]
    seconds: NDArray[np.float64]

    @property
    def ns_per_step(self) -> NDArray[np.float64]:
        """Median over runs of the wall-clock time per step, per method (ns)."""
        return np.median(self.seconds, axis=0) / self.steps * 1e9

    def efficiency(self) -> NDArray[np.float64]:
        """The mean RMSE of the reference divided by the mean RMSE of the method,
        against the actual states.

        Returns
        -------
        (methods, n) ndarray
            For each method (rows in the order of ``labels``) and state, the
            reference's RMSE (mean over runs) over the method's; the last row, the
            reference's own, is 1.
        """
        mean = self.rmse_actual.mean(axis=0)
        return mean[-1][None, :] / mean

    def rows(self) -> list[dict]:
        """Every figure per method and state (the CSV's rows).

        Returns
        -------
        list of dict
            One dict per (method, state), method-major: ``method``, ``state``, the
            mean and std over runs of both RMSEs (std NaN for a single run),
            ``efficiency``, ``nees_mean``, ``nis_mean``, ``ns_per_step``, ``runs`` and
            ``seed``.
        """
        eff = self.efficiency()
        ddof = 1 if self.runs > 1 else 0
        out = []
        for m, label in enumerate(self.labels):
            for j, state in enumerate(self.state_names):
                out.append({
                    "method": label, "state": state,
                    "rmse_actual_mean": float(self.rmse_actual[:, m, j].mean()),
                    "rmse_actual_std": float(self.rmse_actual[:, m, j].std(ddof=ddof)) if self.runs > 1 else float("nan"),
                    "rmse_clean_mean": float(self.rmse_clean[:, m, j].mean()),
                    "rmse_clean_std": float(self.rmse_clean[:, m, j].std(ddof=ddof)) if self.runs > 1 else float("nan"),
                    "efficiency": float(eff[m, j]),
                    "nees_mean": float(np.nanmean(self.nees[:, m])),
                    "nis_mean": float(np.nanmean(self.nis[:, m])),
                    "ns_per_step": float(self.ns_per_step[m]),
                    "runs": self.runs, "seed": self.seed,
                })
        return out

    def to_markdown(self) -> str:
        """The comparison as Markdown tables.

        Returns
        -------
        str
            A line naming the scenario, runs, seeds, N and reference, then three
            tables: RMSE against the actual and against the clean states (mean ± std
            over runs), and efficiency, mean NEES, mean NIS and time per step; ends
            with a newline.
        """
        n = len(self.state_names)
        eff = self.efficiency()
        head = "| method | " + " | ".join(self.state_names) + " |"
        rule = "|---" * (n + 1) + "|"
        lines = [f"{self.scenario_name}: {self.runs} Monte Carlo runs (noise seeds "
                 f"`numpy.random.SeedSequence({self.seed}).spawn({self.runs})`), N = {self.steps}; "
                 f"reference for the efficiency: `{self.reference}`.", ""]
        for title, arr in (("RMSE against the actual states (mean ± std over runs)", self.rmse_actual),
                           ("RMSE against the clean states (mean ± std over runs)", self.rmse_clean)):
            lines += [f"**{title}**", "", head, rule]
            for m, label in enumerate(self.labels):
                cells = []
                for j in range(n):
                    sd = arr[:, m, j].std(ddof=1) if self.runs > 1 else float("nan")
                    cells.append(f"{format_sig(arr[:, m, j].mean())} ± {format_sig(sd)}" if self.runs > 1 else format_sig(arr[:, m, j].mean()))
                lines.append(f"| {label} | " + " | ".join(cells) + " |")
            lines.append("")
        lines += ["**Efficiency** (reference RMSE / method RMSE, actual states; 1.0 = as good as the data allow), "
                  "**consistency** and **cost**", "",
                  "| method | " + " | ".join(f"eff. {s}" for s in self.state_names)
                  + f" | mean NEES (n = {n}) | mean NIS | time per step |",
                  "|---" * (n + 4) + "|"]
        for m, label in enumerate(self.labels):
            ns = self.ns_per_step[m]
            t = f"{ns / 1000:.3g} µs" if ns >= 1000 else f"{ns:.3g} ns"
            lines.append(f"| {label} | " + " | ".join(f"{eff[m, j]:.3f}" for j in range(n))
                         + f" | {np.nanmean(self.nees[:, m]):.3g} | {np.nanmean(self.nis[:, m]):.3g} | {t} |")
        return "\n".join(lines) + "\n"

    def to_csv(self, path: PathLike) -> Path:
        """Writes :meth:`rows` as CSV, atomically.

        Parameters
        ----------
        path : str or os.PathLike
            The CSV file to write; its folder must exist.

        Returns
        -------
        pathlib.Path
            ``path``.
        """
        rows = self.rows()
        keys = list(rows[0])
        columns = [np.array([r[k] for r in rows], dtype=object) for k in keys]
        write_csv(path, keys, columns)
        return Path(path)


def _particle_seed(child: np.random.SeedSequence, label: str) -> int:
    # one independent 63-bit seed per (run, method), derived from the run's sequence and
    # the method's label, so that a method's result does not depend on the other methods
    # listed or their order
    key = zlib.crc32(label.encode("utf-8"))
    return int(np.random.SeedSequence(entropy=child.entropy, spawn_key=child.spawn_key + (key,))
               .generate_state(1, np.uint64)[0] >> np.uint64(1))


class _Figures:
    """One method's figures of one run, accumulated chunk by chunk over k = 1 .. N-1."""

    def __init__(self, n: int, steps: int) -> None:
        self.actual = RunningRmse(n)
        self.clean = RunningRmse(n)
        self.nees = RunningNanMean(steps - 1)
        self.nis = RunningNanMean(steps - 1)
        self.updated = False
        self.seconds = 0.0

    def add(self, est: Estimate, x: NDArray[np.float64], x_clean: NDArray[np.float64]) -> None:
        if est.steps == 0:
            return
        self.actual.add(est.x, x)
        self.clean.add(est.x, x_clean)
        self.nees.add(nees(est, x))
        self.nis.add(nis(est))
        self.updated = self.updated or bool(np.any(est.updated))

    def result(self) -> tuple[NDArray[np.float64], NDArray[np.float64], float, float, float]:
        return (self.actual.rmse(), self.clean.rmse(), self.nees.mean(),
                self.nis.mean() if self.updated else float("nan"), self.seconds)


def _run(scenario: Scenario, specs: Sequence[MethodSpec], u: Union[NDArray[np.float64], io.SpooledColumn],
         steps: int, child: np.random.SeedSequence, chunk_rows: int) -> list[tuple]:
    """One Monte Carlo run, streamed: the record of ``default_rng(child)``'s noise,
    simulated, filtered and measured a chunk at a time."""
    system = scenario.system
    state = SimulationState.start(system, scenario.x0)
    noise = stream.NoiseStream(system, steps, child)
    figures = [_Figures(system.n, steps) for _ in specs]
    filters = []
    for spec, fig in zip(specs, figures):
        t0 = time.perf_counter()
        filters.append(spec.filter(scenario, _particle_seed(child, spec.label)))
        fig.seconds += time.perf_counter() - t0
    pieces = u.chunks(chunk_rows) if isinstance(u, io.SpooledColumn) else \
        (u[k0:k0 + chunk_rows] for k0 in range(0, steps, chunk_rows))
    u_last = np.zeros(0)
    for piece in pieces:
        w, r = noise.take(piece.shape[0])
        traj, state = simulate_chunk(system, piece, w, r, start=state)
        # row 0 of the record is the prior, which no figure counts: the first chunk's
        # steps give rows 1 .. m-1, a later chunk's every row
        skip = 1 if u_last.shape[0] == 0 else 0
        u_prev = np.concatenate([u_last, piece[:-1]])
        y, x, x_clean = traj.y[skip:], traj.x[skip:], traj.x_clean[skip:]
        for f, fig in zip(filters, figures):
            t0 = time.perf_counter()
            est = f.run(u_prev, y)
            fig.seconds += time.perf_counter() - t0
            fig.add(est, x, x_clean)
        u_last = piece[-1:]
    return [fig.result() for fig in figures]


def compare(scenario: Scenario, methods: Union[str, Sequence[str]], runs: int = 50, seed: int = 0,
            reference: str = REFERENCE, progress: Optional[Callable[[int, int], None]] = None,
            workers: int = 2, *, input_file: Optional[PathLike] = None,
            chunk_rows: int = io.CHUNK_ROWS, executor: Optional[concurrent.futures.Executor] = None) -> CompareResult:
    """Runs every method (and the reference) on ``runs`` simulated records.

    Each run is streamed (see the module's docstring): its memory does not grow with
    the record, and its figures are, to the bit, those of the whole-array
    computation, whatever ``chunk_rows`` and ``workers``.

    Parameters
    ----------
    scenario : Scenario
        What is simulated and estimated: its system, input ``u``, true initial state
        ``x0`` and the filters' prior ``prior_x0``, ``prior_P0``.
    methods : str or sequence of str
        E.g. ``"mkf,skf,ukf,rbpf:200"`` (as :func:`parse_methods` reads it).
    runs : int >= 1
        The number of simulated records (noise realisations), default 50.
    seed : int >= 0
        Root of the SeedSequence: run r's noise is drawn from its r-th child.
    reference : str
        The method whose RMSE defines efficiency 1.0 (default ``"pf:20000"``).
    progress : callable(done, total), optional
        Called in the calling thread after each finished run with the number of runs
        done and ``runs``; None reports nothing.
    workers : int
        Threads (2 by default); the results do not depend on it, the timings a
        little.
    input_file : str or os.PathLike, optional
        A CSV file whose column ``u`` is simulated with instead of the scenario's
        ``u`` (checked and parsed once, as :func:`sandlash.io.read_u` checks it, into
        an unnamed temporary file that the runs read in chunks).
    chunk_rows : int, default CHUNK_ROWS
        Rows simulated, filtered and measured at a time (the figures do not depend on
        it).
    executor : concurrent.futures.Executor, optional
        Runs the runs instead of the threads, e.g. a Dask cluster's
        (``distributed.Client.get_executor()``): the scenario, the methods, the input
        (with ``input_file``, read into memory: 8 bytes a row, sent with every run)
        and each run's seed are pickled to its workers. The figures do not depend on
        it (the times do).

    Returns
    -------
    CompareResult
        Per run and method: RMSE against the actual and the clean states, mean NEES
        and NIS, and the time taken; the reference is the last method.

    Raises
    ------
    sandlash.io.InputError
        For a fault of ``input_file`` (before any run).
    ValueError
        For a bad argument, an input of fewer than 2 samples or a non-finite one, or a
        method that stops.
    """
    specs = parse_methods(methods)
    ref = parse_methods(reference)[0]
    if isinstance(runs, bool) or int(runs) != runs or runs < 1:
        raise ValueError(f"runs must be an integer >= 1, got {runs!r}")
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if isinstance(workers, bool) or int(workers) != workers or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if isinstance(chunk_rows, bool) or int(chunk_rows) != chunk_rows or chunk_rows < 1:
        raise ValueError(f"chunk_rows must be an integer >= 1, got {chunk_rows!r}")
    all_specs = [s for s in specs if s.label != ref.label] + [ref]
    system = scenario.system
    system.switched_model()  # build the cached core model before threads share it
    children = np.random.SeedSequence(int(seed)).spawn(int(runs))

    def monte_carlo(u: Union[NDArray[np.float64], io.SpooledColumn], steps: int, where: str) -> CompareResult:
        if steps < 2:
            raise ValueError(f"{where} holds {steps} sample{'s' if steps != 1 else ''}; a comparison needs at least 2 "
                             "(the figures count the steps k = 1 .. N-1)")
        if executor is not None and isinstance(u, io.SpooledColumn):
            # the spooled column is an open file of this process: another process gets the numbers
            u = np.concatenate(list(u.chunks(io.CHUNK_ROWS)))
        results = run_ordered(lambda child: _run(scenario, all_specs, u, steps, child, int(chunk_rows)), children,
                              workers, progress, executor=executor)
        stack = lambda i: np.array([[res[m][i] for m in range(len(all_specs))] for res in results])  # noqa: E731
        return CompareResult(scenario_name=scenario.name, labels=tuple(s.label for s in all_specs),
                             reference=ref.label, state_names=system.state_names, runs=int(runs), seed=int(seed),
                             steps=steps, rmse_actual=stack(0), rmse_clean=stack(1), nees=stack(2), nis=stack(3),
                             seconds=stack(4))

    if input_file is not None:
        with io.spool_column(stream.u_chunks(input_file, io.CHUNK_ROWS)) as column:
            return monte_carlo(column, column.rows, f"{input_file}: the column u")
    u = np.asarray(scenario.u, dtype=np.float64)
    if u.ndim != 1:
        raise ValueError(f"the scenario's u must be one-dimensional, got shape {u.shape}")
    bad = ~np.isfinite(u)
    if bad.any():
        k = int(np.argmax(bad))
        raise ValueError(f"the scenario's u[{k}] is {u[k]}, expected a finite number")
    return monte_carlo(u, u.shape[0], f"the scenario {scenario.name!r}'s input u")


def write_report(result: CompareResult, out_dir: PathLike) -> list[Path]:
    """Writes the report of a comparison into a folder.

    Parameters
    ----------
    result : CompareResult
        What :func:`compare` returned.
    out_dir : str or os.PathLike
        The folder. It is built in a hidden folder beside it and renamed into place
        when complete (it appears whole or not at all); an existing folder is replaced
        whole, and only when it holds nothing but the files of :data:`REPORT_FILES` (a
        previous report); missing parent folders are created.

    Returns
    -------
    list of pathlib.Path
        ``compare.md`` (:meth:`CompareResult.to_markdown`), ``compare.csv``,
        ``efficiency.png`` and ``cost_accuracy.png``, in that order.

    Raises
    ------
    FileExistsError
        ``out_dir`` is a file, or a folder holding anything else.
    """
    with atomic_folder(out_dir, REPORT_FILES) as building:
        write_text(building / "compare.md", result.to_markdown())
        result.to_csv(building / "compare.csv")
        plots.save_figure(plots.efficiency_figure(result), building / "efficiency.png", clear=True)
        plots.save_figure(plots.cost_accuracy_figure(result), building / "cost_accuracy.png", clear=True)
    return [Path(out_dir) / name for name in REPORT_FILES]
