"""The sandwich system with backlash: ``u -> L1 -> o -> backlash -> v -> L2 -> y``.

Three frozen, validated records (paper-notes sections 1-4):

* :class:`Backlash` -- the gear play, with slopes ``m1``, ``m2`` and half-widths ``d1``,
  ``d2`` of the dead band, and the initial memory ``v0``.
* :class:`LinearSubsystem` -- ``x(k+1) = A x(k) + B s(k)``, ``z(k) = C x(k)`` with a scalar
  input ``s``.
* :class:`SandwichSystem` -- L1, the backlash, L2, the noise covariances ``Q`` (on the
  whole state) and ``R`` (on the outputs), and the sample time ``dt``.

Validation happens at construction and raises :class:`ValueError` naming the field and
what was expected.
"""

from __future__ import annotations

import dataclasses
import functools
import warnings
from typing import Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _checks, _core

__all__ = ["Backlash", "LinearSubsystem", "SandwichSystem", "SwitchedModel", "UnstableBlockWarning", "FieldTypeError"]

# Relative tolerance for symmetry and semidefiniteness checks of covariance matrices.
SYMMETRY_RTOL = 1e-12


class FieldTypeError(TypeError, ValueError):
    """A field of a model given a value of the wrong type: a string (``d1='0.1'``), a
    boolean, a complex number or something that is not a number at all. A TypeError,
    and a ValueError as every other refusal of a model's fields, so that code catching
    ValueError for bad parameters catches it too. The message names the field.
    """


class UnstableBlockWarning(UserWarning):
    """A linear block of a system has a spectral radius above 1: its states grow without
    bound, so a long simulation overflows and a filter on it diverges.

    Issued by :class:`SandwichSystem` (and so by loading a system file). The message
    names the block (``l1`` or ``l2``) and the radius; the fields say the same.

    Parameters
    ----------
    block : str
        ``"l1"`` or ``"l2"``.
    radius : float
        The largest absolute eigenvalue of the block's A.
    """

    def __init__(self, block: str, radius: float) -> None:
        self.block = block
        self.radius = radius
        super().__init__(f"{block}.A has spectral radius {radius:.6g} > 1: the block is unstable, its states grow "
                         f"without bound (a long simulation overflows, a filter diverges)")


# The radius above which a block counts as unstable; an integrator (radius exactly 1, to
# rounding) does not warn.
UNSTABLE_RADIUS = 1.0 + 1e-9


def _frozen(a: ArrayLike) -> NDArray[np.float64]:
    a = np.ascontiguousarray(a, dtype=np.float64)
    a.setflags(write=False)
    return a


def _as_float_array(value: ArrayLike, field: str) -> NDArray[np.float64]:
    if isinstance(value, np.ma.MaskedArray):
        if np.ma.getmaskarray(value).any():
            raise ValueError(f"{field} is a masked array with masked entries; expected numbers")
        value = np.ma.getdata(value)
    if value is None:
        raise FieldTypeError(f"{field} must be numeric (a number or an array of numbers), got None")
    raw = np.asarray(value)
    # refused rather than converted: numpy would parse '0.1', read True as 1.0 and drop
    # an imaginary part
    if raw.dtype.kind in "USb" or isinstance(value, (str, bytes)):
        got = {"U": "a string", "S": "bytes", "b": "a boolean"}.get(raw.dtype.kind, type(value).__name__)
        raise FieldTypeError(f"{field} must be numeric (a number or an array of numbers), got {got}: {value!r}")
    if raw.dtype.kind == "c":
        raise FieldTypeError(f"{field} must be real, got the complex {value!r}")
    try:
        a = np.array(raw, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise FieldTypeError(f"{field} must be numeric (a number or an array of numbers), got {value!r}") from exc
    if not np.all(np.isfinite(a)):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(a))[0]) if a.ndim else ()
        raise ValueError(f"{field} must be finite, but entry {bad} is {a[bad]}")
    return a


def _as_scalar(value: ArrayLike, field: str) -> float:
    a = _as_float_array(value, field)
    if a.ndim != 0:
        raise ValueError(f"{field} must be a scalar, got an array of shape {a.shape}")
    return float(a)


def _shape(a: NDArray[np.generic]) -> str:
    return "x".join(str(s) for s in a.shape) if a.ndim else "a scalar"


