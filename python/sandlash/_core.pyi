"""Typed description of ``sandlash._core``, the Rust core's Python binding
(crates/sandlash-py). Written by hand; tests/test_stub.py checks that it names exactly
what the built module defines, with the same parameter names.

Every array argument must be a C-contiguous float64 numpy array of the shape given;
results are fresh numpy arrays. Errors of the core arrive as the five exceptions
below (the binding refuses an argument it cannot convert with a TypeError).

The streaming classes (CoreFilter, CoreParticleFilter, CoreTracker) hold their state
behind a lock: a call while another thread uses the same object raises RuntimeError
saying so. Each has ``run(u, y)``: row i of the result is the state after the step with
u[i] and y[i], bit for bit what ``step`` row by row and rows 1.. of the batch function
over the whole record give. ``checkpoint()`` is the whole state as bytes (the model's
description and the running filter's every field, a format version and a checksum);
:func:`restore` makes it an object again; pickling, ``copy.copy`` and
``copy.deepcopy`` go through the same state and give independent copies.
"""

from typing import Callable, Optional, Union, final

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]

MAX_STATES: int
"""Largest number of states n1 + n2 of a model."""
MAX_OUTPUTS: int
"""Largest number of measured outputs p."""
MAX_PARTICLES: int
"""Largest number of particles of a particle filter."""
M2_FLOOR: float
"""The model floor of the falling slope: estimates run the backlash with m2 >= M2_FLOOR m1."""

class DimensionError(ValueError):
    """An array has the wrong shape or exceeds the core's capacity."""

class NonFiniteError(ValueError):
    """A value that must be finite is NaN or infinite."""

class InvalidParameterError(ValueError):
    """A parameter violates its constraint."""

class NumericalError(ArithmeticError):
    """A matrix lost positive definiteness during a run."""

class DivergenceError(NumericalError):
    """A run diverged: a value it computes became non-finite at a step."""

@final
class SwitchedMatrices:
    """The switched model of a :class:`CoreModel`: A_i of zones 1-3, the KF's cascade
    A_kf, B, C, and eta_i (eta2 multiplies v(k-1))."""

    @property
    def A1(self) -> F64: ...
    @property
    def A2(self) -> F64: ...
    @property
    def A3(self) -> F64: ...
    @property
    def A_kf(self) -> F64: ...
    @property
    def B(self) -> F64: ...
    @property
    def C(self) -> F64: ...
    @property
    def eta1(self) -> F64: ...
    @property
    def eta2(self) -> F64: ...
    @property
    def eta3(self) -> F64: ...

@final
class CoreModel:
    """A checked sandwich system with its switched model."""

    def __init__(
        self,
        a11: F64,
        b11: F64,
        c1: F64,
        backlash: tuple[float, float, float, float, float],
        a22: F64,
        b22: F64,
        c2: F64,
        q: F64,
        r: F64,
        cy1: F64 | None = None,
        offset: F64 | None = None,
    ) -> None:
        """A11 (n1, n1), B11 (n1,), C1 (n1,), backlash (m1, m2, d1, d2, v0), A22 (n2, n2),
        B22 (n2,), C2 (p - p1, n2), Q (n, n), R (p, p); optional Cy1 (p1, n1), the rows
        of the outputs over x1 (listed first; none by default), and the output offset
        (p,) (zeros by default). p = p1 + the rows of C2."""
    def switched(self) -> SwitchedMatrices:
        """The A_i, A_kf, B, C and eta_i of the switched model."""
    def __reduce__(self) -> tuple[type[CoreModel], tuple[F64, F64, F64, tuple[float, float, float, float, float], F64, F64, F64, F64, F64, F64, F64]]:
        """Pickles as the constructor's arguments (rebuilt bit for bit)."""

@final
class SimulationState:
    """Where a simulation stands between two steps (o NaN before the first step)."""

    def __init__(self, x: F64, x_clean: F64, o_prev: float, v_prev: float, o_prev_clean: float,
                 v_prev_clean: float) -> None: ...
    @property
    def x(self) -> F64:
        """(n,) x(k) of the noisy system."""
    @property
    def x_clean(self) -> F64:
        """(n,) x(k) of the clean twin."""
    @property
    def o_prev(self) -> float:
        """o(k-1) of the noisy system (NaN at k = 0)."""
    @property
    def v_prev(self) -> float:
        """v(k-1) of the noisy system."""
    @property
    def o_prev_clean(self) -> float:
        """o(k-1) of the clean twin."""
    @property
    def v_prev_clean(self) -> float:
        """v(k-1) of the clean twin."""

