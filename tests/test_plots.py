"""The figures: every plot function returns its Figure, draws into the caller's axes
when given them, and writes nothing; save_figure writes the PNG."""

from __future__ import annotations

import numpy as np
import pytest

import sandlash
from sandlash import plots
from sandlash.compare import CompareResult

matplotlib_figure = pytest.importorskip("matplotlib.figure")
Figure = matplotlib_figure.Figure

N = 80


@pytest.fixture(scope="module")
def cases(paper_xaxis):
    """name -> (draw(**kw) -> Figure, the keyword for the caller's axes, number of panels)."""
    sc = paper_xaxis
    system = sc.system
    traj = sandlash.simulate(system, sc.u[:N], seed=0, x0=sc.x0)
    est = sandlash.estimate(system, traj.u, traj.y, "mkf", x0=sc.prior_x0, P0=sc.prior_P0)
    tr = sandlash.track(system, traj.u, traj.y, x0=sc.prior_x0, P0=sc.prior_P0)
    names, t = system.state_names, traj.t
    mse = np.stack([(est.x - traj.x) ** 2, (est.x - traj.x_clean) ** 2])
    o_hat = est.x[:, : system.n1] @ system.l1.C[0]
    rng = np.random.default_rng(1)
    cmp = CompareResult(scenario_name="toy", labels=("mkf", "skf", "pf:100"), reference="pf:100",
                        state_names=names, runs=2, seed=0, steps=N, rmse_actual=rng.uniform(0.5, 1, (2, 3, 4)),
                        rmse_clean=rng.uniform(0.1, 0.5, (2, 3, 4)), nees=rng.uniform(3, 5, (2, 3)),
                        nis=rng.uniform(0.5, 2, (2, 3)), seconds=rng.uniform(1e-4, 1e-2, (2, 3)))
    records = [dict(name="rec.csv", t=t, y=traj.y[:, 0], y_sim=traj.y_clean[:, 0], fit=0.97, o=traj.o, v=traj.v),
               dict(name="val.csv", t=t, y=traj.y[:, 0], y_sim=traj.y_clean[:, 0], fit=0.95, o=traj.o, v=traj.v)]
    series = [{"x": traj.x_clean, "label": "clean", "color": "black"}, {"x": est.x, "label": "mkf", "ls": "--"}]
    return {
        "states_figure": (lambda **kw: plots.states_figure(t, series, names, "states", **kw), "axes", 4),
        "errors_figure": (lambda **kw: plots.errors_figure(t, est.x, traj.x_clean, traj.x, names, "errors", **kw),
                          "axes", 4),
        "mse_figure": (lambda **kw: plots.mse_figure(t, mse, ("mkf", "kf"), names, "mse", **kw), "axes", 4),
        "input_output_figure": (lambda **kw: plots.input_output_figure(t, traj.u, traj.y, "u and y",
                                                                       y_clean=traj.y_clean, **kw), "axes", 2),
        "backlash_figure": (lambda **kw: plots.backlash_figure(o_hat, est.v, traj.o, traj.v, system.backlash,
                                                               "backlash", **kw), "axes", 2),
        "estimate_figure": (lambda **kw: plots.estimate_figure(t, est, system, truth=traj.x, clean=traj.x_clean,
                                                               **kw), "axes", 4),
        "efficiency_figure": (lambda **kw: plots.efficiency_figure(cmp, **kw), "ax", 1),
        "cost_accuracy_figure": (lambda **kw: plots.cost_accuracy_figure(cmp, **kw), "ax", 1),
        "identification_figure": (lambda **kw: plots.identification_figure(records, system.backlash, "fit",
                                                                           window=50, **kw), "axes", 3),
        "track_figure": (lambda **kw: plots.track_figure(tr, width=0.25, alarm=10, truth=np.full(N, 0.26), **kw),
                         "ax", 1),
        "fleet_play_figure": (lambda **kw: plots.fleet_play_figure(["a1", "a2", "a3"], [0.26, 0.31, np.nan],
                                                                   [0.01, 0.02, np.nan], ylabel="gap",
                                                                   alarmed=[False, True, False], width=0.3, **kw),
                              "ax", 1),
        "fleet_gap_figure": (lambda **kw: plots.fleet_gap_figure(
            [{"axis": "a1", "k": np.arange(N), "gap": tr.gap, "gap_std": tr.gap_std, "alarm_step": 10},
             {"axis": "a2", "k": np.arange(N), "gap": tr.gap, "gap_std": tr.gap_std, "alarm_step": None}],
            width=0.25, **kw), "axes", 2),
    }


