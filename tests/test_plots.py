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
