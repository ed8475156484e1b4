"""Figures (all matplotlib use of sandlash lives here).

Every public function draws one figure from what it is given and returns it, a
:class:`matplotlib.figure.Figure`; none of them writes a file. Given ``ax`` (figures of
one panel) or ``axes`` (figures of several panels), a function draws into those axes of
the caller's figure instead and returns that figure (``ax.figure``): the panels, their
titles, labels and legends are drawn, the figure-level title, legend and spacing are
then the caller's. Saving is a separate step, :func:`save_figure`, the one place a
figure becomes a PNG (written atomically by :func:`sandlash.io.write_png`).

Which figures the paper reproduction draws, with which titles and file names, is
decided in :mod:`sandlash.reproduce`; this module only draws what it is given.

matplotlib is imported lazily, inside the functions, and only its object-oriented API
with the Agg canvas is used: no pyplot, no GUI backend, no global state, so it is safe
headless and from threads.

>>> fig = efficiency_figure(result)                    # doctest: +SKIP
>>> save_figure(fig, "efficiency.png")                 # doctest: +SKIP
"""

from __future__ import annotations

import math
import textwrap
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, Optional, Sequence, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .io import PathLike, png_bytes, write_png

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from .estimators import Estimate
    from .model import Backlash, SandwichSystem
    from .track import Track

    # the caller's panels: one Axes, a sequence (or a grid) of them, or matplotlib's array of them
    AxesLike = Union[Axes, Sequence[Axes], Sequence[Sequence[Axes]], NDArray[np.object_]]

__all__ = ["DPI", "save_figure", "states_figure", "errors_figure", "mse_figure", "input_output_figure",
           "backlash_figure", "estimate_figure", "efficiency_figure", "cost_accuracy_figure",
           "identification_figure", "track_figure", "method_colors", "figure_png", "fleet_play_figure",
           "fleet_gap_figure"]

DPI = 120
# Colours of the PNG palette: ample for line plots with a handful of colours plus antialiasing.
PALETTE_COLORS = 96
# One hue per method name, kept across every figure (the paper's figures use the first
# three), and the lines that are not estimates. Several particle counts of one method in
# one figure get shades of its hue (method_colors).
COLORS = {"clean": "black", "actual": "tab:gray", "mkf": "tab:red", "skf": "tab:green", "kf": "tab:blue",
          "ukf": "tab:orange", "pf": "tab:purple", "rbpf": "tab:cyan"}
LONG_NAMES = {"mkf": "MKF (paper, eq. 14 as printed)", "skf": "SKF (switched model, update every step)",
              "kf": "conventional KF"}
SHORT_NAMES = {"mkf": "MKF", "skf": "SKF", "kf": "KF"}
TIME_LABEL = "time t = k·T (s)"


def _new_figure(nrows: int, ncols: int, figsize, **kw):
    fig = _figure(figsize)
    axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
    return fig, axes


def _figure(figsize):
    """A figure of our own on an Agg canvas, spaced by matplotlib's constrained layout
    (the titles, labels, tick labels and legends fit inside it, whatever their length)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _given_axes(axes: AxesLike, count: int, name: str = "axes") -> list:
    """The caller's axes as a flat list of ``count`` Axes."""
    flat = list(np.ravel(np.asarray(axes, dtype=object)))
    if len(flat) != count:
        raise ValueError(f"{name} must hold {count} Axes (one per panel), got {len(flat)}")
    for a in flat:
        if not hasattr(a, "plot") or getattr(a, "figure", None) is None:
            raise ValueError(f"{name} must hold matplotlib Axes, got {type(a).__name__}")
    return flat


def _finish(fig, title: str, width: int = 120) -> None:
    """Sets the (wrapped) figure title of a figure of our own and draws it until its
    tick labels are apart.

    Each draw runs the constrained layout, which sees the tick labels of the axes'
    sizes of the draw before: the draw that saves the figure is at least the layout's
    second pass (a single pass can leave a y label a few pixels off the figure when it
    changed the ticks). A linear axis whose tick labels overlap (long labels on a
    narrow panel) gets fewer ticks.
    """
    from matplotlib.ticker import MaxNLocator

    fig.suptitle(textwrap.fill(title, width), fontsize=11)
    for _ in range(4):
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        crowded = [(axis, count) for ax in fig.axes if ax.get_visible() for axis in (ax.xaxis, ax.yaxis)
                   for count in [_crowded(axis, renderer)] if count]
        if not crowded:
            return
        for axis, count in crowded:
            axis.set_major_locator(MaxNLocator(nbins=max(1, count - 2), steps=[1, 2, 2.5, 5, 10]))


def _crowded(axis, renderer) -> int:
    """The number of tick labels a linear axis shows when two of them are closer than
    half a character (they overlap, or read as one number), else 0."""
    if axis.get_scale() != "linear":
        return 0
    lo, hi = sorted(axis.get_view_interval())
    slack = 1e-9 * (hi - lo)
    labels = [label for tick in axis.get_major_ticks() if lo - slack <= tick.get_loc() <= hi + slack
              for label in (tick.label1, tick.label2) if label.get_visible() and label.get_text().strip()]
    if not labels:
        return 0
    pad = 0.25 * renderer.points_to_pixels(labels[0].get_fontsize())  # a quarter on each side
    boxes = [label.get_window_extent(renderer).padded(pad) for label in labels]
    close = any(a.overlaps(b) for i, a in enumerate(boxes) for b in boxes[i + 1:])
    return len(boxes) if close else 0


