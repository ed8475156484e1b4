"""Rauch-Tung-Striebel smoothing of the Kalman-type filters along their zone sequence.

The switched filters choose one linear model per step (A_i of zone(k), or the KF's
cascade); given that sequence the model is linear, and the RTS recursion smooths the
filter's estimates with all the data:

    x(k+1|k) = A_k x̂(k) + B u(k) + eta_k,      P(k+1|k) = A_k P(k) A_k' + Q
    G_k   = P(k) A_k' P(k+1|k)^-1
    xs(k) = x̂(k) + G_k (xs(k+1) - x(k+1|k))
    Ps(k) = P(k) + G_k (Ps(k+1) - P(k+1|k)) G_k'
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import _checks
from ..model import SandwichSystem

__all__ = ["rts"]


def rts(system: SandwichSystem, u: Any, est) -> "Estimate":  # noqa: F821 (Estimate from the package)
    """Smooths an ``mkf``, ``skf`` or ``kf`` estimate with the RTS recursion along the
    filter's own zone sequence.

    Parameters
    ----------
    system : SandwichSystem
        The model the filter ran with.
    u : array_like, (N,)
        The inputs the filter ran with.
    est : Estimate
        From :func:`sandlash.estimate` with method ``"mkf"``, ``"skf"`` or ``"kf"``.

    Returns
    -------
    Estimate
        ``method`` is e.g. ``"skf+rts"``; ``x`` and ``P`` are smoothed, ``zone``, ``v``
        and ``updated`` are the filter's, the innovations are NaN (a smoother has none).
    """
    from . import Estimate

    if est.method not in ("mkf", "skf", "kf"):
        raise ValueError(f"rts smooths the Kalman-type methods mkf, skf and kf, not {est.method!r}")
    u = _checks.signal(u, "u")
    N = est.x.shape[0]
    if u.shape[0] != N:
        raise ValueError(f"u has {u.shape[0]} samples but the estimate has {N} steps")
    sm = system.switched_model()
    Q = system.Q
    xs = np.array(est.x, dtype=float)
    Ps = np.array(est.P, dtype=float)
    for k in range(N - 2, -1, -1):
        if est.method == "kf":
            A, eta = sm.A_kf, 0.0
        else:
            zone = int(est.zone[k])
            A = sm.A[zone - 1]
            # eta_2 = [0; B22] v̂(k-1), and v̂(k) = v̂(k-1) in the memory zone
            eta = sm.eta2 * est.v[k] if zone == 2 else (sm.eta1 if zone == 1 else sm.eta3)
        # x(k+1|k) = A_k x̂(k) + B u(k) + eta_k;  P(k+1|k) = A_k P(k) A_k' + Q
        x_pred = A @ est.x[k] + sm.B * u[k] + eta
        P_pred = A @ est.P[k] @ A.T + Q
        # G_k = P(k) A_k' P(k+1|k)^-1, via a solve with the symmetric P(k+1|k)
        G = np.linalg.solve(P_pred, A @ est.P[k]).T
        xs[k] = est.x[k] + G @ (xs[k + 1] - x_pred)
        Pk = est.P[k] + G @ (Ps[k + 1] - P_pred) @ G.T
        Ps[k] = 0.5 * (Pk + Pk.T)
    nan_innov = np.full_like(np.asarray(est.innovation), np.nan)
    nan_S = np.full_like(np.asarray(est.innovation_cov), np.nan)
    return Estimate(method=f"{est.method}+rts", x=xs, P=Ps, zone=np.array(est.zone), v=np.array(est.v),
                    updated=np.array(est.updated), innovation=nan_innov, innovation_cov=nan_S)
