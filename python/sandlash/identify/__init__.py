"""Identification of a sandwich system with backlash from a record of u and y.

>>> from sandlash.identify import identify
>>> result = identify(u, y, orders=(2, 2), dt=0.02)        # doctest: +SKIP
>>> result.system                                           # a SandwichSystem
>>> print(result.table())                                   # parameters with standard errors

The structure and its normalisation (m1 = 1, B22[0] = 1, observer form) are in
:mod:`.structure`; :func:`normalise` maps any single-output system onto it. The
estimators:

* :func:`recursive_pls` (:mod:`.recursive`): recursive pseudo-linear least squares with
  key-term separation, the unmeasured o, v and the backlash zones replaced by their
  estimates from the current parameters.
* :func:`identify`: the batch pipeline. (1) Starts: for trial L1's (random stable poles
  and zeros, seeded) and trial backlashes, L2 is a linear ARX fit from the trial v to
  y. (2) Each start is refined by minimising the simulation error; the best few go on.
  (3) Those are refined by maximising the likelihood of the unscented filter's
  innovations (prediction error) over the parameters and the noise variances; the
  best likelihood wins, and the inverse Fisher information gives the standard errors.

What the data must hold: an input that excites the system (persistently exciting of
order n1 + n2 + 1 at least) and moves the backlash through both of its sides many
times (a record whose input never reverses is refused). A record may start anywhere:
each record's initial state, its backlash memory v(-1) and an offset of its output are
estimated with the model (:mod:`.records`); several records of one system give one
model (``identify([u1, u2], [y1, y2], ...)``).
"""

from __future__ import annotations

import dataclasses
import functools
import threading
import warnings
from typing import Any, Callable, Optional, Sequence, TypeVar, Union, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import _checks, frames
from ..model import Backlash, SandwichSystem, covariance
from .batch import (FD_STEPS, MAX_CONDITION, Likelihood, PredictionResult, Record, SimulationResult, default_P0,
                    inverse_information, parameter_bounds, parts, prediction_fit, Records, simulate_output, simulation_fit)
from .records import (Start, centred, dc_gains, fit_records, play, play_std, records_cost, rest_start,
                      simulate_record)
from .checks import IdentificationWarning, check_record
from .recursive import RecursiveResult, recursive_pls
from .structure import Normalised, Structure, difference_equation, from_difference_equation, normalise

__all__ = [
    "Identification",
    "IdentificationError",
    "Start",
    "IdentificationWarning",
    "Normalised",
    "PredictionResult",
    "RecursiveResult",
    "SimulationResult",
    "Structure",
    "check_record",
    "fit_ratio",
    "identify",
    "normalise",
    "recursive_pls",
    "simulate_output",
    "simulation_fit",
    "white_limit",
    "prediction_fit",
]


# Fewer samples than this on a side of the identified backlash (each record run from its
# estimated start) and the side's parameters are refused as not determined.
MIN_SIDE_SAMPLES = 20
# The whiteness check: the largest |autocorrelation| of the normalised innovations at
# lags 1..WHITE_LAGS must stay below WHITE_FACTOR / sqrt(N). For white innovations each
# lag is about N(0, 1/N), so the largest of 20 stays below 3 / sqrt(N) in most records;
# 6 / sqrt(N) leaves room for the small misfit of an approximate (unscented) predictor.
WHITE_LAGS = 20
WHITE_FACTOR = 6.0
# The likelihood-ratio threshold of a nominal 95 % interval for one parameter:
# -log L within chi2(1, 0.95) / 2 = 1.92 of its least value. A second fit of the record
# within that of the best one, but more than two standard errors away from it in some
# parameter, shows that parameter's two-SE interval to be too narrow.
LR_HALF_CHI2 = 1.92
# Half the chi2(13, 0.95) quantile: a second converged optimum within this of the best
# lies inside the 95 % likelihood region of all parameters at once. The likelihood then
# has several optima within the sampling noise, and which of them is the deepest
# changes from record to record: intervals around one of them do not cover (measured:
# docs/identification.md), so such a record is refused too.
JOINT_HALF_CHI2 = 11.2
# The check that the likelihood is quadratic over each two-SE interval: the profile
# likelihood of parameter i (every other parameter and the noise refitted, started
# where the quadratic model says the profile runs) must rise by 2 at theta_i +/- 2 SE_i,
# the quadratic model's value. A rise r there makes the likelihood-ratio interval
# about sqrt(2 / r) times the Wald one; below QUADRATIC_LEAST = 1.5 (an interval more
# than ~15 % too narrow) the standard error is withheld. Measured on the coverage
# study's records (examples/identification_profile.py): random binary records rise by
# 1.7 to 2.5, while a returned square-plus-sine record whose estimates lay 4.3 standard
# errors from the truth rose by only 1.2 toward it.
QUADRATIC_LEAST = 1.5
# Scoring iterations of each profile refit of that check.
PROFILE_ITERATIONS = 20
# A fit counts as converged when the gain in -log L still to be had is below this:
# scoring's predicted gain (half the Newton decrement), or, where the finite-difference
# scoring stalls, what a derivative-free search from the point still finds. 0.1 is a
# twentieth of the rise of -log L over a two-SE interval.
CONVERGED_GAIN = 0.1
# How far along the least determined direction the ridge search restarts the fit, in
# standard deviations of that direction.
RIDGE_STEPS = (-3.0, 3.0)
# Scoring iterations each candidate of a round gets before the likelihood ranks them
# (the best ``keep`` then go on to convergence).
SHORT_ITERATIONS = 6
# A brief simulation-error fit whose cost is more than this multiple of the least so
# far is no candidate for the likelihood: its misfit is several times what the noise
# leaves, and on the bench's record none of the 21 such candidates of two rounds came
# within 1431 of the best -log L after its six scoring iterations
# (benchmarks/search_trace.py). On a weakly exciting record the brief fits' costs
# cluster (the square-plus-sine records of the coverage study: most within 1.3 times
# the best), so there it drops only the starts that failed outright.
CANDIDATE_COST_RATIO = 4.0
# Iterations after which a brief simulation-error fit still above that ratio times the
# least cost so far (of this round or an earlier one: every round fits the same
# records) is abandoned. On the bench's record the fits that end within 1.5 times the
# least cost were at 1.00 .. 1.42 times it after 10 iterations, the others at 14 .. 66
# times it (benchmarks/search_trace.py, two rounds).
ABANDON_AFTER = 10
# A round ends the search (before ``rounds`` are run) when its best fit is the best so
# far, white, and reached from at least CONFIRMING_STARTS different starts: their fits
# within CONFIRMING_SE standard errors of each other in every parameter (the band
# centred with offsets). Their -log L is not compared: each candidate filters the
# records from its own start, and two fits at the same point differ by up to 30 in
# -log L through their starts alone (measured on the 20-set study's sets 2-4). A weakly
# exciting record, whose starts end in different optima, runs every round.
CONFIRMING_STARTS = 2
CONFIRMING_SE = 0.25


def white_limit(steps: int) -> float:
    """The whiteness check's threshold, ``WHITE_FACTOR / sqrt(steps)``.

    Parameters
    ----------
    steps : int
        Number of samples of the record.

    Returns
    -------
    float
        The largest |autocorrelation| of the normalised innovations (at lags 1..20)
        that the check accepts as white.
    """
    return WHITE_FACTOR / np.sqrt(max(steps, 1))


def fit_ratio(y: ArrayLike, y_model: ArrayLike) -> float:
    """The fit ``1 - ||y - y_model|| / ||y - mean(y)||`` over the samples where y is finite.

    Parameters
    ----------
    y : array_like, (N,) or (N, 1)
        The measured output; NaN marks a missing sample.
    y_model : array_like, like y
        The model's output (e.g. simulated from u alone).

    Returns
    -------
    float
        1 for a perfect fit, 0 for a model no better than the mean of y.
    """
    y = np.asarray(y, dtype=np.float64).reshape(-1)
    y_model = np.asarray(y_model, dtype=np.float64).reshape(-1)
    ok = np.isfinite(y)
    yy = y[ok]
    return 1.0 - float(np.linalg.norm(yy - y_model[ok]) / np.linalg.norm(yy - yy.mean()))


class IdentificationError(RuntimeError):
    """:func:`identify` found no model that the record determines.

    The message is one line naming the record and the parameters or the reason; the
    command line prints it and exits with status 3. Each parameter is also the
    attribute of that name.

    Parameters
    ----------
    message : str
        The one-line message.
    kind : {"not-identifiable", "not-converged", "misfit", "diverged"}
        What failed: some parameters are not determined by the record; the likelihood
        maximisation did not converge; the best fit's innovations are not white (a
        local optimum, or orders too low); or the identified model is unstable or its
        simulation not finite.
    parameters : tuple of str
        The names of the parameters concerned (empty when the whole fit failed).
    reason : str
        Why, in words (the message without the record and the names).
    result : Identification or None
        The best fit found, for inspection: its ``se`` are withheld (NaN), and its
        ``converged``, ``undetermined`` and ``reason`` say what was wrong; None when no
        fit was made.
    """

    def __init__(self, message: str, kind: str, parameters: Sequence[str] = (), reason: str = "",
                 result: Optional["Identification"] = None) -> None:
        super().__init__(message)
        self.kind = kind
        self.parameters = tuple(parameters)
        self.reason = reason
        self.result = result

    def __reduce__(self) -> tuple:
        # pickled whole (a worker process, concurrent.futures or Dask, sends it back):
        # the default pickles only args, (message,), and unpickling then lacks ``kind``
        return (type(self), (str(self), self.kind, self.parameters, self.reason, self.result), self.__dict__)


