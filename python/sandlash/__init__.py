"""sandlash: state estimation for sandwich systems with backlash.

``u -> L1 -> o -> backlash -> v -> L2 -> y``, where only u and y are measured.

>>> import sandlash
>>> sc = sandlash.scenarios.paper_sim()
>>> traj = sandlash.simulate(sc.system, sc.u, seed=0, x0=sc.x0)
>>> est = sandlash.estimate(sc.system, traj.u, traj.y, "mkf", x0=sc.prior_x0, P0=sc.prior_P0)
>>> est.x.shape
(1000, 4)
"""

from . import evaluate, frames, inputs, io, scenarios
from ._core import DimensionError, DivergenceError, InvalidParameterError, NonFiniteError, NumericalError
from .estimators import KALMAN_METHODS, METHODS, PAPER_METHODS, PARTICLE_METHODS, Estimate, FilterStep, StreamingFilter, estimate
from .estimators.smooth import fixed_lag, rts
from .io import Record
from .model import Backlash, LinearSubsystem, SandwichSystem, SwitchedModel
from .simulate import SimulationState, Trajectory, simulate, simulate_chunk
from .track import StreamingTracker, Track, first_alarm, simulate_wear, track

__version__ = "0.1.0"

__all__ = [
    "Backlash",
    "DimensionError",
    "DivergenceError",
    "Estimate",
    "FilterStep",
    "InvalidParameterError",
    "LinearSubsystem",
    "KALMAN_METHODS",
    "METHODS",
    "PAPER_METHODS",
    "PARTICLE_METHODS",
    "NonFiniteError",
    "Record",
    "NumericalError",
    "SandwichSystem",
    "SimulationState",
    "StreamingFilter",
    "StreamingTracker",
    "SwitchedModel",
    "Track",
    "Trajectory",
    "estimate",
    "evaluate",
    "first_alarm",
    "fixed_lag",
    "frames",
    "inputs",
    "io",
    "rts",
    "scenarios",
    "simulate",
    "simulate_chunk",
    "simulate_wear",
    "track",
]
