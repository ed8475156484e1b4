"""Simulation of a sandwich system with noise, and of its clean twin (paper-notes §4)."""

from __future__ import annotations

import dataclasses
from typing import Any, Optional, Union, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _checks, _core
from .frames import Record, to_frame, trajectory_columns
from .model import SandwichSystem

__all__ = ["Trajectory", "SimulationState", "simulate", "simulate_chunk", "noise_factor", "draw_noise", "trajectory"]

Seed = Union[int, np.random.Generator]


@dataclasses.dataclass(frozen=True)
class Trajectory:
    """A simulated record. Arrays are read-only; row k is time step k.

    Made by :func:`simulate` and :func:`sandlash.simulate_wear`; each parameter is also
    the field of that name.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Time of each sample, k * dt (in the units of the system's ``dt``).
    u : ndarray, shape (N,)
        The input u(k) (a copy of the one given).
    y : ndarray, shape (N, p)
        The measured output y(k) = C x(k) + c + r(k) = [Cy1 x1(k); C2 x2(k)] + c + r(k)
        (the L1-side rows first; C2 x2(k) + r(k) in the paper).
    x : ndarray, shape (N, n)
        The state [x1; x2] of the noisy system (the "actual" state), x(0) = x0.
    x_clean : ndarray, shape (N, n)
        The state of the same system from the same x0 without noise (w = r = 0).
    y_clean : ndarray, shape (N, p)
        The clean system's output C x_clean(k) + c, without measurement noise.
    o, v : ndarray, shape (N,)
        The backlash input o(k) = C1 x1(k) and output v(k) of the noisy system.
    zone : ndarray of int8, shape (N,)
        The backlash zone of the noisy system at each step: 1 rising, 2 memory,
        3 falling.
    w : ndarray, shape (N, n)
        The process noise used; row k drives x(k+1), so row N-1 is never applied.
    r : ndarray, shape (N, p)
        The measurement noise used, added to y(k).
    """

    t: NDArray[np.float64]
    u: NDArray[np.float64]
    y: NDArray[np.float64]
    x: NDArray[np.float64]
    x_clean: NDArray[np.float64]
    y_clean: NDArray[np.float64]
    o: NDArray[np.float64]
    v: NDArray[np.float64]
    zone: NDArray[np.int8]
    w: NDArray[np.float64]
    r: NDArray[np.float64]

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            getattr(self, f.name).setflags(write=False)

    def __setstate__(self, state: dict[str, object]) -> None:
        # unpickled arrays come back writable: read-only again, as the object was made
        _checks.set_frozen_state(self, state)

    @property
    def steps(self) -> int:
        """The number of samples N (rows of every array)."""
        return self.u.shape[0]

    def to_frame(self, system: SandwichSystem, *, polars: bool = False) -> Any:
        """The record as a DataFrame, with the columns ``sandlash simulate`` writes.

        Parameters
        ----------
        system : SandwichSystem
            The system it was simulated with (it names the states and outputs).
        polars : bool, default False
            A polars DataFrame instead of a pandas one.

        Returns
        -------
        pandas.DataFrame or polars.DataFrame
            N rows; the columns of :func:`sandlash.frames.trajectory_columns`
            (``k, t, u, y .., x1_1 .., clean_x1_1 .., o, v, zone``).
        """
        return to_frame(*trajectory_columns(self, system), polars=polars)


def noise_factor(cov: NDArray[np.float64]) -> NDArray[np.float64]:
    """A factor L with L L' = cov for a symmetric positive semidefinite ``cov``
    (Cholesky when it is definite, otherwise from the eigen-decomposition).

    Parameters
    ----------
    cov : (m, m) ndarray
        Symmetric positive semidefinite.

    Returns
    -------
    (m, m) ndarray
        L with L L' = cov: the lower Cholesky factor when ``cov`` is positive definite,
        otherwise V sqrt(max(lambda, 0)) from the eigenvalues lambda and eigenvectors V.
    """
    try:
        # numpy's stubs type the factor of a float64 matrix as floating[Any]; it is float64
        return cast("NDArray[np.float64]", np.linalg.cholesky(cov))
    except np.linalg.LinAlgError:
        lam, vec = np.linalg.eigh(cov)
        return vec * np.sqrt(np.clip(lam, 0.0, None))


