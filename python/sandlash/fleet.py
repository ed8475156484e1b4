"""Fleets of axes: many records identified or tracked at once on Dask distributed.

    sandlash fleet identify RECORD... --orders N1,N2 --out DIR [--outputs P1,P2] [--scheduler ADDRESS]
    sandlash fleet track --models DIR/models RECORD... --out DIR2 [--alarm WIDTH] [--scheduler ADDRESS]

Axes and records
    A record is a CSV or Parquet file of ``u`` and ``y`` (or ``y_1 .. y_p``), and
    optionally ``t`` and ``k``, as ``sandlash identify`` and ``track`` read it. Its
    axis is the file's stem, or the part of it before an ``@``: ``axis07.csv`` and
    ``axis07@2026-12-01.parquet`` are both records of the axis ``axis07``. An axis's
    records are taken in name order (the file name, then the whole path).

fleet identify
    One model per axis, from all its records (:func:`sandlash.identify.identify` with a
    list of records: one model, each record with its own start and offset), written as
    ``DIR/models/<axis>.toml``; ``DIR/summary.parquet`` holds one row per record
    (:data:`IDENTIFY_COLUMNS`).

fleet track
    Each axis's records tracked in name order by one
    :class:`sandlash.track.StreamingTracker` on the axis's model (the state carried from
    one record into the next: the records are taken as one continuing log), written
    as ``DIR2/tracks/<axis>.parquet``; ``DIR2/summary.parquet`` holds one row per
    axis (:data:`TRACK_COLUMNS`): the latest play (the gap d1 + d2), its standard
    deviation, and where the alarm first fired.

Where it runs
    Each axis is one Dask task (:func:`identify_axis`, :func:`track_axis`, functions
    of plain arguments that return plain data, so they pickle). :func:`dask_client`
    starts an embedded :class:`distributed.LocalCluster` (worker processes, one per
    core, one thread each, on 127.0.0.1, no dashboard) or connects to a running
    scheduler. The workers read the records (and the models) and write the tracks
    themselves: on a cluster they must see the same paths (a shared file system).

Failures and reruns
    A record that cannot be read or identified, or an axis without a model, is a row
    with ``status = "failed"`` and a one-line ``error`` naming the file; the others
    go on. Every input's SHA-256 is stored in the summary with a key of the options:
    a rerun with the same output folder skips every axis whose outputs are there and
    whose records (and model), options and content are unchanged, and copies their
    rows (``reused = True``). Each output file is written atomically; the summary is
    rewritten (atomically) as results arrive, so an interrupted run keeps what was
    finished and its rerun does only the rest.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import logging
import math
import os
import time
import warnings
from typing import TYPE_CHECKING, Any, Callable, Iterator, Optional, Sequence

import numpy as np

from . import io
from .io import PathLike
from .model import SandwichSystem
from .track import DEFAULT_DRIFT, StreamingTracker

if TYPE_CHECKING:  # pragma: no cover
    from distributed import Client

__all__ = ["FleetError", "IdentifyOptions", "TrackOptions", "FleetRun", "axis_name", "group_records",
           "read_record", "identify_axis", "track_axis", "identify_fleet", "track_fleet", "dask_client",
           "read_summary", "check_output", "SUMMARY", "MODELS", "TRACKS", "IDENTIFY_COLUMNS", "TRACK_COLUMNS", "CONNECT_TIMEOUT"]

SUMMARY = "summary.parquet"
MODELS = "models"
TRACKS = "tracks"
#: Seconds to wait for a scheduler given with --scheduler (and for its first worker).
CONNECT_TIMEOUT = 5.0
#: The key of the summary's schema metadata that says which command wrote it.
KIND_KEY = "sandlash.fleet"
#: Seconds between two rewrites of the summary while results arrive.
SUMMARY_EVERY = 5.0
RECORD_SUFFIXES = (".csv", ".parquet")

#: The columns of fleet identify's summary, one row per record: the axis; the record as
#: given; ok or failed; the error (one line naming the file; "" when ok); the axis model's
#: play referred to the input and its standard error (units of u); its simulation fit;
#: whether it converged; the records' rows; the seconds the axis's task took (all its
#: records together); the Dask worker's address; whether the row was copied from the
#: previous run; the record's SHA-256; the key of the axis's inputs and options; the
#: warnings of the identification; the record's absolute path.
IDENTIFY_COLUMNS = ("axis", "record", "status", "error", "play_u", "play_u_std", "fit", "converged", "steps",
                    "seconds", "worker", "reused", "sha256", "key", "warnings", "path")
#: The columns of fleet track's summary, one row per axis: the axis; its records
#: (count, first and last in name order); ok or failed; the error; the steps tracked; the
#: last step's play (the gap d1 + d2, units of o) and its standard deviation, d1 and d2
#: with theirs; the alarm width and whether the alarm fired; the first alarming step
#: (over the axis's records joined), its time (the record's t, else row dt), record and
#: row; seconds, worker, reused, key; the model file and the track file.
TRACK_COLUMNS = ("axis", "records", "first_record", "last_record", "status", "error", "steps", "play", "play_std",
                 "d1", "d1_std", "d2", "d2_std", "alarm_width", "alarm", "alarm_step", "alarm_time", "alarm_record",
                 "alarm_row", "seconds", "worker", "reused", "key", "model", "track")


class FleetError(ValueError):
    """A problem with a fleet command's input as a whole (not with one record): no
    records, a record named twice, a missing models folder, an unreachable scheduler.
    The command line prints it as one line and exits with status 2."""


# ---------------------------------------------------------------------------------------
# Axes and records

def axis_name(path: PathLike) -> str:
    """The axis a record belongs to: its file's stem, or the part before an ``@``.

    Parameters
    ----------
    path : str or os.PathLike
        The record's file.

    Returns
    -------
    str
        ``"axis07"`` for ``.../axis07.csv`` and for ``.../axis07@2026-12-01.parquet``.

    Raises
    ------
    FleetError
        When the name gives no axis (``@x.csv``, ``.csv``).
    """
    base = os.path.basename(os.fspath(path))
    stem = os.path.splitext(base)[0]
    axis = stem.split("@", 1)[0]
    if not axis.strip() or axis in (".", "..") or axis.startswith("."):
        raise FleetError(f"{os.fspath(path)}: the file name gives no axis name (expected AXIS.csv, AXIS.parquet or "
                         f"AXIS@ANYTHING.parquet)")
    return axis


def group_records(paths: Sequence[PathLike]) -> dict[str, list[str]]:
    """The records by axis, each axis's in name order.

    Parameters
    ----------
    paths : sequence of str or os.PathLike
        The records.

    Returns
    -------
    dict of str to list of str
        Axis name to its records (as given), sorted by file name then path; the axes in
        sorted order.

    Raises
    ------
    FleetError
        No records, a record named twice (under any name: the resolved paths are
        compared), or a name that gives no axis.
    """
    if not paths:
        raise FleetError("no records given; expected one or more RECORD files (.csv or .parquet)")
    seen: dict[str, str] = {}
    groups: dict[str, list[str]] = {}
    for p in paths:
        given = os.fspath(p)
        real = os.path.realpath(given)
        if real in seen:
            raise FleetError(f"the record {given} is named twice (also as {seen[real]}); name each record once")
        seen[real] = given
        groups.setdefault(axis_name(given), []).append(given)
    return {axis: sorted(groups[axis], key=lambda q: (os.path.basename(q), q)) for axis in sorted(groups)}


def _suffix(path: str) -> str:
    suffix = os.path.splitext(path)[1].lower()
    if suffix not in RECORD_SUFFIXES:
        raise io.InputError(f"expected a record named *.csv or *.parquet, got the suffix {suffix or '(none)'!r}", path)
    return suffix


def read_record(path: PathLike) -> io.Data:
    """Reads a whole record, CSV or Parquet by its suffix (:func:`sandlash.io.read_record`).

    Parameters
    ----------
    path : str or os.PathLike
        A ``.csv`` or ``.parquet`` record.

    Returns
    -------
    sandlash.io.Data
        ``u``, ``y`` (N, p) and ``t`` (or None).

    Raises
    ------
    sandlash.io.InputError
        Naming the file: another suffix, or as the reader.
    """
    given = os.fspath(path)
    _suffix(given)
    return io.read_record(given)  # CSV, or Parquet by the name


def _record_chunks(path: str, system: SandwichSystem, chunk_rows: int) -> Iterator[io.ColumnChunk]:
    """The record's ``u``, outputs and ``t``, a chunk at a time, with the checks of
    ``sandlash track`` (the outputs the system has; ``t`` stepping by its ``dt``)."""
    def select(table: Any) -> list[io.ColumnSpec]:
        specs, y_names, _, _, _ = io.data_columns(table, system, path)
        return [s for s in specs if s.name in ("u", "t", *y_names)]

    yield from io.read_column_chunks(path, select, chunk_rows, check_t=True, dt=system.dt)


def _one_line(exc: BaseException, paths: Sequence[str]) -> str:
    """An exception as one line that names the file (prefixed when it does not)."""
    text = io.one_line(exc)
    if not isinstance(exc, (ValueError, OSError, ArithmeticError, RuntimeError)):
        text = f"{type(exc).__name__}: {text}"
    if not any(p in text for p in paths):
        text = f"{', '.join(paths)}: {text}"
    return text


def _worker() -> str:
    """The address of the Dask worker running the task ("local" outside one)."""
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return "local"


def _key(kind: str, options: Any, inputs: Sequence[tuple[str, Optional[str]]]) -> str:
    """The SHA-256 of what an axis's outputs depend on: the command, its options and
    each input's absolute path and content hash."""
    text = json.dumps([kind, dataclasses.asdict(options), [list(i) for i in inputs]], sort_keys=True)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _hash_or_none(path: str) -> Optional[str]:
    try:
        return io.file_sha256(path)
    except io.InputError:
        return None


