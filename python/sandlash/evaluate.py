"""Accuracy and consistency measures: RMSE per state against the actual and the clean
trajectory, and the normalised estimation error squared (NEES, needs the truth) and
innovation squared (NIS) that tell whether an estimator's P is honest; the windowed
NIS test every :class:`~sandlash.Estimate` carries (:class:`Consistency`, which needs
no truth, computed chunk by chunk by :class:`NisMonitor`); the RMSE and a NaN-mean of
a record given in chunks, equal to the bit to the whole-array figures
(:class:`RunningRmse`, :class:`RunningNanMean`); and the text forms of such figures
(:func:`rmse_table`, :func:`format_sig`)."""

from __future__ import annotations

import dataclasses
import math
from typing import Iterator, Mapping, Optional, Protocol, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["rmse", "rmse_table", "nees", "nis", "nis_dof", "Consistency", "NisMonitor", "consistency", "RunningRmse",
           "RunningNanMean", "format_sig"]


class _States(Protocol):
    """What :func:`nees` reads of an estimate (an ``Estimate``, a ``Track``, ...)."""

    @property
    def x(self) -> NDArray[np.float64]: ...
    @property
    def P(self) -> NDArray[np.float64]: ...


class _Innovations(Protocol):
    """What :func:`nis` reads of an estimate."""

    @property
    def updated(self) -> NDArray[np.bool_]: ...
    @property
    def innovation(self) -> NDArray[np.float64]: ...
    @property
    def innovation_cov(self) -> NDArray[np.float64]: ...


def rmse(estimate: ArrayLike, reference: ArrayLike, skip: int = 0) -> NDArray[np.float64]:
    """Root-mean-square error per column over the rows from ``skip`` on.

    Parameters
    ----------
    estimate, reference : (N, n) arrays
        The estimates and what they are measured against.
    skip : int
        Leading rows to leave out (e.g. 1 to leave out the prior at k = 0).

    Returns
    -------
    (n,) array
        The RMSE of each column.
    """
    e = np.asarray(estimate, dtype=float)[skip:] - np.asarray(reference, dtype=float)[skip:]
    if e.shape[0] == 0:
        raise ValueError("no rows left to average")
    return np.sqrt(np.mean(e * e, axis=0))


def rmse_table(rows: Mapping[str, NDArray[np.float64]], state_names: Sequence[str], title: str = "") -> str:
    """A plain-text table of RMSEs: one row per method, one column per state, 5
    decimals.

    Parameters
    ----------
    rows : dict of str to (n,) array
        The RMSE per state, by method name.
    state_names : sequence of str
        The column headings.
    title : str, optional
        A line above the table.

    Returns
    -------
    str
        The lines of the table joined by newlines (no trailing newline): the title if
        given, a heading ``method`` plus the state names, a rule of dashes, then one
        line per entry of ``rows`` in its order.
    """
    width = max(10, *(len(s) + 2 for s in state_names))
    head = f"{'method':<8}" + "".join(f"{s:>{width}}" for s in state_names)
    lines = [title] if title else []
    lines += [head, "-" * len(head)]
    for name, values in rows.items():
        lines.append(f"{name:<8}" + "".join(f"{v:>{width}.5f}" for v in values))
    return "\n".join(lines)


def nees(estimate: _States, truth: ArrayLike) -> NDArray[np.float64]:
    """Normalised estimation error squared per step, e(k)' P(k)^-1 e(k) with
    e = x̂ - x. For an honest estimator its mean is n (the number of states).

    Parameters
    ----------
    estimate : Estimate
        Anything with ``x`` (N, n) and ``P`` (N, n, n): an :class:`~sandlash.Estimate`,
        a smoothed estimate, a :class:`~sandlash.Track`.
    truth : array_like, (N, n)
        The states that produced the data (a trajectory's ``x`` or ``x_clean``), of the
        estimate's shape.

    Returns
    -------
    (N,) ndarray
        e(k)' P(k)^-1 e(k) for each step k; NaN where P(k) is singular.

    Raises
    ------
    ValueError
        When ``truth`` and the estimate's ``x`` differ in shape.
    """
    x = np.asarray(estimate.x, dtype=float)
    truth = np.asarray(truth, dtype=float)
    if truth.shape != x.shape:
        raise ValueError(f"truth has shape {truth.shape}, the estimate {x.shape}")
    return _quadratic_forms(np.asarray(estimate.P, dtype=float), x - truth)


