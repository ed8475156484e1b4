"""Input checks shared by simulate and the estimators: named fields, clear messages."""

from __future__ import annotations

from typing import Optional

import numpy as np
from numpy.typing import ArrayLike, NDArray


def signal(value: ArrayLike, field: str, *, allow_nan: bool = False) -> NDArray[np.float64]:
    """A 1-D float64 C-contiguous array."""
    try:
        a = np.ascontiguousarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{field} must be a numeric sequence") from exc
    if a.ndim == 2 and a.shape[1] == 1:
        a = np.ascontiguousarray(a[:, 0])
    if a.ndim != 1:
        raise ValueError(f"{field} must be one-dimensional, got shape {a.shape}")
    finite_ok = np.isfinite(a) | (np.isnan(a) if allow_nan else False)
    if not np.all(finite_ok):
        k = int(np.argmin(finite_ok))
        raise ValueError(f"{field}[{k}] is {a[k]}, expected a finite number")
    return a


def outputs(value: ArrayLike, steps: int, p: int, field: str = "y") -> NDArray[np.float64]:
    """An (N, p) float64 array; a 1-D array is accepted when p = 1. NaN marks a missing
    measurement; infinities are refused."""
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{field} must be numeric") from exc
    if a.ndim == 1 and p == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[1] != p:
        raise ValueError(f"{field} must have shape (N, {p}) for a system with {p} output(s), got {a.shape}")
    if a.shape[0] != steps:
        raise ValueError(f"{field} has {a.shape[0]} rows but u has {steps} samples")
    if np.isinf(a).any():
        k, i = (int(v) for v in np.argwhere(np.isinf(a))[0])
        raise ValueError(f"{field}[{k}, {i}] is {a[k, i]}, expected a finite number or NaN (missing)")
    return np.ascontiguousarray(a)


def state(value: Optional[ArrayLike], n: int, field: str, default: float = 0.0) -> NDArray[np.float64]:
    """A length-n finite state vector (a scalar is broadcast; None gives the default)."""
    if value is None:
        return np.full(n, default)
    a = np.array(value, dtype=np.float64)
    if a.ndim == 0:
        a = np.full(n, float(a))
    a = a.reshape(-1) if a.ndim == 2 and 1 in a.shape else a
    if a.shape != (n,):
        raise ValueError(f"{field} must have {n} entries (n1 + n2), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{field} must be finite")
    return np.ascontiguousarray(a)
