"""Online tracking of a slowly growing backlash, and the simulation of a wearing axis.

Gears and screws wear, and their backlash grows. :func:`track` follows the backlash
half-widths d1 and d2 (and, optionally, the falling slope m2) of a known sandwich
system from its input and output, together with the state, as a random walk:

    theta(k+1) = theta(k) + w_theta(k),   w_theta ~ N(0, diag(drift**2)),

with theta = (d1, d2[, m2]). The estimator is the augmented unscented filter ``ukf``
of :mod:`sandlash.estimators` with theta as further states, z = [x; v(k-1); o(k-1);
theta]: every sigma point runs the backlash with its own parameters (clipped to
d >= 0 and m2 >= ``M2_FLOOR`` m1 where the backlash is applied), so the output tells
it, through the zones, where the dead band's edges are. It runs in the Rust core
(``sandlash-core/src/track.rs``) with the GIL released.

The quantity to watch is the **gap** d1 + d2: the width of the dead band at v = 0,
in units of o (the rising line starts at o = v/m1 + d1, the falling one at
o = v/m2 - d2). :func:`first_alarm` reports the first step at which a lower
confidence bound of the gap exceeds a given width, so that a consistent tracker does
not alarm before the true gap has crossed it.

The tradeoff in ``drift`` (the random-walk standard deviation per step): a larger
drift follows a change faster (shorter lag) but averages fewer samples (a noisier
estimate, a wider band, a later alarm from the wider band); a smaller drift is
smoother and lags more behind a growing gap, which makes the estimate, and so the
alarm, late rather than early. ``docs/identification.md`` has the measurements behind the
default.

:func:`simulate_wear` simulates the noisy system with the half-widths changing from
step to step, in the order of paper-notes §4: the recursion of :func:`sandlash.simulate`,
run by the core with the backlash of each step (tests/reference.py keeps a plain numpy
loop to check it against).
"""

from __future__ import annotations

import copy
import dataclasses
import math
from typing import Any, Optional, Sequence, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _checks, _core
from .estimators import particle as _particle
from .frames import Record, record_signals, to_frame, track_columns
from .model import SandwichSystem, covariance
from .simulate import Seed, Trajectory, draw_noise, half_widths, trajectory

__all__ = ["Track", "track", "StreamingTracker", "first_alarm", "simulate_wear", "DEFAULT_DRIFT", "DEFAULT_D_STD0", "M2_FLOOR"]

# The random-walk standard deviation per step of d1 and d2 (units of o) used when none
# is given: measured on paper-xaxis with d1 growing 0.11 -> 0.20 over 20000 steps
# (docs/identification.md, examples/track_wear.py).
DEFAULT_DRIFT = 1e-4
# The prior standard deviation of d1 and d2 (and m2) around their starting values.
DEFAULT_D_STD0 = 0.02
# Smallest m2 a sigma point's backlash is run with, relative to m1.
M2_FLOOR = float(_core.M2_FLOOR)

_NAMES = ("d1", "d2", "m2")


