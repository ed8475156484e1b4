"""The checks a record must pass before identification: :func:`check_record`, and the
warning it gives (:class:`IdentificationWarning`) for what limits what can be
identified. Its own module so that the batch and the recursive estimators use it
without importing the pipeline of :mod:`sandlash.identify`."""

from __future__ import annotations

import warnings

import numpy as np
from numpy.typing import ArrayLike

from .. import _checks
from .batch import Record
from .records import reversals
from .structure import Structure

#: Fewer reversals of the input's direction than this draws a warning (none: refused).
MIN_REVERSALS = 10

__all__ = ["IdentificationWarning", "check_record"]


class IdentificationWarning(UserWarning):
    """Something in the record limits what can be identified (missing samples, a side
    of the backlash never reached)."""


def check_record(u: ArrayLike, y: ArrayLike, structure: Structure, *, source: str = "the record") -> Record:
    """Checks a record for identification and returns it as a :class:`Record`.

    Parameters
    ----------
    u : array_like, (N,)
        The input, finite.
    y : array_like, (N,) or (N, p)
        The output(s), as many columns as the structure has outputs (p = 1, or 2
        with the motor encoder, its column first); NaN marks a missing sample (with
        two outputs a row is observed whole or missing whole).
    structure : Structure
        The orders and outputs to be identified (the orders set how long the record
        must be).
    source : str, default "the record"
        How the record is named in messages (e.g. its file name).

    Returns
    -------
    Record
        u and y as float64 arrays (y of shape (N,) for one output, (N, p) for more).

    Raises
    ------
    ValueError
        Naming ``source``: a record too short for the number of parameters, an input
        that is constant, not persistently exciting or never reverses its direction,
        an output that is constant or mostly missing, a number of output columns
        other than the structure's outputs, a row with one output missing of two.

    Warns
    -----
    IdentificationWarning
        When some samples of y are missing, or the input reverses fewer than
        MIN_REVERSALS (10) times.
    """
    try:
        u = _checks.signal(u, "u")
        y = np.asarray(y, dtype=np.float64)
        p = structure.p
        cols = y.shape[1] if y.ndim == 2 else 1
        if y.ndim > 2 or cols != p:
            what = ("outputs (0, 1) read one output column, y (the load encoder)" if p == 1 else
                    f"outputs (1, 1) read {p} columns, y_1 (the motor encoder) and y_2 (the load encoder)")
            raise ValueError(f"y has {cols} column{'s' if cols != 1 else ''}; {what}")
        if p == 1 and y.ndim == 2:
            y = y[:, 0]
        y = _checks.outputs(y, u.shape[0], p)
        if p == 1:
            y = y[:, 0]
    except ValueError as exc:
        # a non-finite u (or an infinite y) names its sample; the record names itself
        raise ValueError(f"{source}: {exc}") from None
    N = u.shape[0]
    need = max(200, 20 * structure.size)
    if N < need:
        raise ValueError(f"{source} has {N} samples; orders ({structure.n1}, {structure.n2}) have "
                         f"{structure.size} parameters and need at least {need} samples")
    if y.ndim == 2:
        partial = np.flatnonzero(np.isnan(y).any(axis=1) & ~np.isnan(y).all(axis=1))
        if partial.size:
            raise ValueError(f"{source}: row {int(partial[0])} has one output missing (NaN) and the other not; "
                             "identification with two outputs needs a row observed whole or missing whole")
    ok = np.isfinite(y) if y.ndim == 1 else np.isfinite(y).all(axis=1)
    missing = int(N - ok.sum())
    if missing > N // 2:
        raise ValueError(f"{source}: {missing} of {N} samples of y are missing (NaN); at most half may be")
    if missing:
        first = int(np.argmin(ok))
        warnings.warn(f"{source}: {missing} of {N} samples of y are missing (NaN, the first at row {first}); "
                      "they are left out of the fit", IdentificationWarning, stacklevel=2)
    span = float(np.ptp(u))
    if span <= 1e-12 * max(float(np.max(np.abs(u))), 1.0):
        raise ValueError(f"{source}: the input u is constant ({u[0]:g}); it excites nothing, so no model can be "
                         "identified: use an input that moves the axis back and forth")
    lags = structure.n1 + structure.n2 + 1
    H = np.column_stack([u[lags - 1 - i:N - i] for i in range(lags)])
    H = H - H.mean(axis=0)
    s = np.linalg.svd(H / np.sqrt(H.shape[0]), compute_uv=False)
    if s[-1] <= 1e-6 * s[0]:
        raise ValueError(f"{source}: the input u is not persistently exciting of order {lags} (the smallest singular "
                         f"value of its lag matrix is {s[-1] / s[0]:.2g} of the largest); orders "
                         f"({structure.n1}, {structure.n2}) need a richer input (a random binary or multisine signal)")
    for j in range(p):
        yy = (y if y.ndim == 1 else y[:, j])[ok]
        if float(np.ptp(yy)) <= 1e-12 * max(float(np.max(np.abs(yy))), 1.0):
            name = "y" if p == 1 else f"y_{j + 1}"
            raise ValueError(f"{source}: the output {name} is constant ({yy[0]:g}); the input did not move the "
                             "system")
    turns = reversals(u)
    if turns == 0:
        raise ValueError(f"{source}: the input u never reverses its direction, so the backlash is never crossed and "
                         "its play cannot be identified: use an input that moves the axis back and forth")
    if turns < MIN_REVERSALS:
        warnings.warn(f"{source}: the input u reverses its direction only {turns} times; the play is poorly "
                      f"determined (an input that reverses at least {MIN_REVERSALS} times, such as a random binary "
                      "signal, determines it)", IdentificationWarning, stacklevel=2)
    return Record(u=u, y=y)
