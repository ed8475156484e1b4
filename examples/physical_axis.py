"""A physically simulated servo axis with gear play: records to check identification and
tracking against, made without sandlash's sandwich model.

    python examples/physical_axis.py --out rec.csv [--seed 0] [--samples 5000] [--dt 0.005]
        [--start rest|motion] [--offsets 1.7,-0.4] [--wear 0.5 | --wear step:0.5]
        [--input random-steps|random-binary|square-plus-sine|FILE.csv] [--outputs 1,1]
        [--reaction 0] [--disturbance 0.05] [--td 0.02] [--substeps 50] [--truth-csv truth.csv]
        [--sampled-orders]

It writes ``rec.csv`` with the columns ``t,u,y_1,y_2`` (the motor encoder, then the load
encoder: the L1-side output first) or ``t,u,y`` (one encoder, ``--outputs 0,1`` or
``1,0``), and ``rec.truth.json`` beside it: the physical play, the play referred to the
input, the parameters, the initial state, the offsets and the wear law. Both are written
to temporary files and renamed when complete; a bad argument is one line on stderr, exit
status 2, and no file. The same functions are importable (tests load this file by path):
:func:`simulate_axis` returns an :class:`AxisRecord` with the measured columns and the
truth.

Nothing here uses sandlash's model or simulation: the physics is its own, continuous in
time, integrated with numpy and scipy. Only the input generators may come from
``sandlash.inputs`` (imported when an input is made by name).

The physics (SI units; angles in rad)
-------------------------------------
**Motor and its position loop.** A motor of inertia ``J_m`` [kg m^2] with viscous friction
``b_m`` [N m s/rad] under a continuous-time PD position loop, whose reference is the
input u [rad of motor angle]::

    J_m theta'' = K_p (u - theta) - K_d theta' - b_m theta' - r T_g / n + tau_m

``theta`` is the motor angle [rad], ``K_p`` [N m/rad] and ``K_d`` [N m s/rad] the loop's
gains (derivative on the measurement), ``tau_m`` an optional motor-side disturbance
torque [N m]. u is held constant over each sample (zero-order hold, as a drive's
set-point is). At rest no torque acts on the motor besides the loop's, so the DC gain
from u to theta is exactly 1 (``g1`` below). The defaults give a loop of natural
frequency 50 rad/s (8 Hz) and damping 0.8.

**Gear and play.** A gear of ratio ``n`` (motor rad per rad at the gear's output) whose
driven side has a play of total width ``2 delta`` [rad at the gear's output]. The driven
gear's angle ``p`` is the output of the play operator on ``theta / n``: with the gap
``g = theta / n - p``, which never leaves ``[-delta, delta]``,

* engaged forward  (``g = +delta`` and theta' >= 0): ``p = theta / n - delta``, p' = theta' / n;
* engaged backward (``g = -delta`` and theta' <= 0): ``p = theta / n + delta``, p' = theta' / n;
* otherwise (inside the gap): p' = 0; the driven gear is taken to have no inertia of its
  own and to be held by its bearing's stiction while the teeth are apart (a kinematic
  play with memory).

The play acts in continuous time: the state is integrated at ``substeps`` sub-steps per
sample, each exactly (the matrix exponential of the mode's linear dynamics, with u and
the disturbance held over the sub-step), and a change of mode is located inside its
sub-step by linear interpolation of the switching function (``g`` reaching ``+-delta``,
theta' reaching 0), the rest of the sub-step integrated in the new mode. The backlash
therefore switches inside the sample, not at sample instants. ``delta`` may change from
sample to sample (wear: :func:`wear_law`).

**Flexible load.** The driven gear turns a load of inertia ``J_l`` [kg m^2] through a
shaft of stiffness ``k`` [N m/rad] and damping ``c`` [N m s/rad]; the load has viscous
friction ``b_l`` [N m s/rad] and takes a disturbance torque ``tau_l`` [N m]::

    J_l x'' = T_g - b_l x' + tau_l,    T_g = k (p - x) + c (p' - x')

``x`` is the load angle [rad at the gear's output]. While the teeth are in contact the
shaft's torque T_g goes back through the gear onto the motor, scaled by ``reaction`` =
r (r = 1 is the physical coupling; the default r = 0 leaves the motor loop unloaded, the
sandwich model's assumption that L1 does not see the load). Inside the gap the stiction
takes T_g. In contact the gear is a rigid link whatever the sign of T_g (the teeth part
only when the motor reverses, as the play operator says), so a shaft that pulls the gear
ahead pulls the motor too.

**Disturbance.** ``tau_l`` (and ``tau_m``) is white noise through a first-order filter:
an Ornstein-Uhlenbeck process of time constant ``T_d`` [s] and stationary standard
deviation ``sigma_l`` [N m] (``sigma_m``), autocorrelation ``sigma^2 exp(-|s| / T_d)``,
drawn exactly at the sub-step times (``tau(i+1) = a tau(i) + sigma sqrt(1 - a^2) w(i)``,
``a = exp(-h / T_d)``), started from its stationary law, and held over each sub-step.
Seeded: the same seed gives the same record.

**Encoders.** The motor encoder reads ``theta``, the load encoder ``x``, each quantised
to its resolution ``2 pi / counts`` [rad] (a count is the floor of angle / resolution)
and shifted by an arbitrary zero offset [rad]::

    y_motor = res_m floor(theta / res_m) + offset_m,   y_load = res_l floor(x / res_l) + offset_l

(counts = 0: no quantisation). Sample k is taken at t = k dt, before u(k) acts: y(k) is
the state at t_k, and u(k) drives the axis over [t_k, t_k + dt).

**The play in the machine's units.** ``play_physical = 2 delta`` [rad at the gear's
output] is the gear's play; at the motor it is ``2 n delta`` [motor rad]; referred to
the input it is ``play_u = 2 n delta / g1`` [units of u], the motor-angle width divided
by the DC gain g1 from u to theta (here g1 = 1). A slow reversal of u shows a lost
motion of ``2 delta`` at the load encoder and none at the motor encoder.

In sandwich terms: L1 is u -> theta (o = theta), the backlash is the play with
m1 = m2 = 1 / n and d1 = d2 = n delta (motor rad), v = p, and L2 is p -> x.

The defaults (:data:`DEFAULT`), a servo motor on a worn gearbox
------------------------------------------------------------------
J_m = 2e-4 kg m^2, b_m = 1e-3 N m s/rad, K_p = 0.5 N m/rad, K_d = 0.015 N m s/rad
(loop: 50 rad/s, damping 0.8); n = 10; delta = 0.01 rad (a play of 0.02 rad = 1.15
degrees at the output, 0.2 rad at the motor and referred to u); J_l = 0.02 kg m^2,
k = 120 N m/rad, c = 0.3 N m s/rad, b_l = 0.02 N m s/rad (load resonance 77.5 rad/s =
12.3 Hz, damping 0.10); r = 0; T_d = 0.02 s, sigma_l = 0.05 N m, sigma_m = 0; encoders of
2**14 (motor) and 2**16 (load) counts per revolution; dt = 0.005 s (200 Hz), 50
sub-steps. At this dt the loop's poles (-40 +- 30j rad/s) map to 0.810 +- 0.122j (modulus
0.819) and the load's (-8.0 +- 77.0j rad/s) to 0.890 +- 0.361j (modulus 0.961): two
pairs well inside the unit circle and apart, so the sampled axis is close to a
second-order L1 (exactly the ZOH discretisation of the loop, as u is held) and a
second-order L2 (nearly: the play's output is not held over the sample, it moves with
the motor while the teeth are in contact).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import os
import sys
import tempfile
from typing import Any, Optional, Sequence, Tuple

import numpy as np
from numpy.typing import NDArray
from scipy.signal import lfilter

__all__ = ["AxisParams", "AxisState", "AxisRecord", "DEFAULT", "continuous_model", "simulate_axis",
           "wear_law", "make_input", "motion_preroll", "write_record", "truth_path", "sampled_order_fits", "main",
           "INPUTS"]

FloatArray = NDArray[np.float64]

# state vector z: motor angle, motor velocity, play output, load angle, load velocity, u
_TH, _OM, _P, _X, _XD, _U = range(6)
_NZ = 6


@dataclasses.dataclass(frozen=True)
class AxisParams:
    """The physical parameters of the axis (SI units, angles in rad; see the module's
    docstring for the equations).

    Parameters
    ----------
    J_m : float
        Motor inertia [kg m^2], > 0.
    b_m : float
        Motor viscous friction [N m s/rad], >= 0.
    K_p : float
        Position loop's proportional gain [N m/rad], > 0.
    K_d : float
        Position loop's derivative gain (on the measured angle) [N m s/rad], >= 0.
    n : float
        Gear ratio: motor rad per rad at the gear's output, > 0.
    delta : float
        Half-width of the gear's play [rad at the gear's output], >= 0 (the play is
        2 delta).
    J_l : float
        Load inertia [kg m^2], > 0.
    k : float
        Shaft stiffness between the driven gear and the load [N m/rad], > 0.
    c : float
        Shaft damping [N m s/rad], >= 0.
    b_l : float
        Load viscous friction [N m s/rad], >= 0.
    reaction : float
        Fraction of the shaft's torque that acts back on the motor through the gear
        while the teeth are in contact, in [0, 1] (1 is the physical coupling).
    T_d : float
        Time constant of the first-order disturbance filter [s], > 0.
    sigma_l : float
        Stationary standard deviation of the load's disturbance torque [N m], >= 0.
    sigma_m : float
        Stationary standard deviation of the motor's disturbance torque [N m], >= 0.
    counts_m : int
        Motor encoder counts per revolution (0: no quantisation).
    counts_l : int
        Load encoder counts per revolution (0: no quantisation).
    dt : float
        Sample time [s], > 0.
    substeps : int
        Integration sub-steps per sample, >= 1.
    """

    J_m: float = 2e-4
    b_m: float = 1e-3
    K_p: float = 0.5
    K_d: float = 0.015
    n: float = 10.0
    delta: float = 0.01
    J_l: float = 0.02
    k: float = 120.0
    c: float = 0.3
    b_l: float = 0.02
    reaction: float = 0.0
    T_d: float = 0.02
    sigma_l: float = 0.05
    sigma_m: float = 0.0
    counts_m: int = 2 ** 14
    counts_l: int = 2 ** 16
    dt: float = 0.005
    substeps: int = 50

    def __post_init__(self) -> None:
        positive = ("J_m", "K_p", "n", "J_l", "k", "T_d", "dt")
        nonneg = ("b_m", "K_d", "delta", "c", "b_l", "sigma_l", "sigma_m")
        for name in positive + nonneg:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)) \
                    or not math.isfinite(float(value)):
                raise ValueError(f"AxisParams.{name} must be a finite number, got {value!r}")
            if name in positive and not value > 0:
                raise ValueError(f"AxisParams.{name} must be > 0, got {value!r}")
            if name in nonneg and not value >= 0:
                raise ValueError(f"AxisParams.{name} must be >= 0, got {value!r}")
        if not 0.0 <= float(self.reaction) <= 1.0:
            raise ValueError(f"AxisParams.reaction must be in [0, 1], got {self.reaction!r}")
        for name in ("counts_m", "counts_l", "substeps"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < (1 if name == "substeps" else 0):
                raise ValueError(f"AxisParams.{name} must be an integer >= {1 if name == 'substeps' else 0}, "
                                 f"got {value!r}")

    @property
    def g1(self) -> float:
        """The DC gain from u to the motor angle: 1 (at rest only the loop's torque
        K_p (u - theta) acts on the motor)."""
        return 1.0

    @property
    def g2(self) -> float:
        """The DC gain from the motor angle to the load angle, 1 / n."""
        return 1.0 / self.n

    @property
    def res_m(self) -> float:
        """Motor encoder resolution [rad], 0 without quantisation."""
        return 2.0 * math.pi / self.counts_m if self.counts_m else 0.0

    @property
    def res_l(self) -> float:
        """Load encoder resolution [rad], 0 without quantisation."""
        return 2.0 * math.pi / self.counts_l if self.counts_l else 0.0

    @property
    def play_physical(self) -> float:
        """The gear's play, 2 delta [rad at the gear's output]."""
        return 2.0 * self.delta

    @property
    def play_u(self) -> float:
        """The play referred to the input: 2 n delta / g1 [units of u]."""
        return 2.0 * self.n * self.delta / self.g1


DEFAULT = AxisParams()
"""The default axis (the module's docstring lists and explains its values)."""


@dataclasses.dataclass(frozen=True)
class AxisState:
    """A state of the axis: where a record starts.

    Parameters
    ----------
    theta : float
        Motor angle [rad].
    omega : float
        Motor velocity [rad/s].
    gap : float
        The play's memory, theta / n - p [rad at the gear's output], in [-delta, delta]
        (+delta: in contact driving forward, -delta: backward, between: inside the gap).
    x : float
        Load angle [rad at the gear's output].
    xdot : float
        Load velocity [rad/s].
    """

    theta: float = 0.0
    omega: float = 0.0
    gap: float = 0.0
    x: float = 0.0
    xdot: float = 0.0


@dataclasses.dataclass
class AxisRecord:
    """A simulated record and its truth.

    Parameters
    ----------
    t : numpy.ndarray, (N,)
        Sample times k dt [s].
    u : numpy.ndarray, (N,)
        The input (motor angle reference) [rad].
    y_motor : numpy.ndarray, (N,)
        Motor encoder reading [rad] (quantised, offset).
    y_load : numpy.ndarray, (N,)
        Load encoder reading [rad] (quantised, offset).
    theta : numpy.ndarray, (N,)
        True motor angle [rad].
    omega : numpy.ndarray, (N,)
        True motor velocity [rad/s].
    p : numpy.ndarray, (N,)
        True play output (driven gear angle) [rad].
    x : numpy.ndarray, (N,)
        True load angle [rad].
    xdot : numpy.ndarray, (N,)
        True load velocity [rad/s].
    tau_l : numpy.ndarray, (N,)
        Load disturbance torque at the sample instants [N m].
    tau_m : numpy.ndarray, (N,)
        Motor disturbance torque at the sample instants [N m].
    delta : numpy.ndarray, (N,)
        The play's half-width during each sample [rad at the gear's output].
    play_physical : numpy.ndarray, (N,)
        The physical play 2 delta per sample [rad at the gear's output].
    play_u : numpy.ndarray, (N,)
        The play referred to the input, 2 n delta / g1, per sample [units of u].
    offsets : tuple of float
        The encoders' zero offsets (motor, load) [rad].
    params : AxisParams
        The axis.
    initial : AxisState
        The state at t = 0 (the first sample).
    seed : int
        The disturbance's seed.
    """

    t: FloatArray
    u: FloatArray
    y_motor: FloatArray
    y_load: FloatArray
    theta: FloatArray
    omega: FloatArray
    p: FloatArray
    x: FloatArray
    xdot: FloatArray
    tau_l: FloatArray
    tau_m: FloatArray
    delta: FloatArray
    play_physical: FloatArray
    play_u: FloatArray
    offsets: Tuple[float, float]
    params: AxisParams
    initial: AxisState
    seed: int

    def truth(self) -> dict:
        """The record's truth as plain numbers (what the command line writes as JSON).

        Returns
        -------
        dict
            Parameters with units, the plays (physical, at the motor, referred to u, at
            each encoder), the DC gains, the initial state, offsets, resolutions.
        """
        pa = self.params
        d0, d1 = float(self.delta[0]), float(self.delta[-1])
        return {
            "simulator": "examples/physical_axis.py (continuous-time axis, not the sandwich model)",
            "samples": int(self.t.size),
            "dt_s": pa.dt,
            "substeps": pa.substeps,
            "seed": self.seed,
            "parameters": {f.name: getattr(pa, f.name) for f in dataclasses.fields(pa)},
            "units": {"J_m": "kg m^2", "b_m": "N m s/rad", "K_p": "N m/rad", "K_d": "N m s/rad",
                      "n": "motor rad per output rad", "delta": "rad at the gear's output",
                      "J_l": "kg m^2", "k": "N m/rad", "c": "N m s/rad", "b_l": "N m s/rad",
                      "reaction": "fraction", "T_d": "s", "sigma_l": "N m", "sigma_m": "N m",
                      "counts_m": "counts/rev", "counts_l": "counts/rev", "dt": "s", "u": "rad (motor)",
                      "y_motor": "rad (motor)", "y_load": "rad (gear output)"},
            "dc_gain_u_to_motor": pa.g1,
            "dc_gain_motor_to_load": pa.g2,
            "play_physical": 2.0 * d0,
            "play_motor": 2.0 * pa.n * d0,
            "play_u": 2.0 * pa.n * d0 / pa.g1,
            "play_u_last": 2.0 * pa.n * d1 / pa.g1,
            "lost_motion": {"motor_encoder": 0.0, "load_encoder": 2.0 * d0},
            "sandwich_equivalent": {"m1": 1.0 / pa.n, "m2": 1.0 / pa.n, "d1": pa.n * d0, "d2": pa.n * d0,
                                    "note": "o = motor angle, v = play output; d in motor rad"},
            "offsets": {"motor_encoder": self.offsets[0], "load_encoder": self.offsets[1]},
            "resolution": {"motor_encoder": pa.res_m, "load_encoder": pa.res_l},
            "initial": dataclasses.asdict(self.initial),
        }


def continuous_model(params: AxisParams, engaged: bool) -> Tuple[FloatArray, FloatArray]:
    """The linear continuous-time dynamics of one mode: z' = A z + G [tau_l, tau_m].

    Parameters
    ----------
    params : AxisParams
        The axis.
    engaged : bool
        True: the teeth in contact (p' = theta' / n, the shaft's torque reaches the
        motor); False: inside the gap (p' = 0).

    Returns
    -------
    A : numpy.ndarray, (6, 6)
        Over the state [theta, omega, p, x, xdot, u] (u constant: its row is 0).
    G : numpy.ndarray, (6, 2)
        The disturbance torques' input matrix (load, motor).
    """
    pa = params
    e = 1.0 if engaged else 0.0
    A = np.zeros((_NZ, _NZ))
    G = np.zeros((_NZ, 2))
    # shaft torque T_g = k (p - x) + c (p' - x'), with p' = e omega / n
    Tg = np.zeros(_NZ)
    Tg[_P], Tg[_X], Tg[_XD], Tg[_OM] = pa.k, -pa.k, -pa.c, pa.c * e / pa.n
    A[_TH, _OM] = 1.0
    A[_OM, _U] = pa.K_p / pa.J_m
    A[_OM, _TH] = -pa.K_p / pa.J_m
    A[_OM, _OM] += -(pa.K_d + pa.b_m) / pa.J_m
    A[_OM] += -e * pa.reaction / pa.n * Tg / pa.J_m
    A[_P, _OM] = e / pa.n
    A[_X, _XD] = 1.0
    A[_XD] = Tg / pa.J_l
    A[_XD, _XD] += -pa.b_l / pa.J_l
    G[_XD, 0] = 1.0 / pa.J_l
    G[_OM, 1] = 1.0 / pa.J_m
    return A, G


def _expm(M: FloatArray) -> FloatArray:
    """The matrix exponential of a small matrix: Taylor series to order 18 of M / 2^s,
    ||M / 2^s||_1 <= 1/2 (truncation below 1e-23 relative), squared s times. (Here rather
    than scipy.linalg.expm, whose threaded LAPACK calls take milliseconds each on a
    busy machine; tests/test_physical_axis.py checks the result against scipy's ZOH.)"""
    norm = float(np.max(np.sum(np.abs(M), axis=0)))
    s = max(0, int(math.ceil(math.log2(norm))) + 1) if norm > 0.5 else 0
    X = M / (2.0 ** s)
    E = np.eye(M.shape[0])
    term = np.eye(M.shape[0])
    for k in range(1, 19):
        term = term @ X / k
        E = E + term
    for _ in range(s):
        E = E @ E
    return E


def _discrete(A: FloatArray, G: FloatArray, h: float) -> Tuple[FloatArray, FloatArray]:
    """Exact discretisation over h with the inputs held: (expm(A h), int_0^h expm(A s) ds G)."""
    M = np.zeros((_NZ + 2, _NZ + 2))
    M[:_NZ, :_NZ] = A
    M[:_NZ, _NZ:] = G
    E = _expm(M * h)
    return E[:_NZ, :_NZ], E[:_NZ, _NZ:]


class _Mode:
    """One mode's sub-step propagators, batched over up to S sub-steps."""

    def __init__(self, A: FloatArray, G: FloatArray, h: float, S: int) -> None:
        self.A, self.G = A, G
        Phi, Gam = _discrete(A, G, h)
        self.pow = np.empty((S + 1, _NZ, _NZ))
        self.pow[0] = np.eye(_NZ)
        for i in range(1, S + 1):
            self.pow[i] = Phi @ self.pow[i - 1]
        # conv[i, :, l, :]: the effect on z after i+1 sub-steps of the disturbance held over sub-step l
        g = np.einsum("iab,bc->iac", self.pow[:S], Gam)  # Phi^m Gam, m = 0 .. S-1
        conv = np.zeros((S, _NZ, S, 2))
        for i in range(S):
            for l in range(i + 1):
                conv[i, :, l, :] = g[i - l]
        # as matrices, so that the first m sub-steps are a leading block (one BLAS call)
        self.conv = conv.reshape(S * _NZ, S * 2)
        self.powm = self.pow[1:].reshape(S * _NZ, _NZ)

    def run(self, z: FloatArray, tau: FloatArray) -> FloatArray:
        m = tau.shape[0]
        out = self.powm[:m * _NZ] @ z + self.conv[:m * _NZ, :m * 2] @ tau.reshape(-1)
        return out.reshape(m, _NZ)

    def part(self, z: FloatArray, tau: FloatArray, h: float) -> FloatArray:
        if h <= 0.0:
            return z.copy()
        Phi, Gam = _discrete(self.A, self.G, h)
        return Phi @ z + Gam @ tau


class _OU:
    """A stationary Ornstein-Uhlenbeck process at spacing h, drawn block by block (the
    same values whatever the blocks: one normal per value, in order)."""

    def __init__(self, rng: np.random.Generator, sigma: float, T_d: float, h: float) -> None:
        self.rng, self.sigma = rng, sigma
        self.a = math.exp(-h / T_d)
        self.last: Optional[float] = None

    def draw(self, count: int) -> FloatArray:
        w = self.rng.standard_normal(count)
        if self.sigma == 0.0 or count == 0:
            return np.zeros(count)
        a, sig = self.a, self.sigma
        out = np.empty(count)
        if self.last is None:  # the first value from the stationary law
            out[0] = sig * w[0]
            rest, w, prev = out[1:], w[1:], out[0]
        else:
            rest, prev = out, self.last
        if rest.size:
            rest[:] = lfilter([sig * math.sqrt(1.0 - a * a)], [1.0, -a], w, zi=[a * prev])[0]
        self.last = float(out[-1])
        return out


_BLOCK = 1024  # samples of disturbance drawn at a time (memory bounded for long records)


def _as_delta(delta: Any, N: int, default: float) -> FloatArray:
    if delta is None:
        return np.full(N, float(default))
    d = np.asarray(delta, dtype=float)
    if d.ndim == 0:
        d = np.full(N, float(d))
    if d.shape != (N,):
        raise ValueError(f"delta must be a number or one value per sample ({N}), got shape {d.shape}")
    if not np.all(np.isfinite(d)) or np.any(d < 0):
        raise ValueError("delta must be finite and >= 0 at every sample")
    return d


def _quantise(angle: FloatArray, res: float, offset: float) -> FloatArray:
    if res == 0.0:
        return angle + offset
    return res * np.floor(angle / res) + offset


def simulate_axis(u: Any, params: AxisParams = DEFAULT, *, seed: int = 0, initial: Optional[AxisState] = None,
                  delta: Any = None, offsets: Sequence[float] = (0.0, 0.0),
                  preroll: Any = None) -> AxisRecord:
    """Simulates the axis under the input u and samples its encoders.

    Parameters
    ----------
    u : array_like, (N,)
        The motor angle reference [rad], held over each sample.
    params : AxisParams, default DEFAULT
        The axis.
    seed : int >= 0, default 0
        Seed of the disturbance torques.
    initial : AxisState, optional
        The state where the simulation starts (at the pre-roll's start if there is one);
        default at rest, all zero, the play's memory in the middle of the gap.
    delta : float or array_like (N,), optional
        The play's half-width for each sample of the record [rad at the gear's output]
        (wear: :func:`wear_law`); default ``params.delta``. The pre-roll runs with the
        first value.
    offsets : (float, float), default (0, 0)
        Zero offsets of the motor and the load encoder [rad].
    preroll : array_like, optional
        An input run before the record and not recorded, so that the record starts
        wherever it leaves the axis (in motion: :func:`motion_preroll`).

    Returns
    -------
    AxisRecord
        The encoder readings and the truth, sample by sample.
    """
    pa = params
    u = np.asarray(u, dtype=float)
    if u.ndim != 1 or u.size == 0 or not np.all(np.isfinite(u)):
        raise ValueError("u must be a non-empty one-dimensional array of finite numbers")
    pre = np.zeros(0) if preroll is None else np.asarray(preroll, dtype=float)
    if pre.ndim != 1 or not np.all(np.isfinite(pre)):
        raise ValueError("preroll must be a one-dimensional array of finite numbers")
    if len(offsets) != 2 or not all(math.isfinite(float(o)) for o in offsets):
        raise ValueError(f"offsets must be two finite numbers (motor, load), got {offsets!r}")
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    N0, N = pre.size, u.size
    d_rec = _as_delta(delta, N, pa.delta)
    d_all = np.concatenate([np.full(N0, d_rec[0]), d_rec])
    u_all = np.concatenate([pre, u])
    total = N0 + N
    S = int(pa.substeps)
    h = pa.dt / S
    init = AxisState() if initial is None else initial
    if abs(init.gap) > d_all[0] * (1 + 1e-12) + 1e-15:
        raise ValueError(f"initial.gap = {init.gap!r} is outside the play's band [-{d_all[0]!r}, {d_all[0]!r}]")

    streams = np.random.SeedSequence([int(seed), 0x5E2F0]).spawn(2)
    noise = [_OU(np.random.default_rng(streams[0]), float(pa.sigma_l), pa.T_d, h),
             _OU(np.random.default_rng(streams[1]), float(pa.sigma_m), pa.T_d, h)]
    tau_at = np.empty((total, 2))  # the torques at the sample instants
    tau = np.empty((0, 2))

    modes = {True: _Mode(*continuous_model(pa, True), h, S), False: _Mode(*continuous_model(pa, False), h, S)}
    n = pa.n
    z = np.zeros(_NZ)
    z[_TH], z[_OM], z[_X], z[_XD] = init.theta, init.omega, init.x, init.xdot
    z[_P] = init.theta / n - init.gap
    # mode: side = +1 engaged forward, -1 engaged backward, 0 inside the gap
    dlt = d_all[0]
    if dlt == 0.0:
        side = 1
    elif init.gap >= dlt * (1 - 1e-12) and init.omega > 0:
        side = 1
    elif init.gap <= -dlt * (1 - 1e-12) and init.omega < 0:
        side = -1
    else:
        side = 0

    Z = np.empty((total, _NZ))
    for kk in range(total):
        dlt = d_all[kk]
        z[_U] = u_all[kk]
        g = z[_TH] / n - z[_P]
        tol = 1e-12 * (1.0 + abs(z[_TH] / n))
        if dlt == 0.0:
            side, z[_P] = 1, z[_TH] / n
        elif abs(g) > dlt:  # the band shrank past the gap: pushed to its edge
            s = 1 if g > 0 else -1
            z[_P] = z[_TH] / n - s * dlt
            side = s if s * z[_OM] >= 0 else 0
        elif side != 0 and abs(g) < dlt - tol:  # the band grew: the teeth part
            side = 0
        Z[kk] = z
        if kk % _BLOCK == 0:
            count = min(_BLOCK, total - kk) * S
            tau = np.column_stack([noise[0].draw(count), noise[1].draw(count)])
        base = (kk % _BLOCK) * S
        tau_at[kk] = tau[base]
        j = 0
        while j < S:
            mode = modes[side != 0]
            traj = mode.run(z, tau[base + j:base + S])
            if side == 0:
                traj[:, _P] = z[_P]  # inside the gap the gear does not move (p' = 0 exactly)
                gg = traj[:, _TH] / n - traj[:, _P]
                bad = np.flatnonzero(np.abs(gg) > dlt + 1e-12 * (1.0 + np.abs(traj[:, _TH] / n)))
            elif dlt > 0.0:
                bad = np.flatnonzero(side * traj[:, _OM] < 0)
            else:
                bad = np.zeros(0, dtype=int)
            if bad.size == 0:
                z = traj[-1].copy()
                break
            i = int(bad[0])
            prev = z if i == 0 else traj[i - 1]
            nxt = traj[i]
            if side == 0:
                s = 1 if nxt[_TH] / n - nxt[_P] > 0 else -1
                g0 = prev[_TH] / n - prev[_P]
                g1_ = nxt[_TH] / n - nxt[_P]
                alpha = (s * dlt - g0) / (g1_ - g0) if g1_ != g0 else 0.0
            else:
                s = 0
                alpha = prev[_OM] / (prev[_OM] - nxt[_OM]) if prev[_OM] != nxt[_OM] else 0.0
            alpha = min(max(alpha, 0.0), 1.0)
            ts = tau[base + j + i]
            za = mode.part(prev, ts, alpha * h)
            side = s
            if side != 0:
                za[_P] = za[_TH] / n - side * dlt
            z = modes[side != 0].part(za, ts, (1.0 - alpha) * h)
            j += i + 1
        if side != 0 and dlt > 0.0:
            z[_P] = z[_TH] / n - side * dlt
        elif dlt == 0.0:
            z[_P] = z[_TH] / n

    R = Z[N0:]
    theta, x = R[:, _TH].copy(), R[:, _X].copy()
    om, xd, p = R[:, _OM].copy(), R[:, _XD].copy(), R[:, _P].copy()
    first = R[0]
    start = AxisState(theta=float(first[_TH]), omega=float(first[_OM]),
                      gap=float(first[_TH] / n - first[_P]), x=float(first[_X]), xdot=float(first[_XD]))
    off = (float(offsets[0]), float(offsets[1]))
    return AxisRecord(
        t=np.arange(N) * pa.dt, u=u.copy(),
        y_motor=_quantise(theta, pa.res_m, off[0]), y_load=_quantise(x, pa.res_l, off[1]),
        theta=theta, omega=om, p=p, x=x, xdot=xd, tau_l=tau_at[N0:, 0].copy(), tau_m=tau_at[N0:, 1].copy(),
        delta=d_rec.copy(), play_physical=2.0 * d_rec, play_u=2.0 * pa.n * d_rec / pa.g1,
        offsets=off, params=pa, initial=start, seed=int(seed))


def wear_law(samples: int, delta0: float, growth: float, kind: str = "linear", at: float = 0.5) -> FloatArray:
    """The play's half-width per sample for a play that grows with wear.

    Parameters
    ----------
    samples : int >= 1
        Number of samples N.
    delta0 : float >= 0
        Half-width at the first sample [rad at the gear's output].
    growth : float >= 0
        Relative growth: the play ends at (1 + growth) times its first value.
    kind : {"linear", "step"}
        "linear": delta(k) = delta0 (1 + growth k / (N - 1)); "step": delta0 before
        sample floor(at N), delta0 (1 + growth) from it on.
    at : float in (0, 1), default 0.5
        Where the step comes, as a fraction of the record ("step" only).

    Returns
    -------
    numpy.ndarray, (N,)
        delta(k).
    """
    if int(samples) != samples or samples < 1:
        raise ValueError(f"samples must be an integer >= 1, got {samples!r}")
    if not (math.isfinite(delta0) and delta0 >= 0):
        raise ValueError(f"delta0 must be >= 0, got {delta0!r}")
    if not (math.isfinite(growth) and growth >= 0):
        raise ValueError(f"growth must be >= 0, got {growth!r}")
    N = int(samples)
    if kind == "linear":
        frac = np.arange(N) / (N - 1) if N > 1 else np.zeros(1)
        return delta0 * (1.0 + growth * frac)
    if kind == "step":
        if not 0.0 < at < 1.0:
            raise ValueError(f"at must be in (0, 1), got {at!r}")
        d = np.full(N, float(delta0))
        d[int(math.floor(at * N)):] = delta0 * (1.0 + growth)
        return d
    raise ValueError(f"kind must be 'linear' or 'step', got {kind!r}")


INPUTS = ("random-steps", "random-binary", "square-plus-sine")
"""The input generators by name (:func:`make_input`)."""


def make_input(name: str, samples: int, seed: int = 0, u_range: Tuple[float, float] = (-2.0, 2.0)) -> FloatArray:
    """One of the usual identification inputs, scaled for the axis (from
    ``sandlash.inputs``: inputs are not the model).

    Parameters
    ----------
    name : {"random-steps", "random-binary", "square-plus-sine"}
        "random-steps": levels uniform in the range held 5 .. 50 samples (25 .. 250 ms
        at the default dt); "random-binary": the range's ends, segments of 10 .. 60
        samples; "square-plus-sine": a square wave of period 400 samples plus a sine
        of period 40 samples.
    samples : int >= 1
        Number of samples.
    seed : int >= 0, default 0
        Seed of the random inputs.
    u_range : (float, float), default (-2, 2)
        The input's range [rad of motor angle].

    Returns
    -------
    numpy.ndarray, (samples,)
        u(k).
    """
    from sandlash import inputs  # inputs only, never the model

    lo, hi = u_range
    if name == "random-steps":
        return inputs.random_steps(samples, u_min=lo, u_max=hi, min_hold=5, max_hold=50, seed=seed)
    if name == "random-binary":
        return inputs.random_binary(samples, u_min=lo, u_max=hi, min_hold=10, max_hold=60, seed=seed)
    if name == "square-plus-sine":
        return inputs.square_plus_sine(samples, u_min=lo, u_max=hi, square_amplitude=0.25 * (hi - lo),
                                       square_period=400, sine_period=40)
    raise ValueError(f"unknown input {name!r}; expected one of {', '.join(INPUTS)} or a CSV file")


def motion_preroll(params: AxisParams = DEFAULT, amplitude: float = 1.0, frequency: float = 1.0,
                   cycles: int = 1) -> FloatArray:
    """A pre-roll input that leaves the axis in motion: ``cycles`` periods of a sine
    ``amplitude sin(2 pi frequency t)``, so that the record starts as u passes through
    zero rising at its fastest (2 pi amplitude frequency rad/s), the motor moving, the
    teeth in contact, the load swinging.

    Parameters
    ----------
    params : AxisParams, default DEFAULT
        The axis (for dt).
    amplitude : float, default 1
        The sine's amplitude [rad].
    frequency : float, default 1
        Its frequency [Hz].
    cycles : int >= 1, default 1
        Number of periods.

    Returns
    -------
    numpy.ndarray
        The pre-roll input, round(cycles / (frequency dt)) samples.
    """
    count = int(round(cycles / (frequency * params.dt)))
    t = np.arange(count) * params.dt
    return amplitude * np.sin(2.0 * math.pi * frequency * t)


def sampled_order_fits(params: AxisParams = DEFAULT, samples: int = 5000, seed: int = 0) -> dict:
    """How close the sampled axis is to second-order blocks: for each input, the best
    discrete second-order model (ARX(2, 2) by least squares) of u(k) -> theta(k) and of
    the gear's angle p(k) -> x(k), simulated from its input alone, and its fit
    100 (1 - ||y - y_sim|| / ||y - mean(y)||) %, on a record without disturbance and
    quantisation.

    Parameters
    ----------
    params : AxisParams, default DEFAULT
        The axis (its disturbance and quantisation are switched off).
    samples : int, default 5000
        Record length.
    seed : int, default 0
        Seed of the inputs.

    Returns
    -------
    dict
        ``{input: {"L1": (fit %, poles), "L2": (fit %, poles)}}``.
    """
    pr = dataclasses.replace(params, sigma_l=0.0, sigma_m=0.0, counts_m=0, counts_l=0)
    out: dict = {}
    for name in INPUTS:
        u = make_input(name, samples, seed=seed)
        rec = simulate_axis(u, pr)
        out[name] = {}
        for block, inp, y in (("L1", rec.u, rec.theta), ("L2", rec.p, rec.x)):
            X = np.column_stack([-y[1:-1], -y[:-2], inp[1:-1], inp[:-2]])
            th = np.linalg.lstsq(X, y[2:], rcond=None)[0]
            sim = lfilter([0.0, th[2], th[3]], [1.0, th[0], th[1]], inp)
            fit = 100.0 * (1.0 - np.linalg.norm(y - sim) / np.linalg.norm(y - y.mean()))
            out[name][block] = (float(fit), np.roots([1.0, th[0], th[1]]))
    return out


def _atomic_text(path: str, text: str) -> str:
    """Writes text to a temporary file beside path; returns the temporary name."""
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(path) + ".", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
    except BaseException:
        os.unlink(tmp)
        raise
    return tmp


def truth_path(csv_path: str) -> str:
    """Where the truth JSON of a record goes: ``rec.csv`` -> ``rec.truth.json``.

    Parameters
    ----------
    csv_path : str
        The record's CSV.

    Returns
    -------
    str
        The JSON's path.
    """
    root = csv_path[:-4] if csv_path.lower().endswith(".csv") else csv_path
    return root + ".truth.json"


def write_record(path: str, record: AxisRecord, outputs: Tuple[int, int] = (1, 1),
                 extra: Optional[dict] = None, truth_csv: Optional[str] = None) -> None:
    """Writes the record's CSV (``t,u,y_1,y_2`` or ``t,u,y``) and its truth JSON beside
    it, each to a temporary file renamed into place once all are written.

    Parameters
    ----------
    path : str
        The CSV to write; the JSON goes to :func:`truth_path` (path).
    record : AxisRecord
        What to write.
    outputs : (int, int), default (1, 1)
        Which encoders become columns: (motor, load), each 0 or 1, not both 0; the motor
        encoder comes first.
    extra : dict, optional
        More keys for the JSON (how the record was made).
    truth_csv : str, optional
        Also write the per-sample truth (t, theta, omega, p, x, xdot, tau_l, delta,
        play_u) to this CSV.

    Returns
    -------
    None
    """
    cols = [c for c, on in zip((record.y_motor, record.y_load), outputs) if on]
    if not cols:
        raise ValueError("outputs must name at least one encoder")
    names = ["y"] if len(cols) == 1 else [f"y_{i + 1}" for i in range(len(cols))]
    rows = [",".join(["t", "u"] + names)]
    for i in range(record.t.size):
        rows.append(",".join(repr(float(v)) for v in (record.t[i], record.u[i], *(c[i] for c in cols))))
    truth = record.truth()
    truth["csv"] = os.path.basename(path)
    truth["columns"] = {nm: which for nm, which in zip(names, [w for w, on in zip(("motor encoder", "load encoder"),
                                                                                   outputs) if on])}
    truth["play_y"] = {nm: (0.0 if which == "motor encoder" else truth["play_physical"])
                       for nm, which in truth["columns"].items()}
    if extra:
        truth.update(extra)
    texts = [(path, "\n".join(rows) + "\n"), (truth_path(path), json.dumps(truth, indent=2) + "\n")]
    if truth_csv is not None:
        tr = ["t,theta,omega,p,x,xdot,tau_l,delta,play_u"]
        for i in range(record.t.size):
            tr.append(",".join(repr(float(a[i])) for a in (record.t, record.theta, record.omega, record.p, record.x,
                                                           record.xdot, record.tau_l, record.delta, record.play_u)))
        texts.append((truth_csv, "\n".join(tr) + "\n"))
    temps: list = []
    try:
        for target, text in texts:
            temps.append((_atomic_text(target, text), target))
        for tmp, target in temps:
            os.replace(tmp, target)
    finally:
        for tmp, _ in temps:
            if os.path.exists(tmp):
                os.unlink(tmp)


class _UsageError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise _UsageError(message)


def _read_input_csv(path: str) -> FloatArray:
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.reader(f))
    except (OSError, UnicodeDecodeError) as e:
        raise _UsageError(f"--input {path}: cannot read it ({e.__class__.__name__}: {e})")
    if not rows or "u" not in [c.strip() for c in rows[0]]:
        raise _UsageError(f"--input {path}: expected a CSV whose header has a column u")
    col = [c.strip() for c in rows[0]].index("u")
    out = []
    for line, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        try:
            v = float(row[col])
        except (IndexError, ValueError):
            raise _UsageError(f"--input {path}: line {line}, column u: expected a number, got "
                              f"{row[col] if col < len(row) else ''!r}")
        if not math.isfinite(v):
            raise _UsageError(f"--input {path}: line {line}, column u: expected a finite number, got {v!r}")
        out.append(v)
    if not out:
        raise _UsageError(f"--input {path}: no rows")
    return np.asarray(out)