@dataclasses.dataclass(frozen=True)
class Track:
    """The result of :func:`track`. Arrays are read-only; row k is time step k.

    Each parameter is also the field of that name.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Time of each sample, k * dt (a Record's own t when it was given one).
    d1, d2, m2 : ndarray, shape (N,)
        The posterior means of the backlash parameters (d1, d2 in units of o, m2
        dimensionless); a parameter that is not tracked stays at its starting value,
        with std 0.
    d1_std, d2_std, m2_std : ndarray, shape (N,)
        Their standard deviations, the square roots of the diagonal of ``theta_cov``.
    gap : ndarray, shape (N,)
        d1 + d2, the width of the dead band at v = 0 (units of o).
    gap_std : ndarray, shape (N,)
        Its standard deviation, sqrt(var d1 + var d2 + 2 cov(d1, d2)).
    theta_cov : ndarray, shape (N, 3, 3)
        The covariance of (d1, d2, m2).
    x : ndarray, shape (N, n)
        The state estimate; row 0 is the prior.
    P : ndarray, shape (N, n, n)
        Its covariance.
    zone : ndarray of int8, shape (N,)
        The zone (1 rising, 2 memory, 3 falling) of the backlash with the mean
        parameters, at the mean.
    v : ndarray, shape (N,)
        The estimated backlash output.
    updated : ndarray of bool, shape (N,)
        Whether y(k) was used.
    innovation : ndarray, shape (N, p)
        y(k) - C x̂(k|k-1) where updated, NaN elsewhere.
    innovation_cov : ndarray, shape (N, p, p)
        Its covariance where updated, NaN elsewhere.
    tracked : tuple of str
        The parameters that were states, in the order ("d1", "d2", "m2"): those with
        a non-zero ``d_std0`` or ``drift`` (m2 only with ``track_m2``).
    drift : ndarray, shape (3,)
        The random-walk standard deviation per step of (d1, d2, m2) used; m2's is 0
        when m2 was not tracked.
    """

    t: NDArray[np.float64]
    d1: NDArray[np.float64]
    d2: NDArray[np.float64]
    m2: NDArray[np.float64]
    d1_std: NDArray[np.float64]
    d2_std: NDArray[np.float64]
    m2_std: NDArray[np.float64]
    gap: NDArray[np.float64]
    gap_std: NDArray[np.float64]
    theta_cov: NDArray[np.float64]
    x: NDArray[np.float64]
    P: NDArray[np.float64]
    zone: NDArray[np.int8]
    v: NDArray[np.float64]
    updated: NDArray[np.bool_]
    innovation: NDArray[np.float64]
    innovation_cov: NDArray[np.float64]
    tracked: tuple[str, ...]
    drift: NDArray[np.float64]

    def __post_init__(self) -> None:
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
        return self.t.shape[0]

    def to_frame(self, alarm: Optional[float] = None, sigmas: float = 2.0, *, polars: bool = False) -> Any:
        """The tracked parameters as a DataFrame, with the columns ``sandlash track``
        writes.

        Parameters
        ----------
        alarm : float, optional
            An alarm width of the gap: adds the column ``alarm`` (True from the step
            :func:`first_alarm` names on), as ``sandlash track --alarm`` does.
        sigmas : float, default 2.0
            How many standard deviations below the gap the alarm's bound lies.
        polars : bool, default False
            A polars DataFrame instead of a pandas one.

        Returns
        -------
        pandas.DataFrame or polars.DataFrame
            N rows; ``k, t, d1, d1_std, d2, d2_std`` (``m2, m2_std`` when m2 was
            tracked), ``gap, gap_std`` (and ``alarm``).
        """
        return to_frame(*track_columns(self, alarm, sigmas), polars=polars)