# ---------------------------------------------------------------------------------------
# fleet identify: one task per axis

@dataclasses.dataclass(frozen=True)
class IdentifyOptions:
    """How fleet identify identifies each axis: the options of
    :func:`sandlash.identify.identify` (and of ``sandlash identify``).

    Each parameter is also the field of that name.

    Parameters
    ----------
    orders : tuple of two int
        (n1, n2).
    outputs : tuple of two int, default (0, 1)
        (p1, p2): (0, 1) the load encoder alone (the column ``y``), (1, 1) motor and
        load encoders (``y_1``, ``y_2``).
    dt : float, optional
        The sample time of records without a column ``t`` (a record's ``t`` gives it
        otherwise, and must agree).
    offsets : bool, default True
        Estimate each record's output offset.
    criterion : {"prediction", "simulation"}, default "prediction"
        The last stage's criterion.
    starts : int, default 12
        Seeded starting models per round.
    rounds : int, default 3
        The most rounds of starts.
    stop_early : bool, default True
        Stop after a round whose best fit is white and reached twice.
    seed : int, default 0
        Seed of the starting models.
    """

    orders: tuple[int, int]
    outputs: tuple[int, int] = (0, 1)
    dt: Optional[float] = None
    offsets: bool = True
    criterion: str = "prediction"
    starts: int = 12
    rounds: int = 3
    stop_early: bool = True
    seed: int = 0


