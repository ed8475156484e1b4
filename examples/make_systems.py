"""Writes the two example systems of docs/estimators.md as system files:

* ``systems/wide-deadband.toml``: the paper's X axis with a dead band as wide as the
  motor angle's swing (d1 = d2 = 0.45 against o within about -0.85 .. 0.85), where the
  zone is uncertain most of the time;
* ``systems/two-output.toml``: the X axis with a table position x2_3 added to L2
  (x2_3(k+1) = x2_3(k) + T x2_1(k)) and both the table speed and the position
  measured (all on the L2 side);
* ``systems/xaxis-motor-load.toml``: the X axis with a motor encoder as well, an
  L1-side output row ``[l1] Cy = C1`` (it measures o, the motor angle) before the
  load's, and encoder zeros ``[output] offset = [1.7, -0.5]``: y_1 = o + 1.7 + r_1,
  y_2 = x2_1 - 0.5 + r_2;

and the two identification experiments of docs/identification.md:

* ``systems/xaxis-identification.toml``: the X axis with the noise Q = 1e-5 I,
  R = 1e-4, 5000 samples of a random binary input between the paper's extremes
  (-1.0931 V, 1.053 V), switching at random every sample;
* ``systems/xaxis-identification-noisy.toml``: the same with Q = 1e-4 I, R = 1e-3;
* ``systems/xaxis-validation.toml``: Q = 1e-5 I, R = 1e-4 with the paper's square plus
  sine input for 5000 samples, a fresh input to validate an identified model on.

    python examples/make_systems.py
"""

from pathlib import Path

import numpy as np

import sandlash
from sandlash import io
from sandlash.scenarios import Scenario

HERE = Path(__file__).parent / "systems"


def wide_deadband() -> Scenario:
    sc = sandlash.scenarios.paper_xaxis()
    s = sc.system
    system = sandlash.SandwichSystem(s.l1, sandlash.Backlash(m1=1.0, m2=0.9895, d1=0.45, d2=0.45), s.l2,
                                     Q=s.Q, R=s.R, dt=s.dt)
    return Scenario(name="wide-deadband", system=system, u=sc.u.copy(), x0=sc.x0.copy(),
                    prior_x0=sc.prior_x0.copy(), prior_P0=sc.prior_P0.copy(), steps=sc.steps,
                    description="paper-xaxis with d1 = d2 = 0.45: a dead band as wide as the swing of o",
                    input=sc.input)


def two_output() -> Scenario:
    sc = sandlash.scenarios.paper_xaxis()
    s = sc.system
    T = s.dt
    A22 = np.array([[0.0, 1.0, 0.0], [0.4981, 0.4771, 0.0], [T, 0.0, 1.0]])
    l2 = sandlash.LinearSubsystem(A22, [1.0, 0.63, 0.0], [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    system = sandlash.SandwichSystem(s.l1, s.backlash, l2, Q=1e-4, R=[1e-3, 1e-4], dt=T)
    return Scenario(name="two-output", system=system, u=sc.u.copy(), x0=np.zeros(5), prior_x0=np.zeros(5),
                    prior_P0=1e6 * np.eye(5), steps=sc.steps,
                    description="paper-xaxis with the table position added to L2; speed and position measured",
                    input=sc.input)


def motor_load() -> Scenario:
    sc = sandlash.scenarios.paper_xaxis()
    s = sc.system
    l1 = sandlash.LinearSubsystem(s.l1.A, s.l1.B, s.l1.C, Cy=s.l1.C)
    system = sandlash.SandwichSystem(l1, s.backlash, s.l2, Q=s.Q, R=[1e-4, 1e-3], dt=s.dt, offset=[1.7, -0.5])
    return Scenario(name="xaxis-motor-load", system=system, u=sc.u.copy(), x0=sc.x0.copy(),
                    prior_x0=sc.prior_x0.copy(), prior_P0=sc.prior_P0.copy(), steps=sc.steps,
                    description="paper-xaxis with a motor encoder (y_1 = o) before the load output (y_2), "
                                "encoder zeros 1.7 and -0.5", input=sc.input)


def validation() -> Scenario:
    sc = sandlash.scenarios.paper_xaxis()
    s = sc.system
    system = sandlash.SandwichSystem(s.l1, s.backlash, s.l2, Q=1e-5, R=1e-4, dt=s.dt)
    steps = 5000
    return Scenario(name="xaxis-validation", system=system, u=sc.input.generate(steps), x0=np.zeros(4),
                    prior_x0=np.zeros(4), prior_P0=1e6 * np.eye(4), steps=steps,
                    description="paper-xaxis, Q = 1e-05 I, R = 0.0001, the paper's square plus sine input "
                                "(validation of an identified model)", input=sc.input)


def identification(name: str, Q: float, R: float) -> Scenario:
    from sandlash.inputs import InputSpec

    sc = sandlash.scenarios.paper_xaxis()
    s = sc.system
    system = sandlash.SandwichSystem(s.l1, s.backlash, s.l2, Q=Q, R=R, dt=s.dt)
    spec = InputSpec("random-binary", {"u_min": -1.0931, "u_max": 1.053, "min_hold": 1, "max_hold": 1, "seed": 1})
    steps = 5000
    return Scenario(name=name, system=system, u=spec.generate(steps), x0=np.zeros(4), prior_x0=np.zeros(4),
                    prior_P0=1e6 * np.eye(4), steps=steps,
                    description=f"paper-xaxis, Q = {Q:g} I, R = {R:g}, random binary input (identification)",
                    input=spec)


if __name__ == "__main__":
    HERE.mkdir(exist_ok=True)
    for sc in (wide_deadband(), two_output(), motor_load(), identification("xaxis-identification", 1e-5, 1e-4),
               identification("xaxis-identification-noisy", 1e-4, 1e-3), validation()):
        io.write_scenario(HERE / f"{sc.name}.toml", sc)
        print(f"wrote {HERE / (sc.name + '.toml')}")
