"""The paper's two systems with their inputs, priors and lengths (paper-notes §8).

``paper_sim()``
    The simulation example of section 4 (eqs. 15-21), as printed.
``paper_xaxis()``
    The identified model of the X axis of the X-Y positioning stage (section 5,
    eqs. 22-24), with the choices the paper leaves open fixed here (see its docstring).

:func:`from_identification` makes a scenario of a model that
:func:`sandlash.identify.identify` found (what ``sandlash identify`` writes as a
system file).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Callable, Optional

import numpy as np
from numpy.typing import NDArray

from ._checks import set_frozen_state
from .inputs import InputSpec
from .model import Backlash, LinearSubsystem, SandwichSystem

if TYPE_CHECKING:
    from .identify import Identification

__all__ = ["Scenario", "paper_sim", "paper_xaxis", "get", "from_identification", "NAMES"]


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A system with the input, initial state, filter prior and length it is run with.

    Each parameter is also the field of that name; the arrays are made read-only.

    Parameters
    ----------
    name : str
        The scenario's name: "paper-sim", "paper-xaxis", or for a system file its
        ``name`` key (else the file's stem).
    system : SandwichSystem
        The system that is simulated and that the filters use.
    u : ndarray, shape (steps,)
        The input; empty (length 0) for a scenario without one, such as one made by
        :func:`from_identification`.
    x0 : ndarray, shape (n,)
        The true initial state x(0) of the simulated system.
    prior_x0 : ndarray, shape (n,)
        The filters' prior mean x̂(0).
    prior_P0 : ndarray, shape (n, n)
        The filters' prior covariance P(0).
    steps : int
        The number of samples N the scenario is run for (0 when a system file gives
        none).
    description : str
        One line on where the scenario comes from (may be empty).
    input : InputSpec or None, default None
        The generator of ``u``, when it has one (so the scenario can be written to a
        system file).
    """

    name: str
    system: SandwichSystem
    u: NDArray[np.float64]
    x0: NDArray[np.float64]
    prior_x0: NDArray[np.float64]
    prior_P0: NDArray[np.float64]
    steps: int
    description: str
    input: Optional[InputSpec] = None

    def __post_init__(self) -> None:
        for a in (self.u, self.x0, self.prior_x0, self.prior_P0):
            a.setflags(write=False)

    def __setstate__(self, state: dict[str, object]) -> None:
        # unpickled arrays come back writable: read-only again, as the object was made
        set_frozen_state(self, state)


def paper_sim() -> Scenario:
    """Section 4 of the paper (eqs. 15-21), exactly as printed.

    A11 = [[0.25, 0], [0.1, 0.75]], B11 = [0.05, 0]', C1 = [0.4, 0.5]; backlash m1 = 0.8,
    m2 = 1, D1 = 0.01, D2 = 0.03; A22 = [[0.5, 0], [0.3, 0.4]], B22 = [0.9, 0]',
    C2 = [0.3, 0.2]; Q = 0.005 I4, R = 0.0002; T = 0.1 s; u(k) = 5 sin(0.05 k);
    x(0) = 0, x̂(0) = [0.5, 0.5, 0.5, 0.5]', P0 = 1e6 I4. The paper does not print N;
    its plots span 100 s, so N = 1000.

    Returns
    -------
    Scenario
        "paper-sim": that system, u for 1000 samples, x0, the prior above, and the
        input generator ``InputSpec("sine", {"amplitude": 5.0, "omega": 0.05})``.
    """
    system = SandwichSystem(
        l1=LinearSubsystem([[0.25, 0.0], [0.1, 0.75]], [0.05, 0.0], [[0.4, 0.5]]),
        backlash=Backlash(m1=0.8, m2=1.0, d1=0.01, d2=0.03),
        l2=LinearSubsystem([[0.5, 0.0], [0.3, 0.4]], [0.9, 0.0], [[0.3, 0.2]]),
        Q=0.005,
        R=0.0002,
        dt=0.1,
    )
    steps = 1000
    return Scenario(
        name="paper-sim",
        system=system,
        u=PAPER_SIM_INPUT.generate(steps),
        x0=np.zeros(4),
        prior_x0=np.full(4, 0.5),
        prior_P0=1e6 * np.eye(4),
        steps=steps,
        description="Li, Tan, Dong, Li, section 4: simulation example, u = 5 sin(0.05 k), T = 0.1 s",
        input=PAPER_SIM_INPUT,
    )


# The X-axis input (chosen here, see paper_xaxis): spans exactly -1.0931 V .. 1.053 V.
XAXIS_INPUT = InputSpec("square-plus-sine", {"u_min": -1.0931, "u_max": 1.053, "square_amplitude": 0.5,
                                              "square_period": 400, "sine_period": 40})
