"""Records that start anywhere, several records of one system, and the play in the
machine's units.

Each record r has its own start: the initial state x_r(0), the backlash memory
v_r(-1) and, unless the output's zero is known, a constant offset c_r of y (an encoder
zero): y_r(k) = C2 x2_r(k) + c_r + e_r(k). :func:`fit_records` estimates them with the
model parameters by simulation error; the prediction-error stage then filters each
record from its own start (prior mean x_r(0), the memory v_r(-1), y_r - c_r).

**What an offset hides.** Shifting the backlash's output by a constant, v' = v - s,
is the same as d1' = d1 + s, d2' = d2 - s / m2 (both lines of the band move by s in v),
with c' = c + s G2(1) and L2's state moved with it: the output is unchanged. So with an
unknown offset the record determines d1 + m2 d2 but not how the band splits into d1 and
d2 (where the load's zero lies against the motor's). :func:`centred` picks the split
d1 = d2, the band centred on o = 0 at v = 0, and moves the offsets to match.

**The play.** At the input u = 0 (o = 0) the band's lines are v = -d1 and v = m2 d2;
approaching that input from below and from above leaves the output at steady values
G2(1) (d1 + m2 d2) apart (:func:`play`'s ``play_y``: the lost motion at the output).
Referred to the input, the play is the input travel that a reversal loses: in the
centred split (d1 = d2 = d) it is 2 d / G1(1), i.e. 2 (d1 + m2 d2) / ((1 + m2) G1(1))
in any split (``play_u``); with m2 = 1 both are the familiar (d1 + d2) / G1(1) and
G2(1) (d1 + d2). G1(1) = C1 (I - A11)^-1 B11 is the DC gain from u to o and G2(1) =
C2 (I - A22)^-1 B22 the one from v to y. Both plays depend on the parameters only
through quantities the record determines, with or without offsets; their standard
errors come by the delta method from the parameters' covariance (:func:`play_std`).

**With a motor encoder** (``Structure(..., p1=1)``, y = [o; C2 x2] + c + e) everything
above holds per output: each record has an offset per output (c_1 the motor
encoder's zero, which the record determines, since o follows u through L1; c_2 the
load's, which absorbs the band's shift as above), the simulation error stacks both
outputs' residuals, each divided by its output's spread (its standard deviation over
the records) so that neither encoder's units dominate, and the lost motion at the
motor encoder is 0 (o is measured before the backlash).
"""

from __future__ import annotations

import dataclasses
import warnings
from typing import Callable, Optional, Sequence, Union

import numpy as np
from numpy.typing import NDArray

from .. import _core
from .batch import Record, SimulationResult, check_stable, model_tangents, parameter_bounds
from .structure import Structure

__all__ = ["Start", "simulate_record", "rest_start", "fit_records", "records_cost", "dc_gains", "play", "play_std",
           "centred", "reversals"]

# the most directions one forward-mode run of the core carries (its MAX_DIRECTIONS)
_MAX_DIRECTIONS = 32


@dataclasses.dataclass(frozen=True)
class Start:
    """Where one record starts: the state, the backlash memory and the output offset.

    Each parameter is also the field of that name.

    Parameters
    ----------
    x0 : ndarray, shape (n,)
        The initial state x(0), in the identified structure's coordinates.
    v0 : float
        The backlash memory v(-1).
    offset : float or ndarray, shape (p,)
        The constant c added to the model's output (0 when offsets are not
        estimated): a float for one output, one value per output with a motor
        encoder.
    """

    x0: NDArray[np.float64]
    v0: float
    offset: Union[float, NDArray[np.float64]]


def simulate_record(st: Structure, theta: NDArray[np.float64], u: NDArray[np.float64],
                    start: Optional[Start] = None) -> NDArray[np.float64]:
    """The noise-free output of the model ``theta`` from a start (at rest and without
    offset when ``start`` is None).

    Parameters
    ----------
    st : Structure
        The orders.
    theta : (size,) ndarray
        The parameters.
    u : (N,) ndarray
        The input.
    start : Start, optional
        x(0), v(-1) and the offset.

    Returns
    -------
    (N,) or (N, p) ndarray
        y(k) = C2 x2(k) + c of the noise-free model ((N, p) with the motor
        encoder: y = [o; C2 x2] + c).
    """
    n = st.n1 + st.n2
    x0 = np.zeros(n) if start is None else np.ascontiguousarray(start.x0, dtype=np.float64)
    v0 = 0.0 if start is None else float(start.v0)
    model = st.core_model(theta, np.zeros((n, n)), np.eye(st.p), v0=v0)
    y = _core.clean_output(model, np.ascontiguousarray(u, dtype=np.float64), x0)
    if st.p == 1:
        y = y[:, 0]
    return y if start is None else y + start.offset


