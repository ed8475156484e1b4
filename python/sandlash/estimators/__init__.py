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
``"ukf"``
    An unscented Kalman filter over the state augmented with the backlash memory,
    z = [x; v(k-1); o(k-1)]: the backlash is applied to every sigma point, so the
    uncertainty of the memory and of the zone are part of P, and sigma points on both
    sides of a switching threshold blend the zones' models. Deterministic and cheap
    (2 (n + 2) sigma points per step); like the particle filters it starts from the
    prior with P0's eigenvalues clipped to ``prior_var_cap`` (see below), because sigma
    points spread over +-2500 by P0 = 1e6 I cross every threshold at once and bias the
    first steps beyond recovery.
``"pf"``
    A bootstrap particle filter over the exact model of paper-notes §2 and §4: every
    particle carries x = [x1; x2] and its backlash memory (o(k-1), v(k-1)) and is run
    through the noisy system in the order of the simulation there; weights are the
    likelihoods N(y; C x + c, R) over the whole state (the L1-side rows over x1).
``"rbpf"``
    A Rao-Blackwellised particle filter: particles over x1 and the backlash memory,
    and for x2, which is linear and Gaussian given a particle's v sequence, an exact
    Kalman filter per particle. Its covariance P2 does not depend on the particle, so
    the core keeps one P2 for all of them and a mean m2 on each. Far more accurate per
    particle than ``pf``: on paper-xaxis 200 particles come within about 1 % of the
    RMSE of a 20000-particle ``pf`` over the whole run, which 1000 ``pf`` particles
    miss by 5-10 % (in the first steps, where their prior cloud collapses).

The particle filters
--------------------
They take the keyword arguments ``particles`` (default 1000 for pf, 200 for rbpf),
``seed`` (default 0; every run with the same seed repeats bit for bit, in batch and
streaming alike), ``ess_threshold`` (default 0.5: resample, systematically, after a
step whose effective sample size 1 / sum w_i^2 is below that fraction of the
particles) and ``prior_var_cap``. The Kalman methods refuse these arguments.

*The prior.* The particles at k = 0 are drawn from N(x0, P0_eff), where P0_eff is P0
with its eigenvalues clipped to at most ``prior_var_cap`` (default 1.0). A Kalman
filter can start from the paper's uninformative P0 = 1e6 I, because it carries the
covariance and the first measurements shrink it; a particle method has to *sample*
its prior, and a cloud spread over a range of +-3000 leaves almost no particle near
the truth, so it collapses onto a few bad ones at the first measurement (on the
paper's scenarios with P0 = 1e6 I unclipped, pf's effective sample size is 1 after the
first step and its RMSE 80 to 1900 times larger: ``examples/unclipped_prior.py``). The clipped prior still covers the
paper's offset of 0.5 between x̂(0) and x(0) (one standard deviation per state at the
default cap); a P0 within the cap is used as it is. Where the prior mean is known to
be good (paper-xaxis starts the filters at x̂(0) = x(0)), a smaller cap shortens the
first steps' transient. The estimate reported at k = 0 is the mean and covariance of
the drawn cloud, not x0 and P0.

*What is reported.* At every k: ``x`` the weighted mean of the cloud (rbpf: x1's
weighted mean and the mixture mean of x2), ``P`` its weighted covariance (rbpf: with
the mixture terms, the common P2 and the x1-x2 cross covariance), ``zone`` the zone
holding the largest total weight (ties to the lower code), ``v`` the weighted mean of
the particles' v(k), ``updated`` whether y(k) was used, ``innovation`` y(k) - C E[x(k)
| k-1] and ``innovation_cov`` C Cov(x(k) | k-1) C' + R from the predicted cloud, and
``ess`` the effective sample size after the weight update and before resampling.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
from typing import Any, Optional, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import _checks, _core
from ..evaluate import Consistency, consistency
from ..frames import Record, estimate_columns, record_signals, to_frame
from ..model import SandwichSystem, covariance
from . import particle as _particle
from .particle import PARTICLE_METHODS

__all__ = ["METHODS", "PAPER_METHODS", "KALMAN_METHODS", "PARTICLE_METHODS", "Estimate", "FilterStep", "StreamingFilter", "estimate"]