def simulate(
    system: SandwichSystem,
    u: Union[ArrayLike, Record],
    *,
    seed: Seed = 0,
    x0: Optional[ArrayLike] = None,
    w: Optional[ArrayLike] = None,
    r: Optional[ArrayLike] = None,
) -> Trajectory:
    """Simulates the noisy system and its clean twin for N = len(u) steps.

    Order at each k (paper-notes §4): o(k) = C1 x1(k); zone(k), v(k) from the backlash;
    y(k) = C x(k) + c + r(k) (C = [[Cy1, 0], [0, C2]], c the offset); x1(k+1) =
    A11 x1(k) + B11 u(k) + w1(k);
    x2(k+1) = A22 x2(k) + B22 v(k) + w2(k). The noise is drawn from ``seed``:
    ``w = Z_w L_Q'`` and then ``r = Z_r L_R'`` with Z standard normal of shapes (N, n)
    and (N, p) from ``numpy.random.default_rng(seed)``, L from :func:`noise_factor`.

    Parameters
    ----------
    system : SandwichSystem
        The system to simulate; its Q and R are the covariances of the drawn noise, its
        ``dt`` the time step of ``t``.
    u : array_like, (N,), or Record
        The input, finite; or a :class:`~sandlash.Record`, whose u is taken (its t,
        when it has one, must step by the system's ``dt``).
    seed : int or numpy.random.Generator, default 0
        Source of the noise. A Generator is used as it is (and advanced).
    x0 : array_like, (n,), optional
        Initial state x(0) of both the noisy and the clean system; default zeros.
    w, r : array_like, optional
        Explicit noise sequences, (N, n) and (N, p), instead of drawn ones (both or
        neither).

    Returns
    -------
    Trajectory
        N rows: the noisy system's x, y, o, v, zone, the clean twin's x_clean, y_clean,
        and the noise w, r that was used.
    """
    if not isinstance(system, SandwichSystem):
        raise ValueError(f"system must be a sandlash.SandwichSystem, got {type(system).__name__}")
    if isinstance(u, Record):
        u.check_dt(system.dt)
        u = u.u
    u = _checks.signal(u, "u")
    N, n, p = u.shape[0], system.n, system.p
    x0 = _checks.state(x0, n, "x0")
    if (w is None) != (r is None):
        raise ValueError("give both w and r, or neither")
    if w is None:
        w, r = draw_noise(system, N, seed)
    assert r is not None  # given together with w (checked above) or drawn with it
    w = _noise(w, N, n, "w")
    r = _noise(r, N, p, "r")
    out = _core.simulate(system.core_model, u, x0, w, r)
    return trajectory(system, u, out, w, r)