def _numbers(text: str, what: str, count: Tuple[int, ...]) -> list:
    try:
        vals = [float(s) for s in text.split(",")]
    except ValueError:
        raise _UsageError(f"{what}: expected {' or '.join(map(str, count))} comma-separated numbers, got {text!r}")
    if len(vals) not in count or not all(math.isfinite(v) for v in vals):
        raise _UsageError(f"{what}: expected {' or '.join(map(str, count))} comma-separated finite numbers, "
                          f"got {text!r}")
    return vals


def main(argv: Optional[Sequence[str]] = None) -> int:
    """The command line (see the module's docstring).

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        0 on success, 2 on a bad argument (one line on stderr, no file written).
    """
    ap = _Parser(prog="physical_axis.py", description=__doc__.split("\n\n")[0],
                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", help="the CSV to write (its truth goes to NAME.truth.json); required")
    ap.add_argument("--sampled-orders", action="store_true",
                    help="print how well second-order discrete blocks fit the sampled axis (no file written)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the input and the disturbance (default 0)")
    ap.add_argument("--samples", type=int, default=5000, help="number of samples (default 5000)")
    ap.add_argument("--dt", type=float, default=DEFAULT.dt, help=f"sample time in s (default {DEFAULT.dt})")
    ap.add_argument("--substeps", type=int, default=DEFAULT.substeps,
                    help=f"integration sub-steps per sample (default {DEFAULT.substeps})")
    ap.add_argument("--start", default="rest", help="rest (all zero) or motion (after a 1 s sine pre-roll)")
    ap.add_argument("--offsets", default="0,0", help="encoder zero offsets MOTOR,LOAD in rad (one value: both)")
    ap.add_argument("--wear", default="0", help="G: the play grows linearly to (1+G) times its start; "
                                                "step:G: it jumps by G times at mid-record (default 0)")
    ap.add_argument("--input", default="random-steps", help=f"{', '.join(INPUTS)} or a CSV with a column u")
    ap.add_argument("--outputs", default="1,1", help="encoders as columns, MOTOR,LOAD each 0 or 1 (default 1,1)")
    ap.add_argument("--reaction", type=float, default=DEFAULT.reaction,
                    help="shaft torque fed back onto the motor, 0..1 (default 0)")
    ap.add_argument("--disturbance", type=float, default=DEFAULT.sigma_l,
                    help=f"standard deviation of the load's disturbance torque in N m (default {DEFAULT.sigma_l})")
    ap.add_argument("--td", type=float, default=DEFAULT.T_d,
                    help=f"time constant of the disturbance's filter in s (default {DEFAULT.T_d})")
    ap.add_argument("--truth-csv", help="also write the per-sample truth to this CSV")
    try:
        args = ap.parse_args(argv)
        if args.sampled_orders:
            params = dataclasses.replace(DEFAULT, dt=args.dt, substeps=args.substeps, reaction=args.reaction)
            for name, fits in sampled_order_fits(params, args.samples, args.seed).items():
                for block, (fit, poles) in fits.items():
                    print(f"{name:17s} {block}: second-order fit {fit:.4f} %, poles "
                          + ", ".join(f"{p.real:.4f}{p.imag:+.4f}j" for p in poles))
            return 0
        if args.out is None:
            raise _UsageError("--out is required")
        if args.seed < 0:
            raise _UsageError(f"--seed: expected an integer >= 0, got {args.seed}")
        if args.samples < 2:
            raise _UsageError(f"--samples: expected an integer >= 2, got {args.samples}")
        if not (math.isfinite(args.dt) and args.dt > 0):
            raise _UsageError(f"--dt: expected a number > 0 (seconds), got {args.dt!r}")
        if args.start not in ("rest", "motion"):
            raise _UsageError(f"--start: expected rest or motion, got {args.start!r}")
        offs = _numbers(args.offsets, "--offsets", (1, 2))
        offs = offs * 2 if len(offs) == 1 else offs
        outs = args.outputs.split(",")
        if len(outs) != 2 or any(o.strip() not in ("0", "1") for o in outs) or all(o.strip() == "0" for o in outs):
            raise _UsageError(f"--outputs: expected MOTOR,LOAD each 0 or 1, not both 0, got {args.outputs!r}")
        outputs = (int(outs[0]), int(outs[1]))
        kind, text = ("step", args.wear[5:]) if args.wear.startswith("step:") else ("linear", args.wear)
        try:
            growth = float(text)
        except ValueError:
            growth = float("nan")
        if not (math.isfinite(growth) and growth >= 0):
            raise _UsageError(f"--wear: expected G or step:G with G >= 0, got {args.wear!r}")
        try:
            params = dataclasses.replace(DEFAULT, dt=args.dt, substeps=args.substeps, reaction=args.reaction,
                                         sigma_l=args.disturbance, T_d=args.td)
        except ValueError as e:
            text = str(e).replace("AxisParams.sigma_l", "--disturbance").replace("AxisParams.T_d", "--td")
            raise _UsageError(text.replace("AxisParams.", "--"))
        folder = os.path.dirname(os.path.abspath(args.out))
        if os.path.isdir(args.out) or not os.path.isdir(folder):
            raise _UsageError(f"--out {args.out}: expected a file in an existing folder")
        targets = [args.out, truth_path(args.out)] + ([args.truth_csv] if args.truth_csv else [])
        if len({os.path.abspath(p) for p in targets}) != len(targets):
            raise _UsageError("--out and --truth-csv must name different files")
        if args.input in INPUTS:
            u = make_input(args.input, args.samples, seed=args.seed)
            source = args.input
        else:
            if any(os.path.exists(p) and os.path.exists(args.input) and os.path.samefile(p, args.input)
                   for p in targets):
                raise _UsageError(f"--input {args.input}: is also an output")
            if not os.path.isfile(args.input):
                raise _UsageError(f"--input: {args.input!r} is neither one of {', '.join(INPUTS)} nor a file")
            u = _read_input_csv(args.input)
            if u.size < args.samples:
                raise _UsageError(f"--input {args.input}: has {u.size} rows, --samples asks for {args.samples}")
            u = u[:args.samples]
            source = os.path.basename(args.input)
    except _UsageError as e:
        print(f"physical_axis.py: error: {e} (see --help)", file=sys.stderr)
        return 2
    delta = wear_law(args.samples, params.delta, growth, kind)
    preroll = motion_preroll(params) if args.start == "motion" else None
    rec = simulate_axis(u, params, seed=args.seed, delta=delta, offsets=offs, preroll=preroll)
    extra = {"start": args.start, "input": source, "wear": {"kind": kind, "growth": growth, "at": 0.5},
             "command": "python examples/physical_axis.py " + " ".join(sys.argv[1:] if argv is None else argv)}
    write_record(args.out, rec, outputs, extra=extra, truth_csv=args.truth_csv)
    t = rec.truth()
    print(f"wrote {args.out} ({args.samples} samples, dt {params.dt} s) and {truth_path(args.out)}: "
          f"play {t['play_physical']:.6g} rad at the output, {t['play_u']:.6g} referred to u")
    return 0


if __name__ == "__main__":
    sys.exit(main())