def _figure_legend(fig, own: bool, axes: list, ncol: int) -> None:
    """The legend shared by the panels: below them, outside the axes, in a figure of our
    own; in the first panel in the caller's figure."""
    if own:
        handles, labels = [], []
        for ax in axes:
            for h, label in zip(*ax.get_legend_handles_labels()):
                if label not in labels:
                    handles.append(h)
                    labels.append(label)
        fig.legend(handles, labels, loc="outside lower center", ncol=ncol, fontsize=9)
    else:
        axes[0].legend(fontsize=8)


def _render(fig, dpi: int) -> NDArray[np.uint8]:
    """The figure drawn by the Agg renderer: an (H, W, 4) uint8 RGBA array."""
    root = getattr(fig, "figure", None) or fig
    root.set_dpi(dpi)
    canvas = root.canvas
    if hasattr(canvas, "buffer_rgba"):
        canvas.draw()
        return np.asarray(canvas.buffer_rgba())
    # a figure made without a canvas (matplotlib.figure.Figure()): draw it on an Agg
    # canvas, then give it back its own
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    agg = FigureCanvasAgg(root)
    try:
        agg.draw()
        return np.array(agg.buffer_rgba())
    finally:
        root.set_canvas(canvas)


def save_figure(fig: "Figure", path: PathLike, *, dpi: int = DPI, clear: bool = False) -> Path:
    """Saves a figure as a PNG, atomically.

    The figure is drawn with the Agg renderer at ``dpi`` and written as a palette PNG
    of :data:`PALETTE_COLORS` colours (a small palette keeps line plots of noisy
    signals near 100 kB instead of 300) through :func:`sandlash.io.write_png`: either
    the whole file is in place, or an existing one is left untouched.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        What one of the functions of this module returned, or any figure (for a
        subfigure, its whole figure is saved).
    path : str or os.PathLike
        The PNG file to write; its folder must exist.
    dpi : int, default DPI
        Resolution; the figure's own dpi is set to it.
    clear : bool, default False
        Clear the figure afterwards (also when saving fails), so that nothing of it
        stays in memory.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    try:
        rgba = _render(fig, dpi)
        return write_png(path, rgba[..., :3], colors=PALETTE_COLORS)
    finally:
        if clear:
            fig.clear()


def figure_png(fig: "Figure", *, dpi: int = DPI, clear: bool = False) -> bytes:
    """A figure as the bytes of a PNG file, in memory (what :func:`save_figure` writes),
    for pages that embed their figures.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    dpi : int, default DPI
        Resolution.
    clear : bool, default False
        Clear the figure afterwards.

    Returns
    -------
    bytes
        A palette PNG of :data:`PALETTE_COLORS` colours.
    """
    try:
        rgba = _render(fig, dpi)
        return png_bytes(rgba[..., :3], colors=PALETTE_COLORS)
    finally:
        if clear:
            fig.clear()


def _grid(n: int) -> tuple[int, int]:
    ncols = 1 if n == 1 else 2
    return math.ceil(n / ncols), ncols


def _state_axes(n: int, axes: Optional[AxesLike] = None, figsize=(11, 7)):
    """(figure, n axes, whether the figure is ours): one panel per state, on a grid of
    our own or on the caller's ``axes``."""
    if axes is not None:
        flat = _given_axes(axes, n)
        for ax in flat:
            ax.set_xlabel(TIME_LABEL)
        return flat[0].figure, flat, False
    nrows, ncols = _grid(n)
    fig, grid = _new_figure(nrows, ncols, figsize, sharex=True)
    flat = grid.ravel()
    for ax in flat[n:]:
        ax.set_visible(False)
    for ax in grid[-1]:
        ax.set_xlabel(TIME_LABEL)
    return fig, list(flat[:n]), True


def _label(name: str, units: Optional[Mapping[str, str]]) -> str:
    if units and name in units:
        return f"{name} ({units[name]})"
    return name