@dataclasses.dataclass(frozen=True)
class Identification:
    """The result of :func:`identify`.

    Each parameter is also the field of that name.

    Parameters
    ----------
    structure : Structure
        The orders (n1, n2) and the order of the parameters.
    theta, se : ndarray, shape (size,)
        The parameters (order of ``structure.names``) and their standard errors (not
        finite where the record does not determine a parameter; a warning says so).
    q1, q2, r : float
        The noise variances: Q = diag(q1 I_n1, q2 I_n2), R = r (with the motor
        encoder, r is R's first diagonal entry and ``rs`` holds them all).
    noise_se : ndarray, shape (2 + p,)
        The standard errors of (q1, q2, r_1 .. r_p).
    system : SandwichSystem
        The identified model, normalised (m1 = 1, B22[0] = 1, observer form; with the
        motor encoder Cy1 = C1 and B22[0] free), with its noise and ``dt``.
    fit : float
        The simulation fit 1 - ||y - y_sim|| / ||y - mean y|| over the records (the
        noise-free model from each record's estimated start, with its offset; each
        record about its own mean).
    nll : float
        -log L of the innovations at the optimum (with the simulation criterion, of
        the noise-only fit).
    whiteness : float
        The largest |autocorrelation| of the normalised innovations at lags 1..20,
        over the outputs (the check: below :func:`white_limit`, 6 / sqrt(N)).
    criterion : {"prediction", "simulation"}
        The criterion of the last stage.
    simulation : SimulationResult
        The best simulation-error fit over all rounds (with the prediction criterion,
        the winning likelihood fit started from one of the round's best simulation
        fits, not necessarily this one).
    starts : int
        The number of starting models tried, over all rounds.
    cov : ndarray
        With the prediction criterion the full (size + 3, size + 3) covariance of
        [theta, log q1, log q2, log r]; with the simulation criterion the
        (size, size) Newey-West covariance of theta.
    steps : int
        N, the records' length (summed over the records).
    prior_x0 : ndarray, shape (n,)
        The filter prior's mean used in the prediction-error stage for the first
        record (its estimated x(0) unless one was given), in the coordinates of
        ``system``.
    prior_P0 : ndarray, shape (n, n)
        The filter prior's covariance used there.
    converged : bool, default True
        Whether the last stage converged (``identify`` raises
        :class:`IdentificationError` otherwise, with this result attached).
    undetermined : tuple of str, default ()
        The parameters the record does not determine (empty for a result that
        ``identify`` returns).
    reason : str, default ""
        Why the standard errors are withheld ("" when they are not).
    evaluations : int, default 0
        Runs of the filter (or of the noise-free simulation, with the simulation
        criterion) spent by the last stage, finite differences included.
    initial : tuple of Start, default ()
        Each record's start as estimated: x(0), v(-1) and the output offset (in the
        centred split when ``offsets_estimated``).
    offsets_estimated : bool, default False
        Whether the records' output offsets were estimated (then d1 = d2, the
        centred split: only d1 + m2 d2 is determined).
    sources : tuple of str, default ()
        The records' names.
    rs : tuple of float, default ()
        R's diagonal r_1 .. r_p with the motor encoder (empty for one output: R = r).
    whiteness_outputs : tuple of float, default ()
        The whiteness of each output's normalised innovations (its maximum is
        ``whiteness``).
    """

    structure: Structure
    theta: NDArray[np.float64]
    se: NDArray[np.float64]
    q1: float
    q2: float
    r: float
    noise_se: NDArray[np.float64]
    system: SandwichSystem
    fit: float
    nll: float
    whiteness: float
    criterion: str
    simulation: SimulationResult
    starts: int
    cov: NDArray[np.float64]
    steps: int
    prior_x0: NDArray[np.float64]
    prior_P0: NDArray[np.float64]
    converged: bool = True
    undetermined: tuple[str, ...] = ()
    reason: str = ""
    evaluations: int = 0
    initial: tuple[Start, ...] = ()
    offsets_estimated: bool = False
    sources: tuple[str, ...] = ()
    rs: tuple[float, ...] = ()
    whiteness_outputs: tuple[float, ...] = ()

    @property
    def outputs(self) -> tuple[int, int]:
        """The outputs on the L1 and the L2 side, (p1, p2): (0, 1) for the load encoder
        alone, (1, 1) with the motor encoder."""
        return (self.structure.p1, 1)

    @property
    def offsets(self) -> tuple:
        """Each record's output offset (0 where offsets were not estimated; with the
        motor encoder an array of one offset per output)."""
        return tuple(s.offset for s in self.initial)

    @property
    def play_u(self) -> float:
        """The play referred to the input, 2 (d1 + m2 d2) / ((1 + m2) G1(1)), in units
        of u: (d1 + d2) / G1(1) when m2 = 1, G1(1) = C1 (I - A11)^-1 B11 the DC gain
        from u to o (:func:`sandlash.identify.records.play`)."""
        return play(self.structure, self.theta)[0]

    @property
    def play_u_std(self) -> float:
        """The standard error of :attr:`play_u` (delta method; NaN where the standard
        errors are withheld)."""
        return play_std(self.structure, self.theta, self.cov)[0] if self.reliable else float("nan")

    @property
    def play_y(self) -> NDArray[np.float64]:
        """The lost motion at each output, G2(1) (d1 + m2 d2) in units of y: the gap
        between the steady outputs at the input u = 0 approached from below and from
        above (one entry per output; 0 at a motor encoder, which measures o before
        the backlash)."""
        return np.array([0.0] * self.structure.p1 + [play(self.structure, self.theta)[1]])

    @property
    def play_y_std(self) -> NDArray[np.float64]:
        """The standard errors of :attr:`play_y` (delta method; NaN where withheld; 0
        at a motor encoder)."""
        std = play_std(self.structure, self.theta, self.cov)[1] if self.reliable else float("nan")
        return np.array([0.0] * self.structure.p1 + [std])

    @property
    def reliable(self) -> bool:
        """Whether the standard errors stand: the fit converged and the record determines
        every parameter."""
        return self.converged and not self.undetermined and not self.reason

    @property
    def names(self) -> tuple[str, ...]:
        """The parameter names, in the order of ``theta`` and ``se``."""
        return self.structure.names

    def table(self, truth: Optional[Union[Sequence[float], NDArray[np.float64]]] = None) -> str:
        """A plain-text table of the parameters with their standard errors.

        Parameters
        ----------
        truth : array_like, optional
            The true parameter vector (order of :attr:`names`); when given, the table
            adds it and the relative error of each estimate.

        Returns
        -------
        str
            One parameter a line (then the noise variances), columns aligned. For a
            result whose standard errors are withheld (not :attr:`reliable`), the
            std err column reads "withheld" and a last line gives the reason.
        """
        ok = self.reliable
        rows: list[tuple[str, ...]] = [("parameter", "estimate", "std err")
                                       + (("true", "rel err") if truth is not None else ())]
        for i, name in enumerate(self.names):
            row: tuple[str, ...] = (name, f"{self.theta[i]:.6g}", f"{self.se[i]:.2g}" if ok else "withheld")
            if truth is not None:
                row += (f"{truth[i]:.6g}", f"{(self.theta[i] - truth[i]) / abs(truth[i]):+.2%}")
            rows.append(row)
        for name, value, se in zip(self.structure.noise_names, (self.q1, self.q2) + (self.rs or (self.r,)),
                                   self.noise_se):
            row = (name, f"{value:.4g}", f"{se:.2g}" if ok else "withheld")
            rows.append(row + (("", "") if truth is not None else ()))
        widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
        text = "\n".join("  ".join(c.ljust(w) if j == 0 else c.rjust(w) for j, (c, w) in enumerate(zip(r, widths)))
                          for r in rows)
        if not ok:
            why = self.reason or ("the fit did not converge" if not self.converged else "")
            text += f"\nstandard errors withheld: {why}"
        return text


def _lfilter(alpha: NDArray[np.float64], beta: NDArray[np.float64], s: NDArray[np.float64]) -> NDArray[np.float64]:
    from scipy.signal import lfilter

    return lfilter(np.concatenate([[0.0], beta]), np.concatenate([[1.0], -alpha]), s)


def _poly_from_roots(roots: NDArray[np.float64]) -> NDArray[np.float64]:
    """alpha of z^n - alpha_1 z^{n-1} - ... with the given roots."""
    c = np.real(np.poly(roots))
    return -c[1:]


def _arx_l2(v: NDArray[np.float64], y: NDArray[np.float64],
            n2: int) -> Optional[tuple[NDArray[np.float64], NDArray[np.float64], float]]:
    """Least-squares ARX fit y(k) = sum a_i y(k-i) + sum c_i v(k-i); returns (alpha,
    beta / c_1, c_1), or None when it fails or is unstable."""
    N = y.shape[0]
    K = np.arange(n2, N)
    Phi = np.column_stack([y[K - i] for i in range(1, n2 + 1)] + [v[K - i] for i in range(1, n2 + 1)])
    target = y[K]
    ok = np.isfinite(target) & np.all(np.isfinite(Phi), axis=1)
    if ok.sum() < 4 * n2:
        return None
    c, *_ = np.linalg.lstsq(Phi[ok], target[ok], rcond=None)
    alpha, gain = c[:n2], c[n2]
    if not np.isfinite(gain) or abs(gain) < 1e-12:
        return None
    if np.max(np.abs(np.roots(np.concatenate([[1.0], -alpha])))) >= 1.0:
        return None
    return alpha, c[n2:] / gain, float(gain)


def _arx_records(vs: Sequence[NDArray[np.float64]], ys: Sequence[NDArray[np.float64]], n2: int, offsets: bool,
                 skip: int = 10) -> Optional[tuple[NDArray[np.float64], NDArray[np.float64], float, list[float]]]:
    """The ARX fit of :func:`_arx_l2` over several records at once (the first ``skip``
    samples of each left out: the trial v starts at rest, the record may not), with a
    constant term per record when ``offsets``; returns (alpha, beta / c_1, c_1, the
    records' output offsets) or None."""
    rows, targets = [], []
    R = len(ys)
    for r, (v, y) in enumerate(zip(vs, ys)):
        N = y.shape[0]
        K = np.arange(max(n2, skip), N)
        cols = [y[K - i] for i in range(1, n2 + 1)] + [v[K - i] for i in range(1, n2 + 1)]
        if offsets:
            cols += [np.full(K.shape[0], float(j == r)) for j in range(R)]
        rows.append(np.column_stack(cols))
        targets.append(y[K])
    Phi, target = np.vstack(rows), np.concatenate(targets)
    ok = np.isfinite(target) & np.all(np.isfinite(Phi), axis=1)
    if ok.sum() < 4 * n2 + R:
        return None
    c, *_ = np.linalg.lstsq(Phi[ok], target[ok], rcond=None)
    alpha, gain = c[:n2], c[n2]
    if not np.isfinite(gain) or abs(gain) < 1e-12:
        return None
    if np.max(np.abs(np.roots(np.concatenate([[1.0], -alpha])))) >= 1.0:
        return None
    level = c[2 * n2:] / (1.0 - np.sum(alpha)) if offsets else np.zeros(R)
    return alpha, c[n2:2 * n2] / gain, float(gain), [float(x) for x in level]


