"""Batch refinement: simulation error and prediction error.

``simulation_fit`` minimises the simulation error sum_k (y(k) - y_sim(k))^2 of the
noise-free model started at rest (the trust-region reflective least squares of
scipy.optimize.least_squares, which keeps d >= 0 and m2 > 0; its Jacobian by
forward-mode differentiation of the simulation, ``_core.clean_output_tangent``). It needs no noise model and has a wide basin, so it is
the stage that runs from many starts.

``prediction_fit`` maximises the Gaussian likelihood of the innovations of the
augmented unscented filter (``estimate(..., "ukf")``, the estimator of the estimators
issue that comes within a few per cent of a 20000-particle filter):

    -log L = 1/2 sum_k [ log S(k) + e(k)^2 / S(k) ] + const,

over the model parameters and the noise variances Q = diag(q1 I_n1, q2 I_n2), R = r,
i.e. the noise is estimated from the residuals of the filter. With p outputs (a motor
encoder and the load's) e(k) is a p-vector, S(k) a p x p matrix, R = diag(r_1 .. r_p),
and -log L = 1/2 sum_k [ log det S(k) + e(k)' S(k)^-1 e(k) ]. The iteration is Fisher
scoring with Levenberg damping; e(k) and S(k) are differentiated in forward mode: one
run of the filter over dual numbers (``_core.ukf_tangent``) carries the derivatives
along every parameter, in place of 2 (size + 2 + p) runs of central differences (which
remain as an option, ``fd_step``). The inverse of the Fisher information,

    I = sum_k [ de/dθ' de/dθ / S + 1/2 dS/dθ' dS/dθ / S^2 ],

at the optimum gives the standard errors. Whiteness of the normalised innovations is
the check that the noise model is adequate.
"""

from __future__ import annotations

import dataclasses
import warnings
from typing import Callable, Optional, Sequence, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import _checks, _core
from ..model import covariance
from .structure import Structure

__all__ = ["check_stable", "parameter_bounds", "inverse_information", "fisher_scoring", "Record", "Records", "parts", "SimulationResult",
           "PredictionResult",
           "Likelihood", "simulation_fit", "prediction_fit", "simulate_output", "model_tangents"]



@dataclasses.dataclass(frozen=True)
class Record:
    """A record to fit: input u (N,), output y (N,) with NaN for missing samples.

    Made by :func:`sandlash.identify.check_record`, which checks it; each parameter
    is also the field of that name.

    A fit takes one Record or a sequence of them (several records of one system): the
    likelihood is then the sum of the records' likelihoods, each record filtered from its
    own prior.

    Parameters
    ----------
    u : ndarray, shape (N,)
        The input, finite, float64.
    y : ndarray, shape (N,) or (N, p)
        The output, float64: (N,) for the load-side output alone, (N, p) with a motor
        encoder (its column first); NaN marks a missing sample (with any output offset
        already removed: the filter sees y as it is).
    x0 : ndarray, shape (n,), optional
        This record's filter prior mean; None (default) takes the fit's ``x0``.
    P0 : ndarray, shape (n, n), optional
        This record's filter prior covariance; None (default) takes the fit's ``P0``.
    v0 : float, default 0.0
        This record's backlash memory v(-1), known to the filter.
    """

    u: NDArray[np.float64]
    y: NDArray[np.float64]
    x0: Optional[NDArray[np.float64]] = None
    P0: Optional[NDArray[np.float64]] = None
    v0: float = 0.0

    @property
    def steps(self) -> int:
        """The number of samples N."""
        return self.u.shape[0]


#: One record, or several records of one system (their likelihoods add).
Records = Union[Record, Sequence[Record]]


def parts(rec: Records) -> tuple[Record, ...]:
    """The records of ``rec``: itself when it is one :class:`Record`.

    Parameters
    ----------
    rec : Record or sequence of Record
        One record or several.

    Returns
    -------
    tuple of Record
        The records, in order.
    """
    return (rec,) if isinstance(rec, Record) else tuple(rec)


