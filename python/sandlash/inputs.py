"""Input signals by name and parameters, so that a scenario's input can be written to
and read from a system file.

Each generator is a pure function of the number of steps and its parameters.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, Mapping

import numpy as np
from numpy.typing import NDArray

from ._checks import room

__all__ = ["InputSpec", "GENERATORS", "sine", "square_plus_sine", "random_steps", "random_binary"]


def sine(steps: int, *, amplitude: float = 1.0, omega: float = 0.05, phase: float = 0.0,
         offset: float = 0.0) -> NDArray[np.float64]:
    """A sine input, ``offset + amplitude * sin(omega * k + phase)`` for k = 0 .. steps-1.

    Parameters
    ----------
    steps : int >= 0
        Number of samples.
    amplitude : float, default 1
        Amplitude of the sine.
    omega : float, default 0.05
        Angular frequency in rad/sample.
    phase : float, default 0
        Phase at k = 0, in rad.
    offset : float, default 0
        Constant added to the sine.

    Returns
    -------
    numpy.ndarray of float64, (steps,)
        The input u(k).
    """
    k = np.arange(_steps(steps))
    with np.errstate(all="ignore"):  # extreme parameters give non-finite samples, which the caller checks
        return offset + amplitude * np.sin(omega * k + phase)


def square_plus_sine(steps: int, *, u_min: float = -1.0931, u_max: float = 1.053,
                     square_amplitude: float = 0.5, square_period: int = 400,
                     sine_period: int = 40) -> NDArray[np.float64]:
    """A square wave (high for the first half of each period) plus a sine, offset and
    scaled so that it spans exactly ``[u_min, u_max]``.

    The range is reached exactly only if a sine peak falls on a sample while the
    square is high and a trough while it is low; that holds for the defaults (peak at
    k = 10, trough at k = 230).

    Parameters
    ----------
    steps : int >= 0
        Number of samples.
    u_min, u_max : float
        The range of the input (u_max > u_min); the defaults are the X axis's
        (paper-notes §8).
    square_amplitude : float, default 0.5
        Amplitude of the square wave, >= 0 and below half the range.
    square_period : int >= 2, default 400
        Period of the square wave, in samples.
    sine_period : float > 0, default 40
        Period of the sine, in samples.

    Returns
    -------
    numpy.ndarray of float64, (steps,)
        The input u(k).
    """
    steps = _steps(steps)
    if not u_max > u_min:
        raise ValueError(f"u_max must be > u_min, got {u_min} .. {u_max}")
    if not _whole(square_period, 2):
        raise ValueError(f"square_period must be an integer >= 2 (and below 2**62), got {square_period}")
    if not sine_period > 0:
        raise ValueError(f"sine_period must be > 0, got {sine_period}")
    k = np.arange(steps)
    offset = 0.5 * (u_max + u_min)
    half_span = 0.5 * (u_max - u_min)
    sine_amplitude = half_span - square_amplitude
    if sine_amplitude <= 0 or square_amplitude < 0:
        raise ValueError("square_amplitude must be >= 0 and smaller than half the range of u")
    square_period = int(square_period)
    square = np.where((k % square_period) < square_period // 2, 1.0, -1.0)
    with np.errstate(all="ignore"):  # extreme parameters give non-finite samples, which the caller checks
        return offset + square_amplitude * square + sine_amplitude * np.sin(2.0 * np.pi * k / sine_period)


def random_steps(steps: int, *, u_min: float = -1.0931, u_max: float = 1.053, min_hold: int = 5,
                 max_hold: int = 50, seed: int = 0) -> NDArray[np.float64]:
    """A multilevel random input for identification: levels drawn uniformly from
    ``[u_min, u_max]``, each held for a number of samples drawn uniformly from
    ``min_hold .. max_hold``; the same ``seed`` gives the same signal.

    Unlike a periodic input it excites every frequency up to about 1 / min_hold of the
    sample rate, and it moves the backlash through reversals of many sizes.

    Parameters
    ----------
    steps : int >= 0
        Number of samples.
    u_min, u_max : float
        The range of the levels (u_max > u_min).
    min_hold, max_hold : int >= 1
        Shortest and longest hold of a level, in samples (max_hold >= min_hold).
    seed : int >= 0, default 0
        Seed of ``numpy.random.default_rng``.

    Returns
    -------
    numpy.ndarray of float64, (steps,)
        The input u(k).
    """
    steps = _steps(steps)
    if not u_max > u_min:
        raise ValueError(f"u_max must be > u_min, got {u_min} .. {u_max}")
    for name, value in (("min_hold", min_hold), ("max_hold", max_hold)):
        if not _whole(value, 1):
            raise ValueError(f"{name} must be an integer >= 1 (and below 2**62), got {value}")
    if max_hold < min_hold:
        raise ValueError(f"max_hold ({max_hold}) must be >= min_hold ({min_hold})")
    if not _whole(seed, 0, 2 ** 64):
        raise ValueError(f"seed must be a non-negative integer (below 2**64), got {seed}")
    rng = np.random.default_rng(int(seed))
    u = np.empty(steps)
    k = 0
    while k < steps:
        hold = int(rng.integers(int(min_hold), int(max_hold) + 1))
        u[k:k + hold] = rng.uniform(u_min, u_max)
        k += hold
    return u


def random_binary(steps: int, *, u_min: float = -1.0931, u_max: float = 1.053, min_hold: int = 1,
                  max_hold: int = 1, seed: int = 0) -> NDArray[np.float64]:
    """A random binary input for identification: the segments of :func:`random_steps`
    (lengths drawn from ``min_hold .. max_hold``), each put at ``u_min`` or ``u_max``
    with probability 1/2, independently. Neighbouring segments on the same side join,
    so the level stays put for longer than ``max_hold`` at times. With the default
    segments of one sample the level is redrawn every sample (it changes with
    probability 1/2): the most power at every frequency for the given range, the usual
    PRBS-like test signal.

    Parameters
    ----------
    steps : int >= 0
        Number of samples.
    u_min, u_max : float
        The two levels (u_max > u_min).
    min_hold, max_hold : int >= 1
        Shortest and longest segment, in samples (max_hold >= min_hold).
    seed : int >= 0, default 0
        Seed of ``numpy.random.default_rng``.

    Returns
    -------
    numpy.ndarray of float64, (steps,)
        The input u(k), each sample ``u_min`` or ``u_max``.
    """
    u = random_steps(steps, u_min=u_min, u_max=u_max, min_hold=min_hold, max_hold=max_hold, seed=seed)
    return np.where(u >= 0.5 * (u_min + u_max), float(u_max), float(u_min))


def _whole(value: Any, minimum: int, limit: int = 2 ** 62) -> bool:
    """Whether value is an integer (an int, or a float without a fraction, not a bool)
    in minimum .. limit - 1: numpy's integers stop at int64."""
    if isinstance(value, (bool, np.bool_, str, bytes)):
        return False
    try:
        whole = int(value)
    except (TypeError, ValueError, OverflowError):
        return False
    return whole == value and minimum <= whole < limit