def covariance(value: ArrayLike, size: int, field: str, *, definite: bool) -> NDArray[np.float64]:
    """A covariance matrix from a scalar (times identity), a vector (the diagonal) or a
    matrix, checked to be symmetric and positive semidefinite (``definite=False``) or
    positive definite (``definite=True``)."""
    a = _as_float_array(value, field)
    if a.ndim == 0:
        a = float(a) * np.eye(size)
    elif a.ndim == 1:
        if a.shape[0] != size:
            raise ValueError(f"{field} has {a.shape[0]} diagonal entries but the system needs {size}")
        a = np.diag(a)
    elif a.ndim == 2:
        if a.shape != (size, size):
            raise ValueError(f"{field} is {_shape(a)} but the system needs {size}x{size}")
    else:
        raise ValueError(f"{field} must be a scalar, a vector or a matrix, got shape {a.shape}")
    scale = max(float(np.max(np.abs(a))), np.finfo(float).tiny)
    if np.max(np.abs(a - a.T)) > SYMMETRY_RTOL * scale:
        raise ValueError(f"{field} must be symmetric")
    a = 0.5 * (a + a.T)
    if definite:
        try:
            np.linalg.cholesky(a)
        except np.linalg.LinAlgError:
            lam = float(np.min(np.linalg.eigvalsh(a)))
            raise ValueError(f"{field} must be positive definite; its smallest eigenvalue is {lam:.6g}") from None
    else:
        lam = float(np.min(np.linalg.eigvalsh(a)))
        if lam < -SYMMETRY_RTOL * scale * size:
            raise ValueError(f"{field} must be positive semidefinite; its smallest eigenvalue is {lam:.6g}")
        # within the tolerance above, but a variance below zero all the same (the core refuses it)
        negative = np.flatnonzero(np.diag(a) < 0)
        if negative.size:
            i = int(negative[0])
            raise ValueError(f"{field}[{i}, {i}] is {float(a[i, i])!r}; a covariance's diagonal (a variance) must be "
                             f">= 0")
    return _frozen(a)