def states_figure(t: NDArray[np.float64], series: Sequence[dict], state_names: Sequence[str], title: str,
                  units: Optional[Mapping[str, str]] = None, *, axes: Optional[AxesLike] = None) -> "Figure":
    """Trajectories of the states, one panel per state.

    Parameters
    ----------
    t : (N,) array
        The time axis.
    series : sequence of dict
        The lines to draw in every panel: ``x`` ((N, n) array), ``label`` and optional
        matplotlib line keywords (``color``, ``ls``, ``lw``, ``alpha``).
    state_names : sequence of str
        The n states (``system.state_names``), one panel each.
    title : str
        The figure title (when the figure is ours).
    units : mapping of str to str, optional
        Units by state name, written into the y labels.
    axes : sequence of n matplotlib Axes, optional
        Draw into these instead of a new figure.

    Returns
    -------
    matplotlib.figure.Figure
        A new figure of one panel per state (a grid of two columns when n > 1) with a legend
        below, or, given ``axes``, the figure they belong to.
    """
    n = len(state_names)
    fig, panels, own = _state_axes(n, axes)
    for j, ax in enumerate(panels):
        for s in series:
            kw = {k: v for k, v in s.items() if k not in ("x", "label")}
            kw.setdefault("lw", 1.0)
            ax.plot(t, s["x"][:, j], label=s["label"], **kw)
        ax.set_ylabel(_label(state_names[j], units))
        ax.set_title(state_names[j], fontsize=10)
        ax.grid(True, alpha=0.3)
        ax.set_xlim(t[0], t[-1])
    _figure_legend(fig, own, panels, ncol=max(1, len(series)))
    if own:
        _finish(fig, title)
    return fig


def errors_figure(t: NDArray[np.float64], x_hat: NDArray[np.float64], x_clean: NDArray[np.float64],
                  x_actual: NDArray[np.float64], state_names: Sequence[str], title: str,
                  units: Optional[Mapping[str, str]] = None, skip: int = 1, *,
                  axes: Optional[AxesLike] = None) -> "Figure":
    """Estimation errors, one panel per state: estimate minus clean state and estimate
    minus actual state, from k = ``skip`` on (k = 0 is the prior), with their RMSE in
    the panel titles.

    Parameters
    ----------
    t : (N,) array
        The time axis.
    x_hat : (N, n) array
        The estimates.
    x_clean : (N, n) array
        The clean (noise-free) states.
    x_actual : (N, n) array
        The actual (noisy) states.
    state_names : sequence of str
        The n states, one panel each.
    title : str
        The figure title (when the figure is ours).
    units : mapping of str to str, optional
        Units by state name, written into the y labels.
    skip : int, default 1
        Leading steps left out.
    axes : sequence of n matplotlib Axes, optional
        Draw into these instead of a new figure.

    Returns
    -------
    matplotlib.figure.Figure
        A new figure of one panel per state, or, given ``axes``, the figure they belong
        to.
    """
    n = len(state_names)
    fig, panels, own = _state_axes(n, axes)
    tt = t[skip:]
    e_act = (x_hat - x_actual)[skip:]
    e_cln = (x_hat - x_clean)[skip:]
    for j, ax in enumerate(panels):
        ax.plot(tt, e_act[:, j], color="tab:orange", lw=0.7, alpha=0.75, label="estimate − actual (noisy) state")
        ax.plot(tt, e_cln[:, j], color="indigo", lw=1.0, label="estimate − clean (noise-free) state")
        ax.axhline(0.0, color="black", lw=0.6)
        ra = float(np.sqrt(np.mean(e_act[:, j] ** 2)))
        rc = float(np.sqrt(np.mean(e_cln[:, j] ** 2)))
        ax.set_title(f"{state_names[j]}: RMSE vs actual {ra:.4g}, vs clean {rc:.4g}", fontsize=10)
        ax.set_ylabel(f"error in {_label(state_names[j], units)}")
        ax.grid(True, alpha=0.3)
        ax.set_xlim(tt[0], tt[-1])
    _figure_legend(fig, own, panels, ncol=2)
    if own:
        _finish(fig, title)
    return fig


def mse_figure(t: NDArray[np.float64], mse: NDArray[np.float64], methods: Sequence[str],
               state_names: Sequence[str], title: str, units: Optional[Mapping[str, str]] = None, skip: int = 1,
               floor: float = 1e-10, *, axes: Optional[AxesLike] = None) -> "Figure":
    """The MSE over time, one panel per state, log y axis, from k = ``skip`` on.

    The y axis of a panel is cut at ``floor`` times its largest value (an estimate that
    coincides with the reference to rounding would otherwise stretch it to 1e-30 or to
    -inf); the panel's title says so when values fall below the cut.

    Parameters
    ----------
    t : (N,) array
        The time axis.
    mse : (methods, N, n) array
        The MSE of each method at each step, per state.
    methods : sequence of str
        The methods, in the order of the first axis of ``mse``.
    state_names : sequence of str
        The n states, one panel each.
    title : str
        The figure title (when the figure is ours).
    units : mapping of str to str, optional
        Units by state name, written into the panel titles.
    skip : int, default 1
        Leading steps left out.
    floor : float, default 1e-10
        Where the y axis is cut, relative to the panel's largest value.
    axes : sequence of n matplotlib Axes, optional
        Draw into these instead of a new figure.

    Returns
    -------
    matplotlib.figure.Figure
        A new figure of one panel per state, or, given ``axes``, the figure they belong
        to.
    """
    n = len(state_names)
    fig, panels, own = _state_axes(n, axes)
    tt = t[skip:]
    for j, ax in enumerate(panels):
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
                title_j += f"\n[axis cut at {cut:.0e}; {', '.join(below)} below it at times]"
        ax.set_ylabel(f"MSE of {state_names[j]}")
        ax.set_title(title_j, fontsize=10)
        ax.grid(True, which="both", alpha=0.25)
        ax.set_xlim(tt[0], tt[-1])
    _figure_legend(fig, own, panels, ncol=len(methods))
    if own:
        _finish(fig, title)
    return fig


