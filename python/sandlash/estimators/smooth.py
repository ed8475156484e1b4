"""Smoothers: Rauch-Tung-Striebel for the Kalman-type filters along their zone
sequence (:func:`rts`), and a fixed-lag smoother for the particle filters by ancestry
(:func:`fixed_lag`).

The switched filters choose one linear model per step (A_i of zone(k), or the KF's
cascade); given that sequence the model is linear, and the RTS recursion smooths the
filter's estimates with all the data:

    x(k+1|k) = A_k x̂(k) + B u(k) + eta_k,      P(k+1|k) = A_k P(k) A_k' + Q
    G_k   = P(k) A_k' P(k+1|k)^-1
    xs(k) = x̂(k) + G_k (xs(k+1) - x(k+1|k))
    Ps(k) = P(k) + G_k (Ps(k+1) - P(k+1|k)) G_k'
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Optional

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import _checks
from ..model import SandwichSystem

if TYPE_CHECKING:  # the package imports this module; at run time Estimate comes late
    from . import Estimate

__all__ = ["rts", "fixed_lag"]


def rts(system: SandwichSystem, u: ArrayLike, est: "Estimate") -> "Estimate":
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
        # the filter's model of step k: zone 0 is the kf's cascade; in the memory zone
        # eta_2 = [0; B22] v̂(k-1), and v̂(k) = v̂(k-1) there
        A, eta = sm.for_zone(0 if est.method == "kf" else int(est.zone[k]), float(est.v[k]))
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


def fixed_lag(system: SandwichSystem, u: ArrayLike, y: ArrayLike, method: str = "rbpf", lag: int = 10, *,
              x0: Optional[ArrayLike] = None, P0: Optional[ArrayLike] = None, **options: Any) -> "Estimate":
    """Fixed-lag particle smoother for ``pf`` and ``rbpf``, by tracing the particles'
    ancestry.

    The particle filter runs as :class:`sandlash.StreamingFilter`; the last ``lag`` + 1
    generations of particle states are kept and re-indexed by the ancestors at every
    resampling, so that the weighted particles at k + lag carry, for each of them, the
    state its ancestor had at k. The smoothed estimate x(k | k + lag) is their weighted
    mean (the last ``lag`` steps use the data up to N - 1). For ``rbpf`` a particle's
    state is [x1; m2]: x1 is smoothed by the ancestry, x2 is the ancestors' Kalman
    means m2(k) reweighted by the later data (not smoothed along each lineage), and its
    covariance adds the shared P2(k).

    Parameters
    ----------
    system : SandwichSystem
        The model the filter uses (with its Q and R).
    u : array_like, (N,)
        Inputs, finite. u(N-1) is not used.
    y : array_like, (N, p) or (N,) when p = 1
        Measurements; NaN marks a missing one; y(0) is not used.
    method : {"pf", "rbpf"}
        The particle filter to smooth, default "rbpf".
    lag : int >= 1
        Steps of future data used for each estimate, default 10.
    x0 : array_like, (n,), optional
        Prior mean x̂(0), as for :func:`sandlash.estimate`; default zeros.
    P0 : float, (n,) or (n, n), optional
        Prior covariance P(0), as for :func:`sandlash.estimate` (the cloud is drawn
        with its eigenvalues clipped to ``prior_var_cap``); default I.
    **options
        ``particles``, ``seed``, ``ess_threshold``, ``prior_var_cap``, as for
        :func:`sandlash.estimate`.

    Returns
    -------
    Estimate
        ``method`` is e.g. ``"rbpf+lag20"``; ``zone``, ``v``, ``updated``, the
        innovations and ``ess`` are the filter's.
    """
    from collections import deque

    from . import PARTICLE_METHODS, Estimate, StreamingFilter

    if method not in PARTICLE_METHODS:
        raise ValueError(f"fixed_lag smooths the particle filters {', '.join(PARTICLE_METHODS)}, not {method!r}")
    if isinstance(lag, bool) or int(lag) != lag or lag < 1:
        raise ValueError(f"lag must be an integer >= 1, got {lag!r}")
    lag = int(lag)
    u = _checks.signal(u, "u")
    y = _checks.outputs(y, u.shape[0], system.p)
    N, n, n1 = u.shape[0], system.n, system.n1
    f = StreamingFilter(system, method, x0=x0, P0=P0, **options)
    xs, Ps = np.zeros((N, n)), np.zeros((N, n, n))
    zone, v, upd = np.zeros(N, np.int8), np.zeros(N), np.zeros(N, bool)
    innov, S, ess = np.full((N, system.p), np.nan), np.full((N, system.p, system.p), np.nan), np.zeros(N)
    # (time, states (P, n), P2 or None)
    hist: deque[tuple[int, NDArray[np.float64], Optional[NDArray[np.float64]]]] = deque()

    def emit(j: int, states: NDArray[np.float64], p2: Optional[NDArray[np.float64]], w: NDArray[np.float64]) -> None:
        # x(j | later) = sum_i w_i x_i(j) over the ancestors of the current particles
        mean = w @ states
        d = states - mean
        cov = (d * w[:, None]).T @ d
        if p2 is not None:
            cov[n1:, n1:] += p2
        xs[j], Ps[j] = mean, 0.5 * (cov + cov.T)

    for k in range(N):
        if k > 0:
            st = f.step(u[k - 1], y[k])
            if f.resampled:
                anc = np.asarray(f.ancestors, dtype=np.intp)
                hist = deque((t, h[anc], p2) for t, h, p2 in hist)
        else:
            st = f.state()
        zone[k], v[k], upd[k], ess[k] = st.zone, st.v, st.updated, st.ess
        innov[k], S[k] = st.innovation, st.innovation_cov
        p2 = f.conditional_cov if method == "rbpf" else None
        hist.append((k, f.particle_states.copy(), p2))
        if len(hist) > lag:
            t, states, p2_t = hist.popleft()
            emit(t, states, p2_t, f.weights)
    w = f.weights
    for t, states, p2_t in hist:
        emit(t, states, p2_t, w)
    return Estimate(method=f"{method}+lag{lag}", x=xs, P=Ps, zone=zone, v=v, updated=upd,
                    innovation=innov, innovation_cov=S, ess=ess)
