"""Figures of the paper reproduction (all matplotlib use of sandlash lives here).

matplotlib is imported lazily, inside the functions, and only its object-oriented API
with the Agg canvas is used: no pyplot, no GUI backend, no global state, so it is safe
headless and from threads. Every figure is saved as a PNG (dpi 120) atomically, through
:func:`sandlash.io.atomic_write`.
"""

from __future__ import annotations

import math
import textwrap
from pathlib import Path
from typing import Mapping, Optional, Sequence

import numpy as np

__all__ = ["DPI", "save_figure", "states_figure", "errors_figure", "mse_figure", "input_output_figure",
           "backlash_figure", "paper_sim_figures", "paper_xaxis_figures", "plot_estimate",
           "efficiency_figure", "cost_accuracy_figure", "identification_figure"]

DPI = 120
# Colours of the PNG palette: ample for line plots with a handful of colours plus antialiasing.
PALETTE_COLORS = 96
COLORS = {"clean": "black", "actual": "tab:gray", "mkf": "tab:red", "skf": "tab:green", "kf": "tab:blue"}
LONG_NAMES = {"mkf": "MKF (paper, eq. 14 as printed)", "skf": "SKF (switched model, update every step)",
              "kf": "conventional KF"}
SHORT_NAMES = {"mkf": "MKF", "skf": "SKF", "kf": "KF"}


def _new_figure(nrows: int, ncols: int, figsize, **kw):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=DPI)
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
    return fig, axes


def _title(fig, title: str, width: int = 120) -> int:
    """Sets the (wrapped) figure title; returns its number of lines."""
    text = textwrap.fill(title, width)
    fig.suptitle(text, fontsize=11, y=0.99, va="top")
    return text.count("\n") + 1


def _layout(fig, title_lines: int, bottom: float = 0.12, left: float = 0.08, hspace: float = 0.32,
            wspace: float = 0.22) -> None:
    h = fig.get_figheight()
    top = 1.0 - (0.45 + 0.2 * title_lines) / h
    fig.subplots_adjust(left=left, right=0.985, top=top, bottom=bottom, hspace=hspace, wspace=wspace)


def _write_png(fig, fh) -> None:
    try:
        from PIL import Image
    except ImportError:  # pragma: no cover - matplotlib depends on pillow
        fig.savefig(fh, dpi=DPI, format="png")
        return
    fig.set_dpi(DPI)
    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba())
    # a small palette keeps line plots of noisy signals near 100 kB instead of 300
    img = Image.fromarray(rgba[..., :3]).quantize(colors=PALETTE_COLORS, method=Image.Quantize.MEDIANCUT)
    img.save(fh, format="png")


def save_figure(fig, path) -> Path:
    """Saves ``fig`` as a PNG at :data:`DPI` (a palette PNG of PALETTE_COLORS colours) atomically
    (:func:`sandlash.io.atomic_write`); the figure is cleared afterwards, so nothing of it
    stays in memory."""
    from .io import atomic_write

    try:
        with atomic_write(path, "wb") as fh:
            _write_png(fig, fh)
        return Path(path)
    finally:
        fig.clear()


def _grid(n: int) -> tuple[int, int]:
    ncols = 1 if n == 1 else 2
    return math.ceil(n / ncols), ncols


def _state_axes(n: int, figsize=(11, 7)):
    nrows, ncols = _grid(n)
    fig, axes = _new_figure(nrows, ncols, figsize, sharex=True)
    flat = axes.ravel()
    for ax in flat[n:]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("time t = k·T (s)")
    return fig, flat[:n]


def _label(name: str, units: Optional[Mapping[str, str]]) -> str:
    if units and name in units:
        return f"{name} ({units[name]})"
    return name


