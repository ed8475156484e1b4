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

from .structure import Structure, difference_equation, from_difference_equation

__all__ = ["RecursiveResult", "recursive_pls"]


@dataclasses.dataclass(frozen=True)
class RecursiveResult:
    """Result of :func:`recursive_pls`.

    Attributes
    ----------
    theta : ndarray, the parameters in the order of :attr:`Structure.names`
    history : (passes * N, size) ndarray, theta after every sample of every pass
        (NaN rows where no update was made: the first samples of each pass, whose
        regressors reach before the record, and samples skipped for a missing y)
    residual_rms : (passes,) ndarray, RMS of the a-priori residuals of each pass
    """

    theta: np.ndarray
    history: np.ndarray
    residual_rms: np.ndarray


def _to_theta(st: Structure, p: np.ndarray) -> np.ndarray:
    n1, n2 = st.n1, st.n2
    a2, b2 = p[:n2], np.concatenate([[1.0], p[n2:2 * n2 - 1]])
    a1, b1 = p[2 * n2 - 1:2 * n2 - 1 + n1], p[2 * n2 - 1 + n1:2 * n2 - 1 + 2 * n1]
    d1, m2m1, m2d2 = p[-3:]
    m2 = 1.0 + m2m1
    A11, B11 = from_difference_equation(a1, b1)
    A22, B22 = from_difference_equation(a2, b2)
    d2 = m2d2 / m2 if m2 > 0 else 0.0
    return np.concatenate([A11[-1], B11, [d1, m2, d2], A22[-1], B22[1:]])


def _from_theta(st: Structure, theta: np.ndarray) -> np.ndarray:
    A11, B11, (d1, m2, d2), A22, B22 = st.split(theta)
    a1, b1 = difference_equation(A11, B11)
    a2, b2 = difference_equation(A22, B22)
    return np.concatenate([a2, b2[1:], a1, b1, [d1, m2 - 1.0, m2 * d2]])


def recursive_pls(
    structure: Structure,
    u: np.ndarray,
    y: np.ndarray,
    theta0: np.ndarray,
    *,
    passes: int = 6,
    p0: float = 1.0,
    forgetting: float = 0.999,
    m2_min: float = 0.05,
    progress: Optional[Callable[[int, int], None]] = None,
) -> RecursiveResult:
    """Recursive pseudo-linear least squares over ``passes`` passes of the record.

    Parameters
    ----------
    structure : Structure
    u : (N,) input
    y : (N,) output; NaN (missing) samples are skipped, with the regressors that need
        them. The record is checked as :func:`sandlash.identify.check_record` does,
        and ``theta0`` must be stable.
    theta0 : ndarray
        Starting parameters (order of :attr:`Structure.names`), e.g. a model
        identified earlier or by :func:`sandlash.identify.identify`.
    passes : int, default 6
        Passes over the record; each starts the internal signals from rest and keeps
        the parameters and the covariance.
    p0 : float, default 1
        Initial covariance p0 I of the least-squares recursion (small, because the
        start is meant to be near: a large p0 lets the first samples throw the
        parameters out of the basin).
    forgetting : float in (0, 1], default 0.999
        Forgetting factor (memory of about 1 / (1 - forgetting) samples).
    m2_min : float, default 0.05
        The recursion keeps d1 >= 0, d2 >= 0 and m2 >= m2_min after every update (an
        estimate outside that range would make the backlash undefined).
    progress : callable(done, total), optional
        Called after each pass.
    """
    from . import check_record
    from .batch import check_stable

    st = structure
    n1, n2 = st.n1, st.n2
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
    size = p.shape[0]
    i_a1 = 2 * n2 - 1
    i_b1 = i_a1 + n1
    i_d1 = size - 3
    start = max(n2, n1 + 1) + 1
    history = np.full((passes * N, st.size), np.nan)
    rms = np.empty(passes)
    y_ok = np.isfinite(y)
    P = p0 * np.eye(size)
    for ps in range(passes):
        o = np.zeros(N)
        v = np.zeros(N)
        zone = np.full(N, 2, dtype=np.int8)
        sq, count = 0.0, 0
        phi = np.empty(size)
        for k in range(1, N):
            # o(k-1) and the backlash at k-1 from the latest parameters.
            j = k - 1
            oj = 0.0
            for i in range(1, n1 + 1):
                if j - i >= 0:
                    oj += p[i_a1 + i - 1] * o[j - i] + p[i_b1 + i - 1] * u[j - i]
            o[j] = oj
            d1 = max(p[i_d1], 0.0)
            m2 = max(1.0 + p[i_d1 + 1], m2_min)
            d2 = max(p[i_d1 + 2], 0.0) / m2
            vprev = v[j - 1] if j >= 1 else 0.0
            oprev = o[j - 1] if j >= 1 else oj
            delta = oj - oprev
            if oj > vprev + d1 and delta >= 0:
                zone[j], v[j] = 1, oj - d1
            elif oj < vprev / m2 - d2 and delta < 0:
                zone[j], v[j] = 3, m2 * (oj + d2)
            else:
                zone[j], v[j] = 2, vprev
            if k < start or not y_ok[k] or not np.all(y_ok[k - n2:k]):
                continue
            f1, f2, f3 = float(zone[j] == 1), float(zone[j] == 2), float(zone[j] == 3)
            phi[:n2] = y[k - n2:k][::-1]
            for i in range(2, n2 + 1):
                phi[n2 + i - 2] = v[k - i]
            for i in range(1, n1 + 1):
                phi[i_a1 + i - 1] = f1 * o[j - i]
                phi[i_b1 + i - 1] = f1 * u[j - i]
            phi[i_d1] = -f1
            phi[i_d1 + 1] = f3 * oj
            phi[i_d1 + 2] = f3
            target = y[k] - f2 * vprev - f3 * oj
            e = target - phi @ p
            Pphi = P @ phi
            denom = forgetting + phi @ Pphi
            gain = Pphi / denom
            p = p + gain * e
            P = (P - np.outer(gain, Pphi)) / forgetting
            P = 0.5 * (P + P.T)
            p[i_d1] = max(p[i_d1], 0.0)
            p[i_d1 + 1] = max(p[i_d1 + 1], m2_min - 1.0)
            p[i_d1 + 2] = max(p[i_d1 + 2], 0.0)
            sq += e * e
            count += 1
            history[ps * N + k] = _to_theta(st, p)
        rms[ps] = np.sqrt(sq / max(count, 1))
        if progress is not None:
            progress(ps + 1, passes)
    return RecursiveResult(theta=_to_theta(st, p), history=history, residual_rms=rms)