def input_output_figure(t: NDArray[np.float64], u: NDArray[np.float64], y: NDArray[np.float64], title: str,
                        y_clean: Optional[NDArray[np.float64]] = None, u_label: str = "u (V)",
                        y_label: str = "y (mm/s)", *, axes: Optional[AxesLike] = None) -> "Figure":
    """Two panels: the input u(t) and the measured output y(t) (its first component).

    Parameters
    ----------
    t : (N,) array
        The time axis.
    u : (N,) array
        The input.
    y : (N,) or (N, p) array
        The measured output.
    title : str
        The figure title (when the figure is ours).
    y_clean : (N,) or (N, p) array, optional
        The output of the clean system, drawn dashed.
    u_label : str, default "u (V)"
        The y label of the input panel.
    y_label : str, default "y (mm/s)"
        The y label of the output panel.
    axes : sequence of 2 matplotlib Axes, optional
        Draw into these (input, output) instead of a new figure.

    Returns
    -------
    matplotlib.figure.Figure
        A new figure of two panels (input above, output below), or, given ``axes``,
        the figure they belong to.
    """
    if axes is None:
        fig, grid = _new_figure(2, 1, (11, 6), sharex=True)
        a0, a1 = grid[:, 0]
    else:
        a0, a1 = _given_axes(axes, 2)
        fig = a0.figure
    a0.plot(t, u, color="tab:blue", lw=0.9, label="input u")
    a0.set_ylabel(u_label)
    a0.set_title("input: motor voltage", fontsize=10)
    a1.plot(t, y[:, 0] if y.ndim == 2 else y, color="tab:red", lw=0.8, label="measured output y (noisy)")
    if y_clean is not None:
        a1.plot(t, y_clean[:, 0] if y_clean.ndim == 2 else y_clean, color="black", lw=0.6, ls="--",
                label="output of the clean system")
    a1.set_ylabel(y_label)
    a1.set_title("output: table speed", fontsize=10)
    a1.set_xlabel(TIME_LABEL)
    for ax in (a0, a1):
        ax.grid(True, alpha=0.3)
        ax.set_xlim(t[0], t[-1])
    if axes is None:
        # one legend for both panels, below them: the signals fill their panels' width
        _figure_legend(fig, True, [a0, a1], ncol=3)
        _finish(fig, title)
    else:
        for ax in (a0, a1):
            ax.legend(fontsize=8)
    return fig


def backlash_figure(o_hat: NDArray[np.float64], v_hat: NDArray[np.float64], o: NDArray[np.float64],
                    v: NDArray[np.float64], backlash: Backlash, title: str, o_label: str = "backlash input o",
                    v_label: str = "backlash output v", *, axes: Optional[AxesLike] = None) -> "Figure":
    """The backlash characteristic, two panels: left the estimated v̂ against ô, right
    the true v against o of the simulated system; start points circled, the
    backlash's rising and falling lines dotted.

    Parameters
    ----------
    o_hat, v_hat : (N,) arrays
        The estimated backlash input and output.
    o, v : (N,) arrays
        The true backlash input and output.
    backlash : Backlash
        Its rising and falling lines are drawn.
    title : str
        The figure title (when the figure is ours).
    o_label : str, default "backlash input o"
        The x label.
    v_label : str, default "backlash output v"
        The y label (of the left panel; the panels share their y axis).
    axes : sequence of 2 matplotlib Axes, optional
        Draw into these (estimate, truth) instead of a new figure.

    Returns
    -------
    matplotlib.figure.Figure
        A new figure of two panels side by side (estimate, truth), or, given ``axes``,
        the figure they belong to.
    """
    if axes is None:
        fig, grid = _new_figure(1, 2, (11, 5), sharex=True, sharey=True)
        panels = list(grid[0])
    else:
        panels = _given_axes(axes, 2)
        fig = panels[0].figure
    lo = float(min(np.min(o_hat), np.min(o)))
    hi = float(max(np.max(o_hat), np.max(o)))
    line = np.linspace(lo, hi, 2)
    for ax, (oo, vv, name, color) in zip(panels, ((o_hat, v_hat, "MKF estimate: v̂ against ô = C1 x̂1", "tab:red"),
                                                 (o, v, "simulated system: v against o", "black"))):
        ax.plot(line, backlash.m1 * (line - backlash.d1), color="tab:gray", ls=":", lw=1.0,
                label="rising line v = m1 (o − d1)")
        ax.plot(line, backlash.m2 * (line + backlash.d2), color="tab:gray", ls="--", lw=1.0,
                label="falling line v = m2 (o + d2)")
        ax.plot(oo, vv, color=color, lw=0.6, alpha=0.8, label=name.split(":")[0])
        ax.plot([oo[0]], [vv[0]], "o", ms=12, mfc="none", mec="tab:blue", mew=1.8, label="start (k = 0)")
        ax.set_title(name, fontsize=10)
        ax.set_xlabel(o_label)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", fontsize=8)
    panels[0].set_ylabel(v_label)
    if axes is None:
        _finish(fig, title)
    return fig


