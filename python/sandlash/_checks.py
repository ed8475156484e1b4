"""Input checks shared by simulate and the estimators: named fields, clear messages."""

from __future__ import annotations

import os
from typing import Any, Optional

import numpy as np
from numpy.typing import ArrayLike, NDArray


class TooLargeError(ValueError, MemoryError):
    """A size that cannot be held in memory, refused before anything is allocated.

    A ValueError (a bad argument, as every other refusal here) and a MemoryError (what
    allocating it would have raised).
    """


def available_memory() -> Optional[int]:
    """The memory available for new allocations, in bytes (Linux: MemAvailable of
    /proc/meminfo; elsewhere the free physical pages), or None where unknown."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, OSError, ValueError):
        return None


def _bytes(n: float) -> str:
    for unit in ("bytes", "kB", "MB", "GB", "TB", "PB"):
        if n < 1000 or unit == "PB":
            return f"{n:.3g} {unit}"
        n /= 1000
    return f"{n:.3g} PB"  # pragma: no cover


def disk_room(folder: str, need: float, what: str) -> None:
    """Refuses (:class:`TooLargeError`) an output of at least ``need`` bytes that exceeds
    the space free now in ``folder``'s file system; ``what`` names it."""
    import shutil

    try:
        free = shutil.disk_usage(folder).free
    except OSError:
        return
    if need > free:
        raise TooLargeError(f"{what} would write at least {_bytes(need)}, more than the {_bytes(free)} free in {folder}")


def room(count: int, bytes_each: int, what: str) -> None:
    """Refuses (:class:`TooLargeError`) an allocation of ``count * bytes_each`` bytes
    that exceeds the memory available now; ``what`` names it (``"steps = 10**11"``)."""
    need = float(count) * float(bytes_each)
    have = available_memory()
    if have is not None and need > have:
        raise TooLargeError(f"{what} needs {_bytes(need)} of memory, more than the {_bytes(have)} available")


def _refuse_kind(value: Any, a: NDArray[Any], field: str) -> None:
    """Complex, boolean and text values are refused rather than converted (numpy would
    drop an imaginary part, read True as 1 and parse '0.1'), and so is None (numpy
    would read it as NaN)."""
    if value is None or (a.dtype.kind == "O" and any(v is None for v in a.reshape(-1).tolist())):
        raise ValueError(f"{field} must be numeric, got None")
    if a.dtype.kind == "c":
        raise ValueError(f"{field} must be real, got complex values")
    if a.dtype.kind in "USb":
        got = {"U": "text", "S": "bytes", "b": "booleans"}[a.dtype.kind]
        raise ValueError(f"{field} must be numeric, got {got}")


def signal(value: ArrayLike, field: str, *, allow_nan: bool = False) -> NDArray[np.float64]:
    """A 1-D float64 C-contiguous array. A masked array with any masked entry is
    refused: a signal such as u must be complete."""
    if isinstance(value, np.ma.MaskedArray):
        mask = np.ma.getmaskarray(value)
        if mask.any():
            k = int(np.argmax(mask.reshape(-1)))
            raise ValueError(f"{field} is a masked array with {int(mask.sum())} masked entries (the first at "
                             f"{k}); {field} must be complete: fill or cut the record")
        value = np.ma.getdata(value)
    raw = np.asarray(value)
    _refuse_kind(value, raw, field)
    try:
        a = np.ascontiguousarray(raw, dtype=np.float64)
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
    measurement, and so does a masked entry of a masked array; infinities are refused."""
    mask = None
    if isinstance(value, np.ma.MaskedArray):
        mask = np.ma.getmaskarray(value)
        value = np.ma.getdata(value)
    raw = np.asarray(value)
    _refuse_kind(value, raw, field)
    try:
        a = np.array(raw, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{field} must be numeric") from exc
    if mask is not None:
        a[mask] = np.nan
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
    if isinstance(value, np.ma.MaskedArray):
        if np.ma.getmaskarray(value).any():
            raise ValueError(f"{field} is a masked array with masked entries; expected {n} numbers")
        value = np.ma.getdata(value)
    raw = np.asarray(value)
    _refuse_kind(value, raw, field)
    a = np.array(raw, dtype=np.float64)
    if a.ndim == 0:
        a = np.full(n, float(a))
    a = a.reshape(-1) if a.ndim == 2 and 1 in a.shape else a
    if a.shape != (n,):
        raise ValueError(f"{field} must have {n} entries (n1 + n2), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{field} must be finite")
    return np.ascontiguousarray(a)


def set_frozen_state(obj: Any, state: dict[str, Any]) -> None:
    """Restores an unpickled (or copied) frozen object: its fields set from ``state``
    and every numpy array among them made read-only again, as the object was made
    (numpy's pickle does not keep an array's read-only flag).

    Parameters
    ----------
    obj : object
        The object being restored (its ``__setstate__`` calls this).
    state : dict
        Field name to value, as pickled.
    """
    for name, value in state.items():
        if isinstance(value, np.ndarray):
            value.setflags(write=False)
        object.__setattr__(obj, name, value)