# A record's output offset: a float for one output, one value per output otherwise.
Level = Union[float, NDArray[np.float64]]
# Starting models: each the parameters and every record's offset.
StartList = list[tuple[NDArray[np.float64], list[Level]]]
# What a likelihood fit filtered: the records (offsets removed, each from its start)
# and the starts (x(0), v(-1), offsets) they were made from.
Held = tuple[tuple[Record, ...], tuple[Start, ...]]


def _starts(st: Structure, recs: Sequence[Record], count: int, rng: np.random.Generator, offsets: bool = True
            ) -> StartList:
    """Seeded starting points: trial L1 (random stable real poles, random real zeros,
    first Markov parameter 1), trial backlash on its output, L2 by linear ARX from the
    trial v to y over all records (with an offset per record when ``offsets``); the gain
    of that fit moves into L1 so that B22[0] = 1. Returns (theta, the records' offsets)."""
    out: StartList = []
    tries = 0
    while len(out) < count and tries < 20 * count:
        tries += 1
        alpha1 = _poly_from_roots(rng.uniform(-0.9, 0.95, st.n1))
        beta1 = np.concatenate([[1.0], -_poly_from_roots(rng.uniform(-2.0, 0.9, st.n1 - 1))]) if st.n1 > 1 else np.ones(1)
        os_ = [_lfilter(alpha1, beta1, rec.u) for rec in recs]
        so = float(np.std(np.concatenate(os_)))
        if not np.isfinite(so) or so == 0:
            continue
        d1, d2 = rng.uniform(0.0, 0.3, 2) * so
        m2 = float(rng.uniform(0.7, 1.3))
        vs = [Backlash(m1=1.0, m2=m2, d1=d1, d2=d2).apply(o)[0] for o in os_]
        arx = _arx_records(vs, [rec.y for rec in recs], st.n2, offsets)
        if arx is None or arx[2] <= 0:
            continue
        alpha2, beta2, g, level = arx
        A11, B11 = from_difference_equation(alpha1, beta1 * g)
        A22, B22 = from_difference_equation(alpha2, beta2)
        out.append((np.concatenate([A11[-1], B11, [d1 * g, m2, d2 * g], A22[-1], B22[1:]]), list(level)))
    if not out:
        raise ValueError("no usable starting model: every linear fit of L2 was unstable or had no gain "
                         "(is y related to u at all?)")
    return out


def _motor_starts(st: Structure, recs: Sequence[Record], count: int, rng: np.random.Generator, offsets: bool
                  ) -> StartList:
    """Starting points with the motor encoder: L1 by linear ARX from u to y_1 over all
    records (with an offset per record when ``offsets``), which o = y_1 - c_1 measures
    up to noise; trial backlashes (seeded) on the measured o give v; L2 by ARX from v
    to y_2 (its gain kept: B22[0] is free). Returns (theta, the records' offsets)."""
    arx1 = _arx_records([rec.u for rec in recs], [rec.y[:, 0] for rec in recs], st.n1, offsets)
    if arx1 is None:
        raise ValueError("no usable starting model: the linear fit of L1 from u to the motor encoder y_1 was "
                         "unstable or had no gain (is y_1 the motor encoder, related to u?)")
    alpha1, beta1, g1, level1 = arx1
    A11, B11 = from_difference_equation(alpha1, beta1 * g1)
    os_ = [rec.y[:, 0] - c for rec, c in zip(recs, level1)]
    # the measured o where it is missing: the noise-free L1 from u
    os_ = [np.where(np.isfinite(o), o, _lfilter(alpha1, beta1 * g1, rec.u)) for o, rec in zip(os_, recs)]
    so = float(np.std(np.concatenate(os_)))
    out: StartList = []
    tries = 0
    while len(out) < count and tries < 20 * count:
        tries += 1
        d1, d2 = rng.uniform(0.0, 0.3, 2) * so
        m2 = float(rng.uniform(0.7, 1.3))
        vs = [Backlash(m1=1.0, m2=m2, d1=d1, d2=d2).apply(o)[0] for o in os_]
        arx = _arx_records(vs, [rec.y[:, 1] for rec in recs], st.n2, offsets)
        if arx is None:
            continue
        alpha2, beta2, g, level2 = arx
        A22, B22 = from_difference_equation(alpha2, beta2 * g)
        out.append((np.concatenate([A11[-1], B11, [d1, m2, d2], A22[-1], B22]),
                    [np.array([a, b]) for a, b in zip(level1, level2)]))
    if not out:
        raise ValueError("no usable starting model: every linear fit of L2 from the trial backlash's output to y_2 "
                         "was unstable or had no gain (is y_2 the load encoder?)")
    return out


def _whiteness(e: NDArray[np.float64], S: NDArray[np.float64], lags: int = 20) -> float:
    """The largest |autocorrelation| at lags 1..``lags`` of the normalised innovations
    (of each output: e_j / sqrt(S_jj), the maximum over the outputs)."""
    return max(_whiteness_outputs(e, S, lags))


def _whiteness_outputs(e: NDArray[np.float64], S: NDArray[np.float64], lags: int = 20) -> tuple[float, ...]:
    """The whiteness of each output's normalised innovations e_j / sqrt(S_jj)."""
    if e.ndim == 1:
        cols = [e / np.sqrt(S)]
    else:
        cols = [e[:, j] / np.sqrt(S[:, j, j]) for j in range(e.shape[1])]
    out = []
    for z in cols:
        z = z - z.mean()
        denom = float(z @ z)
        out.append(max(abs(float(z[:-k] @ z[k:]) / denom) for k in range(1, lags + 1)))
    return tuple(out)


def _sides(st: Structure, theta: NDArray[np.float64], recs: Sequence[Record],
           starts: Optional[Sequence[Start]] = None) -> tuple[int, int]:
    """The samples at which the model ``theta`` is on the rising and on the falling side
    of its backlash over ``recs``, each record run from its start (x1(0), v(-1); at rest
    where ``starts`` is None). The start counts: an estimated x1(0) whose transient
    turns o down engages the falling side though the input never reverses."""
    A11, B11, (d1, m2, d2), _, _ = st.split(theta)
    rising = falling = 0
    for r, rec in enumerate(recs):
        s = None if starts is None else starts[r]
        x = np.zeros(st.n1) if s is None else np.array(s.x0[:st.n1], dtype=np.float64)
        o = np.empty(rec.u.size)
        for k in range(rec.u.size):  # o(k) = x1_1(k), x1(k+1) = A11 x1(k) + B11 u(k)
            o[k] = x[0]
            x = A11 @ x + B11 * rec.u[k]
        _, zone = Backlash(1.0, m2, d1, d2, 0.0 if s is None else float(s.v0)).apply(o)
        rising += int(np.sum(zone == 1))
        falling += int(np.sum(zone == 3))
    return rising, falling


_F = TypeVar("_F", bound=Callable[..., Any])


def _one_blas_thread(fn: _F) -> _F:
    """Runs ``fn`` with the BLAS/LAPACK libraries held to one thread (threadpoolctl).
    Identification's linear algebra is on tall, narrow or small matrices (an ARX
    regression of 5000 x 5, Jacobians of 5000 x 16, n x n systems), where LAPACK's
    threads cost far more than they give: an SVD of a 5000 x 16 Jacobian took 2.3 ms
    on one OpenBLAS thread and 70 ms of CPU on two while other work ran on the
    machine, which made one identification 40 s instead of 2 (measured while this
    change was written). One thread is also what a process per core (the studies'
    pools, a Dask worker) wants."""
    @functools.wraps(fn)
    def held(*args: Any, **kwargs: Any) -> Any:
        _BLAS_HOLD.enter()
        try:
            return fn(*args, **kwargs)
        finally:
            _BLAS_HOLD.leave()
    return cast(_F, held)