def _check_outputs(data: io.Data, path: str, outputs: tuple[int, int]) -> None:
    p = data.y.shape[1]
    if p != sum(outputs):
        cols = "y" if p == 1 else ", ".join(f"y_{j + 1}" for j in range(p))
        want = ("one output column, y (the load encoder)" if tuple(outputs) == (0, 1) else
                "two output columns, y_1 (the motor encoder) and y_2 (the load encoder)")
        raise io.InputError(f"the record has the output column{'s' if p > 1 else ''} {cols}; --outputs "
                            f"{outputs[0]},{outputs[1]} reads {want}", path)


def _finite(value: Any) -> Optional[float]:
    v = float(value)
    return v if math.isfinite(v) else None


def identify_axis(axis: str, records: Sequence[str], options: IdentifyOptions) -> dict[str, Any]:
    """Identifies one axis from all its records: the task fleet identify sends to a
    worker (plain arguments in, plain data out, nothing written).

    Parameters
    ----------
    axis : str
        The axis's name (the model's name).
    records : sequence of str
        Its records, in name order.
    options : IdentifyOptions
        How to identify.

    Returns
    -------
    dict
        ``axis``, ``toml`` (the model file's text, or None when the axis failed) and
        ``rows``: one dict per record with the columns of :data:`IDENTIFY_COLUMNS`
        (``reused`` False). A record that cannot be read is a failed row and the axis
        is identified from the others; when the identification fails every record's
        row is failed, with its one-line reason.
    """
    from .identify import identify

    t0 = time.perf_counter()
    worker = _worker()
    rows: list[dict[str, Any]] = []
    good: list[tuple[dict[str, Any], io.Data]] = []
    for path in records:
        row: dict[str, Any] = {c: None for c in IDENTIFY_COLUMNS}
        row.update(axis=axis, record=path, status="failed", error="", worker=worker, reused=False, warnings="",
                   path=os.path.abspath(path))
        try:
            row["sha256"] = io.file_sha256(path)
            data = read_record(path)
            _check_outputs(data, path, tuple(options.outputs))  # type: ignore[arg-type]
            row["steps"] = int(data.u.shape[0])
            good.append((row, data))
        except Exception as exc:  # a bad record is a failed row, never a failed run
            row["error"] = _one_line(exc, [path])
        rows.append(row)
    text: Optional[str] = None
    if good:
        paths = [r["record"] for r, _ in good]
        try:
            dt, dt_source = io.common_sample_time([(r["record"], io.sample_time(d, r["record"])) for r, d in good],
                                                  options.dt, "the records of one axis")
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                result = identify([d.u for _, d in good], [d.y for _, d in good], tuple(options.orders),
                                  outputs=tuple(options.outputs), dt=dt, offsets=options.offsets,
                                  criterion=options.criterion, starts=options.starts, rounds=options.rounds,
                                  stop_early=options.stop_early, seed=options.seed, source=paths)
            steps = sum(int(d.u.shape[0]) for _, d in good)
            text = io.identification_to_toml(
                result, name=axis, dt_source=dt_source,
                description=f"axis {axis}, identified by sandlash fleet identify from "
                            f"{', '.join(os.path.basename(p) for p in paths)} ({steps} samples)")
            notes = "; ".join(dict.fromkeys(" ".join(str(w.message).split()) for w in caught))
            for row, _ in good:
                row.update(status="ok", play_u=_finite(result.play_u), play_u_std=_finite(result.play_u_std),
                           fit=_finite(result.fit), converged=bool(result.converged), warnings=notes)
        except Exception as exc:
            message = _one_line(exc, paths)
            for row, _ in good:
                row["error"] = message
    key = _key("identify", options, [(r["path"], r["sha256"]) for r in rows])
    seconds = time.perf_counter() - t0
    for row in rows:
        row.update(seconds=seconds, key=key)
    return {"axis": axis, "toml": text, "rows": rows}


