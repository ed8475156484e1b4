"""Records of any length in bounded memory: ``estimate``, ``simulate`` and ``track``
read, step and write a chunk of rows at a time.

The one-shot path (:func:`sandlash.io.read_data`, :func:`sandlash.estimate`,
:func:`sandlash.io.write_estimate`) holds the whole record as text, as arrays and as
output text at once: about 1.3 kB per row, 6.5 GB for five million rows. The pipelines
here hold one chunk (:data:`sandlash.io.CHUNK_ROWS` rows) of each and carry the
core's streaming state (the filter's x̂, P and backlash memory, the particles and their
random state, the simulation's state and memory) from one chunk to the next, so that
what they write is, byte for byte, what the one-shot path writes, whatever the chunk
size:

* :func:`estimate_file`: :class:`sandlash.StreamingFilter` over the columns of a CSV
  file; the RMSE against the true and clean states when the file has them, summed as
  :func:`sandlash.evaluate.rmse` sums them (so the printed figures are the same too).
* :func:`simulate_file`: the noise of :func:`sandlash.simulate`'s one-shot draw (``w``,
  all N x n normals, then ``r``, N x p normals, from ``default_rng(seed)``) drawn in
  chunks from two generators, the second advanced past the N x n normals of the first;
  the input generated chunk by chunk (:func:`input_chunks`) or read from a CSV file.
* :func:`track_file`: :class:`sandlash.StreamingTracker`, and the alarm column, which
  is causal (0 before the first step whose lower bound exceeds the width, 1 from it on).
* ``compare`` (:func:`sandlash.compare.compare`, ``sandlash compare --input``) streams
  its Monte Carlo runs with the pieces here: :class:`NoiseStream` (seeded with the
  run's SeedSequence) and :func:`u_chunks` (the CSV column, parsed once into
  :func:`sandlash.io.spool_column`'s unnamed temporary file, which every run reads in
  chunks), with the figures accumulated by :class:`sandlash.evaluate.RunningRmse` (as
  :func:`estimate_file` does) and :class:`sandlash.evaluate.RunningNanMean` (the mean
  NEES and NIS in numpy's pairwise order), so they are the whole-array figures to the
  bit.

Every output goes through :func:`sandlash.io.write_csv_chunks` (atomic: an error in
the middle of a file, such as a bad cell on line 3 000 000, leaves no output file).

**Plots.** A figure needs the whole series, so a pipeline keeps what it draws in a
bounded buffer (:class:`PlotBuffer`): every row while the record has at most
``plot_rows`` (:data:`PLOT_ROWS`) rows, and the figure is then the one-shot
command's; past that, the smallest and largest value of each group of s consecutive
rows (s a power of two, doubled as the record grows; min/max decimation, which keeps
every peak and shows no aliasing), and the title says so. A pipeline with a plot
holds the buffer and matplotlib on top of its chunk: about 110 MB for a smooth
record, up to about 200 MB for one whose signals swing across the whole axis at
every row (Agg's memory grows with the length of the lines drawn).
"""

from __future__ import annotations

import dataclasses
import inspect
import os
import stat
from typing import Any, Callable, Iterable, Iterator, Optional, Sequence, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import frames, io
from .evaluate import Consistency, NisMonitor, RunningRmse, nis, nis_dof
from .estimators import Estimate, StreamingFilter
from .inputs import GENERATORS, InputSpec
from .model import SandwichSystem
from .simulate import SimulationState, noise_factor, simulate_chunk
from .track import DEFAULT_DRIFT, StreamingTracker, Track

__all__ = ["PLOT_ROWS", "NOISE_BLOCK", "PlotBuffer", "NoiseStream", "input_chunks", "u_chunks", "u_file", "read_u",
           "EstimateRun", "estimate_file", "SimulateRun", "simulate_file", "TrackRun", "track_file"]

# Rows a figure is drawn from at most (every row of a record up to this length). Agg's
# memory grows with the drawn lines' length: 5000 rows of a signal that swings over the
# whole axis at every row take about 140 MB to draw, 10000 rows 240 MB.
PLOT_ROWS = 5000
# The noise of a system whose Q or R is not diagonal is multiplied by its factor in
# blocks of this many rows, at multiples of it from k = 0, whatever the chunk size
# (see NoiseStream).
NOISE_BLOCK = 65536

PathLike = io.PathLike


# ---------------------------------------------------------------------------------------
# Plot buffer