def estimate_figure(t: NDArray[np.float64], est: Estimate, system: SandwichSystem,
                    truth: Optional[NDArray[np.float64]] = None, clean: Optional[NDArray[np.float64]] = None,
                    title: str = "", *, axes: Optional[AxesLike] = None) -> "Figure":
    """The estimates of one run (what ``sandlash estimate --plot`` draws): one panel per
    state with the estimate and its ±2 standard deviation band, and the actual and
    clean states when the record holds them.

    Parameters
    ----------
    t : (N,) array
        The time axis.
    est : Estimate
        The filter's result.
    system : SandwichSystem
        The model the filter used (for the state names).
    truth : (N, n) array, optional
        The actual states.
    clean : (N, n) array, optional
        The clean states.
    title : str, optional
        The figure title (when the figure is ours); default "METHOD estimates".
    axes : sequence of n matplotlib Axes, optional
        Draw into these instead of a new figure.

    Returns
    -------
    matplotlib.figure.Figure
        A new figure of one panel per state, or, given ``axes``, the figure they belong
        to.
    """
    names = system.state_names
    fig, panels, own = _state_axes(len(names), axes)
    sd = est.std
    color = COLORS.get(est.method, "tab:purple")
    for j, ax in enumerate(panels):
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
    ncol = len(panels[0].get_legend_handles_labels()[1])
    _figure_legend(fig, own, panels, ncol=ncol)
    if own:
        _finish(fig, title or f"{est.method} estimates")
    return fig


def _single_axes(ax: Optional[Axes], figsize):
    """(figure, axes, whether the figure is ours)."""
    if ax is None:
        fig, grid = _new_figure(1, 1, figsize)
        return fig, grid[0][0], True
    ax = _given_axes(ax, 1, "ax")[0]
    return ax.figure, ax, False


# Hues for method names COLORS does not know (a CompareResult built by hand), in order.
_SPARE_COLORS = ("tab:brown", "tab:pink", "tab:olive", "gold", "navy", "lime")


def _particles(label: str) -> int:
    count = label.partition(":")[2]
    return int(count) if count.isdigit() else 0


def method_colors(labels: Sequence[str]) -> dict[str, tuple[float, float, float]]:
    """The colour of each method in a figure of several: its method name's hue from
    :data:`COLORS` (mkf red, skf green, kf blue, ukf orange, pf purple, rbpf cyan),
    whatever else the figure shows; several particle counts of one method get shades of
    its hue, lighter for fewer particles, so that each label has its own colour.

    Parameters
    ----------
    labels : sequence of str
        Method labels as compare writes them (``"mkf"``, ``"pf:1000"``); the method
        name is the part before the colon.

    Returns
    -------
    dict of str to (r, g, b) tuple
        The colour of each label, components in [0, 1].
    """
    from matplotlib.colors import to_rgb

    groups: dict[str, list[str]] = {}
    for label in labels:
        groups.setdefault(label.partition(":")[0], []).append(label)
    spare = iter(c for c in _SPARE_COLORS)
    colors = {}
    for name, members in groups.items():
        base = np.array(to_rgb(COLORS[name] if name in COLORS else next(spare, "tab:gray")))
        members = sorted(members, key=_particles)
        k = len(members)
        for i, label in enumerate(members):
            # from half-way to white (fewest particles) to 40 % darker (most)
            f = 0.0 if k == 1 else 0.5 - 0.9 * i / (k - 1)
            c = base + f * (1.0 - base) if f >= 0 else base * (1.0 + f)
            colors[label] = (float(c[0]), float(c[1]), float(c[2]))
    return colors


def _renderer(fig):
    """The Agg renderer of the figure, drawn (its layout done); None for a figure
    without an Agg canvas."""
    root = getattr(fig, "figure", None) or fig
    get = getattr(root.canvas, "get_renderer", None)
    if get is None:
        return None
    root.canvas.draw()
    return get()


def _place_labels(ax, texts: list) -> None:
    """Moves each point's label (annotations in offset points) to the first of four
    places around its point (above right, below right, above left, below left) where it
    overlaps no label placed before it and stays inside the axes."""
    renderer = _renderer(ax.figure)
    if renderer is None or not texts:
        return
    frame = ax.get_window_extent(renderer)
    places = (((5, 4), "left", "bottom"), ((5, -4), "left", "top"),
              ((-5, 4), "right", "bottom"), ((-5, -4), "right", "top"))
    placed: list = []
    for text in texts:
        for offset, ha, va in places + (places[0],):
            text.xyann = offset
            text.set_ha(ha)
            text.set_va(va)
            box = text.get_window_extent(renderer)
            inside = frame.x0 <= box.x0 and box.x1 <= frame.x1 and frame.y0 <= box.y0 and box.y1 <= frame.y1
            if inside and not any(box.overlaps(other) for other in placed):
                break
        placed.append(text.get_window_extent(renderer))


