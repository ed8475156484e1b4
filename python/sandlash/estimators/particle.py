"""The Python side of the particle filters ``pf`` and ``rbpf``: argument checks, the
noise factor and the sampling prior. The filters themselves run in the Rust core
(``sandlash-core/src/particle.rs``); :func:`sandlash.estimate` and
:class:`sandlash.StreamingFilter` are the way in.
"""

from __future__ import annotations

import math
import operator
from typing import Any, NamedTuple, Optional

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import _core
from ..model import SandwichSystem

__all__ = [
    "PARTICLE_METHODS",
    "DEFAULT_PARTICLES",
    "DEFAULT_SEED",
    "DEFAULT_ESS_THRESHOLD",
    "DEFAULT_PRIOR_VAR_CAP",
    "MAX_PARTICLES",
    "ParticleOptions",
    "check_arguments",
    "core_arguments",
    "lower_factor",
    "sampling_prior",
]

PARTICLE_METHODS = ("pf", "rbpf")
# Particles used when none are asked for. Measured on the paper's scenarios (10 seeds):
# rbpf with 200 is within about 1 % of a 20000-particle pf's RMSE on every state, at
# about 10 us a step; pf with 1000 is within 1 % on paper-sim and 5-10 % off on
# paper-xaxis (all of it in the first steps), at about 70 us a step.
DEFAULT_PARTICLES = {"pf": 1000, "rbpf": 200}
DEFAULT_SEED = 0
DEFAULT_ESS_THRESHOLD = 0.5
DEFAULT_PRIOR_VAR_CAP = 1.0
MAX_PARTICLES = int(_core.MAX_PARTICLES)

# The keyword arguments that only the particle filters take.
PARTICLE_ARGUMENTS = ("particles", "seed", "ess_threshold", "prior_var_cap")


def lower_factor(a: ArrayLike, field: str) -> NDArray[np.float64]:
    """A lower-triangular L with L L' = a, for a symmetric positive semidefinite ``a``,
    singular ones included.

    A definite ``a`` gets its Cholesky factor. Otherwise ``a = V diag(lam) V'`` with the
    eigenvalues clipped at zero gives a square root ``M = V diag(sqrt(lam))``; from the
    QR decomposition ``M' = Q T`` follows ``a = M M' = T' T``, so ``L = T'`` is lower
    triangular (its columns are signed to make the diagonal non-negative).

    Parameters
    ----------
    a : array_like, (n, n)
        The matrix to factor: symmetric positive semidefinite (checked by the caller),
        possibly singular.
    field : str
        Name for error messages.

    Returns
    -------
    (n, n) C-contiguous ndarray
        L, lower triangular (zero above the diagonal), with L L' = a to within 1e-10
        of a's largest entry.

    Raises
    ------
    ValueError
        Naming ``field`` when no such factor reproduces ``a`` (it is not positive
        semidefinite).
    """
    a = np.asarray(a, dtype=np.float64)
    try:
        L = np.linalg.cholesky(a)
    except np.linalg.LinAlgError:
        lam, vec = np.linalg.eigh(0.5 * (a + a.T))
        # M = V diag(sqrt(max(lam, 0)))
        root = vec * np.sqrt(np.clip(lam, 0.0, None))
        # M' = Q T  =>  M M' = T' T
        _, t = np.linalg.qr(root.T)
        L = t.T.copy()
        # L <- L diag(sign(L_jj)): the same L L', a non-negative diagonal
        L *= np.where(np.diag(L) < 0.0, -1.0, 1.0)
    L = np.tril(L)
    scale = max(float(np.max(np.abs(a), initial=0.0)), np.finfo(float).tiny)
    if np.max(np.abs(L @ L.T - a), initial=0.0) > 1e-10 * scale:
        raise ValueError(f"{field} has no lower-triangular factor (is it positive semidefinite?)")
    return np.ascontiguousarray(L)