@final
class BacklashResult:
    """What :func:`backlash_apply` returns."""

    @property
    def v(self) -> F64:
        """(N,) the backlash output v(k)."""
    @property
    def zone(self) -> NDArray[np.uint8]:
        """(N,) the zone code: 1 rising, 2 memory, 3 falling."""

@final
class SimulateResult:
    """What :func:`simulate` and :func:`simulate_wear` return, N rows each."""

    @property
    def x(self) -> F64:
        """(N, n) the noisy system's state."""
    @property
    def y(self) -> F64:
        """(N, p) its output with measurement noise."""
    @property
    def x_clean(self) -> F64:
        """(N, n) the clean twin's state (w = r = 0)."""
    @property
    def y_clean(self) -> F64:
        """(N, p) the clean twin's output."""
    @property
    def o(self) -> F64:
        """(N,) the noisy system's backlash input."""
    @property
    def v(self) -> F64:
        """(N,) its backlash output."""
    @property
    def zone(self) -> NDArray[np.uint8]:
        """(N,) its backlash zone (1, 2, 3)."""
    @property
    def end(self) -> SimulationState:
        """The state after the last step, to continue from (:func:`simulate_from`)."""

@final
class EstimateResult:
    """What :func:`estimate` and :func:`particle_estimate` return, N rows each."""

    @property
    def x(self) -> F64:
        """(N, n) the estimate x̂(k)."""
    @property
    def P(self) -> F64:
        """(N, n, n) its covariance."""
    @property
    def zone(self) -> NDArray[np.uint8]:
        """(N,) the estimated zone (0 for the kf)."""
    @property
    def v(self) -> F64:
        """(N,) the estimated backlash output."""
    @property
    def updated(self) -> NDArray[np.bool_]:
        """(N,) whether y(k) was used."""
    @property
    def innovation(self) -> F64:
        """(N, p) the innovation, NaN where not used."""
    @property
    def innovation_cov(self) -> F64:
        """(N, p, p) its covariance, NaN where not used."""
    @property
    def ess(self) -> Optional[F64]:
        """(N,) the particle filters' effective sample size; None for the Kalman methods."""

@final
class TrackResult:
    """What :func:`track` returns, N rows each."""

    @property
    def x(self) -> F64: ...
    @property
    def P(self) -> F64: ...
    @property
    def zone(self) -> NDArray[np.uint8]: ...
    @property
    def v(self) -> F64: ...
    @property
    def updated(self) -> NDArray[np.bool_]: ...
    @property
    def innovation(self) -> F64: ...
    @property
    def innovation_cov(self) -> F64: ...
    @property
    def theta(self) -> F64:
        """(N, 3) the mean of (d1, d2, m2)."""
    @property
    def theta_cov(self) -> F64:
        """(N, 3, 3) its covariance."""

@final
class RecursivePlsResult:
    """What :func:`recursive_pls` returns."""

    @property
    def p(self) -> F64:
        """(size,) the final regression parameters."""
    @property
    def history(self) -> F64:
        """(passes * N, size) the parameters after each update, NaN where none was made."""
    @property
    def updated(self) -> NDArray[np.bool_]:
        """(passes * N,) which rows of ``history`` hold an update."""
    @property
    def residual_rms(self) -> F64:
        """(passes,) the RMS of the a-priori residuals of each pass."""

@final
class CoreFilter:
    """A running mkf, skf, kf or ukf."""

    def __init__(self, model: CoreModel, method: str, x0: F64, p0: F64) -> None: ...
    def step(self, u: float, y: F64) -> bool:
        """One step with u(k) and y(k+1) (p,); whether the update was applied."""
    def run(self, u: F64, y: F64) -> EstimateResult:
        """N steps, u (N,), y (N, p), with the GIL released; row i after step i."""
    def current(self) -> tuple[int, EstimateResult]:
        """k and the estimate at k as one row, read under one lock."""
    def step_state(self, u: float, y: F64) -> tuple[int, EstimateResult]:
        """One step, then the new k and its estimate as one row, under one lock."""
    @property
    def method(self) -> str: ...
    def checkpoint(self) -> bytes:
        """The whole state as bytes (for :func:`restore`)."""
    def __reduce__(self) -> tuple[Callable[..., object], tuple[bytes]]: ...
    def __copy__(self) -> CoreFilter: ...
    def __deepcopy__(self, _memo: object) -> CoreFilter: ...
    @property
    def k(self) -> int: ...
    @property
    def x(self) -> F64: ...
    @property
    def P(self) -> F64: ...
    @property
    def zone(self) -> int: ...
    @property
    def v(self) -> float: ...
    @property
    def o(self) -> float: ...
    @property
    def updated(self) -> bool: ...
    @property
    def innovation(self) -> F64: ...
    @property
    def innovation_cov(self) -> F64: ...