def efficiency_figure(result, title: str = "", *, ax: Optional["Axes"] = None) -> "Figure":
    """Grouped bars: the efficiency (reference RMSE / method RMSE) of every method on
    every state, with the line at 1.0 (as good as the reference). Each method has its
    own colour (:func:`method_colors`).

    Parameters
    ----------
    result : CompareResult
        What :func:`sandlash.compare.compare` returned.
    title : str, optional
        The figure title (when the figure is ours); default names the scenario, the
        reference and the runs.
    ax : matplotlib Axes, optional
        Draw into it instead of a new figure.

    Returns
    -------
    matplotlib.figure.Figure
        A new figure of one panel, or, given ``ax``, the figure it belongs to.
    """
    eff = result.efficiency()
    labels, names = result.labels, result.state_names
    colors = method_colors(labels)
    fig, ax, own = _single_axes(ax, (11, 5))
    width = 0.8 / len(labels)
    xs = np.arange(len(names))
    for m, label in enumerate(labels):
        ax.bar(xs + (m - (len(labels) - 1) / 2) * width, eff[m], width, label=label, color=colors[label])
    ax.axhline(1.0, color="black", lw=0.8)
    ax.set_xticks(xs, names)
    ax.set_ylabel("efficiency = RMSE(reference) / RMSE(method)")
    ax.set_ylim(0, max(1.1, float(np.nanmax(eff)) * 1.05))
    ax.grid(True, axis="y", alpha=0.3)
    # above the bars, outside the axes
    ax.legend(fontsize=9, ncol=min(len(labels), 8), loc="lower center", bbox_to_anchor=(0.5, 1.0))
    if own:
        _finish(fig, title or f"{result.scenario_name}: efficiency against {result.reference}, {result.runs} runs")
    return fig


def cost_accuracy_figure(result, title: str = "", *, ax: Optional["Axes"] = None) -> "Figure":
    """Each method as a point: time per step (log scale) against its worst efficiency
    over the states, in the method's own colour (:func:`method_colors`) and labelled
    beside it.

    Parameters
    ----------
    result : CompareResult
        What :func:`sandlash.compare.compare` returned.
    title : str, optional
        The figure title (when the figure is ours); default names the scenario and the
        runs.
    ax : matplotlib Axes, optional
        Draw into it instead of a new figure.

    Returns
    -------
    matplotlib.figure.Figure
        A new figure of one panel, or, given ``ax``, the figure it belongs to.
    """
    eff = result.efficiency()
    ns = result.ns_per_step
    colors = method_colors(result.labels)
    fig, ax, own = _single_axes(ax, (8, 5.5))
    texts = []
    for m, label in enumerate(result.labels):
        worst = float(np.min(eff[m]))
        ax.scatter([ns[m]], [worst], s=40, color=colors[label], zorder=3)
        text = ax.annotate(label, (ns[m], worst), textcoords="offset points", xytext=(5, 4), fontsize=9)
        text.set_in_layout(False)  # placed inside the axes below
        texts.append(text)
    ax.set_xscale("log")
    ax.set_xlabel("time per step (ns, whole estimate() call / N)")
    ax.set_ylabel("worst efficiency over the states")
    ax.axhline(1.0, color="black", lw=0.8)
    ax.grid(True, which="both", alpha=0.3)
    # room for the labels of the outermost points
    ax.margins(x=0.12, y=0.1)
    if own:
        _finish(fig, title or f"{result.scenario_name}: accuracy against cost, {result.runs} runs")
    _place_labels(ax, texts)
    return fig


def identification_figure(records: Sequence[dict], backlash: Backlash, title: str, window: int = 500, *,
                          axes: Optional[AxesLike] = None) -> "Figure":
    """The fit of an identified model: for each record the first ``window`` samples of
    the measured output and of the model's simulation, and the identified backlash, v
    against o of the model's simulation on the last record, with its rising and
    falling lines.

    Parameters
    ----------
    records : sequence of dict
        One per record: ``name``, ``t`` (time), ``y`` (the measured output), ``y_sim``
        (the model's noise-free simulation), ``fit`` (its simulation fit), and ``o``,
        ``v`` (the model's backlash input and output; those of the last record are
        drawn).
    backlash : Backlash
        The identified backlash (m1 = 1).
    title : str
        The figure title (when the figure is ours).
    window : int, default 500
        Samples of each record drawn.
    axes : sequence of len(records) + 1 matplotlib Axes, optional
        Draw into these (one per record, then the backlash) instead of a new figure.

    Returns
    -------
    matplotlib.figure.Figure
        A new figure (one panel per record on the left, the backlash on the right), or,
        given ``axes``, the figure they belong to.
    """
    rows = len(records)
    if axes is None:
        fig: Any = _figure((12, 3.0 * rows + 0.8))
        grid = fig.add_gridspec(rows, 3)
        panels = [fig.add_subplot(grid[i, :2]) for i in range(rows)] + [fig.add_subplot(grid[:, 2])]
    else:
        panels = _given_axes(axes, rows + 1)
        fig = panels[0].figure
    for i, (ax, rec) in enumerate(zip(panels, records)):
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
            ax.set_xlabel(TIME_LABEL)
    ax = panels[-1]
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
    if axes is None:
        _finish(fig, title)
    return fig