# The paper's filters and their baseline (the switched Kalman filters of eqs. 13-14).
PAPER_METHODS = ("mkf", "skf", "kf")
# The deterministic filters: the paper's and the augmented unscented filter.
KALMAN_METHODS = PAPER_METHODS + ("ukf",)
# Every method estimate() takes.
METHODS = KALMAN_METHODS + PARTICLE_METHODS


@dataclasses.dataclass(frozen=True, init=False)
class Estimate:
    """The result of :func:`estimate`. Arrays are read-only; row k is time step k.

    Each parameter is also the field of that name.

    Parameters
    ----------
    method : str
        The method that made the estimate, one of :data:`METHODS`.
    x : ndarray, shape (N, n)
        The posterior estimate x̂(k); row 0 is the prior (y(0) is not used).
    P : ndarray, shape (N, n, n)
        Its covariance P(k).
    zone : ndarray of int8, shape (N,)
        zone(k) of the backlash run on the estimate: 1 rising, 2 memory, 3 falling;
        0 throughout for "kf".
    v : ndarray, shape (N,)
        v̂(k), the estimated backlash output (for "kf": ô(k)).
    updated : ndarray of bool, shape (N,)
        Whether the measurement update was applied at k.
    innovation : ndarray, shape (N, p)
        y(k) - C x̂(k|k-1) where updated, NaN elsewhere.
    innovation_cov : ndarray, shape (N, p, p)
        Its covariance S(k) where updated, NaN elsewhere.
    ess : ndarray, shape (N,), optional
        The particle filters' effective sample size at k (after the weight update,
        before resampling; row 0: the number of particles); NaN for the Kalman
        methods. Left out (None) it is filled with NaN.
    """

    method: str
    x: NDArray[np.float64]
    P: NDArray[np.float64]
    zone: NDArray[np.int8]
    v: NDArray[np.float64]
    updated: NDArray[np.bool_]
    innovation: NDArray[np.float64]
    innovation_cov: NDArray[np.float64]
    ess: NDArray[np.float64]

    # Written out (init=False) so that ``ess`` may be left out (None) while the field
    # always holds an array; repr, equality and the fields stay the dataclass's.
    def __init__(self, method: str, x: NDArray[np.float64], P: NDArray[np.float64], zone: NDArray[np.int8],
                 v: NDArray[np.float64], updated: NDArray[np.bool_], innovation: NDArray[np.float64],
                 innovation_cov: NDArray[np.float64], ess: Optional[NDArray[np.float64]] = None) -> None:
        object.__setattr__(self, "method", method)
        object.__setattr__(self, "x", x)
        object.__setattr__(self, "P", P)
        object.__setattr__(self, "zone", zone)
        object.__setattr__(self, "v", v)
        object.__setattr__(self, "updated", updated)
        object.__setattr__(self, "innovation", innovation)
        object.__setattr__(self, "innovation_cov", innovation_cov)
        object.__setattr__(self, "ess", np.full(np.shape(x)[0], np.nan) if ess is None else ess)
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, np.ndarray):
                value.setflags(write=False)

    def __setstate__(self, state: dict[str, object]) -> None:
        # unpickled arrays come back writable: read-only again, as the object was made
        _checks.set_frozen_state(self, state)

    @property
    def steps(self) -> int:
        """The number of samples N (rows of every array)."""
        return int(np.shape(self.x)[0])

    @property
    def std(self) -> NDArray[np.float64]:
        """(N, n) standard deviations, the square roots of P's diagonal."""
        return np.sqrt(np.clip(np.diagonal(self.P, axis1=1, axis2=2), 0.0, None))

    @functools.cached_property
    def consistency(self) -> Consistency:
        """The filter's check of its own honesty from its innovations (the windowed NIS
        test of :class:`~sandlash.evaluate.Consistency`; no truth needed): its
        ``verdict`` is "overconfident" when P understates the error."""
        return consistency(self)

    def to_frame(self, system: SandwichSystem, t: Optional[ArrayLike] = None, *, polars: bool = False) -> Any:
        """The estimate as a DataFrame, with the columns ``sandlash estimate`` writes.

        Parameters
        ----------
        system : SandwichSystem
            The model the filter used (it names the states).
        t : array_like, (N,), optional
            The time of each row (a record's t); default k * ``system.dt``.
        polars : bool, default False
            A polars DataFrame instead of a pandas one.

        Returns
        -------
        pandas.DataFrame or polars.DataFrame
            N rows; the columns of :func:`sandlash.frames.estimate_columns` (``k, t,
            xhat1_1 .., std1_1 .., zone, v, updated``).
        """
        return to_frame(*estimate_columns(self, system, t), polars=polars)