@dataclasses.dataclass(frozen=True)
class Backlash:
    """Backlash (gear play) between L1 and L2, eqs. (3)-(7) and (16) of the paper.

    Parameters
    ----------
    m1, m2 : float
        Slopes (> 0) of the rising and the falling line.
    d1, d2 : float
        Half-widths (>= 0) of the dead band on the rising and the falling side
        (the paper's D1, D2).
    v0 : float, default 0.0
        The output before the first sample, v(-1).

    Notes
    -----
    With ``delta(k) = o(k) - o(k-1)`` and ``o(-1) = o(0)``: zone 1 (rising) when
    ``o(k) > v(k-1)/m1 + d1`` and ``delta >= 0``, output ``m1 (o - d1)``; zone 3
    (falling) when ``o(k) < v(k-1)/m2 - d2`` and ``delta <= 0``, output ``m2 (o + d2)``
    (rising is tested first); otherwise zone 2 (memory), output ``v(k-1)``. So an
    ``o(0)`` outside the dead band engages at once on either side, as the play operator
    does (paper-notes §2).
    """

    m1: float
    m2: float
    d1: float
    d2: float
    v0: float = 0.0

    def __post_init__(self) -> None:
        for name in ("m1", "m2", "d1", "d2", "v0"):
            object.__setattr__(self, name, _as_scalar(getattr(self, name), name))
        for name in ("m1", "m2"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("d1", "d2"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")

    @property
    def params(self) -> tuple[float, float, float, float, float]:
        """``(m1, m2, d1, d2, v0)``."""
        return (self.m1, self.m2, self.d1, self.d2, self.v0)

    def apply(self, o: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.int8]]:
        """Runs the backlash over a whole input sequence.

        Parameters
        ----------
        o : array_like, shape (N,)
            The backlash input o(0) .. o(N-1); must be finite.

        Returns
        -------
        v : ndarray, shape (N,)
            The output v(k).
        zone : ndarray of int8, shape (N,)
            1 (rising), 2 (memory) or 3 (falling).
        """
        a = _as_float_array(o, "o")
        if a.ndim != 1:
            raise ValueError(f"o must be one-dimensional, got shape {a.shape}")
        out = _core.backlash_apply(self.params, np.ascontiguousarray(a))
        return out.v, out.zone.astype(np.int8)


@dataclasses.dataclass(frozen=True, init=False)
class LinearSubsystem:
    """A discrete linear block ``x(k+1) = A x(k) + B s(k)``, ``z(k) = C x(k)`` with a
    scalar input s.

    Parameters
    ----------
    A : array_like, (n, n)
        The state matrix, finite, non-empty and square; n is the block's order.
    B : array_like, (n,) or (n, 1)
        Stored as a vector of length n.
    C : array_like, (p, n) or (n,)
        Stored as a p x n matrix (a vector means p = 1). On L1 it is the row C1 that
        gives the backlash input o = C1 x1; on L2 the measured outputs.
    name : str, optional
        Prefix for error messages (``SandwichSystem`` uses ``"l1"`` and ``"l2"`` when
        given plain ``(A, B, C)`` tuples).
    Cy : array_like, (p1, n) or (n,), optional
        Measured outputs over this block's state, y = Cy x (a vector means one row):
        meaningful on L1 only, where it is a motor-side encoder (``Cy = C`` measures
        o); ``SandwichSystem`` refuses it on L2, whose measured rows are its C. None
        (the default) is no rows, shape (0, n).
    """

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    C: NDArray[np.float64]
    name: str = dataclasses.field(default="", compare=False, repr=False)
    Cy: NDArray[np.float64] = dataclasses.field(default_factory=lambda: np.zeros((0, 0)))

    # Written out (init=False) so that the parameters accept array-likes while the
    # fields hold what they are converted to; repr and the fields stay the dataclass's.
    def __init__(self, A: ArrayLike, B: ArrayLike, C: ArrayLike, name: str = "", *,
                 Cy: Union[ArrayLike, None] = None) -> None:
        object.__setattr__(self, "name", name)
        pre = f"{name}." if name else ""
        A = _as_float_array(A, pre + "A")
        B = _as_float_array(B, pre + "B")
        C = _as_float_array(C, pre + "C")
        if A.ndim != 2 or A.shape[0] != A.shape[1] or A.shape[0] == 0:
            raise ValueError(f"{pre}A must be a non-empty square matrix, got shape {_shape(A)}")
        n = A.shape[0]
        if B.ndim == 2 and B.shape[1] == 1:
            B = B[:, 0]
        if B.ndim != 1:
            raise ValueError(f"{pre}B must be a column (the input is scalar), got shape {_shape(B)}")
        if B.shape[0] != n:
            raise ValueError(f"{pre}B has {B.shape[0]} rows but {pre}A is {n}x{n}")
        if C.ndim == 1:
            C = C[None, :]
        if C.ndim != 2 or C.shape[0] == 0:
            raise ValueError(f"{pre}C must be a row or a matrix, got shape {_shape(C)}")
        if C.shape[1] != n:
            raise ValueError(f"{pre}C has {C.shape[1]} columns but {pre}A is {n}x{n}")
        if Cy is None:
            Cy = np.zeros((0, n))
        else:
            Cy = _as_float_array(Cy, pre + "Cy")
            if Cy.ndim == 1:
                Cy = Cy[None, :]
            if Cy.ndim != 2 or Cy.shape[1] != n:
                raise ValueError(f"{pre}Cy must be a p1 x {n} matrix (rows over the block's {n} states), got shape "
                                 f"{_shape(Cy)}")
        object.__setattr__(self, "A", _frozen(A))
        object.__setattr__(self, "B", _frozen(B))
        object.__setattr__(self, "C", _frozen(C))
        object.__setattr__(self, "Cy", _frozen(Cy))

    @classmethod
    def from_statespace(cls, sys: object, dt: Union[float, None] = None, method: str = "zoh",
                        name: str = "") -> "LinearSubsystem":
        """A block from a state-space model of scipy.signal or python-control.

        Parameters
        ----------
        sys : scipy.signal.StateSpace or lti, or control.StateSpace
            One input, no direct feedthrough (D = 0: the block's output is C x).
            Continuous (scipy: ``sys.dt`` None; python-control: ``dt == 0``) or
            discrete. A scipy ``TransferFunction`` or ``ZerosPolesGain`` is converted
            with ``to_ss()``.
        dt : float > 0, optional
            The sample time. Required for a continuous ``sys``, which is discretised
            with it; for a discrete one it must equal ``sys.dt`` when given (a
            python-control system with ``dt=True``, sample time unspecified, is taken
            as it is).
        method : {"zoh"}, default "zoh"
            The discretisation: zero-order hold (the input held over each sample,
            exact for a drive that updates its command once a sample), through
            ``scipy.signal.cont2discrete``.
        name : str, optional
            Prefix for error messages, as for the constructor.

        Returns
        -------
        LinearSubsystem
            x(k+1) = Ad x(k) + Bd s(k), z(k) = C x(k) with Ad = exp(A dt) and
            Bd = integral_0^dt exp(A t) dt B for a continuous ``sys``; its own
            matrices for a discrete one.

        Raises
        ------
        TypeError
            ``sys`` is not a state-space model of either library.
        ValueError
            More than one input, a non-zero D, a continuous ``sys`` without ``dt``,
            a ``dt`` that disagrees with a discrete ``sys``, or another ``method``.
        """
        from scipy.signal import cont2discrete, lti, dlti

        pre = f"{name}: " if name else ""
        if method != "zoh":
            raise ValueError(f"{pre}method must be 'zoh' (zero-order hold), got {method!r}")
        if dt is not None:
            dt = float(dt)
            if not (np.isfinite(dt) and dt > 0):
                raise ValueError(f"{pre}dt must be a finite number > 0, got {dt!r}")
        if isinstance(sys, (lti, dlti)):
            ss = sys.to_ss()
            A, B, C, D = ss.A, ss.B, ss.C, ss.D
            sys_dt = None if isinstance(sys, lti) else float(ss.dt)
        elif type(sys).__module__.split(".")[0] == "control" and all(hasattr(sys, k) for k in "ABCD"):
            A, B, C, D = (np.asarray(getattr(sys, k), dtype=np.float64) for k in "ABCD")
            raw = getattr(sys, "dt", 0)
            sys_dt = None if raw is None or raw is False or raw == 0 else (float("nan") if raw is True else float(raw))
        else:
            raise TypeError(f"{pre}sys must be a scipy.signal StateSpace or lti, or a python-control StateSpace, got "
                            f"{type(sys).__name__}")
        A, B, C, D = (np.atleast_2d(np.asarray(m, dtype=np.float64)) for m in (A, B, C, D))
        if B.shape[1] != 1:
            raise ValueError(f"{pre}sys has {B.shape[1]} inputs; a block of the sandwich has one")
        if D.size and np.any(D != 0):
            raise ValueError(f"{pre}sys has a direct feedthrough D = {D.tolist()}; a block's output is C x (D = 0)")
        if sys_dt is None:
            if dt is None:
                raise ValueError(f"{pre}sys is continuous: give dt to discretise it")
            A, B, C, _, _ = cont2discrete((A, B, C, np.zeros((C.shape[0], 1))), dt, method=method)
        elif dt is not None and np.isfinite(sys_dt) and abs(sys_dt - dt) > 1e-12 * dt:
            raise ValueError(f"{pre}sys is discrete with dt = {sys_dt:g}, not the dt = {dt:g} given")
        return cls(A, B[:, 0], C, name=name)

    def to_statespace(self, dt: float) -> object:
        """The block as a discrete scipy.signal ``StateSpace`` with sample time ``dt``.

        Parameters
        ----------
        dt : float > 0
            The sample time (a block does not carry one; ``SandwichSystem.dt`` does).

        Returns
        -------
        scipy.signal.StateSpace
            A, B as a column, C, D = 0; :meth:`from_statespace` gives this block back.
        """
        from scipy.signal import StateSpace

        dt = float(dt)
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a finite number > 0, got {dt!r}")
        return StateSpace(self.A, self.B[:, None], self.C, np.zeros((self.p, 1)), dt=dt)

    @property
    def n(self) -> int:
        """Number of states."""
        return self.A.shape[0]

    @property
    def p(self) -> int:
        """Number of outputs (rows of C)."""
        return self.C.shape[0]

    @property
    def py(self) -> int:
        """Number of measured rows over this block's state (rows of Cy)."""
        return self.Cy.shape[0]

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, LinearSubsystem):
            return NotImplemented
        return all(np.array_equal(getattr(self, f), getattr(other, f)) for f in ("A", "B", "C", "Cy"))

    __hash__ = None  # type: ignore[assignment]

    def __setstate__(self, state: dict[str, object]) -> None:
        # unpickled arrays come back writable: read-only again, as the object was made
        _checks.set_frozen_state(self, state)