def _quadratic_forms(M: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
    """v(k)' M(k)^-1 v(k) per row, NaN where M(k) is singular: one batched solve, and
    where a row is singular, the same batched solve of the others (so that a row's
    value, computed the same way whatever the other rows hold, is the same in a chunk
    of a record as in the whole record)."""
    out = np.full(v.shape[0], np.nan)
    try:
        out[:] = np.einsum("ki,ki->k", v, np.linalg.solve(M, v[..., None])[..., 0])
        return out
    except np.linalg.LinAlgError:
        pass
    ok = np.zeros(v.shape[0], dtype=bool)
    for k in range(v.shape[0]):
        try:
            np.linalg.solve(M[k], v[k])
            ok[k] = True
        except np.linalg.LinAlgError:
            pass
    out[ok] = np.einsum("ki,ki->k", v[ok], np.linalg.solve(M[ok], v[ok][..., None])[..., 0])
    return out


def nis(estimate: _Innovations) -> NDArray[np.float64]:
    """Normalised innovation squared per step, nu(k)' S(k)^-1 nu(k), over the observed
    components. For an honest estimator its mean is the number of components used
    (p when nothing is missing). NaN where no update was applied.

    Parameters
    ----------
    estimate : Estimate
        With its innovations and their covariances.

    Returns
    -------
    (N,) ndarray
        nu(k)' S(k)^-1 nu(k) over the components observed at k; NaN at the steps with
        no update (row 0 among them) and where no component was observed.
    """
    return _nis(np.asarray(estimate.updated, dtype=bool), np.asarray(estimate.innovation, dtype=float),
                np.asarray(estimate.innovation_cov, dtype=float))


def nis_dof(estimate: _Innovations) -> NDArray[np.int64]:
    """The number of innovation components :func:`nis` uses at each step: the
    chi-square degrees of freedom of an honest filter's NIS.

    Parameters
    ----------
    estimate : Estimate
        With its innovations.

    Returns
    -------
    (N,) ndarray of int
        The components observed at k where the update was applied, else 0.
    """
    nu = np.asarray(estimate.innovation, dtype=float)
    return np.where(np.asarray(estimate.updated, dtype=bool), np.sum(~np.isnan(nu), axis=1), 0).astype(np.int64)


def _nis(updated: NDArray[np.bool_], nu: NDArray[np.float64], S: NDArray[np.float64]) -> NDArray[np.float64]:
    """nu' S^-1 nu per row over the observed components (NaN where none or not updated):
    one batched solve for the rows with every component observed, a loop for the rest."""
    out = np.full(nu.shape[0], np.nan)
    obs = ~np.isnan(nu)
    full = np.flatnonzero(updated & obs.all(axis=1))
    if full.size:
        out[full] = _quadratic_forms(S[full], nu[full])
    for k in np.flatnonzero(updated & obs.any(axis=1) & ~obs.all(axis=1)):
        o = obs[k]
        out[k] = _solve_quad(S[k][np.ix_(o, o)], nu[k, o])
    return out


def _solve_quad(S: NDArray[np.float64], v: NDArray[np.float64]) -> float:
    try:
        return float(v @ np.linalg.solve(S, v))
    except np.linalg.LinAlgError:
        return math.nan


#: The two-sided level of each window's chi-square interval in :class:`Consistency`.
NIS_LEVEL = 0.99
#: A verdict of over- or underconfidence needs the count of windows outside that side
#: of their interval to be this improbable for an honest filter (binomial tail).
NIS_ALARM = 1e-3


@dataclasses.dataclass(frozen=True)
class Consistency:
    """A filter's check of its own honesty, from its innovations alone (no truth).

    An honest filter's normalised innovations squared, NIS(k) = nu(k)' S(k)^-1 nu(k),
    are independent chi-square variables with p(k) degrees of freedom (the observed
    components). The updates are cut into consecutive windows of ``window`` updates;
    each window's sum is compared with the central ``level`` interval of its
    chi-square distribution. For an honest filter a window falls above (or below) its
    interval with probability (1 - level) / 2, so the number that do is binomial; a
    count whose binomial tail probability is below :data:`NIS_ALARM` is the verdict
    "overconfident" (P too small: the reported std understates the error) or
    "underconfident" (P too large). ``ratio`` = mean NIS / mean p is the whole record's
    inflation: about 1 for an honest filter, and its square root is roughly the factor
    by which the reported innovation std is too small.

    Parameters
    ----------
    verdict : {"consistent", "overconfident", "underconfident", "too short"}
        The outcome; "too short" when fewer than ``2 * MIN_WINDOW`` updates were
        made (nothing is claimed).
    updates : int
        Updates with a finite NIS that the check used.
    ratio : float
        Mean NIS over mean degrees of freedom, over all those updates (NaN if none).
    window : int
        Updates per window (0 when too short).
    windows : int
        Complete windows tested.
    high, low : int
        Windows above and below their chi-square interval.
    p_high, p_low : float
        The binomial tail probabilities of counts at least ``high`` and ``low`` for an
        honest filter (1.0 when the count is 0).
    worst_step : int
        The last time step of the window with the largest NIS sum over its degrees of
        freedom (-1 when no window was complete).
    worst_ratio : float
        That window's NIS sum over its degrees of freedom (NaN when none).
    level : float
        The two-sided level of each window's interval, :data:`NIS_LEVEL`.
    """

    verdict: str
    updates: int
    ratio: float
    window: int
    windows: int
    high: int
    low: int
    p_high: float
    p_low: float
    worst_step: int
    worst_ratio: float
    level: float = NIS_LEVEL

    @property
    def ok(self) -> bool:
        """False when the check found the filter over- or underconfident."""
        return self.verdict in ("consistent", "too short")

    def message(self) -> str:
        """The verdict as one line of text, with the figures behind it.

        Returns
        -------
        str
            E.g. ``overconfident: 37 of 200 windows of 100 updates have their NIS above
            the 99 % chi-square interval (about 1 expected); mean NIS / p = 25.7``.
        """
        if self.verdict == "too short":
            return f"too short: {self.updates} updates, the windowed NIS check needs {2 * MIN_WINDOW}"
        expected = self.windows * (1.0 - self.level) / 2.0
        head = (f"{self.verdict}: {self.high} of {self.windows} windows of {self.window} updates have their NIS "
                f"above and {self.low} below the {100 * self.level:g} % chi-square interval "
                f"(about {format_sig(expected, 2)} expected each way); mean NIS / p = {format_sig(self.ratio, 3)}")
        if self.verdict == "overconfident":
            head += (f", so the reported std is about {format_sig(math.sqrt(self.ratio), 2)} times too small"
                     f" (worst window ending at step {self.worst_step}: {format_sig(self.worst_ratio, 3)})")
        return head


#: The fewest updates a window holds; a record gets windows of
#: ``min(MAX_WINDOW, max(MIN_WINDOW, updates // 10))`` updates.
MIN_WINDOW = 10
MAX_WINDOW = 100


class NisMonitor:
    """The windowed NIS test of :class:`Consistency`, fed step by step or chunk by
    chunk (the streaming pipelines), giving the same result as one call of
    :func:`consistency` on the whole record.

    Parameters
    ----------
    window : int, optional
        Updates per window. Default: as :func:`consistency` picks it for the whole
        record, ``min(MAX_WINDOW, max(MIN_WINDOW, updates // 10))``; to know it, the
        monitor holds at most the first ``10 * MAX_WINDOW`` updates.
    """

    def __init__(self, window: Optional[int] = None) -> None:
        w = MAX_WINDOW if window is None else window
        if isinstance(w, bool) or int(w) != w or w < 1:
            raise ValueError(f"window must be an integer >= 1, got {window!r}")
        self._window = int(w)
        # window None: the first 10 * MAX_WINDOW updates are held (bounded) until the
        # record is known to be long enough for MAX_WINDOW; a shorter one gets the
        # window consistency() picks for it
        self._pending: Optional[list[tuple[float, int, int]]] = [] if window is None else None
        self._updates = 0
        self._nis_total = 0.0
        self._dof_total = 0
        self._in_window = 0
        self._nis_window = 0.0
        self._dof_window = 0
        # the complete windows so far: how many, above and below their interval, the
        # worst (its last step, NIS sum / dof); the interval of each dof sum, cached
        self._windows = self._high = self._low = 0
        self._worst: Optional[tuple[int, float]] = None
        self._bounds: dict[int, tuple[float, float]] = {}
        self._step = 0

    def update(self, nis_values: ArrayLike, dof: ArrayLike) -> None:
        """Add the next steps.

        Parameters
        ----------
        nis_values : (M,) array_like
            NIS of each step (NaN where no update: skipped).
        dof : (M,) array_like of int
            Its degrees of freedom (:func:`nis_dof`).
        """
        values = np.asarray(nis_values, dtype=float).reshape(-1)
        dofs = np.asarray(dof).reshape(-1)
        if values.shape != dofs.shape:
            raise ValueError(f"nis_values has {values.size} steps, dof {dofs.size}")
        use = np.flatnonzero(np.isfinite(values) & (dofs > 0))
        base = self._step
        self._step += values.size
        i = 0
        while self._pending is not None and i < use.size:  # the first updates, one by one
            self._add(float(values[use[i]]), int(dofs[use[i]]), base + int(use[i]))
            i += 1
        if i < use.size:
            self._add_many(values[use[i:]], dofs[use[i:]].astype(np.int64), base + use[i:])

    def _add_many(self, v: NDArray[np.float64], d: NDArray[np.int64], steps: NDArray[np.int64]) -> None:
        """:meth:`_add` of each value in turn, in array operations: the sums are
        accumulated in the same order (``np.cumsum`` adds one value at a time), so the
        doubles are those of the loop."""
        self._updates += v.size
        self._nis_total = float(np.cumsum(np.concatenate([[self._nis_total], v]))[-1])
        self._dof_total += int(d.sum())
        w = self._window
        need = w - self._in_window  # the values that complete the open window
        if v.size < need:
            self._nis_window = float(np.cumsum(np.concatenate([[self._nis_window], v]))[-1])
            self._dof_window += int(d.sum())
            self._in_window += v.size
            return
        first = float(np.cumsum(np.concatenate([[self._nis_window], v[:need]]))[-1])
        full = (v.size - need) // w
        rest = need + full * w
        blocks = v[need:rest].reshape(full, w)
        totals = np.concatenate([[first], np.cumsum(blocks, axis=1)[:, -1] if full else np.zeros(0)])
        dof_sums = np.concatenate([[self._dof_window + int(d[:need].sum())], d[need:rest].reshape(full, w).sum(axis=1)])
        ends = steps[need - 1:rest:w]
        for dof in np.unique(dof_sums).tolist():
            self._close_bounds(int(dof))
        low = np.array([self._bounds[int(k)][0] for k in dof_sums.tolist()])
        high = np.array([self._bounds[int(k)][1] for k in dof_sums.tolist()])
        self._windows += totals.size
        self._high += int(np.count_nonzero(totals > high))
        self._low += int(np.count_nonzero(totals < low))
        ratio = totals / dof_sums
        j = int(np.argmax(ratio))  # the first of the largest, as the loop's strict '>' keeps it
        if self._worst is None or ratio[j] > self._worst[1]:
            self._worst = (int(ends[j]), float(ratio[j]))
        tail_v, tail_d = v[rest:], d[rest:]
        self._nis_window = float(np.cumsum(tail_v)[-1]) if tail_v.size else 0.0
        self._dof_window = int(tail_d.sum())
        self._in_window = int(tail_v.size)

    def _close_bounds(self, dof: int) -> None:
        """Caches the NIS interval of a window's dof sum."""
        if dof not in self._bounds:
            from scipy import stats

            tail = (1.0 - NIS_LEVEL) / 2.0
            self._bounds[dof] = (float(stats.chi2.ppf(tail, dof)), float(stats.chi2.ppf(1.0 - tail, dof)))

    def _add(self, v: float, d: int, step: int) -> None:
        if self._pending is not None:
            self._pending.append((v, d, step))
            if len(self._pending) < 10 * MAX_WINDOW:
                return
            held, self._pending = self._pending, None
            for item in held:
                self._add(*item)
            return
        self._updates += 1
        self._nis_total += v
        self._dof_total += d
        self._nis_window += v
        self._dof_window += d
        self._in_window += 1
        if self._in_window == self._window:
            self._close(step)

    def _close(self, step: int) -> None:
        """Tests the window just completed (ending at ``step``) and forgets its values."""
        total, dof = self._nis_window, self._dof_window
        self._close_bounds(dof)
        low, high = self._bounds[dof]
        self._windows += 1
        self._high += total > high
        self._low += total < low
        if self._worst is None or total / dof > self._worst[1]:
            self._worst = (step, total / dof)
        self._in_window, self._nis_window, self._dof_window = 0, 0.0, 0

    def result(self) -> Consistency:
        """The test on everything added so far.

        Returns
        -------
        Consistency
            The verdict and its figures.
        """
        from scipy import stats

        if self._pending is not None:
            # a record of fewer than 10 * MAX_WINDOW updates: the window its length gives
            short = NisMonitor(min(MAX_WINDOW, max(MIN_WINDOW, len(self._pending) // 10)))
            for item in self._pending:
                short._add(*item)
            return short.result()
        ratio = self._nis_total / self._dof_total if self._dof_total else math.nan
        if self._updates < 2 * MIN_WINDOW or self._worst is None:
            return Consistency("too short", self._updates, ratio, 0, 0, 0, 0, 1.0, 1.0, -1, math.nan)
        tail = (1.0 - NIS_LEVEL) / 2.0
        m, high, low = self._windows, int(self._high), int(self._low)
        p_high = float(stats.binom.sf(high - 1, m, tail)) if high else 1.0
        p_low = float(stats.binom.sf(low - 1, m, tail)) if low else 1.0
        if p_high < NIS_ALARM and p_high <= p_low:
            verdict = "overconfident"
        elif p_low < NIS_ALARM:
            verdict = "underconfident"
        else:
            verdict = "consistent"
        return Consistency(verdict, self._updates, ratio, self._window, m, high, low, p_high, p_low,
                           self._worst[0], self._worst[1])


def consistency(estimate: _Innovations, window: Optional[int] = None) -> Consistency:
    """The windowed NIS test of an estimate (see :class:`Consistency`).

    Parameters
    ----------
    estimate : Estimate
        With its innovations and their covariances.
    window : int, optional
        Updates per window; default ``min(MAX_WINDOW, max(MIN_WINDOW, updates // 10))``.

    Returns
    -------
    Consistency
        The verdict and its figures.
    """
    monitor = NisMonitor(window)
    monitor.update(nis(estimate), nis_dof(estimate))
    return monitor.result()


class RunningRmse:
    """:func:`rmse` of rows given a chunk at a time, equal to the bit to ``rmse`` of
    all the rows in one array.

    ``rmse`` averages with ``np.mean(e * e, axis=0)``, which, for an array of at least
    two columns, adds the rows one after another into a row of sums (numpy sums
    pairwise only along the contiguous axis); :meth:`add` adds each chunk's rows in
    the same order onto the sums so far, so where the chunks are cut changes nothing.

    Parameters
    ----------
    n : int >= 2
        The number of columns (the states; a sandwich system has at least two). A
        single column is summed pairwise by numpy, not row after row, and is refused.
    """

    def __init__(self, n: int) -> None:
        if isinstance(n, bool) or int(n) != n or n < 2:
            raise ValueError(f"n must be an integer >= 2 (numpy sums a single column pairwise), got {n!r}")
        self.sum = np.zeros(int(n))
        self.rows = 0

    def add(self, estimate: ArrayLike, reference: ArrayLike) -> None:
        """Adds the squared errors of the next rows.

        Parameters
        ----------
        estimate, reference : (m, n) array_like
            The rows' estimates and what they are measured against (m may be 0).
        """
        e = np.asarray(estimate, dtype=float) - np.asarray(reference, dtype=float)
        if e.ndim != 2 or e.shape[1] != self.sum.shape[0]:
            raise ValueError(f"expected rows of {self.sum.shape[0]} columns, got shape {e.shape}")
        if e.shape[0]:
            self.sum = np.cumsum(np.vstack([self.sum[None, :], e * e]), axis=0)[-1]
            self.rows += e.shape[0]

    def rmse(self) -> NDArray[np.float64]:
        """The RMSE of every row added so far.

        Returns
        -------
        (n,) ndarray
            Per column, the square root of the mean squared error, as :func:`rmse`
            gives it for the same rows.
        """
        if self.rows == 0:
            raise ValueError("no rows left to average")
        return np.sqrt(self.sum / self.rows)


# numpy's pairwise summation (pairwise_sum in its loops_utils): a run of at most
# _PAIRWISE_BLOCK values is summed in 8 interleaved accumulators (then combined as
# ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7)), the rest added one by one), a
# longer one is split at half its length rounded down to a multiple of 8.
_PAIRWISE_BLOCK = 128
_LANES = 8


def _pairwise_leaves(n: int) -> Iterator[tuple[int, int]]:
    """The runs numpy's pairwise sum of n values adds directly, in order: (length, how
    many pending sums are combined after it, because it ends that many subtrees)."""
    stack = [(n, 0)]
    while stack:
        m, ends = stack.pop()
        if m <= _PAIRWISE_BLOCK:
            yield m, ends
            continue
        half = m // 2
        half -= half % _LANES
        stack.append((m - half, ends + 1))  # the right half ends its parent
        stack.append((half, 0))


def _leaf_sums(values: NDArray[np.float64], lengths: NDArray[np.intp]) -> NDArray[np.float64]:
    """numpy's sum of each run of ``values`` of the given lengths (each at most
    _PAIRWISE_BLOCK), all runs at once: every run is laid out in _PAIRWISE_BLOCK / 8
    rows of 8 accumulator slots and 7 tail slots, padded with zeros, which change no
    sum."""
    k = lengths.shape[0]
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.intp)
    lanes = lengths - lengths % _LANES
    padded = np.append(values, 0.0)  # the slot every padding index points at
    zero = values.shape[0]
    j = np.arange(_PAIRWISE_BLOCK)
    body = np.where(j[None, :] < lanes[:, None], starts[:, None] + j[None, :], zero)
    r = padded[body].reshape(k, _PAIRWISE_BLOCK // _LANES, _LANES)
    acc = r[:, 0, :].copy()
    for row in range(1, _PAIRWISE_BLOCK // _LANES):
        acc += r[:, row, :]
    res = ((acc[:, 0] + acc[:, 1]) + (acc[:, 2] + acc[:, 3])) + ((acc[:, 4] + acc[:, 5]) + (acc[:, 6] + acc[:, 7]))
    t = np.arange(_LANES - 1)
    tail = np.where(t[None, :] < (lengths - lanes)[:, None], (starts + lanes)[:, None] + t[None, :], zero)
    for i in range(_LANES - 1):
        res = res + padded[tail[:, i]]
    return res


class RunningNanMean:
    """``np.nanmean`` of ``count`` values given a chunk at a time, equal to the bit to
    ``np.nanmean`` of all of them in one array.

    ``np.nanmean`` replaces NaN by 0, sums with numpy's pairwise summation and divides
    by the number of values that are not NaN. The pairwise tree depends on the count
    alone, so, the count known in advance, the sum is built as the values arrive:
    each run of at most 128 values that numpy adds directly is summed as soon as it is
    complete (fewer than 128 values are held), and the partial sums are combined as
    the tree combines them (a stack of at most log2(count) of them). Where the chunks
    are cut changes nothing. (tests/test_compare_stream.py checks the equality with
    ``np.nanmean`` on the numpy installed.)

    Parameters
    ----------
    count : int >= 0
        How many values will be given in all.
    """

    def __init__(self, count: int) -> None:
        if isinstance(count, bool) or int(count) != count or count < 0:
            raise ValueError(f"count must be an integer >= 0, got {count!r}")
        self.count = int(count)
        self.given = 0
        self.finite = 0  # the values that are not NaN
        self._leaves = _pairwise_leaves(self.count) if self.count else iter(())
        self._next: Optional[tuple[int, int]] = None
        self._held = np.zeros(0)
        self._stack: list[float] = []

    def add(self, values: ArrayLike) -> None:
        """Adds the next values.

        Parameters
        ----------
        values : (m,) array_like
            The next m values, NaN for a missing one (no more than ``count`` in all).
        """
        v = np.asarray(values, dtype=float).reshape(-1)
        if self.given + v.shape[0] > self.count:
            raise ValueError(f"more than the {self.count} values announced")
        self.given += v.shape[0]
        nan = np.isnan(v)
        self.finite += int(v.shape[0] - np.count_nonzero(nan))
        v = np.where(nan, 0.0, v)
        held = np.concatenate([self._held, v]) if self._held.shape[0] else v
        lengths: list[int] = []
        ends: list[int] = []
        used = 0
        while True:
            if self._next is None:
                self._next = next(self._leaves, None)
                if self._next is None:
                    break
            length, end = self._next
            if used + length > held.shape[0]:
                break
            lengths.append(length)
            ends.append(end)
            used += length
            self._next = None
        if lengths:
            sums = _leaf_sums(held[:used], np.array(lengths, dtype=np.intp)).tolist()
            stack = self._stack
            for s, end in zip(sums, ends):
                stack.append(s)
                for _ in range(end):
                    right = stack.pop()
                    stack.append(stack.pop() + right)
        self._held = held[used:].copy()

    def mean(self) -> float:
        """The mean of the values that are not NaN.

        Returns
        -------
        float
            ``np.nanmean`` of all ``count`` values; NaN when every one was NaN (or
            there were none), without numpy's warning.

        Raises
        ------
        ValueError
            When fewer than ``count`` values were given.
        """
        if self.given != self.count:
            raise ValueError(f"{self.given} values given of the {self.count} announced")
        if self.finite == 0:
            return math.nan
        total = 0.0 + self._stack[0]  # numpy's sum starts from its identity, 0.0
        return total / self.finite


def format_sig(x: float, digits: int = 4) -> str:
    """A number as text with ``digits`` significant digits, as the tables of sandlash
    write them: fixed point for 1e-4 <= |x| < 1e6 (``0.004086``, ``12.35``; a number
    of more than ``digits`` integer digits is written whole, ``123457``), else exponent
    form (``5.289e-06``); ``0`` for zero, ``n/a`` for NaN, ``inf``/``-inf``.

    Parameters
    ----------
    x : float
        The number.
    digits : int, default 4
        Significant digits, >= 1.

    Returns
    -------
    str
        The number's text, as the rules above write it.
    """
    if isinstance(digits, bool) or int(digits) != digits or digits < 1:
        raise ValueError(f"digits must be an integer >= 1, got {digits!r}")
    digits = int(digits)
    x = float(x)
    if not math.isfinite(x):
        return "n/a" if math.isnan(x) else str(x)
    if x == 0:
        return "0"
    if 1e-4 <= abs(x) < 1e6:
        decimals = max(0, digits - 1 - int(math.floor(math.log10(abs(x)))))
        s = f"{x:.{decimals}f}"
        # rounding may carry into one more digit (0.099996 -> 0.1000): keep `digits` significant
        if len(s.replace("-", "").replace(".", "").lstrip("0")) > digits and decimals > 0:
            s = f"{x:.{decimals - 1}f}"
        return s
    return f"{x:.{digits - 1}e}"