def dc_gains(st: Structure, theta: NDArray[np.float64]) -> tuple[float, float]:
    """G1(1) = C1 (I - A11)^-1 B11 and G2(1) = C2 (I - A22)^-1 B22.

    Parameters
    ----------
    st : Structure
        The orders.
    theta : (size,) ndarray
        The parameters.

    Returns
    -------
    tuple of float
        The DC gains from u to o and from v to y (inf where a block has a pole at 1).
    """
    A11, B11, _, A22, B22 = st.split(theta)
    out = []
    for A, B in ((A11, B11), (A22, B22)):
        try:
            out.append(float(np.linalg.solve(np.eye(A.shape[0]) - A, B)[0]))  # C = [1, 0, ..]
        except np.linalg.LinAlgError:
            out.append(float("inf"))
    return out[0], out[1]


def rest_start(st: Structure, theta: NDArray[np.float64], u: NDArray[np.float64], y: NDArray[np.float64],
               offset: Union[float, NDArray[np.float64]]) -> Start:
    """A start from the first samples: L1 at rest at u(0), L2 at rest at the output
    y(0) - offset, the memory the nearest point of the band to that output's v.

    Parameters
    ----------
    st : Structure
        The orders.
    theta : (size,) ndarray
        The parameters.
    u : (N,) ndarray
        The input.
    y : (N,) or (N, p) ndarray
        The record's output (NaN for a missing sample).
    offset : float or (p,) array_like
        The output offset (one per output with the motor encoder).

    Returns
    -------
    Start
        x(0), v(-1) and ``offset``. With the motor encoder L1 is at rest at the
        measured o(0) = y_1(0) - c_1 instead of at u(0).
    """
    A11, B11, (d1, m2, d2), A22, B22 = st.split(theta)
    load = y if y.ndim == 1 else y[:, -1]
    c_load = float(np.asarray(offset).reshape(-1)[-1])
    head = load[:10][np.isfinite(load[:10])]
    y0 = float(head[0]) if head.size else c_load
    g1, g2 = dc_gains(st, theta)
    level = float(u[0])
    if st.p1:
        motor = y[:10, 0][np.isfinite(y[:10, 0])]
        if motor.size and np.isfinite(g1) and g1 != 0:
            level = (float(motor[0]) - float(np.asarray(offset).reshape(-1)[0])) / g1
    x1 = np.linalg.solve(np.eye(st.n1) - A11, B11) * level
    o = x1[0]
    v = (y0 - c_load) / g2 if np.isfinite(g2) and g2 != 0 else 0.0
    v = float(np.clip(v, o - d1, m2 * (o + d2)))
    x2 = np.linalg.solve(np.eye(st.n2) - A22, B22) * v
    x0 = np.concatenate([x1, x2])
    if not np.all(np.isfinite(x0)):
        return Start(np.zeros(st.n1 + st.n2), 0.0, offset)
    return Start(x0, v, offset)


