"""State estimators for sandwich systems with backlash.

``estimate(system, u, y, method)`` runs a filter over a whole record and returns an
:class:`Estimate`; :class:`StreamingFilter` runs the same filter one sample at a time.

Methods
-------
``"mkf"``
    The paper's modified Kalman filter (eqs. 13-14, paper-notes §5): the switched
    model chosen by the backlash zone of the filter's own estimate, with the
    measurement update gated exactly as eq. (14) is printed -- applied only while the
    estimated backlash is in its memory zone.
``"skf"``
    The same switched model with the update applied at every step.
``"kf"``
    The conventional KF on the linear cascade with the backlash replaced by the
    identity (paper-notes §6). Its ``zone`` is 0 (its model has no backlash) and its
    ``v`` is its ô = C1 x̂1.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Optional

import numpy as np

from .. import _checks, _core
from ..model import SandwichSystem, covariance

__all__ = ["METHODS", "Estimate", "FilterStep", "StreamingFilter", "estimate"]

METHODS = ("mkf", "skf", "kf")


@dataclasses.dataclass(frozen=True)
class Estimate:
    """The result of :func:`estimate`. Arrays are read-only; row k is time step k.

    Attributes
    ----------
    method : str
    x : (N, n) posterior estimate x̂(k); row 0 is the prior (y(0) is not used)
    P : (N, n, n) its covariance P(k)
    zone : (N,) int8, zone(k) of the backlash run on the estimate (0 for "kf")
    v : (N,) v̂(k), the estimated backlash output (for "kf": ô(k))
    updated : (N,) bool, whether the measurement update was applied at k
    innovation : (N, p) y(k) - C x̂(k|k-1) where updated, NaN elsewhere
    innovation_cov : (N, p, p) its covariance S(k) where updated, NaN elsewhere
    """

    method: str
    x: np.ndarray
    P: np.ndarray
    zone: np.ndarray
    v: np.ndarray
    updated: np.ndarray
    innovation: np.ndarray
    innovation_cov: np.ndarray

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, np.ndarray):
                value.setflags(write=False)

    @property
    def std(self) -> np.ndarray:
        """(N, n) standard deviations, the square roots of P's diagonal."""
        return np.sqrt(np.clip(np.diagonal(self.P, axis1=1, axis2=2), 0.0, None))


def _method(method: str) -> str:
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}; got {method!r}")
    return method


def _prior(system: SandwichSystem, x0: Optional[Any], P0: Optional[Any]) -> tuple[np.ndarray, np.ndarray]:
    x0 = _checks.state(x0, system.n, "x0")
    P0 = covariance(1.0 if P0 is None else P0, system.n, "P0", definite=False)
    return x0, np.ascontiguousarray(P0)


def _check_system(system: Any) -> SandwichSystem:
    if not isinstance(system, SandwichSystem):
        raise ValueError(f"system must be a sandlash.SandwichSystem, got {type(system).__name__}")
    return system


def estimate(
    system: SandwichSystem,
    u: Any,
    y: Any,
    method: str = "mkf",
    x0: Optional[Any] = None,
    P0: Optional[Any] = None,
) -> Estimate:
    """Runs a filter over a record of inputs and outputs.

    Parameters
    ----------
    system : SandwichSystem
        The model the filter uses (with its Q and R).
    u : array_like, (N,)
        Inputs, finite. u(N-1) is not used.
    y : array_like, (N, p) or (N,) when p = 1
        Measurements. NaN marks a missing measurement (a step with no component
        observed only predicts); y(0) is not used.
    method : {"mkf", "skf", "kf"}
    x0 : array_like, (n,), optional
        Prior mean x̂(0); default zeros.
    P0 : float, (n,) or (n, n), optional
        Prior covariance P(0) (scalar times I, diagonal, or matrix); default I.

    Returns
    -------
    Estimate

    Notes
    -----
    Step k -> k+1 uses u(k) and y(k+1): predict with A_i of zone(k), gate (mkf only),
    update in Joseph form, then the backlash on ô(k+1) = C1 x̂1(k+1) gives zone(k+1).
    The loop runs in the Rust core with the GIL released.
    """
    system = _check_system(system)
    method = _method(method)
    u = _checks.signal(u, "u")
    y = _checks.outputs(y, u.shape[0], system.p)
    x0, P0 = _prior(system, x0, P0)
    x, P, zone, v, updated, innov, S = _core.estimate(system._core_model, method, u, y, x0, P0)
    return Estimate(method=method, x=x, P=P, zone=zone.astype(np.int8), v=v, updated=updated,
                    innovation=innov, innovation_cov=S)


@dataclasses.dataclass(frozen=True)
class FilterStep:
    """What :meth:`StreamingFilter.step` returns: the estimate at the new time k."""

    k: int
    x: np.ndarray
    P: np.ndarray
    zone: int
    v: float
    updated: bool
    innovation: np.ndarray
    innovation_cov: np.ndarray


class StreamingFilter:
    """A filter run one sample at a time, for real-time use.

    Holds exactly the filter state (x̂, P, the backlash memory) in the Rust core. Fed the
    same data, it reproduces :func:`estimate` exactly.

    Parameters
    ----------
    system, method, x0, P0
        As for :func:`estimate`.

    Examples
    --------
    >>> f = StreamingFilter(system, "mkf", x0, P0)     # doctest: +SKIP
    >>> for k in range(N - 1):                           # doctest: +SKIP
    ...     est = f.step(u[k], y[k + 1])
    """

    __slots__ = ("_system", "_method", "_f")

    def __init__(self, system: SandwichSystem, method: str = "mkf", x0: Optional[Any] = None,
                 P0: Optional[Any] = None) -> None:
        self._system = _check_system(system)
        self._method = _method(method)
        x0, P0 = _prior(system, x0, P0)
        self._f = _core.CoreFilter(system._core_model, method, x0, P0)

    @property
    def system(self) -> SandwichSystem:
        """The model."""
        return self._system

    @property
    def method(self) -> str:
        """The method."""
        return self._method

    def state(self) -> FilterStep:
        """The current estimate."""
        f = self._f
        return FilterStep(k=f.k, x=f.x, P=f.P, zone=int(f.zone), v=f.v, updated=f.updated,
                          innovation=f.innovation, innovation_cov=f.innovation_cov)

    def step(self, u_k: float, y_next: Any) -> FilterStep:
        """Advances from k to k+1 with the input u(k) and the measurement y(k+1)
        (a scalar when p = 1, else p values; NaN = missing). Returns the new estimate."""
        try:
            u_k = float(u_k)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"u_k must be a number, got {u_k!r}") from exc
        if not np.isfinite(u_k):
            raise ValueError(f"u_k is {u_k}, expected a finite number")
        y = np.atleast_1d(np.asarray(y_next, dtype=np.float64)).ravel()
        if y.shape[0] != self._system.p:
            raise ValueError(f"y_next must have {self._system.p} value(s), got {y.shape[0]}")
        if np.isinf(y).any():
            raise ValueError("y_next must be finite or NaN (missing)")
        self._f.step(u_k, np.ascontiguousarray(y))
        return self.state()
