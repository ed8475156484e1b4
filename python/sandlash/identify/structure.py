"""The identified model's structure: observer-form blocks and the two normalisations.

A sandwich system seen only through u and y has two gain ambiguities. Scaling L1's
output by c1 > 0 (o' = c1 o) and the backlash output by c2 > 0 (v' = c2 v) gives the
same u -> y behaviour when the backlash becomes

    m1' = m1 c2 / c1,  m2' = m2 c2 / c1,  d1' = c1 d1,  d2' = c1 d2,  v0' = c2 v0

and L2's input vector B22' = B22 / c2. The paper's X-axis model (eq. 22) fixes both as
this project does: **m1 = 1** and **the first entry of B22 equal to 1**. Both blocks are
in the observer (observability canonical) form of that model,

    A = [[0, 1, 0, ..], [0, 0, 1, ..], .., [a_n, .., a_1]],   C = [1, 0, .., 0],

whose B holds the block's first n Markov parameters (B[i] = C A^i B), so B22[0] = 1
says that L2's first Markov parameter is 1. The free parameters, in this order
(:attr:`Structure.names`), are

    l1.A[n1-1, 0 .. n1-1]   the last row of A11            (n1)
    l1.B[0 .. n1-1]         B11                            (n1)
    backlash.d1, backlash.m2, backlash.d2                  (3)
    l2.A[n2-1, 0 .. n2-1]   the last row of A22            (n2)
    l2.B[1 .. n2-1]         B22 without its first entry    (n2 - 1)

so 2 n1 + 2 n2 + 2 in all (10 for the X axis). In difference-equation form a block is
z(k) = sum_i alpha_i z(k-i) + sum_i beta_i s(k-i) with alpha_i = A[n-1, n-i] and
beta_i = B[i-1] - sum_{j<i} alpha_j B[i-1-j] (:func:`difference_equation`).

**With the motor encoder** (``Structure(n1, n2, p1=1)``, outputs y = [o; C2 x2] + c + e,
the L1-side row first): the measurement y_1 = C1 x1 = o fixes the scale (and the
sign) of o, so the first ambiguity is gone: c1 = 1 is the only scaling that keeps
y_1 = o. The second remains (v' = c2 v with m1' = c2 m1, m2' = c2 m2, B22' = B22 / c2
leaves y unchanged), and one normalisation fixes it. This structure keeps **m1 = 1**,
so v is in the motor encoder's units (on the rising side v = o - d1) and d1, d2 are
the play in those units, and **frees B22[0]** (L2's first Markov parameter, which
then carries the gain from the backlash's output to the load encoder, e.g. a gear
ratio). Fixing B22[0] = 1 instead and freeing m1 would be the same model, but d1, d2
would then be in the load encoder's units divided by L2's first Markov parameter,
which has no physical meaning. The parameter vector is the one above with B22's
first entry inserted: ``l2.B[0 .. n2-1]``, 2 n1 + 2 n2 + 3 in all. The motor row's
Cy1 = C1 = [1, 0, ..] is structural, not a parameter.
"""

from __future__ import annotations

import dataclasses
from typing import Optional

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import _core
from ..model import Backlash, LinearSubsystem, SandwichSystem

__all__ = ["Structure", "Normalised", "normalise", "companion", "difference_equation",
           "from_difference_equation", "markov_parameters"]

# Largest relative size of the first Markov parameter of L2 treated as zero, and the
# smallest reciprocal condition number of an observability matrix treated as invertible.
_TINY = 1e-12


def companion(last_row: ArrayLike) -> NDArray[np.float64]:
    """The n x n observer-form A with the given last row.

    Parameters
    ----------
    last_row : array_like, (n,)
        The entries of the last row, A[n-1, 0 .. n-1] (flattened); n >= 1 is the order.

    Returns
    -------
    (n, n) ndarray
        Ones on the superdiagonal, ``last_row`` as the last row, zeros elsewhere.
    """
    a = np.asarray(last_row, dtype=np.float64).reshape(-1)
    n = a.shape[0]
    A = np.zeros((n, n))
    A[:-1, 1:] = np.eye(n - 1)
    A[-1, :] = a
    return A