def parameter_bounds(st: Structure) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The bounds every fit keeps the parameters in: d1, d2 >= 0 and m2 >= M2_FLOOR.

    Parameters
    ----------
    st : Structure
        The orders, which place d1, m2, d2 in the parameter vector.

    Returns
    -------
    lb, ub : (size,) ndarrays
        Lower and upper bounds in the order of :attr:`Structure.names` (-inf and inf
        where a parameter is free).
    """
    lb = np.full(st.size, -np.inf)
    ub = np.full(st.size, np.inf)
    b = st.backlash_slice.start
    lb[b] = 0.0
    # every fit keeps m2 at or above the model floor of the core (times m1 = 1), the
    # one the tracker's sigma points are clipped to: the backlash needs m2 > 0
    lb[b + 1] = _core.M2_FLOOR
    lb[b + 2] = 0.0
    return lb, ub


def default_P0(st: Structure, rec: Records) -> NDArray[np.float64]:
    """The filter prior's covariance of the prediction-error fit when none is given:
    1e-4 var(y) I (y of all the records), at least 1e-12 I.

    Parameters
    ----------
    st : Structure
        The orders n1, n2.
    rec : Record or sequence of Record
        The record(s).

    Returns
    -------
    (n, n) ndarray
        The prior covariance.
    """
    y = np.concatenate([r.y.reshape(-1) for r in parts(rec)])
    ok = np.isfinite(y)
    return max(1e-4 * float(np.var(y[ok])), 1e-12) * np.eye(st.n1 + st.n2)


def simulate_output(st: Structure, theta: ArrayLike, u: ArrayLike) -> NDArray[np.float64]:
    """The noise-free output of the model ``theta`` started at rest.

    Parameters
    ----------
    st : Structure
        The orders n1, n2 of the model.
    theta : (size,) ndarray
        The parameters, in the order of :attr:`Structure.names`.
    u : (N,) array_like
        The input.

    Returns
    -------
    (N,) or (N, p) ndarray
        y(k) for k = 0 .. N-1 of the model without noise, from x(0) = 0 and the
        backlash's v(-1) = 0: (N,) for one output, (N, p) with the motor encoder.
    """
    n = st.n1 + st.n2
    model = st.core_model(theta, np.zeros((n, n)), np.eye(st.p))
    out = _core.clean_output(model, np.ascontiguousarray(u, dtype=np.float64), np.zeros(n))
    return out[:, 0] if st.p == 1 else out


@dataclasses.dataclass(frozen=True)
class SimulationResult:
    """Result of :func:`simulation_fit`.

    Each parameter is also the field of that name.

    Parameters
    ----------
    theta : ndarray, shape (size,)
        The fitted parameters, in the order of :attr:`Structure.names`.
    cost : float
        The sum of squared simulation errors over the observed samples.
    fit : float
        The simulation fit 1 - ||e|| / ||y - mean y|| over the observed samples (1 is
        a perfect fit).
    evaluations : int
        Evaluations of the residual, not counting those of the Jacobian (one
        forward-mode run of the clean simulation each).
    converged : bool, default True
        Whether the least-squares iteration met one of its convergence tests (False:
        it stopped at ``max_evaluations``).
    """

    theta: NDArray[np.float64]
    cost: float
    fit: float
    evaluations: int
    converged: bool = True


def _stable(st: Structure, theta: NDArray[np.float64]) -> bool:
    """Whether both blocks of ``theta`` have every pole inside the unit circle."""
    A11, _, _, A22, _ = st.split(theta)
    return all(float(np.max(np.abs(np.linalg.eigvals(A)))) < 1.0 for A in (A11, A22))


def check_stable(st: Structure, theta: ArrayLike, what: str = "the start") -> None:
    """Refuses a parameter vector with a block whose poles are not inside the unit
    circle (its simulation would grow without bound).

    Parameters
    ----------
    st : Structure
        The orders n1, n2, which say where A11's and A22's last rows are in ``theta``.
    theta : (size,) ndarray
        The parameters, in the order of :attr:`Structure.names`.
    what : str, default "the start"
        How the parameter vector is named in the message.

    Raises
    ------
    ValueError
        Naming the unstable block and its largest pole modulus.
    """
    A11, _, _, A22, _ = st.split(theta)
    for name, A in (("L1", A11), ("L2", A22)):
        radius = float(np.max(np.abs(np.linalg.eigvals(A))))
        if not radius < 1.0:
            raise ValueError(f"{what} has an unstable {name} (a pole of modulus {radius:.4g}); start from a stable model")


def simulation_fit(st: Structure, rec: Record, theta0: ArrayLike, *, max_evaluations: int = 400) -> SimulationResult:
    """Minimises the simulation error from ``theta0`` within :func:`parameter_bounds`
    (d >= 0, m2 >= M2_FLOOR = 1e-3, the core's ``sandlash._core.M2_FLOOR``).

    Parameters
    ----------
    st : Structure
        The orders n1, n2 of the model.
    rec : Record
        The record; missing samples of y are left out.
    theta0 : (size,) ndarray
        The start, which must be stable (it is moved just inside the bounds).
    max_evaluations : int, default 400
        Largest number of evaluations of the residual.

    Returns
    -------
    SimulationResult
        The parameters found, their cost and simulation fit, and the number of
        residual evaluations.
    """
    from scipy.optimize import least_squares

    check_stable(st, np.asarray(theta0, dtype=np.float64))
    ok = np.isfinite(rec.y)
    y = rec.y[ok]
    lb, ub = parameter_bounds(st)
    theta0 = np.clip(np.asarray(theta0, dtype=np.float64), lb + 1e-12, ub)

    def residual(theta: NDArray[np.float64]) -> NDArray[np.float64]:
        try:
            r = simulate_output(st, theta, rec.u)[ok] - y
        except (ValueError, ArithmeticError, _core.NumericalError, _core.NonFiniteError):
            return np.full(y.shape[0], 1e150)
        if not np.all(np.isfinite(r)):
            return np.full(y.shape[0], 1e150)
        return np.clip(r, -1e150, 1e150)

    n = st.n1 + st.n2
    every = np.arange(st.size)
    zeros = np.zeros(n)
    u = np.ascontiguousarray(rec.u, dtype=np.float64)

    def jacobian(theta: NDArray[np.float64]) -> NDArray[np.float64]:
        # dy/dtheta of the clean simulation in one forward-mode run (its branches
        # taken by the values, as the simulation takes them), instead of 2 size
        # simulations of central differences
        try:
            model = st.core_model(theta, np.zeros((n, n)), np.eye(st.p))
            _, dy = _core.clean_output_tangent(model, u, zeros, model_tangents(st, theta, every, n))
        except (ValueError, ArithmeticError, _core.NumericalError, _core.NonFiniteError):
            return np.zeros((y.shape[0], st.size))
        # the rows of the observed samples, in the order of rec.y[ok] (row-major over
        # (k, output) with the motor encoder)
        J = dy[ok] if ok.ndim == 2 else dy[ok, 0, :]
        return J if np.all(np.isfinite(J)) else np.zeros((y.shape[0], st.size))

    with warnings.catch_warnings(), np.errstate(over="ignore", invalid="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        res = least_squares(residual, theta0, jac=jacobian, bounds=(lb, ub), method="trf", x_scale="jac",
                            max_nfev=max_evaluations)
    e = residual(res.x)
    fit = 1.0 - float(np.linalg.norm(e) / np.linalg.norm(y - y.mean()))
    return SimulationResult(theta=res.x, cost=float(e @ e), fit=fit, evaluations=int(res.nfev),
                            converged=bool(res.status > 0))


@dataclasses.dataclass(frozen=True)
class PredictionResult:
    """Result of :func:`prediction_fit`.

    Each parameter is also the field of that name.

    Parameters
    ----------
    theta : ndarray, shape (size,)
        The model parameters (order of :attr:`Structure.names`).
    q1, q2, r : float
        The noise variances, Q = diag(q1 I_n1, q2 I_n2), R = r (with several
        outputs, r is R's first diagonal entry; ``rs`` has them all).
    cov : ndarray, shape (size + 2 + p, size + 2 + p)
        The inverse Fisher information of [theta, log q1, log q2, log r_1 ..] (inf
        throughout where the information is singular, NaN in the rows and columns of
        a parameter held fixed).
    nll : float
        -log L at the optimum (without the constant).
    innovation, innovation_var : ndarray, shape (M,), or (M, p) and (M, p, p)
        The filter's innovations e(k) at the M steps it updated (the observed steps
        after k = 0) and their variances S(k) (with several outputs, the vectors and
        their covariance matrices).
    iterations : int
        The number of scoring iterations run.
    converged : bool
        Whether the Newton decrement fell below the tolerance (False: stopped at
        ``max_iterations`` or where no damped step lowered -log L any more while the
        gradient was still large).
    evaluations : int, default 0
        Runs of the filter, finite differences included (a forward-mode sensitivity
        run counts as one).
    information : ndarray, optional
        The Fisher information over the free entries of [theta, log q1, log q2,
        log r] at the optimum (the matrix ``cov`` inverts); None when not computed.
    rs : tuple of float, default ()
        R's diagonal, r_1 .. r_p (empty means (r,): one output).
    """

    theta: NDArray[np.float64]
    q1: float
    q2: float
    r: float
    cov: NDArray[np.float64]
    nll: float
    innovation: NDArray[np.float64]
    innovation_var: NDArray[np.float64]
    iterations: int
    converged: bool
    evaluations: int = 0
    information: Optional[NDArray[np.float64]] = None
    rs: tuple[float, ...] = ()

    @property
    def noise(self) -> NDArray[np.float64]:
        """The noise variances (q1, q2, r_1 .. r_p), in the order of ``cov``'s last rows."""
        return np.array((self.q1, self.q2) + (self.rs or (self.r,)))

    @property
    def theta_se(self) -> NDArray[np.float64]:
        """Standard errors of theta (inf where the information is singular, NaN for a
        parameter held fixed)."""
        k = self.theta.shape[0]
        return np.sqrt(np.diag(self.cov)[:k])

    @property
    def noise_se(self) -> NDArray[np.float64]:
        """Standard errors of (q1, q2, r_1 .. r_p), by the delta method from log space."""
        k = self.theta.shape[0]
        return self.noise * np.sqrt(np.diag(self.cov)[k:])


def model_tangents(st: Structure, z: NDArray[np.float64], idx: NDArray[np.intp], n: int) -> "_core.Tangents":
    """The derivatives of the core model's entries along chosen entries of z.

    The blocks are linear in theta (each parameter is one entry of A11, B11, the
    backlash, A22 or B22), so a parameter's derivative is its block of the unit
    vector; Q and R are exponentials of the log variances. The initial state's and
    P0's derivatives are zero (a caller seeds them).

    Parameters
    ----------
    st : Structure
        The orders.
    z : ndarray
        [theta, log q1, log q2, log r_1 .. log r_p] (or theta alone when no index
        passes st.size).
    idx : (m,) int ndarray
        The entries of z to differentiate along, one direction each.
    n : int
        n1 + n2.

    Returns
    -------
    tuple of 11 ndarrays
        The arrays ``_core.ukf_tangent`` and ``_core.clean_output_tangent`` take
        (dA11, dB11, dC1, dbacklash (m1, m2, d1, d2, v0), dA22, dB22, dC, dQ, dR,
        dx0, dP0), each with m rows.
    """
    n1, n2, m = st.n1, st.n2, idx.shape[0]
    da11 = np.zeros((m, n1, n1))
    db11 = np.zeros((m, n1))
    dbl = np.zeros((m, 5))  # (m1, m2, d1, d2, v0)
    da22 = np.zeros((m, n2, n2))
    db22 = np.zeros((m, n2))
    dq = np.zeros((m, n, n))
    p = st.p
    dr = np.zeros((m, p, p))
    zero = np.zeros(st.size)
    A11_0, B11_0, _, A22_0, B22_0 = st.split(zero)
    b = st.backlash_slice.start
    for a, i in enumerate(idx):
        if i < st.size:
            if b <= i < b + 3:
                dbl[a, (2, 1, 3)[i - b]] = 1.0
                continue
            unit = zero.copy()
            unit[i] = 1.0
            A11, B11, _, A22, B22 = st.split(unit)
            da11[a], db11[a], da22[a], db22[a] = A11 - A11_0, B11 - B11_0, A22 - A22_0, B22 - B22_0
        elif i == st.size:
            dq[a, :n1, :n1] = np.exp(z[i]) * np.eye(n1)
        elif i == st.size + 1:
            dq[a, n1:, n1:] = np.exp(z[i]) * np.eye(n2)
        else:  # log r_j: R's j-th diagonal entry
            j = i - st.size - 2
            dr[a, j, j] = np.exp(z[i])
    return (da11, db11, np.zeros((m, n1)), dbl, da22, db22, np.zeros((m, p, n)), dq, dr, np.zeros((m, n)),
            np.zeros((m, n, n)))


class _Predictor:
    """e(k), S(k) of the ukf for a parameter vector z = [theta, log q1, log q2, log r_1
    .. log r_p]: e of shape (M, p), S (M, p, p) (``_core.ukf_innovations``: the
    numbers of ``_core.estimate(model, "ukf", ...)`` without its states and
    covariances), and their derivatives in z by forward-mode differentiation
    (:meth:`sensitivities`)."""

    def __init__(self, st: Structure, rec: Records, x0: NDArray[np.float64], P0: NDArray[np.float64]) -> None:
        self.st = st
        # per record: u, y, the prior and v(-1); a record's own prior overrides the fit's
        self.records = [(np.ascontiguousarray(r.u), np.ascontiguousarray(r.y.reshape(r.u.shape[0], -1)),
                         x0 if r.x0 is None else np.ascontiguousarray(r.x0),
                         P0 if r.P0 is None else np.ascontiguousarray(r.P0), float(r.v0)) for r in parts(rec)]
        self.calls = 0
        self.sensitivity_calls = 0

    def _model(self, z: NDArray[np.float64], v0: float = 0.0) -> "_core.CoreModel":
        st = self.st
        theta, lq1, lq2, lr = z[:st.size], z[st.size], z[st.size + 1], z[st.size + 2:]
        q = np.concatenate([np.full(st.n1, np.exp(lq1)), np.full(st.n2, np.exp(lq2))])
        return st.core_model(theta, np.diag(q), np.diag(np.exp(lr)), v0=v0)

    def __call__(self, z: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        self.calls += 1
        es, Ss = [], []
        for u, y, x0, P0, v0 in self.records:  # the records' likelihoods add: their innovations stack
            e, S, updated = _core.ukf_innovations(self._model(z, v0), u, y, x0, P0)
            es.append(e[updated])
            Ss.append(S[updated])
        if len(es) == 1:
            return es[0], Ss[0]
        return np.concatenate(es), np.concatenate(Ss)

    def sensitivities(self, z: NDArray[np.float64], idx: NDArray[np.intp]
                      ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """e, S at z and their derivatives de/dz_i, dS/dz_i (columns in the order of
        ``idx``) in one forward-mode run of the filter per record (``_core.ukf_tangent``),
        the records' rows stacked as :meth:`__call__` stacks them.

        Parameters
        ----------
        z : (size + 2 + p,) ndarray
            [theta, log q1, log q2, log r_1 .. log r_p].
        idx : (m,) int ndarray
            The entries of z to differentiate by (at most 32).

        Returns
        -------
        e, S : (M, p), (M, p, p) ndarrays
            As :meth:`__call__` (to rounding: the tangent run propagates P, the ukf its
            factor).
        Je, JS : (M, p, m), (M, p, p, m) ndarrays
            Their derivatives.
        """
        self.sensitivity_calls += 1
        n = self.st.n1 + self.st.n2
        t = model_tangents(self.st, z, idx, n)
        runs = []
        for u, y, x0, P0, v0 in self.records:
            e, S, de, dS, updated = _core.ukf_tangent(self._model(z, v0), u, y, x0, P0, t)
            runs.append((e[updated], S[updated], de[updated], dS[updated]))
        if len(runs) == 1:
            return runs[0]
        e, S, Je, JS = (np.concatenate([r[i] for r in runs]) for i in range(4))
        return e, S, Je, JS


# Relative step of the central differences of e(k) and S(k) (absolute for the log noise
# variances, times 10), used where prediction_fit is asked for central differences
# (``fd_step``) instead of its forward-mode derivatives: the fallback of the quadratic
# check in ``identify`` when the forward-mode information does not pass it. The
# unscented filter's sigma points run the play operator
# (Backlash::play in the core), which is continuous, so e(k) and S(k) are continuous
# in the parameters with kinks where a sigma point meets a line of the band: along
# l2.A[1,0] on the paper-xaxis record the second differences of -log L at steps of
# 1e-6 deviate from their trend by at most 7e-5 (docs/identification.md). (When the
# sigma points ran the direction-gated backlash, -log L jumped by up to 0.07 there,
# and a difference straddling a jump inflated the information by orders of
# magnitude.) A difference across a kink is a mixture of two slopes, and a
# forward-mode derivative there is one of them, so ``identify`` checks the standard
# errors against the likelihood itself and tries the steps of ``FD_STEPS``.
FD_STEP = 1e-6
FD_STEPS = (1e-6, 1e-7, 1e-5)

# The gain in -log L still predicted by scoring below which a fit has converged
# (prediction_fit's ``tol``): a two-hundredth of the rise, 1.92, that bounds a nominal
# 95 % interval.
GAIN_TOL = 0.01

# Largest condition number of the (diagonally scaled) information matrix that is
# inverted; beyond it the standard errors are reported as infinite.
MAX_CONDITION = 1e12


def fisher_scoring(e: NDArray[np.float64], S: NDArray[np.float64], Je: NDArray[np.float64],
                   JS: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The Fisher information and the gradient of -log L from the innovations and
    their derivatives.

    With W = S^-1, I_ij = sum_k [de_i' W de_j + 1/2 tr(W dS_i W dS_j)] and
    g_i = sum_k [e' W de_i + 1/2 tr(W dS_i) - 1/2 e' W dS_i W e].

    Parameters
    ----------
    e : (M, p) ndarray
        The innovations.
    S : (M, p, p) ndarray
        Their covariances.
    Je : (M, p, m) ndarray
        de/dz over the m free parameters.
    JS : (M, p, p, m) ndarray
        dS/dz.

    Returns
    -------
    info : (m, m) ndarray
        The Fisher information.
    grad : (m,) ndarray
        The gradient of -log L.
    """
    if e.shape[1] == 1:  # one output: scalar arithmetic (the results of before issue 11)
        je, js, e1 = Je[:, 0, :], JS[:, 0, 0, :], e[:, 0]
        w = 1.0 / S[:, 0, 0]
        info = (je * w[:, None]).T @ je + 0.5 * (js * (w * w)[:, None]).T @ js
        grad = je.T @ (e1 * w) + 0.5 * js.T @ (w - e1 * e1 * w * w)
        return info, grad
    W = np.linalg.inv(S)
    WJ = np.einsum("kab,kbi->kai", W, Je)
    WdS = np.einsum("kab,kbci->kaci", W, JS)
    We = np.einsum("kab,kb->ka", W, e)
    info = np.einsum("kai,kaj->ij", Je, WJ) + 0.5 * np.einsum("kabi,kbaj->ij", WdS, WdS)
    grad = (np.einsum("ka,kai->i", We, Je) + 0.5 * np.einsum("kaai->i", WdS)
            - 0.5 * np.einsum("ka,kabi,kb->i", We, JS, We))
    return info, grad


def inverse_information(info: NDArray[np.float64]) -> NDArray[np.float64]:
    """The inverse of a Fisher information (or J'J) matrix, or a matrix of inf when it
    is singular: a non-positive diagonal entry, or a condition number of the
    diagonally scaled matrix above MAX_CONDITION.

    Parameters
    ----------
    info : (m, m) ndarray
        The information matrix, symmetric.

    Returns
    -------
    (m, m) ndarray
        ``info``'s inverse (computed from the eigen-decomposition of the diagonally
        scaled matrix), or inf in every entry when it is singular or not finite.
    """
    d = np.diag(info)
    m = info.shape[0]
    if not np.all(np.isfinite(info)) or np.any(d <= 0):
        return np.full((m, m), np.inf)
    scale = 1.0 / np.sqrt(d)
    scaled = info * scale[:, None] * scale[None, :]
    lam, vec = np.linalg.eigh(0.5 * (scaled + scaled.T))
    if lam[0] <= lam[-1] / MAX_CONDITION:
        return np.full((m, m), np.inf)
    inv = (vec / lam) @ vec.T
    return inv * scale[:, None] * scale[None, :]


def _nll(e: NDArray[np.float64], S: NDArray[np.float64]) -> float:
    """1/2 sum_k [log det S(k) + e(k)' S(k)^-1 e(k)] of e (M, p), S (M, p, p) (or e, S
    of shape (M,): one output)."""
    if e.ndim == 1 or e.shape[1] == 1:
        e1, S1 = e.reshape(-1), S.reshape(-1)
        return 0.5 * float(np.sum(np.log(S1) + e1 * e1 / S1))
    _, logdet = np.linalg.slogdet(S)
    quad = np.einsum("ka,ka->", e, np.linalg.solve(S, e[..., None])[..., 0])
    return 0.5 * float(np.sum(logdet) + quad)


def _usable(e: NDArray[np.float64], S: NDArray[np.float64]) -> bool:
    """Whether the innovations are finite and their covariances positive definite."""
    if not np.all(np.isfinite(e)) or not np.all(np.isfinite(S)):
        return False
    if S.ndim <= 1 or S.shape[-1] == 1:
        return bool(np.all(S > 0))
    return bool(np.all(np.linalg.eigvalsh(S) > 0))


class Likelihood:
    """-log L of the ukf's innovations as a function of z = [theta, log q1, log q2,
    log r], for searches that need no derivatives; counts its filter runs.

    Parameters
    ----------
    st : Structure
        The orders n1, n2 of the model.
    rec : Record or sequence of Record
        The record(s); the filter skips the update where y is missing.
    x0 : (n,) ndarray
        The filter's prior mean.
    P0 : (n, n) ndarray
        The filter's prior covariance.
    """

    def __init__(self, st: Structure, rec: Records, x0: NDArray[np.float64], P0: NDArray[np.float64]) -> None:
        self._pred = _Predictor(st, rec, x0, np.ascontiguousarray(P0))
        self._st = st

    @property
    def calls(self) -> int:
        """The number of filter runs so far."""
        return self._pred.calls

    def __call__(self, z: NDArray[np.float64]) -> float:
        """-log L at z (without the constant).

        Parameters
        ----------
        z : (size + 2 + p,) ndarray
            [theta, log q1, log q2, log r_1 .. log r_p].

        Returns
        -------
        float
            -log L, or inf where a block is unstable or the filter fails or gives a
            non-finite innovation.
        """
        try:
            check_stable(self._st, z[:self._st.size])
            e, S = self._pred(z)
        except (ValueError, ArithmeticError, _core.NumericalError, _core.NonFiniteError):
            return float("inf")
        if not _usable(e, S):
            return float("inf")
        return _nll(e, S)


def prediction_fit(
    st: Structure,
    rec: Records,
    theta0: ArrayLike,
    noise0: Sequence[float],
    *,
    x0: Optional[ArrayLike] = None,
    P0: Optional[ArrayLike] = None,
    max_iterations: int = 60,
    tol: float = GAIN_TOL,
    free: Optional[ArrayLike] = None,
    progress: Optional[Callable[[int, float], None]] = None,
    fd_step: Optional[float] = None,
    information: bool = True,
    floor: float = -np.inf,
) -> PredictionResult:
    """Maximum likelihood of the ukf's innovations over theta and (q1, q2, r).

    Parameters
    ----------
    st : Structure
        The orders n1, n2 of the model; Q has q1 on L1's n1 states, q2 on L2's n2.
    rec : Record or sequence of Record
        The record(s): the likelihood is the sum over the records, each filtered from
        its own prior (its ``x0``, ``P0``, ``v0``; the arguments where it has none). The
        filter skips the update where y is missing.
    theta0 : array_like, (size,)
        The starting parameters (order of :attr:`Structure.names`); must be stable,
        and are moved into :func:`parameter_bounds`.
    noise0 : sequence of 2 + p floats
        The starting (q1, q2, r_1 .. r_p), all > 0; the fit works on their
        logarithms, kept in [-60, 20].
    x0 : array_like, (n,), optional
        The filter's prior mean, as :func:`sandlash.estimate` takes it; default zeros
        (the record starts at rest).
    P0 : float, (n,) or (n, n), optional
        The filter's prior covariance (scalar times I, diagonal, or matrix; symmetric
        positive semidefinite), as :func:`sandlash.estimate` takes it; default
        1e-4 var(y) I (at least 1e-12 I).
    max_iterations : int, default 60
        The most Fisher-scoring iterations.
    tol : float, default GAIN_TOL (0.01)
        Converged when the gain in -log L that scoring still predicts, half the
        Newton decrement g' I^-1 g, is below ``tol``. The scale is absolute, the
        likelihood's own: a nominal 95 % interval spans a rise of 1.92, so 0.01 leaves
        the optimum's place and its standard errors unchanged at the resolution that
        matters, while the kinks of the filter's -log L (where a sigma point meets a
        line of the band) keep the finite-difference gradient from falling much lower.
    free : bool mask over [theta, log q1, log q2, log r], optional
        Which of them to fit (default all); the others stay at their start. Their rows
        and columns of ``cov`` are NaN.
    progress : callable(iteration, nll), optional
        Called after each iteration with its number (from 1) and the current -log L;
        None reports nothing.
    fd_step : float, optional
        None (default): de/dz and dS/dz by forward-mode differentiation of the filter
        (one run carries the derivatives along every free parameter; exact between
        the kinks of the play operator). A float: by central differences of full
        filter runs instead, with this relative step (times 10, absolute, for the log
        noise variances; FD_STEP = 1e-6 was the default before). ``max_iterations=0``
        gives the information at the start.
    information : bool, default True
        False: the information (and ``cov``) at the end is returned only when the
        last iteration computed it there anyway (a converged fit); otherwise
        ``information`` is None and ``cov`` NaN, which saves one sensitivity run for
        a brief fit whose covariance is not used.
    floor : float, default -inf
        Stop at the start (``iterations`` 0, not converged, ``information`` None and
        ``cov`` NaN whatever ``information`` asks) when its -log L is already below
        ``floor``: for a caller that only asks whether the fit stays above it (the
        profile checks of ``identify``), since the iterations only lower -log L. The
        start's run, a forward-mode one, counts in ``evaluations``.

    Returns
    -------
    PredictionResult
        The parameters and noise variances found, their inverse Fisher information,
        -log L, the innovations and whether the iteration converged.
    """
    n = st.n1 + st.n2
    x0 = _checks.state(x0, n, "x0")
    P0 = default_P0(st, rec) if P0 is None else covariance(P0, n, "P0", definite=False)
    pred = _Predictor(st, rec, x0, np.ascontiguousarray(P0))
    lb, ub = parameter_bounds(st)
    lb = np.concatenate([lb, np.full(st.noise_size, -60.0)])
    ub = np.concatenate([ub, np.full(st.noise_size, 20.0)])
    if len(noise0) != st.noise_size:
        raise ValueError(f"noise0 must hold {st.noise_size} variances (q1, q2 and one r per output), got {len(noise0)}")
    if min(noise0) <= 0:
        raise ValueError(f"noise0 must be positive, got {noise0}")
    check_stable(st, np.asarray(theta0, dtype=np.float64))
    z = np.concatenate([np.asarray(theta0, dtype=np.float64), np.log(np.asarray(noise0, dtype=np.float64))])
    z = np.clip(z, lb, ub)

    def evaluate(zz: NDArray[np.float64]) -> tuple[float, NDArray[np.float64], NDArray[np.float64]]:
        # a trial point with an unstable block is no model of the record (identify
        # refuses such a result), though the filter may survive it for a while: on
        # a square-plus-sine record the line search accepted an L1 pole of modulus
        # 22.6, whose forward-mode run then overflowed (and raised) at step 187
        if not _stable(st, zz[:st.size]):
            return np.inf, np.empty(0), np.empty(0)
        try:
            e, S = pred(zz)
        except (ValueError, ArithmeticError, _core.NumericalError, _core.NonFiniteError):
            return np.inf, np.empty(0), np.empty(0)
        if not _usable(e, S):
            return np.inf, e, S
        return _nll(e, S), e, S

    free_idx = np.arange(z.shape[0]) if free is None else np.flatnonzero(np.asarray(free, dtype=bool))
    if free_idx.size == 0:
        raise ValueError("free must leave at least one parameter free")

    # the start's forward-mode run, where the start was evaluated by one (below)
    cached: list[tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]] = []

    def jacobians(zz: NDArray[np.float64], e: NDArray[np.float64],
                  S: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        if cached and cached[0][0] is zz:
            _, Je, JS = cached.pop()
            return Je, JS
        if fd_step is None:
            # one forward-mode run; its e, S are the ukf's to rounding, and the
            # derivatives are exact where central differences straddle kinks
            _, _, Je, JS = pred.sensitivities(zz, free_idx)
            return Je, JS
        # de/dz of shape e.shape + (free,), dS/dz of S.shape + (free,)
        Je = np.empty(e.shape + (free_idx.size,))
        JS = np.empty(S.shape + (free_idx.size,))
        for col, i in enumerate(free_idx):
            h = fd_step * max(abs(zz[i]), 1e-2) if i < st.size else 10.0 * fd_step
            zp, zm = zz.copy(), zz.copy()
            zp[i] = min(zz[i] + h, ub[i])
            zm[i] = max(zz[i] - h, lb[i])  # one-sided at a bound
            ep, Sp = pred(zp)
            em, Sm = pred(zm)
            Je[..., col] = (ep - em) / (zp[i] - zm[i])
            JS[..., col] = (Sp - Sm) / (zp[i] - zm[i])
        return Je, JS

    def scoring(zz: NDArray[np.float64], e: NDArray[np.float64],
                S: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        Je, JS = jacobians(zz, e, S)
        return fisher_scoring(e, S, Je, JS)

    f = np.inf
    if fd_step is None and (max_iterations >= 1 or information) and _stable(st, z[:st.size]):
        # the first scoring step differentiates at the start: one forward-mode run
        # gives the start's e, S (to rounding those of the plain run) and their
        # derivatives, a plain run the fewer
        try:
            e, S, Je0, JS0 = pred.sensitivities(z, free_idx)
            if _usable(e, S):
                f = _nll(e, S)
                cached.append((z, Je0, JS0))
        except (ValueError, ArithmeticError, _core.NumericalError, _core.NonFiniteError):
            pass
    if not cached:
        f, e, S = evaluate(z)
    if not np.isfinite(f):
        raise ValueError("the starting model gives a non-finite likelihood (an unstable or degenerate start)")
    if f < floor:
        max_iterations, information = 0, False
    lam = 1e-3
    converged = False
    it = 0
    scored: Optional[NDArray[np.float64]] = None
    last: tuple[NDArray[np.float64], NDArray[np.float64]] = (np.empty((0, 0)), np.empty(0))
    failed = False
    for it in range(1, max_iterations + 1):
        try:
            info, grad = last = scoring(z, e, S)
        except (ArithmeticError, _core.NonFiniteError):
            # the forward-mode run overflowed where the plain run did not (a model
            # on the edge of stability): stop here, not converged, without information
            last, scored, it, failed = (np.empty((0, 0)), np.empty(0)), None, it - 1, True
            break
        scored = z
        # the Newton decrement g' I^-1 g: about twice the gain still available
        try:
            decrement = float(grad @ np.linalg.solve(info, grad))
        except np.linalg.LinAlgError:
            decrement = np.inf
        if 0.5 * decrement < tol:
            converged = True
            break
        improved = False
        for _ in range(12):
            A = info + lam * np.diag(np.diag(info))
            try:
                step = -np.linalg.solve(A, grad)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            zn = z.copy()
            zn[free_idx] = np.clip(z[free_idx] + step, lb[free_idx], ub[free_idx])
            fn, en, Sn = evaluate(zn)
            if fn < f:
                improved = True
                z, f, e, S = zn, fn, en, Sn
                lam = max(lam / 3.0, 1e-9)
                break
            lam *= 10.0
        if progress is not None:
            progress(it, f)
        if not improved:
            # no step along the damped scoring direction lowers -log L: a minimum at
            # the resolution of the finite differences, or stuck at a bound
            converged = 0.5 * decrement < 10.0 * tol
            break
    # the information at the optimum: the last iteration's when it was computed there
    # (a convergence at the top of an iteration, or no step accepted), else anew
    final: Optional[NDArray[np.float64]] = last[0] if scored is z else None
    if final is None and information and not failed:  # (a failed run at z fails again)
        try:
            final = scoring(z, e, S)[0]
        except (ArithmeticError, _core.NonFiniteError):
            final = None
    cov = np.full((z.shape[0], z.shape[0]), np.nan)
    if final is not None:
        cov[np.ix_(free_idx, free_idx)] = inverse_information(final)
    q1, q2, *rs = (float(np.exp(x)) for x in z[st.size:])
    if st.p == 1:
        e, S = e[:, 0], S[:, 0, 0]
    return PredictionResult(theta=z[:st.size].copy(), q1=q1, q2=q2, r=rs[0], cov=cov, nll=f, innovation=e,
                            innovation_var=S, iterations=it, converged=converged,
                            evaluations=pred.calls + pred.sensitivity_calls,
                            information=final, rs=tuple(rs) if st.p > 1 else ())