# ---------------------------------------------------------------------------------------
# fleet track: one task per axis

@dataclasses.dataclass(frozen=True)
class TrackOptions:
    """How fleet track tracks each axis: the options of ``sandlash track``.

    Each parameter is also the field of that name.

    Parameters
    ----------
    alarm : float, optional
        The alarm width of the gap d1 + d2 (units of o); None: no alarm.
    alarm_sigmas : float, default 2.0
        The alarm fires at the first step whose gap - alarm_sigmas gap_std exceeds
        the width.
    drift : float, default DEFAULT_DRIFT
        The random-walk standard deviation per step of d1 and d2.
    track_m2 : bool, default False
        Also track m2.
    chunk_rows : int, default CHUNK_ROWS
        Rows read, tracked and written at a time (the result does not depend on it).
    """

    alarm: Optional[float] = None
    alarm_sigmas: float = 2.0
    drift: float = DEFAULT_DRIFT
    track_m2: bool = False
    chunk_rows: int = io.CHUNK_ROWS


def _track_schema(track_m2: bool, alarm: bool, metadata: dict[str, str]) -> Any:
    import pyarrow as pa

    fields = [("record", pa.dictionary(pa.int32(), pa.string())), ("row", pa.int64()), ("k", pa.int64()),
              ("t", pa.float64()), ("d1", pa.float64()), ("d1_std", pa.float64()), ("d2", pa.float64()),
              ("d2_std", pa.float64())]
    if track_m2:
        fields += [("m2", pa.float64()), ("m2_std", pa.float64())]
    fields += [("gap", pa.float64()), ("gap_std", pa.float64())]
    if alarm:
        fields.append(("alarm", pa.bool_()))
    return pa.schema(fields, metadata=metadata)


