"""Accuracy and consistency measures: RMSE per state against the actual and the clean
trajectory, and the normalised estimation error squared (NEES, needs the truth) and
innovation squared (NIS) that tell whether an estimator's P is honest; and the text
forms of such figures (:func:`rmse_table`, :func:`format_sig`)."""

from __future__ import annotations

import math
from typing import Mapping, Protocol, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["rmse", "rmse_table", "nees", "nis", "format_sig"]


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
    e = x - truth
    out = np.full(x.shape[0], np.nan)
    P = np.asarray(estimate.P, dtype=float)
    try:
        out[:] = np.einsum("ki,ki->k", e, np.linalg.solve(P, e[..., None])[..., 0])
    except np.linalg.LinAlgError:
        for k in range(x.shape[0]):
            try:
                out[k] = e[k] @ np.linalg.solve(P[k], e[k])
            except np.linalg.LinAlgError:
                pass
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
    nu = np.asarray(estimate.innovation, dtype=float)
    S = np.asarray(estimate.innovation_cov, dtype=float)
    out = np.full(nu.shape[0], np.nan)
    for k in np.flatnonzero(np.asarray(estimate.updated)):
        obs = ~np.isnan(nu[k])
        if obs.any():
            v = nu[k, obs]
            out[k] = v @ np.linalg.solve(S[k][np.ix_(obs, obs)], v)
    return out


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
