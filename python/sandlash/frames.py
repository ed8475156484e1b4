"""Records as tables: the column names of sandlash's records, DataFrames, and
:class:`Record` (u, y and t of one record, built from arrays or a DataFrame).

The names are the ones the CSV files use, so that a DataFrame and a file of the same
result have the same columns: :func:`trajectory_columns` (what ``sandlash simulate``
writes), :func:`estimate_columns` (``sandlash estimate``), :func:`track_columns`
(``sandlash track``). :mod:`sandlash.io` writes these columns; the ``to_frame()``
methods of :class:`~sandlash.Trajectory`, :class:`~sandlash.Estimate` and
:class:`~sandlash.Track` put them into a pandas (or polars) DataFrame.

pandas and polars are optional (``pip install sandlash[pandas]``): nothing here imports
them until a DataFrame is asked for. :meth:`Record.from_frame` reads any table that
has ``.columns`` and gives each column by name (a pandas or polars DataFrame, or a
dict of arrays), so it needs neither.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Any, Mapping, Optional, Sequence, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _checks

if TYPE_CHECKING:  # pragma: no cover
    from .model import SandwichSystem

__all__ = ["Record", "state_columns", "output_columns", "trajectory_columns", "estimate_columns", "track_header",
           "track_columns", "to_frame", "output_names", "record_signals"]

#: How close (relative) a record's time step must be to the sample time it is used with.
DT_TOLERANCE = 1e-6


def state_columns(prefix: str, system: SandwichSystem) -> list[str]:
    """The column names of a record's states, with a prefix.

    Parameters
    ----------
    prefix : str
        ``"x"`` for the states (``x1_1 .. x2_n2``), ``"clean_x"``, ``"xhat"``,
        ``"std"``: the prefix replaces the ``x`` of each state's name.
    system : SandwichSystem
        Gives the states' names (:attr:`SandwichSystem.state_names`).

    Returns
    -------
    list of str
        One name per state, in the order of x = [x1; x2].
    """
    # "x1_1" -> prefix + "1_1": x1_1 (prefix "x"), clean_x1_1, xhat1_1, std1_1
    return [prefix + name[1:] for name in system.state_names]


def output_columns(system: SandwichSystem) -> list[str]:
    """The column names of a record's outputs.

    Parameters
    ----------
    system : SandwichSystem
        Gives the number of outputs p.

    Returns
    -------
    list of str
        ``["y"]`` when p = 1, else ``["y_1", ..., "y_p"]`` (the L1-side outputs first).
    """
    return ["y"] if system.p == 1 else [f"y_{i + 1}" for i in range(system.p)]


def _rows(a: ArrayLike, N: int, width: int, field: str) -> NDArray[Any]:
    a = np.asarray(a)
    if a.ndim == 1 and width == 1:
        a = a[:, None]
    if a.shape != (N, width):
        raise ValueError(f"{field} has shape {a.shape}, expected ({N}, {width}) for this system")
    return a


def trajectory_columns(traj: Any, system: SandwichSystem) -> tuple[list[str], list[NDArray[np.generic]]]:
    """The columns of a simulated record (what :func:`sandlash.io.write_trajectory`
    writes).

    ``k, t, u``; ``y`` (p = 1) or ``y_1 .. y_p``; the states ``x1_1 .. x1_n1,
    x2_1 .. x2_n2``; the clean states ``clean_x1_1 .. clean_x2_n2``; ``o, v, zone``.

    Parameters
    ----------
    traj : Trajectory
        The simulated record; its y, x and x_clean must fit ``system``'s p and n.
    system : SandwichSystem
        The system it was simulated with.

    Returns
    -------
    header : list of str
        The column names above, in that order.
    columns : list of ndarray, each (N,)
        One per name: k as integers, floats for the signals and states, zone as
        integers.
    """
    N = traj.u.shape[0]
    y = _rows(traj.y, N, system.p, "traj.y")
    x = _rows(traj.x, N, system.n, "traj.x")
    xc = _rows(traj.x_clean, N, system.n, "traj.x_clean")
    header = ["k", "t", "u"] + output_columns(system) + state_columns("x", system) \
        + state_columns("clean_x", system) + ["o", "v", "zone"]
    columns = [np.arange(N), traj.t, traj.u] + list(y.T) + list(x.T) + list(xc.T) \
        + [traj.o, traj.v, np.asarray(traj.zone).astype(np.int64)]
    return header, columns


def estimate_columns(est: Any, system: SandwichSystem,
                     t: Optional[ArrayLike]) -> tuple[list[str], list[NDArray[np.generic]]]:
    """The columns of a filter run (what :func:`sandlash.io.write_estimate` writes).

    ``k, t``; the estimates ``xhat1_1 .. xhat1_n1, xhat2_1 .. xhat2_n2``; their standard
    deviations ``std1_1 .. std2_n2`` (square roots of the diagonal of P, ``est.std``);
    ``zone, v`` (v̂, or ô for "kf"); ``updated`` (1 where the measurement update was
    applied, else 0).

    Parameters
    ----------
    est : Estimate
        The filter's result; its x and std must fit ``system``'s n.
    system : SandwichSystem
        The model the filter used.
    t : array_like, (N,), or None
        The time of each row; None means ``k * system.dt``.

    Returns
    -------
    header : list of str
        The column names above, in that order.
    columns : list of ndarray, each (N,)
        One per name: k and zone as integers, ``updated`` as booleans, floats
        otherwise.
    """
    N = est.x.shape[0]
    x = _rows(est.x, N, system.n, "est.x")
    std = _rows(est.std, N, system.n, "est.std")
    t = np.arange(N) * system.dt if t is None else np.asarray(t, dtype=np.float64)
    if t.shape != (N,):
        raise ValueError(f"t has shape {t.shape}, expected ({N},) like the estimate")
    header = ["k", "t"] + state_columns("xhat", system) + state_columns("std", system) + ["zone", "v", "updated"]
    columns = [np.arange(N), t] + list(x.T) + list(std.T) \
        + [np.asarray(est.zone).astype(np.int64), est.v, np.asarray(est.updated, dtype=bool)]
    return header, columns


def track_header(track_m2: bool, alarm: bool) -> list[str]:
    """The column names of a tracked backlash (what ``sandlash track`` writes).

    Parameters
    ----------
    track_m2 : bool
        Whether m2 was tracked (adds ``m2, m2_std``).
    alarm : bool
        Whether an alarm width was given (adds ``alarm``).

    Returns
    -------
    list of str
        ``k, t, d1, d1_std, d2, d2_std``, (``m2, m2_std``), ``gap, gap_std``,
        (``alarm``).
    """
    return ["k", "t", "d1", "d1_std", "d2", "d2_std"] + (["m2", "m2_std"] if track_m2 else []) \
        + ["gap", "gap_std"] + (["alarm"] if alarm else [])


def track_columns(track: Any, alarm: Optional[float] = None,
                  sigmas: float = 2.0) -> tuple[list[str], list[NDArray[np.generic]]]:
    """The columns of a tracked backlash, as ``sandlash track`` writes them.

    Parameters
    ----------
    track : Track
        The tracker's result (:func:`sandlash.track`); m2's columns come when m2 was
        tracked (``"m2" in track.tracked``).
    alarm : float, optional
        The alarm width of the gap: adds the column ``alarm``, True from the first
        step whose lower bound ``gap - sigmas gap_std`` exceeds it on (the step
        :func:`sandlash.first_alarm` names); None (default) adds no column.
    sigmas : float, default 2.0
        How many standard deviations below the gap the alarm's bound lies, >= 0.

    Returns
    -------
    header : list of str
        :func:`track_header`'s names.
    columns : list of ndarray, each (N,)
        One per name: k as integers, ``alarm`` as booleans, floats otherwise.
    """
    m2 = "m2" in tuple(track.tracked)
    N = track.t.shape[0]
    columns: list[NDArray[Any]] = [np.arange(N), track.t, track.d1, track.d1_std, track.d2, track.d2_std]
    if m2:
        columns += [track.m2, track.m2_std]
    columns += [track.gap, track.gap_std]
    if alarm is not None:
        width, sig = float(alarm), float(sigmas)
        if not (math.isfinite(width) and math.isfinite(sig) and sig >= 0):
            raise ValueError(f"alarm must be a finite width and sigmas a finite number >= 0, got {alarm!r} and "
                             f"{sigmas!r}")
        above = np.flatnonzero(track.gap - sig * track.gap_std > width)
        k = np.arange(N)
        columns.append(k >= int(above[0]) if above.size else np.zeros(N, dtype=bool))
    return track_header(m2, alarm is not None), columns


def to_frame(header: Sequence[str], columns: Sequence[ArrayLike], *, polars: bool = False) -> Any:
    """A DataFrame of named columns.

    Parameters
    ----------
    header : sequence of str
        The column names.
    columns : sequence of array_like, each (N,)
        The columns, one per name; their dtypes are kept (integers, booleans, floats).
    polars : bool, default False
        A polars DataFrame instead of a pandas one.

    Returns
    -------
    pandas.DataFrame or polars.DataFrame
        One column per name, in the order given (pandas: a default RangeIndex, the
        step k is the column ``k`` where there is one).

    Raises
    ------
    ImportError
        When pandas (or, with ``polars``, polars) is not installed, saying how to
        install it.
    """
    data = {name: np.asarray(col) for name, col in zip(header, columns)}
    if polars:
        try:
            import polars as pl
        except ImportError:
            raise ImportError("to_frame(polars=True) needs polars: pip install polars (or sandlash[polars])") from None
        return pl.DataFrame(data)
    try:
        import pandas as pd
    except ImportError:
        raise ImportError("to_frame() needs pandas: pip install pandas (or sandlash[pandas])") from None
    return pd.DataFrame(data, columns=list(header))


def _column_names(frame: Any) -> list[Any]:
    if isinstance(frame, Mapping):
        return list(frame.keys())
    if hasattr(frame, "columns"):
        return list(frame.columns)
    raise ValueError(f"expected a DataFrame (pandas or polars) or a dict of columns, got {type(frame).__name__}")


def _listed(names: Sequence[Any]) -> str:
    return ", ".join(repr(n) for n in names) if names else "no columns"


def _frame_column(frame: Any, names: list[Any], name: Any, what: str, where: str) -> NDArray[Any]:
    """One column of a table as a numpy array (pandas' missing values as NaN)."""
    if name not in names:
        raise ValueError(f"{where}: no column {name!r} ({what}); the frame has {_listed(names)}")
    if names.count(name) > 1:
        raise ValueError(f"{where}: the column {name!r} appears {names.count(name)} times; keep one")
    col = frame[name]
    if hasattr(col, "to_numpy"):
        try:  # pandas: a nullable column's missing values (pd.NA) become NaN
            return np.asarray(col.to_numpy(dtype=np.float64, na_value=np.nan))
        except TypeError:  # polars' to_numpy takes no dtype: nulls become NaN in a float column
            return np.asarray(col.to_numpy())
        except ValueError:  # text that is not a number: found below, by row
            return np.asarray(col.to_numpy(), dtype=object)
    return np.asarray(col)


def _numbers(a: NDArray[Any], name: Any, what: str, where: str, *, missing_ok: bool) -> NDArray[np.float64]:
    """The column as float64, naming the first row that is not a number (or, unless
    ``missing_ok``, not finite)."""
    if a.ndim != 1:
        raise ValueError(f"{where}: the column {name!r} has shape {a.shape}, expected one value per row")
    if a.dtype.kind == "b":
        raise ValueError(f"{where}: the column {name!r} ({what}) holds booleans, expected numbers")
    if a.dtype.kind in "iuf":
        out = a.astype(np.float64)
    else:
        out = np.empty(a.shape[0])
        for i, v in enumerate(a.tolist()):
            if v is None or (missing_ok and isinstance(v, str) and not v.strip()):
                out[i] = np.nan
                continue
            if isinstance(v, (bool, str, bytes)) or not isinstance(v, (int, float, np.number)):
                raise ValueError(f"{where}: the column {name!r} ({what}), row {i}: {v!r} is not a number")
            out[i] = float(v)
    bad = ~np.isfinite(out) & (~np.isnan(out) if missing_ok else True)
    if bad.any():
        i = int(np.argmax(bad))
        expected = "a finite number or NaN (missing)" if missing_ok else "a finite number"
        raise ValueError(f"{where}: the column {name!r} ({what}), row {i}: {out[i]} is not {expected}")
    return np.ascontiguousarray(out)


def output_names(names: Sequence[Any], y: Union[None, Any, Sequence[Any]], where: str, table: str) -> list[Any]:
    """The output columns of a record's table.

    Parameters
    ----------
    names : sequence
        The table's column names.
    y : str, sequence of str, or None
        The columns given; None finds them: ``y``, or ``y_1 .. y_p`` numbered from 1
        without a gap (as the CSV files name them).
    where : str
        How the messages name the record (a file, "the frame").
    table : str
        How the messages name the table ("the frame", "the file").

    Returns
    -------
    list
        The output columns, the L1-side ones first (not checked to exist when given).

    Raises
    ------
    ValueError
        When y is None and the table has both ``y`` and ``y_1``, has ``y_1 .. y_p``
        with a gap, or has neither (listing its columns); when y names no column.
    """
    if y is None:
        numbered = sorted(int(str(c)[2:]) for c in names if isinstance(c, str) and c.startswith("y_")
                          and c[2:].isdigit() and c[2] != "0")
        if "y" in names and numbered:
            raise ValueError(f"{where}: both 'y' and 'y_1' .. are present; give y= to say which are the outputs "
                             f"({table} has {_listed(names)})")
        if numbered:
            gap = next(j for j in range(1, len(numbered) + 2) if j not in numbered)
            if numbered != list(range(1, len(numbered) + 1)):
                raise ValueError(f"{where}: the output columns are {', '.join(f'y_{j}' for j in numbered)}: y_{gap} "
                                 f"is missing (the columns y_1 .. y_p are numbered from 1); or give y=")
            return [f"y_{j}" for j in numbered]
        if "y" in names:
            return ["y"]
        raise ValueError(f"{where}: no column 'y' (the measured output; 'y_1' .. 'y_p' are accepted too, or name the "
                         f"columns with y=); {table} has {_listed(names)}")
    if isinstance(y, (str, bytes)) or not isinstance(y, Sequence):
        return [y]
    if not y:
        raise ValueError(f"{where}: y names no column; expected one or more output columns")
    return list(y)


@dataclasses.dataclass(frozen=True, init=False)
class Record:
    """A record of one axis: the input u, the measured outputs y and (optionally) the
    time t of each sample. Arrays are read-only; row k is time step k.

    What :func:`sandlash.simulate` (its u), :func:`sandlash.estimate`,
    :func:`sandlash.track` and :func:`sandlash.identify.identify` take in place of
    u and y: ``estimate(system, record, method="mkf")``, ``identify(record,
    orders=(2, 2))`` (the sample time from t). Built from arrays, from a DataFrame
    (:meth:`from_frame`) or from a file (``sandlash.Record.from_file``, which reads
    through :mod:`sandlash.io`). Each parameter is also the field of that name.

    Parameters
    ----------
    u : array_like, (N,)
        The input, finite.
    y : array_like, (N, p) or (N,)
        The measurements (the L1-side outputs first); NaN marks a missing one. Stored
        as (N, p).
    t : array_like, (N,), optional
        The time of each sample, finite and rising; None (default) when the record has
        none.
    name : str, default "the record"
        How messages name the record (a file's name, an axis).
    """

    u: NDArray[np.float64]
    y: NDArray[np.float64]
    t: Optional[NDArray[np.float64]]
    name: str

    def __init__(self, u: ArrayLike, y: ArrayLike, t: Optional[ArrayLike] = None, name: str = "the record") -> None:
        name = str(name)
        uu = _checks.signal(u, f"{name}: u")
        yy = np.asarray(y)
        p = yy.shape[1] if yy.ndim == 2 else 1
        yy = _checks.outputs(y, uu.shape[0], p, field=f"{name}: y")
        tt = None
        if t is not None:
            tt = _checks.signal(t, f"{name}: t")
            if tt.shape != uu.shape:
                raise ValueError(f"{name}: t has {tt.shape[0]} rows but u has {uu.shape[0]}")
            steps = np.diff(tt)
            falling = np.flatnonzero(~(steps > 0))
            if falling.size:
                i = int(falling[0]) + 1
                raise ValueError(f"{name}: t[{i}] = {float(tt[i])!r} after t[{i - 1}] = {float(tt[i - 1])!r}: "
                                 f"expected t to rise from row to row")
        object.__setattr__(self, "u", uu)
        object.__setattr__(self, "y", yy)
        object.__setattr__(self, "t", tt)
        object.__setattr__(self, "name", name)
        for a in (uu, yy, tt):
            if a is not None:
                a.setflags(write=False)

    @property
    def steps(self) -> int:
        """The number of samples N."""
        return int(self.u.shape[0])

    @property
    def p(self) -> int:
        """The number of outputs (columns of ``y``)."""
        return int(self.y.shape[1])

    @property
    def dt(self) -> Optional[float]:
        """The sample time from ``t``: its mean step, to 12 significant digits; None
        when the record has no t (or one row). A t that does not step evenly (every
        step within 1e-6 of the first) raises ValueError naming the first row whose step
        differs."""
        t = self.t
        if t is None or t.shape[0] < 2:
            return None
        steps = np.diff(t)
        tol = DT_TOLERANCE * steps[0] + 8 * np.finfo(float).eps * float(np.max(np.abs(t)))
        bad = np.flatnonzero(np.abs(steps - steps[0]) > tol)
        if bad.size:
            i = int(bad[0]) + 1
            raise ValueError(f"{self.name}: t is not evenly spaced: it steps by {steps[0]:.12g} to row 1 but by "
                             f"{steps[i - 1]:.12g} to row {i} (a uniform sample time is needed)")
        return float(f"{(t[-1] - t[0]) / (t.shape[0] - 1):.12g}")

    def check_dt(self, dt: float, what: str = "the system's sample time dt") -> None:
        """Refuses a record whose ``t`` does not step by ``dt`` (to 1e-6 of it); a
        record without t passes.

        Parameters
        ----------
        dt : float
            The sample time the record is used with (> 0).
        what : str, optional
            How the message names ``dt``.

        Raises
        ------
        ValueError
            When t is uneven, or steps by another sample time (naming both).
        """
        own = self.dt
        if own is not None and abs(own - dt) > DT_TOLERANCE * dt:
            raise ValueError(f"{self.name}: t steps by {own:.12g}, but {what} is {dt!r}; expected t(k) = t(0) + k dt "
                             f"(a record sampled at another rate needs a system with that dt)")

    @classmethod
    def from_frame(cls, frame: Any, u: Any = "u", y: Union[None, Any, Sequence[Any]] = None,
                   t: Optional[Any] = None, name: str = "the frame") -> Record:
        """A record from the columns of a DataFrame (pandas or polars) or a dict of
        arrays.

        Parameters
        ----------
        frame : pandas.DataFrame, polars.DataFrame or dict
            The table; other columns are ignored.
        u : str, default "u"
            The input's column (every value a finite number).
        y : str or sequence of str, optional
            The output columns, the L1-side ones first (NaN or a missing value: a
            missing measurement). Default: ``y``, or ``y_1 .. y_p`` (numbered from 1
            without a gap), as the CSV files name them.
        t : str, optional
            The time's column (finite, rising); default ``t`` when the frame has one,
            else no time.
        name : str, default "the frame"
            How messages name the record.

        Returns
        -------
        Record
            u, y (N, p) and t from those columns.

        Raises
        ------
        ValueError
            For a missing column (naming it and listing the columns the frame has), a
            column given twice, a value that is not a number (naming the column and
            the row), a non-finite u or t, a t that does not rise.
        """
        names = _column_names(frame)
        y_names = output_names(names, y, name, "the frame")
        if t is None:
            t = "t" if "t" in names else None
        uu = _numbers(_frame_column(frame, names, u, "the input", name), u, "the input", name, missing_ok=False)
        ys = [_numbers(_frame_column(frame, names, c, "a measured output", name), c, "a measured output", name,
                       missing_ok=True) for c in y_names]
        tt = None if t is None else _numbers(_frame_column(frame, names, t, "the time", name), t, "the time", name,
                                             missing_ok=False)
        return cls(uu, np.column_stack(ys), tt, name=name)

    def to_frame(self, *, polars: bool = False) -> Any:
        """The record as a DataFrame with the CSV files' column names.

        Parameters
        ----------
        polars : bool, default False
            A polars DataFrame instead of a pandas one.

        Returns
        -------
        pandas.DataFrame or polars.DataFrame
            ``t`` (when the record has one), ``u``, then ``y`` (p = 1) or ``y_1 ..
            y_p``.
        """
        ys = ["y"] if self.p == 1 else [f"y_{j + 1}" for j in range(self.p)]
        header = (["t"] if self.t is not None else []) + ["u"] + ys
        columns = ([self.t] if self.t is not None else []) + [self.u] + list(self.y.T)
        return to_frame(header, columns, polars=polars)


def record_signals(u: Any, y: Any, dt: Optional[float] = None, *, what: str = "y") -> tuple[Any, Any]:
    """u and y of a call that takes either arrays or a :class:`Record` as u.

    Parameters
    ----------
    u : array_like or Record
        The input, or a record carrying u, y and t.
    y : array_like or None
        The measurements; must be None when ``u`` is a Record (it carries them).
    dt : float, optional
        The sample time the record's t must step by (:meth:`Record.check_dt`).
    what : str, default "y"
        How the message names the y argument.

    Returns
    -------
    u, y
        The record's arrays, or ``u`` and ``y`` as given.

    Raises
    ------
    ValueError
        For y given with a Record, y missing without one, or a record's t that does
        not step by ``dt``.
    """
    if not isinstance(u, Record):
        if y is None:
            raise ValueError(f"{what} is missing: give the measurements, or a sandlash.Record as u")
        return u, y
    if y is not None:
        hint = f" (to choose the method, pass it by keyword: method={y!r})" if isinstance(y, str) else ""
        raise ValueError(f"{what} is given besides a Record, which carries its own y; leave {what} out{hint}")
    if dt is not None:
        u.check_dt(dt)
    return u.u, u.y