@dataclasses.dataclass(frozen=True)
class SimulationState:
    """Where a simulation stands between two steps: what the next step starts from.

    A record simulated chunk after chunk with :func:`simulate_chunk`, each chunk
    starting from the state the one before it ended in and given its own rows of u, w
    and r, is bit for bit the record :func:`simulate` makes in one call with the
    whole u, w and r. Each parameter is also the field of that name.

    Parameters
    ----------
    k : int
        The time step the state is at (the number of steps taken; 0 at the start).
    x : ndarray, shape (n,)
        x(k) of the noisy system.
    x_clean : ndarray, shape (n,)
        x(k) of the clean twin.
    o_prev, v_prev : float
        The noisy system's backlash memory, o(k-1) and v(k-1); at k = 0 o_prev is NaN
        (unknown: the first step takes o(-1) = o(0)) and v_prev the backlash's v0.
    o_prev_clean, v_prev_clean : float
        The same for the clean twin.
    """

    k: int
    x: NDArray[np.float64]
    x_clean: NDArray[np.float64]
    o_prev: float
    v_prev: float
    o_prev_clean: float
    v_prev_clean: float

    def __post_init__(self) -> None:
        self.x.setflags(write=False)
        self.x_clean.setflags(write=False)

    def __setstate__(self, state: dict[str, object]) -> None:
        # unpickled arrays come back writable: read-only again, as the object was made
        _checks.set_frozen_state(self, state)

    @classmethod
    def start(cls, system: SandwichSystem, x0: Optional[ArrayLike] = None) -> SimulationState:
        """The state at k = 0 that :func:`simulate` starts from.

        Parameters
        ----------
        system : SandwichSystem
            The system to simulate (its backlash gives v(-1) = v0).
        x0 : array_like, (n,), optional
            x(0) of both the noisy and the clean system; default zeros.

        Returns
        -------
        SimulationState
            k = 0, x = x_clean = x0, o_prev unknown (NaN), v_prev = v0.
        """
        if not isinstance(system, SandwichSystem):
            raise ValueError(f"system must be a sandlash.SandwichSystem, got {type(system).__name__}")
        x = _checks.state(x0, system.n, "x0")
        v0 = float(system.backlash.v0)
        return cls(k=0, x=x, x_clean=x.copy(), o_prev=float("nan"), v_prev=v0, o_prev_clean=float("nan"),
                   v_prev_clean=v0)

    def _to_core(self, n: int) -> _core.SimulationState:
        """This state as the binding takes it, checked to be for n states."""
        if self.x.shape != (n,) or self.x_clean.shape != (n,):
            raise ValueError(f"start.x and start.x_clean must have {n} entries (n1 + n2), got shapes "
                             f"{self.x.shape} and {self.x_clean.shape}")
        return _core.SimulationState(np.ascontiguousarray(self.x), np.ascontiguousarray(self.x_clean), self.o_prev,
                                     self.v_prev, self.o_prev_clean, self.v_prev_clean)

    @classmethod
    def _after(cls, k: int, end: _core.SimulationState) -> SimulationState:
        """The state a core simulation ended in (its ``end``), at time step ``k``."""
        return cls(k=k, x=np.array(end.x), x_clean=np.array(end.x_clean), o_prev=float(end.o_prev),
                   v_prev=float(end.v_prev), o_prev_clean=float(end.o_prev_clean), v_prev_clean=float(end.v_prev_clean))


def simulate_chunk(system: SandwichSystem, u: ArrayLike, w: ArrayLike, r: ArrayLike, *,
                   start: SimulationState, d1: Optional[ArrayLike] = None,
                   d2: Optional[ArrayLike] = None) -> tuple[Trajectory, SimulationState]:
    """Simulates the next N = len(u) steps from where ``start`` stands, with given noise.

    The recursion of :func:`simulate` (paper-notes §4) from the state ``start`` instead
    of from x0 at k = 0: the chunks of a record, each from the state the one before it
    ended in, with the record's rows of u, w and r split the same way, give bit for bit
    the rows :func:`simulate` gives in one call (the caller draws the noise, for
    example with :func:`draw_noise` from one Generator chunk after chunk). With ``d1``
    or ``d2`` given it is the recursion of :func:`sandlash.simulate_wear`, with the
    half-widths of each step of the chunk.

    Parameters
    ----------
    system : SandwichSystem
        The system to simulate.
    u : array_like, (N,)
        The input of the chunk's steps, finite.
    w : array_like, (N, n)
        The process noise: row i drives the step from row i to row i + 1 (the last row
        drives the first step of the next chunk).
    r : array_like, (N, p)
        The measurement noise, added to y of each row.
    start : SimulationState
        Where the simulation stands: :meth:`SimulationState.start` for the first chunk,
        the returned state for each next one.
    d1, d2 : float or array_like (N,), optional
        The backlash half-widths of each step of the chunk (a wearing gear), finite and
        >= 0; default the system's. m1, m2 and v0 are the system's.

    Returns
    -------
    trajectory : Trajectory
        N rows, at the times (start.k + i) dt.
    next_start : SimulationState
        The state after the chunk's last step, to start the next chunk from.
    """
    if not isinstance(system, SandwichSystem):
        raise ValueError(f"system must be a sandlash.SandwichSystem, got {type(system).__name__}")
    if not isinstance(start, SimulationState):
        raise ValueError(f"start must be a sandlash.SimulationState, got {type(start).__name__}")
    u = _checks.signal(u, "u")
    N = u.shape[0]
    w = _noise(w, N, system.n, "w")
    r = _noise(r, N, system.p, "r")
    if d1 is None and d2 is None:
        out = _core.simulate_from(system.core_model, u, start._to_core(system.n), w, r, k0=start.k)
    else:
        b = system.backlash
        out = _core.simulate_wear_from(system.core_model, u, start._to_core(system.n), w, r,
                                       half_widths(d1, b.d1, N, "d1"), half_widths(d2, b.d2, N, "d2"), k0=start.k)
    traj = trajectory(system, u, out, w, r, k0=start.k)
    return traj, SimulationState._after(start.k + N, out.end)