def difference_equation(A: NDArray[np.float64],
                        B: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The difference equation z(k) = sum alpha_i z(k-i) + sum beta_i s(k-i) of an
    observer-form block.

    Parameters
    ----------
    A : (n, n) ndarray
        The block's state matrix, in observer form.
    B : (n,) ndarray
        Its input vector.

    Returns
    -------
    alpha, beta : (n,) ndarrays
        alpha_i = A[n-1, n-i] (the last row reversed) and beta_i = B[i-1] -
        sum_{j<i} alpha_j B[i-1-j], for i = 1 .. n (entry i-1).
    """
    n = A.shape[0]
    alpha = A[-1, ::-1].copy()
    beta = np.empty(n)
    for i in range(n):
        beta[i] = B[i] - sum(alpha[j] * B[i - 1 - j] for j in range(i))
    return alpha, beta


def markov_parameters(alpha: ArrayLike, beta: ArrayLike) -> NDArray[np.float64]:
    """The B of the observer-form block with difference-equation coefficients
    ``alpha``, ``beta`` -- its first n Markov parameters, B[i] = beta[i] +
    sum_{j<i} alpha[j] B[i-1-j] -- along the last axis (so for many blocks at once).

    Parameters
    ----------
    alpha, beta : array_like, (..., n)
        The coefficients of z(k) = sum alpha_i z(k-i) + sum beta_i s(k-i).

    Returns
    -------
    (..., n) ndarray
        B, of the shape of ``beta``: B[..., i] is the block's (i+1)-th Markov parameter.
    """
    alpha = np.asarray(alpha, dtype=np.float64)
    beta = np.asarray(beta, dtype=np.float64)
    B = np.empty(beta.shape)
    for i in range(beta.shape[-1]):
        acc = np.zeros(beta.shape[:-1])  # the sum starts at 0: 0 + x is x
        for j in range(i):
            acc = acc + alpha[..., j] * B[..., i - 1 - j]
        B[..., i] = beta[..., i] + acc
    return B


def from_difference_equation(alpha: ArrayLike, beta: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The inverse of :func:`difference_equation`.

    Parameters
    ----------
    alpha, beta : array_like, (n,)
        The coefficients of z(k) = sum alpha_i z(k-i) + sum beta_i s(k-i).

    Returns
    -------
    A : (n, n) ndarray
        The state matrix in observer form.
    B : (n,) ndarray
        The input vector (:func:`markov_parameters`).
    """
    alpha = np.asarray(alpha, dtype=np.float64)
    return companion(alpha[::-1]), markov_parameters(alpha, beta)


@dataclasses.dataclass(frozen=True)
class Structure:
    """The parameterisation of a normalised sandwich model with blocks of order n1, n2,
    the load-side output and, with ``p1 = 1``, a motor encoder measuring o (see the
    module docstring for the parameter order and the normalisation).

    Each parameter is also the field of that name.

    Parameters
    ----------
    n1 : int
        The order of L1 (>= 1).
    n2 : int
        The order of L2 (>= 1); n1 + n2 is at most the core's ``MAX_STATES``.
    p1 : int, default 0
        Outputs on the L1 side: 0 (the load encoder alone, y = C2 x2, normalised
        m1 = 1, B22[0] = 1) or 1 (a motor encoder y_1 = o = C1 x1 listed first, then
        y_2 = C2 x2; normalised m1 = 1, B22[0] free).
    """

    n1: int
    n2: int
    p1: int = 0

    def __post_init__(self) -> None:
        for name in ("n1", "n2"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        if self.n1 + self.n2 > _core.MAX_STATES:
            raise ValueError(f"n1 + n2 = {self.n1 + self.n2} states, at most {_core.MAX_STATES} are supported")
        if isinstance(self.p1, bool) or self.p1 not in (0, 1):
            raise ValueError(f"p1 (outputs on the L1 side) must be 0 or 1, got {self.p1!r}")

    @property
    def p(self) -> int:
        """Number of outputs, p1 + 1 (the motor encoder's row first)."""
        return self.p1 + 1

    @property
    def size(self) -> int:
        """Number of free parameters, 2 n1 + 2 n2 + 2 (+ 1 with the motor encoder:
        B22[0] is free)."""
        return 2 * self.n1 + 2 * self.n2 + 2 + self.p1

    @property
    def noise_names(self) -> tuple[str, ...]:
        """The noise variances' names, in the order the fits take them: q1, q2 and R's
        diagonal (``noise.R`` for one output, ``noise.R[j,j]`` for several)."""
        rs = ("noise.R",) if self.p == 1 else tuple(f"noise.R[{j},{j}]" for j in range(self.p))
        return ("noise.q1", "noise.q2") + rs

    @property
    def noise_size(self) -> int:
        """Number of noise variances, 2 + p (q1, q2, and r_j for each output)."""
        return 2 + self.p

    @property
    def names(self) -> tuple[str, ...]:
        """Parameter names, as the keys of a system TOML with an index."""
        n1, n2 = self.n1, self.n2
        return (tuple(f"l1.A[{n1 - 1},{j}]" for j in range(n1)) + tuple(f"l1.B[{j}]" for j in range(n1))
                + ("backlash.d1", "backlash.m2", "backlash.d2")
                + tuple(f"l2.A[{n2 - 1},{j}]" for j in range(n2))
                + tuple(f"l2.B[{j}]" for j in range(1 - self.p1, n2)))

    @property
    def backlash_slice(self) -> slice:
        """Where d1, m2, d2 sit in the parameter vector."""
        return slice(2 * self.n1, 2 * self.n1 + 3)

    def split(self, theta: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64], tuple[float, float, float],
                                               NDArray[np.float64], NDArray[np.float64]]:
        """The blocks of a parameter vector.

        Parameters
        ----------
        theta : array_like, (size,)
            In the order of :attr:`names`.

        Returns
        -------
        tuple
            ``(A11, B11, (d1, m2, d2), A22, B22)``.
        """
        th = np.asarray(theta, dtype=np.float64)
        if th.shape != (self.size,):
            raise ValueError(f"theta must have {self.size} entries for orders ({self.n1}, {self.n2}), got shape {th.shape}")
        n1, n2 = self.n1, self.n2
        A11 = companion(th[:n1])
        B11 = th[n1:2 * n1].copy()
        d1, m2, d2 = (float(x) for x in th[2 * n1:2 * n1 + 3])
        A22 = companion(th[2 * n1 + 3:2 * n1 + 3 + n2])
        rest = th[2 * n1 + 3 + n2:]
        B22 = rest.copy() if self.p1 else np.concatenate([[1.0], rest])
        return A11, B11, (d1, m2, d2), A22, B22

    def system(self, theta: ArrayLike, Q: ArrayLike, R: ArrayLike, dt: float = 1.0, v0: float = 0.0,
               offset: Optional[ArrayLike] = None) -> SandwichSystem:
        """The :class:`~sandlash.SandwichSystem` of a parameter vector (validated: a
        parameter vector with d < 0 or m2 <= 0 is refused, naming the field).

        Parameters
        ----------
        theta : array_like, (size,)
            In the order of :attr:`names`.
        Q, R : float or array_like
            The noise covariances, as :class:`~sandlash.SandwichSystem` takes them.
        dt : float, default 1.0
            The sample time.
        v0 : float, default 0.0
            The backlash's initial output v(-1).

        offset : float or (p,) array_like, optional
            The outputs' offsets (default none).

        Returns
        -------
        SandwichSystem
            Both blocks in observer form (C = [1, 0, ..]), m1 = 1, B22[0] = 1 (free
            with the motor encoder, whose row is Cy1 = C1), and the given noise,
            sample time and offsets.
        """
        A11, B11, (d1, m2, d2), A22, B22 = self.split(theta)
        e1 = np.zeros((1, self.n1))
        e1[0, 0] = 1.0
        e2 = np.zeros((1, self.n2))
        e2[0, 0] = 1.0
        return SandwichSystem(
            l1=LinearSubsystem(A11, B11, e1, name="l1", Cy=e1 if self.p1 else None),
            backlash=Backlash(m1=1.0, m2=m2, d1=d1, d2=d2, v0=v0),
            l2=LinearSubsystem(A22, B22, e2, name="l2"),
            Q=Q, R=R, dt=dt, offset=offset,
        )

    def core_model(self, theta: ArrayLike, Q: ArrayLike, R: ArrayLike, v0: float = 0.0) -> "_core.CoreModel":
        """The core's model of a parameter vector, without the Python-level checks
        (the optimisers call this thousands of times; the core still checks).

        Parameters
        ----------
        theta : (size,) ndarray
            In the order of :attr:`names`.
        Q : (n, n) ndarray
            Process noise covariance.
        R : (p, p) ndarray
            Measurement noise covariance.
        v0 : float, default 0.0
            The backlash's initial output v(-1).

        Returns
        -------
        sandlash._core.CoreModel
            The core's model of the blocks of ``theta`` (observer form, m1 = 1,
            B22[0] = 1 or free, the motor row Cy1 = C1 with ``p1 = 1``) with ``Q``,
            ``R`` and ``v0`` as given, no offset; checked by the core only.
        """
        A11, B11, (d1, m2, d2), A22, B22 = self.split(theta)
        c1 = np.zeros(self.n1)
        c1[0] = 1.0
        c2 = np.zeros((1, self.n2))
        c2[0, 0] = 1.0
        Qc = np.ascontiguousarray(Q, dtype=np.float64)
        Rc = np.ascontiguousarray(R, dtype=np.float64)
        if self.p1:
            return _core.CoreModel(A11, B11, c1, (1.0, m2, d1, d2, v0), A22, B22, c2, Qc, Rc,
                                   cy1=np.ascontiguousarray(c1[None, :]))
        return _core.CoreModel(A11, B11, c1, (1.0, m2, d1, d2, v0), A22, B22, c2, Qc, Rc)

    def theta(self, system: SandwichSystem) -> NDArray[np.float64]:
        """The parameter vector of a system that is already normalised (observer form,
        m1 = 1, B22[0] = 1 or, with ``p1 = 1``, the motor row Cy1 = C1 and B22[0]
        free; the load-side output); :func:`normalise` makes any system so.

        Parameters
        ----------
        system : SandwichSystem
            Normalised, of this structure's orders.

        Returns
        -------
        (size,) ndarray
            In the order of :attr:`names`.

        Raises
        ------
        ValueError
            When the system is not normalised or has other orders.
        """
        if not isinstance(system, SandwichSystem):
            raise ValueError(f"system must be a sandlash.SandwichSystem, got {type(system).__name__}")
        if (system.n1, system.n2) != (self.n1, self.n2):
            raise ValueError(f"the system has orders ({system.n1}, {system.n2}), the structure ({self.n1}, {self.n2})")
        if (system.p1, system.p2) != (self.p1, 1):
            raise ValueError(f"the structure has outputs ({self.p1}, 1) on the L1 and L2 sides, the system "
                             f"({system.p1}, {system.p2})")
        for block, name in ((system.l1, "l1"), (system.l2, "l2")):
            n = block.n
            e = np.zeros((1, n))
            e[0, 0] = 1.0
            if not (np.array_equal(block.C, e) and np.array_equal(block.A[:-1], companion(block.A[-1])[:-1])):
                raise ValueError(f"{name} is not in observer form (C = [1, 0, ..], A = companion); "
                                 "use sandlash.identify.normalise first")
        if system.backlash.m1 != 1.0:
            raise ValueError(f"backlash.m1 is {system.backlash.m1}, the normalised model has m1 = 1; use normalise first")
        if self.p1 and not np.array_equal(system.l1.Cy, system.l1.C):
            raise ValueError(f"l1.Cy is {system.l1.Cy.tolist()}, the normalised model's motor row is C1 = "
                             f"{system.l1.C.tolist()}; use normalise first")
        if not self.p1 and system.l2.B[0] != 1.0:
            raise ValueError(f"l2.B[0] is {system.l2.B[0]}, the normalised model has B22[0] = 1; use normalise first")
        bl = system.backlash
        return np.concatenate([system.l1.A[-1], system.l1.B, [bl.d1, bl.m2, bl.d2], system.l2.A[-1],
                               system.l2.B[1 - self.p1:]])


@dataclasses.dataclass(frozen=True)
class Normalised:
    """The result of :func:`normalise`.

    Each parameter is also the field of that name.

    Parameters
    ----------
    system : SandwichSystem
        The equivalent normalised system (observer form, m1 = 1, B22[0] = 1).
    T : (n, n) ndarray
        The state map x' = T x between the given system and the normalised one (its Q
        is T Q T'); an initial state x0 of the given system is T x0 in the new one.
    mirrored : bool
        Whether the directions of o and v were reversed (when L2's first Markov
        parameter is negative; see :func:`normalise`).
    """

    system: SandwichSystem
    T: NDArray[np.float64]
    mirrored: bool


def _observability(A: NDArray[np.float64], C: NDArray[np.float64], name: str) -> NDArray[np.float64]:
    n = A.shape[0]
    rows = [C]
    for _ in range(n - 1):
        rows.append(rows[-1] @ A)
    O = np.vstack(rows)
    s = np.linalg.svd(O, compute_uv=False)
    if s[-1] <= _TINY * s[0]:
        raise ValueError(f"{name} is not observable from its output (its observability matrix has rank "
                         f"{int(np.sum(s > _TINY * s[0]))} < {n}); a block of lower order gives the same behaviour")
    return O


def normalise(system: SandwichSystem) -> Normalised:
    """An equivalent system in the identified structure: both blocks in observer form,
    m1 = 1 and B22[0] = 1 -- or, for a system with a motor encoder (one row over L1,
    y_1 = Cy1 x1 with Cy1 = k C1, k != 0, then one row over L2), the motor row
    Cy1 = C1, m1 = 1 and B22[0] free (the module docstring says why).

    The u -> y behaviour is unchanged (for an initial state x0 use ``T @ x0``; the
    offsets and R stay as they are). Without the motor encoder L2's first Markov
    parameter h = C2 B22 must not be zero (when it is, v(k) first shows in y(k+2), and
    B22[0] = 1 cannot be reached by scaling); o is scaled by c1 = m1 h, v by c2 = h.
    With the motor encoder o is scaled by c1 = |k| (then y_1 = o) and v by c2 = c1 / m1
    (then m1 = 1). When the scaling's sign is negative (h < 0, or k < 0), the slopes
    would become negative; instead the directions of o and v are both reversed, which
    swaps the rising and the falling side of the backlash (m1 <-> m2, d1 <-> d2).
    That is exact, since a step with o(k) = o(k-1) may engage either side alike
    (paper-notes §2), except where at such a step both sides' conditions hold at once
    (unequal slopes allow it far from the band): rising is tested first.

    Parameters
    ----------
    system : SandwichSystem
        With the load-side output alone (p = 1), or a motor encoder and the load-side
        output (p1 = 1, p2 = 1).

    Returns
    -------
    Normalised
        The normalised system, the state map and whether it was mirrored.

    Raises
    ------
    ValueError
        For other outputs, a motor row that is not a multiple of C1, an unobservable
        block, or h = 0 (without the motor encoder).
    """
    if not isinstance(system, SandwichSystem):
        raise ValueError(f"system must be a sandlash.SandwichSystem, got {type(system).__name__}")
    if system.p2 != 1 or system.p1 not in (0, 1):
        raise ValueError(f"identification handles one output on the L2 side (the load encoder) and at most one on "
                         f"the L1 side (a motor encoder); the system has ({system.p1}, {system.p2})")
    l1, l2, bl = system.l1, system.l2, system.backlash
    O1 = _observability(l1.A, l1.C, "l1")
    O2 = _observability(l2.A, l2.C, "l2")
    m1, m2, d1, d2, v0 = bl.params
    if system.p1:
        # the motor row must measure o: Cy1 = k C1
        row, c1row = l1.Cy[0], l1.C[0]
        k = float(row @ c1row / (c1row @ c1row))
        if not (k != 0.0 and np.allclose(row, k * c1row, rtol=1e-12, atol=1e-12 * float(np.max(np.abs(row))))):
            raise ValueError(f"l1.Cy = {row.tolist()} is not a multiple of C1 = {c1row.tolist()}: the motor encoder "
                             "must measure o, the backlash's input")
        sign = 1.0 if k > 0 else -1.0
    else:
        h = float(l2.C[0] @ l2.B)
        if abs(h) <= _TINY * max(float(np.max(np.abs(l2.B))) * float(np.max(np.abs(l2.C))), np.finfo(float).tiny):
            raise ValueError("l2's first Markov parameter C22 B22 is zero, so B22[0] = 1 cannot be reached by scaling: "
                             "the normalisation needs v(k) to show in y(k+1)")
        sign = 1.0 if h > 0 else -1.0
    if sign < 0:
        m1, m2, d1, d2, v0 = m2, m1, d2, d1, -v0
    if system.p1:
        c1 = abs(k)
        c2 = c1 / m1
    else:
        c2 = abs(h)
        c1 = m1 * c2
    T1 = sign * c1 * O1
    T2 = O2
    A11 = T1 @ l1.A @ np.linalg.inv(T1)
    B11 = T1 @ l1.B
    # L2 sees v' = c2 v (sign included): B22' = O2 B22 sign / c2.
    A22 = T2 @ l2.A @ np.linalg.inv(T2)
    B22 = sign * (T2 @ l2.B) / c2
    # Clean the structural zeros and ones the similarity transform gives to rounding.
    A11 = companion(A11[-1])
    A22 = companion(A22[-1])
    if not system.p1:
        B22[0] = 1.0
    n1, n2 = l1.n, l2.n
    T = np.zeros((n1 + n2, n1 + n2))
    T[:n1, :n1] = T1
    T[n1:, n1:] = T2
    Q = T @ system.Q @ T.T
    e1 = np.zeros((1, n1))
    e1[0, 0] = 1.0
    e2 = np.zeros((1, n2))
    e2[0, 0] = 1.0
    new = SandwichSystem(
        l1=LinearSubsystem(A11, B11, e1, name="l1", Cy=e1 if system.p1 else None),
        backlash=Backlash(m1=1.0, m2=m2 / m1, d1=c1 * d1, d2=c1 * d2, v0=c2 * v0),
        l2=LinearSubsystem(A22, B22, e2, name="l2"),
        Q=0.5 * (Q + Q.T), R=system.R, dt=system.dt, offset=system.offset,
    )
    return Normalised(system=new, T=T, mirrored=sign < 0)