def sampling_prior(P0: NDArray[np.float64], cap: float) -> NDArray[np.float64]:
    """The covariance the particle cloud is drawn from: ``P0`` with its eigenvalues
    clipped to at most ``cap`` (``P0`` itself when none exceeds it).

    Parameters
    ----------
    P0 : (n, n) ndarray
        The prior covariance, symmetric positive semidefinite (checked by the caller).
    cap : float
        The largest eigenvalue kept (> 0); larger ones are replaced by it.

    Returns
    -------
    (n, n) ndarray
        ``V diag(min(lambda, cap)) V'`` from P0's eigen-decomposition, symmetrised; a
        P0 itself (made C-contiguous) when no eigenvalue exceeds ``cap``.
    """
    lam, vec = np.linalg.eigh(P0)
    if lam.max(initial=0.0) <= cap:
        return np.ascontiguousarray(P0)
    # P0_eff = V diag(min(lam, cap)) V'
    eff = (vec * np.minimum(lam, cap)) @ vec.T
    return np.ascontiguousarray(0.5 * (eff + eff.T))


def _integer(value: Any, field: str) -> int:
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{field} must be an integer, got {value!r}")
    try:
        return operator.index(value)
    except TypeError:
        raise ValueError(f"{field} must be an integer, got {value!r}") from None


def _number(value: Any, field: str) -> float:
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{field} must be a number, got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{field} must be a number, got {value!r}") from None


class ParticleOptions(NamedTuple):
    """The particle filters' checked options, defaults filled in.

    Parameters
    ----------
    particles : int
        Number of particles, 1 .. :data:`MAX_PARTICLES`.
    seed : int
        Seed of the filter's random numbers, in [0, 2**64).
    ess_threshold : float
        Resampling threshold as a fraction of the particles, in (0, 1].
    prior_var_cap : float
        Largest eigenvalue of P0 the cloud is drawn with (> 0).
    """

    particles: int
    seed: int
    ess_threshold: float
    prior_var_cap: float


def check_arguments(method: str, particles: Optional[Any], seed: Optional[Any], ess_threshold: Optional[Any],
                    prior_var_cap: Optional[Any]) -> ParticleOptions:
    """Checks the particle filters' keyword arguments and fills in the defaults.

    Parameters
    ----------
    method : {"pf", "rbpf"}
        Sets the default number of particles.
    particles, seed, ess_threshold, prior_var_cap : optional
        As given to :func:`sandlash.estimate` (None: the default).

    Returns
    -------
    ParticleOptions
        The four options, checked, with the defaults where None was given.

    Raises
    ------
    ValueError
        Naming the argument and what it must be.
    """
    if particles is None:
        particles = DEFAULT_PARTICLES[method]
    particles = _integer(particles, "particles")
    if not 1 <= particles <= MAX_PARTICLES:
        raise ValueError(f"particles must be between 1 and {MAX_PARTICLES}, got {particles}")
    seed = DEFAULT_SEED if seed is None else _integer(seed, "seed")
    if not 0 <= seed < 2**64:
        raise ValueError(f"seed must be an integer in [0, 2**64), got {seed}")
    thr = DEFAULT_ESS_THRESHOLD if ess_threshold is None else _number(ess_threshold, "ess_threshold")
    if not (0.0 < thr <= 1.0):
        raise ValueError(f"ess_threshold must be in (0, 1], got {thr}")
    return ParticleOptions(particles=particles, seed=seed, ess_threshold=thr, prior_var_cap=check_cap(prior_var_cap))


def check_cap(prior_var_cap: Optional[Any]) -> float:
    """The checked ``prior_var_cap`` (default :data:`DEFAULT_PRIOR_VAR_CAP`)."""
    cap = DEFAULT_PRIOR_VAR_CAP if prior_var_cap is None else _number(prior_var_cap, "prior_var_cap")
    if not (math.isfinite(cap) and cap > 0.0):
        raise ValueError(f"prior_var_cap must be a finite number > 0, got {cap}")
    return cap


def core_arguments(system: SandwichSystem, x0: ArrayLike, P0: NDArray[np.float64],
                   cap: float) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The prior and noise arguments of the core's particle filters.

    Parameters
    ----------
    system : SandwichSystem
        Its Q is factored.
    x0 : (n,) ndarray
        The prior mean.
    P0 : (n, n) ndarray
        The prior covariance (checked).
    cap : float
        The largest prior variance the cloud is drawn with (:func:`sampling_prior`).

    Returns
    -------
    x0 : (n,) ndarray
        The prior mean, C-contiguous.
    L0 : (n, n) ndarray
        A lower-triangular factor of the sampling prior.
    LQ : (n, n) ndarray
        A lower-triangular factor of Q.
    """
    L0 = lower_factor(sampling_prior(P0, cap), "P0")
    LQ = lower_factor(system.Q, "Q")
    return np.ascontiguousarray(x0, dtype=np.float64), L0, LQ