def fit_records(st: Structure, records: Sequence[Record], theta0: NDArray[np.float64],
                starts0: Sequence[Start], *, offsets: bool = True, max_evaluations: int = 400,
                fixed: bool = False, jacobian: str = "forward", abandon_above: float = np.inf,
                abandon_after: int = 10) -> tuple[SimulationResult, tuple[Start, ...]]:
    """Minimises the simulation error of all records over the parameters and each
    record's start (x(0), v(-1) and, with ``offsets``, the offset).

    Parameters
    ----------
    st : Structure
        The orders.
    records : sequence of Record
        The records (NaN in y where a sample is missing); with the motor encoder
        both outputs' residuals stack, each divided by its output's spread.
    theta0 : (size,) ndarray
        The starting parameters, stable (moved just inside the bounds).
    starts0 : sequence of Start
        Each record's starting start.
    offsets : bool, default True
        Whether the offsets are fitted (otherwise they stay as given).
    max_evaluations : int, default 400
        Largest number of evaluations of the residual (those of its Jacobian not
        counted, as scipy's least_squares counts them).
    fixed : bool, default False
        Hold the parameters at ``theta0`` and fit the starts alone (e.g. of a
        validation record).
    jacobian : {"forward", "2-point"}, default "forward"
        The residual's Jacobian: one forward-mode run of the simulation per record
        (``_core.clean_output_tangent``, exact), or scipy's forward differences (one
        simulation per column; kept to compare, benchmarks/bench_identify.py).
    abandon_above : float, default inf
        Stop the fit (reported not converged) when its cost is still above this at
        or after ``abandon_after`` iterations: a start that is not heading for a
        usable fit (identify abandons a brief fit still above 4 times the least
        cost of the brief fits so far, this round's or an earlier one's, where it
        could no longer be a candidate of the likelihood stage). A fit that meets
        its tolerances at such an iteration is reported not converged too.
    abandon_after : int, default 10
        The iterations after which ``abandon_above`` applies.

    Returns
    -------
    SimulationResult
        The parameters, the cost (the sum of squared errors over all records), the
        fit (1 - ||e|| / ||y - mean y||, each record about its own mean) and the
        evaluations.
    tuple of Start
        The fitted starts.
    """
    from scipy.optimize import least_squares

    if jacobian not in ("forward", "2-point"):
        raise ValueError(f"fit_records: jacobian must be 'forward' or '2-point', not {jacobian!r}")
    check_stable(st, np.asarray(theta0, dtype=np.float64))
    prob = _records_problem(st, records, theta0, starts0, offsets=offsets, fixed=fixed)
    iterations = [0]

    def watch(intermediate_result: object) -> None:
        # scipy's cost is half the sum of squares
        iterations[0] += 1
        if iterations[0] >= abandon_after and 2.0 * float(getattr(intermediate_result, "cost")) > abandon_above:
            raise StopIteration

    with warnings.catch_warnings(), np.errstate(over="ignore", invalid="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        res = least_squares(prob.residual, prob.p, jac=prob.jac if jacobian == "forward" else "2-point",
                            bounds=prob.bounds, method="trf", x_scale="jac", max_nfev=max_evaluations,
                            callback=watch if np.isfinite(abandon_above) else None)
    cost, fit = prob.measure(res.x)
    theta, starts = prob.unpack(res.x)
    return (SimulationResult(theta=theta.copy(), cost=cost, fit=fit, evaluations=int(res.nfev),
                             converged=bool(res.status > 0)), tuple(starts))


def records_cost(st: Structure, records: Sequence[Record], theta: NDArray[np.float64],
                 starts: Sequence[Start], *, offsets: bool = True) -> tuple[float, float]:
    """The cost and the fit that :func:`fit_records` reports, of ``theta`` simulated
    from ``starts`` (one per record) on ``records``, nothing fitted.

    Parameters
    ----------
    st : Structure
        The orders.
    records : sequence of Record
        The records.
    theta : (size,) ndarray
        The parameters.
    starts : sequence of Start
        Each record's start (x(0), v(-1), the offsets).
    offsets : bool, default True
        As in :func:`fit_records` (the offsets are the starts' either way).

    Returns
    -------
    cost : float
        The sum of squared (with the motor encoder: weighted) simulation errors over
        the observed samples.
    fit : float
        1 - ||e|| / ||y - mean y||.
    """
    prob = _records_problem(st, records, theta, starts, offsets=offsets, fixed=True)
    return prob.measure(prob.p)


@dataclasses.dataclass(frozen=True)
class _Problem:
    """fit_records' least-squares problem: the starting vector p = [theta (absent when
    fixed), per record x(0), lambda, offsets], its bounds, the weighted residual of the
    finite samples, its Jacobian (a callable, or '2-point'), the map back to the
    parameters and starts, and the spread the fit is measured against."""

    p: NDArray[np.float64]
    bounds: tuple[NDArray[np.float64], NDArray[np.float64]]
    residual: Callable[[NDArray[np.float64]], NDArray[np.float64]]
    jac: Union[str, Callable[[NDArray[np.float64]], NDArray[np.float64]]]
    unpack: Callable[[NDArray[np.float64]], tuple[NDArray[np.float64], list[Start]]]
    spread: NDArray[np.float64]

    def measure(self, pp: NDArray[np.float64]) -> tuple[float, float]:
        """The cost (sum of squared weighted residuals) and the fit 1 - ||e|| / ||spread|| at ``pp``."""
        e = self.residual(pp)
        return float(e @ e), 1.0 - float(np.linalg.norm(e) / np.linalg.norm(self.spread))


