"""Recursive pseudo-linear least squares with key-term separation.

In the spirit of the paper's reference [12] (key-term separation for sandwich systems
with backlash): the output equation is written so that it is linear in the parameters,
and the signals that are not measured (o, v and the backlash zone) are replaced by their
estimates from the current parameters.

With the normalisation of :mod:`.structure` (m1 = 1, L2's first Markov parameter 1),
L2 in difference-equation form reads

    y(k) = sum_i a2_i y(k-i) + v(k-1) + sum_{i>=2} b2_i v(k-i)

The key term v(k-1) is separated with the backlash's switching functions f1 (rising),
f2 (memory), f3 (falling) of step k-1 (m1 = 1):

    v(k-1) = f1 (o(k-1) - d1) + f3 (o(k-1) + (m2 - 1) o(k-1) + m2 d2) + f2 v(k-2)

and in its rising branch the key term o(k-1) of L1 is separated once more,

    o(k-1) = sum_i a1_i o(k-1-i) + sum_i b1_i u(k-1-i).

So with the measured y, u and the estimated ô, v̂, f,

    y(k) - f2 v̂(k-2) - f3 ô(k-1) = phi(k)' p,
    phi(k) = [y(k-i), v̂(k-i) (i >= 2), f1 ô(k-1-i), f1 u(k-1-i), -f1, f3 ô(k-1), f3]

is linear in p = [a2 (n2), b2_2.. (n2 - 1), a1 (n1), b1 (n1), d1, m2 - 1, m2 d2], and
recursive least squares estimates p one sample at a time. ô(k) comes from L1's
difference equation with the latest parameters (an auxiliary model), v̂(k) and the zone
from the backlash with the latest d1, m2, d2 applied to ô. Several passes over the
record refine the internal estimates; the covariance carries over from pass to pass.

Like every pseudo-linear regression it converges only from a start near enough: L1's
parameters are informed only while the estimated backlash is rising, so from a start
with L1 = 0 (ô = 0, never rising) it stays there, and from a start far off it can settle
where L2 has absorbed L1's dynamics. :func:`sandlash.identify.identify` therefore
starts its batch refinement from seeded linear (ARX) fits instead; this estimator is
for refining a model on line from a start near the truth (docs/identification.md has
the measurements).
"""

from __future__ import annotations

import dataclasses
import warnings
from typing import Callable, Optional

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import _core
from .batch import check_stable
from .checks import check_record
from .structure import Structure, difference_equation, markov_parameters

__all__ = ["RecursiveResult", "recursive_pls", "M2_GUARD"]

# The recursion guard of m2: after every update the recursion projects m2 back to at
# least this, and runs its auxiliary backlash with at least it. It is not the model
# floor of m2 (``sandlash._core.M2_FLOOR`` = 1e-3, which the batch fits and the tracker
# use): it guards a regression whose intermediate estimates can wander far while the
# auxiliary model's zones are still wrong, and a falling slope near 1e-3 puts the
# falling threshold v / m2 so far out that the zones, and with them the regressors,
# lose the falling branch. Measured on examples/recursive_study.py: 8 of its 96 runs
# reach the guard on the way, and with the guard at the model floor those 8 end
# elsewhere (one at m2 = 0.24 instead of 1.03); the other 88 do not depend on it.
M2_GUARD = 0.05


@dataclasses.dataclass(frozen=True)
class RecursiveResult:
    """Result of :func:`recursive_pls`.

    Each parameter is also the field of that name.

    Parameters
    ----------
    theta : ndarray, shape (size,)
        The parameters after the last pass, in the order of :attr:`Structure.names`.
    history : ndarray, shape (passes * N, size)
        theta after every sample of every pass (NaN rows where no update was made:
        the first samples of each pass, whose regressors reach before the record, and
        samples skipped for a missing y).
    residual_rms : ndarray, shape (passes,)
        The RMS of the a-priori residuals of each pass.
    """

    theta: NDArray[np.float64]
    history: NDArray[np.float64]
    residual_rms: NDArray[np.float64]


def _to_theta_rows(st: Structure, p: NDArray[np.float64]) -> NDArray[np.float64]:
    """The parameters (order of :attr:`Structure.names`) of each row of regression
    parameters ``p`` (M, size): each block's observer form (:func:`markov_parameters`) and the
    backlash's (d1, m2, d2) from (d1, m2 - 1, m2 d2)."""
    n1, n2 = st.n1, st.n2
    a2, b2 = p[:, :n2], np.concatenate([np.ones((p.shape[0], 1)), p[:, n2:2 * n2 - 1]], axis=1)
    a1, b1 = p[:, 2 * n2 - 1:2 * n2 - 1 + n1], p[:, 2 * n2 - 1 + n1:2 * n2 - 1 + 2 * n1]
    d1, m2m1, m2d2 = p[:, -3], p[:, -2], p[:, -1]
    m2 = 1.0 + m2m1
    B11 = markov_parameters(a1, b1)
    B22 = markov_parameters(a2, b2)
    positive = m2 > 0
    d2 = np.where(positive, m2d2 / np.where(positive, m2, 1.0), 0.0)
    # observer form: the last row of A is alpha reversed
    return np.concatenate([a1[:, ::-1], B11, d1[:, None], m2[:, None], d2[:, None], a2[:, ::-1], B22[:, 1:]], axis=1)