def states_figure(path, t: np.ndarray, series: Sequence[dict], state_names: Sequence[str], title: str,
                  units: Optional[Mapping[str, str]] = None) -> Path:
    """One subplot per state; ``series`` are dicts with ``x`` ((N, n) array), ``label``
    and optional matplotlib line keywords (``color``, ``ls``, ``lw``, ``alpha``)."""
    n = len(state_names)
    fig, axes = _state_axes(n)
    for j, ax in enumerate(axes):
        for s in series:
            kw = {k: v for k, v in s.items() if k not in ("x", "label")}
            kw.setdefault("lw", 1.0)
            ax.plot(t, s["x"][:, j], label=s["label"], **kw)
        ax.set_ylabel(_label(state_names[j], units))
        ax.set_title(state_names[j], fontsize=10)
        ax.grid(True, alpha=0.3)
        ax.set_xlim(t[0], t[-1])
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=max(1, len(series)), fontsize=9)
    _layout(fig, _title(fig, title))
    return save_figure(fig, path)


def errors_figure(path, t: np.ndarray, x_hat: np.ndarray, x_clean: np.ndarray, x_actual: np.ndarray,
                  state_names: Sequence[str], title: str, units: Optional[Mapping[str, str]] = None,
                  skip: int = 1) -> Path:
    """Estimate minus clean state and estimate minus actual state, per state, from
    k = ``skip`` on (k = 0 is the prior)."""
    n = len(state_names)
    fig, axes = _state_axes(n)
    tt = t[skip:]
    e_act = (x_hat - x_actual)[skip:]
    e_cln = (x_hat - x_clean)[skip:]
    for j, ax in enumerate(axes):
        ax.plot(tt, e_act[:, j], color="tab:orange", lw=0.7, alpha=0.75, label="estimate − actual (noisy) state")
        ax.plot(tt, e_cln[:, j], color="indigo", lw=1.0, label="estimate − clean (noise-free) state")
        ax.axhline(0.0, color="black", lw=0.6)
        ra = float(np.sqrt(np.mean(e_act[:, j] ** 2)))
        rc = float(np.sqrt(np.mean(e_cln[:, j] ** 2)))
        ax.set_title(f"{state_names[j]}: RMSE vs actual {ra:.4g}, vs clean {rc:.4g}", fontsize=10)
        ax.set_ylabel(f"error in {_label(state_names[j], units)}")
        ax.grid(True, alpha=0.3)
        ax.set_xlim(tt[0], tt[-1])
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=2, fontsize=9)
    _layout(fig, _title(fig, title))
    return save_figure(fig, path)


def mse_figure(path, t: np.ndarray, mse: np.ndarray, methods: Sequence[str], state_names: Sequence[str],
               title: str, units: Optional[Mapping[str, str]] = None, skip: int = 1,
               floor: float = 1e-10) -> Path:
    """MSE over time ``mse`` ((methods, N, n)), one subplot per state, log y axis from
    k = ``skip`` on. The y axis of a subplot is cut at ``floor`` times its largest value
    (an estimate that coincides with the reference to rounding would otherwise stretch
    it to 1e-30 or to -inf); the subplot says so when values fall below the cut."""
    n = len(state_names)
    fig, axes = _state_axes(n)
    tt = t[skip:]
    for j, ax in enumerate(axes):
        data = mse[:, skip:, j]
        for i, m in enumerate(methods):
            ax.semilogy(tt, data[i], color=COLORS.get(m), lw=0.9, label=LONG_NAMES.get(m, m))
        top = float(np.max(data)) if data.size else 0.0
        title_j = _label(state_names[j], units)
        if top > 0:
            cut = top * floor
            lowest = float(np.min(data))
            ax.set_ylim(max(cut, float(np.min(data[data > 0])) / 2), top * 2)
            if lowest < cut:
                below = [SHORT_NAMES.get(m, m) for i, m in enumerate(methods) if np.min(data[i]) < cut]
                title_j += f"  [axis cut at {cut:.0e}; {', '.join(below)} below it at times]"
        ax.set_ylabel(f"MSE of {state_names[j]}")
        ax.set_title(title_j, fontsize=10)
        ax.grid(True, which="both", alpha=0.25)
        ax.set_xlim(tt[0], tt[-1])
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(methods), fontsize=9)
    _layout(fig, _title(fig, title))
    return save_figure(fig, path)