def _steps(steps: Any) -> int:
    """``steps`` as an int, checked: a non-negative integer (not a bool, a string or a
    float with a fraction) whose samples fit in the memory available (a generator
    holds about 16 bytes per sample while it works)."""
    if isinstance(steps, (bool, np.bool_, str, bytes)):
        raise ValueError(f"steps must be a non-negative integer, got {steps!r}")
    try:
        whole = int(steps)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"steps must be a non-negative integer, got {steps!r}") from None
    if whole != steps or whole < 0:
        raise ValueError(f"steps must be a non-negative integer, got {steps!r}")
    room(whole, 16, f"steps = {whole}")
    return whole


GENERATORS: dict[str, Callable[..., NDArray[np.float64]]] = {"sine": sine, "square-plus-sine": square_plus_sine,
                                                    "random-steps": random_steps, "random-binary": random_binary}


@dataclasses.dataclass(frozen=True)
class InputSpec:
    """A named input generator with its parameters, e.g.
    ``InputSpec("sine", {"amplitude": 5.0, "omega": 0.05})``.

    Each parameter is also the field of that name.

    Parameters
    ----------
    kind : str
        The generator's name, a key of :data:`GENERATORS`: "sine", "square-plus-sine",
        "random-steps" or "random-binary".
    params : mapping of str to float, default {}
        Keyword arguments of that generator (all but ``steps``); one it does not take
        raises ValueError. Those left out take the generator's defaults. Stored as a
        plain dict (a copy).
    """

    kind: str
    params: Mapping[str, float] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in GENERATORS:
            raise ValueError(f"unknown input kind {self.kind!r}; known: {', '.join(GENERATORS)}")
        import inspect

        allowed = [p for p in inspect.signature(GENERATORS[self.kind]).parameters if p != "steps"]
        for key in self.params:
            if key not in allowed:
                raise ValueError(f"input kind {self.kind!r} has no parameter {key!r}; it takes {', '.join(allowed)}")
        object.__setattr__(self, "params", dict(self.params))

    def generate(self, steps: int) -> NDArray[np.float64]:
        """The input for ``steps`` samples.

        Parameters
        ----------
        steps : int >= 0
            Number of samples.

        Returns
        -------
        numpy.ndarray of float64, (steps,)
            The generator's output with this spec's parameters.
        """
        return GENERATORS[self.kind](steps, **self.params)