def _records_problem(st: Structure, records: Sequence[Record], theta0: NDArray[np.float64],
                     starts0: Sequence[Start], *, offsets: bool, fixed: bool) -> _Problem:
    """The problem :func:`fit_records` solves (its parameters as there)."""
    k, n = st.size, st.n1 + st.n2
    b = st.backlash_slice.start
    # per record: x(0), where v(-1) lies across the band at o(0) (0: on the rising
    # line, 1: on the falling one; a memory outside the band is not one the backlash
    # can hold, and the filter's play operator would treat it otherwise), the offset
    no = st.p * int(offsets)  # offsets per record
    per = n + 1 + no
    lb, ub = parameter_bounds(st)
    extra_lb = np.tile(np.concatenate([np.full(n, -np.inf), [0.0], [-np.inf] * no]), len(records))
    extra_ub = np.tile(np.concatenate([np.full(n, np.inf), [1.0], [np.inf] * no]), len(records))
    lb = np.concatenate([lb, extra_lb])
    ub = np.concatenate([ub, extra_ub])
    oks = [np.isfinite(r.y) for r in records]
    if st.p > 1:
        # each output's residuals divided by its spread over the records (the encoders'
        # units differ): the cost is the sum of the outputs' relative squared errors
        pooled = np.vstack([r.y for r in records])
        scale = np.array([float(np.nanstd(pooled[:, j])) for j in range(st.p)])
        scale = np.where(scale > 0, scale, 1.0)
        weights = [np.broadcast_to(1.0 / scale, r.y.shape)[ok] for r, ok in zip(records, oks)]
    else:
        weights = [np.ones(int(ok.sum())) for ok in oks]
    ys = [r.y[ok] for r, ok in zip(records, oks)]
    total = sum(y.shape[0] for y in ys)
    theta0 = np.asarray(theta0, dtype=np.float64)

    def band(theta: NDArray[np.float64], x0: NDArray[np.float64]) -> tuple[float, float]:
        d1, m2, d2 = (float(x) for x in theta[b:b + 3])
        o = float(x0[0])
        return o - d1, m2 * (o + d2)

    p0: list[NDArray[np.float64]] = [theta0]
    for s in starts0:
        lo, hi = band(theta0, s.x0)
        lam = float(np.clip((s.v0 - lo) / (hi - lo), 0.0, 1.0)) if hi > lo else 0.0
        p0 += [np.asarray(s.x0, dtype=np.float64), np.array([lam])] + (
            [np.asarray(s.offset, dtype=np.float64).reshape(-1)] if offsets else [])
    p = np.clip(np.concatenate(p0), lb + 1e-12, ub - 1e-12)
    given = [s.offset for s in starts0]
    if fixed:
        p, lb, ub = p[k:], lb[k:], ub[k:]

    def unpack(pp: NDArray[np.float64]) -> tuple[NDArray[np.float64], list[Start]]:
        out = []
        if fixed:
            pp = np.concatenate([theta0, pp])
        theta = pp[:k]
        for r in range(len(records)):
            q = pp[k + r * per:k + (r + 1) * per]
            lo, hi = band(theta, q[:n])
            if not offsets:
                c = given[r]
            elif st.p == 1:
                c = float(q[n + 1])
            else:
                c = q[n + 1:n + 1 + st.p].copy()
            out.append(Start(q[:n].copy(), lo + float(q[n]) * max(hi - lo, 0.0), c))
        return theta, out

    def residual(pp: NDArray[np.float64]) -> NDArray[np.float64]:
        theta, starts = unpack(pp)
        try:
            e = np.concatenate([(simulate_record(st, theta, rec.u, s)[ok] - y) * w
                                for rec, s, ok, y, w in zip(records, starts, oks, ys, weights)])
        except (ValueError, ArithmeticError, _core.NumericalError, _core.NonFiniteError):
            return np.full(total, 1e150)
        if not np.all(np.isfinite(e)):
            return np.full(total, 1e150)
        return np.clip(e, -1e150, 1e150)

    jac = _records_jacobian(st, records, oks, weights, offsets=offsets, fixed=fixed,
                            unpack=unpack, residual=residual, bounds=(lb, ub))
    if st.p == 1:
        spread = np.concatenate([y - y.mean() for y in ys])
    else:  # each output about its own mean
        spread = np.concatenate([(r.y - np.nanmean(r.y, axis=0))[ok] * w for r, ok, w in zip(records, oks, weights)])
    return _Problem(p=p, bounds=(lb, ub), residual=residual, jac=jac, unpack=unpack, spread=spread)


