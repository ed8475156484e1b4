"""Accuracy measures: RMSE per state against the actual and the clean trajectory."""

from __future__ import annotations

from typing import Sequence

import numpy as np

__all__ = ["rmse", "rmse_table"]


def rmse(estimate: np.ndarray, reference: np.ndarray, skip: int = 0) -> np.ndarray:
    """Root-mean-square error per column over the rows from ``skip`` on.

    Parameters
    ----------
    estimate, reference : (N, n) arrays
    skip : int
        Leading rows to leave out (e.g. 1 to leave out the prior at k = 0).
    """
    e = np.asarray(estimate, dtype=float)[skip:] - np.asarray(reference, dtype=float)[skip:]
    if e.shape[0] == 0:
        raise ValueError("no rows left to average")
    return np.sqrt(np.mean(e * e, axis=0))


def rmse_table(rows: dict[str, np.ndarray], state_names: Sequence[str], title: str = "") -> str:
    """A plain-text table: one row per method, one column per state."""
    width = max(10, *(len(s) + 2 for s in state_names))
    head = f"{'method':<8}" + "".join(f"{s:>{width}}" for s in state_names)
    lines = [title] if title else []
    lines += [head, "-" * len(head)]
    for name, values in rows.items():
        lines.append(f"{name:<8}" + "".join(f"{v:>{width}.5f}" for v in values))
    return "\n".join(lines)