def input_output_figure(path, t: np.ndarray, u: np.ndarray, y: np.ndarray, title: str,
                        y_clean: Optional[np.ndarray] = None, u_label: str = "u (V)",
                        y_label: str = "y (mm/s)") -> Path:
    """Two panels: the input u(t) and the measured output y(t)."""
    fig, axes = _new_figure(2, 1, (11, 6), sharex=True)
    a0, a1 = axes[:, 0]
    a0.plot(t, u, color="tab:blue", lw=0.9, label="input u")
    a0.set_ylabel(u_label)
    a0.set_title("input: motor voltage", fontsize=10)
    a1.plot(t, y[:, 0] if y.ndim == 2 else y, color="tab:red", lw=0.8, label="measured output y (noisy)")
    if y_clean is not None:
        a1.plot(t, y_clean[:, 0] if y_clean.ndim == 2 else y_clean, color="black", lw=0.6, ls="--",
                label="output of the clean system")
    a1.set_ylabel(y_label)
    a1.set_title("output: table speed", fontsize=10)
    a1.set_xlabel("time t = k·T (s)")
    for ax in (a0, a1):
        ax.grid(True, alpha=0.3)
        ax.set_xlim(t[0], t[-1])
        ax.legend(loc="upper right", fontsize=9)
    _layout(fig, _title(fig, title))
    return save_figure(fig, path)


def backlash_figure(path, o_hat: np.ndarray, v_hat: np.ndarray, o: np.ndarray, v: np.ndarray, backlash,
                    title: str, o_label: str = "backlash input o") -> Path:
    """Left: the MKF's estimated backlash v̂ against ô; right: the true v against o of
    the simulated system. Start points circled; the backlash's rising and falling lines
    dotted."""
    fig, axes = _new_figure(1, 2, (11, 5), sharex=True, sharey=True)
    lo = float(min(np.min(o_hat), np.min(o)))
    hi = float(max(np.max(o_hat), np.max(o)))
    grid = np.linspace(lo, hi, 2)
    for ax, (oo, vv, name, color) in zip(axes[0], ((o_hat, v_hat, "MKF estimate: v̂ against ô = C1 x̂1", "tab:red"),
                                                  (o, v, "simulated system: v against o", "black"))):
        ax.plot(grid, backlash.m1 * (grid - backlash.d1), color="tab:gray", ls=":", lw=1.0,
                label="rising line v = m1 (o − d1)")
        ax.plot(grid, backlash.m2 * (grid + backlash.d2), color="tab:gray", ls="--", lw=1.0,
                label="falling line v = m2 (o + d2)")
        ax.plot(oo, vv, color=color, lw=0.6, alpha=0.8, label=name.split(":")[0])
        ax.plot([oo[0]], [vv[0]], "o", ms=12, mfc="none", mec="tab:blue", mew=1.8, label="start (k = 0)")
        ax.set_title(name, fontsize=10)
        ax.set_xlabel(o_label)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", fontsize=8)
    axes[0, 0].set_ylabel("backlash output v")
    _layout(fig, _title(fig, title))
    return save_figure(fig, path)


def _estimate_series(traj, est, method: str) -> list[dict]:
    return [
        {"x": traj.x, "label": "actual (noisy) state", "color": COLORS["actual"], "lw": 0.7, "alpha": 0.45},
        {"x": traj.x_clean, "label": "clean (noise-free) state", "color": COLORS["clean"], "lw": 1.1},
        {"x": est.x, "label": f"{SHORT_NAMES[method]} estimate", "color": COLORS[method], "lw": 1.1, "ls": "--"},
    ]