def _forward_difference(fun: Callable[[NDArray[np.float64]], NDArray[np.float64]], x: NDArray[np.float64],
                        lb: NDArray[np.float64], ub: NDArray[np.float64]) -> NDArray[np.float64]:
    """Forward differences of ``fun`` at ``x`` with scipy's '2-point' steps (sqrt(eps)
    relative, at least sqrt(eps); taken backwards where the forward step would leave
    the bounds)."""
    f0 = fun(x)
    J = np.empty((f0.shape[0], x.shape[0]))
    h = np.sqrt(np.finfo(np.float64).eps) * np.where(x >= 0, 1.0, -1.0) * np.maximum(1.0, np.abs(x))
    h = np.where((x + h > ub) & (x - h >= lb), -h, h)
    for i in range(x.shape[0]):
        xi = x.copy()
        xi[i] += h[i]
        J[:, i] = (fun(xi) - f0) / (xi[i] - x[i])
    return J


def _records_jacobian(st: Structure, records: Sequence[Record],
                      oks: Sequence[NDArray[np.bool_]], weights: Sequence[NDArray[np.float64]], *, offsets: bool,
                      fixed: bool, unpack: Callable[[NDArray[np.float64]], tuple[NDArray[np.float64], list[Start]]],
                      residual: Callable[[NDArray[np.float64]], NDArray[np.float64]],
                      bounds: tuple[NDArray[np.float64], NDArray[np.float64]]
                      ) -> Union[str, Callable[[NDArray[np.float64]], NDArray[np.float64]]]:
    """The Jacobian of :func:`fit_records`' residual as a callable for least_squares:
    one forward-mode run of the clean output per record (``_core.clean_output_tangent``)
    along the parameters (unless ``fixed``), that record's x(0) and its lambda (the
    memory v(-1) = lo + lambda max(hi - lo, 0) carried into the backlash's v0 by the
    chain rule), the offsets' columns analytic. '2-point' where a record needs more
    directions than the core carries; forward differences at a point where the
    simulation or its tangent run fails."""
    k, n = st.size, st.n1 + st.n2
    b = st.backlash_slice.start
    kk = 0 if fixed else k  # the parameters' columns
    dirs = kk + n + 1
    if dirs > _MAX_DIRECTIONS:
        return "2-point"
    no = st.p * int(offsets)
    per = n + 1 + no
    width = kk + len(records) * per
    lb, ub = bounds
    # the directions' derivatives of the model's entries (the 11 arrays of
    # _core.Tangents), all constant but v0's: the parameters' (each parameter is one
    # entry of A11, B11, the backlash or A22, B22: its block of the unit vector), then
    # x(0)'s unit seeds, then lambda (moving v0 alone)
    # (the parameters' rows as the likelihood's tangents give them, the rest zero)
    tangents = [np.concatenate([a, np.zeros((dirs - kk,) + a.shape[1:])])
                for a in model_tangents(st, np.zeros(k), np.arange(kk), n)]
    tangents[9][kk:kk + n] = np.eye(n)
    us = [np.ascontiguousarray(r.u, dtype=np.float64) for r in records]
    rows = np.cumsum([0] + [int(ok.sum()) for ok in oks])
    # the residual's rows are the finite samples, row-major over (k, output): those of
    # the tangent run's (N p, dirs) rows, all of them where no sample is missing
    flat = [None if ok.all() else ok.reshape(-1) for ok in oks]
    unit = [bool(np.all(w == 1.0)) for w in weights]
    # per record and offset column, the rows of its output (with several outputs)
    offset_rows = [[np.nonzero(np.nonzero(ok)[1] == j)[0] for j in range(st.p)] if ok.ndim == 2 else []
                   for ok in oks]
    errors = (ValueError, ArithmeticError, _core.NumericalError, _core.NonFiniteError)
    # a column whose change over a step of sqrt(eps) relative (scipy's '2-point' step)
    # stays below the rounding of the weighted output is no information, and is set to
    # zero, as differences would find it: least_squares' x_scale="jac" divides each
    # variable by its column's norm, and a norm of rounding size (an x(0) entry whose
    # effect has decayed before the backlash first moves: 1e-25 on a slow ramp) would
    # scale that variable by 1e25 and wreck the steps
    eps = float(np.finfo(np.float64).eps)
    resolution = eps * float(np.sqrt(sum(float(np.sum((y * w) ** 2)) for y, w in zip(
        (r.y[ok] for r, ok in zip(records, oks)), weights))))

    def tangent_jacobian(pp: NDArray[np.float64]) -> NDArray[np.float64]:
        theta, starts = unpack(pp)
        d1, m2, d2 = (float(x) for x in theta[b:b + 3])
        J = np.zeros((int(rows[-1]), width))
        for r, (s, ok, w) in enumerate(zip(starts, oks, weights)):
            lam = float(pp[kk + r * per + n])
            o = float(s.x0[0])
            lo, hi = o - d1, m2 * (o + d2)
            # v0 = (1 - lambda) lo + lambda hi inside the band's width, lo where the
            # band is empty (hi <= lo)
            dv0 = np.zeros(dirs)
            if hi > lo:
                if kk:
                    dv0[b], dv0[b + 1], dv0[b + 2] = -(1.0 - lam), lam * (o + d2), lam * m2
                dv0[kk] = (1.0 - lam) + lam * m2
                dv0[kk + n] = hi - lo
            else:
                if kk:
                    dv0[b] = -1.0
                dv0[kk] = 1.0
            bl = tangents[3].copy()
            bl[:, 4] = dv0
            t = tuple(tangents[:3]) + (bl,) + tuple(tangents[4:])
            model = st.core_model(theta, np.zeros((n, n)), np.eye(st.p), v0=float(s.v0))
            # (the core refuses a run whose output or derivatives are not finite)
            _, dy = _core.clean_output_tangent(model, us[r], np.ascontiguousarray(s.x0, dtype=np.float64), t)
            d = dy.reshape(-1, dirs)
            if flat[r] is not None:
                d = d[flat[r]]
            if not unit[r]:
                d = d * w[:, None]
            block = J[rows[r]:rows[r + 1]]
            c0 = kk + r * per
            if c0 == kk:  # the first record's columns follow the parameters'
                block[:, :kk + n + 1] = d
            else:
                block[:, :kk] = d[:, :kk]
                block[:, c0:c0 + n + 1] = d[:, kk:]
            if offsets:  # d e / d c_j = w on output j's rows
                if st.p == 1:
                    block[:, c0 + n + 1] = w
                else:
                    for j, at in enumerate(offset_rows[r]):
                        block[at, c0 + n + 1 + j] = w[at]
        norms = np.sqrt(np.einsum("ij,ij->j", J, J))
        J[:, norms * np.sqrt(eps) * np.maximum(1.0, np.abs(pp)) <= resolution] = 0.0
        return J

    def jacobian(pp: NDArray[np.float64]) -> NDArray[np.float64]:
        try:
            return tangent_jacobian(pp)
        except errors:  # the simulation failed here (the residual's 1e150)
            return _forward_difference(residual, pp, lb, ub)

    return jacobian