@final
class CoreParticleFilter:
    """A running pf or rbpf."""

    def __init__(
        self,
        model: CoreModel,
        method: str,
        x0: F64,
        l0: F64,
        lq: F64,
        particles: int,
        seed: int,
        ess_threshold: float,
    ) -> None: ...
    def step(self, u: float, y: F64) -> bool:
        """One step with u(k) and y(k+1) (p,), with the GIL released; whether y(k+1) was used."""
    def run(self, u: F64, y: F64) -> EstimateResult:
        """N steps, u (N,), y (N, p), with the GIL released; row i after step i (``ess`` set)."""
    def current(self) -> tuple[int, EstimateResult]:
        """k and the estimate at k as one row (``ess`` set), read under one lock."""
    def step_state(self, u: float, y: F64) -> tuple[int, EstimateResult]:
        """One step (the GIL released), then the new k and its estimate as one row, under one lock."""
    @property
    def method(self) -> str: ...
    def checkpoint(self) -> bytes:
        """The whole state as bytes (for :func:`restore`)."""
    def __reduce__(self) -> tuple[Callable[..., object], tuple[bytes]]: ...
    def __copy__(self) -> CoreParticleFilter: ...
    def __deepcopy__(self, _memo: object) -> CoreParticleFilter: ...
    @property
    def k(self) -> int: ...
    @property
    def particles(self) -> int: ...
    @property
    def x(self) -> F64: ...
    @property
    def P(self) -> F64: ...
    @property
    def zone(self) -> int: ...
    @property
    def v(self) -> float: ...
    @property
    def o(self) -> float: ...
    @property
    def updated(self) -> bool: ...
    @property
    def innovation(self) -> F64: ...
    @property
    def innovation_cov(self) -> F64: ...
    @property
    def ess(self) -> float: ...
    @property
    def resampled(self) -> bool: ...
    @property
    def particle_states(self) -> F64:
        """(particles, n): [x1; x2] for pf, [x1; m2] for rbpf."""
    @property
    def weights(self) -> F64:
        """(particles,) the normalised weights."""
    @property
    def ancestors(self) -> NDArray[np.uint32]:
        """(particles,) the index each particle was copied from at the last resampling."""
    @property
    def conditional_cov(self) -> F64:
        """rbpf: P2 (n2 * n2,), flattened; empty for pf."""

@final
class CoreTracker:
    """A running backlash tracker (the arguments of :func:`track` without the record)."""

    def __init__(
        self,
        model: CoreModel,
        x0: F64,
        p0: F64,
        theta0: tuple[float, float, float],
        theta_cov0: F64,
        q_theta: tuple[float, float, float],
        track_m2: bool,
    ) -> None: ...
    def step(self, u: float, y: F64) -> bool:
        """One step with u(k) and y(k+1) (p,); whether the update was applied."""
    def run(self, u: F64, y: F64) -> TrackResult:
        """N steps, u (N,), y (N, p), with the GIL released; row i after step i."""
    def current(self) -> tuple[int, TrackResult]:
        """k and the estimate at k (with the parameters) as one row, read under one lock."""
    def checkpoint(self) -> bytes:
        """The whole state as bytes (for :func:`restore`)."""
    def __reduce__(self) -> tuple[Callable[..., object], tuple[bytes]]: ...
    def __copy__(self) -> CoreTracker: ...
    def __deepcopy__(self, _memo: object) -> CoreTracker: ...
    @property
    def k(self) -> int: ...
    @property
    def x(self) -> F64: ...
    @property
    def P(self) -> F64: ...
    @property
    def zone(self) -> int: ...
    @property
    def v(self) -> float: ...
    @property
    def o(self) -> float: ...
    @property
    def updated(self) -> bool: ...
    @property
    def innovation(self) -> F64: ...
    @property
    def innovation_cov(self) -> F64: ...
    @property
    def theta(self) -> F64:
        """(3,) the mean of (d1, d2, m2)."""
    @property
    def theta_cov(self) -> F64:
        """(3, 3) its covariance."""
    @property
    def tracked(self) -> tuple[bool, bool, bool]:
        """Which of (d1, d2, m2) are states."""
    @property
    def q_theta(self) -> tuple[float, float, float]:
        """The random-walk variance per step of (d1, d2, m2)."""

def restore(data: bytes, model: Optional[CoreModel] = None) -> Union[CoreFilter, CoreParticleFilter, CoreTracker]:
    """The object a ``checkpoint()`` was taken of; with ``model``, checked to be made for it.
    A ValueError names what is wrong: not a checkpoint, another format version, a bad
    checksum, a state that does not decode, or another model (the first field differing)."""