PLOTS = sorted(name for name in plots.__all__ if name.endswith("_figure") and name not in ("save_figure",
                                                                                             "figure_png"))


def _drawn(ax) -> int:
    return len(ax.lines) + len(ax.patches) + len(ax.collections)


def _check_png(path, min_shape=(100, 100)):
    import matplotlib.image

    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    img = matplotlib.image.imread(path)
    assert img.shape[0] >= min_shape[0] and img.shape[1] >= min_shape[1]
    assert not [p for p in path.parent.iterdir() if p.name.startswith(".") or p.suffix == ".tmp"]


def test_every_plot_function_is_tested_here(cases):
    assert sorted(cases) == PLOTS


@pytest.mark.parametrize("name", PLOTS)
def test_returns_its_figure_and_writes_nothing(cases, name, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    draw, _, panels = cases[name]
    fig = draw()
    assert isinstance(fig, Figure)
    visible = [ax for ax in fig.axes if ax.get_visible()]
    assert len(visible) == panels and all(_drawn(ax) for ax in visible)
    assert fig.canvas.get_width_height()[0] >= 600  # an Agg canvas at DPI
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("name", PLOTS)
def test_draws_into_the_callers_axes(cases, name):
    draw, keyword, panels = cases[name]
    fig = Figure(figsize=(12, 8))
    grid = fig.subplots(2, panels, squeeze=False)
    mine, other = grid[0], grid[1]
    got = draw(**{keyword: mine[0] if keyword == "ax" else list(mine)})
    assert got is fig
    assert len(fig.axes) == 2 * panels  # no axes added
    assert all(_drawn(ax) for ax in mine)
    assert not any(_drawn(ax) for ax in other)  # the rest of the figure is left alone


def test_draws_into_a_subfigure(cases):
    draw, _, _ = cases["efficiency_figure"]
    fig = Figure(figsize=(12, 5))
    left, right = fig.subfigures(1, 2)
    got = draw(ax=right.subplots())
    assert got is right and _drawn(right.axes[0]) and not left.axes


def test_the_callers_axes_must_match_the_panels(cases):
    draw, _, _ = cases["states_figure"]
    axes = Figure().subplots(1, 3)
    with pytest.raises(ValueError, match="axes must hold 4 Axes"):
        draw(axes=axes)
    with pytest.raises(ValueError, match="matplotlib Axes"):
        draw(axes=[1, 2, 3, 4])


@pytest.mark.parametrize("name", PLOTS)
def test_save_figure_writes_a_png(cases, name, tmp_path):
    draw, _, _ = cases[name]
    path = tmp_path / f"{name}.png"
    fig = draw()
    assert plots.save_figure(fig, path) == path
    _check_png(path, (300, 500))
    assert fig.axes  # kept unless asked to clear


def test_figure_png_is_the_file_save_figure_writes(cases, tmp_path):
    draw, _, _ = cases["fleet_play_figure"]
    fig = draw()
    data = plots.figure_png(fig)
    plots.save_figure(fig, tmp_path / "f.png")
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data == (tmp_path / "f.png").read_bytes()
    plots.figure_png(fig, clear=True)
    assert not fig.axes


def test_save_figure_repeats_clears_and_takes_any_figure(cases, tmp_path):
    draw, _, _ = cases["track_figure"]
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    plots.save_figure(draw(), a)
    fig = draw()
    plots.save_figure(fig, b, clear=True)
    assert a.read_bytes() == b.read_bytes()  # the same figure saved the same way: the same bytes
    assert not fig.axes
    # a figure of the caller's, made without a canvas, and a subfigure (its whole figure is saved)
    user = Figure(figsize=(6, 4))
    canvas = user.canvas
    sub = user.subfigures(1, 2)[1]
    draw(ax=sub.subplots())
    c = tmp_path / "c.png"
    plots.save_figure(sub, c)
    _check_png(c, (400, 600))
    assert user.canvas is canvas
    # a failure leaves no file behind
    with pytest.raises(OSError):
        plots.save_figure(draw(), tmp_path / "nowhere" / "d.png")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.png", "b.png", "c.png"]


def test_track_figure_checks_its_time_axis(cases, paper_xaxis):
    draw, _, _ = cases["track_figure"]
    with pytest.raises(ValueError, match="t has shape"):
        draw(t=np.arange(N - 1.0))


def test_matplotlib_is_imported_lazily_and_pyplot_never(tmp_path):
    import subprocess
    import sys

    code = ("import sys\n"
            "import sandlash.cli, sandlash.compare, sandlash.plots, sandlash.reproduce\n"
            "assert 'matplotlib' not in sys.modules and 'PIL' not in sys.modules, 'imported eagerly'\n"
            "from sandlash import plots, scenarios, simulate\n"
            "sc = scenarios.paper_sim()\n"
            "tr = simulate(sc.system, sc.u[:50], seed=0)\n"
            "fig = plots.input_output_figure(tr.t, tr.u, tr.y, 'u, y')\n"
            f"plots.save_figure(fig, {str(tmp_path / 'f.png')!r})\n"
            "assert 'matplotlib.pyplot' not in sys.modules, 'pyplot imported'\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "f.png").read_bytes()[:4] == b"\x89PNG"


# --- figures that read at a glance: nothing clipped, nothing overlapping, one colour per method

def _texts(fig):
    """The text artists a drawn figure shows (tick labels only where the axis draws them,
    inside its view) and the renderer."""
    from matplotlib.text import Text

    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    ticks, shown = set(), []
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            for tick in axis.get_major_ticks() + axis.get_minor_ticks():
                ticks.update((id(tick.label1), id(tick.label2)))
            if ax.get_visible():
                shown += [label for _, label in _tick_labels(axis, renderer)]
    texts = [t for t in fig.findobj(Text) if id(t) not in ticks and t.get_visible() and t.get_text().strip()
             and (t.axes is None or t.axes.get_visible())]
    return texts + shown, renderer


def _tick_labels(axis, renderer):
    """(text, Text) of the major tick labels an axis draws (those inside its view)."""
    lo, hi = sorted(axis.get_view_interval())
    boxes = []
    for tick in axis.get_major_ticks():
        if not (lo - 1e-12 * abs(hi - lo) <= tick.get_loc() <= hi + 1e-12 * abs(hi - lo)):
            continue
        for label in (tick.label1, tick.label2):
            if label.get_visible() and label.get_text().strip():
                boxes.append((label.get_text(), label))
    return boxes


def assert_nothing_clipped(fig, what=""):
    """Every text of the figure lies inside it (1 px of rounding allowed)."""
    texts, renderer = _texts(fig)
    box = fig.bbox
    assert texts
    for t in texts:
        e = t.get_window_extent(renderer)
        assert (e.x0 >= box.x0 - 1 and e.y0 >= box.y0 - 1 and e.x1 <= box.x1 + 1 and e.y1 <= box.y1 + 1), \
            f"{what}: text {t.get_text()!r} at {e.bounds} leaves the figure {box.bounds}"


def assert_texts_apart(fig, what=""):
    """No two texts of the figure overlap (the texts inside one legend are the legend's
    to arrange; tick labels are in the check)."""
    texts, renderer = _texts(fig)
    in_legend = {id(t) for legend in fig.legends + [ax.get_legend() for ax in fig.axes if ax.get_legend()]
                 for t in legend.findobj(lambda a: True)}
    boxes = [(t.get_text(), t.get_window_extent(renderer)) for t in texts if id(t) not in in_legend]
    for i, (a, ea) in enumerate(boxes):
        for b, eb in boxes[i + 1:]:
            assert not ea.overlaps(eb), f"{what}: texts {a!r} and {b!r} overlap"


# Tick labels closer than this (pixels at DPI 120, about a third of a character of
# their 10-point font) read as one number.
TICK_GAP = 5


def assert_tick_labels_apart(fig, what=""):
    """On every axis of every panel, no two tick labels closer than TICK_GAP."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    for ax in fig.axes:
        if not ax.get_visible():
            continue
        for axis in (ax.xaxis, ax.yaxis):
            boxes = [(text, label.get_window_extent(renderer).padded(TICK_GAP / 2))
                     for text, label in _tick_labels(axis, renderer)]
            for i, (a, ea) in enumerate(boxes):
                for b, eb in boxes[i + 1:]:
                    assert not ea.overlaps(eb), f"{what}: tick labels {a!r} and {b!r} closer than {TICK_GAP} px"


@pytest.mark.parametrize("name", PLOTS)
def test_no_label_is_clipped_and_no_tick_labels_overlap(cases, name):
    draw, _, _ = cases[name]
    fig = draw()
    assert_nothing_clipped(fig, name)
    assert_tick_labels_apart(fig, name)
    assert_texts_apart(fig, name)


def _record(t, y, o, name="axis07@2026-12-01.csv"):
    return dict(name=name, t=t, y=y, y_sim=y * 0.99, fit=0.9731, o=o, v=o - 0.1)


@pytest.mark.parametrize("rows", [1, 3])
@pytest.mark.parametrize("t0, dt, o_scale, o_offset, y_scale", [
    (0.0, 0.02, 1.0, -0.37, 20.0),         # the paper's stage
    (0.0, 0.02, 0.9, 0.0, 20.0),           # as docs/figures/identification: -0.75 .. 0.75 on the narrow panel
    (36_000.0, 0.001, 1e-4, 0.0, 1e-3),    # ten hours into a 1 kHz log, a play of 1e-4 rad
    (0.0, 0.01, 2_500.0, 1e4, 12_345.0),   # motor angles in thousands of rad
    (0.0, 0.001, 3e-5, 1.23e-3, 1.0),      # long tick labels (0.00120) on the narrow backlash panel
    (0.0, 1.0, 0.123456, 0.0, 1e-7),       # y in 1e-7: an offset text above each panel
])
def test_identification_figure_tick_labels_apart_at_any_scale(rows, t0, dt, o_scale, o_offset, y_scale):
    n = 600
    k = np.arange(n)
    t = t0 + dt * k
    o = o_scale * np.sin(2 * np.pi * k / 300) + o_offset
    y = y_scale * np.cos(2 * np.pi * k / 170) + 3.3 * y_scale
    records = [_record(t, y, o, name=f"axis{i:02d}@2026-12-0{i + 1}.parquet") for i in range(rows)]
    b = sandlash.Backlash(m1=1.0, m2=0.9895, d1=0.1119 * o_scale, d2=0.1486 * o_scale)
    fig = plots.identification_figure(records, b, "identified from many records: orders 2,2, criterion prediction")
    assert_nothing_clipped(fig, "identification_figure")
    assert_tick_labels_apart(fig, "identification_figure")
    assert_texts_apart(fig, "identification_figure")


ALL_METHODS = ("mkf", "skf", "kf", "ukf", "pf:1000", "pf:20000", "rbpf:100", "rbpf:200", "rbpf", "pf:50")


def _compare_result(labels, ns_per_step=None, seed=3):
    rng = np.random.default_rng(seed)
    m = len(labels)
    seconds = np.full((2, m), 1e-3) if ns_per_step is None else np.tile(np.asarray(ns_per_step) * N / 1e9, (2, 1))
    return CompareResult(scenario_name="toy", labels=tuple(labels), reference=labels[-1],
                         state_names=("x1_1", "x1_2", "x2_1", "x2_2"), runs=2, seed=0, steps=N,
                         rmse_actual=rng.uniform(0.5, 1, (2, m, 4)), rmse_clean=rng.uniform(0.1, 0.5, (2, m, 4)),
                         nees=rng.uniform(3, 5, (2, m)), nis=rng.uniform(0.5, 2, (2, m)), seconds=seconds)


def _drawn_colours(fig, kind):
    """label -> the set of RGB colours its artists are drawn in."""
    from matplotlib.colors import to_rgb

    ax = fig.axes[0]
    got: dict = {}
    if kind == "bars":
        for container in ax.containers:
            got[container.get_label()] = {tuple(np.round(to_rgb(p.get_facecolor()), 6)) for p in container.patches}
    else:
        labels = [t.get_text() for t in ax.texts]
        points = [c for c in ax.collections if len(c.get_offsets()) == 1]
        assert len(points) == len(labels)
        for label, c in zip(labels, points):
            got[label] = {tuple(np.round(to_rgb(f), 6)) for f in c.get_facecolors()}
    return got


# Two colours closer than this (Euclidean distance of RGB in [0, 1]) are taken as the
# same at a glance; tab:blue and tab:cyan, the closest pair of base hues, are 0.33 apart.
MIN_COLOUR_DISTANCE = 0.12


@pytest.mark.parametrize("figure, kind", [(plots.efficiency_figure, "bars"), (plots.cost_accuracy_figure, "points")])
def test_each_method_is_drawn_in_a_colour_of_its_own(figure, kind):
    fig = figure(_compare_result(ALL_METHODS))
    got = _drawn_colours(fig, kind)
    assert sorted(got) == sorted(ALL_METHODS)
    assert all(len(c) == 1 for c in got.values()), got  # one colour per method
    colours = {label: np.array(next(iter(c))) for label, c in got.items()}
    for i, a in enumerate(ALL_METHODS):
        for b in ALL_METHODS[i + 1:]:
            d = float(np.linalg.norm(colours[a] - colours[b]))
            assert d >= MIN_COLOUR_DISTANCE, f"{a} and {b} are drawn in colours {d:.3f} apart"
    # a method alone keeps its name's colour whatever else is shown: the paper's three as in
    # its figures, and the same colour in a figure of other methods
    from matplotlib.colors import to_rgb

    for label, name in (("mkf", "tab:red"), ("skf", "tab:green"), ("kf", "tab:blue"), ("ukf", "tab:orange")):
        np.testing.assert_allclose(colours[label], to_rgb(name), atol=1e-6)
        alone = _drawn_colours(figure(_compare_result(("rbpf:200", label, "pf:20000"))), kind)
        np.testing.assert_allclose(next(iter(alone[label])), to_rgb(name), atol=1e-6)
    # the issue's case: skf and pf:20000 were both green, mkf and rbpf:200 both red
    two = _drawn_colours(figure(_compare_result(("mkf", "skf", "kf", "ukf", "pf:1000", "rbpf:100", "rbpf:200",
                                                 "pf:20000"))), kind)
    for a, b in (("skf", "pf:20000"), ("mkf", "rbpf:200")):
        assert np.linalg.norm(np.subtract(next(iter(two[a])), next(iter(two[b])))) >= MIN_COLOUR_DISTANCE


def test_method_colors_shades_particle_counts_of_one_method():
    from matplotlib.colors import rgb_to_hsv

    got = plots.method_colors(["pf:20000", "mkf", "pf:100", "pf:1000"])
    assert list(got) == ["pf:100", "pf:1000", "pf:20000", "mkf"] or set(got) == {"pf:100", "pf:1000", "pf:20000",
                                                                                  "mkf"}
    value = [float(rgb_to_hsv(got[k])[2]) for k in ("pf:100", "pf:1000", "pf:20000")]
    assert value[0] > value[1] > value[2]  # fewer particles, lighter
    hues = [float(rgb_to_hsv(got[k])[0]) for k in ("pf:100", "pf:1000", "pf:20000")]
    assert max(hues) - min(hues) < 0.02  # one hue: the family reads as one method


def test_cost_accuracy_labels_stay_inside_and_apart():
    # rbpf:100 and rbpf:200 at the same efficiency, close in cost (their labels met), and
    # the costliest method at the right edge (its label ran off the figure)
    labels = ("mkf", "skf", "kf", "ukf", "pf:1000", "rbpf:100", "rbpf:200", "pf:20000")
    res = _compare_result(labels, ns_per_step=[520, 640, 560, 1300, 1.4e5, 9e3, 1.9e4, 3e6])
    rmse = np.ones((2, len(labels), 4))
    rmse[:, [0, 2, 4], :] = 3.0
    res = CompareResult(**{**res.__dict__, "rmse_actual": rmse})
    fig = plots.cost_accuracy_figure(res)
    texts, renderer = _texts(fig)
    ax = fig.axes[0]
    frame = ax.get_window_extent(renderer)
    boxes = [(t.get_text(), t.get_window_extent(renderer)) for t in ax.texts]
    assert sorted(b[0] for b in boxes) == sorted(labels)
    for i, (a, ea) in enumerate(boxes):
        assert frame.x0 <= ea.x0 and ea.x1 <= frame.x1 and frame.y0 <= ea.y0 and ea.y1 <= frame.y1, a
        for b, eb in boxes[i + 1:]:
            assert not ea.overlaps(eb), f"labels {a!r} and {b!r} overlap"
    assert_nothing_clipped(fig, "cost_accuracy_figure")


def test_the_input_output_legend_is_off_the_data(cases):
    draw, _, _ = cases["input_output_figure"]
    fig = draw()
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    assert not any(ax.get_legend() for ax in fig.axes)
    assert len(fig.legends) == 1
    legend = fig.legends[0]
    assert [t.get_text() for t in legend.get_texts()] == ["input u", "measured output y (noisy)",
                                                          "output of the clean system"]
    box = legend.get_window_extent(renderer)
    for ax in fig.axes:
        assert not box.overlaps(ax.get_window_extent(renderer))


def test_reproduced_paper_xaxis_figures_read_at_a_glance(paper_xaxis):
    import dataclasses

    from sandlash import reproduce

    steps = 300
    sc = dataclasses.replace(paper_xaxis, u=paper_xaxis.u[:steps], steps=steps)
    traj = sandlash.simulate(sc.system, sc.u, seed=0, x0=sc.x0)
    ests = {m: sandlash.estimate(sc.system, traj.u, traj.y, m, x0=sc.prior_x0, P0=sc.prior_P0)
            for m in ("mkf", "kf", "skf")}
    mc = reproduce.monte_carlo(sc, runs=2, seed=0, workers=1)
    figures = reproduce.paper_xaxis_figures(sc, traj, ests, mc, seed=0)
    # Fig. 15's v axis has its unit: v = m1 (o - d1) with m1 = 1, in rad like o (the motor angle)
    fig15 = figures["fig15_backlash_characteristic.png"]
    assert fig15.axes[0].get_ylabel().endswith("(rad)")
    assert fig15.axes[0].get_xlabel().endswith("(rad)")
    for name, fig in figures.items():
        assert_nothing_clipped(fig, name)
        assert_tick_labels_apart(fig, name)
        assert_texts_apart(fig, name)