def _method_pair(out: Path, prefix_est: str, prefix_err: str, t, traj, ests, method, names, units, where,
                 seed) -> list[Path]:
    est = ests[method]
    frac = float(np.mean(est.updated[1:]))
    extra = f"; measurement update at {100 * frac:.1f}% of the steps" if method == "mkf" else ""
    p1 = states_figure(out / prefix_est, t, _estimate_series(traj, est, method), names,
                       f"{where}: {LONG_NAMES[method]} estimates (dashed) over the clean states (solid), "
                       f"noise seed {seed}{extra}", units)
    p2 = errors_figure(out / prefix_err, t, est.x, traj.x_clean, traj.x, names,
                       f"{where}: {LONG_NAMES[method]} estimation errors, noise seed {seed}", units)
    return [p1, p2]


def paper_sim_figures(sc, traj, ests, mc, out, seed: int) -> list[Path]:
    """The analogues of the paper's Figs. 3-9 for the paper-sim scenario."""
    from .reproduce import FIGURES, state_names

    out = Path(out)
    names = state_names(sc.system)
    t = traj.t
    where = "paper-sim"
    paths = [
        states_figure(out / "fig03_clean_states.png", t,
                      [{"x": traj.x_clean, "label": "clean (noise-free) state", "color": COLORS["clean"]}], names,
                      f"{where} (cf. paper Fig. 3): states of the noise-free system, u(k) = 5 sin(0.05 k)"),
        states_figure(out / "fig04_actual_states.png", t,
                      [{"x": traj.x, "label": "actual (noisy) state", "color": "tab:brown", "lw": 0.8}], names,
                      f"{where} (cf. paper Fig. 4): states of the noisy system, Q = 0.005 I, R = 0.0002, "
                      f"noise seed {seed}"),
    ]
    paths += _method_pair(out, "fig05_mkf_estimates.png", "fig06_mkf_errors.png", t, traj, ests, "mkf", names,
                          None, f"{where} (cf. Figs. 5-6)", seed)
    paths += _method_pair(out, "fig07_kf_estimates.png", "fig08_kf_errors.png", t, traj, ests, "kf", names,
                          None, f"{where} (cf. Figs. 7-8)", seed)
    paths += _method_pair(out, "figs_skf_estimates.png", "figs_skf_errors.png", t, traj, ests, "skf", names,
                          None, f"{where} (our added method)", seed)
    paths += _mse_pair(out, "fig09_mse.png", "figs_mse_clean.png", mc, names, None, f"{where} (cf. Fig. 9)")
    assert [p.name for p in paths] == list(FIGURES["paper-sim"])
    return paths


def _mse_pair(out: Path, name_actual: str, name_clean: str, mc, names, units, where) -> list[Path]:
    t = np.arange(mc.steps) * mc.dt
    seeds = f"SeedSequence({mc.seed}).spawn({mc.runs})"
    return [
        mse_figure(out / name_actual, t, mc.mse_time_actual, mc.methods, names,
                   f"{where}: MSE over time against the actual (noisy) state, mean over {mc.runs} Monte Carlo "
                   f"runs ({seeds})", units),
        mse_figure(out / name_clean, t, mc.mse_time_clean, mc.methods, names,
                   f"{where}: MSE over time against the clean (noise-free) state, mean over {mc.runs} Monte "
                   f"Carlo runs ({seeds})", units),
    ]


XAXIS_UNITS = {"x1_1": "motor angle, rad", "x1_2": "no physical meaning", "x2_1": "table speed, mm/s",
               "x2_2": "no physical meaning"}