def _to_theta(st: Structure, p: NDArray[np.float64]) -> NDArray[np.float64]:
    return _to_theta_rows(st, p[None, :])[0]


def _from_theta(st: Structure, theta: ArrayLike) -> NDArray[np.float64]:
    A11, B11, (d1, m2, d2), A22, B22 = st.split(theta)
    a1, b1 = difference_equation(A11, B11)
    a2, b2 = difference_equation(A22, B22)
    return np.concatenate([a2, b2[1:], a1, b1, [d1, m2 - 1.0, m2 * d2]])


def recursive_pls(
    structure: Structure,
    u: ArrayLike,
    y: ArrayLike,
    theta0: ArrayLike,
    *,
    passes: int = 6,
    rls_cov0: float = 1.0,
    forgetting: float = 0.999,
    m2_guard: float = M2_GUARD,
    progress: Optional[Callable[[int, int], None]] = None,
) -> RecursiveResult:
    """Recursive pseudo-linear least squares over ``passes`` passes of the record.

    Parameters
    ----------
    structure : Structure
        The orders n1, n2 of the model and the order of the parameters; the load
        encoder alone (``p1 = 0``: a structure with the motor encoder is refused).
    u : array_like, (N,)
        The input, finite.
    y : array_like, (N,) or (N, 1)
        The output; NaN (missing) samples are skipped, with the regressors that need
        them. The record is checked as :func:`sandlash.identify.check_record` does
        (its warnings are not given here), and ``theta0`` must be stable.
    theta0 : ndarray
        Starting parameters (order of :attr:`Structure.names`), e.g. a model
        identified earlier or by :func:`sandlash.identify.identify`.
    passes : int, default 6
        Passes over the record; each starts the internal signals from rest and keeps
        the parameters and the covariance.
    rls_cov0 : float, default 1
        Initial covariance rls_cov0 I of the least-squares recursion (not the state
        prior P0 of the filters; small, because the
        start is meant to be near: a large one lets the first samples throw the
        parameters out of the basin).
    forgetting : float in (0, 1], default 0.999
        Forgetting factor (memory of about 1 / (1 - forgetting) samples).
    m2_guard : float > 0, default M2_GUARD (0.05)
        The recursion guard: the recursion keeps d1 >= 0, d2 >= 0 and m2 >= m2_guard
        after every update (an estimate outside that range would make the backlash
        undefined). Deliberately larger than the model floor ``M2_FLOOR`` (see
        :data:`M2_GUARD`).
    progress : callable(done, total), optional
        Called after each pass with the number of passes done and ``passes``; None
        reports nothing.

    Returns
    -------
    RecursiveResult
        The final parameters, their history sample by sample and the residual RMS of
        each pass.


    Notes
    -----
    The per-sample loop (backlash step, L1's output from the current parameters, the
    regressor, the update with forgetting and the projections) runs in the Rust core,
    one pass at a time with the GIL released.
    """
    st = structure
    n1, n2 = st.n1, st.n2
    if st.p1:
        raise ValueError("the recursive estimator handles the load encoder alone (Structure(n1, n2), outputs (0, 1)); "
                         "with the motor encoder use identify(..., outputs=(1, 1))")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the same checks as identify; its warnings are identify's to give
        rec = check_record(u, y, st)
    u, y = rec.u, rec.y
    theta0 = np.asarray(theta0, dtype=np.float64)
    st.split(theta0)
    check_stable(st, theta0)
    N = u.shape[0]
    if not (isinstance(passes, (int, np.integer)) and passes >= 1):
        raise ValueError(f"passes must be an integer >= 1, got {passes!r}")
    if not (0.0 < forgetting <= 1.0):
        raise ValueError(f"forgetting must be in (0, 1], got {forgetting}")
    p = _from_theta(st, np.asarray(theta0, dtype=np.float64))
    # the per-sample loop runs in the core (sandlash-core/src/recursive.rs), one pass at
    # a time with the GIL released; tests/reference.py keeps it as a plain numpy loop
    out = _core.recursive_pls(n1, n2, np.ascontiguousarray(u), np.ascontiguousarray(y), p, int(passes), float(rls_cov0),
                              float(forgetting), float(m2_guard), progress)
    history = np.full((passes * N, st.size), np.nan)
    history[out.updated] = _to_theta_rows(st, out.history[out.updated])
    return RecursiveResult(theta=_to_theta(st, out.p), history=history, residual_rms=out.residual_rms)