class PlotBuffer:
    """What a figure of a long stream is drawn from, in bounded memory.

    While at most ``capacity`` rows have been offered, every row is kept as it is, and
    the figure drawn from them is the one-shot one. Past that, the rows k >= 1 are put
    into buckets of s consecutive rows (s a power of two, doubled, by merging
    neighbouring buckets, whenever there would be more than ``(capacity - 1) // 2`` of
    them), and a bucket keeps, column by column, the smallest and the largest value,
    and for a band (a centre with its spread) the lowest and highest edge, centre
    -/+ 2 spread; row 0 (the prior) is kept alone. :meth:`arrays` then gives two rows
    per bucket, its low and its high one, so that a line through them covers the range
    the signal took in the bucket and the band its whole extent: the usual min/max
    decimation of long signals, which loses no peak and shows no aliasing (every s-th
    sample of a signal with a period near s would show a slow wave that is not there).

    Parameters
    ----------
    capacity : int
        The most rows :meth:`arrays` gives (>= 3).
    bands : dict of str to (str, bool)
        For each band's centre column (e.g. ``"x"``), the column of its spread and
        whether the spread is a variance (True: the edges are centre -/+ 2 sqrt(it))
        or a standard deviation (False). Every other column but ``"t"`` is a line;
        ``"t"`` is the time (a bucket's low row gets its first time, its high row its
        last).
    """

    def __init__(self, capacity: int, bands: dict[str, tuple[str, bool]]) -> None:
        if isinstance(capacity, bool) or int(capacity) != capacity or capacity < 3:
            raise ValueError(f"plot_rows must be an integer >= 3, got {capacity!r}")
        self.capacity = int(capacity)
        self.bands = dict(bands)
        self.stride = 1
        self.seen = 0
        self._parts: list[dict[str, NDArray[Any]]] = []  # every row, while seen <= capacity
        self._row0: dict[str, NDArray[Any]] = {}
        self._lo: dict[str, NDArray[Any]] = {}  # per bucket (1, 2, ...): the smallest values; "t": the first time
        self._hi: dict[str, NDArray[Any]] = {}  # the largest values; "t": the last time

    def _sd(self, centre: str, rows: dict[str, NDArray[Any]]) -> NDArray[Any]:
        name, variance = self.bands[centre]
        spread = np.asarray(rows[name], dtype=np.float64)
        return np.sqrt(np.clip(spread, 0.0, None)) if variance else spread

    def _bucket_values(self, rows: dict[str, NDArray[Any]],
                       starts: NDArray[np.intp]) -> tuple[dict[str, NDArray[Any]], dict[str, NDArray[Any]]]:
        """The low and high values of consecutive groups of ``rows`` that begin at
        ``starts``."""
        lo: dict[str, NDArray[Any]] = {}
        hi: dict[str, NDArray[Any]] = {}
        ends = np.append(starts[1:], next(iter(rows.values())).shape[0]) - 1
        for name, a in rows.items():
            a = np.asarray(a, dtype=np.float64)
            if name == "t":
                lo[name], hi[name] = a[starts], a[ends]
                continue
            lo[name], hi[name] = np.fmin.reduceat(a, starts, axis=0), np.fmax.reduceat(a, starts, axis=0)
        for centre in self.bands:
            sd = self._sd(centre, rows)
            c = np.asarray(rows[centre], dtype=np.float64)
            lo["edge:" + centre] = np.fmin.reduceat(c - 2.0 * sd, starts, axis=0)
            hi["edge:" + centre] = np.fmax.reduceat(c + 2.0 * sd, starts, axis=0)
        return lo, hi

    def _to_buckets(self, rows: dict[str, NDArray[Any]], k0: int) -> None:
        """Adds rows k0.. (k0 >= 1) to the buckets of the current stride."""
        m = next(iter(rows.values())).shape[0]
        b = 1 + (np.arange(k0, k0 + m) - 1) // self.stride  # the bucket of each row
        starts = np.flatnonzero(np.diff(b, prepend=-1))
        lo, hi = self._bucket_values(rows, starts)
        have = next(iter(self._lo.values())).shape[0] if self._lo else 0  # buckets 1 .. have
        if have and b[0] == have:  # the chunk continues the last bucket
            for key in lo:
                if key == "t":
                    self._hi[key][-1] = hi[key][0]
                else:
                    self._lo[key][-1] = np.fmin(self._lo[key][-1], lo[key][0])
                    self._hi[key][-1] = np.fmax(self._hi[key][-1], hi[key][0])
            lo = {key: v[1:] for key, v in lo.items()}
            hi = {key: v[1:] for key, v in hi.items()}
        for key in lo:
            self._lo[key] = np.concatenate([self._lo[key], lo[key]]) if key in self._lo else lo[key]
            self._hi[key] = np.concatenate([self._hi[key], hi[key]]) if key in self._hi else hi[key]
        while next(iter(self._lo.values())).shape[0] > (self.capacity - 1) // 2:
            self._merge_pairs()

    def _merge_pairs(self) -> None:
        """Doubles the stride: buckets 1 and 2, 3 and 4, ... become one each."""
        self.stride *= 2
        for key in self._lo:
            lo, hi = self._lo[key], self._hi[key]
            starts = np.arange(0, lo.shape[0], 2)
            if key == "t":
                ends = np.minimum(starts + 1, lo.shape[0] - 1)
                self._lo[key], self._hi[key] = lo[starts], hi[ends]
            else:
                self._lo[key] = np.fmin.reduceat(lo, starts, axis=0)
                self._hi[key] = np.fmax.reduceat(hi, starts, axis=0)

    def add(self, rows: dict[str, NDArray[Any]]) -> None:
        """Offers the next rows (consecutive, after those offered before).

        Parameters
        ----------
        rows : dict of str to ndarray
            The same columns at every call, each with the chunk's rows along axis 0.
        """
        m = next(iter(rows.values())).shape[0]
        k0 = self.seen
        self.seen += m
        if self.stride == 1 and self.seen <= self.capacity:
            self._parts.append({name: np.array(a) for name, a in rows.items()})
            return
        if self.stride == 1:  # the first overflow: the rows kept so far go into buckets
            kept = self._whole()
            self._parts = []
            self.stride = 2
            if kept:
                self._row0 = {name: a[:1] for name, a in kept.items()}
                if kept["t"].shape[0] > 1:
                    self._to_buckets({name: a[1:] for name, a in kept.items()}, 1)
        if k0 == 0:  # a first chunk longer than the capacity
            self._row0 = {name: np.array(a[:1]) for name, a in rows.items()}
            rows, k0 = {name: a[1:] for name, a in rows.items()}, 1
        if next(iter(rows.values())).shape[0]:
            self._to_buckets(rows, k0)

    def _whole(self) -> dict[str, NDArray[Any]]:
        if len(self._parts) > 1:
            self._parts = [{name: np.concatenate([p[name] for p in self._parts]) for name in self._parts[0]}]
        return self._parts[0] if self._parts else {}

    def arrays(self) -> dict[str, NDArray[Any]]:
        """The rows to draw.

        Returns
        -------
        dict of str to ndarray
            Every row offered (stride 1); or row 0, then each bucket's low row and its
            high row: lines at their smallest and largest values, a band's centre at
            its smallest (largest) value with the spread that puts its lower (upper)
            edge at the bucket's lowest (highest) edge.
        """
        if self.stride == 1:
            return self._whole()
        nb = next(iter(self._lo.values())).shape[0]
        out: dict[str, NDArray[Any]] = {}
        for name, first in self._row0.items():
            lo, hi = self._lo[name], self._hi[name]
            both = np.empty((2 * nb,) + lo.shape[1:])
            both[0::2], both[1::2] = lo, hi
            out[name] = np.concatenate([np.asarray(first, dtype=np.float64), both])
        for centre, (name, variance) in self.bands.items():
            sd = np.empty((2 * nb,) + self._lo[centre].shape[1:])
            sd[0::2] = (self._lo[centre] - self._lo["edge:" + centre]) / 2.0
            sd[1::2] = (self._hi["edge:" + centre] - self._hi[centre]) / 2.0
            spread = sd * sd if variance else sd
            out[name] = np.concatenate([np.asarray(self._row0[name], dtype=np.float64), spread])
        return out

    def note(self) -> str:
        """What the figure's title adds: nothing when every row was kept, else how
        the rows were drawn.

        Returns
        -------
        str
            ``""``, or e.g. ``" (min and max of every 1024 of 5000000 samples)"``.
        """
        if self.stride == 1:
            return ""
        return f" (min and max of every {self.stride} of {self.seen} samples)"