def paper_xaxis_figures(sc, traj, ests, mc, out, seed: int) -> list[Path]:
    """The analogues of the paper's Figs. 10-15 for the paper-xaxis scenario, on
    simulated data (the stage's measured records are not public)."""
    from .reproduce import FIGURES, state_names

    out = Path(out)
    names = state_names(sc.system)
    t = traj.t
    units = XAXIS_UNITS if sc.system.n1 == 2 and sc.system.n2 == 2 else None
    where = "paper-xaxis, simulated data (the stage's measured records are not public)"
    paths = [
        input_output_figure(out / "fig10_input_output.png", t, traj.u, traj.y,
                            f"{where} (cf. Fig. 10): input and output, noise seed {seed}", y_clean=traj.y_clean),
    ]
    paths += _method_pair(out, "fig11_mkf_estimates.png", "fig12_mkf_errors.png", t, traj, ests, "mkf", names,
                          units, f"{where} (cf. Figs. 11-12)", seed)
    paths += _method_pair(out, "fig13_kf_estimates.png", "fig14_kf_errors.png", t, traj, ests, "kf", names,
                          units, f"{where} (cf. Figs. 13-14)", seed)
    mkf = ests["mkf"]
    o_hat = mkf.x[:, : sc.system.n1] @ sc.system.l1.C[0]
    paths.append(backlash_figure(out / "fig15_backlash_characteristic.png", o_hat, mkf.v, traj.o, traj.v,
                                 sc.system.backlash,
                                 f"{where} (cf. Fig. 15): backlash characteristic, noise seed {seed}",
                                 o_label="backlash input o = C1 x1 = x1_1, motor angle (rad)"))
    paths += _method_pair(out, "figs_skf_estimates.png", "figs_skf_errors.png", t, traj, ests, "skf", names,
                          units, f"{where} (our added method)", seed)
    paths += _mse_pair(out, "figs_mse.png", "figs_mse_clean.png", mc, names, units, where)
    assert [p.name for p in paths] == list(FIGURES["paper-xaxis"])
    return paths


def plot_estimate(path, t: np.ndarray, est, system, truth: Optional[np.ndarray] = None,
                  clean: Optional[np.ndarray] = None, title: str = "") -> Path:
    """The estimates of one run (what ``sandlash estimate --plot`` draws): one panel per
    state with the estimate and its ±2 standard deviation band, and the actual and
    clean states when the record holds them."""
    names = [f"x1_{i + 1}" for i in range(system.n1)] + [f"x2_{i + 1}" for i in range(system.n2)]
    fig, axes = _state_axes(len(names))
    sd = est.std
    color = COLORS.get(est.method, "tab:purple")
    for j, ax in enumerate(axes):
        if clean is not None:
            ax.plot(t, clean[:, j], color=COLORS["clean"], lw=1.0, label="clean state")
        if truth is not None:
            ax.plot(t, truth[:, j], color=COLORS["actual"], lw=0.8, alpha=0.7, label="actual state")
        ax.plot(t, est.x[:, j], color=color, lw=1.0, ls="--", label=f"{est.method} estimate")
        lo, hi = est.x[1:, j] - 2 * sd[1:, j], est.x[1:, j] + 2 * sd[1:, j]
        ax.fill_between(t[1:], lo, hi, color=color, alpha=0.15, lw=0, label="±2 std")
        ax.set_title(names[j], fontsize=10)
        ax.grid(True, alpha=0.3)
        ax.set_xlim(t[0], t[-1])
        # the prior at k = 0 may be far wider than the rest: scale the axis to the data
        finite = np.concatenate([a[1:, j] for a in (est.x, truth, clean) if a is not None])
        span = float(np.ptp(finite)) or 1.0
        ax.set_ylim(float(finite.min()) - 0.15 * span, float(finite.max()) + 0.15 * span)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=9)
    _layout(fig, _title(fig, title or f"{est.method} estimates"))
    return save_figure(fig, path)


def efficiency_figure(path, result, title: str = "") -> Path:
    """Grouped bars: the efficiency (reference RMSE / method RMSE) of every method on
    every state, with the line at 1.0 (as good as the reference)."""
    eff = result.efficiency()
    labels, names = result.labels, result.state_names
    fig, axes = _new_figure(1, 1, (11, 5))
    ax = axes[0][0]
    width = 0.8 / len(labels)
    xs = np.arange(len(names))
    for m, label in enumerate(labels):
        ax.bar(xs + (m - (len(labels) - 1) / 2) * width, eff[m], width, label=label,
               color=COLORS.get(label, None))
    ax.axhline(1.0, color="black", lw=0.8)
    ax.set_xticks(xs, names)
    ax.set_ylabel("efficiency = RMSE(reference) / RMSE(method)")
    ax.set_ylim(0, max(1.1, float(np.nanmax(eff)) * 1.05))
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=9, ncol=min(len(labels), 6), loc="lower center", bbox_to_anchor=(0.5, 1.0))
    _layout(fig, _title(fig, title or f"{result.scenario_name}: efficiency against {result.reference}, "
                                      f"{result.runs} runs"), bottom=0.1)
    fig.subplots_adjust(top=0.8)
    return save_figure(fig, path)