def draw_noise(system: SandwichSystem, steps: int,
               seed: Seed = 0) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The noise :func:`simulate` draws: ``w = Z_w L_Q'`` and then ``r = Z_r L_R'``, Z
    standard normal of shapes (N, n) and (N, p) for N = ``steps``, from ``seed``.

    Parameters
    ----------
    system : SandwichSystem
        Its Q and R are the noise's covariances.
    steps : int
        Number of samples N.
    seed : int or numpy.random.Generator, default 0
        A Generator is used as it is (and advanced).

    Returns
    -------
    w : (N, n) ndarray
        Process noise with covariance Q in each row, drawn first.
    r : (N, p) ndarray
        Measurement noise with covariance R in each row, drawn after ``w``.
    """
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    w = rng.standard_normal((steps, system.n)) @ noise_factor(system.Q).T
    r = rng.standard_normal((steps, system.p)) @ noise_factor(system.R).T
    return np.ascontiguousarray(w), np.ascontiguousarray(r)


def trajectory(system: SandwichSystem, u: NDArray[np.float64], out: _core.SimulateResult, w: NDArray[np.float64],
               r: NDArray[np.float64], k0: int = 0) -> Trajectory:
    """The :class:`Trajectory` of a core simulation (``sandlash._core.simulate`` or
    ``simulate_wear``) of ``system`` with the input ``u`` and the noise ``w``, ``r``.

    Parameters
    ----------
    system : SandwichSystem
        The simulated system (its ``dt`` gives the time axis).
    u : (N,) ndarray
        The input (copied into the trajectory).
    out : sandlash._core.SimulateResult
        What the core returned.
    w, r : (N, n) and (N, p) ndarrays
        The noise the core was given.
    k0 : int, default 0
        The time step of the first row (for a chunk of a longer record).

    Returns
    -------
    Trajectory
        The core's arrays with the time axis k * dt (k from ``k0``), a copy of ``u``
        and the given ``w``, ``r`` (zone as int8).
    """
    N = u.shape[0]
    return Trajectory(t=np.arange(k0, k0 + N, dtype=np.float64) * system.dt, u=u.copy(), y=out.y, x=out.x, x_clean=out.x_clean,
                      y_clean=out.y_clean, o=out.o, v=out.v, zone=out.zone.astype(np.int8), w=w, r=r)


def _noise(value: ArrayLike, N: int, size: int, field: str) -> NDArray[np.float64]:
    a = np.array(value, dtype=np.float64)
    if a.ndim == 1 and size == 1:
        a = a[:, None]
    if a.shape != (N, size):
        raise ValueError(f"{field} must have shape ({N}, {size}), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{field} must be finite")
    return np.ascontiguousarray(a)


def half_widths(value: Optional[ArrayLike], default: float, N: int, field: str) -> NDArray[np.float64]:
    """A backlash half-width per step (``simulate_chunk``'s and ``simulate_wear``'s d1,
    d2): a number or N numbers, each finite and >= 0.

    Parameters
    ----------
    value : float or (N,) array_like or None
        The half-widths; None gives ``default`` at every step.
    default : float
        The value for None.
    N : int
        The number of steps.
    field : str
        The argument's name, for the messages.

    Returns
    -------
    (N,) ndarray
        One half-width per step, C-contiguous.

    Raises
    ------
    ValueError
        For a value that is not a number or N numbers, or one that is not finite or is
        negative (naming the first such step).
    """
    if value is None:
        return np.full(N, float(default))
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{field} must be a number or an array of {N} numbers, got {value!r}") from None
    if a.ndim == 0:
        a = np.full(N, float(a))
    if a.shape != (N,):
        raise ValueError(f"{field} must be a number or an array of length N = {N} (one per step), got shape {a.shape}")
    bad = ~np.isfinite(a) | (a < 0)
    if bad.any():
        k = int(np.argmax(bad))
        raise ValueError(f"{field}[{k}] is {a[k]}, expected a finite number >= 0")
    return np.ascontiguousarray(a)