def _method(method: str) -> str:
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}; got {method!r}")
    return method


@dataclasses.dataclass(frozen=True)
class _KalmanStart:
    """What a Kalman-type filter (mkf, skf, kf, ukf) starts from: the prior as the core
    takes it (for the ukf with P0's eigenvalues clipped to ``prior_var_cap``)."""

    x0: NDArray[np.float64]
    P0: NDArray[np.float64]


@dataclasses.dataclass(frozen=True)
class _ParticleStart:
    """What a particle filter (pf, rbpf) starts from: the cloud's mean and the factors
    of its sampling prior and of Q, and the checked options."""

    mean: NDArray[np.float64]
    L0: NDArray[np.float64]
    LQ: NDArray[np.float64]
    options: _particle.ParticleOptions


def _options(method: str, options: dict[str, Any]) -> Union[_particle.ParticleOptions, Optional[float]]:
    """The checked options of ``method``: all four for a particle filter; for the
    Kalman methods a ValueError when a particle filter's option was given, and the
    checked ``prior_var_cap`` for the ukf (None for mkf, skf, kf)."""
    if method in PARTICLE_METHODS:
        return _particle.check_arguments(method, **options)
    allowed = ("prior_var_cap",) if method == "ukf" else ()
    given = [name for name in _particle.PARTICLE_ARGUMENTS if options[name] is not None and name not in allowed]
    if given:
        raise ValueError(f"{', '.join(given)}: only the particle filters pf and rbpf take "
                         f"{'this argument' if len(given) == 1 else 'these arguments'}, not method {method!r}")
    return _particle.check_cap(options["prior_var_cap"]) if method == "ukf" else None


def _start(system: SandwichSystem, x0: Optional[ArrayLike], P0: Optional[ArrayLike],
           options: Union[_particle.ParticleOptions, Optional[float]]) -> Union[_KalmanStart, _ParticleStart]:
    """The one start-up path of :func:`estimate` and :class:`StreamingFilter`: the checked
    prior, prepared as the core filter of the method whose ``options`` (from
    :func:`_options`) are given takes it."""
    x0, P0 = _prior(system, x0, P0)
    if isinstance(options, _particle.ParticleOptions):
        mean, L0, LQ = _particle.core_arguments(system, x0, P0, options.prior_var_cap)
        return _ParticleStart(mean=mean, L0=L0, LQ=LQ, options=options)
    if options is not None:  # the ukf: P0's eigenvalues clipped to prior_var_cap
        P0 = _particle.sampling_prior(P0, options)
    return _KalmanStart(x0=x0, P0=P0)


