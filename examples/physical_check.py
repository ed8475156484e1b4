"""The physical check of issue 11 (item 8): what ``sandlash identify`` and ``sandlash
track`` recover from records of the physically simulated axis (examples/physical_axis.py,
docs/physical-axis.md), which is not a sandwich system by construction: continuous-time
motor and load dynamics, a play switching inside the sample, a coloured disturbance,
quantised encoders.

For each case and seed the script writes, into a temporary folder, an identification
record (random steps, 5000 samples by default), a validation record (another seed, at
rest, the same encoder zeros) and a wear record (the play growing linearly from its
default 2 delta to ``--wear-factor`` times it, starting where the identification record
starts), reads them back with ``sandlash.io.read_record``, runs ``sandlash.identify.identify``
(orders 2,2, its defaults; ``outputs=(1, 1)`` with the motor encoder) and then
``sandlash track MODEL --data wear.csv`` through the command line on the identified
model's system file (the file ``sandlash identify`` writes, with the identification's
output offsets as ``[output] offset``). It prints one row per case: whether identify
returned or refused (and why), the play referred to the input (play_u and its standard
error) of the returned fit, or of the best fit when it refused, against the physical
one; the validation fit (the model simulated from rest on the validation record, which
starts at rest, each output's offset the mean residual); the identification's time;
and the tracked play at the end of the wear record in units of u (as play_u is
defined) against the true one. A refused fit is still tracked with, to show what the
tracker makes of it; a user's ``sandlash identify`` writes no file then.

Cases: ``rest-load`` (at rest, the load encoder alone, zero encoder offsets),
``motion-load`` (in motion, encoder offsets 1.7 and -0.4), ``rest-both`` and
``motion-both`` (the same with the motor encoder too: ``--outputs 1,1``).

    python examples/physical_check.py                       # every case, seed 0
    python examples/physical_check.py --cases rest-load,motion-load --seeds 0-2
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import importlib.util
import io as _io
import os
import sys
import tempfile
import time
import warnings

import numpy as np

from sandlash import io as sio
from sandlash import simulate
from sandlash.cli import main as sandlash_main
from sandlash.identify import IdentificationError, fit_ratio, identify

_HERE = os.path.dirname(os.path.abspath(__file__))
_spec = importlib.util.spec_from_file_location("physical_axis", os.path.join(_HERE, "physical_axis.py"))
assert _spec is not None and _spec.loader is not None
axis = importlib.util.module_from_spec(_spec)
sys.modules["physical_axis"] = axis
_spec.loader.exec_module(axis)

CASES = {
    "rest-load": dict(start="rest", outputs=(0, 1), offsets=(0.0, 0.0)),
    "motion-load": dict(start="motion", outputs=(0, 1), offsets=(1.7, -0.4)),
    "rest-both": dict(start="rest", outputs=(1, 1), offsets=(0.0, 0.0)),
    "motion-both": dict(start="motion", outputs=(1, 1), offsets=(1.7, -0.4)),
}


def _run(argv: list[str]) -> tuple[int, str, str, float]:
    out, err = _io.StringIO(), _io.StringIO()
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = sandlash_main(argv)
        except SystemExit as exc:  # argparse's usage errors
            rc = int(exc.code or 0)
    return rc, out.getvalue(), err.getvalue(), time.perf_counter() - t0


def _seeds(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(s) for s in text.split(",")]


def one(case: str, seed: int, samples: int, wear_factor: float, folder: str) -> dict:
    spec = CASES[case]
    params = axis.DEFAULT
    preroll = axis.motion_preroll(params) if spec["start"] == "motion" else None
    u_id = axis.make_input("random-steps", samples, seed=seed)
    u_val = axis.make_input("random-steps", samples, seed=seed + 1000)
    u_wear = axis.make_input("random-steps", samples, seed=seed + 2000)
    rec = axis.simulate_axis(u_id, params, seed=seed, offsets=spec["offsets"], preroll=preroll)
    # the validation record starts at rest (its offset is then the mean residual)
    val = axis.simulate_axis(u_val, params, seed=seed + 1000, offsets=spec["offsets"])
    delta = axis.wear_law(samples, params.delta, wear_factor - 1.0)
    wear = axis.simulate_axis(u_wear, params, seed=seed + 2000, offsets=spec["offsets"], preroll=preroll, delta=delta)
    paths = {k: os.path.join(folder, f"{case}-{seed}-{k}.csv") for k in ("ident", "val", "wear")}
    for k, r in (("ident", rec), ("val", val), ("wear", wear)):
        axis.write_record(paths[k], r, outputs=spec["outputs"])
    data = sio.read_record(paths["ident"])
    dt = float(data.t[1] - data.t[0])
    p = sum(spec["outputs"])
    y = data.y if p > 1 else data.y[:, 0]
    row: dict = dict(case=case, seed=seed, play_true=float(rec.play_u[0]), wear_true=float(wear.play_u[-1]))
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            extra = {} if spec["outputs"] == (0, 1) else {"outputs": spec["outputs"]}
            result = identify(data.u, y, (2, 2), dt=dt, source=paths["ident"], **extra)
            row["verdict"] = "returned"
        except IdentificationError as exc:
            if exc.result is None:
                row["verdict"] = f"refused, no fit: {exc}"
                row["seconds"] = time.perf_counter() - t0
                return row
            result = exc.result
            row["verdict"] = f"refused ({exc.kind}): {str(exc).split(': ', 1)[-1]}"
    row["seconds"] = time.perf_counter() - t0
    row["play_u"], row["play_u_std"] = float(result.play_u), float(result.play_u_std)
    # validation: the model simulated from rest on the validation record, each output's
    # offset the mean residual
    vdata = sio.read_record(paths["val"])
    system = result.system
    traj = simulate(system, vdata.u, w=np.zeros((vdata.u.shape[0], system.n)), r=np.zeros((vdata.u.shape[0], p)))
    fits = []
    for j in range(p):
        yj = vdata.y[:, j]
        sim = traj.y_clean[:, j]
        fits.append(fit_ratio(yj - np.nanmean(yj - sim), sim))
    row["fit_val"] = fits
    # track the growing play with the identified model (refused or not); the wear
    # record keeps the identification record's start and encoder zeros, so the
    # identification's offsets apply
    offsets = [float(c) for c in np.atleast_1d(result.initial[0].offset)]
    text = sio.identification_to_toml(result, name=f"{case}-{seed}")
    if "[output]" not in text:
        text += "\n[output]\noffset = [" + ", ".join(repr(v) for v in offsets) + "]\n"
    model = os.path.join(folder, f"{case}-{seed}.toml")
    sio.write_text(model, text)
    track_csv = os.path.join(folder, f"{case}-{seed}-track.csv")
    rc_t, _, err_t, _ = _run(["track", model, "--data", paths["wear"], "--out", track_csv])
    if rc_t != 0:
        row["track_why"] = (err_t.strip().splitlines() or ["(no message)"])[-1]
        return row
    with open(track_csv, newline="") as fh:
        last = list(csv.DictReader(fh))[-1]
    g1 = float((system.l1.C @ np.linalg.solve(np.eye(system.n1) - system.l1.A, system.l1.B.reshape(-1, 1)))[0, 0])
    m2 = float(system.backlash.m2)
    d1, d2 = float(last["d1"]), float(last["d2"])
    row["wear_play_u"] = 2.0 * (d1 + m2 * d2) / ((1.0 + m2) * g1)
    row["wear_play_u_std"] = float(last["gap_std"]) / abs(g1)
    return row


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", default=",".join(CASES), help="comma-separated, from " + ", ".join(CASES))
    ap.add_argument("--seeds", default="0", help="e.g. 0, 0-2 or 0,3")
    ap.add_argument("--samples", type=int, default=5000)
    ap.add_argument("--wear-factor", type=float, default=2.0, help="the play at the wear record's end, times its start")
    args = ap.parse_args(argv)
    cases = args.cases.split(",")
    for c in cases:
        if c not in CASES:
            ap.error(f"--cases: unknown case {c!r}, expected some of {', '.join(CASES)}")
    print("| case | seed | identify | play_u (best fit) | physical | error | validation fit | identify time | "
          "tracked play_u at the end | physical |")
    print("|---|---:|---|---:|---:|---:|---:|---:|---:|---:|")
    with tempfile.TemporaryDirectory() as folder:
        for case in cases:
            for seed in _seeds(args.seeds):
                r = one(case, seed, args.samples, args.wear_factor, folder)
                if "play_u" not in r:
                    print(f"| {case} | {seed} | {r['verdict']} | | {r['play_true']:.4f} | | | {r['seconds']:.0f} s "
                          f"| | {r['wear_true']:.4f} |", flush=True)
                    continue
                err = (r["play_u"] - r["play_true"]) / r["play_true"]
                tracked = (f"{r['wear_play_u']:.4f} +/- {r['wear_play_u_std']:.4f}" if "wear_play_u" in r
                           else f"track failed: {r.get('track_why', '')}")
                fit = ", ".join(f"{v:.4f}" for v in r["fit_val"])
                print(f"| {case} | {seed} | {r['verdict']} | {r['play_u']:.4f} +/- {r['play_u_std']:.4f} | "
                      f"{r['play_true']:.4f} | "
                      f"{100 * err:+.1f} % | {fit} | {r['seconds']:.0f} s | {tracked} | {r['wear_true']:.4f} |",
                      flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