def track_axis(axis: str, records: Sequence[str], model: str, out: str, options: TrackOptions) -> dict[str, Any]:
    """Tracks one axis over its records, in order, on its model, and writes its track:
    the task fleet track sends to a worker.

    Parameters
    ----------
    axis : str
        The axis's name.
    records : sequence of str
        Its records, in name order: one tracker runs through them all, its state
        carried from the end of one record to the start of the next.
    model : str
        The axis's system file (``DIR/models/<axis>.toml``).
    out : str
        The Parquet file written (atomically, a chunk at a time; nothing when the axis
        fails): ``record`` (dictionary-encoded name), ``row`` (within the record),
        ``k`` (over the records joined), ``t`` (the record's column ``t``, else row dt),
        ``d1, d1_std, d2, d2_std`` (``m2, m2_std``), ``gap, gap_std`` and, with an alarm,
        ``alarm`` (True from the first alarming step on).
    options : TrackOptions
        How to track.

    Returns
    -------
    dict
        One row of :data:`TRACK_COLUMNS` (``reused`` False); a failed one (a missing
        or bad model, a bad record: no track file then) names the file.
    """
    import pyarrow as pa

    t0 = time.perf_counter()
    row: dict[str, Any] = {c: None for c in TRACK_COLUMNS}
    row.update(axis=axis, records=len(records), first_record=records[0], last_record=records[-1], status="failed",
               error="", worker=_worker(), reused=False, model=model, track=out, alarm_width=options.alarm,
               alarm=False)
    inputs = [(os.path.abspath(model), _hash_or_none(model))] + [(os.path.abspath(p), _hash_or_none(p))
                                                                 for p in records]
    row["key"] = _key("track", options, inputs)
    current = model
    try:
        if not os.path.isfile(model):
            raise io.InputError(f"no model for the axis {axis} (expected the system file {model}, as fleet identify "
                                f"writes it)", records[0])
        sc = io.load_scenario(model)
        system = sc.system
        tracker = StreamingTracker(system, drift=options.drift, track_m2=options.track_m2, x0=sc.prior_x0,
                                   P0=sc.prior_P0)
        meta = {"sandlash.track.axis": axis, "sandlash.track.model": model,
                "sandlash.track.records": json.dumps(list(records))}
        schema = _track_schema(options.track_m2, options.alarm is not None, meta)
        names = ["d1", "d1_std", "d2", "d2_std"] + (["m2", "m2_std"] if options.track_m2 else []) + ["gap", "gap_std"]
        first: Optional[tuple[int, float, str, int]] = None
        last: dict[str, float] = {}
        k_total = 0
        u_last: Optional[float] = None
        with io.write_parquet_chunks(out, schema) as writer:
            for index, path in enumerate(records):
                current = path
                seen = 0
                for chunk in _record_chunks(path, system, int(options.chunk_rows)):
                    c = chunk.columns
                    u = c["u"]
                    y = np.ascontiguousarray(np.column_stack([c[n] for n in c if n not in ("u", "t")]))
                    m = u.shape[0]
                    if u_last is None:  # the very first row is the prior
                        parts = [tracker.current()]
                        if m > 1:
                            parts.append(tracker.run(u[:-1], y[1:]))
                        values = {n: np.concatenate([getattr(pt, n) for pt in parts]) for n in names}
                    else:
                        res = tracker.run(np.concatenate([[u_last], u[:-1]]), y)
                        values = {n: np.asarray(getattr(res, n)) for n in names}
                    u_last = float(u[-1])
                    rows_in = np.arange(chunk.start, chunk.start + m, dtype=np.int64)
                    k = k_total + rows_in
                    t = c["t"] if "t" in c else rows_in * system.dt
                    columns: dict[str, Any] = {
                        "record": pa.DictionaryArray.from_arrays(pa.array(np.full(m, index, dtype=np.int32)),
                                                                 pa.array(list(records))),
                        "row": rows_in, "k": k, "t": np.asarray(t, dtype=np.float64)}
                    columns.update(values)
                    if options.alarm is not None:
                        if first is None:
                            above = np.flatnonzero(values["gap"] - options.alarm_sigmas * values["gap_std"]
                                                   > options.alarm)
                            if above.size:
                                i = int(above[0])
                                first = (int(k[i]), float(columns["t"][i]), path, int(rows_in[i]))
                        columns["alarm"] = k >= first[0] if first is not None else np.zeros(m, dtype=bool)
                    writer.write(columns)
                    last = {n: float(values[n][-1]) for n in names}
                    seen = chunk.start + m
                k_total += seen
        row.update(status="ok", steps=k_total, play=last["gap"], play_std=last["gap_std"], d1=last["d1"],
                   d1_std=last["d1_std"], d2=last["d2"], d2_std=last["d2_std"])
        if first is not None:
            row.update(alarm=True, alarm_step=first[0], alarm_time=first[1], alarm_record=first[2],
                       alarm_row=first[3])
    except Exception as exc:  # a bad record or model is a failed row, never a failed run
        row["error"] = _one_line(exc, [current])
    row["seconds"] = time.perf_counter() - t0
    return row


# ---------------------------------------------------------------------------------------
# The client side: what to run, what to reuse, what to write

@dataclasses.dataclass(frozen=True)
class FleetRun:
    """What :func:`identify_fleet` or :func:`track_fleet` did.

    Each parameter is also the field of that name.

    Parameters
    ----------
    rows : list of dict
        The summary's rows, as written.
    axes : int
        The number of axes.
    reused : int
        How many of them were skipped (their outputs reused).
    failed : int
        Rows whose status is "failed".
    seconds : float
        Wall time of the run.
    workers : int
        The Dask workers the cluster had.
    summary : str
        The summary file written.
    """

    rows: list[dict[str, Any]]
    axes: int
    reused: int
    failed: int
    seconds: float
    workers: int
    summary: str


def read_summary(path: PathLike) -> tuple[list[dict[str, Any]], str]:
    """Reads a fleet summary back.

    Parameters
    ----------
    path : str or os.PathLike
        A ``summary.parquet`` written by fleet identify or fleet track.

    Returns
    -------
    rows : list of dict
        One dict per row, column name to value.
    kind : str
        ``"identify"`` or ``"track"``.

    Raises
    ------
    sandlash.io.InputError
        Naming the file: unreadable, or not a fleet summary.
    """
    columns, meta = io.read_table_parquet(path)
    kind = meta.get(KIND_KEY, "")
    if kind not in ("identify", "track"):
        raise io.InputError(f"not a summary of sandlash fleet identify or fleet track (its metadata has no "
                            f"{KIND_KEY!r})", path)
    names = list(columns)
    count = len(columns[names[0]]) if names else 0
    return [{n: columns[n][i] for n in names} for i in range(count)], kind