PAPER_SIM_INPUT = InputSpec("sine", {"amplitude": 5.0, "omega": 0.05})


def paper_xaxis() -> Scenario:
    """The X axis of the paper's X-Y positioning stage (section 5, eqs. 22-24).

    From the paper: T = 20 ms; A11 = [[0, 1], [0.4084, 0.0943]], B11 = [0.1589,
    0.2581]', C1 = [1, 0]; m1 = 1, D1 = 0.1119, m2 = 0.9895, D2 = 0.1486;
    A22 = [[0, 1], [0.4981, 0.4771]], B22 = [1, 0.63]', C2 = [1, 0]. u is the motor
    voltage (V) and y the table speed (mm/s); the input is "a square wave superimposed
    on a sine" spanning -1.0931 V .. 1.053 V.

    Chosen here, because the paper does not print them, and kept fixed:

    * Input: a 0.5 V square wave of period 8 s (400 samples) plus a sine of period
      0.8 s (40 samples), offset by -0.02005 V, so that u spans exactly -1.0931 V ..
      1.053 V. The slow square moves the gear through its dead band every 4 s, the
      sine makes the motor reverse inside each half period, so all three backlash zones
      occur often.
    * N = 2000 (40 s, five square periods).
    * Noise: Q = 1e-4 I4 and R = 1e-3 (mm/s)^2, i.e. a speed measurement noise of about
      0.03 mm/s against speeds of tens of mm/s; the same order as the larger of the two
      noise levels that the identification work of this project examines.
    * Prior: the stage starts at rest, x(0) = 0; the filters start at x̂(0) = 0 with
      the paper's uninformative P0 = 1e6 I4 (as in its simulation example).

    Returns
    -------
    Scenario
        "paper-xaxis": that system, the square-plus-sine input for 2000 samples, x0
        and the prior above, and the input's generator.
    """
    system = SandwichSystem(
        l1=LinearSubsystem([[0.0, 1.0], [0.4084, 0.0943]], [0.1589, 0.2581], [[1.0, 0.0]]),
        backlash=Backlash(m1=1.0, m2=0.9895, d1=0.1119, d2=0.1486),
        l2=LinearSubsystem([[0.0, 1.0], [0.4981, 0.4771]], [1.0, 0.63], [[1.0, 0.0]]),
        Q=1e-4,
        R=1e-3,
        dt=0.02,
    )
    steps = 2000
    return Scenario(
        name="paper-xaxis",
        system=system,
        u=XAXIS_INPUT.generate(steps),
        x0=np.zeros(4),
        prior_x0=np.zeros(4),
        prior_P0=1e6 * np.eye(4),
        steps=steps,
        description="Li, Tan, Dong, Li, section 5: X axis of the X-Y stage, square plus sine input, T = 20 ms",
        input=XAXIS_INPUT,
    )


_REGISTRY: dict[str, Callable[[], Scenario]] = {"paper-sim": paper_sim, "paper-xaxis": paper_xaxis}
NAMES = tuple(_REGISTRY)


def get(name: str) -> Scenario:
    """The scenario called ``name``.

    Parameters
    ----------
    name : str
        One of :data:`NAMES` ("paper-sim", "paper-xaxis").

    Returns
    -------
    Scenario
        A fresh one, as :func:`paper_sim` or :func:`paper_xaxis` makes it.

    Raises
    ------
    ValueError
        For an unknown name, listing the known ones.
    """
    try:
        return _REGISTRY[name]()
    except KeyError:
        raise ValueError(f"unknown scenario {name!r}; known: {', '.join(NAMES)}") from None


def from_identification(result: Identification, name: str = "identified", description: str = "") -> Scenario:
    """An identified model as a scenario, ready for :func:`sandlash.io.write_scenario`,
    ``estimate`` and ``compare``.

    The true initial state is "at rest", x(0) = 0; the filter prior (x̂(0) and P0) is
    the one the prediction-error stage of the identification used (copies of
    ``result.prior_x0`` and ``result.prior_P0``); ``steps`` is the record's length;
    there is no input generator (``u`` is empty).

    Parameters
    ----------
    result : sandlash.identify.Identification
        What :func:`sandlash.identify.identify` returned.
    name : str, default "identified"
        The scenario's name.
    description : str, optional
        Its description.

    Returns
    -------
    Scenario
        The identified ``result.system`` with that prior, x0 = 0, ``steps`` the
        record's length, an empty ``u`` and no input generator.
    """
    n = result.system.n
    return Scenario(name=name, system=result.system, u=np.zeros(0), x0=np.zeros(n), prior_x0=result.prior_x0.copy(),
                    prior_P0=result.prior_P0.copy(), steps=result.steps, description=description)
