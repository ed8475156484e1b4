"""A fleet's report: one self-contained HTML page.

    sandlash report DIR [DIR ...] [--out report.html]

Each DIR is an output folder of ``sandlash fleet identify`` or ``sandlash fleet track``
(told apart by their ``summary.parquet``). The page holds, for each folder, the play of
every axis with its uncertainty (a figure and a table), for a track folder the alarms
(which axis, at which step, time, record and row) and the tracked gap over time of the
alarmed axes (then of the widest ones), and one table of the failed records with their
errors. The figures are drawn by :mod:`sandlash.plots` and embedded as base64 PNG, the
style is inline: the page needs no other file and no network.

The tables carry the exact numbers too: every numeric cell has a ``data-value``
attribute (Python's ``repr`` of the float, "" for none) beside its rounded text, and
every row a ``data-axis``, so that a program can read the page back
(tests/test_report.py does, with :mod:`html.parser`).
"""

from __future__ import annotations

import base64
import dataclasses
import datetime
import html
import math
import os
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np

from . import io, plots
from .fleet import SUMMARY, TRACKS, read_summary
from .io import PathLike

__all__ = ["REPORT", "FleetFolder", "load_folder", "report_html", "write_report"]

#: The page's default name, in the first folder.
REPORT = "report.html"
#: The most axes whose tracked gap over time is drawn.
GAP_PANELS = 12
#: The most points drawn of one axis's tracked gap (every s-th step beyond).
GAP_POINTS = 2000

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 1.5em auto; max-width: 1100px; color: #222; }
h1 { font-size: 1.5em; } h2 { font-size: 1.2em; margin-top: 1.6em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.2em 0.5em; text-align: left; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
tr.alarm td, tr.failed td { color: #a00; }
img { max-width: 100%; }
p.meta { color: #666; font-size: 0.85em; }
"""


@dataclasses.dataclass(frozen=True)
class FleetFolder:
    """A fleet output folder read back.

    Each parameter is also the field of that name.

    Parameters
    ----------
    path : str
        The folder.
    kind : {"identify", "track"}
        Which command wrote it.
    rows : list of dict
        Its summary's rows.
    """

    path: str
    kind: str
    rows: list[dict[str, Any]]


def load_folder(folder: PathLike) -> FleetFolder:
    """Reads a fleet output folder's summary.

    Parameters
    ----------
    folder : str or os.PathLike
        A folder written by fleet identify or fleet track.

    Returns
    -------
    FleetFolder
        Its kind and rows.

    Raises
    ------
    sandlash.io.InputError
        Naming the folder or its summary: not a folder, no summary, or not a fleet
        summary.
    """
    path = os.fspath(folder)
    if not os.path.isdir(path):
        raise io.InputError("not a folder; expected an output folder of sandlash fleet identify or fleet track",
                            path)
    summary = os.path.join(path, SUMMARY)
    if not os.path.isfile(summary):
        raise io.InputError(f"holds no {SUMMARY}; expected an output folder of sandlash fleet identify or fleet "
                            f"track", path)
    rows, kind = read_summary(summary)
    return FleetFolder(path=path, kind=kind, rows=rows)


def _value(v: Any) -> str:
    """The exact value for a data-value attribute."""
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def _text(v: Any, digits: int = 4) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    return str(v)


def _cell(v: Any, digits: int = 4) -> str:
    numeric = isinstance(v, (int, float)) and not isinstance(v, bool)
    cls = ' class="num"' if numeric or v is None else ""
    return f'<td{cls} data-value="{html.escape(_value(v))}">{html.escape(_text(v, digits))}</td>'


def _table(cls: str, head: Sequence[str], rows: Sequence[tuple[dict[str, str], Sequence[Any]]]) -> str:
    out = [f'<table class="{cls}"><thead><tr>' + "".join(f"<th>{html.escape(h)}</th>" for h in head)
           + "</tr></thead><tbody>"]
    for attrs, cells in rows:
        a = "".join(f' {k}="{html.escape(v)}"' for k, v in attrs.items())
        out.append(f"<tr{a}>" + "".join(_cell(c) for c in cells) + "</tr>")
    out.append("</tbody></table>")
    return "\n".join(out)


def _image(fig: Any, alt: str) -> str:
    data = base64.b64encode(plots.figure_png(fig, clear=True)).decode("ascii")
    return f'<p><img alt="{html.escape(alt)}" src="data:image/png;base64,{data}"></p>'


def _number(v: Any) -> float:
    return float(v) if v is not None else math.nan


def _identify_section(i: int, f: FleetFolder) -> tuple[str, list[tuple[str, dict[str, Any]]]]:
    axes: dict[str, list[dict[str, Any]]] = {}
    for r in f.rows:
        axes.setdefault(r["axis"], []).append(r)
    ok = {a: [r for r in rs if r["status"] == "ok"] for a, rs in axes.items()}
    ok = {a: rs for a, rs in ok.items() if rs}
    failed = [("identify", r) for r in f.rows if r["status"] != "ok"]
    parts = [f'<section class="identify" id="identify-{i}" data-folder="{html.escape(f.path)}">',
             f"<h2>Identified play: {html.escape(f.path)}</h2>",
             f"<p>{len(axes)} axes from {len(f.rows)} records: {len(ok)} identified, "
             f"{len(axes) - len(ok)} failed; {len(failed)} failed record{'s' if len(failed) != 1 else ''}.</p>"]
    if ok:
        names = list(ok)
        play = [_number(ok[a][0]["play_u"]) for a in names]
        std = [_number(ok[a][0]["play_u_std"]) for a in names]
        parts.append(_image(plots.fleet_play_figure(names, play, std, ylabel="play referred to the input, play_u "
                                                    "(units of u)", title=f"identified play of every axis: {f.path}"),
                            "identified play of every axis with ±2 standard errors"))
        rows = [({"data-axis": a}, [a, len(ok[a]), ok[a][0]["play_u"], ok[a][0]["play_u_std"], ok[a][0]["fit"],
                                    ok[a][0]["converged"]]) for a in names]
        parts.append(_table("play", ["axis", "records", "play_u (units of u)", "std error", "simulation fit",
                                     "converged"], rows))
    parts.append("</section>")
    return "\n".join(parts), failed


def _gap_series(f: FleetFolder, rows: Sequence[dict[str, Any]]) -> tuple[list[dict[str, Any]], int]:
    series = []
    stride = 1
    for r in rows:
        path = r.get("track") or os.path.join(f.path, TRACKS, f"{r['axis']}.parquet")
        if not os.path.isfile(path):  # the folder was moved: the track beside its summary
            path = os.path.join(f.path, TRACKS, f"{r['axis']}.parquet")
        a = io.read_parquet_arrays(path, ["k", "gap", "gap_std"])
        s = max(1, math.ceil(a["k"].shape[0] / GAP_POINTS))
        stride = max(stride, s)
        keep = np.unique(np.r_[np.arange(0, a["k"].shape[0], s), a["k"].shape[0] - 1])
        series.append({"axis": r["axis"], "k": a["k"][keep], "gap": a["gap"][keep], "gap_std": a["gap_std"][keep],
                       "alarm_step": r["alarm_step"] if r["alarm"] else None})
    return series, stride


def _track_section(i: int, f: FleetFolder) -> tuple[str, list[tuple[str, dict[str, Any]]]]:
    ok = [r for r in f.rows if r["status"] == "ok"]
    failed = [("track", r) for r in f.rows if r["status"] != "ok"]
    alarms = [r for r in ok if r["alarm"]]
    widths = {r["alarm_width"] for r in f.rows if r.get("alarm_width") is not None}
    width = widths.pop() if len(widths) == 1 else None
    parts = [f'<section class="track" id="track-{i}" data-folder="{html.escape(f.path)}">',
             f"<h2>Tracked play and alarms: {html.escape(f.path)}</h2>",
             f"<p>{len(f.rows)} axes: {len(ok)} tracked, {len(failed)} failed; "
             + (f"alarm width {width:g} (gap − 2 std above it), " if width is not None else "no alarm width, ")
             + f"{len(alarms)} alarm{'s' if len(alarms) != 1 else ''}.</p>"]
    parts.append("<h3>Alarms</h3>")
    if alarms:
        parts.append(_table("alarms", ["axis", "alarm step", "alarm time (s)", "record", "row", "latest play",
                                       "its std"],
                            [({"data-axis": r["axis"], "class": "alarm"},
                              [r["axis"], r["alarm_step"], r["alarm_time"], r["alarm_record"], r["alarm_row"],
                               r["play"], r["play_std"]]) for r in alarms]))
    else:
        parts.append('<p class="no-alarms">No axis raised the alarm.</p>')
    if ok:
        names = [r["axis"] for r in ok]
        parts.append(_image(plots.fleet_play_figure(
            names, [_number(r["play"]) for r in ok], [_number(r["play_std"]) for r in ok],
            ylabel="latest tracked gap d1 + d2 (units of o)", alarmed=[bool(r["alarm"]) for r in ok], width=width,
            title=f"latest tracked play of every axis: {f.path}"), "latest tracked play of every axis with ±2 std"))
        shown = sorted(ok, key=lambda r: (not r["alarm"], -_number(r["play"])))[:GAP_PANELS]
        series, stride = _gap_series(f, shown)
        note = f" (one step in {stride} drawn)" if stride > 1 else ""
        parts.append(_image(plots.fleet_gap_figure(series, width=width,
                                                   title=f"tracked gap over time of {len(series)} of {len(ok)} axes"
                                                         f", alarmed first{note}"),
                            "tracked gap over time of the alarmed and the widest axes"))
        parts.append(_table("play", ["axis", "records", "steps", "latest play (units of o)", "its std", "alarm"],
                            [({"data-axis": r["axis"], **({"class": "alarm"} if r["alarm"] else {})},
                              [r["axis"], r["records"], r["steps"], r["play"], r["play_std"], bool(r["alarm"])])
                             for r in ok]))
    parts.append("</section>")
    return "\n".join(parts), failed


def report_html(folders: Sequence[PathLike], *, title: str = "sandlash fleet report",
                now: Optional[datetime.datetime] = None) -> str:
    """The report page of fleet output folders, as text.

    Parameters
    ----------
    folders : sequence of str or os.PathLike
        Output folders of fleet identify and fleet track, in the order shown.
    title : str, default "sandlash fleet report"
        The page's title.
    now : datetime.datetime, optional
        The time written as the page's date (default: now, UTC).

    Returns
    -------
    str
        The HTML page (UTF-8 text, no external reference).

    Raises
    ------
    sandlash.io.InputError
        For a folder that is not a fleet output folder (naming it).
    """
    if not folders:
        raise ValueError("no folder given; expected output folders of sandlash fleet identify or fleet track")
    loaded = [load_folder(f) for f in folders]
    when = (now or datetime.datetime.now(datetime.timezone.utc)).strftime("%Y-%m-%d %H:%M UTC")
    sections, failed = [], []
    for i, f in enumerate(loaded):
        text, bad = (_identify_section if f.kind == "identify" else _track_section)(i, f)
        sections.append(text)
        failed += [(f.path, kind, r) for kind, r in bad]
    rows = []
    for folder, kind, r in failed:
        if kind == "identify":
            record = r["record"]
        else:
            record = r["first_record"] if r["records"] == 1 else f"{r['first_record']} .. {r['last_record']} " \
                                                                 f"({r['records']} records)"
        rows.append(({"data-axis": r["axis"], "class": "failed"}, [f"fleet {kind}", folder, r["axis"], record,
                                                                  r["error"]]))
    failed_html = _table("failed", ["command", "folder", "axis", "record", "error"], rows) if rows else \
        '<p class="no-failures">No record failed.</p>'
    page = ["<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
            f"<title>{html.escape(title)}</title>", f"<style>{_STYLE}</style>", "</head>", "<body>",
            f"<h1>{html.escape(title)}</h1>",
            f'<p class="meta">{html.escape(", ".join(f.path for f in loaded))}; written {when} by sandlash '
            f"report</p>",
            *sections,
            '<section id="failed">', f"<h2>Failed records ({len(rows)})</h2>", failed_html, "</section>",
            "</body>", "</html>"]
    return "\n".join(page) + "\n"


def write_report(folders: Sequence[PathLike], out: Optional[PathLike] = None, **options: Any) -> Path:
    """Writes :func:`report_html` to a file, atomically.

    Parameters
    ----------
    folders : sequence of str or os.PathLike
        Output folders of fleet identify and fleet track.
    out : str or os.PathLike, optional
        The page; default ``report.html`` in the first folder.
    **options
        Passed to :func:`report_html` (``title``, ``now``).

    Returns
    -------
    pathlib.Path
        The page written.
    """
    target = os.fspath(out) if out is not None else os.path.join(os.fspath(folders[0]), REPORT)
    text = report_html(folders, **options)
    return io.write_text(target, text)