def check_output(out: PathLike, kind: str) -> None:
    """Refuses an output folder that fleet ``kind`` cannot write into: a file, or a
    folder holding the other command's summary (which it would replace).

    Parameters
    ----------
    out : str or os.PathLike
        The output folder (it need not exist).
    kind : {"identify", "track"}
        The command.

    Raises
    ------
    FleetError
        Saying which and why.
    """
    folder = os.fspath(out)
    if os.path.exists(folder) and not os.path.isdir(folder):
        raise FleetError(f"--out {folder} is a file; expected a folder (created when missing)")
    _previous(os.path.join(folder, SUMMARY), kind)


def _previous(path: str, kind: str) -> list[dict[str, Any]]:
    """The rows of a previous run's summary of this kind; none when there is no
    readable one (a damaged summary only means nothing is reused)."""
    if not os.path.isfile(path):
        return []
    try:
        rows, found = read_summary(path)
    except io.InputError as exc:
        warnings.warn(f"{exc}; nothing of the previous run is reused", stacklevel=3)
        return []
    if found != kind:
        raise FleetError(f"{path} is the summary of fleet {found}; fleet {kind} would replace it: give fleet {kind} "
                         f"another --out folder")
    return rows


def _write_summary(path: str, kind: str, columns: Sequence[str], rows: Sequence[dict[str, Any]],
                   order: dict[str, int]) -> None:
    import pyarrow as pa

    ordered = sorted(rows, key=lambda r: (order.get(r["axis"], len(order)), r.get("path") or r.get("first_record")))
    types = {"status": pa.string(), "error": pa.string(), "worker": pa.string(), "reused": pa.bool_(),
             "converged": pa.bool_(), "alarm": pa.bool_(), "steps": pa.int64(), "records": pa.int64(),
             "alarm_step": pa.int64(), "alarm_row": pa.int64()}
    strings = {"axis", "record", "sha256", "key", "warnings", "path", "first_record", "last_record", "alarm_record",
               "model", "track"}
    table: dict[str, Any] = {}
    for c in columns:
        kind_type = types.get(c, pa.string() if c in strings else pa.float64())
        table[c] = pa.array([r.get(c) for r in ordered], type=kind_type)
    io.write_table_parquet(path, table, metadata={KIND_KEY: kind})


@contextlib.contextmanager
def _summary_writer(path: str, kind: str, columns: Sequence[str], order: dict[str, int]
                    ) -> Iterator[Callable[[list[dict[str, Any]], bool], None]]:
    """A function ``update(rows, force)`` that rewrites the summary at most every
    SUMMARY_EVERY seconds (always when forced); the last rows are written on the way
    out, also after an error or an interruption."""
    state: dict[str, Any] = {"rows": None, "when": 0.0, "dirty": False}

    def update(rows: list[dict[str, Any]], force: bool = False) -> None:
        state["rows"], state["dirty"] = rows, True
        now = time.monotonic()
        if force or now - state["when"] >= SUMMARY_EVERY:
            _write_summary(path, kind, columns, rows, order)
            state["when"], state["dirty"] = now, False

    try:
        yield update
    finally:
        if state["dirty"] and state["rows"] is not None:
            _write_summary(path, kind, columns, state["rows"], order)


def _workers(client: Client) -> int:
    return len(client.scheduler_info().get("workers", {}))


def _gather(client: Client, futures: dict[Any, str]) -> Iterator[tuple[str, Any, Optional[BaseException]]]:
    """(axis, result, None) for each finished task as it finishes, (axis, None, error)
    for a task that raised or whose worker died; on an interruption the rest are
    cancelled."""
    from distributed import as_completed

    try:
        for fut in as_completed(list(futures)):
            axis = futures[fut]
            try:
                yield axis, fut.result(), None
            except Exception as exc:
                yield axis, None, exc
            fut.release()
    except BaseException:
        client.cancel(list(futures))
        raise