def track_figure(result: Track, *, width: Optional[float] = None, alarm: Optional[int] = None,
                 truth: Optional[ArrayLike] = None, t: Optional[ArrayLike] = None, title: str = "",
                 ax: Optional["Axes"] = None) -> "Figure":
    """A tracked backlash over time: the gap estimate d1 + d2 with its ±2 std band, the
    alarm ``width`` as a horizontal line and the ``alarm`` step as a vertical one, and
    the true gap when given (with ``width``, its crossing is marked too).

    Parameters
    ----------
    result : Track
        What :func:`sandlash.track` returned.
    width : float, optional
        The alarm width of the gap.
    alarm : int, optional
        The step of the alarm (:func:`sandlash.first_alarm`).
    truth : (N,) array, optional
        The true gap.
    t : (N,) array, optional
        The time axis; default ``result.t``.
    title : str, optional
        The figure title (when the figure is ours); default "backlash gap over time".
    ax : matplotlib Axes, optional
        Draw into it instead of a new figure.

    Returns
    -------
    matplotlib.figure.Figure
        A new figure of one panel, or, given ``ax``, the figure it belongs to.
    """
    t = result.t if t is None else np.asarray(t, dtype=np.float64)
    if t.shape != result.gap.shape:
        raise ValueError(f"t has shape {t.shape}, expected {result.gap.shape} like the track")
    fig, ax, own = _single_axes(ax, (11, 4.8))
    lo, hi = result.gap - 2 * result.gap_std, result.gap + 2 * result.gap_std
    ax.fill_between(t, lo, hi, color="tab:purple", alpha=0.2, lw=0, label="±2 std")
    ax.plot(t, result.gap, color="tab:purple", lw=1.1, label="tracked gap d1 + d2")
    if truth is not None:
        ax.plot(t, np.asarray(truth, dtype=float), color=COLORS["clean"], lw=1.0, ls="--", label="true gap")
    if width is not None:
        ax.axhline(width, color="tab:red", lw=0.9, label=f"alarm width {width:g}")
    if truth is not None and width is not None:
        crossed = np.flatnonzero(np.asarray(truth, dtype=float) > width)
        if crossed.size:
            k = int(crossed[0])
            ax.axvline(t[k], color=COLORS["clean"], lw=0.8, ls="--",
                       label=f"true gap crosses the width at k = {k} (t = {t[k]:g} s)")
    if alarm is not None:
        ax.axvline(t[alarm], color="tab:red", lw=0.9, ls=":", label=f"alarm at k = {alarm} (t = {t[alarm]:g} s)")
    ax.set_xlim(t[0], t[-1])
    ax.set_xlabel(TIME_LABEL)
    ax.set_ylabel("gap d1 + d2 (units of o)")
    ax.grid(True, alpha=0.3)
    # the prior at k = 0 may be far wider than the rest: scale the axis to the band after it
    skip = min(len(t) - 1, max(1, len(t) // 50))
    vals = [lo[skip:], hi[skip:]] + ([np.asarray(truth, dtype=float)] if truth is not None else []) \
        + ([np.array([width])] if width is not None else [])
    finite = np.concatenate(vals)
    finite = finite[np.isfinite(finite)]
    if finite.size:
        span = float(np.ptp(finite)) or 1.0
        ax.set_ylim(float(finite.min()) - 0.1 * span, float(finite.max()) + 0.1 * span)
    ax.legend(fontsize=9, loc="upper left")
    if own:
        _finish(fig, title or "backlash gap over time")
    return fig


def fleet_play_figure(axes_names: Sequence[str], play: ArrayLike, std: ArrayLike, *, ylabel: str,
                      alarmed: Optional[Sequence[bool]] = None, width: Optional[float] = None,
                      title: str = "", ax: Optional["Axes"] = None) -> "Figure":
    """The play of every axis of a fleet with its ±2 std interval, one point per axis:
    alarmed axes in red, the alarm ``width`` as a horizontal line.

    Parameters
    ----------
    axes_names : sequence of str
        The axes, in the order drawn (left to right).
    play, std : (A,) arrays
        Each axis's play and its standard deviation (NaN where unknown: no interval).
    ylabel : str
        The play's name and unit.
    alarmed : sequence of bool, optional
        Which axes raised the alarm.
    width : float, optional
        The alarm width.
    title : str, optional
        The figure title (when the figure is ours).
    ax : matplotlib Axes, optional
        Draw into it instead of a new figure.

    Returns
    -------
    matplotlib.figure.Figure
        A new figure of one panel, or, given ``ax``, the figure it belongs to.
    """
    names = [str(a) for a in axes_names]
    value = np.asarray(play, dtype=np.float64).reshape(-1)
    sd = np.asarray(std, dtype=np.float64).reshape(-1)
    if value.shape != (len(names),) or sd.shape != (len(names),):
        raise ValueError(f"play and std must hold one value per axis ({len(names)}), got {value.shape} and {sd.shape}")
    flags = np.zeros(len(names), dtype=bool) if alarmed is None else np.asarray(alarmed, dtype=bool).reshape(-1)
    if flags.shape != (len(names),):
        raise ValueError(f"alarmed must hold one flag per axis ({len(names)}), got {flags.shape}")
    wide = max(6.0, min(16.0, 0.35 * len(names) + 2.5))
    fig, ax, own = _single_axes(ax, (wide, 4.2))
    x = np.arange(len(names))
    err = np.where(np.isfinite(sd), 2 * sd, 0.0)
    for mask, color, label in ((~flags, "tab:blue", "play ± 2 std"), (flags, "tab:red", "alarm: play ± 2 std")):
        if mask.any():
            ax.errorbar(x[mask], value[mask], yerr=err[mask], fmt="o", color=color, ms=4, capsize=3, lw=1,
                        label=label)
    if width is not None:
        ax.axhline(width, color="tab:red", lw=0.9, ls="--", label=f"alarm width {width:g}")
    every = max(1, math.ceil(len(names) / 60))  # at most 60 names under the axis (the tables have them all)
    ax.set_xticks(x[::every])
    ax.set_xticklabels(names[::every], rotation=60 if len(names) > 8 else 0,
                       ha="right" if len(names) > 8 else "center", fontsize=8 if len(names) > 20 else 9)
    ax.set_xlim(-0.6, len(names) - 0.4)
    ax.set_xlabel("axis")
    ax.set_ylabel(ylabel)
    ax.grid(True, axis="y", alpha=0.3)
    if len(names):
        ax.legend(fontsize=8, loc="best")
    if own:
        _finish(fig, title or "play of every axis")
    return fig


def fleet_gap_figure(series: Sequence[Mapping[str, Any]], *, width: Optional[float] = None, title: str = "",
                     columns: int = 3, axes: Optional[AxesLike] = None) -> "Figure":
    """The tracked gap of several axes over time, one small panel per axis: the gap with
    its ±2 std band, the alarm width and the alarm's step.

    Parameters
    ----------
    series : sequence of mapping
        One per axis: ``axis`` (its name), ``k`` (the steps), ``gap`` and ``gap_std``
        ((M,) arrays), and ``alarm_step`` (the first alarming step, or None).
    width : float, optional
        The alarm width.
    title : str, optional
        The figure title (when the figure is ours).
    columns : int, default 3
        Panels per row (when the figure is ours).
    axes : sequence of matplotlib Axes, optional
        One per series: draw into them instead of a new figure.

    Returns
    -------
    matplotlib.figure.Figure
        A new figure, or, given ``axes``, the figure they belong to.
    """
    if not series:
        raise ValueError("series must hold at least one axis")
    if axes is not None:
        flat = _given_axes(axes, len(series))
        fig, own = flat[0].figure, False
    else:
        ncols = max(1, min(int(columns), len(series)))
        nrows = math.ceil(len(series) / ncols)
        fig, grid = _new_figure(nrows, ncols, (3.8 * ncols, 2.5 * nrows + 0.6))
        flat, own = list(grid.ravel()), True
        for ax in flat[len(series):]:
            ax.set_visible(False)
    for ax, s in zip(flat, series):
        k = np.asarray(s["k"], dtype=np.float64)
        gap = np.asarray(s["gap"], dtype=np.float64)
        sd = np.asarray(s["gap_std"], dtype=np.float64)
        alarm = s.get("alarm_step")
        ax.fill_between(k, gap - 2 * sd, gap + 2 * sd, color="tab:purple", alpha=0.2, lw=0)
        ax.plot(k, gap, color="tab:purple", lw=1.0)
        if width is not None:
            ax.axhline(width, color="tab:red", lw=0.8, ls="--")
        if alarm is not None:
            ax.axvline(float(alarm), color="tab:red", lw=0.8, ls=":")
        # the prior at k = 0 may be far wider than the rest: scale to the band after it
        skip = min(len(k) - 1, max(1, len(k) // 50)) if len(k) > 1 else 0
        vals = np.concatenate([gap[skip:] - 2 * sd[skip:], gap[skip:] + 2 * sd[skip:]]
                              + ([np.array([width])] if width is not None else []))
        vals = vals[np.isfinite(vals)]
        if vals.size:
            span = float(np.ptp(vals)) or 1.0
            ax.set_ylim(float(vals.min()) - 0.1 * span, float(vals.max()) + 0.1 * span)
        ax.set_title(str(s["axis"]) + (" (alarm)" if alarm is not None else ""), fontsize=9,
                     color="tab:red" if alarm is not None else "black")
        ax.tick_params(labelsize=8)
        ax.grid(True, alpha=0.3)
        ax.set_xlabel("step k", fontsize=8)
        ax.set_ylabel("gap (units of o)", fontsize=8)
    if own:
        _finish(fig, title or "tracked gap d1 + d2 with ±2 std")
    return fig