def _band(theta: NDArray[np.float64], st: Structure) -> tuple[float, float, float]:
    d1, m2, d2 = (float(x) for x in theta[st.backlash_slice])
    return d1, m2, d2


def play(st: Structure, theta: NDArray[np.float64]) -> tuple[float, float]:
    """The play referred to the input and the lost motion at the output (the module
    docstring defines both).

    Parameters
    ----------
    st : Structure
        The orders.
    theta : (size,) ndarray
        The parameters.

    Returns
    -------
    play_u : float
        2 (d1 + m2 d2) / ((1 + m2) G1(1)), in units of u.
    play_y : float
        G2(1) (d1 + m2 d2), in units of y.
    """
    d1, m2, d2 = _band(theta, st)
    g1, g2 = dc_gains(st, theta)
    width = d1 + m2 * d2
    return 2.0 * width / ((1.0 + m2) * g1), g2 * width


def play_std(st: Structure, theta: NDArray[np.float64], cov: NDArray[np.float64]) -> tuple[float, float]:
    """Standard errors of :func:`play` by the delta method (central differences of the
    plays, the parameters' covariance ``cov[:size, :size]``).

    Parameters
    ----------
    st : Structure
        The orders.
    theta : (size,) ndarray
        The parameters.
    cov : (m, m) ndarray, m >= size
        Their covariance first (the noise's rows after it are not used).

    Returns
    -------
    tuple of float
        The standard errors of play_u and play_y (NaN where ``cov`` is not finite).
    """
    k = st.size
    c = np.asarray(cov, dtype=np.float64)[:k, :k]
    if not np.all(np.isfinite(c)):
        return float("nan"), float("nan")
    J = np.zeros((2, k))
    for i in range(k):
        h = 1e-6 * max(abs(theta[i]), 1e-2)
        tp, tm = theta.copy(), theta.copy()
        tp[i] += h
        tm[i] -= h
        J[:, i] = (np.array(play(st, tp)) - np.array(play(st, tm))) / (2.0 * h)
    var = np.einsum("ij,jk,ik->i", J, c, J)
    return float(np.sqrt(max(var[0], 0.0))), float(np.sqrt(max(var[1], 0.0)))