@dataclasses.dataclass(frozen=True)
class SwitchedModel:
    """The switched pseudo-linear model of paper-notes section 3, eqs. (8)-(11):
    ``x(k+1) = A_i x(k) + B u(k) + eta_i``, ``y(k) = C x(k)``, i = zone.

    ``eta2`` is the vector that multiplies v(k-1) (so eta_2 = eta2 * v(k-1)); ``A_kf``
    is the conventional KF's cascade with the backlash replaced by the identity
    (paper-notes section 6). Made by :meth:`SandwichSystem.switched_model`; each
    parameter is also the field of that name. n = n1 + n2 states, p outputs.

    Parameters
    ----------
    A1, A2, A3 : ndarray, shape (n, n)
        A_i = [[A11, 0], [A21_i, A22]] of zones 1 (rising), 2 (memory) and 3 (falling),
        with A21_1 = m1 B22 C1, A21_2 = 0, A21_3 = m2 B22 C1 (eqs. 9, 11).
    B : ndarray, shape (n,)
        The input vector [B11; 0] (eq. 10).
    C : ndarray, shape (p, n)
        The output matrix [[Cy1, 0], [0, C2]], the L1-side rows first ([0, C2] in the
        paper, eq. 10).
    eta1 : ndarray, shape (n,)
        eta_1 = [0; -m1 d1 B22], the constant term of zone 1.
    eta2 : ndarray, shape (n,)
        [0; B22], which v(k-1) multiplies to give eta_2 of zone 2.
    eta3 : ndarray, shape (n,)
        eta_3 = [0; m2 d2 B22], the constant term of zone 3.
    A_kf : ndarray, shape (n, n)
        The conventional KF's cascade, A21 = B22 C1 (the backlash taken as v = o).
    """

    A1: NDArray[np.float64]
    A2: NDArray[np.float64]
    A3: NDArray[np.float64]
    B: NDArray[np.float64]
    C: NDArray[np.float64]
    eta1: NDArray[np.float64]
    eta2: NDArray[np.float64]
    eta3: NDArray[np.float64]
    A_kf: NDArray[np.float64]

    def __setstate__(self, state: dict[str, object]) -> None:
        # unpickled arrays come back writable: read-only again, as the object was made
        _checks.set_frozen_state(self, state)

    @property
    def A(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """``(A1, A2, A3)``."""
        return (self.A1, self.A2, self.A3)

    def for_zone(self, zone: int, v_prev: float) -> tuple[NDArray[np.float64], Union[NDArray[np.float64], float]]:
        """The model of one step: ``(A_i, eta_i)`` of zone i, with which
        x(k+1) = A_i x(k) + B u(k) + eta_i.

        Parameters
        ----------
        zone : int
            1 (rising), 2 (memory) or 3 (falling); 0 is the conventional KF's cascade
            (the zone code its estimates carry), ``(A_kf, 0.0)``.
        v_prev : float
            v(k-1), which eta_2 = [0; B22] v(k-1) carries (unused in the other zones).

        Returns
        -------
        A : (n, n) ndarray
            A_i of the zone (``A_kf`` for zone 0).
        eta : (n,) ndarray, or the float 0.0 for zone 0
            eta_i of the zone: ``eta1``, ``eta2 * v_prev`` or ``eta3``.
        """
        if zone == 0:
            return self.A_kf, 0.0
        if zone == 1:
            return self.A1, self.eta1
        if zone == 2:
            # eta_2 = [0; B22] v(k-1)
            return self.A2, self.eta2 * v_prev
        if zone == 3:
            return self.A3, self.eta3
        raise ValueError(f"zone must be 0, 1, 2 or 3, got {zone!r}")


Subsystem = Union[LinearSubsystem, tuple[ArrayLike, ArrayLike, ArrayLike]]


@dataclasses.dataclass(frozen=True, init=False)
class SandwichSystem:
    """A sandwich system with backlash: L1, the backlash, L2, and the noise (eq. 12).

    Parameters
    ----------
    l1 : LinearSubsystem or (A11, B11, C1)
        The input block; its output o = C1 x1 must be scalar. Its optional ``Cy``
        (p1 rows over x1, e.g. a motor encoder ``Cy = C1``) adds measured outputs on
        the L1 side.
    backlash : Backlash
        The gear play between L1 and L2 (slopes, half-widths and initial memory v0).
    l2 : LinearSubsystem or (A22, B22, C2)
        The output block; C2 may have p2 >= 1 rows (the paper has p2 = 1).
    Q : float, (n,) or (n, n)
        Process noise covariance on the whole state x = [x1; x2], n = n1 + n2: a
        scalar means Q I, a vector the diagonal. Symmetric positive semidefinite.
    R : float, (p,) or (p, p)
        Measurement noise covariance over all p = p1 + p2 outputs (the L1-side ones
        first), symmetric positive definite.
    dt : float, default 1.0
        Sample time (> 0), used for the time axis only.
    offset : float or (p,), optional
        The constant offset c of each output (an encoder's zero): y = C x + c + e.
        Zeros by default (the paper's case); a number is the same on every output, and
        a vector of zeros of any length means no offset (so that
        ``dataclasses.replace(system, l2=...)`` with another number of outputs works).

    Notes
    -----
    The measurement is ``y = [Cy1 x1; C2 x2] + c + e``, e ~ N(0, R): outputs y_1 ..
    y_p1 measure L1's state, y_(p1+1) .. y_p L2's. :attr:`C` is the whole p x n
    output matrix.
    """

    l1: LinearSubsystem
    backlash: Backlash
    l2: LinearSubsystem
    Q: NDArray[np.float64]
    R: NDArray[np.float64]
    dt: float = 1.0
    offset: NDArray[np.float64] = dataclasses.field(default_factory=lambda: np.zeros(0))

    # Written out (init=False) so that l1, l2 accept (A, B, C) tuples and Q, R
    # array-likes while the fields hold what they are converted to (see LinearSubsystem).
    def __init__(self, l1: Subsystem, backlash: Backlash, l2: Subsystem, Q: ArrayLike, R: ArrayLike,
                 dt: float = 1.0, offset: Union[ArrayLike, None] = None) -> None:
        object.__setattr__(self, "backlash", backlash)
        l1 = self._subsystem(l1, "l1")
        l2 = self._subsystem(l2, "l2")
        if not isinstance(backlash, Backlash):
            raise ValueError(f"backlash must be a sandlash.Backlash, got {type(backlash).__name__}")
        if l1.p != 1:
            raise ValueError(f"l1.C must have one row (the backlash input o is scalar), got {l1.p}")
        if l2.py:
            raise ValueError(f"l2.Cy must be empty: L2's measured rows are its C (Cy is for L1, a motor-side "
                             f"encoder), got shape {_shape(l2.Cy)}")
        n, p = l1.n + l2.n, l1.py + l2.p
        if n > _core.MAX_STATES:
            raise ValueError(f"n1 + n2 = {n} states, at most {_core.MAX_STATES} are supported")
        if p > _core.MAX_OUTPUTS:
            rows = f"l2.C has {p} rows (outputs)" if not l1.py else f"l1.Cy and l2.C have {p} rows (outputs) together"
            raise ValueError(f"{rows}, at most {_core.MAX_OUTPUTS} are supported")
        object.__setattr__(self, "l1", l1)
        object.__setattr__(self, "l2", l2)
        object.__setattr__(self, "Q", covariance(Q, n, "Q", definite=False))
        object.__setattr__(self, "R", covariance(R, p, "R", definite=True))
        dt = _as_scalar(dt, "dt")
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt}")
        object.__setattr__(self, "dt", dt)
        if offset is None:
            c = np.zeros(p)
        else:
            c = _as_float_array(offset, "offset")
            if c.ndim == 0 or (c.ndim == 1 and not np.any(c)):
                # a number is the same on every output; zeros of any length are no
                # offset (so that dataclasses.replace with another l2 keeps working)
                c = np.full(p, float(c) if c.ndim == 0 else 0.0)
            if c.shape != (p,):
                raise ValueError(f"offset must be a number or a vector of {p} (one value per output), got shape "
                                 f"{_shape(c)}")
        object.__setattr__(self, "offset", _frozen(c))
        for name, block in (("l1", l1), ("l2", l2)):
            radius = float(np.max(np.abs(np.linalg.eigvals(block.A))))
            if radius > UNSTABLE_RADIUS:
                warnings.warn(UnstableBlockWarning(name, radius), stacklevel=2)
        # the core's own checks (the backlash's slopes, Q's diagonal, R's Cholesky) run
        # now, so that a refused system is refused where it is made
        _ = self.core_model

    @staticmethod
    def _subsystem(value: Subsystem, name: str) -> LinearSubsystem:
        if isinstance(value, LinearSubsystem):
            return value
        if isinstance(value, (tuple, list)) and len(value) == 3:
            return LinearSubsystem(*value, name=name)
        raise ValueError(f"{name} must be a sandlash.LinearSubsystem or an (A, B, C) tuple")

    @property
    def n1(self) -> int:
        """Order of L1."""
        return self.l1.n

    @property
    def n2(self) -> int:
        """Order of L2."""
        return self.l2.n

    @property
    def n(self) -> int:
        """Number of states n1 + n2."""
        return self.l1.n + self.l2.n

    @property
    def p(self) -> int:
        """Number of measured outputs, p1 + p2."""
        return self.l1.py + self.l2.p

    @property
    def p1(self) -> int:
        """Number of outputs over L1's state (rows of ``l1.Cy``), listed first."""
        return self.l1.py

    @property
    def p2(self) -> int:
        """Number of outputs over L2's state (rows of ``l2.C``)."""
        return self.l2.p

    @property
    def C(self) -> NDArray[np.float64]:
        """The whole output matrix ``[[Cy1, 0], [0, C2]]``, p x n (the L1-side rows first):
        y = C x + offset + e."""
        C = np.zeros((self.p, self.n))
        C[: self.p1, : self.n1] = self.l1.Cy
        C[self.p1:, self.n1:] = self.l2.C
        return _frozen(C)

    @property
    def state_names(self) -> tuple[str, ...]:
        """The names of the states, in the order of x = [x1; x2].

        Returns
        -------
        tuple of str
            ``("x1_1", ..., "x1_n1", "x2_1", ..., "x2_n2")`` (the paper's x11, x12, x21,
            x22); the column names of the states in every record and table.
        """
        return tuple(f"x1_{i + 1}" for i in range(self.n1)) + tuple(f"x2_{i + 1}" for i in range(self.n2))

    @functools.cached_property
    def core_model(self) -> _core.CoreModel:
        """The system as the Rust core holds it: the binding's checked model
        (``sandlash._core.CoreModel``) that the estimators, the simulation, the tracker
        and the identification hand to the core. Built once, on first use.

        Returns
        -------
        sandlash._core.CoreModel
        """
        return _core.CoreModel(
            self.l1.A, self.l1.B, np.ascontiguousarray(self.l1.C[0]), self.backlash.params,
            self.l2.A, self.l2.B, self.l2.C, self.Q, self.R,
            cy1=np.ascontiguousarray(self.l1.Cy), offset=np.ascontiguousarray(self.offset),
        )

    def switched_model(self) -> SwitchedModel:
        """The A_i, B, C, eta_i of the switched model (paper-notes section 3).

        Returns
        -------
        SwitchedModel
            A1, A2, A3, B, C, eta1, eta2, eta3 and A_kf as the core computes them from
            this system, as read-only arrays.
        """
        m = self.core_model.switched()
        return SwitchedModel(*(_frozen(a) for a in (m.A1, m.A2, m.A3, m.B, m.C, m.eta1, m.eta2, m.eta3, m.A_kf)))

    def __getstate__(self) -> dict[str, object]:
        # The cached core model is the binding's object and does not pickle; it is
        # rebuilt on first use after unpickling (a system sent to a worker process).
        state = dict(self.__dict__)
        state.pop("core_model", None)
        return state

    def __setstate__(self, state: dict[str, object]) -> None:
        # unpickled arrays come back writable: read-only again, as the object was made
        _checks.set_frozen_state(self, state)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, SandwichSystem):
            return NotImplemented
        return (
            self.l1 == other.l1 and self.l2 == other.l2 and self.backlash == other.backlash
            and np.array_equal(self.Q, other.Q) and np.array_equal(self.R, other.R) and self.dt == other.dt
            and np.array_equal(self.offset, other.offset)
        )

    __hash__ = None  # type: ignore[assignment]