class _BlasHold:
    """The process's one BLAS limit for identify: the limit is process-wide, so the
    first of overlapping calls (threads: a user's, a Dask worker's) sets it and the last
    to leave restores the caller's setting (each call restoring its own would leave the
    limit on, or lift it under a call still running)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._active = 0
        self._limiter: Any = None

    def enter(self) -> None:
        with self._lock:
            if self._active == 0:
                from threadpoolctl import threadpool_limits

                self._limiter = threadpool_limits(limits=1, user_api="blas")
            self._active += 1

    def leave(self) -> None:
        with self._lock:
            self._active -= 1
            if self._active == 0 and self._limiter is not None:
                self._limiter.restore_original_limits()
                self._limiter = None


_BLAS_HOLD = _BlasHold()


@_one_blas_thread
def identify(
    u: Union[ArrayLike, Sequence[ArrayLike], frames.Record, Sequence[frames.Record]],
    y: Union[None, ArrayLike, Sequence[ArrayLike]] = None,
    orders: Optional[Sequence[int]] = None,
    *,
    outputs: Sequence[int] = (0, 1),
    dt: Optional[float] = None,
    offsets: bool = True,
    criterion: str = "prediction",
    starts: int = 12,
    rounds: int = 3,
    stop_early: bool = True,
    keep: int = 2,
    seed: int = 0,
    theta0: Optional[ArrayLike] = None,
    x0: Optional[ArrayLike] = None,
    P0: Optional[ArrayLike] = None,
    source: Union[None, str, Sequence[str]] = None,
    progress: Optional[Callable[[str, int, int], None]] = None,
) -> Identification:
    """Identifies a sandwich system with backlash of the given orders from u and y.

    Parameters
    ----------
    u : array_like, (N,), or a list of them
        The input, finite; persistently exciting of order n1 + n2 + 1 at least, and
        reversing at least once. Each record must have at least
        max(200, 20 (2 n1 + 2 n2 + 2)) samples (:func:`check_record`). A list (or
        tuple) of arrays is several records of one system: one model is fitted to
        all of them (the likelihood is the sum of the records' likelihoods), each
        record with its own start and offset.
    y : array_like, (N,) or (N, p), or a list of them
        The measured outputs (one array per record of ``u``), p = p1 + p2 columns,
        the L1-side one (the motor encoder) first; NaN marks a missing sample (at
        most half of them; with two outputs a row is observed whole or missing
        whole). A record may start anywhere: each record's initial state x(0), its
        backlash memory v(-1) and (with ``offsets``) a constant offset of each output
        are estimated with the model. Left out when ``u`` is a Record.

        ``u`` may instead be a :class:`~sandlash.Record` (or a list of them: several
        records of one system), which carries u, y and t: y is then left out, the
        sample time comes from the records' t (all alike, and equal to ``dt`` when
        both are given), and the messages name each record by its ``name``.
    orders : sequence of two int
        (n1, n2), the orders of L1 and L2, each >= 1 (required; by keyword when y is
        left out).
    outputs : sequence of two int, default (0, 1)
        (p1, p2), the outputs on the L1 side (0, or 1: a motor encoder measuring o,
        the backlash's input) and on the L2 side (1: the load encoder). (0, 1) is
        the load encoder alone (normalised m1 = 1, B22[0] = 1); (1, 1) both
        encoders (normalised m1 = 1 with B22[0] free: d1, d2 in the motor
        encoder's units, docs/identification.md). p2 = 0, the motor encoder alone,
        is refused: it does not see the backlash.
    dt : float, optional
        The sample time (> 0) written into the identified model; it does not enter
        the fit. Default: the records' t when they are Records with one, else 1.0.
    offsets : bool, default True
        Whether each record's y has an unknown constant offset (an encoder's zero),
        estimated with the model. The record then determines d1 + m2 d2 but not how
        the band splits into d1 and d2 (a shift of the band is an offset:
        :mod:`sandlash.identify.records`), and the result gives the centred split
        d1 = d2. False takes y's zero as the model's (no offset), which determines
        d1 and d2 apart.
    criterion : {"prediction", "simulation"}, default "prediction"
        The last stage: maximum likelihood of the unscented filter's innovations, or
        the simulation error alone (its standard errors come from the simulation-error
        Jacobian with a Newey-West correction for the coloured residuals, which is
        only approximate; the noise variances are then fitted to the filter's
        innovations with the parameters held fixed).
    starts : int, default 12
        The number of seeded starting models per round (>= 1; ignored with
        ``theta0``). Each is first refined briefly by simulation error (40
        evaluations of the residual when there are several starts, 400 for one;
        abandoned after 10 iterations while its cost is above 4 times the least
        cost so far, where it could not be a candidate).
    rounds : int, default 3
        The most rounds of ``starts`` starts (new starts from the same seeded stream
        each round; prediction criterion only): the best likelihood over the rounds
        run wins, and every fit of every round is a rival that the checks hold it
        against. One round with ``theta0``.
    stop_early : bool, default True
        End the search after a round that confirms its best fit: the best so far,
        with white innovations, and reached from at least two different starts
        (within 0.1 of its -log L and a tenth of a standard error in every
        parameter). A record that determines the model well is then done after one
        round; one with several optima, whose starts end apart, runs every round.
        False runs all ``rounds``.
    keep : int, default 2
        How many of the best brief simulation-error fits of a round are refined to
        convergence (400 evaluations); those and every other distinct brief fit
        whose cost is at most 4 times the least so far get six scoring iterations
        of the likelihood, and the ``keep`` best by likelihood go on to
        convergence.
    seed : int, default 0
        Seed of ``numpy.random.default_rng``, which draws the starting models; the
        same seed draws the same starts.
    theta0 : array_like, (2 n1 + 2 n2 + 2,), optional
        A starting parameter vector (order of :attr:`Structure.names`, stable) used
        instead of the seeded starts; None (default) uses the seeded starts.
    x0 : array_like, (n1 + n2,), optional
        Prior mean of the initial state of the prediction-error stage's filter, in the
        coordinates of the identified structure (observer form), for every record;
        default each record's x(0) as the simulation-error stage estimated it. Passed
        as for :func:`sandlash.estimate`.
    P0 : float, (n,) or (n, n), optional
        Its prior covariance (scalar times I, diagonal, or matrix); default
        ``1e-4 var(y) I`` of each record (about the estimated x(0)). Used as given
        (no ``prior_var_cap``).
    source : str or sequence of str, optional
        How error messages and warnings name the record (e.g. its file name), or
        each record; default each Record's ``name``, or "the record".
    progress : callable(stage, done, total), optional
        Called after each start's brief simulation-error fit and after each fit of
        the prediction-error stage, with the stage's name ("simulation error, starts",
        "prediction error, candidates" or "prediction error", prefixed "round k: "
        from the second round on), the
        fits done and their number; None reports nothing.

    Returns
    -------
    Identification
        The identified normalised model with its parameters, standard errors, noise
        variances, simulation fit, whiteness, the filter prior used, each record's
        start and offset (``initial``), and the play in the input's and the output's
        units (``play_u``, ``play_y`` with their standard errors). Only a fit that
        passed every check below is returned, so its standard errors stand.

    Raises
    ------
    ValueError
        For a bad argument, a record :func:`check_record` refuses (a non-finite u
        or an infinite y names its sample; an input that never reverses), or when no
        start gives a usable fit (naming ``source``).
    IdentificationError
        When the record does not determine the model (``kind`` "not-identifiable",
        ``parameters`` naming which: a side of the backlash never engaged; a singular
        information; the profile -log L rising by less than 1.5 at two standard errors, where a
        quadratic likelihood rises by 2; or another optimum within 1.92 of -log L,
        or a converged one within 11.2, more than two standard errors away), when the
        fit did not converge ("not-converged"), when the best fit's innovations are
        not white ("misfit", prediction criterion), or when the identified model is
        unstable or its simulation not finite ("diverged"). The best fit is attached
        as ``result``, its standard errors withheld.

    Warns
    -----
    IdentificationWarning
        When the record limits the result: missing samples, an input that reverses
        only a few times, a side of the backlash reached at fewer than 20 samples,
        innovations that are not white (simulation criterion).
    """
    if orders is None:
        raise ValueError("orders is missing: give the orders (n1, n2) of L1 and L2, e.g. orders=(2, 2)")
    u_given, y_given, dt, source = _from_records(u, y, dt, source)
    if criterion not in ("prediction", "simulation"):
        raise ValueError(f"criterion must be 'prediction' or 'simulation', got {criterion!r}")
    try:
        n1, n2 = (int(x) for x in orders)
    except (TypeError, ValueError):
        raise ValueError(f"orders must be two integers (n1, n2), got {orders!r}") from None
    st = Structure(n1, n2, _outputs(outputs))
    us, ys = _split_records(u_given, y_given)
    names = [source] * len(us) if isinstance(source, str) else [str(x) for x in source]
    if len(names) != len(us):
        raise ValueError(f"source names {len(names)} records, u and y hold {len(us)}")
    if len(us) > 1 and isinstance(source, str):
        names = [f"{source} (record {i + 1})" for i in range(len(us))]
    recs = [check_record(uu, yy, st, source=nm) for uu, yy, nm in zip(us, ys, names)]
    label_all = names[0] if len(names) == 1 else ", ".join(names)
    source = label_all
    x0_given = None if x0 is None else _checks.state(x0, n1 + n2, "x0")
    P0_given = None if P0 is None else covariance(P0, n1 + n2, "P0", definite=False)
    if theta0 is not None:
        theta0 = np.asarray(theta0, dtype=np.float64)
        st.split(theta0)
    elif not (isinstance(starts, (int, np.integer)) and starts >= 1):
        raise ValueError(f"starts must be an integer >= 1, got {starts!r}")
    if not (isinstance(rounds, (int, np.integer)) and rounds >= 1):
        raise ValueError(f"rounds must be an integer >= 1, got {rounds!r}")
    if not (isinstance(keep, (int, np.integer)) and keep >= 1):
        raise ValueError(f"keep must be an integer >= 1, got {keep!r}")
    rng = np.random.default_rng(seed)
    steps = sum(rec.steps for rec in recs)
    limit = white_limit(steps)
    sim: Optional[SimulationResult] = None
    sim_starts: tuple[Start, ...] = ()
    pe: Optional[PredictionResult] = None
    fits: list[PredictionResult] = []  # every likelihood fit made: rivals of the best
    tagged: list[tuple[PredictionResult, tuple[int, int]]] = []  # the rounds' fits, each with (round, start)
    lik: dict[str, Any] = {}  # the best fit's records and starts, and the least simulation cost (see _one_round)
    tried = 0
    failure = ""
    verdict: tuple[list[str], str, Optional[NDArray[np.float64]]] = ([], "", None)
    for round_ in range(1 if theta0 is not None else int(rounds)):
        if theta0 is not None:
            start_list = [(theta0, [_level(rec.y - simulate_output(st, theta0, rec.u), st.p, offsets)
                                    for rec in recs])]
        elif st.p1:
            start_list = _motor_starts(st, recs, int(starts), rng, offsets)
        else:
            start_list = _starts(st, recs, int(starts), rng, offsets)
        tried += len(start_list)
        label = f"round {round_ + 1}: " if round_ else ""
        try:
            sim_r, starts_r, pe_all, origins, helds = _one_round(st, recs, start_list, keep, criterion, label,
                                                                 progress, x0_given, P0_given, offsets, lik)
        except ValueError as exc:
            failure = str(exc)
            continue
        if sim is None or sim_r.cost < sim.cost:
            sim, sim_starts = sim_r, starts_r
        if criterion == "simulation":
            break
        fits += pe_all
        tagged += [(f, (round_, i)) for f, idx in zip(pe_all, origins) for i in idx]
        j = int(np.argmin([p.nll for p in pe_all]))
        best = pe_all[j]
        if pe is None or best.nll < pe.nll:
            # make the best converge, then look along its least determined direction
            # for a better optimum (where the other optima of a flat record lie),
            # filtering the records from the best's own start
            records, held_starts = helds[j]
            xf, Pf = _fallback_prior(st, records)
            pe, more = _settle(st, records, best, xf, Pf, label, progress)
            lik["records"], lik["starts"] = records, held_starts
            fits += more
        assert pe is not None
        # on a weakly exciting record the likelihood has several optima, and a round
        # whose best fit passes every check may still have missed a deeper one, or a
        # rival that shows its intervals too narrow (measured on the coverage study's
        # square-plus-sine records: docs/identification.md): the next round runs
        # unless this one confirmed its best (CONFIRMING_STARTS)
        if stop_early and _confirmed(pe, tagged, limit, st, offsets):
            break
    if pe is not None:
        xf, Pf = _fallback_prior(st, lik["records"])
        verdict = _undetermined(st, lik["records"], pe, fits, xf, Pf, offsets)
    if sim is None or (criterion == "prediction" and pe is None):
        raise ValueError(f"{source}: {failure}")
    evaluations = 0
    converged = True
    if criterion == "prediction":
        assert pe is not None  # checked just above
        bad_names, reason, supported = verdict
        # the covariance the likelihood supports (another finite-difference step's
        # where the first one straddled a kink of the filter's innovations)
        pe = dataclasses.replace(pe, cov=pe.cov if supported is None else supported)
        theta, se, cov = pe.theta, pe.theta_se, pe.cov
        q1, q2, r_, rs = pe.q1, pe.q2, pe.r, pe.rs
        noise_se = pe.noise_se
        nll, whites = pe.nll, _whiteness_outputs(pe.innovation, pe.innovation_var)
        converged, evaluations = pe.converged, sum(f.evaluations for f in fits)
        initial = tuple(lik["starts"])
    else:
        theta = sim.theta
        initial = sim_starts
        converged, evaluations = sim.converged, sim.evaluations
        se, cov = _simulation_se(st, recs, theta, starts=initial)
        # the noise, for the filters that will use the model: the likelihood of the
        # ukf's innovations over (q1, q2, r) alone, theta held at the simulation fit
        records = _likelihood_records(recs, initial, x0_given, P0_given, n1 + n2)
        noise = _noise_only(st, records, theta, sim, recs, initial)
        q1, q2, r_, rs = noise.q1, noise.q2, noise.r, noise.rs
        noise_se = noise.noise_se
        nll, whites = noise.nll, _whiteness_outputs(noise.innovation, noise.innovation_var)
        bad_names, reason = ([], "") if np.all(np.isfinite(se)) else (
            list(st.names), "the information matrix is singular: the record does not tell the parameters apart")
    white = max(whites)
    rising, falling = _sides(st, theta, recs, initial)
    side_names: list[str] = []
    side_reasons: list[str] = []
    for count, side, which in ((rising, "rising", ["backlash.d1"]), (falling, "falling", ["backlash.m2", "backlash.d2"])):
        if count == 0:
            side_names += which
            side_reasons.append(f"the input never engages the {side} side of the identified backlash")
        elif count < MIN_SIDE_SAMPLES:
            # the side's parameters rest on those few samples alone (the output
            # depends on m2, d2 only through v at the falling samples, on d1 through
            # v at the rising ones): an interval from a handful is not credible (the
            # ramp record's falling side at 3 samples, m2 and d2 11 SE off the truth)
            side_names += which
            side_reasons.append(f"the input engages the {side} side of the identified backlash at only {count} "
                                f"sample{'s' if count != 1 else ''} (at least {MIN_SIDE_SAMPLES} wanted)")
    if side_names:
        # a side never engaged leaves its parameters without information: that
        # explains a singular information, and is the reason to give
        singular = reason.startswith("the information matrix is singular")
        bad_names = side_names + ([] if singular else [n for n in bad_names if n not in side_names])
        reason = "; ".join(side_reasons + ([reason] if reason and not singular else []))
    y_sims = [simulate_record(st, theta, rec.u, s0) for rec, s0 in zip(recs, initial)]
    divergence = _divergence(st, theta, np.concatenate(y_sims))
    if offsets and not divergence:
        # the record sees d1 + m2 d2, not how it splits (module records): the centred split
        theta, cov, initial = centred(st, theta, cov, initial)
        se = np.sqrt(np.diag(cov)[:st.size]) if np.all(np.isfinite(cov[:st.size, :st.size])) else se
    system = st.system(theta, np.diag(np.concatenate([np.full(n1, q1), np.full(n2, q2)])),
                       np.diag(rs) if rs else r_, dt=dt)
    ok = converged and not bad_names and not divergence
    fit = _pooled_fit(recs, y_sims) if not divergence else float("nan")
    prior_x0 = np.array(initial[0].x0 if x0_given is None else x0_given, dtype=np.float64)
    prior_P0 = lik["records"][0].P0 if "records" in lik else _likelihood_records(recs, initial, x0_given, P0_given,
                                                                                  n1 + n2)[0].P0
    result = Identification(structure=st, theta=theta, se=se if ok else np.full_like(se, np.nan), q1=q1, q2=q2,
                            r=r_, noise_se=noise_se if ok else np.full(st.noise_size, np.nan), system=system,
                            fit=fit, nll=nll,
                            whiteness=white, criterion=criterion, simulation=sim, starts=tried, cov=cov,
                            steps=steps, prior_x0=prior_x0, prior_P0=np.array(prior_P0), converged=converged,
                            undetermined=tuple(bad_names), evaluations=evaluations,
                            reason=divergence or ("" if converged else f"the fit did not converge after "
                                                  f"{evaluations} evaluations") if not bad_names else reason,
                            initial=tuple(initial), offsets_estimated=bool(offsets), sources=tuple(names),
                            rs=tuple(rs), whiteness_outputs=tuple(whites))
    if divergence:
        raise IdentificationError(f"{source}: {divergence}", "diverged", (), divergence, result)
    if side_names:
        # a side never engaged: the cause, too, of a fit that wanders along the
        # parameters it leaves free (and so does not converge)
        result = dataclasses.replace(result, reason=reason)
        raise IdentificationError(f"{source}: {', '.join(bad_names)} {'is' if len(bad_names) == 1 else 'are'} not "
                                  f"determined by this record: {reason}", "not-identifiable", bad_names, reason, result)
    if not converged:
        what = "the likelihood maximisation" if criterion == "prediction" else "the simulation-error fit"
        raise IdentificationError(f"{source}: {what} did not converge after {evaluations} evaluations (from "
                                  f"{tried} starts; more --rounds or --starts, or a richer record, may help)",
                                  "not-converged", (), result.reason, result)
    if bad_names:
        raise IdentificationError(f"{source}: {', '.join(bad_names)} {'is' if len(bad_names) == 1 else 'are'} not "
                                  f"determined by this record: {reason}", "not-identifiable", bad_names, reason, result)
    if np.isfinite(white) and white > limit:
        worst = f" of output y_{int(np.argmax(whites)) + 1}" if len(whites) > 1 else ""
        why = (f"the filter's innovations{worst} are not white (largest autocorrelation {white:.3f} at lags "
               f"1..{WHITE_LAGS}, the check wants below 6 / sqrt(N) = {limit:.3f})")
        if criterion == "prediction":
            # the best likelihood fit is not an adequate model: a local optimum, or
            # orders too low; its standard errors mean nothing
            result = dataclasses.replace(result, se=np.full_like(se, np.nan), noise_se=np.full(st.noise_size, np.nan),
                                         reason=why)
            raise IdentificationError(f"{source}: no adequate model found: {why}; the fit is a local optimum or the "
                                      "orders are too low (more --starts or --rounds, or other orders)", "misfit", (),
                                      why, result)
        warnings.warn(f"{source}: {why}: the orders may be too low, or the fit found a local optimum (try more "
                      "starts)", IdentificationWarning, stacklevel=2)
    return result


def _comparable(st: Structure, offsets: bool, theta: NDArray[np.float64],
                cov: Optional[NDArray[np.float64]] = None) -> tuple[NDArray[np.float64], Optional[NDArray[np.float64]]]:
    """theta (and its covariance) in the form in which fits on different starts
    compare: with offsets estimated, each fit's band split is tied to its own held
    offset (a shift of the band is a shift of the offset), so the band is centred
    (:func:`records.centred`); without offsets, as they are."""
    if not offsets:
        return theta, cov
    c = np.zeros((st.size, st.size)) if cov is None else cov
    out, new_cov, _ = centred(st, theta, c, ())
    return out, (None if cov is None else new_cov)


def _confirmed(best: PredictionResult, tagged: Sequence[tuple[PredictionResult, tuple[int, int]]],
               limit: float, st: Optional[Structure] = None, offsets: bool = False) -> bool:
    """Whether the search may stop at ``best``: converged, its innovations white
    (below ``limit``), and at least CONFIRMING_STARTS different starts' fits
    (``tagged``: each with its round and start; a fit that several starts' agreeing
    simulation fits led to is tagged with each) at the same optimum, i.e. within
    CONFIRMING_SE standard errors of it in every parameter (the band centred when
    ``offsets``: :func:`_comparable`)."""
    if not best.converged or not np.all(np.isfinite(best.cov)):
        return False
    if max(_whiteness_outputs(best.innovation, best.innovation_var)) > limit:
        return False
    k = best.theta.size
    if st is None:
        theta_b, cov_b = best.theta, best.cov
        def form(t: NDArray[np.float64]) -> NDArray[np.float64]:
            return t
    else:
        theta_b, cov_b_ = _comparable(st, offsets, best.theta, best.cov[:k, :k])
        assert cov_b_ is not None
        cov_b = cov_b_
        def form(t: NDArray[np.float64]) -> NDArray[np.float64]:
            return _comparable(st, offsets, t)[0]
    sd = np.sqrt(np.diag(cov_b))[:k]
    same = {where for f, where in tagged
            if np.all(np.abs(form(f.theta) - theta_b) <= CONFIRMING_SE * sd)}
    return len(same) >= CONFIRMING_STARTS


def _outputs(outputs: Sequence[int]) -> int:
    """p1 of ``outputs`` = (p1, p2), checked: p1 in {0, 1}, p2 = 1 (p2 = 0 refused)."""
    try:
        p1, p2 = (int(x) for x in outputs)
        if any(int(x) != x for x in outputs):
            raise ValueError
    except (TypeError, ValueError):
        raise ValueError(f"outputs must be two integers (p1, p2), got {outputs!r}") from None
    if p2 == 0:
        raise ValueError("outputs (p1, 0) has no output on the L2 side: the motor encoder alone measures o, the "
                         "backlash's input, and never sees the backlash, so its play cannot be identified "
                         "(add the load encoder: outputs (1, 1))")
    if p1 not in (0, 1) or p2 != 1:
        raise ValueError(f"outputs must be (0, 1) (the load encoder) or (1, 1) (the motor and the load encoder), "
                         f"got ({p1}, {p2})")
    return p1


def _level(e: NDArray[np.float64], p: int, offsets: bool) -> Level:
    """A record's starting offset: the mean of y less the model's output (per output)."""
    if p == 1:
        return float(np.nanmean(e)) if offsets else 0.0
    return np.nanmean(e, axis=0) if offsets else np.zeros(p)


def _from_records(u: Any, y: Any, dt: Optional[float], source: Union[None, str, Sequence[str]]
                  ) -> tuple[Any, Any, float, Union[str, Sequence[str]]]:
    """u, y, dt and the records' names of identify's arguments: a Record or a list of
    Records gives its u, y, names and (from t) the sample time; arrays are passed on."""
    listed = isinstance(u, (list, tuple))
    recs = [u] if isinstance(u, frames.Record) else list(u) if listed and u and \
        all(isinstance(r, frames.Record) for r in u) else None
    if recs is None:
        if listed and any(isinstance(r, frames.Record) for r in u):
            raise ValueError("u mixes sandlash.Record objects and arrays; give Records alone (y left out) or arrays "
                             "alone (with y)")
        if y is None:
            raise ValueError("y is missing: give the measurements, or a sandlash.Record (or a list of them) as u")
        return u, y, 1.0 if dt is None else dt, "the record" if source is None else source
    if y is not None:
        raise ValueError("y is given besides sandlash.Record objects, which carry their own y; leave y out")
    timed: list[tuple[str, float]] = []
    for r in recs:
        step = r.dt
        if step is not None:
            timed.append((r.name, step))
    for name, step in timed[1:]:
        if abs(step - timed[0][1]) > frames.DT_TOLERANCE * timed[0][1]:
            raise ValueError(f"{name} has the sample time {step:g} (its t), {timed[0][0]} has {timed[0][1]:g}: "
                             "records of one model must share the sample time")
    if timed:
        name, step = timed[0]
        if dt is not None and abs(dt - step) > frames.DT_TOLERANCE * step:
            raise ValueError(f"dt = {dt:g} disagrees with the t of {name}, which steps by {step:g}")
        dt = step
    us, ys = [r.u for r in recs], [r.y for r in recs]
    names = [r.name for r in recs] if source is None else source
    if len(recs) == 1:
        return us[0], ys[0], 1.0 if dt is None else dt, names[0] if isinstance(names, list) else names
    return us, ys, 1.0 if dt is None else dt, names


def _split_records(u: Union[ArrayLike, Sequence[ArrayLike]], y: Union[ArrayLike, Sequence[ArrayLike]]
                   ) -> tuple[list[ArrayLike], list[ArrayLike]]:
    """u and y as lists of records: a list or tuple of arrays is several records, one
    array (or a list of numbers) is one."""
    def many(a: object) -> bool:
        return isinstance(a, (list, tuple)) and len(a) > 0 and all(np.ndim(x) >= 1 for x in a)

    mu, my = many(u), many(y)
    if mu != my:
        raise ValueError("u and y must both be one record (arrays) or both a list of records (a list of arrays each)")
    if not mu:
        return [cast(ArrayLike, u)], [cast(ArrayLike, y)]
    us, ys = list(u), list(y)  # type: ignore[arg-type]
    if len(us) != len(ys):
        raise ValueError(f"u holds {len(us)} records and y {len(ys)}; give one y for each u")
    return us, ys


def _pooled_fit(recs: Sequence[Record], y_sims: Sequence[NDArray[np.float64]]) -> float:
    """1 - ||y - y_sim|| / ||y - mean y|| over all records, each about its own mean
    (with several outputs, of the load-side output, the last: the motor encoder's fit
    says little about the model)."""
    err, spread = 0.0, 0.0
    for rec, ys in zip(recs, y_sims):
        y, ysim = (rec.y, ys) if rec.y.ndim == 1 else (rec.y[:, -1], ys[:, -1])
        ok = np.isfinite(y)
        yy = y[ok]
        err += float(np.sum((yy - ysim[ok]) ** 2))
        spread += float(np.sum((yy - yy.mean()) ** 2))
    return 1.0 - float(np.sqrt(err / spread))


def _divergence(st: Structure, theta: NDArray[np.float64], y_sim: NDArray[np.float64]) -> str:
    """Why the identified model cannot be used ("" when it can): a block with a pole on
    or outside the unit circle, or a noise-free simulation on the record that is not
    finite (naming the first such step)."""
    A11, _, _, A22, _ = st.split(theta)
    for name, A in (("L1", A11), ("L2", A22)):
        radius = float(np.max(np.abs(np.linalg.eigvals(A))))
        if not radius < 1.0:
            return (f"the identified {name} is unstable (a pole of modulus {radius:.6g}): its simulation grows "
                    "without bound")
    bad = np.flatnonzero(~np.isfinite(y_sim))
    if bad.size:
        return f"the identified model's simulation of the record is not finite from step {int(bad[0])} on"
    return ""


def _z(p: PredictionResult) -> NDArray[np.float64]:
    return np.concatenate([p.theta, np.log(p.noise)])


def _refit(st: Structure, rec: Records, z: NDArray[np.float64], x0: NDArray[np.float64],
           P0: NDArray[np.float64], max_iterations: int = 60, fd_step: Optional[float] = None
           ) -> Optional[PredictionResult]:
    noise = tuple(float(v) for v in np.exp(z[st.size:]))
    try:
        return prediction_fit(st, rec, z[:st.size], noise, x0=x0, P0=P0, max_iterations=max_iterations,
                              fd_step=fd_step)
    except ValueError:
        return None


def _converge(st: Structure, rec: Records, p: PredictionResult, x0: NDArray[np.float64],
              P0: NDArray[np.float64]) -> PredictionResult:
    """A fit whose scoring stalled: a derivative-free search (Powell, within the
    bounds) from where it stopped, then scoring again from there. Converged when
    either converges or the search gains less than CONVERGED_GAIN (scoring stalls where
    the finite differences of the unscented filter's -log L straddle kinks)."""
    from scipy.optimize import minimize

    if p.converged:
        return p
    f = pred = Likelihood(st, rec, x0, P0)
    lb, ub = parameter_bounds(st)
    bounds = list(zip(np.concatenate([lb, np.full(st.noise_size, -60.0)]),
                      np.concatenate([ub, np.full(st.noise_size, 20.0)])))
    z0 = _z(p)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = minimize(f, z0, method="Powell", bounds=bounds,
                       options=dict(xtol=1e-4, ftol=1e-7, maxfev=60 * z0.size))
    gain = p.nll - float(res.fun)
    again = _refit(st, rec, res.x, x0, P0) if gain > 0 else None
    if again is None or again.nll > p.nll:
        again = p
    done = again.converged or gain < CONVERGED_GAIN
    return dataclasses.replace(again, converged=bool(done), evaluations=p.evaluations + pred.calls + again.evaluations
                               * (again is not p))


def _settle(st: Structure, rec: Records, best: PredictionResult, x0: NDArray[np.float64], P0: NDArray[np.float64],
            label: str, progress: Optional[Callable[[str, int, int], None]]
            ) -> tuple[PredictionResult, list[PredictionResult]]:
    """The best fit made to converge, then fits restarted along its least determined
    direction (the eigenvector of the largest variance of the scaled covariance) at
    RIDGE_STEPS standard deviations; a better one found there replaces it (twice at
    most). Returns the best and every fit made."""
    best = _converge(st, rec, best, x0, P0)
    made = [best]
    for _ in range(2):
        cov = best.cov
        if not np.all(np.isfinite(cov)):
            break
        sd = np.sqrt(np.diag(cov))
        lam, vec = np.linalg.eigh(cov / np.outer(sd, sd))
        direction = sd * vec[:, -1] * np.sqrt(max(lam[-1], 0.0))
        lb, ub = parameter_bounds(st)
        lb = np.concatenate([lb, np.full(st.noise_size, -60.0)])
        ub = np.concatenate([ub, np.full(st.noise_size, 20.0)])
        found: list[PredictionResult] = []
        for i, t in enumerate(RIDGE_STEPS):
            z = np.clip(_z(best) + t * direction, lb + 1e-12, ub)
            p = _refit(st, rec, z, x0, P0)
            if p is not None:
                found.append(p)
            if progress is not None:
                progress(f"{label}along the least determined direction", i + 1, len(RIDGE_STEPS))
        made += found
        better = [p for p in found if p.nll < best.nll - CONVERGED_GAIN]
        if not better:
            break
        best = _converge(st, rec, min(better, key=lambda p: p.nll), x0, P0)
        made.append(best)
    return best, made


def _undetermined(st: Structure, rec: Records, best: PredictionResult, fits: Sequence[PredictionResult],
                  x0: NDArray[np.float64], P0: NDArray[np.float64], offsets: bool = False
                  ) -> tuple[list[str], str, NDArray[np.float64]]:
    """The parameters whose two-SE intervals the likelihood does not support, and why:
    a singular information; the profile -log L at theta_i +/- 2 SE_i (the others
    refitted from the quadratic model's profile direction) rising by less than
    QUADRATIC_LEAST; or another
    fit within LR_HALF_CHI2 of the best that lies more than two standard errors away
    in that parameter. Returns the names, the reason ([] and "" when every interval
    stands) and the covariance the likelihood supports (the best fit's, or the
    information's inverse by central differences at a step of FD_STEPS where the
    forward-mode one does not pass and that one does)."""
    names = list(st.names) + list(st.noise_names)
    k = st.size
    cov = best.cov
    if not np.all(np.isfinite(cov[:k, :k])):
        info = best.information
        weak: list[str] = []
        if info is not None and np.all(np.isfinite(info)) and np.all(np.diag(info) > 0):
            scale = 1.0 / np.sqrt(np.diag(info))
            lam, vec = np.linalg.eigh(info * np.outer(scale, scale))
            null = vec[:, lam <= lam[-1] / MAX_CONDITION]
            weak = [names[i] for i in range(min(k, null.shape[0])) if np.max(np.abs(null[i]), initial=0.0) > 0.3]
        return (weak or list(st.names)), ("the information matrix is singular: the record does not tell these "
                                          "parameters apart"), cov
    f = Likelihood(st, rec, x0, P0)
    z = _z(best)
    lb, ub = parameter_bounds(st)
    box = (np.concatenate([lb, np.full(st.noise_size, -60.0)]), np.concatenate([ub, np.full(st.noise_size, 20.0)]))

    def profile_rise(i: int, zz: NDArray[np.float64]) -> float:
        """-log L at zz, then with every parameter but i refitted from there (the
        profile likelihood at zz[i]), less the best's; the refit only lowers it."""
        # inside the fit's box, the fit's start is zz itself, and a start already too
        # flat stops there (the refit would only lower it); outside, the fit starts
        # from zz moved into the box, so zz's own -log L is taken first
        inside = bool(np.all((zz >= box[0]) & (zz <= box[1])))
        start = np.inf if inside else f(zz)
        if not inside and (not np.isfinite(start) or start - best.nll < QUADRATIC_LEAST):
            return start - best.nll  # already too flat (or not a usable model)
        free = np.ones(zz.shape[0], dtype=bool)
        free[i] = False
        try:
            with np.errstate(over="ignore"):
                noise = tuple(float(v) for v in np.exp(zz[k:]))
            p = prediction_fit(st, rec, zz[:k], noise, x0=x0, P0=P0, free=free, max_iterations=PROFILE_ITERATIONS,
                               floor=best.nll + QUADRATIC_LEAST if inside else -np.inf)
        except ValueError:
            return (f(zz) if inside else start) - best.nll  # not a usable model
        return min(start, p.nll) - best.nll

    def flat_in(c: NDArray[np.float64]) -> list[tuple[str, float]]:
        sd = np.sqrt(np.diag(c))
        out = []
        for i in range(k):
            path = 2.0 * c[:, i] / sd[i]  # theta_i moves by 2 SE_i, the rest as the quadratic profile says
            rise = min(profile_rise(i, z + path), profile_rise(i, z - path))
            if not rise >= QUADRATIC_LEAST:
                out.append((names[i], rise))
        return out

    flat = flat_in(cov)
    if flat:
        # the forward-mode derivatives are one-sided at a kink of the filter's e(k)
        # (a sigma point on a line of the band): the information from central
        # differences at the steps of FD_STEPS instead, kept if the likelihood
        # supports it
        for h in FD_STEPS:
            other = _refit(st, rec, z, x0, P0, max_iterations=0, fd_step=h)
            if other is None or not np.all(np.isfinite(other.cov[:k, :k])):
                continue
            if not flat_in(other.cov):
                cov, flat = other.cov, []
                break
    # the rivals each filtered the records from their own start: compared with the
    # best in the form where such fits compare (the band centred with offsets)
    theta_b, cov_c = _comparable(st, offsets, best.theta, cov[:k, :k])
    assert cov_c is not None
    sd = np.sqrt(np.diag(cov_c))
    rivals: dict[str, tuple[float, float]] = {}
    for p in fits:
        if p is best:
            continue
        theta_p = _comparable(st, offsets, p.theta)[0]
        far = np.abs(theta_p - theta_b) > 2.0 * sd[:k]
        if not far.any():
            continue
        # a rival's -log L is at its own start; on the best's records (the best's
        # start) it can be lower or higher: the smaller gap counts (towards refusing)
        gap = p.nll - best.nll
        if p.converged or gap > LR_HALF_CHI2:
            again = f(_z(p))
            if np.isfinite(again):
                gap = min(gap, again - best.nll)
        if not (gap <= LR_HALF_CHI2 or (p.converged and gap <= JOINT_HALF_CHI2)):
            continue
        for i in np.flatnonzero(far):
            if names[i] not in rivals or gap < rivals[names[i]][0]:
                rivals[names[i]] = (gap, float(theta_p[i]))
    found = [n for n, _ in flat] + [n for n in rivals if n not in dict(flat)]
    if not found:
        return [], "", cov
    found.sort(key=names.index)
    parts = []
    if flat:
        n, rise = min(flat, key=lambda t: t[1])
        parts.append(f"-log L rises by only {rise:.2g} at two standard errors from the optimum in {n}, the other "
                     "parameters refitted (a quadratic likelihood, for which the standard errors would hold, rises "
                     "by 2)")
    if rivals:
        n, (gap, value) = min(rivals.items(), key=lambda t: t[1][0])
        j = names.index(n)
        where = ("inside this parameter's 95 % likelihood interval" if gap <= LR_HALF_CHI2
                 else "inside the 95 % likelihood region of all the parameters")
        parts.append(f"another optimum, -log L only {gap:.2g} higher ({where}), has {n} = {value:.4g} (the best "
                     f"{theta_b[j]:.4g} +/- {sd[j]:.2g}{', the band centred' if offsets else ''})")
    return found, "; ".join(parts) + (": an input that switches faster (random binary) or a longer record would "
                                      "determine them"), cov


def _rest_starts(st: Structure, theta: NDArray[np.float64], recs: Sequence[Record],
                 levels: Sequence[Level]) -> list[Start]:
    """Each record's first guess of its start, the better (by simulation error) of two:
    at rest (x(0) = 0, v(-1) on the band nearest 0) and settled at its first samples
    (:func:`records.rest_start`)."""
    out = []
    n = st.n1 + st.n2
    for rec, c in zip(recs, levels):
        settled = rest_start(st, theta, rec.u, rec.y, c)
        d1, m2, d2 = (float(x) for x in theta[st.backlash_slice])
        rest = Start(np.zeros(n), float(np.clip(0.0, -d1, m2 * d2)), c)
        ok = np.isfinite(rec.y)
        costs = []
        for cand in (rest, settled):
            try:
                e = simulate_record(st, theta, rec.u, cand)[ok] - rec.y[ok]
                if st.p > 1:  # each output over its spread, as fit_records weighs them
                    e = e / np.broadcast_to(np.nanstd(rec.y, axis=0), rec.y.shape)[ok]
                costs.append(float(e @ e) if np.all(np.isfinite(e)) else np.inf)
            except (ValueError, ArithmeticError):
                costs.append(np.inf)
        out.append(rest if costs[0] <= costs[1] else settled)
    return out


def _likelihood_records(recs: Sequence[Record], starts: Sequence[Start], x0: Optional[NDArray[np.float64]],
                        P0: Optional[NDArray[np.float64]], n: int) -> tuple[Record, ...]:
    """The records as the prediction-error stage filters them: y less the record's
    offset, the prior mean its estimated x(0) (or the given ``x0``), the covariance
    ``P0`` or 1e-4 var(y) I of that record, the memory its estimated v(-1)."""
    out = []
    for rec, s in zip(recs, starts):
        ok = np.isfinite(rec.y)
        P = P0 if P0 is not None else max(1e-4 * float(np.var(rec.y[ok])), 1e-12) * np.eye(n)
        out.append(Record(rec.u, rec.y - s.offset, x0=np.array(s.x0 if x0 is None else x0, dtype=np.float64),
                          P0=np.array(P, dtype=np.float64), v0=float(s.v0)))
    return tuple(out)


# The brief fits of a round run on the first BRIEF_SAMPLES observed samples of the
# records (shared out over the records in proportion to their observed samples) when
# the records hold more than twice that: a brief fit only has to tell which starts
# head for a good fit (its cost is then measured on the whole records, so that every
# cost compared is of the same samples), and the refined fits and the likelihood run
# on the whole records.
# On the bench's record (5000 samples) the brief fits took 1.15 of 1.92 s CPU on the
# whole record, 0.22 s on 1500 samples; on 1000 or 1200 samples the identification
# as a whole took longer (more starts passed on to the likelihood), 1.07-1.18 s
# against 0.97-0.98 s (benchmarks/bench_identify.py --identify-only, taskset -c 1).
BRIEF_SAMPLES = 1500


def _brief_records(recs: Sequence[Record]) -> Sequence[Record]:
    """The records' first BRIEF_SAMPLES observed samples in all, each record its share
    in proportion to its observed samples (at least 100 of them, or the whole record),
    or ``recs`` itself when they hold at most twice that or every share is its whole
    record."""
    seen = [np.isfinite(rec.y) if rec.y.ndim == 1 else np.isfinite(rec.y).all(axis=1) for rec in recs]
    total = sum(int(ok.sum()) for ok in seen)
    if total <= 2 * BRIEF_SAMPLES:
        return recs
    out = []
    for rec, ok in zip(recs, seen):
        count = np.cumsum(ok)
        share = max(int(np.ceil(count[-1] * BRIEF_SAMPLES / total)), min(int(count[-1]), 100))
        # the samples up to the share's last observed one
        m = int(np.searchsorted(count, share)) + 1 if share < count[-1] else rec.steps
        out.append(rec if m >= rec.steps else dataclasses.replace(rec, u=rec.u[:m], y=rec.y[:m]))
    if all(b is r for b, r in zip(out, recs)):
        return recs
    return out


def _one_round(st: Structure, recs: Sequence[Record], start_list: StartList,
               keep: int, criterion: str, label: str, progress: Optional[Callable[[str, int, int], None]],
               x0: Optional[NDArray[np.float64]], P0: Optional[NDArray[np.float64]], offsets: bool,
               lik: dict[str, Any]
               ) -> tuple[SimulationResult, tuple[Start, ...], list[PredictionResult], list[list[int]], list[Held]]:
    """One round of the pipeline: every start briefly by simulation error (the
    parameters with each record's start, on the records' first BRIEF_SAMPLES
    observed samples where they hold more than twice that, :func:`_brief_records`;
    abandoned after ABANDON_AFTER iterations while above CANDIDATE_COST_RATIO times
    the least brief cost so far, ``lik["lowest_brief"]`` (``lik["lowest"]`` where the
    brief fits see the whole records), of this round or an earlier one; each brief
    fit's cost then measured on the whole records), the best ``keep`` of those under
    CANDIDATE_COST_RATIO times the least whole-record cost ``lik["lowest"]`` to
    convergence; then (prediction criterion) SHORT_ITERATIONS of the likelihood
    from every distinct fit under the ceiling, each filtering the records from that
    fit's own start (its x(0), v(-1) and offsets: :func:`_likelihood_records`), and the
    ``keep`` best by likelihood to convergence. The likelihoods so compared are each
    at its candidate's own start, a profile over the start as the simulation error
    estimates it. Returns the best simulation fit, its starts, every likelihood fit,
    short ones included (none with the simulation criterion), for each likelihood fit
    the indices in ``start_list`` of the starts whose simulation fits led to it, and
    for each the records it filtered and the starts they came from."""
    # each fit carries the index of its start (two fits from one start confirm nothing)
    first: list[tuple[SimulationResult, tuple[Start, ...], int]] = []
    lowest = lik.get("lowest", np.inf)  # the least simulation cost so far, this round or an earlier one
    # the brief fits on the records' first samples (BRIEF_SAMPLES), abandoned against
    # the least brief cost so far (of the same samples, this round or an earlier one)
    brief = _brief_records(recs) if len(start_list) > 1 else recs
    key = "lowest" if brief is recs else "lowest_brief"
    lowest_brief = lik.get(key, np.inf)
    for i, (th, level) in enumerate(start_list):
        # a brief fit still above CANDIDATE_COST_RATIO times the least cost so far
        # after ABANDON_AFTER iterations is abandoned: it could not be a candidate
        r, sts = fit_records(st, brief, th, _rest_starts(st, th, brief, level), offsets=offsets,
                             max_evaluations=40 if len(start_list) > 1 else 400,
                             abandon_above=CANDIDATE_COST_RATIO * lowest_brief if len(start_list) > 1 else np.inf,
                             abandon_after=ABANDON_AFTER)
        lowest_brief = lik[key] = min(lowest_brief, r.cost)
        if brief is not recs:
            # from here on the fit is measured on the whole records, as every other
            cost, fit = records_cost(st, recs, r.theta, sts, offsets=offsets)
            r = dataclasses.replace(r, cost=cost, fit=fit)
        first.append((r, sts, i))
        lowest = lik["lowest"] = min(lowest, r.cost)
        if progress is not None:
            progress(f"{label}simulation error, starts", i + 1, len(start_list))
    first.sort(key=lambda r: r[0].cost)
    if len(start_list) == 1:
        best = first
    else:
        # the best ``keep`` go on to convergence, except a fit (abandoned or not) above
        # the ceiling of the least cost so far: it would be no candidate (the round's
        # best goes on all the same, so that the round has a simulation fit)
        ceiling = CANDIDATE_COST_RATIO * lowest
        refine = [f for f in first[:keep] if f[0].cost <= ceiling] or first[:1]
        best = sorted((fit_records(st, recs, r.theta, sts, offsets=offsets, max_evaluations=400) + (i,)
                       for r, sts, i in refine), key=lambda r: r[0].cost)
        lowest = lik["lowest"] = min(lowest, best[0][0].cost)
    # each candidate with the starts that led to it: two starts whose simulation fits
    # agree (to 1e-3 in every parameter) are one candidate reached twice
    distinct: list[tuple[SimulationResult, tuple[Start, ...], set[int]]] = []

    def merge(r: SimulationResult, sts: tuple[Start, ...], i: int, admit: bool) -> None:
        for d in distinct:
            if np.max(np.abs(r.theta - d[0].theta) / np.maximum(np.abs(d[0].theta), 1e-3)) <= 1e-3:
                d[2].add(i)
                return
        if admit:
            distinct.append((r, sts, {i}))

    for r, sts, i in best:
        merge(r, sts, i, True)
    if criterion != "prediction":
        return distinct[0][0], distinct[0][1], [], [], []
    # the prediction stage's candidates: the refined fits and every brief one. On a
    # weakly exciting record the simulation error ranks the starts badly (its optimum
    # is not the likelihood's, and the weak direction hardly moves it), so each
    # candidate gets a few scoring iterations and the likelihood ranks them
    # (a brief fit far costlier than the least so far is no candidate:
    # CANDIDATE_COST_RATIO)
    ceiling = CANDIDATE_COST_RATIO * lowest
    for r, sts, i in first:
        merge(r, sts, i, r.cost <= ceiling)
    short: list[tuple[PredictionResult, set[int], Held]] = []
    failures: list[str] = []
    for j, (r, sts, came) in enumerate(distinct):
        # each candidate filters the records from its own start (x(0), v(-1) and the
        # offsets of its simulation fit): a start held from another fit's model is
        # wrong for this one (with a wrong model's start, the truth lost to it by
        # several nats on the coverage study's square-plus-sine record 0)
        # With offsets, the band's split trades against the offset and the start (a
        # direction the simulation error does not see: two fits of one record ended
        # with the load's offset at 1.15 and at 3.36, costs equal to 1e-4): the band is
        # centred first, the start moved to match (the same output, records.centred),
        # so that where a fit ended along that direction does not decide the likelihood
        theta_j, sts_j = r.theta, sts
        if offsets:
            theta_j, _, sts_j = centred(st, r.theta, np.zeros((st.size, st.size)), sts)
        records = _likelihood_records(recs, sts_j, x0, P0, st.n1 + st.n2)
        x0_, P0_ = _fallback_prior(st, records)
        try:
            # (information=False: a brief fit's covariance is computed below only
            # where the fit is kept as it is; a rival needs only its theta and nll)
            short.append((prediction_fit(st, records, theta_j, _noise0(st, recs, r, sts),
                                         x0=x0_, P0=P0_,
                                         max_iterations=SHORT_ITERATIONS, information=False), came,
                          (records, sts_j)))
        except ValueError as exc:
            failures.append(str(exc))
        if progress is not None:
            progress(f"{label}prediction error, candidates", j + 1, len(distinct))
    if not short:
        raise ValueError(f"the prediction-error stage failed from every start ({failures[-1]})")
    short.sort(key=lambda t: t[0].nll)
    results: list[PredictionResult] = []
    for i, (p, _, (records, _sts)) in enumerate(short[:keep]):
        x0_, P0_ = _fallback_prior(st, records)
        if not p.converged:
            again = _refit(st, records, _z(p), x0_, P0_)
            p = p if again is None or again.nll > p.nll else again
        if p.information is None:
            # a brief fit kept as it is: its information at its own point, the
            # numbers its last scoring step would have given
            at = _refit(st, records, _z(p), x0_, P0_, max_iterations=0)
            if at is not None:
                p = dataclasses.replace(p, cov=at.cov, information=at.information,
                                        evaluations=p.evaluations + at.evaluations)
        results.append(p)
        if progress is not None:
            progress(f"{label}prediction error", i + 1, min(keep, len(short)))
    # every short fit is returned too: one within 1.92 of the best but far from it in
    # some parameter shows that parameter's interval too narrow, converged or not
    return (distinct[0][0], distinct[0][1], results + [p for p, _, _ in short[keep:]],
            [sorted(i) for _, i, _ in short], [h for _, _, h in short])


def _fallback_prior(st: Structure, records: Sequence[Record]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The x0, P0 arguments for the fits on ``records`` (each record has its own prior,
    so they are only the shapes' placeholders): the first record's."""
    r = records[0]
    n = st.n1 + st.n2
    x0 = np.zeros(n) if r.x0 is None else r.x0
    return x0, (np.eye(n) if r.P0 is None else r.P0)


def _noise0(st: Structure, recs: Sequence[Record], sim: SimulationResult,
            starts: Sequence[Start]) -> tuple[float, ...]:
    """The likelihood's starting noise (q1, q2, r_1 ..) from a simulation fit's mean
    squared error s2: (0.01, 0.04, 0.1) s2 for one output; with the motor encoder each
    output's own s2_j (q1 from the motor's, q2 from the load's, r_j from output j's)."""
    if st.p == 1:
        total = sum(int(np.isfinite(rec.y).sum()) for rec in recs)
        spread = float(np.var(np.concatenate([rec.y[np.isfinite(rec.y)] for rec in recs])))
        s2 = max(sim.cost / total, 1e-12 * spread)
        return (0.01 * s2, 0.04 * s2, 0.1 * s2)
    err = np.vstack([simulate_record(st, sim.theta, rec.u, s0) - rec.y for rec, s0 in zip(recs, starts)])
    pooled = np.vstack([rec.y for rec in recs])
    s2j = [max(float(np.nanmean(err[:, j] ** 2)), 1e-12 * float(np.nanvar(pooled[:, j])), 1e-300)
           for j in range(st.p)]
    if not all(np.isfinite(s2j)):
        s2j = [max(float(np.nanvar(pooled[:, j])), 1e-300) for j in range(st.p)]
    return (0.01 * s2j[0], 0.04 * s2j[-1]) + tuple(0.1 * v for v in s2j)


def _noise_only(st: Structure, records: Sequence[Record], theta: NDArray[np.float64],
                sim: SimulationResult, recs: Sequence[Record], starts: Sequence[Start]) -> PredictionResult:
    free = np.zeros(st.size + st.noise_size, dtype=bool)
    free[st.size:] = True
    x0, P0 = _fallback_prior(st, records)
    return prediction_fit(st, records, theta, _noise0(st, recs, sim, starts), x0=x0, P0=P0, free=free)


# Bandwidth (lags) of the Newey-West correction of the simulation-error standard
# errors: the residuals of a noise-free simulation carry the process noise through
# L2, whose slowest pole (0.983 on the X axis) keeps them correlated for a few hundred
# samples, far longer than the usual rule of thumb 4 (N / 100)^(2/9) (~10 for N = 5000).
NEWEY_WEST_LAGS = 200


def _simulation_se(st: Structure, recs: Union[Record, Sequence[Record]], theta: NDArray[np.float64],
                   bandwidth: int = NEWEY_WEST_LAGS, starts: Optional[Sequence[Start]] = None
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Standard errors of a simulation-error fit: the least-squares sandwich
    (J'J)^-1 Omega (J'J)^-1, Omega the Bartlett-weighted sum of the autocovariances of
    g(k) = J(k)' e(k) over ``bandwidth`` lags (on the full time grid: a missing
    sample contributes g = 0), summed over the records. The Jacobian is by central
    differences, one-sided at a bound (d = 0), over theta with the records' starts
    held (the offsets' one direction that the data do not see, a shift of the band
    against the offsets, is thereby fixed)."""
    from .batch import parameter_bounds

    recs = parts(recs)
    held: list[Optional[Start]] = [None] * len(recs) if starts is None else list(starts)
    lb, ub = parameter_bounds(st)
    meat = np.zeros((st.size, st.size))
    JJ = np.zeros((st.size, st.size))
    if st.p > 1:
        # the residuals weighted as fit_records weighs them: each output over its spread
        pooled = np.vstack([rec.y for rec in recs])
        scale = np.array([float(np.nanstd(pooled[:, j])) for j in range(st.p)])
        weight = 1.0 / np.where(scale > 0, scale, 1.0)
    for rec, s in zip(recs, held):
        ok = np.isfinite(rec.y)
        yy = np.where(ok, rec.y, 0.0)
        e = np.where(ok, simulate_record(st, theta, rec.u, s) - yy, 0.0)
        J = np.empty(rec.y.shape + (st.size,))
        for i in range(st.size):
            h = 1e-6 * max(abs(theta[i]), 1e-2)
            tp, tm = theta.copy(), theta.copy()
            tp[i] = min(theta[i] + h, ub[i])
            tm[i] = max(theta[i] - h, lb[i])
            J[..., i] = (simulate_record(st, tp, rec.u, s) - simulate_record(st, tm, rec.u, s)) / (tp[i] - tm[i])
        J[~ok] = 0.0
        if st.p > 1:  # one row per sample: the outputs' weighted terms summed
            e, J = e * weight, J * weight[None, :, None]
            g = np.einsum("kj,kji->ki", e, J)
            jj = np.einsum("kji,kjl->il", J, J)
        else:
            g = J * e[:, None]
            jj = J.T @ J
        meat += g.T @ g
        for lag in range(1, min(bandwidth, rec.steps - 1) + 1):
            G = g[lag:].T @ g[:-lag]
            meat += (1.0 - lag / (bandwidth + 1.0)) * (G + G.T)
        JJ += jj
    bread = inverse_information(JJ)
    with np.errstate(invalid="ignore", over="ignore"):
        cov = bread @ meat @ bread
    return np.sqrt(np.diag(cov)), cov