def _prior(system: SandwichSystem, x0: Optional[ArrayLike],
           P0: Optional[ArrayLike]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    x0 = _checks.state(x0, system.n, "x0")
    P0 = covariance(1.0 if P0 is None else P0, system.n, "P0", definite=False)
    return x0, np.ascontiguousarray(P0)


def _check_system(system: Any) -> SandwichSystem:
    if not isinstance(system, SandwichSystem):
        raise ValueError(f"system must be a sandlash.SandwichSystem, got {type(system).__name__}")
    return system


def estimate(
    system: SandwichSystem,
    u: Union[ArrayLike, Record],
    y: Optional[ArrayLike] = None,
    method: str = "mkf",
    *,
    x0: Optional[ArrayLike] = None,
    P0: Optional[ArrayLike] = None,
    particles: Optional[int] = None,
    seed: Optional[int] = None,
    ess_threshold: Optional[float] = None,
    prior_var_cap: Optional[float] = None,
) -> Estimate:
    """Runs a filter over a record of inputs and outputs.

    Parameters
    ----------
    system : SandwichSystem
        The model the filter uses (with its Q and R).
    u : array_like, (N,), or Record
        Inputs, finite. u(N-1) is not used. Or a :class:`~sandlash.Record`, which
        carries u and y (then y is left out, and the method given by keyword; the
        record's t, when it has one, must step by the system's ``dt``).
    y : array_like, (N, p) or (N,) when p = 1
        Measurements. NaN marks a missing measurement (a step with no component
        observed only predicts); y(0) is not used. Required unless ``u`` is a Record.
    method : {"mkf", "skf", "kf", "ukf", "pf", "rbpf"}
        The filter (default "mkf"); the module docstring describes each.
    x0 : array_like, (n,), optional
        Prior mean x̂(0); default zeros.
    P0 : float, (n,) or (n, n), optional
        Prior covariance P(0) (scalar times I, diagonal, or matrix); default I. The
        ukf starts from it, and the particle filters draw their cloud from it, with
        its eigenvalues clipped to at most ``prior_var_cap`` (see the module
        docstring); mkf, skf and kf use it as given.
    particles : int, optional
        pf and rbpf only: number of particles, 1 .. ``MAX_PARTICLES`` (default 1000
        for pf, 200 for rbpf).
    seed : int, optional
        pf and rbpf only: seed (>= 0, below 2**64) of the filter's random numbers;
        default 0. The same seed repeats the run bit for bit.
    ess_threshold : float, optional
        pf and rbpf only: resample when the effective sample size falls below this
        fraction of the particles, in (0, 1]; default 0.5.
    prior_var_cap : float, optional
        ukf, pf and rbpf only: largest eigenvalue of P0 the filter starts from (> 0;
        larger ones are clipped to it): the ukf's sigma points and the particle
        filters' cloud are drawn from the clipped prior. Default 1.0.

    Returns
    -------
    Estimate
        N rows, one per sample: x̂(k) and P(k), the backlash zone(k) and v̂(k), whether
        y(k) was used, the innovation and its covariance (NaN where not updated), and
        the effective sample size (NaN for the Kalman methods).

    Raises
    ------
    ValueError
        For a bad argument (naming it), when ``particles``, ``seed`` or
        ``ess_threshold`` is given to a Kalman method (mkf, skf, kf, ukf), and when
        ``prior_var_cap`` is given to mkf, skf or kf.

    Notes
    -----
    Kalman methods: step k -> k+1 uses u(k) and y(k+1): predict with A_i of zone(k),
    gate (mkf only), update in Joseph form, then the backlash on ô(k+1) = C1 x̂1(k+1)
    gives zone(k+1). Particle methods: every particle runs the noisy system from k to
    k+1 and is weighted by y(k+1). The loop runs in the Rust core with the GIL released.
    """
    system = _check_system(system)
    method = _method(method)
    options = _options(method, dict(particles=particles, seed=seed, ess_threshold=ess_threshold,
                                     prior_var_cap=prior_var_cap))
    u_given, y_given = record_signals(u, y, system.dt)
    u = _checks.signal(u_given, "u")
    y = _checks.outputs(y_given, u.shape[0], system.p)
    start = _start(system, x0, P0, options)
    if isinstance(start, _ParticleStart):
        o = start.options
        out = _core.particle_estimate(system.core_model, method, u, y, start.mean, start.L0, start.LQ, o.particles,
                                      o.seed, o.ess_threshold)
    else:
        out = _core.estimate(system.core_model, method, u, y, start.x0, start.P0)
    return Estimate(method=method, x=out.x, P=out.P, zone=out.zone.astype(np.int8), v=out.v, updated=out.updated,
                    innovation=out.innovation, innovation_cov=out.innovation_cov, ess=out.ess)


@dataclasses.dataclass(frozen=True)
class FilterStep:
    """What :meth:`StreamingFilter.step` returns: the estimate at the new time k
    (``ess`` is the particle filters' effective sample size, NaN for the Kalman
    methods).

    One row of an :class:`Estimate`; each parameter is also the field of that name.

    Parameters
    ----------
    k : int
        The time step the estimate is for (0 before the first step).
    x : ndarray, shape (n,)
        The posterior estimate x̂(k).
    P : ndarray, shape (n, n)
        Its covariance P(k).
    zone : int
        zone(k) of the backlash run on the estimate: 1 rising, 2 memory, 3 falling;
        0 for "kf".
    v : float
        v̂(k), the estimated backlash output (for "kf": ô(k)).
    updated : bool
        Whether the last step used the measurement y(k) (False at k = 0).
    innovation : ndarray, shape (p,)
        y(k) - C x̂(k|k-1) of the last step; NaN where it was not updated.
    innovation_cov : ndarray, shape (p, p)
        Its covariance S(k); NaN where it was not updated.
    ess : float, default NaN
        The particle filters' effective sample size after the last weight update;
        NaN for the Kalman methods.
    """

    k: int
    x: NDArray[np.float64]
    P: NDArray[np.float64]
    zone: int
    v: float
    updated: bool
    innovation: NDArray[np.float64]
    innovation_cov: NDArray[np.float64]
    ess: float = float("nan")


class StreamingFilter:
    """A filter run one sample at a time or chunk by chunk, for real-time use and for
    records too long to hold in memory.

    Holds exactly the filter state (x̂, P, the backlash memory; for pf and rbpf the
    cloud and its random number generator) in the Rust core. Fed the same data, it
    reproduces :func:`estimate` exactly, bit for bit: :meth:`step` row by row,
    :meth:`run` chunk after chunk, and rows 1.. of ``estimate()`` over the whole record
    are the same numbers (row 0 of ``estimate()`` is :meth:`current` before the first
    step).

    *Saving, copying, resuming.* A filter pickles and deep-copies with its whole state
    (particles and random state included), and ``copy.copy`` is a real copy too: the
    copy and the original then step on independently, and each continues exactly as
    the original would have. :meth:`checkpoint` gives the state as bytes and
    :meth:`from_checkpoint` makes a filter of them again, checking the format version,
    the checksum and that the checkpoint was made for the given system
    (``sandlash.io.save_checkpoint`` / ``load_checkpoint`` put it in a file).

    *Threads.* Every call (a step with the state it reaches, a chunk, a read, a copy)
    is one call into the core under the filter's lock, so it is never torn; a call
    while another thread is inside one on the same filter (a chunk, or a particle
    filter's step, which release the GIL) raises RuntimeError saying so and changes
    nothing. Give each thread its own copy.

    Parameters
    ----------
    system : SandwichSystem
        The model the filter uses (with its Q and R).
    method : {"mkf", "skf", "kf", "ukf", "pf", "rbpf"}
        The filter, default "mkf" (as for :func:`estimate`).
    x0 : array_like, (n,), optional
        Prior mean x̂(0); default zeros.
    P0 : float, (n,) or (n, n), optional
        Prior covariance P(0) (scalar times I, diagonal, or matrix); default I; for
        the ukf, pf and rbpf with its eigenvalues clipped to ``prior_var_cap``.
    particles : int, optional
        pf and rbpf only: number of particles, 1 .. ``MAX_PARTICLES`` (default 1000
        for pf, 200 for rbpf).
    seed : int, optional
        pf and rbpf only: seed (>= 0, below 2**64) of the filter's random numbers;
        default 0. The same seed gives, step for step, the same numbers as
        :func:`estimate`.
    ess_threshold : float, optional
        pf and rbpf only: resample when the effective sample size falls below this
        fraction of the particles, in (0, 1]; default 0.5.
    prior_var_cap : float, optional
        As for :func:`estimate` (ukf, pf and rbpf): the largest eigenvalue of P0 the
        filter starts from; default 1.0.

    Examples
    --------
    >>> f = StreamingFilter(system, "mkf", x0=x0, P0=P0)  # doctest: +SKIP
    >>> for k in range(N - 1):                           # doctest: +SKIP
    ...     est = f.step(u[k], y[k + 1])

    A long record in chunks (``u_prev`` row i is u(k) for y(k+1) in row i of ``y``):

    >>> f = StreamingFilter(system, "kf", x0=x0, P0=P0)   # doctest: +SKIP
    >>> rows = [f.current()]                             # doctest: +SKIP
    >>> for a in range(1, N, 10000):                     # doctest: +SKIP
    ...     rows.append(f.run(u[a - 1:a + 9999], y[a:a + 10000]))
    """

    __slots__ = ("_system", "_method", "_f")

    def __init__(self, system: SandwichSystem, method: str = "mkf", *, x0: Optional[ArrayLike] = None,
                 P0: Optional[ArrayLike] = None, particles: Optional[int] = None, seed: Optional[int] = None,
                 ess_threshold: Optional[float] = None, prior_var_cap: Optional[float] = None) -> None:
        self._system = _check_system(system)
        self._method = _method(method)
        options = _options(self._method, dict(particles=particles, seed=seed, ess_threshold=ess_threshold,
                                              prior_var_cap=prior_var_cap))
        start = _start(self._system, x0, P0, options)
        self._f: Union[_core.CoreFilter, _core.CoreParticleFilter]
        if isinstance(start, _ParticleStart):
            o = start.options
            self._f = _core.CoreParticleFilter(self._system.core_model, self._method, start.mean, start.L0, start.LQ,
                                               o.particles, o.seed, o.ess_threshold)
        else:
            self._f = _core.CoreFilter(self._system.core_model, self._method, start.x0, start.P0)

    @property
    def system(self) -> SandwichSystem:
        """The model the filter runs with, as given to the constructor."""
        return self._system

    @property
    def method(self) -> str:
        """The filter's method name, one of :data:`METHODS`."""
        return self._method

    def _cloud(self, name: str) -> _core.CoreParticleFilter:
        f = self._f
        if not isinstance(f, _core.CoreParticleFilter):
            raise ValueError(f"{name}: only the particle filters {', '.join(PARTICLE_METHODS)} have particles, "
                             f"not method {self._method!r}")
        return f

    @property
    def particle_states(self) -> NDArray[np.float64]:
        """pf and rbpf only: the particles' states at the current k, (particles, n) --
        [x1; x2] for pf, [x1; m2] (x1 and the Kalman mean of x2) for rbpf -- after
        the last step's resampling when it resampled. A fresh array at every call."""
        return np.asarray(self._cloud("particle_states").particle_states)

    @property
    def weights(self) -> NDArray[np.float64]:
        """pf and rbpf only: the particles' normalised weights, (particles,), in the
        order of :attr:`particle_states`."""
        return np.asarray(self._cloud("weights").weights)

    @property
    def resampled(self) -> bool:
        """pf and rbpf only: whether the last step resampled the cloud."""
        return bool(self._cloud("resampled").resampled)

    @property
    def ancestors(self) -> NDArray[np.uint32]:
        """pf and rbpf only: for each particle the index (before the resampling) of
        the particle it was copied from at the last resampling, (particles,) uint32;
        meaningful when :attr:`resampled`."""
        return np.asarray(self._cloud("ancestors").ancestors)

    @property
    def conditional_cov(self) -> NDArray[np.float64]:
        """rbpf only: the covariance P2 of x2 given a particle (the same for every
        particle), (n2, n2)."""
        f = self._cloud("conditional_cov")
        if self._method != "rbpf":
            raise ValueError(f"conditional_cov: only rbpf has a conditional covariance, not method {self._method!r}")
        n2 = self._system.n2
        return np.asarray(f.conditional_cov).reshape(n2, n2)

    def state(self) -> FilterStep:
        """The current estimate.

        Returns
        -------
        FilterStep
            The estimate at the filter's current time k.
        """
        return _row(*self._f.current())

    def current(self) -> Estimate:
        """The estimate now, as a one-row :class:`Estimate`.

        Returns
        -------
        Estimate
            One row: the state at the filter's current time k (before any step, the
            prior: row 0 of :func:`estimate`), so that ``current()`` followed by
            :meth:`run` chunk after chunk gives the rows of ``estimate()``.
        """
        return self._estimate(self._f.current()[1])

    def run(self, u_prev: ArrayLike, y: ArrayLike) -> Estimate:
        """Advances N steps, one per row: row i steps with u_prev[i] and y[i].

        The loop runs in the Rust core, with the GIL released. The rows are bit for bit
        those that :meth:`step` gives called row by row, and, chunk after chunk, rows
        1.. of :func:`estimate` over the whole record (where ``u_prev`` is u shifted by
        one: the chunk of rows a..b of y goes with u[a-1..b-1]).

        Parameters
        ----------
        u_prev : array_like, (N,)
            Row i is the input u(k) of the step to k+1 (finite).
        y : array_like, (N, p) or (N,) when p = 1
            Row i is the measurement y(k+1); NaN marks a missing component, and a row
            with none observed only predicts.

        Returns
        -------
        Estimate
            N rows; row i is the estimate after step i (``ess`` is NaN for the Kalman
            methods). An empty chunk gives an empty Estimate.

        Raises
        ------
        ValueError
            For a bad ``u_prev`` or ``y`` (naming the row), before any step. A step
            that fails in the core (a numerical failure) raises after the rows before
            it were taken: the filter then stands at the last good row (see ``k``).
        """
        u = _checks.signal(u_prev, "u_prev")
        y_ = _checks.outputs(y, u.shape[0], self._system.p)
        return self._estimate(self._f.run(u, y_))

    def _estimate(self, out: _core.EstimateResult) -> Estimate:
        return Estimate(method=self._method, x=out.x, P=out.P, zone=out.zone.astype(np.int8), v=out.v,
                        updated=out.updated, innovation=out.innovation, innovation_cov=out.innovation_cov, ess=out.ess)

    @property
    def k(self) -> int:
        """The time step of the current estimate (0 before the first step)."""
        return int(self._f.k)

    def checkpoint(self) -> bytes:
        """The filter's whole state as bytes, to resume it later or elsewhere.

        Returns
        -------
        bytes
            A checkpoint: a marker, the format version, the system's core model and the
            running filter's every field (for pf and rbpf the particles, their weights
            and the generator's state), and a checksum. :meth:`from_checkpoint` makes
            it a filter again that continues bit for bit.
        """
        return bytes(self._f.checkpoint())

    @classmethod
    def from_checkpoint(cls, data: bytes, system: SandwichSystem) -> StreamingFilter:
        """The filter a :meth:`checkpoint` was taken of, ready to continue.

        Parameters
        ----------
        data : bytes
            What :meth:`checkpoint` returned.
        system : SandwichSystem
            The system the filter was made for: the checkpoint must hold the same core
            model, bit for bit.

        Returns
        -------
        StreamingFilter
            A filter in the state of the checkpoint; stepped with the same data it gives
            the numbers the original would have given.

        Raises
        ------
        ValueError
            When ``data`` is not a checkpoint, has another format version, is corrupted
            (its checksum), holds a tracker, or was made for another model (naming the
            first field that differs).
        """
        system = _check_system(system)
        core = _core.restore(bytes(data), system.core_model)
        if not isinstance(core, (_core.CoreFilter, _core.CoreParticleFilter)):
            raise ValueError("checkpoint holds a backlash tracker, not a filter: use sandlash.StreamingTracker.from_checkpoint")
        return cls._wrap(system, core)

    @classmethod
    def _wrap(cls, system: SandwichSystem, core: Union[_core.CoreFilter, _core.CoreParticleFilter]) -> StreamingFilter:
        f = cls.__new__(cls)
        f._system = system
        f._method = str(core.method)
        f._f = core
        return f

    def __getstate__(self) -> dict[str, object]:
        return {"system": self._system, "checkpoint": self.checkpoint()}

    def __setstate__(self, state: dict[str, object]) -> None:
        system, data = state["system"], state["checkpoint"]
        if not (isinstance(system, SandwichSystem) and isinstance(data, bytes)):
            raise ValueError("a pickled StreamingFilter holds its system and its checkpoint bytes")
        other = StreamingFilter.from_checkpoint(data, system)
        self._system, self._method, self._f = other._system, other._method, other._f

    def __copy__(self) -> StreamingFilter:
        return type(self)._wrap(self._system, copy.copy(self._f))

    def __deepcopy__(self, memo: dict[int, object]) -> StreamingFilter:
        return type(self)._wrap(copy.deepcopy(self._system, memo), copy.copy(self._f))

    def step(self, u_k: float, y_next: ArrayLike) -> FilterStep:
        """Advances from k to k+1 with the input u(k) and the measurement y(k+1).

        Parameters
        ----------
        u_k : float
            The input u(k), finite.
        y_next : float or array_like, (p,)
            The measurement y(k+1): a scalar when p = 1, else p values; NaN marks a
            missing component.

        Returns
        -------
        FilterStep
            The new estimate, at k + 1.
        """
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
        # the step and the state it reaches in one call: no other thread's step comes between
        return _row(*self._f.step_state(u_k, np.ascontiguousarray(y)))


def _row(k: int, out: _core.EstimateResult) -> FilterStep:
    """The :class:`FilterStep` of a one-row core result at time ``k``."""
    ess = float("nan") if out.ess is None else float(out.ess[0])
    return FilterStep(k=int(k), x=out.x[0], P=out.P[0], zone=int(out.zone[0]), v=float(out.v[0]),
                      updated=bool(out.updated[0]), innovation=out.innovation[0], innovation_cov=out.innovation_cov[0],
                      ess=ess)