# ---------------------------------------------------------------------------------------
# Inputs


def _generator_arguments(spec: InputSpec) -> dict[str, Any]:
    """The spec's generator arguments with the defaults filled in, checked as
    ``spec.generate`` checks them (by calling it for no samples)."""
    make = GENERATORS[spec.kind]
    make(0, **spec.params)
    bound = inspect.signature(make).bind(0, **spec.params)
    bound.apply_defaults()
    args = dict(bound.arguments)
    del args["steps"]
    return args


def _sine_chunks(steps: int, rows: int, amplitude: float, omega: float, phase: float,
                 offset: float) -> Iterator[NDArray[np.float64]]:
    for k0 in range(0, steps, rows):
        k = np.arange(k0, min(steps, k0 + rows))
        yield offset + amplitude * np.sin(omega * k + phase)


def _square_plus_sine_chunks(steps: int, rows: int, u_min: float, u_max: float, square_amplitude: float,
                             square_period: int, sine_period: float) -> Iterator[NDArray[np.float64]]:
    offset = 0.5 * (u_max + u_min)
    sine_amplitude = 0.5 * (u_max - u_min) - square_amplitude
    period = int(square_period)
    for k0 in range(0, steps, rows):
        k = np.arange(k0, min(steps, k0 + rows))
        square = np.where((k % period) < period // 2, 1.0, -1.0)
        yield offset + square_amplitude * square + sine_amplitude * np.sin(2.0 * np.pi * k / sine_period)


def _random_steps_chunks(steps: int, rows: int, u_min: float, u_max: float, min_hold: int, max_hold: int,
                         seed: int) -> Iterator[NDArray[np.float64]]:
    # the loop of inputs.random_steps, with the level being held carried across chunks
    rng = np.random.default_rng(int(seed))
    level, left = 0.0, 0
    for k0 in range(0, steps, rows):
        u = np.empty(min(steps, k0 + rows) - k0)
        i = 0
        while i < u.shape[0]:
            if left == 0:
                left = int(rng.integers(int(min_hold), int(max_hold) + 1))
                level = rng.uniform(u_min, u_max)
            take = min(left, u.shape[0] - i)
            u[i:i + take] = level
            i += take
            left -= take
        yield u


def _random_binary_chunks(steps: int, rows: int, u_min: float, u_max: float, min_hold: int, max_hold: int,
                          seed: int) -> Iterator[NDArray[np.float64]]:
    for u in _random_steps_chunks(steps, rows, u_min, u_max, min_hold, max_hold, seed):
        yield np.where(u >= 0.5 * (u_min + u_max), float(u_max), float(u_min))


# Each generator of sandlash.inputs, a chunk at a time: the same values as
# GENERATORS[kind](steps, ...) (tests/test_stream.py checks every kind).
_CHUNKED: dict[str, Callable[..., Iterator[NDArray[np.float64]]]] = {
    "sine": _sine_chunks, "square-plus-sine": _square_plus_sine_chunks,
    "random-steps": _random_steps_chunks, "random-binary": _random_binary_chunks,
}


def input_chunks(spec: InputSpec, steps: int, chunk_rows: int = io.CHUNK_ROWS) -> Iterator[NDArray[np.float64]]:
    """An input generator's samples, a chunk at a time.

    Parameters
    ----------
    spec : InputSpec
        The generator and its parameters (checked as :meth:`InputSpec.generate` checks
        them, with its messages).
    steps : int
        The number of samples N.
    chunk_rows : int, default CHUNK_ROWS
        Samples per chunk (the last may be shorter).

    Yields
    ------
    ndarray, (m,)
        Consecutive pieces of ``spec.generate(steps)``, the same values.
    """
    args = _generator_arguments(spec)
    if spec.kind not in _CHUNKED:  # a generator without a chunked form: generated whole
        u = spec.generate(steps)
        for k0 in range(0, steps, chunk_rows):
            yield u[k0:k0 + chunk_rows]
        return
    yield from _CHUNKED[spec.kind](int(steps), int(chunk_rows), **args)


def u_chunks(path: PathLike, chunk_rows: int = io.CHUNK_ROWS) -> Iterator[NDArray[np.float64]]:
    """The column ``u`` of a CSV file, a chunk at a time, checked as
    :func:`sandlash.io.read_u` checks it.

    Parameters
    ----------
    path : str or os.PathLike
        The CSV file.
    chunk_rows : int, default CHUNK_ROWS
        Rows per chunk.

    Yields
    ------
    ndarray, (m,)
        Consecutive pieces of the column.
    """
    for chunk in io.read_column_chunks(path, lambda table: io.u_columns(table, path), chunk_rows):
        yield chunk.columns["u"]


def read_u(path: PathLike, chunk_rows: int = io.CHUNK_ROWS) -> NDArray[np.float64]:
    """:func:`sandlash.io.read_u` in the memory of the result (8 bytes per row) instead
    of the whole file's text.

    Parameters
    ----------
    path : str or os.PathLike
        The CSV file.
    chunk_rows : int, default CHUNK_ROWS
        Rows read at a time.

    Returns
    -------
    ndarray, (N,)
        The column ``u``, equal to :func:`sandlash.io.read_u`'s.
    """
    return np.concatenate(list(u_chunks(path, chunk_rows)))


def u_file(path: PathLike, chunk_rows: int = io.CHUNK_ROWS) -> tuple[int, Iterable[NDArray[np.float64]]]:
    """The column ``u`` of a CSV file as :func:`simulate_file` takes it: its length
    first (the noise draw depends on it), then the column in chunks.

    A regular file is read twice, in chunks: once to check every row and count them
    (as :func:`sandlash.io.read_u` checks them), once to simulate. Anything else (a
    pipe, ``/dev/stdin``) can be read once only, so its column is held in memory, 8
    bytes a row.

    Parameters
    ----------
    path : str or os.PathLike
        The CSV file.
    chunk_rows : int, default CHUNK_ROWS
        Rows read at a time.

    Returns
    -------
    rows : int
        The number of data rows.
    chunks : iterable of (m,) ndarray
        The column, to be read once.

    Raises
    ------
    sandlash.io.InputError
        As :func:`sandlash.io.read_u`.
    """
    try:
        regular = stat.S_ISREG(os.stat(path).st_mode)
    except OSError:
        regular = True  # u_chunks names the problem
    if not regular:
        u = read_u(path, chunk_rows)
        return u.shape[0], [u]
    rows = sum(piece.shape[0] for piece in u_chunks(path, chunk_rows))
    return rows, u_chunks(path, chunk_rows)


def _finite_input(u: NDArray[np.float64], k0: int) -> NDArray[np.float64]:
    bad = ~np.isfinite(u)
    if bad.any():
        k = int(np.argmax(bad))
        raise ValueError(f"u[{k0 + k}] is {u[k]}, expected a finite number")
    return u


# ---------------------------------------------------------------------------------------
# Noise


class NoiseStream:
    """The noise of :func:`sandlash.simulate`'s one-shot draw for N steps, handed out a
    chunk at a time: ``w = Z_w L_Q'`` (Z_w the first N x n normals of
    ``default_rng(seed)``) and ``r = Z_r L_R'`` (the N x p normals after them).

    Z_w comes from one generator, Z_r from a second one seeded alike and advanced
    past the N x n normals first (drawn and dropped, in pieces). A diagonal factor is
    applied element by element, which is exactly what the one-shot matrix product
    gives (every other term of its sums is a zero); a full factor is applied by the
    same matrix product to blocks of :data:`NOISE_BLOCK` rows that start at multiples
    of it (the last one longer, up to twice as long, rather than short), so that a
    row's product does not depend on the caller's chunk size. (That a row of a long
    product is computed as in a shorter one that starts at a multiple of NOISE_BLOCK
    rows is how BLAS works on this machine, checked by tests/test_stream.py; a record
    of fewer than 2 NOISE_BLOCK rows is drawn in one product, exactly the one-shot one.)

    Parameters
    ----------
    system : SandwichSystem
        Its Q and R are the noise's covariances.
    steps : int
        The number of samples N of the whole record.
    seed : int or numpy.random.SeedSequence
        The seed of ``numpy.random.default_rng``, as given to :func:`sandlash.simulate`
        (``simulate(..., seed=default_rng(s))`` for a SeedSequence s, as the Monte
        Carlo runs of :func:`sandlash.compare.compare` draw theirs).
    block : int, default NOISE_BLOCK
        Rows drawn at a time.
    """

    def __init__(self, system: SandwichSystem, steps: int, seed: Union[int, np.random.SeedSequence],
                 block: int = NOISE_BLOCK) -> None:
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer, np.random.SeedSequence)):
            raise ValueError(f"seed must be an integer or a numpy SeedSequence, got {seed!r}")
        self._n, self._p, self._steps, self._block = system.n, system.p, int(steps), int(block)
        self._LQ = noise_factor(system.Q)
        self._LR = noise_factor(system.R)
        self._gw = np.random.default_rng(seed)
        self._gr = np.random.default_rng(seed)
        left = self._steps * self._n
        while left:
            take = min(left, 1 << 20)
            self._gr.standard_normal(take)
            left -= take
        self._drawn = 0
        self._w = np.zeros((0, self._n))
        self._r = np.zeros((0, self._p))

    @staticmethod
    def _apply(z: NDArray[np.float64], L: NDArray[np.float64]) -> NDArray[np.float64]:
        if np.array_equal(L, np.diag(np.diag(L))):
            return z * np.diag(L) + 0.0  # + 0.0: a zero is +0.0, as the product's sums give it
        return z @ L.T

    def take(self, rows: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The next rows of w and r.

        Parameters
        ----------
        rows : int
            How many (the record's rows not handed out yet at most).

        Returns
        -------
        w : (rows, n) ndarray
            Rows of the process noise.
        r : (rows, p) ndarray
            The same rows of the measurement noise.
        """
        ws, rs = [], []
        while rows > 0:
            if self._w.shape[0] == 0:
                left = self._steps - self._drawn
                # the last block takes the rest too (block to 2 block - 1 rows): no short
                # product, which BLAS may compute another way (a record of fewer than two
                # blocks is one product, the one-shot one)
                m = self._block if left >= 2 * self._block else left
                if m <= 0:
                    raise ValueError(f"NoiseStream: more rows asked for than the {self._steps} drawn for")
                self._w = self._apply(self._gw.standard_normal((m, self._n)), self._LQ)
                self._r = self._apply(self._gr.standard_normal((m, self._p)), self._LR)
                self._drawn += m
            m = min(rows, self._w.shape[0])
            ws.append(self._w[:m])
            rs.append(self._r[:m])
            self._w, self._r = self._w[m:], self._r[m:]
            rows -= m
        w = np.ascontiguousarray(np.concatenate(ws)) if ws else np.zeros((0, self._n))
        r = np.ascontiguousarray(np.concatenate(rs)) if rs else np.zeros((0, self._p))
        return w, r


# ---------------------------------------------------------------------------------------
# Estimate


def _rows_of(est: Estimate, rows: slice) -> dict[str, NDArray[Any]]:
    return {"x": est.x[rows], "P": est.P[rows], "zone": est.zone[rows], "v": est.v[rows],
            "updated": est.updated[rows], "innovation": est.innovation[rows],
            "innovation_cov": est.innovation_cov[rows], "ess": est.ess[rows]}


def _estimate_of(method: str, rows: dict[str, NDArray[Any]]) -> Estimate:
    return Estimate(method=method, x=rows["x"], P=rows["P"], zone=rows["zone"], v=rows["v"], updated=rows["updated"],
                    innovation=rows["innovation"], innovation_cov=rows["innovation_cov"], ess=rows["ess"])


def _concat(parts: Sequence[dict[str, NDArray[Any]]]) -> dict[str, NDArray[Any]]:
    return parts[0] if len(parts) == 1 else {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def _prior_rows(f: StreamingFilter) -> dict[str, NDArray[Any]]:
    """Row 0: the prior, before the first step."""
    return _rows_of(f.current(), slice(None))


def _filter_rows(f: StreamingFilter, u_prev: NDArray[np.float64], y: NDArray[np.float64]) -> dict[str, NDArray[Any]]:
    """The rows of the steps from k to k + m, given u(k .. k+m-1) and y(k+1 .. k+m)."""
    return _rows_of(f.run(u_prev, y), slice(None))


@dataclasses.dataclass(frozen=True)
class EstimateRun:
    """What :func:`estimate_file` did (the command's summary lines are made from it).

    Each parameter is also the field of that name.

    Parameters
    ----------
    steps : int
        The record's rows N.
    updated : int
        The steps whose measurement update was applied.
    rmse_actual, rmse_clean : (n,) ndarray or None
        The RMSE over k = 1 .. N-1 against the record's true and clean states, as
        :func:`sandlash.evaluate.rmse` gives it; None when the record lacks them or
        has a single row.
    plot_stride : int
        How many consecutive rows each pair of drawn points (their min and max) stands
        for: 1 when every row was drawn, 0 without a figure.
    consistency : sandlash.evaluate.Consistency
        The filter's windowed NIS check over the whole record, the same as the one-shot
        ``Estimate.consistency``.
    """

    steps: int
    updated: int
    rmse_actual: Optional[NDArray[np.float64]]
    rmse_clean: Optional[NDArray[np.float64]]
    plot_stride: int
    consistency: Consistency


def estimate_file(system: SandwichSystem, data: PathLike, out: PathLike, method: str = "mkf", *,
                  x0: Optional[ArrayLike] = None, P0: Optional[ArrayLike] = None, plot: Optional[PathLike] = None,
                  title: str = "", chunk_rows: int = io.CHUNK_ROWS, plot_rows: int = PLOT_ROWS,
                  **options: Any) -> EstimateRun:
    """Runs a filter over a CSV record and writes its estimates, a chunk at a time.

    The file written is byte for byte what :func:`sandlash.io.write_estimate` writes
    for :func:`sandlash.estimate` on :func:`sandlash.io.read_data`'s arrays, and the
    record is checked as ``read_data`` checks it, with its messages, chunk by chunk.

    Parameters
    ----------
    system : SandwichSystem
        The model the filter uses.
    data : str or os.PathLike
        The CSV record (``u``, ``y`` or ``y_1 .. y_p``, optionally ``t`` and the true
        and clean states).
    out : str or os.PathLike
        The CSV file of the estimates (:func:`sandlash.io.estimate_columns`); it
        appears only when the whole record was run.
    method : str, default "mkf"
        The filter, as for :func:`sandlash.estimate`.
    x0, P0 : array_like, optional
        The prior, as for :func:`sandlash.estimate`.
    plot : str or os.PathLike, optional
        Also draw :func:`sandlash.plots.estimate_figure` to this PNG (from a
        :class:`PlotBuffer` of ``plot_rows`` rows), before the CSV file is put in
        place.
    title : str, optional
        The figure's title (the decimation is added to it when there is one).
    chunk_rows : int, default CHUNK_ROWS
        Rows read, run and written at a time.
    plot_rows : int, default PLOT_ROWS
        The most rows the figure is drawn from.
    **options
        The particle filters' options (``particles``, ``seed``, ...), as for
        :class:`sandlash.StreamingFilter`.

    Returns
    -------
    EstimateRun
        The number of rows and of updates, the RMSEs and the figure's stride.

    Raises
    ------
    sandlash.io.InputError
        For a fault of the record (no output file is left then).
    ValueError
        For a bad argument or when the filter stops (no output file is left then).
    """
    f = StreamingFilter(system, method, x0=x0, P0=P0, **options)
    n = system.n
    found: dict[str, Any] = {}

    def select(table: Any) -> list[io.ColumnSpec]:
        specs, y_names, has_t, x_names, clean_names = io.data_columns(table, system, data)
        found.update(y=y_names, t=has_t, x=x_names, clean=clean_names)
        return specs

    chunks = io.read_column_chunks(data, select, chunk_rows, check_t=True, dt=system.dt)
    header, _ = io.estimate_columns(_estimate_of(method, _empty_rows(system)), system, np.zeros(0))
    errors = {"x": RunningRmse(n), "clean": RunningRmse(n)}
    buffer = PlotBuffer(plot_rows, {"x": ("var", True)}) if plot is not None else None
    updated = 0
    u_last = 0.0
    steps = 0
    monitor = NisMonitor()
    with io.write_csv_chunks(out, header) as writer:
        for chunk in chunks:
            c = chunk.columns
            k0, m = chunk.start, chunk.rows
            u = c["u"]
            y = np.ascontiguousarray(np.column_stack([c[name] for name in found["y"]]))
            if k0 == 0:
                parts = [_prior_rows(f)]
                if m > 1:
                    parts.append(_filter_rows(f, u[:-1], y[1:]))
                rows = _concat(parts)
            else:
                rows = _filter_rows(f, np.concatenate([[u_last], u[:-1]]), y)
            u_last = float(u[-1])
            est = _estimate_of(method, rows)
            t = c["t"] if found["t"] else np.arange(k0, k0 + m, dtype=np.float64) * system.dt
            _, columns = io.estimate_columns(est, system, t)
            columns[0] = np.arange(k0, k0 + m)
            writer.write(columns)
            updated += int(est.updated.sum())
            monitor.update(nis(est), nis_dof(est))
            truths = {}
            for key in ("x", "clean"):
                if found[key]:
                    truths[key] = np.column_stack([c[name] for name in found[key]])
                    skip = 1 if k0 == 0 else 0
                    errors[key].add(est.x[skip:], truths[key][skip:])
            if buffer is not None:
                buffer.add({"t": t, "x": est.x, "var": np.diagonal(est.P, axis1=1, axis2=2),
                            **{f"truth_{key}": a for key, a in truths.items()}})
            steps = k0 + m
        if buffer is not None and plot is not None:
            from . import plots

            kept = buffer.arrays()
            fig = plots.estimate_figure(kept["t"], _drawn_estimate(method, system, kept), system,
                                        truth=kept.get("truth_x"), clean=kept.get("truth_clean"),
                                        title=title + buffer.note())
            plots.save_figure(fig, plot, clear=True)
    result = {key: (errors[key].rmse() if found[key] and steps > 1 else None) for key in ("x", "clean")}
    return EstimateRun(steps=steps, updated=updated, rmse_actual=result["x"], rmse_clean=result["clean"],
                       plot_stride=buffer.stride if buffer is not None else 0, consistency=monitor.result())


def _drawn_estimate(method: str, system: SandwichSystem, kept: dict[str, NDArray[Any]]) -> Estimate:
    """What :func:`sandlash.plots.estimate_figure` draws (x and the variances, as P's
    diagonal, which gives the one-shot std exactly), the rest empty."""
    N, n, p = kept["x"].shape[0], system.n, system.p
    P = np.zeros((N, n, n))
    P[:, np.arange(n), np.arange(n)] = kept["var"]
    rows = _empty_rows(system, N)
    rows.update(x=kept["x"], P=P)
    return _estimate_of(method, rows)


def _empty_rows(system: SandwichSystem, N: int = 0) -> dict[str, NDArray[Any]]:
    n, p = system.n, system.p
    return {"x": np.zeros((N, n)), "P": np.zeros((N, n, n)), "zone": np.zeros(N, dtype=np.int8), "v": np.zeros(N),
            "updated": np.zeros(N, dtype=bool), "innovation": np.zeros((N, p)), "innovation_cov": np.zeros((N, p, p)),
            "ess": np.zeros(N)}


# ---------------------------------------------------------------------------------------
# Simulate


@dataclasses.dataclass(frozen=True)
class SimulateRun:
    """What :func:`simulate_file` did.

    Parameters
    ----------
    steps : int
        The rows written N.
    """

    steps: int


def simulate_file(system: SandwichSystem, out: PathLike, u: Iterable[NDArray[np.float64]], steps: int, *,
                  seed: int = 0, x0: Optional[ArrayLike] = None, chunk_rows: int = io.CHUNK_ROWS) -> SimulateRun:
    """Simulates a system over an input given in chunks and writes the record, a chunk
    at a time.

    The file written is byte for byte what :func:`sandlash.io.write_trajectory` writes
    for ``sandlash.simulate(system, u, seed=seed, x0=x0)`` on the whole input, whatever
    the chunks: the noise is that one-shot draw (:class:`NoiseStream`) and the
    simulation carries its state and backlash memory from one chunk to the next.

    Parameters
    ----------
    system : SandwichSystem
        The system to simulate.
    out : str or os.PathLike
        The CSV file (:func:`sandlash.io.trajectory_columns`); it appears only when
        the whole record was simulated.
    u : iterable of (m,) arrays
        The input, in consecutive pieces of any lengths (:func:`input_chunks`,
        :func:`u_chunks`), ``steps`` samples in all (more are not read).
    steps : int
        The number of samples N (the noise draw depends on it).
    seed : int, default 0
        The noise seed, as for :func:`sandlash.simulate`.
    x0 : array_like, (n,), optional
        The initial state, as for :func:`sandlash.simulate`.
    chunk_rows : int, default CHUNK_ROWS
        The most rows simulated and written at a time.

    Returns
    -------
    SimulateRun
        The number of rows written.

    Raises
    ------
    ValueError
        When ``u`` holds fewer than ``steps`` samples or a non-finite one (no output
        file is left then), or for a bad argument.
    """
    if isinstance(steps, bool) or int(steps) != steps or steps < 0:
        raise ValueError(f"steps must be an integer >= 0, got {steps!r}")
    steps = int(steps)
    state = SimulationState.start(system, x0)
    noise = NoiseStream(system, steps, seed, block=NOISE_BLOCK)
    header, _ = io.trajectory_columns(simulate_chunk(system, np.zeros(0), *noise.take(0), start=state)[0], system)
    done = 0
    with io.write_csv_chunks(out, header) as writer:
        for piece in _rechunk(u, steps, chunk_rows):
            m = piece.shape[0]
            w, r = noise.take(m)
            _finite_input(piece, done)
            traj, state = simulate_chunk(system, piece, w, r, start=state)
            _, columns = io.trajectory_columns(traj, system)
            columns[0] = np.arange(done, done + m)
            writer.write(columns)
            done += m
        if done < steps:
            raise ValueError(f"the input holds {done} samples, {steps} were to be simulated")
    return SimulateRun(steps=done)


def _rechunk(pieces: Iterable[NDArray[np.float64]], steps: int, rows: int) -> Iterator[NDArray[np.float64]]:
    """The first ``steps`` samples of ``pieces`` in chunks of at most ``rows``."""
    left = steps
    for piece in pieces:
        piece = np.ascontiguousarray(piece, dtype=np.float64)
        for i in range(0, piece.shape[0], rows):
            if left == 0:
                return
            part = piece[i:i + min(rows, left)]
            left -= part.shape[0]
            yield part
        if left == 0:
            return


# ---------------------------------------------------------------------------------------
# Track


@dataclasses.dataclass(frozen=True)
class TrackRun:
    """What :func:`track_file` did (the command's summary lines are made from it).

    Each parameter is also the field of that name.

    Parameters
    ----------
    steps : int
        The record's rows N.
    tracked : tuple of str
        The parameters that were states.
    last : dict of str to float
        The last row's ``t, d1, d1_std, d2, d2_std, gap, gap_std`` (and ``m2,
        m2_std``).
    alarm : int or None
        The first step whose lower bound ``gap - sigmas gap_std`` exceeded the alarm
        width (:func:`sandlash.first_alarm`); None without an alarm or when it never
        did.
    alarm_time : float or None
        The time of that row (the column ``t``, else k dt).
    plot_stride : int
        How many consecutive rows each pair of drawn points (their min and max) stands
        for: 1 when every row was drawn, 0 without a figure.
    """

    steps: int
    tracked: tuple[str, ...]
    last: dict[str, float]
    alarm: Optional[int]
    alarm_time: Optional[float]
    plot_stride: int


_TRACK_FIELDS = ("d1", "d2", "m2", "d1_std", "d2_std", "m2_std", "gap", "gap_std", "theta_cov", "x", "P", "zone", "v",
                 "updated", "innovation", "innovation_cov")


def _track_rows(res: Track) -> dict[str, NDArray[Any]]:
    return {name: getattr(res, name) for name in _TRACK_FIELDS}


def track_file(system: SandwichSystem, data: PathLike, out: PathLike, *, drift: Union[float, Sequence[float]] = DEFAULT_DRIFT,
               track_m2: bool = False, x0: Optional[ArrayLike] = None, P0: Optional[ArrayLike] = None,
               alarm: Optional[float] = None, alarm_sigmas: float = 2.0, plot: Optional[PathLike] = None,
               title: str = "", chunk_rows: int = io.CHUNK_ROWS, plot_rows: int = PLOT_ROWS) -> TrackRun:
    """Tracks the backlash over a CSV record and writes the tracked parameters, a chunk
    at a time.

    The file written is byte for byte what ``sandlash track`` writes from
    :func:`sandlash.track` on :func:`sandlash.io.read_data`'s arrays: ``k, t, d1,
    d1_std, d2, d2_std`` (``m2, m2_std`` with ``track_m2``), ``gap, gap_std``, and with
    ``alarm`` a column ``alarm`` (1 from the first step whose lower bound exceeds the
    width on, which needs no look ahead).

    Parameters
    ----------
    system : SandwichSystem
        The model (its backlash gives the starting values).
    data : str or os.PathLike
        The CSV record (``u``, ``y`` or ``y_1 .. y_p``, optionally ``t``).
    out : str or os.PathLike
        The CSV file written; it appears only when the whole record was run.
    drift : float or sequence, default DEFAULT_DRIFT
        As for :func:`sandlash.track`.
    track_m2 : bool, default False
        As for :func:`sandlash.track`.
    x0, P0 : array_like, optional
        The state prior, as for :func:`sandlash.track`.
    alarm : float, optional
        The alarm width of the gap; None writes no alarm column.
    alarm_sigmas : float, default 2.0
        How many standard deviations below the gap the alarm's bound lies.
    plot : str or os.PathLike, optional
        Also draw :func:`sandlash.plots.track_figure` to this PNG (from a
        :class:`PlotBuffer`); when the record was decimated, the alarm is named in the
        title instead of drawn.
    title : str, optional
        The figure's title.
    chunk_rows : int, default CHUNK_ROWS
        Rows read, run and written at a time.
    plot_rows : int, default PLOT_ROWS
        The most rows the figure is drawn from.

    Returns
    -------
    TrackRun
        The number of rows, what was tracked, the last row, the alarm and the
        figure's stride.

    Raises
    ------
    sandlash.io.InputError
        For a fault of the record (no output file is left then).
    ValueError
        For a bad argument or when the tracker stops (no output file is left then).
    """
    tracker = StreamingTracker(system, drift=drift, track_m2=track_m2, x0=x0, P0=P0)
    found: dict[str, Any] = {}

    def select(table: Any) -> list[io.ColumnSpec]:
        specs, y_names, has_t, _, _ = io.data_columns(table, system, data)
        found.update(y=y_names, t=has_t)
        return [s for s in specs if s.name in ("u", "t", *y_names)]

    chunks = io.read_column_chunks(data, select, chunk_rows, check_t=True, dt=system.dt)
    header = frames.track_header(track_m2, alarm is not None)
    buffer = PlotBuffer(plot_rows, {"gap": ("gap_std", False)}) if plot is not None else None
    first: Optional[int] = None
    first_t: Optional[float] = None
    last: dict[str, float] = {}
    tracked: tuple[str, ...] = ()
    drift_used = np.zeros(3)
    u_last = 0.0
    steps = 0
    with io.write_csv_chunks(out, header) as writer:
        for chunk in chunks:
            c = chunk.columns
            k0, m = chunk.start, chunk.rows
            u = c["u"]
            y = np.ascontiguousarray(np.column_stack([c[name] for name in found["y"]]))
            if k0 == 0:
                prior = tracker.current()
                tracked, drift_used = prior.tracked, prior.drift
                parts = [_track_rows(prior)]
                if m > 1:
                    parts.append(_track_rows(tracker.run(u[:-1], y[1:])))
                rows = _concat(parts)
            else:
                rows = _track_rows(tracker.run(np.concatenate([[u_last], u[:-1]]), y))
            u_last = float(u[-1])
            t = c["t"] if found["t"] else np.arange(k0, k0 + m, dtype=np.float64) * system.dt
            k = np.arange(k0, k0 + m)
            columns: list[NDArray[Any]] = [k, t, rows["d1"], rows["d1_std"], rows["d2"], rows["d2_std"]]
            if track_m2:
                columns += [rows["m2"], rows["m2_std"]]
            columns += [rows["gap"], rows["gap_std"]]
            if alarm is not None:
                if first is None:
                    above = np.flatnonzero(rows["gap"] - alarm_sigmas * rows["gap_std"] > alarm)
                    if above.size:
                        first, first_t = k0 + int(above[0]), float(t[above[0]])
                columns.append(k >= first if first is not None else np.zeros(m, dtype=bool))
            writer.write(columns)
            last = {name: float(rows[name][-1]) for name in ("d1", "d1_std", "d2", "d2_std", "m2", "m2_std", "gap",
                                                             "gap_std")}
            last["t"] = float(t[-1])
            if buffer is not None:
                buffer.add({"t": t, "gap": rows["gap"], "gap_std": rows["gap_std"]})
            steps = k0 + m
        if buffer is not None and plot is not None:
            from . import plots

            kept = buffer.arrays()
            whole = buffer.stride == 1
            res = _drawn_track(system, kept, tracked, drift_used)
            note = buffer.note()
            if first is not None and not whole:
                note += f"; alarm at k = {first} (t = {first_t:g} s)"
            fig = plots.track_figure(res, width=alarm, alarm=first if whole else None, t=kept["t"], title=title + note)
            plots.save_figure(fig, plot, clear=True)
    return TrackRun(steps=steps, tracked=tracked, last=last, alarm=first, alarm_time=first_t,
                    plot_stride=buffer.stride if buffer is not None else 0)


def _drawn_track(system: SandwichSystem, kept: dict[str, NDArray[Any]], tracked: tuple[str, ...],
                 drift: NDArray[np.float64]) -> Track:
    """What :func:`sandlash.plots.track_figure` draws (t, gap, gap_std), the rest zeros."""
    N, n, p = kept["t"].shape[0], system.n, system.p
    z = np.zeros(N)
    return Track(t=kept["t"], d1=z, d2=z, m2=z, d1_std=z, d2_std=z, m2_std=z, gap=kept["gap"], gap_std=kept["gap_std"],
                 theta_cov=np.zeros((N, 3, 3)), x=np.zeros((N, n)), P=np.zeros((N, n, n)), zone=np.zeros(N, dtype=np.int8),
                 v=z, updated=np.zeros(N, dtype=bool), innovation=np.zeros((N, p)), innovation_cov=np.zeros((N, p, p)),
                 tracked=tracked, drift=drift)