def checkpoint_kind(data: bytes) -> str:
    """"filter" or "tracker", after checking the checkpoint's marker, version and checksum
    (a ValueError says what is wrong)."""

def simulate_from(model: CoreModel, u: F64, start: SimulationState, w: F64, r: F64, k0: int = 0) -> SimulateResult:
    """:func:`simulate` from ``start`` (a previous result's ``end``) instead of from x0;
    ``k0`` is the chunk's first step in the whole run (a divergence error names the
    step ``k0 + i``)."""

def simulate_wear_from(model: CoreModel, u: F64, start: SimulationState, w: F64, r: F64, d1: F64,
                       d2: F64, k0: int = 0) -> SimulateResult:
    """:func:`simulate_wear` from ``start``; ``k0`` as for :func:`simulate_from`."""

def backlash_apply(params: tuple[float, float, float, float, float], o: F64) -> BacklashResult:
    """The backlash (m1, m2, d1, d2, v0) on a whole sequence o (N,)."""

def simulate(model: CoreModel, u: F64, x0: F64, w: F64, r: F64) -> SimulateResult:
    """Simulation with given noise: u (N,), x0 (n,), w (N, n), r (N, p)."""

def simulate_wear(model: CoreModel, u: F64, x0: F64, w: F64, r: F64, d1: F64, d2: F64) -> SimulateResult:
    """:func:`simulate` with the backlash half-widths d1 (N,), d2 (N,) of each step."""

def clean_output(model: CoreModel, u: F64, x0: F64) -> F64:
    """The clean system's output (N, p) from x0."""

def estimate(model: CoreModel, method: str, u: F64, y: F64, x0: F64, p0: F64) -> EstimateResult:
    """mkf, skf, kf or ukf over a record: u (N,), y (N, p), x0 (n,), P0 (n, n)."""

def ukf_innovations(model: CoreModel, u: F64, y: F64, x0: F64, p0: F64) -> tuple[F64, F64, NDArray[np.bool_]]:
    """The ukf's innovations e (N, p), their covariances S (N, p, p) and whether y(k) was
    used (N,), without the states and covariances: the numbers of
    ``estimate(model, "ukf", ...)``."""

Tangents = tuple[F64, F64, F64, F64, F64, F64, F64, F64, F64, F64, F64]
"""The derivatives of a model's entries along m directions, each array with the
direction first: (da11 (m, n1, n1), db11 (m, n1), dc1 (m, n1), dbacklash (m, 5) of
(m1, m2, d1, d2, v0), da22 (m, n2, n2), db22 (m, n2), dc (m, p, n) of the whole output
matrix, dq (m, n, n), dr (m, p, p), dx0 (m, n), dp0 (m, n, n)), m <= 32."""

def ukf_tangent(model: CoreModel, u: F64, y: F64, x0: F64, p0: F64,
                tangents: Tangents) -> tuple[F64, F64, F64, F64, NDArray[np.bool_]]:
    """The ukf's e (N, p) and S (N, p, p) with their derivatives (N, p, m) and
    (N, p, p, m) along the directions of ``tangents`` (forward mode), and whether y(k)
    was used (N,)."""

def clean_output_tangent(model: CoreModel, u: F64, x0: F64, tangents: Tangents) -> tuple[F64, F64]:
    """The clean output (N, p) from x0 and its derivatives (N, p, m) along the
    directions of ``tangents`` (their dq, dr, dp0 unused)."""

def particle_estimate(
    model: CoreModel,
    method: str,
    u: F64,
    y: F64,
    x0: F64,
    l0: F64,
    lq: F64,
    particles: int,
    seed: int,
    ess_threshold: float,
) -> EstimateResult:
    """pf or rbpf over a record (the result's ``ess`` is set)."""

def track(
    model: CoreModel,
    u: F64,
    y: F64,
    x0: F64,
    p0: F64,
    theta0: tuple[float, float, float],
    theta_cov0: F64,
    q_theta: tuple[float, float, float],
    track_m2: bool,
) -> TrackResult:
    """The unscented backlash tracker over a record; theta = (d1, d2, m2)."""

def recursive_pls(
    n1: int,
    n2: int,
    u: F64,
    y: F64,
    p: F64,
    passes: int,
    p0: float,
    forgetting: float,
    m2_guard: float,
    progress: Optional[Callable[[int, int], object]] = None,
) -> RecursivePlsResult:
    """Recursive pseudo-linear least squares from the regression parameters p."""