def identify_fleet(records: Sequence[PathLike], out: PathLike, options: IdentifyOptions, client: Client,
                   progress: Optional[Callable[[int, int], None]] = None) -> FleetRun:
    """Identifies every axis of a fleet on a Dask cluster: fleet identify.

    Parameters
    ----------
    records : sequence of str or os.PathLike
        The records (``.csv`` or ``.parquet``); their axes by :func:`axis_name`.
    out : str or os.PathLike
        The output folder: ``models/<axis>.toml`` and ``summary.parquet`` (created
        when missing; a previous run's outputs there are reused where still valid).
    options : IdentifyOptions
        How to identify each axis.
    client : distributed.Client
        Where the tasks run (:func:`dask_client`).
    progress : callable(done, total), optional
        Called after each axis with the axes done and their number.

    Returns
    -------
    FleetRun
        The summary's rows and counts.

    Raises
    ------
    FleetError
        No records, a record named twice, an output folder that is a file or holds
        the summary of fleet track.
    """
    t0 = time.monotonic()
    groups = group_records(records)
    folder = os.fspath(out)
    if os.path.exists(folder) and not os.path.isdir(folder):
        raise FleetError(f"--out {folder} is a file; expected a folder (created when missing)")
    models = os.path.join(folder, MODELS)
    summary = os.path.join(folder, SUMMARY)
    old: dict[str, list[dict[str, Any]]] = {}
    for r in _previous(summary, "identify"):
        old.setdefault(r["axis"], []).append(r)
    io.make_folder(models)
    order = {axis: i for i, axis in enumerate(groups)}
    rows: dict[str, list[dict[str, Any]]] = {}
    futures: dict[Any, str] = {}
    for axis, paths in groups.items():
        model = os.path.join(models, f"{axis}.toml")
        key = _key("identify", options, [(os.path.abspath(p), _hash_or_none(p)) for p in paths])
        before = old.get(axis, [])
        if (before and os.path.isfile(model) and len(before) == len(paths)
                and {r["path"] for r in before} == {os.path.abspath(p) for p in paths}
                and all(r["status"] == "ok" and r["key"] == key for r in before)):
            rows[axis] = [dict(r, reused=True, record=next(p for p in paths if os.path.abspath(p) == r["path"]))
                          for r in before]
            continue
        futures[client.submit(identify_axis, axis, paths, options, pure=False)] = axis
    done = len(rows)
    reused = done
    if progress is not None and done:
        progress(done, len(groups))
    with _summary_writer(summary, "identify", IDENTIFY_COLUMNS, order) as update:
        if not futures:
            update([r for a in rows.values() for r in a], True)
        for axis, result, error in _gather(client, futures):
            model = os.path.join(models, f"{axis}.toml")
            if error is not None:
                message = _one_line(error, groups[axis])
                result = {"toml": None, "rows": [
                    dict({c: None for c in IDENTIFY_COLUMNS}, axis=axis, record=p, status="failed", reused=False,
                         error=f"the task failed on the cluster: {message}", path=os.path.abspath(p), warnings="")
                    for p in groups[axis]]}
            if result["toml"] is not None:
                io.write_text(model, result["toml"])
            else:
                io.remove_file(model)  # a model of other data is no model of this data
            rows[axis] = result["rows"]
            done += 1
            if progress is not None:
                progress(done, len(groups))
            update([r for a in rows.values() for r in a], done == len(groups))
    flat = [r for a in groups for r in rows.get(a, [])]
    return FleetRun(rows=flat, axes=len(groups), reused=reused, failed=sum(r["status"] != "ok" for r in flat),
                    seconds=time.monotonic() - t0, workers=_workers(client), summary=summary)