def centred(st: Structure, theta: NDArray[np.float64], cov: NDArray[np.float64],
            starts: Sequence[Start]) -> tuple[NDArray[np.float64], NDArray[np.float64], tuple[Start, ...]]:
    """The equivalent model whose band is centred (d1 = d2), with the offsets, the
    memories and L2's initial states moved to match, and the covariance carried over
    (delta method: the map is linear in d1, d2 for a given m2).

    Parameters
    ----------
    st : Structure
        The orders.
    theta : (size,) ndarray
        The parameters.
    cov : (m, m) ndarray, m >= size
        Their covariance first (the rows after size are carried over as they are).
    starts : sequence of Start
        The records' starts.

    Returns
    -------
    theta : (size,) ndarray
        With d1 = d2 = (d1 + m2 d2) / (1 + m2).
    cov : (m, m) ndarray
        J cov J' with J the map's Jacobian (d1 and d2 then perfectly correlated).
    tuple of Start
        The starts, v(-1) - s, x2(0) - s (I - A22)^-1 B22 and the offset + s G2(1) (of
        the load-side output; a motor encoder's offset does not move), s the shift
        d1' - d1.
    """
    b = st.backlash_slice.start
    d1, m2, d2 = _band(theta, st)
    d = (d1 + m2 * d2) / (1.0 + m2)
    s = d - d1
    out = theta.copy()
    out[b] = out[b + 2] = d
    m = cov.shape[0]
    J = np.eye(m)
    row = np.zeros(m)
    row[b] = 1.0 / (1.0 + m2)
    row[b + 2] = m2 / (1.0 + m2)
    row[b + 1] = (d2 - d1) / (1.0 + m2) ** 2  # d/dm2 of (d1 + m2 d2) / (1 + m2)
    J[b] = J[b + 2] = row
    with np.errstate(invalid="ignore"):
        new_cov = J @ cov @ J.T if np.all(np.isfinite(cov)) else cov.copy()
    _, _, _, A22, B22 = st.split(theta)
    _, g2 = dc_gains(st, theta)
    rest2 = np.linalg.solve(np.eye(st.n2) - A22, B22)
    def shifted(c: Union[float, NDArray[np.float64]]) -> Union[float, NDArray[np.float64]]:
        if st.p == 1:
            return c + s * g2
        c2 = np.array(c, dtype=np.float64).reshape(-1).copy()
        c2[st.p1:] += s * g2
        return c2

    moved = tuple(Start(np.concatenate([x.x0[:st.n1], x.x0[st.n1:] - s * rest2]), x.v0 - s, shifted(x.offset))
                  for x in starts)
    return out, new_cov, moved


def reversals(u: NDArray[np.float64]) -> int:
    """How often the input reverses its direction: sign changes of its nonzero steps.

    Parameters
    ----------
    u : (N,) ndarray
        The input.

    Returns
    -------
    int
        The number of reversals.
    """
    du = np.diff(np.asarray(u, dtype=np.float64))
    scale = float(np.max(np.abs(du), initial=0.0))
    moves = np.sign(du[np.abs(du) > 1e-9 * scale]) if scale > 0 else np.zeros(0)
    return int(np.sum(moves[1:] != moves[:-1]))