def _number(value: Any, field: str) -> float:
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{field} must be a number, got {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{field} must be a number, got {value!r}") from None
    if not math.isfinite(x):
        raise ValueError(f"{field} is {x}, expected a finite number")
    return x


def _per_parameter(value: ArrayLike, count: int, field: str) -> NDArray[np.float64]:
    """A scalar (the same for every tracked parameter) or one value per tracked
    parameter (d1, d2[, m2]), finite and >= 0."""
    names = ", ".join(_NAMES[:count])
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{field} must be a number or {count} numbers ({names}), got {value!r}") from None
    if a.ndim == 0:
        a = np.full(count, float(a))
    if a.shape != (count,):
        raise ValueError(f"{field} must be a number or {count} numbers ({names}), got shape {a.shape}")
    for i, x in enumerate(a):
        if not math.isfinite(x):
            raise ValueError(f"{field}[{i}] ({_NAMES[i]}) is {x}, expected a finite number")
        if x < 0:
            raise ValueError(f"{field}[{i}] ({_NAMES[i]}) is {x}, expected >= 0")
    return a


def track(
    system: SandwichSystem,
    u: Union[ArrayLike, Record],
    y: Optional[ArrayLike] = None,
    *,
    drift: Union[float, Sequence[float]] = DEFAULT_DRIFT,
    track_m2: bool = False,
    x0: Optional[ArrayLike] = None,
    P0: Optional[ArrayLike] = None,
    d0: Optional[Sequence[float]] = None,
    m2_0: Optional[float] = None,
    d_std0: Union[float, Sequence[float]] = DEFAULT_D_STD0,
    prior_var_cap: Optional[float] = None,
) -> Track:
    """Tracks the backlash half-widths d1, d2 (and m2) over a record of u and y.

    Parameters
    ----------
    system : SandwichSystem
        The model: L1, L2, Q and R are taken as known; its backlash gives m1, v0 and
        the default starting values of d1, d2, m2.
    u : array_like, (N,), or Record
        Inputs, finite. u(N-1) is not used. Or a :class:`~sandlash.Record`, which
        carries u, y and t (y is then left out; the record's t, when it has one,
        must step by the system's ``dt`` and is the result's t).
    y : array_like, (N, p) or (N,) when p = 1
        Measurements; NaN marks a missing one; y(0) is not used. Required unless
        ``u`` is a Record.
    drift : float or sequence, default DEFAULT_DRIFT
        The random-walk standard deviation per step of the tracked parameters (d1 and
        d2 in units of o, m2 dimensionless): one number for all, or one per tracked
        parameter (d1, d2[, m2]). 0 tracks a constant.
    track_m2 : bool, default False
        Also track the falling slope m2 (m1 stays fixed: it sets the scale of v).
    x0, P0 : optional
        The state prior, as for :func:`sandlash.estimate` (default zeros and I); P0's
        eigenvalues are clipped to at most ``prior_var_cap`` as for the ukf.
    d0 : (2,) sequence, optional
        Starting values (prior means) of (d1, d2), >= 0; default the system's.
    m2_0 : float, optional
        Starting value of m2 (> 0); default the system's.
    d_std0 : float or sequence, default DEFAULT_D_STD0
        Prior standard deviation of the tracked parameters around their starting
        values: one number for all, or one per tracked parameter. A parameter with
        ``d_std0`` and ``drift`` both 0 is held fixed (and is not a state).
    prior_var_cap : float, optional
        Largest prior variance of the state x (> 0); default 1.0, as for the ukf.

    Returns
    -------
    Track
        N rows: the parameters' means and standard deviations, the gap d1 + d2 with
        its standard deviation, the state estimate with its covariance, zone, v and
        the innovations, and which parameters were tracked with what drift.

    Raises
    ------
    ValueError
        For a bad argument, naming it.
    """
    start = _start(system, drift=drift, track_m2=track_m2, x0=x0, P0=P0, d0=d0, m2_0=m2_0, d_std0=d_std0,
                   prior_var_cap=prior_var_cap)
    t = u.t if isinstance(u, Record) else None
    u_given, y_given = record_signals(u, y, system.dt)
    u = _checks.signal(u_given, "u")
    y = _checks.outputs(y_given, u.shape[0], system.p)
    out = _core.track(system.core_model, u, y, start.x0, start.P0, start.theta0, start.theta_cov0, start.q_theta,
                      start.track_m2)
    if t is None:
        t = np.arange(u.shape[0], dtype=np.float64) * system.dt
    return _result(t, out, start.tracked, start.drift)


@dataclasses.dataclass(frozen=True)
class _TrackStart:
    """The checked arguments of a tracker as the core takes them, and what the result
    reports of them."""

    x0: NDArray[np.float64]
    P0: NDArray[np.float64]
    theta0: tuple[float, float, float]
    theta_cov0: NDArray[np.float64]
    q_theta: tuple[float, float, float]
    track_m2: bool
    tracked: tuple[str, ...]
    drift: NDArray[np.float64]


def _start(system: SandwichSystem, *, drift: Union[float, Sequence[float]], track_m2: bool,
           x0: Optional[ArrayLike], P0: Optional[ArrayLike], d0: Optional[Sequence[float]], m2_0: Optional[float],
           d_std0: Union[float, Sequence[float]], prior_var_cap: Optional[float]) -> _TrackStart:
    """The one start-up path of :func:`track` and :class:`StreamingTracker`."""
    if not isinstance(system, SandwichSystem):
        raise ValueError(f"system must be a sandlash.SandwichSystem, got {type(system).__name__}")
    if not isinstance(track_m2, (bool, np.bool_)):
        raise ValueError(f"track_m2 must be True or False, got {track_m2!r}")
    count = 3 if track_m2 else 2
    x0 = _checks.state(x0, system.n, "x0")
    P0 = covariance(1.0 if P0 is None else P0, system.n, "P0", definite=False)
    P0 = _particle.sampling_prior(np.ascontiguousarray(P0), _particle.check_cap(prior_var_cap))
    b = system.backlash
    if d0 is None:
        d = np.array([b.d1, b.d2])
    else:
        try:
            d = np.array(d0, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"d0 must be two numbers (d1, d2), got {d0!r}") from None
        if d.shape != (2,):
            raise ValueError(f"d0 must be two numbers (d1, d2), got shape {d.shape}")
        for i, x in enumerate(d):
            if not math.isfinite(x) or x < 0:
                raise ValueError(f"d0[{i}] ({_NAMES[i]}) is {x}, expected a finite number >= 0")
    m2 = b.m2 if m2_0 is None else _number(m2_0, "m2_0")
    if not m2 > 0:
        raise ValueError(f"m2_0 is {m2}, expected > 0")
    sd = np.zeros(3)
    sd[:count] = _per_parameter(d_std0, count, "d_std0")
    dr = np.zeros(3)
    dr[:count] = _per_parameter(drift, count, "drift")
    q0, q1, q2 = (float(q) for q in dr ** 2)
    tracked = tuple(name for i, name in enumerate(_NAMES) if i < count and (sd[i] > 0 or dr[i] > 0))
    return _TrackStart(x0=x0, P0=np.ascontiguousarray(P0), theta0=(float(d[0]), float(d[1]), float(m2)),
                       theta_cov0=np.ascontiguousarray(np.diag(sd ** 2)), q_theta=(q0, q1, q2),
                       track_m2=bool(track_m2), tracked=tracked, drift=dr)


def _result(t: NDArray[np.float64], out: _core.TrackResult, tracked: tuple[str, ...], drift: NDArray[np.float64]) -> Track:
    """The :class:`Track` of the core's rows ``out`` at the times ``t``."""
    th, thc = out.theta, out.theta_cov
    std = np.sqrt(np.clip(np.diagonal(thc, axis1=1, axis2=2), 0.0, None))
    gap_var = thc[:, 0, 0] + thc[:, 1, 1] + 2.0 * thc[:, 0, 1]
    return Track(
        t=t,
        d1=np.ascontiguousarray(th[:, 0]), d2=np.ascontiguousarray(th[:, 1]), m2=np.ascontiguousarray(th[:, 2]),
        d1_std=np.ascontiguousarray(std[:, 0]), d2_std=np.ascontiguousarray(std[:, 1]),
        m2_std=np.ascontiguousarray(std[:, 2]),
        gap=th[:, 0] + th[:, 1], gap_std=np.sqrt(np.clip(gap_var, 0.0, None)), theta_cov=thc,
        x=out.x, P=out.P, zone=out.zone.astype(np.int8), v=out.v, updated=out.updated,
        innovation=out.innovation, innovation_cov=out.innovation_cov, tracked=tracked, drift=drift,
    )


class StreamingTracker:
    """The backlash tracker of :func:`track` run one sample at a time or chunk by chunk.

    Holds the tracker's state (x̂, P, the backlash memory, the parameters and their
    covariance) in the Rust core. Fed the same data it reproduces :func:`track` bit for
    bit: :meth:`step` row by row, :meth:`run` chunk after chunk and rows 1.. of
    ``track()`` over the whole record are the same numbers (row 0 of ``track()`` is
    :meth:`current` before the first step). Like :class:`sandlash.StreamingFilter` it
    pickles, copies (``copy.copy`` and ``copy.deepcopy`` are real copies) and resumes
    from a :meth:`checkpoint` bit for bit, and a call while another thread uses the same
    tracker raises RuntimeError.

    Parameters
    ----------
    system : SandwichSystem
        The model, as for :func:`track`.
    drift : float or sequence, default DEFAULT_DRIFT
        As for :func:`track`.
    track_m2 : bool, default False
        As for :func:`track`.
    x0, P0 : optional
        As for :func:`track`.
    d0 : (2,) sequence, optional
        As for :func:`track`.
    m2_0 : float, optional
        As for :func:`track`.
    d_std0 : float or sequence, default DEFAULT_D_STD0
        As for :func:`track`.
    prior_var_cap : float, optional
        As for :func:`track`.
    """

    __slots__ = ("_system", "_f", "_tracked", "_drift")

    def __init__(self, system: SandwichSystem, *, drift: Union[float, Sequence[float]] = DEFAULT_DRIFT,
                 track_m2: bool = False, x0: Optional[ArrayLike] = None, P0: Optional[ArrayLike] = None,
                 d0: Optional[Sequence[float]] = None, m2_0: Optional[float] = None,
                 d_std0: Union[float, Sequence[float]] = DEFAULT_D_STD0,
                 prior_var_cap: Optional[float] = None) -> None:
        start = _start(system, drift=drift, track_m2=track_m2, x0=x0, P0=P0, d0=d0, m2_0=m2_0, d_std0=d_std0,
                       prior_var_cap=prior_var_cap)
        self._f = _core.CoreTracker(system.core_model, start.x0, start.P0, start.theta0, start.theta_cov0,
                                    start.q_theta, start.track_m2)
        self._system = system
        self._tracked, self._drift = start.tracked, start.drift

    @property
    def system(self) -> SandwichSystem:
        """The model the tracker runs with."""
        return self._system

    @property
    def k(self) -> int:
        """The time step of the current estimate (0 before the first step)."""
        return int(self._f.k)

    def current(self) -> Track:
        """The estimate now, as a one-row :class:`Track`.

        Returns
        -------
        Track
            One row at the tracker's current time k (before any step: row 0 of
            :func:`track`).
        """
        k, out = self._f.current()
        return _result(np.array([k * self._system.dt]), out, self._tracked, self._drift)

    def step(self, u_k: float, y_next: ArrayLike) -> Track:
        """Advances from k to k+1 with the input u(k) and the measurement y(k+1).

        Parameters
        ----------
        u_k : float
            The input u(k), finite.
        y_next : float or array_like, (p,)
            The measurement y(k+1); NaN marks a missing component.

        Returns
        -------
        Track
            One row: the estimate at k + 1.
        """
        return self.run([u_k], np.reshape(np.asarray(y_next, dtype=np.float64), (1, self._system.p)))

    def run(self, u_prev: ArrayLike, y: ArrayLike) -> Track:
        """Advances N steps, one per row: row i steps with u_prev[i] and y[i].

        Parameters
        ----------
        u_prev : array_like, (N,)
            Row i is the input u(k) of the step to k+1 (finite).
        y : array_like, (N, p) or (N,) when p = 1
            Row i is the measurement y(k+1); NaN marks a missing component.

        Returns
        -------
        Track
            N rows; row i is the estimate after step i, at time (k + 1 + i) dt for the
            k before the call. Chunk after chunk, rows 1.. of :func:`track` over the
            whole record, bit for bit.
        """
        u = _checks.signal(u_prev, "u_prev")
        y_ = _checks.outputs(y, u.shape[0], self._system.p)
        k = int(self._f.k)
        out = self._f.run(u, y_)
        t = np.arange(k + 1, k + 1 + u.shape[0], dtype=np.float64) * self._system.dt
        return _result(t, out, self._tracked, self._drift)

    def checkpoint(self) -> bytes:
        """The tracker's whole state as bytes (see :meth:`sandlash.StreamingFilter.checkpoint`).

        Returns
        -------
        bytes
            A checkpoint that :meth:`from_checkpoint` makes a tracker of again.
        """
        return bytes(self._f.checkpoint())

    @classmethod
    def from_checkpoint(cls, data: bytes, system: SandwichSystem) -> StreamingTracker:
        """The tracker a :meth:`checkpoint` was taken of, ready to continue.

        Parameters
        ----------
        data : bytes
            What :meth:`checkpoint` returned.
        system : SandwichSystem
            The system the tracker was made for (the checkpoint must hold the same
            core model, bit for bit).

        Returns
        -------
        StreamingTracker
            A tracker in the state of the checkpoint; stepped with the same data it
            gives the numbers the original would have given.

        Raises
        ------
        ValueError
            When ``data`` is not a checkpoint, has another format version, is
            corrupted, holds a filter, or was made for another model.
        """
        if not isinstance(system, SandwichSystem):
            raise ValueError(f"system must be a sandlash.SandwichSystem, got {type(system).__name__}")
        core = _core.restore(bytes(data), system.core_model)
        if not isinstance(core, _core.CoreTracker):
            raise ValueError("checkpoint holds a filter, not a backlash tracker: use sandlash.StreamingFilter.from_checkpoint")
        return cls._wrap(system, core)

    @classmethod
    def _wrap(cls, system: SandwichSystem, core: _core.CoreTracker) -> StreamingTracker:
        t = cls.__new__(cls)
        t._system = system
        t._f = core
        # what the rows report: the tracked parameters and their drift, as the core holds them
        t._tracked = tuple(name for name, on in zip(_NAMES, core.tracked) if on)
        t._drift = np.sqrt(np.array(core.q_theta, dtype=np.float64))
        return t

    def __getstate__(self) -> dict[str, object]:
        return {"system": self._system, "checkpoint": self.checkpoint()}

    def __setstate__(self, state: dict[str, object]) -> None:
        system, data = state["system"], state["checkpoint"]
        if not (isinstance(system, SandwichSystem) and isinstance(data, bytes)):
            raise ValueError("a pickled StreamingTracker holds its system and its checkpoint bytes")
        other = StreamingTracker.from_checkpoint(data, system)
        self._system, self._f, self._tracked, self._drift = system, other._f, other._tracked, other._drift

    def __copy__(self) -> StreamingTracker:
        return type(self)._wrap(self._system, copy.copy(self._f))

    def __deepcopy__(self, memo: dict[int, object]) -> StreamingTracker:
        return type(self)._wrap(copy.deepcopy(self._system, memo), copy.copy(self._f))


def first_alarm(result: Track, width: float, sigmas: float = 2.0) -> Optional[int]:
    """The first step k at which the gap exceeds ``width`` with confidence:
    ``gap[k] - sigmas * gap_std[k] > width``; None if it never does.

    A lower confidence bound rather than the estimate itself, so that the alarm is
    not raised by noise before the true gap has crossed ``width`` (with sigmas = 2 a
    consistent tracker's bound lies above the true gap at about 2.3 % of the steps).

    Parameters
    ----------
    result : Track
        A tracker's result, from :func:`track`; its ``gap`` and ``gap_std`` are read.
    width : float
        The alarm width, in the units of the gap (units of o), finite.
    sigmas : float, default 2.0
        How many standard deviations below the estimate the bound lies, >= 0.

    Returns
    -------
    int or None
        The first row k of ``result`` with ``gap[k] - sigmas * gap_std[k] > width``
        (a step index, not a time); None when there is none.
    """
    if not isinstance(result, Track):
        raise ValueError(f"result must be a sandlash.track.Track, got {type(result).__name__}")
    width = _number(width, "width")
    sigmas = _number(sigmas, "sigmas")
    if sigmas < 0:
        raise ValueError(f"sigmas is {sigmas}, expected >= 0")
    above = np.flatnonzero(result.gap - sigmas * result.gap_std > width)
    return int(above[0]) if above.size else None


def simulate_wear(
    system: SandwichSystem,
    u: ArrayLike,
    *,
    d1: Optional[ArrayLike] = None,
    d2: Optional[ArrayLike] = None,
    seed: Seed = 0,
    x0: Optional[ArrayLike] = None,
) -> Trajectory:
    """Simulates the noisy system (and its clean twin) with the backlash half-widths
    d1[k], d2[k] of step k.

    The order at each k is that of paper-notes §4 (and of :func:`sandlash.simulate`):
    o(k) = C1 x1(k); zone(k), v(k) from the backlash with d1[k], d2[k] and the
    memory (o(k-1), v(k-1)); y(k) = C x(k) + c + r(k); x1(k+1) = A11 x1(k) + B11 u(k)
    + w1(k); x2(k+1) = A22 x2(k) + B22 v(k) + w2(k). The noise is drawn exactly as
    :func:`sandlash.simulate` draws it (w first, then r, from
    ``numpy.random.default_rng(seed)``), so with constant d1, d2 both give the same
    trajectory, bit for bit (both run the same loop in the core). m1, m2 and v0 are
    the system's.

    Parameters
    ----------
    system : SandwichSystem
        The system to simulate: its L1, L2, m1, m2, v0, Q and R are used, and its d1,
        d2 where ``d1``, ``d2`` are not given.
    u : array_like, (N,)
        The input, finite.
    d1, d2 : float or array_like (N,), optional
        The half-widths at each step, finite and >= 0; default the system's (constant).
    seed : int or numpy.random.Generator, default 0
        Source of the noise, as for :func:`sandlash.simulate` (a Generator is used as
        it is, and advanced).
    x0 : array_like, (n,), optional
        Initial state of both the noisy and the clean system; default zeros.

    Returns
    -------
    Trajectory
        As from :func:`sandlash.simulate`: N rows of the noisy system's x, y, o, v,
        zone, the clean twin's x_clean, y_clean (run with the same half-widths), and
        the noise w, r.
    """
    if not isinstance(system, SandwichSystem):
        raise ValueError(f"system must be a sandlash.SandwichSystem, got {type(system).__name__}")
    u = _checks.signal(u, "u")
    N = u.shape[0]
    x0 = _checks.state(x0, system.n, "x0")
    b = system.backlash
    d1 = half_widths(d1, b.d1, N, "d1")
    d2 = half_widths(d2, b.d2, N, "d2")
    w, r = draw_noise(system, N, seed)
    # the recursion of sandlash.simulate with the half-widths of each step, in the core
    out = _core.simulate_wear(system.core_model, u, x0, w, r, d1, d2)
    return trajectory(system, u, out, w, r)

