"""Accuracy and consistency measures: RMSE per state against the actual and the clean
trajectory, and the normalised estimation error squared (NEES, needs the truth) and
innovation squared (NIS) that tell whether an estimator's P is honest."""

from __future__ import annotations

from typing import Sequence

import numpy as np

__all__ = ["rmse", "rmse_table", "nees", "nis"]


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


def nees(estimate, truth: np.ndarray) -> np.ndarray:
    """Normalised estimation error squared per step, e(k)' P(k)^-1 e(k) with
    e = x̂ - x. For an honest estimator its mean is n (the number of states).

    Parameters
    ----------
    estimate : Estimate
    truth : (N, n) array, the states that produced the data

    Returns
    -------
    (N,) array; NaN where P(k) is singular.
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


def nis(estimate) -> np.ndarray:
    """Normalised innovation squared per step, nu(k)' S(k)^-1 nu(k), over the observed
    components. For an honest estimator its mean is the number of components used
    (p when nothing is missing). NaN where no update was applied.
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
