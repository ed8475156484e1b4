"""Times the pieces of an identification (docs/identification.md), on one record of
the X axis (5000 samples of the random binary input, Q = 1e-5 I, R = 1e-4):

* the noise-free simulation the simulation-error fits call (``_core.clean_output``),
  against ``sandlash.simulate`` (noisy and clean twin, all signals) in the same run;
* its Jacobian in theta: one forward-mode run (``_core.clean_output_tangent``)
  against the 2 x 10 simulations of central differences;
* one likelihood evaluation: the lean ukf run (``_core.ukf_innovations``, what the
  fit calls) against ``_core.estimate(model, "ukf", ...)`` (every P(k) too);
* one gradient/information evaluation of the likelihood: one forward-mode run
  (``_core.ukf_tangent``, 13 directions) against the 2 x 13 ukf runs of central
  differences;
* one brief (at most 40 evaluations) and one refined (400) ``fit_records`` of the
  record, parameters, start and offset (from a start up to 60 % off the truth), with
  the Jacobian of forward-mode runs (``jacobian="forward"``, the default) against
  scipy's '2-point' differences, in CPU time;
* one whole ``identify`` with its defaults, with the count of filter runs.

Run it on one core, e.g. ``taskset -c 0 python benchmarks/bench_identify.py``
(identify runs on one thread; scipy.signal is imported before the clock starts).
"""

from __future__ import annotations

import dataclasses
import time
import warnings

import numpy as np
import scipy.signal  # noqa: F401  (imported here, not inside the first identify's clock)

import sandlash
from sandlash import _core, scenarios
from sandlash.identify import Structure, identify, simulate_output
from sandlash.identify.batch import Record, _Predictor, model_tangents, default_P0
from sandlash.identify.records import fit_records, rest_start
from sandlash.inputs import random_binary


def best_of(fn, repeat: int = 5, number: int = 20) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t0) / number)
    return min(times)


def best_cpu(fn, repeat: int = 3) -> float:
    """The least CPU time of ``repeat`` calls (this process runs on one thread)."""
    times = []
    for _ in range(repeat):
        c0 = time.process_time()
        fn()
        times.append(time.process_time() - c0)
    return min(times)


def main() -> int:
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--identify-only", action="store_true",
                        help="time only the identify line (to alternate two builds, e.g. one through PYTHONPATH)")
    only = parser.parse_args().identify_only
    base = scenarios.paper_xaxis().system
    system = dataclasses.replace(base, Q=1e-5 * np.eye(4), R=1e-4 * np.eye(1))
    st = Structure(2, 2)
    theta = st.theta(base)
    N = 5000
    u = random_binary(N, seed=1)
    traj = sandlash.simulate(system, u, seed=1)
    rec = Record(u, traj.y[:, 0])
    if only:
        return identify_line(u, traj.y[:, 0], base.dt)
    t_clean = best_of(lambda: simulate_output(st, theta, u))
    t_sim = best_of(lambda: sandlash.simulate(system, u, seed=1))
    model0 = st.core_model(theta, np.zeros((4, 4)), np.eye(1))
    every = np.arange(st.size)
    tang0 = model_tangents(st, theta, every, 4)
    t_clean_jac = best_of(lambda: _core.clean_output_tangent(model0, u, np.zeros(4), tang0), number=5)
    pred = _Predictor(st, rec, np.zeros(4), default_P0(st, rec))
    z = np.concatenate([theta, np.log([1e-5, 1e-5, 1e-4])])
    model = pred._model(z)
    t_ukf = best_of(lambda: pred(z), number=5)
    u1, y1, x01, P01, _ = pred.records[0]
    t_est = best_of(lambda: _core.estimate(model, "ukf", u1, y1, x01, P01), number=5)
    all_z = np.arange(z.size)
    t_tan = best_of(lambda: pred.sensitivities(z, all_z), repeat=3, number=3)
    print(f"N = {N} samples")
    print(f"simulate_output (core clean_output)        {t_clean * 1e3:8.3f} ms   {t_clean / N * 1e9:6.0f} ns/sample")
    print(f"sandlash.simulate (baseline, same run)     {t_sim * 1e3:8.3f} ms   ratio {t_sim / t_clean:.1f}x")
    print(f"simulation Jacobian, forward mode (10)     {t_clean_jac * 1e3:8.3f} ms   central differences "
          f"{2 * st.size * t_clean * 1e3:.3f} ms (ratio {2 * st.size * t_clean / t_clean_jac:.1f}x)")
    print(f"one likelihood evaluation (ukf_innovations){t_ukf * 1e3:8.3f} ms   {t_ukf / N * 1e9:6.0f} ns/sample")
    print(f"  the same through estimate (every P(k))   {t_est * 1e3:8.3f} ms   ratio {t_est / t_ukf:.2f}x")
    print(f"gradient + information, forward mode (13)  {t_tan * 1e3:8.3f} ms   central differences "
          f"{2 * z.size * t_ukf * 1e3:.1f} ms (ratio {2 * z.size * t_ukf / t_tan:.1f}x)")
    start = theta * (1.0 + 0.6 * np.random.default_rng(3).uniform(-1, 1, theta.shape))
    for label, most in (("brief", 40), ("refined", 400)):
        times, fits = {}, {}
        for jac in ("2-point", "forward"):
            def fit() -> None:
                fits[jac] = fit_records(st, [rec], start, [rest_start(st, start, u, rec.y, 0.0)],
                                        max_evaluations=most, jacobian=jac)[0]
            times[jac] = best_cpu(fit)
        f, d = fits["forward"], fits["2-point"]
        print(f"fit_records {label} ({most}), forward mode  CPU {times['forward'] * 1e3:6.1f} ms "
              f"({f.evaluations} evaluations, cost {f.cost:.6g})   2-point {times['2-point'] * 1e3:.1f} ms "
              f"({d.evaluations}, cost {d.cost:.6g}; ratio {times['2-point'] / times['forward']:.1f}x)")
    return identify_line(u, traj.y[:, 0], base.dt)


def identify_line(u: np.ndarray, y: np.ndarray, dt: float) -> int:
    """One identify with its defaults, timed: wall and CPU time, starts, filter runs and
    the -log L reached (printed with the module the package came from)."""
    import scipy.signal  # noqa: F401  (imported by the starts on first use: not identify's time)

    t0, c0 = time.perf_counter(), time.process_time()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = identify(u, y, (2, 2), dt=dt)
    # the CPU time too: on a machine shared with other jobs the wall time grows with
    # their load, the CPU time of this one-thread process much less
    print(f"identify (defaults, {res.starts} starts)             {time.perf_counter() - t0:8.1f} s   "
          f"CPU {time.process_time() - c0:.2f} s   {res.evaluations} filter runs (a forward-mode run counts as one)"
          f"   -log L {res.nll:.2f}   ({sandlash.__file__})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