def cost_accuracy_figure(path, result, title: str = "") -> Path:
    """Each method as a point: time per step (log scale) against its worst efficiency
    over the states."""
    eff = result.efficiency()
    ns = result.ns_per_step
    fig, axes = _new_figure(1, 1, (8, 5.5))
    ax = axes[0][0]
    for m, label in enumerate(result.labels):
        worst = float(np.min(eff[m]))
        ax.scatter([ns[m]], [worst], s=40, color=COLORS.get(label.split(":")[0], None))
        ax.annotate(label, (ns[m], worst), textcoords="offset points", xytext=(5, 4), fontsize=9)
    ax.set_xscale("log")
    ax.set_xlabel("time per step (ns, whole estimate() call / N)")
    ax.set_ylabel("worst efficiency over the states")
    ax.axhline(1.0, color="black", lw=0.8)
    ax.grid(True, which="both", alpha=0.3)
    _layout(fig, _title(fig, title or f"{result.scenario_name}: accuracy against cost, {result.runs} runs"),
            bottom=0.12, left=0.12)
    return save_figure(fig, path)


def identification_figure(path, records: Sequence[dict], backlash, title: str, window: int = 500) -> Path:
    """The fit of an identified model: for each record (dicts with ``name``, ``t``,
    ``y`` the measured output, ``y_sim`` the model's noise-free simulation, ``fit``)
    the first ``window`` samples of both; and the identified backlash, v against o of
    the model's simulation on the last record, with its rising and falling lines."""
    rows = len(records)
    fig = None
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 3.0 * rows + 0.6), dpi=DPI)
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(rows, 3)
    for i, rec in enumerate(records):
        ax = fig.add_subplot(grid[i, :2])
        n = min(window, rec["t"].shape[0])
        t = rec["t"][:n]
        ax.plot(t, rec["y"][:n], color="tab:gray", lw=1.0, label="measured y")
        ax.plot(t, rec["y_sim"][:n], color="tab:red", lw=0.9, ls="--", label="identified model, simulated")
        ax.set_title(f"{rec['name']}: simulation fit {rec['fit']:.4f} (first {n} samples shown)", fontsize=10)
        ax.set_ylabel("y")
        ax.grid(True, alpha=0.3)
        ax.set_xlim(t[0], t[-1])
        ax.legend(loc="upper right", fontsize=8)
        if i == rows - 1:
            ax.set_xlabel("time t = k·T (s)")
    ax = fig.add_subplot(grid[:, 2])
    o, v = records[-1]["o"], records[-1]["v"]
    lo, hi = float(np.min(o)), float(np.max(o))
    line = np.linspace(lo, hi, 2)
    ax.plot(line, line - backlash.d1, color="tab:gray", ls=":", lw=1.0, label=f"rising: v = o − {backlash.d1:.4g}")
    ax.plot(line, backlash.m2 * (line + backlash.d2), color="tab:gray", ls="--", lw=1.0,
            label=f"falling: v = {backlash.m2:.4g} (o + {backlash.d2:.4g})")
    ax.plot(o, v, color="tab:red", lw=0.6, alpha=0.8, label="model: v against o")
    ax.set_title("identified backlash (m1 = 1)", fontsize=10)
    ax.set_xlabel("backlash input o")
    ax.set_ylabel("backlash output v")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    _layout(fig, _title(fig, title), bottom=0.08, hspace=0.45, wspace=0.35)
    return save_figure(fig, path)