def track_fleet(models: PathLike, records: Sequence[PathLike], out: PathLike, options: TrackOptions, client: Client,
                progress: Optional[Callable[[int, int], None]] = None) -> FleetRun:
    """Tracks every axis of a fleet on its model on a Dask cluster: fleet track.

    Parameters
    ----------
    models : str or os.PathLike
        The folder of the axes' system files, ``<axis>.toml`` (fleet identify's
        ``DIR/models``).
    records : sequence of str or os.PathLike
        The records (``.csv`` or ``.parquet``); each axis's are tracked in name order.
    out : str or os.PathLike
        The output folder: ``tracks/<axis>.parquet`` and ``summary.parquet``.
    options : TrackOptions
        How to track.
    client : distributed.Client
        Where the tasks run (:func:`dask_client`).
    progress : callable(done, total), optional
        Called after each axis with the axes done and their number.

    Returns
    -------
    FleetRun
        The summary's rows (one per axis) and counts.

    Raises
    ------
    FleetError
        A missing models folder, no records, a record named twice, an output folder
        that is a file or holds the summary of fleet identify.
    """
    t0 = time.monotonic()
    folder_models = os.fspath(models)
    if not os.path.isdir(folder_models):
        what = "is a file" if os.path.exists(folder_models) else "does not exist"
        raise FleetError(f"--models {folder_models} {what}; expected the folder of the axes' models "
                         f"(<axis>.toml, as fleet identify writes into DIR/{MODELS})")
    groups = group_records(records)
    folder = os.fspath(out)
    if os.path.exists(folder) and not os.path.isdir(folder):
        raise FleetError(f"--out {folder} is a file; expected a folder (created when missing)")
    tracks = os.path.join(folder, TRACKS)
    summary = os.path.join(folder, SUMMARY)
    old = {r["axis"]: r for r in _previous(summary, "track")}
    io.make_folder(tracks)
    order = {axis: i for i, axis in enumerate(groups)}
    rows: dict[str, dict[str, Any]] = {}
    futures: dict[Any, str] = {}
    for axis, paths in groups.items():
        model = os.path.join(folder_models, f"{axis}.toml")
        track = os.path.join(tracks, f"{axis}.parquet")
        inputs = [(os.path.abspath(model), _hash_or_none(model))] + [(os.path.abspath(p), _hash_or_none(p))
                                                                     for p in paths]
        before = old.get(axis)
        if before and before["status"] == "ok" and before["key"] == _key("track", options, inputs) \
                and os.path.isfile(track):
            rows[axis] = dict(before, reused=True)
            continue
        futures[client.submit(track_axis, axis, paths, model, track, options, pure=False)] = axis
    done = reused = len(rows)
    if progress is not None and done:
        progress(done, len(groups))
    with _summary_writer(summary, "track", TRACK_COLUMNS, order) as update:
        if not futures:
            update(list(rows.values()), True)
        for axis, result, error in _gather(client, futures):
            if error is not None:
                paths = groups[axis]
                result = dict({c: None for c in TRACK_COLUMNS}, axis=axis, records=len(paths),
                              first_record=paths[0], last_record=paths[-1], status="failed", reused=False,
                              alarm=False, error=f"the task failed on the cluster: {_one_line(error, paths)}")
            if result["status"] != "ok":
                io.remove_file(os.path.join(tracks, f"{axis}.parquet"))
            rows[axis] = result
            done += 1
            if progress is not None:
                progress(done, len(groups))
            update(list(rows.values()), done == len(groups))
    flat = [rows[a] for a in groups if a in rows]
    return FleetRun(rows=flat, axes=len(groups), reused=reused, failed=sum(r["status"] != "ok" for r in flat),
                    seconds=time.monotonic() - t0, workers=_workers(client), summary=summary)


# ---------------------------------------------------------------------------------------
# The cluster

@contextlib.contextmanager
def dask_client(scheduler: Optional[str] = None, workers: Optional[int] = None,
                timeout: Optional[float] = None) -> Iterator[Client]:
    """A Dask distributed client: on an embedded local cluster, or on a running one.

    Parameters
    ----------
    scheduler : str, optional
        The scheduler's address (``tcp://host:8786``). None starts a
        :class:`distributed.LocalCluster` of worker processes on 127.0.0.1, one
        thread each, without a dashboard, closed on the way out.
    workers : int, optional
        The local cluster's worker processes (default: one per core); refused with
        ``scheduler``.
    timeout : float, optional
        Seconds to wait for the scheduler, and for its first worker (default
        :data:`CONNECT_TIMEOUT`).

    Yields
    ------
    distributed.Client
        The connected client.

    Raises
    ------
    FleetError
        The scheduler cannot be reached in ``timeout`` seconds, has no worker, or the
        address is not one; ``workers`` with ``scheduler``.
    """
    from distributed import Client, LocalCluster

    if scheduler is None:
        n = int(workers) if workers is not None else (os.cpu_count() or 1)
        if n < 1:
            raise FleetError(f"--workers must be >= 1, got {n}")
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=None, silence_logs=logging.ERROR)
        try:
            client = Client(cluster)
            try:
                yield client
            finally:
                client.close()
        finally:
            cluster.close()
        return
    if workers is not None:
        raise FleetError("--workers sets the embedded local cluster's size; with --scheduler the cluster's own "
                         "workers run the tasks (leave out one of them)")
    address = scheduler.strip()
    timeout = CONNECT_TIMEOUT if timeout is None else float(timeout)
    try:
        client = Client(address, timeout=timeout)
    except OSError as exc:
        raise FleetError(f"cannot reach the Dask scheduler {address} (waited {timeout:g} s: "
                         f"{' '.join(str(exc).split())}); start one with `dask scheduler` and `dask worker "
                         f"{address}`, or leave out --scheduler for a local cluster") from None
    except (ValueError, TypeError) as exc:
        raise FleetError(f"--scheduler {address!r} is not a scheduler's address ({' '.join(str(exc).split())}); "
                         "expected one such as tcp://host:8786") from None
    try:
        try:
            client.wait_for_workers(1, timeout=timeout)
        except (TimeoutError, OSError):
            raise FleetError(f"the Dask scheduler {address} has no worker (waited {timeout:g} s); start one with "
                             f"`dask worker {address}`") from None
        yield client
    finally:
        client.close()
