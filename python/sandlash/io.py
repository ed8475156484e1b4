"""Reading and writing files: CSV records and system TOML files.

This module is the only place where sandlash touches the file system. Everything else
takes and returns numpy arrays.

Records (CSV, or Parquet)
    Plain comma-separated text, UTF-8, one header line naming the columns (line 1),
    then one row per time step k. Floats are written with the shortest text that reads
    back to the same double (``repr``), integers as integers, booleans as 0/1 and NaN
    as an empty cell. A name ending in ``.parquet`` (:func:`is_parquet`) is a Parquet
    file with the same columns instead, read and written by every function here that
    takes a record (messages name its 1-based row). Both go through pyarrow: CSV rows
    are parsed by Arrow's streaming reader, the Python parser taking over wherever Arrow
    is in doubt (:func:`read_column_chunks`), and numbers are formatted by Arrow with
    ``repr``'s text (:func:`_rows_text`); docs/io.md.

    * :func:`write_trajectory` writes a simulation: ``k, t, u, y`` (``y_1 .. y_p`` when
      p > 1), ``x1_1 .. x1_n1, x2_1 .. x2_n2``, ``clean_x1_1 .. clean_x2_n2``,
      ``o, v, zone``.
    * :func:`write_estimate` writes a filter run: ``k, t, xhat1_1 .. xhat2_n2``,
      ``std1_1 .. std2_n2`` (square roots of the diagonal of P), ``zone, v, updated``.
    * :func:`read_data` reads a record for a given system: ``u`` and ``y`` (or
      ``y_1 .. y_p``) are needed, ``t``, the true states ``x1_* x2_*`` and the clean
      states ``clean_x1_* clean_x2_*`` are read when present; other columns are ignored.
      An empty or NaN ``y`` cell is a missing measurement.

System files (TOML)
    A :class:`~sandlash.scenarios.Scenario` -- the system, its prior, initial state,
    length and input generator -- as described in ``docs/system-toml.md``:
    :func:`load_scenario`, :func:`scenario_to_toml`, :func:`write_scenario`; an
    identified model with its standard errors as comments:
    :func:`identification_to_toml`, :func:`write_identified`.

Text, images and folders
    :func:`write_text` (tables, reports), :func:`write_png` (the pixels of a figure,
    which :func:`sandlash.plots.save_figure` draws), :func:`make_folder`.

Every problem with the content of a file raises :class:`InputError`, whose message names
the file, the line (1-based, the header is line 1) and column, or the TOML key, and
what was expected. Every file is written through :func:`atomic_write`: either the whole
new file is in place, or the old one (or none) is left untouched; standard output
(:data:`STDOUT`, ``"-"``), devices and FIFOs are written straight into instead, never
replaced. A folder of outputs is built with :func:`atomic_folder`: beside its name, and
renamed into place when complete.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import errno
import inspect
import math
import numbers
import os
import re
import shutil
import stat
import sys
import tempfile
from io import StringIO as _StringIO
from pathlib import Path
from typing import (IO, TYPE_CHECKING, Any, Callable, Collection, Generator, Iterable, Iterator, Optional, Sequence,
                    SupportsFloat, TypeVar, Union)

import numpy as np
from numpy.typing import ArrayLike, NDArray

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

from . import _core, frames
from ._checks import TooLargeError, disk_room, room
from .estimators import Estimate, StreamingFilter
from .inputs import GENERATORS, InputSpec
from .model import Backlash, LinearSubsystem, SandwichSystem, covariance
from .scenarios import Scenario, from_identification
from .simulate import Trajectory
from .track import StreamingTracker

if TYPE_CHECKING:
    from .identify import Identification

_T = TypeVar("_T")

__all__ = [
    "InputError",
    "one_line",
    "sample_time",
    "common_sample_time",
    "atomic_write",
    "write_text",
    "write_png",
    "make_folder",
    "atomic_folder",
    "check_output_folder",
    "is_special_output",
    "data_stdout",
    "STDOUT",
    "write_csv",
    "write_parquet",
    "is_parquet",
    "read_csv",
    "parse_number",
    "Data",
    "Record",
    "read_data",
    "read_u",
    "read_record",
    "trajectory_columns",
    "write_trajectory",
    "estimate_columns",
    "write_estimate",
    "load_scenario",
    "scenario_to_toml",
    "write_scenario",
    "identification_to_toml",
    "write_identified",
]

PathLike = Union[str, "os.PathLike[str]"]


class InputError(ValueError):
    """Bad input file content.

    ``str(e)`` always names the file and the row (1-based line number in the file, the
    header is line 1) and column, or the TOML key, and what was expected, e.g.
    ``data.csv, line 7, column 'u': 'abc' is not a number; expected a finite number``.

    Parameters
    ----------
    message : str
        What is wrong and what was expected.
    path : str or os.PathLike, optional
        The file; the message is prefixed with it (and with ``line`` and ``column``).
    line : int, optional
        1-based line number in the file.
    column : str, optional
        Name of the CSV column.
    key : str, optional
        The dotted TOML key (``"backlash.d2"``); it is part of ``message`` already.
    row : int, optional
        1-based data row of a Parquet record (which has no lines), written ``row N``.

    Attributes
    ----------
    path, line, column, key, row : as given (``path`` as a str)
    """

    def __init__(self, message: str, path: Optional[PathLike] = None, line: Optional[int] = None,
                 column: Optional[str] = None, key: Optional[str] = None, row: Optional[int] = None) -> None:
        self.path = None if path is None else os.fspath(path)
        self.line = line
        self.column = column
        self.key = key
        self.row = row
        where = [] if self.path is None else [str(self.path)]
        if line is not None:
            where.append(f"line {line}")
        if row is not None:
            where.append(f"row {row}")
        if column is not None:
            where.append(f"column {column!r}")
        super().__init__(f"{', '.join(where)}: {message}" if where else message)


# ---------------------------------------------------------------------------------------
# Atomic writes

#: The output name that means standard output (``--out -``).
STDOUT = "-"


def _current_umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


# Read once, at import: os.umask can only be read by setting it, which is not thread-safe.
_UMASK = _current_umask()

# Where STDOUT goes; None means sys.stdout at the time of the write (see data_stdout).
_data_stdout: Optional[IO[str]] = None


@contextlib.contextmanager
def data_stdout(stream: IO[str]) -> Iterator[None]:
    """Sends what is written to :data:`STDOUT` (``"-"``) to ``stream`` inside the block.

    The command line uses it to keep its messages off the data when an output is
    standard output: the messages go to stderr, the data to the original stdout.

    Parameters
    ----------
    stream : text file object
        The stream that ``"-"`` means inside the block (its ``buffer``, where it has
        one, for binary writes).

    Yields
    ------
    None
        Nothing; the redirection holds while the block runs.
    """
    global _data_stdout
    previous, _data_stdout = _data_stdout, stream
    try:
        yield
    finally:
        _data_stdout = previous


def _new_file_mode(path: str) -> int:
    """The permissions the written file gets: those of the file it replaces, else what
    ``open(path, "w")`` would give (0666 less the umask), not mkstemp's 0600."""
    try:
        return os.stat(path).st_mode & 0o7777
    except OSError:
        return 0o666 & ~_UMASK


_SPECIAL_FOLDERS = ("/dev/", "/proc/")


def check_output_room(path: PathLike, rows: int, columns: int, what: str) -> None:
    """Refuses, before any work, a CSV output of ``rows`` rows of ``columns`` cells that
    cannot fit where it is to be written: each cell takes at least 2 bytes (a digit and
    a separator), so a file system with less free space cannot hold it. Standard output
    and devices are not checked (they take any length).

    Parameters
    ----------
    path : str or os.PathLike
        The output as given.
    rows, columns : int
        Its size in cells.
    what : str
        What asks for it, for the message (``"--steps 100000000000"``).

    Raises
    ------
    TooLargeError
        When the file system holding ``path`` has less free space than the lower bound.
    """
    if is_special_output(path):
        return
    folder = os.path.dirname(os.path.abspath(os.fspath(path)))
    disk_room(folder, 2.0 * float(rows) * float(columns), f"{what} ({rows} rows of {columns} columns to {path})")


def is_special_output(path: PathLike) -> bool:
    """Whether an output is written straight into rather than replaced: standard output
    (``"-"``), or an existing target that is not a regular file (a character device such
    as ``/dev/null`` or ``/dev/full``, a FIFO, a terminal), or a path under ``/dev`` or
    ``/proc`` (``/dev/stdout``).

    Parameters
    ----------
    path : str or os.PathLike
        The output as given.

    Returns
    -------
    bool
        True for such an output; False for a regular file or a name that does not exist
        yet (those are written atomically). A folder is neither: writing a file there
        fails with :class:`IsADirectoryError`.
    """
    target = os.fspath(path)
    if target == STDOUT:
        return True
    if os.path.abspath(target).startswith(_SPECIAL_FOLDERS):
        return True
    try:
        st = os.stat(target)
    except OSError:
        return False
    return not (stat.S_ISREG(st.st_mode) or stat.S_ISDIR(st.st_mode))


def _os_error(exc: OSError, target: str) -> OSError:
    """The same error, its message naming the file the user asked for."""
    err = type(exc)(exc.errno, f"cannot write {target}: {exc.strerror or exc}")
    err.filename = target
    return err


@contextlib.contextmanager
def _direct_write(target: str, mode: str, text: dict[str, Any]) -> Iterator[IO]:
    """Writes straight into standard output, a device or a FIFO (no temporary file, no
    rename: renaming would replace the device with a regular file)."""
    if target == STDOUT:
        stream: Any = _data_stdout if _data_stdout is not None else sys.stdout
        if mode == "wb":
            stream = getattr(stream, "buffer", stream)
        try:
            yield stream
            stream.flush()
        except OSError as exc:
            raise _os_error(exc, "standard output") from None
        return
    try:
        f = open(target, "wb" if mode == "wb" else "w", **text)
    except OSError as exc:
        raise _os_error(exc, target) from None
    try:
        with f:
            yield f
            f.flush()
    except OSError as exc:
        raise _os_error(exc, target) from None


@contextlib.contextmanager
def atomic_write(path: PathLike, mode: str = "w") -> Iterator[IO]:
    """Writes a file all at once or not at all.

    Yields a file handle on a temporary file in the same folder as ``path`` (text files:
    UTF-8, ``newline=""`` so that what is written is what lands on disk). When the
    ``with`` block ends normally the file is flushed, fsynced and moved onto ``path``
    with :func:`os.replace` (atomic on POSIX and Windows); the new file keeps the
    permissions of the file it replaces. When the block raises (an error, or an
    interruption: ``KeyboardInterrupt`` and the command line's SIGTERM), the temporary
    file is deleted and the exception propagates: an existing file at ``path`` is left
    untouched and no file is created.

    A symbolic link is followed: the file it points to is replaced and the link stays.
    Only a regular file is ever replaced. Standard output (``path`` = ``"-"``), a device
    (``/dev/null``, ``/dev/full``, ``/dev/stdout``), a FIFO or any other existing
    non-regular file is written straight into (:func:`is_special_output`); there a
    failure part way can leave part of the output, and a write error such as ENOSPC of
    ``/dev/full`` raises :class:`OSError` naming the file.

    Parameters
    ----------
    path : str or os.PathLike
        The file to write. Its folder must exist.
    mode : {"w", "wt", "wb"}
        Text or binary.

    Yields
    ------
    file object
        The open temporary file (text or binary as ``mode`` says) to write into.

    Raises
    ------
    IsADirectoryError
        ``path`` is a folder, or a name that ends in a separator (``out/``).
    OSError
        The file cannot be created or written (the message names ``path``).

    Examples
    --------
    >>> with atomic_write("out.txt") as f:     # doctest: +SKIP
    ...     f.write("all or nothing\\n")
    """
    if mode not in ("w", "wt", "wb"):
        raise ValueError(f"mode must be 'w', 'wt' or 'wb', got {mode!r}")
    given = os.fspath(path)
    text: dict[str, Any] = {} if mode == "wb" else {"encoding": "utf-8", "newline": ""}
    if not given:
        raise FileNotFoundError(errno.ENOENT, "cannot write a file with an empty name", given)
    if os.path.isdir(given):
        raise IsADirectoryError(errno.EISDIR, f"cannot write {given}: it is a folder; expected a file name", given)
    if given.endswith(("/", os.sep)) or os.path.basename(given) in (".", ".."):
        # the name of a folder: resolving it would strip the '/' and write a file
        raise IsADirectoryError(errno.EISDIR, f"cannot write {given}: the name ends as a folder's does; expected a "
                                              f"file name", given)
    if is_special_output(given):
        with _direct_write(given, mode, text) as f:
            yield f
        return
    target = os.path.realpath(given)  # through symbolic links: replace the file, keep the link
    folder = os.path.dirname(target)
    try:
        tmp = tempfile.NamedTemporaryFile(mode="wb" if mode == "wb" else "w", dir=folder,
                                          prefix="." + os.path.basename(target) + ".", suffix=".tmp",
                                          delete=False, **text)
    except OSError as exc:
        # name the file the user asked for, not the temporary one
        raise _os_error(exc, given) from None
    try:
        try:
            with tmp:
                yield tmp
                tmp.flush()
                os.fsync(tmp.fileno())
            os.chmod(tmp.name, _new_file_mode(target))
            os.replace(tmp.name, target)
        except OSError as exc:
            raise _os_error(exc, given) from None
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp.name)
        raise
    _fsync_folder(folder)


def write_text(path: PathLike, text: str) -> Path:
    """Writes a text file (UTF-8, the text as it is), atomically.

    Parameters
    ----------
    path : str or os.PathLike
        The file to write; its folder must exist.
    text : str
        The whole content.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    with atomic_write(path) as f:
        f.write(text)
    return Path(path)


def write_png(path: PathLike, image: ArrayLike, *, colors: Optional[int] = None) -> Path:
    """Writes an image as a PNG file, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        The file to write; its folder must exist.
    image : (H, W, 3) or (H, W, 4) uint8 array
        RGB or RGBA pixels, row 0 at the top.
    colors : int, optional
        Write a palette PNG of at most this many colours (median cut; RGB images
        only) instead of full colour.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    from PIL import Image

    a = np.asarray(image)
    if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] not in (3, 4):
        raise ValueError(f"image must be an (H, W, 3) or (H, W, 4) uint8 array, got {a.dtype} {a.shape}")
    img = Image.fromarray(a)
    if colors is not None:
        img = img.quantize(colors=int(colors), method=Image.Quantize.MEDIANCUT)
    with atomic_write(path, "wb") as fh:
        img.save(fh, format="png")
    return Path(path)


def check_output_folder(path: PathLike, names: Optional[Collection[str]] = None) -> None:
    """Refuses an output folder that :func:`atomic_folder` could not put in place
    without losing something.

    Parameters
    ----------
    path : str or os.PathLike
        The folder to be written.
    names : collection of str, optional
        The names of the files the writer puts there. An existing folder holding only
        such files (a previous run's output) may be replaced; None allows only an empty
        one.

    Raises
    ------
    FileExistsError
        ``path`` is a file (or another non-folder), or an existing folder that holds
        something not in ``names`` (the message names one such entry).
    """
    target = os.fspath(path)
    if os.path.lexists(target) and not os.path.isdir(target):
        raise FileExistsError(errno.EEXIST, f"cannot write the folder {target}: it exists and is a file, "
                                            f"not a folder; give a folder name", target)
    if os.path.isdir(target):
        allowed = set(names or ())
        foreign = sorted(e for e in os.listdir(target) if e not in allowed
                         or not os.path.isfile(os.path.join(target, e)))
        if foreign:
            raise FileExistsError(errno.EEXIST, f"cannot write the folder {target}: it holds {foreign[0]!r}"
                                                f"{f' and {len(foreign) - 1} more' if len(foreign) > 1 else ''}, "
                                                f"which this command does not write; an existing folder is replaced "
                                                f"whole only when it holds nothing but a previous run's output: give "
                                                f"a new or empty folder", target)


@contextlib.contextmanager
def atomic_folder(path: PathLike, names: Optional[Collection[str]] = None) -> Iterator[Path]:
    """Builds a folder of outputs all at once or not at all.

    Yields a new hidden folder beside ``path`` (``.NAME.*.tmp``) to write the files
    into. When the ``with`` block ends normally the folder is renamed to ``path``; an
    existing folder at ``path`` is replaced whole (moved aside, the new one renamed in,
    the old one deleted), which :func:`check_output_folder` allows only when it holds
    nothing but files named in ``names``. When the block raises (an error or an
    interruption) the hidden folder is deleted and ``path`` is left as it was.

    Parameters
    ----------
    path : str or os.PathLike
        The folder to create or replace; missing parent folders are created.
    names : collection of str, optional
        The file names the block writes (see :func:`check_output_folder`).

    Yields
    ------
    pathlib.Path
        The hidden folder to write into.

    Raises
    ------
    FileExistsError
        As :func:`check_output_folder`, before anything is written.
    """
    target = os.path.abspath(os.fspath(path))
    check_output_folder(target, names)
    parent, base = os.path.split(target)
    try:
        os.makedirs(parent, exist_ok=True)
        tmp = tempfile.mkdtemp(prefix=f".{base}.", suffix=".tmp", dir=parent)
    except OSError as exc:
        raise _os_error(exc, os.fspath(path)) from None
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o777 & ~_UMASK)  # mkdtemp gives 0700; a folder gets what mkdir gives
        check_output_folder(target, names)  # nothing of the user's appeared meanwhile
        if os.path.isdir(target):
            old = tempfile.mkdtemp(prefix=f".{base}.", suffix=".old", dir=parent)
            os.rename(target, os.path.join(old, base))
            try:
                os.rename(tmp, target)
            except BaseException:
                os.rename(os.path.join(old, base), target)
                raise
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.rename(tmp, target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    _fsync_folder(parent)


def make_folder(path: PathLike) -> Path:
    """Creates a folder and its missing parents (nothing happens if it exists).

    Parameters
    ----------
    path : str or os.PathLike
        The folder.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    folder = Path(path)
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def _fsync_folder(folder: str) -> None:
    """Makes the rename itself durable (POSIX; a no-op where folders cannot be opened)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


# ---------------------------------------------------------------------------------------
# CSV

def _format_column(column: ArrayLike, name: str) -> list[str]:
    a = np.asarray(column)
    if a.ndim != 1:
        raise ValueError(f"column {name!r} must be one-dimensional, got shape {a.shape}")
    kind = a.dtype.kind
    if kind == "b":
        return ["1" if v else "0" for v in a.tolist()]
    if kind in "iu":
        return [str(v) for v in a.tolist()]
    if kind == "f":
        return ["" if v != v else repr(v) for v in a.tolist()]
    if kind in "USO":
        return [_format_cell(v, name) for v in a.tolist()]
    raise ValueError(f"column {name!r} has dtype {a.dtype}; expected numbers, booleans or strings")


def _format_cell(v: Any, name: str) -> str:
    if v is None:
        return ""
    if isinstance(v, (bool, np.bool_)):
        return "1" if v else "0"
    if isinstance(v, numbers.Integral):
        return str(int(v))
    if isinstance(v, numbers.Real):
        v = float(v)
        return "" if v != v else repr(v)
    if isinstance(v, str):
        return v
    raise ValueError(f"column {name!r} holds {type(v).__name__} {v!r}; expected numbers, booleans or strings")


# The fast path of the CSV writer: Arrow turns a column of numbers into text in C++
# (its shortest round-trip digits, the digits repr gives: a double has one shortest
# decimal form that reads back to it, the nearest one when several are as short), and
# three vectorised repairs give repr's layout. repr writes a point in every positional
# number (1.0, Arrow: 1) and at least two exponent digits (1e-07, Arrow: 1e-7); the two
# place the point differently between 1e-6 and 1e-4 and between 1e10 and 1e16, where
# the cells are written by repr itself (with a margin round each bound).
_REPR_ONLY = ((9e-7, 1.1e-4), (9e9, 1.1e16))
# rows formatted at a time by write_csv (the text of a slice is held, not the file's)
_WRITE_ROWS = 65536


def _arrow_cells(a: NDArray[Any]) -> Any:
    """The cells of a number or boolean column as :func:`_format_column` writes them, as
    an Arrow string array."""
    import pyarrow as pa
    import pyarrow.compute as pc

    kind = a.dtype.kind
    if kind == "b":
        return pc.cast(pa.array(a.astype(np.int8)), pa.string())
    if kind in "iu":
        return pc.cast(pa.array(a), pa.string())
    v = np.ascontiguousarray(a, dtype=np.float64)
    cells = pc.cast(pa.array(v), pa.string())
    size = np.abs(v)
    with np.errstate(invalid="ignore"):
        whole = (v == np.floor(v)) & (size < _REPR_ONLY[1][0])  # positional without a point in Arrow's text
        small = (size > 0) & (size < _REPR_ONLY[0][0])  # exponent written with one digit in Arrow's text
    if whole.any():
        cells = pc.if_else(pa.array(whole), pc.binary_join_element_wise(cells, ".0", ""), cells)
    if small.any():
        mask = pa.array(small)
        padded = pc.replace_substring_regex(cells.filter(mask), r"e([+-])([0-9])$", r"e\10\2")  # \1, "0", \2
        cells = pc.replace_with_mask(cells, mask, padded)
    by_repr = np.zeros(v.shape, dtype=bool)
    for low, high in _REPR_ONLY:
        by_repr |= (size >= low) & (size < high)
    missing = np.isnan(v)
    if missing.any():
        cells = pc.if_else(pa.array(missing), "", cells)
    if by_repr.any():
        cells = pc.replace_with_mask(cells, pa.array(by_repr), pa.array([repr(x) for x in v[by_repr].tolist()],
                                                                         pa.string()))
    return cells


def _rows_text(header: Sequence[str], columns: Sequence[ArrayLike]) -> str:
    """The data rows of a CSV file as :func:`write_csv` writes them (each ending in a
    line break): by Arrow where every column holds numbers or booleans, else by
    :func:`_format_column` and :mod:`csv`. Raises ValueError as :func:`write_csv`."""
    if len(columns) != len(header):
        raise ValueError(f"{len(header)} column names but {len(columns)} columns")
    arrays = [np.asarray(c) for c in columns]
    for h, a in zip(header, arrays):
        if a.ndim != 1:
            raise ValueError(f"column {h!r} must be one-dimensional, got shape {a.shape}")
    lengths = {a.shape[0] for a in arrays}
    if len(lengths) > 1:
        detail = ", ".join(f"{h}: {a.shape[0]}" for h, a in zip(header, arrays))
        raise ValueError(f"columns have different lengths ({detail})")
    if not arrays or any(a.dtype.kind not in "biuf" for a in arrays):
        cells = [_format_column(a, h) for h, a in zip(header, arrays)]
        out = _StringIO()
        csv.writer(out, lineterminator="\n").writerows(zip(*cells))
        return out.getvalue()
    import pyarrow.compute as pc

    rows = lengths.pop()
    if rows == 0:
        return ""
    parts = []
    for start in range(0, rows, _WRITE_ROWS):
        cells = [_arrow_cells(a[start:start + _WRITE_ROWS]) for a in arrays]
        if len(cells) > 1:
            line = pc.binary_join_element_wise(*cells, ",")
        else:  # csv writes a lone empty cell quoted (a blank line would be no row)
            line = pc.if_else(pc.equal(cells[0], ""), '""', cells[0])
        line = pc.binary_join_element_wise(line, "\n", "")
        # the rows, one after the other, are the bytes between the first and last offset
        offsets = np.frombuffer(line.buffers()[1], dtype=np.int32)[line.offset:line.offset + len(line) + 1]
        data = line.buffers()[2]
        parts.append(data.to_pybytes()[int(offsets[0]):int(offsets[-1])].decode("ascii"))
    return "".join(parts)


def write_csv(path: PathLike, header: Sequence[str], columns: Sequence[ArrayLike]) -> None:
    """Writes columns of equal length as a CSV file, atomically; as a Parquet file
    (:func:`write_parquet`) when the name ends in ``.parquet``.

    Parameters
    ----------
    path : str or os.PathLike
        The CSV file to write; its folder must exist. An existing file is replaced
        only once the whole new one is written.
    header : list of str
        Column names, distinct and non-empty; written as line 1.
    columns : list of array_like, each (N,)
        One per name. Floats are written exactly (shortest round-trip text, ``repr``),
        integers as integers, booleans as 0/1, NaN (and None) as an empty cell, strings
        as they are (quoted where CSV needs it). The numbers are formatted by Arrow, with
        repr's text (:func:`_rows_text`).

    Raises
    ------
    ValueError
        If the names and columns do not match (nothing is written then).
    """
    header = _checked_names(header)
    if len(header) != len(columns):
        raise ValueError(f"{len(header)} column names but {len(columns)} columns")
    if is_parquet(path):
        write_parquet(path, header, columns)
        return
    text = _rows_text(header, columns)
    with atomic_write(path) as f:
        csv.writer(f, lineterminator="\n").writerow(header)
        f.write(text)


@dataclasses.dataclass(frozen=True)
class _Table:
    header: list[str]
    columns: dict[str, list[str]]
    lines: Sequence[int]  # the 1-based line of each data row (of a Parquet file: its 1-based row)
    unit: str = "line"  # what lines counts: "line" (CSV) or "row" (Parquet)


def _at(table: _Table, i: int) -> dict[str, Any]:
    """The InputError keyword naming the i-th data row of ``table``: its line, or its row."""
    return {table.unit: table.lines[i]}


def _read_table(path: PathLike) -> _Table:
    name = os.fspath(path)
    rows: list[tuple[int, list[str]]] = []
    reader = None
    try:
        with open(name, encoding="utf-8-sig", newline="") as f:
            reader = csv.reader(f, strict=True)
            for cells in reader:
                rows.append((reader.line_num, cells))
    except FileNotFoundError:
        raise InputError("no such file", name) from None
    except IsADirectoryError:
        raise InputError("is a folder, expected a CSV file", name) from None
    except UnicodeDecodeError:
        raise InputError("is not a text file (expected UTF-8 CSV)", name) from None
    except csv.Error as exc:
        line = reader.line_num if reader is not None else None
        raise InputError(f"not readable as CSV: {exc}", name, line=line) from None
    except OSError as exc:
        raise InputError(f"cannot be read: {exc.strerror or exc}", name) from None

    while rows and not rows[-1][1]:  # blank lines at the end of the file
        rows.pop()
    if not rows:
        raise InputError("the file is empty; expected a header line naming the columns, e.g. 't,u,y'", name)
    line, header = rows[0]
    header = _check_header(name, line, header)
    width = len(header)
    for line, cells in rows[1:]:
        if len(cells) != width:
            got = "is empty" if not cells else f"has {_count(len(cells), 'cell', 'cells')}"
            raise InputError(f"the row {got} but the header (line 1) has {_count(width, 'column', 'columns')} "
                             f"({', '.join(header)})", name, line=line)
    columns = {h: [cells[j] for _, cells in rows[1:]] for j, h in enumerate(header)}
    return _Table(header=header, columns=columns, lines=[line for line, _ in rows[1:]])


# A number as a CSV cell may write it: decimal digits (ASCII), an optional point and
# exponent, or nan / inf. Python's float() also takes "1_000", "infinity" spelled in any
# case, surrounding whitespace and non-ASCII digits ("\u0663" is 3.0); a record must not.
_NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|[+-]?(?:nan|inf|infinity)",
                     re.IGNORECASE)
_INTEGER = re.compile(r"[+-]?[0-9]+")


def parse_number(text: str) -> Optional[float]:
    """The value of a number as a record's cell (or a command-line option) writes it.

    Decimal digits (ASCII) with an optional sign, point and exponent, or ``nan``,
    ``inf``, ``infinity`` (any case, with a sign). Unlike :func:`float` it refuses digit
    separators (``1_000``), surrounding whitespace and non-ASCII digits.

    Parameters
    ----------
    text : str
        The text, already stripped of surrounding spaces.

    Returns
    -------
    float or None
        The value, or None when the text is not such a number.
    """
    if not _NUMBER.fullmatch(text):
        return None
    return float(text)


_number = parse_number


def _is_number(text: str) -> bool:
    return _number(text.strip()) is not None


def read_csv(path: PathLike) -> tuple[list[str], dict[str, list[str]]]:
    """Reads a CSV file as raw text.

    Parameters
    ----------
    path : str or os.PathLike
        A UTF-8 CSV file (a byte-order mark is allowed) with a header on line 1.

    Returns
    -------
    header : list of str
        The column names in file order, stripped of surrounding spaces.
    columns : dict of str to list of str
        The raw cell text of each column, one entry per data row.

    Raises
    ------
    InputError
        The file is missing or unreadable, is empty, has no header (line 1 is empty or
        holds only numbers), has an unnamed or a duplicate column name, or has a row with
        more or fewer cells than the header. Blank lines at the end are ignored; a blank
        line between rows is a row with no cells (an error).
    """
    table = _read_table(path)
    return list(table.header), table.columns


def _parse_column(path: PathLike, table: _Table, name: str, *, missing_ok: bool, what: str) -> NDArray[np.float64]:
    """The column as floats: every cell a finite number, or (``missing_ok``) empty/NaN
    for a missing value."""
    cells = table.columns[name]
    out = np.empty(len(cells))
    expected = "a finite number or an empty cell (missing)" if missing_ok else "a finite number"
    for i, cell in enumerate(cells):
        text = cell.strip()
        if not text:
            if missing_ok:
                out[i] = np.nan
                continue
            raise InputError(f"empty cell; {what} must be {expected}", path, line=table.lines[i], column=name)
        number = _number(text)
        if number is None:
            hint = " (write it without the digit separator '_')" if "_" in text and _number(text.replace("_", "")) \
                is not None else ""
            raise InputError(f"{cell!r} is not a number{hint}; {what} must be {expected}", path,
                             line=table.lines[i], column=name)
        v = number
        if math.isnan(v) and missing_ok:
            out[i] = np.nan
            continue
        if not math.isfinite(v):
            raise InputError(f"{cell!r} is not finite; {what} must be {expected}", path,
                             line=table.lines[i], column=name)
        out[i] = v
    return out


def _check_k(path: PathLike, table: _Table) -> None:
    """A column ``k``, where present, numbers the rows: integers >= 0 rising by 1 per row
    (a row out of place, repeated or missing is an error; a missing measurement is an
    empty y cell, not a missing row)."""
    if "k" not in table.columns:
        return
    previous: Optional[int] = None
    for i, cell in enumerate(table.columns["k"]):
        text = cell.strip()
        line = table.lines[i]
        if not _INTEGER.fullmatch(text) or int(text) < 0:
            raise InputError(f"{cell!r} is not a step number; k must be an integer >= 0", path, line=line, column="k")
        k = int(text)
        if previous is not None and k != previous + 1:
            how = "repeats" if k == previous else "goes backwards" if k < previous else f"skips {k - previous - 1} " \
                f"step{'s' if k - previous > 2 else ''}"
            raise InputError(f"k = {k} after k = {previous} on line {table.lines[i - 1]}: k {how}; expected one row "
                             f"per step, k rising by 1 (a missing measurement is an empty y cell, not a missing row)",
                             path, line=line, column="k")
        previous = k


def _check_t(path: PathLike, table: _Table, t: NDArray[np.float64], dt: Optional[float]) -> None:
    """The column ``t``: times >= 0, rising from row to row, and (``dt`` given) stepping
    by the system's sample time, to 1e-6 of it."""
    if t.size == 0:
        return
    negative = np.flatnonzero(t < 0)
    if negative.size:
        i = int(negative[0])
        raise InputError(f"t = {float(t[i])!r} is negative; expected times >= 0", path, column="t", **_at(table, i))
    steps = np.diff(t)
    falling = np.flatnonzero(~(steps > 0))
    if falling.size:
        i = int(falling[0]) + 1
        how = "repeats" if t[i] == t[i - 1] else "goes backwards"
        raise InputError(f"t = {float(t[i])!r} after t = {float(t[i - 1])!r} on {table.unit} {table.lines[i - 1]}: "
                         f"t {how}; expected t to rise from row to row", path, column="t", **_at(table, i))
    if dt is not None:
        tol = 1e-6 * dt + 8 * np.finfo(float).eps * float(np.max(np.abs(t)))
        off = np.flatnonzero(np.abs(steps - dt) > tol)
        if off.size:
            i = int(off[0]) + 1
            raise InputError(f"t steps by {steps[i - 1]:.9g} from {table.unit} {table.lines[i - 1]}, but the system's "
                             f"sample time dt is {dt!r}; expected t(k) = t(0) + k dt (a record sampled at another rate "
                             f"needs a system with that dt)", path, column="t", **_at(table, i))


def _found(table: _Table) -> str:
    return ", ".join(table.header)


def _require(path: PathLike, table: _Table, names: Sequence[str], what: str) -> None:
    missing = [n for n in names if n not in table.columns]
    if missing:
        cols = "column" if len(missing) == 1 else "columns"
        raise InputError(f"missing {cols} {', '.join(repr(m) for m in missing)} ({what}); columns found: "
                         f"{_found(table)}", path, **_header_at(table))


def _header_at(table: _Table) -> dict[str, Any]:
    """Where a message about the header points: line 1 of a CSV file; nowhere in a
    Parquet file (its column names are not a row)."""
    return {"line": 1} if table.unit == "line" else {}


def _require_rows(path: PathLike, table: _Table) -> None:
    if not table.lines:
        raise InputError("no data rows after the header (line 1); expected one row per time step", path)


# the column names are the domain's (sandlash.frames), shared with to_frame()
_state_columns = frames.state_columns


@dataclasses.dataclass(frozen=True)
class Data:
    """A record read by :func:`read_data`. Arrays are read-only; row k is time step k.

    Also what :func:`read_record` returns (with p = 1 and no states). Each parameter
    is also the field of that name.

    Parameters
    ----------
    u : ndarray, shape (N,)
        The input, the column ``u``.
    y : ndarray, shape (N, p)
        The measurements, NaN where a cell was empty or NaN (missing).
    t : ndarray, shape (N,), or None
        The column ``t`` when the file has one, else None.
    x : ndarray, shape (N, n), or None
        The true states from ``x1_1 .. x1_n1, x2_1 .. x2_n2`` when all of them are
        present (NaN where a cell was empty), else None.
    x_clean : ndarray, shape (N, n), or None
        The clean states from ``clean_x1_1 .. clean_x2_n2`` when all of them are
        present, else None.
    """

    u: NDArray[np.float64]
    y: NDArray[np.float64]
    t: Optional[NDArray[np.float64]]
    x: Optional[NDArray[np.float64]]
    x_clean: Optional[NDArray[np.float64]]

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, np.ndarray):
                value.setflags(write=False)

    def __setstate__(self, state: dict[str, object]) -> None:
        # unpickled arrays come back writable: read-only again, as the object was made
        from ._checks import set_frozen_state

        set_frozen_state(self, state)


def _input_and_output_columns(path: PathLike, table: _Table, system: SandwichSystem) -> list[str]:
    """Checks that the header has ``u`` and the system's outputs (``y`` or ``y_1`` for
    one, ``y_1 .. y_p`` for several) and returns the output columns' names."""
    _require(path, table, ["u"], "the input")
    if system.p == 1:
        if "y" in table.columns and "y_1" in table.columns:
            raise InputError("both 'y' and 'y_1' are present; the system has one output, keep one of them",
                             path, **_header_at(table))
        y_names = ["y_1"] if "y_1" in table.columns else ["y"]
        _require(path, table, y_names, "the measured output; 'y_1' is accepted too")
    else:
        y_names = [f"y_{i + 1}" for i in range(system.p)]
        _require(path, table, y_names, f"the system has p = {system.p} outputs, y_1 .. y_{system.p}")
    return y_names


def read_data(path: PathLike, system: SandwichSystem) -> Data:
    """Reads a record of inputs and measurements (and, when present, time and states).

    Parameters
    ----------
    path : str or os.PathLike
        A CSV file as :func:`read_csv` reads it.
    system : SandwichSystem
        Says how many outputs and states to look for.

    Returns
    -------
    Data
        ``u``, ``y`` (N, p), and ``t``, ``x``, ``x_clean`` where the file has those
        columns (None where not).


    Raises
    ------
    InputError
        As :func:`read_csv`; and when the column ``u`` is missing or a ``u`` cell is not
        a finite number; when the output columns are missing (``y``, or ``y_1``, when
        p = 1; ``y_1 .. y_p`` when p > 1) or a ``y`` cell is neither a finite number nor
        empty/NaN (missing); when ``t`` is present and a cell is not a finite number;
        when there are no data rows; when a column ``k`` does not number the rows
        (integers >= 0 rising by 1: a row repeated, out of order or missing); when
        ``t`` is negative, does not rise, or does not step by ``system.dt`` (to 1e-6 of
        it). The message names the file, the line, the column and the text found. The
        state columns accept empty/NaN cells, like ``y``. A number is written in
        decimal ASCII digits (:func:`parse_number`): ``1_000`` is refused.
    """
    found: dict[str, Any] = {}

    def select(table: _Table) -> list[ColumnSpec]:
        specs, found["y"], _, found["x"], found["clean"] = data_columns(table, system, path)
        return specs

    fast = _whole_columns(path, select, check_t=True, dt=system.dt)
    if fast is not None:
        known = [np.column_stack([fast[n] for n in found[key]]) if found[key] else None for key in ("x", "clean")]
        return Data(u=fast["u"], y=np.ascontiguousarray(np.column_stack([fast[n] for n in found["y"]])),
                    t=fast.get("t"), x=known[0], x_clean=known[1])
    table = _read_table(path)
    y_names = _input_and_output_columns(path, table, system)
    _require_rows(path, table)
    u = _parse_column(path, table, "u", missing_ok=False, what="the input u")
    y = np.column_stack([_parse_column(path, table, n, missing_ok=True, what="a measurement") for n in y_names])
    t = _parse_column(path, table, "t", missing_ok=False, what="the time t") if "t" in table.columns else None
    _check_k(path, table)
    if t is not None:
        _check_t(path, table, t, system.dt)
    states: list[Optional[NDArray[np.float64]]] = []
    for prefix in ("x", "clean_x"):
        names = _state_columns(prefix, system)
        if all(n in table.columns for n in names):
            states.append(np.column_stack([_parse_column(path, table, n, missing_ok=True, what="a state")
                                           for n in names]))
        else:
            states.append(None)
    return Data(u=u, y=np.ascontiguousarray(y), t=t, x=states[0], x_clean=states[1])


def read_u(path: PathLike) -> NDArray[np.float64]:
    """Reads only the input column ``u`` of a CSV file (other columns are ignored).

    Parameters
    ----------
    path : str or os.PathLike
        A CSV file as :func:`read_csv` reads it, with a column ``u``.

    Returns
    -------
    ndarray, (N,)
        The column ``u`` as floats, one entry per data row.


    Raises
    ------
    InputError
        As :func:`read_csv`; when ``u`` is missing, a cell is not a finite number, or
        there are no data rows; when a column ``k`` does not number the rows (as
        :func:`read_data`).
    """
    fast = _whole_columns(path, lambda table: u_columns(table, path), check_t=False, dt=None)
    if fast is not None:
        return fast["u"]
    table = _read_table(path)
    _require(path, table, ["u"], "the input")
    _require_rows(path, table)
    u = _parse_column(path, table, "u", missing_ok=False, what="the input u")
    _check_k(path, table)
    return u


def _record_outputs(path: PathLike, table: _Table) -> list[str]:
    """The output columns :func:`read_record` reads (``y``, or ``y_1 .. y_p``), with
    its header checks (a ``u``; not both ``y`` and ``y_1``; ``y_j`` numbered from 1)."""
    where = _header_at(table)
    _require(path, table, ["u"], "the input")
    if "y" in table.columns and "y_1" in table.columns:
        raise InputError("both 'y' and 'y_1' are present; keep one of them", path, **where)
    numbered = sorted(int(c[2:]) for c in table.columns if re.fullmatch(r"y_[1-9][0-9]*", c))
    if numbered and numbered != list(range(1, len(numbered) + 1)):
        gap = next(j for j in range(1, len(numbered) + 2) if j not in numbered)
        raise InputError(f"the output columns are {', '.join(f'y_{j}' for j in numbered)}: y_{gap} is missing "
                         "(the columns y_1 .. y_p are numbered from 1)", path, **where)
    names = [f"y_{j}" for j in numbered] if numbered else ["y"]
    _require(path, table, names[:1], "the measured output; 'y_1' is accepted too")
    return names


def _whole_columns(path: PathLike, select: Callable[[_Table], Sequence[ColumnSpec]], check_t: bool,
                   dt: Optional[float]) -> Optional[dict[str, NDArray[np.float64]]]:
    """The selected columns of a whole record by the fast readers: a Parquet file (its
    errors raised), or a CSV file by Arrow; None where Arrow has any doubt about the CSV
    file or it has a fault (the caller then reads it with the Python parser, whose
    messages, and whose order of reporting several faults, are kept)."""
    if is_parquet(path):
        pieces = list(_parquet_column_chunks(path, select, _WHOLE_ROWS, check_t, dt))
    else:
        if not _regular_file(path):
            return None
        try:
            chunks = csv_row_chunks(path)
            head = next(chunks)
            chunks.close()
            specs = list(select(head))
            pieces = list(_arrow_csv_chunks(path, head.header, specs, _WHOLE_ROWS, check_t, dt))
        except (InputError, _AskPython):
            return None
    columns = {k: np.concatenate([p.columns[k] for p in pieces]) if len(pieces) > 1 else pieces[0].columns[k]
               for k in pieces[0].columns}
    return {k: np.ascontiguousarray(v, dtype=np.float64) for k, v in columns.items()}


_WHOLE_ROWS = 1 << 20  # rows per piece when a whole record is read at once


def read_record(path: PathLike) -> Data:
    """Reads a record of ``u`` and ``y`` (or ``y_1`` .. ``y_p``, the L1-side columns
    first), and ``t`` when present, for identification; other columns are ignored.

    Parameters
    ----------
    path : str or os.PathLike
        A CSV file as :func:`read_csv` reads it.

    Returns
    -------
    Data
        With ``y`` of shape (N, p) and ``x`` and ``x_clean`` None.

    Raises
    ------
    InputError
        As :func:`read_data` (except that ``t`` is not compared with a sample time:
        it must be >= 0 and rise); a file with both ``y`` and ``y_1``, or with
        ``y_1 .. y_p`` not numbered from 1 without a gap.
    """
    found: list[str] = []

    def select(table: _Table) -> list[ColumnSpec]:
        found[:] = _record_outputs(path, table)
        return [ColumnSpec("u", False, "the input u")] + [ColumnSpec(n, True, "a measurement") for n in found] \
            + ([ColumnSpec("t", False, "the time t")] if "t" in table.columns else [])

    fast = _whole_columns(path, select, check_t=True, dt=None)
    if fast is not None:
        return Data(u=fast["u"], y=np.ascontiguousarray(np.column_stack([fast[n] for n in found])), t=fast.get("t"),
                    x=None, x_clean=None)
    table = _read_table(path)
    names = _record_outputs(path, table)
    _require_rows(path, table)
    u = _parse_column(path, table, "u", missing_ok=False, what="the input u")
    y = np.column_stack([_parse_column(path, table, name, missing_ok=True, what="a measurement") for name in names])
    t = _parse_column(path, table, "t", missing_ok=False, what="the time t") if "t" in table.columns else None
    _check_k(path, table)
    if t is not None:
        _check_t(path, table, t, None)
    return Data(u=u, y=np.ascontiguousarray(y), t=t, x=None, x_clean=None)


class Record(frames.Record):
    """``sandlash.Record``: a record's u, y and t (:class:`sandlash.frames.Record`),
    which can also be read from a file (:meth:`from_file`).

    Built from arrays, from a DataFrame (:meth:`~sandlash.frames.Record.from_frame`) or
    a file; passed to :func:`sandlash.simulate`, :func:`sandlash.estimate`,
    :func:`sandlash.track` and :func:`sandlash.identify.identify` in place of u and y.

    Parameters
    ----------
    u : array_like, (N,)
        The input, finite.
    y : array_like, (N, p) or (N,)
        The measurements (the L1-side outputs first); NaN marks a missing one.
    t : array_like, (N,), optional
        The time of each sample, finite and rising.
    name : str, default "the record"
        How messages name the record.
    """

    @classmethod
    def from_file(cls, path: PathLike, u: str = "u", y: Union[None, str, Sequence[str]] = None,
                  t: Optional[str] = None, name: Optional[str] = None) -> Record:
        """A record from the columns of a CSV file, read a chunk of rows at a time (the
        checks and messages of :func:`read_record`; only the named columns are parsed
        and kept).

        Parameters
        ----------
        path : str or os.PathLike
            The CSV file.
        u : str, default "u"
            The input's column.
        y : str or sequence of str, optional
            The output columns, the L1-side ones first; default ``y`` or ``y_1 ..
            y_p``, as :func:`read_record` finds them.
        t : str, optional
            The time's column (>= 0, rising); default ``t`` when the file has one.
        name : str, optional
            How messages name the record; default the file's name.

        Returns
        -------
        Record
            u, y (N, p) and t from those columns.

        Raises
        ------
        InputError
            For a missing column (naming it and listing the file's columns), a cell
            that is not a number (naming the line and the column), an empty or
            non-finite u or t cell, a t that is negative or does not rise, a column
            ``k`` that does not number the rows, no data rows; and as
            :func:`read_csv`.
        """
        where = os.fspath(path)
        picked: dict[str, Any] = {}

        def select(table: _Table) -> list[ColumnSpec]:
            try:
                y_names = frames.output_names(table.header, y, where, "the file")
            except ValueError as exc:
                raise InputError(str(exc).removeprefix(f"{where}: "), where, line=1) from None
            time = t if t is not None else ("t" if "t" in table.columns else None)
            _require(where, table, [u], "the input")
            _require(where, table, y_names, "a measured output")
            if time is not None:
                _require(where, table, [time], "the time")
            picked.update(y=y_names, t=time)
            return [ColumnSpec(u, False, "the input u")] + [ColumnSpec(c, True, "a measurement") for c in y_names] \
                + ([ColumnSpec(time, False, "the time t")] if time is not None else [])

        parts: dict[str, list[NDArray[np.float64]]] = {}
        # the time is checked as read_record checks it (>= 0, rising) only under the name t
        for chunk in read_column_chunks(where, select, check_t=t in (None, "t")):
            for key, column in chunk.columns.items():
                parts.setdefault(key, []).append(column)
        col = {key: np.concatenate(chunks) for key, chunks in parts.items()}
        time = picked["t"]
        return cls(col[u], np.column_stack([col[c] for c in picked["y"]]), col[time] if time is not None else None,
                   name=where if name is None else name)


#: The columns :func:`write_trajectory` writes (defined in :mod:`sandlash.frames`, where
#: ``Trajectory.to_frame`` takes them too).
trajectory_columns = frames.trajectory_columns


def write_trajectory(path: PathLike, traj: Trajectory, system: SandwichSystem) -> None:
    """Writes a simulated record (:func:`trajectory_columns`) as CSV, atomically.
    :func:`read_data` reads it back exactly.

    Parameters
    ----------
    path : str or os.PathLike
        The CSV file to write.
    traj : Trajectory
        The simulation.
    system : SandwichSystem
        The system it was simulated with.
    """
    write_csv(path, *trajectory_columns(traj, system))


#: The columns :func:`write_estimate` writes (defined in :mod:`sandlash.frames`, where
#: ``Estimate.to_frame`` takes them too).
estimate_columns = frames.estimate_columns


def write_estimate(path: PathLike, est: Estimate, system: SandwichSystem, t: Optional[ArrayLike]) -> None:
    """Writes a filter run (:func:`estimate_columns`) as CSV, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        The CSV file to write.
    est : Estimate
        The filter's result.
    system : SandwichSystem
        The model the filter used.
    t : array_like, (N,), or None
        The time of each row; None means ``k * system.dt``.
    """
    write_csv(path, *estimate_columns(est, system, t))


# ---------------------------------------------------------------------------------------
# System files (TOML)

_TOP_KEYS = ("name", "description", "dt", "steps", "l1", "backlash", "l2", "output", "noise", "prior", "initial",
             "input", "identified")
# The [identified] table that `sandlash identify` writes: what the identification found,
# for the reader (the model does not use it). Key -> the kind of its value; play_y_<j>
# and play_y_<j>_std (one per output) come besides.
_IDENTIFIED_KEYS = {"play_u": "number", "play_u_std": "number", "fit": "number", "converged": "boolean",
                    "criterion": "string", "dt_source": "string", "offsets_estimated": "boolean",
                    "records": "strings", "offsets": "numbers", "steps": "integer"}
_TABLE_KEYS = {
    "l1": (("A", "B", "C", "Cy", "continuous"), ("A", "B", "C")),
    "backlash": (("m1", "m2", "d1", "d2", "v0"), ("m1", "m2", "d1", "d2")),
    "l2": (("A", "B", "C", "continuous"), ("A", "B", "C")),
    "output": (("offset",), ()),
    "noise": (("Q", "R"), ("Q", "R")),
    "prior": (("x0", "P0"), ()),
    "initial": (("x0",), ()),
}
_SCALARS = ("name", "description", "dt", "steps")


def _discretised(block: LinearSubsystem, dt: float, name: str) -> LinearSubsystem:
    """The block's A, B read as dx/dt = A x + B s, discretised with dt by zero-order
    hold (``LinearSubsystem.from_statespace``); C as given."""
    from scipy.signal import StateSpace

    cont = StateSpace(block.A, block.B[:, None], block.C, np.zeros((block.p, 1)))
    return LinearSubsystem.from_statespace(cont, dt, name=name)


def _input_params(kind: str) -> list[str]:
    return [p for p in inspect.signature(GENERATORS[kind]).parameters if p != "steps"]


def _count(k: int, one: str, many: str) -> str:
    return f"{k} {one if k == 1 else many}"


def _describe(v: Any) -> str:
    if isinstance(v, bool):
        return f"the boolean {str(v).lower()}"
    if isinstance(v, str):
        return f"the string {v!r}"
    if isinstance(v, int):
        return f"the integer {v}"
    if isinstance(v, float):
        return f"the number {v!r}"
    if isinstance(v, list):
        return "an array"
    if isinstance(v, dict):
        return "a table"
    return f"the {type(v).__name__} {v}"


class _Reader:
    """Turns a parsed TOML document into a Scenario, raising InputError with the key."""

    def __init__(self, path: str) -> None:
        self.path = path

    def error(self, message: str, key: Optional[str] = None) -> InputError:
        return InputError(message, self.path, key=key)

    def keys(self, table: dict, prefix: str, allowed: Sequence[str], required: Sequence[str]) -> None:
        for key in table:
            if key not in allowed:
                full = prefix + key
                hint = ""
                if prefix and key in _SCALARS:
                    hint = f"; {key} is a top-level key and must come before the first [table]"
                elif prefix and key in _TOP_KEYS:
                    hint = f"; [{key}] is a table of its own"
                raise self.error(f"unknown key {full!r} (expected one of {', '.join(allowed)}){hint}", full)
        for key in required:
            if key not in table:
                raise self.error(f"missing key {prefix + key!r}", prefix + key)

    def table(self, doc: dict, name: str, required: bool) -> dict:
        if name not in doc:
            if required:
                raise self.error(f"missing table [{name}] (with keys {', '.join(_TABLE_KEYS[name][1])})", name)
            return {}
        value = doc[name]
        if not isinstance(value, dict):
            raise self.error(f"{name} must be a table ([{name}] on a line of its own, then its keys), "
                             f"got {_describe(value)}", name)
        return value

    def number(self, value: Any, key: str, where: str = "") -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(f"{key}{where} must be a number, got {_describe(value)}", key)
        try:
            f = float(value)
        except OverflowError:
            raise self.error(f"{key}{where} is too large: {value}", key) from None
        if not math.isfinite(f):
            raise self.error(f"{key}{where} must be finite, got {value}", key)
        return f

    def integer(self, value: Any, key: str, minimum: int) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
            raise self.error(f"{key} must be an integer >= {minimum}, got {_describe(value)}", key)
        return value

    def string(self, value: Any, key: str) -> str:
        if not isinstance(value, str):
            raise self.error(f"{key} must be a string (in double quotes), got {_describe(value)}", key)
        return value

    def array(self, value: Any, key: str) -> NDArray[np.float64]:
        """A number, a vector [a, b] or a matrix [[a, b], [c, d]]."""
        if not isinstance(value, list):
            return np.array(self.number(value, key))
        if value and all(isinstance(row, list) for row in value):
            rows = []
            for r, row in enumerate(value):
                if row and any(isinstance(v, list) for v in row):
                    raise self.error(f"{key}, row {r + 1}: expected numbers, got an array (a matrix is an array "
                                     f"of rows of numbers)", key)
                rows.append([self.number(v, key, f", row {r + 1}, entry {c + 1}") for c, v in enumerate(row)])
                if len(rows[-1]) != len(rows[0]):
                    raise self.error(f"{key}: row {r + 1} has {_count(len(rows[-1]), 'entry', 'entries')} but "
                                     f"row 1 has {len(rows[0])}; every row of a matrix has the same length", key)
            return np.array(rows, dtype=np.float64)
        if any(isinstance(v, list) for v in value):
            raise self.error(f"{key} mixes numbers and arrays; expected a number, a vector [a, b] or a "
                             f"matrix [[a, b], [c, d]]", key)
        return np.array([self.number(v, key, f", entry {i + 1}") for i, v in enumerate(value)], dtype=np.float64)

    def state(self, value: Any, n: int, key: str) -> NDArray[np.float64]:
        if value is None:
            return np.zeros(n)
        a = self.array(value, key)
        if a.ndim == 0:
            return np.full(n, float(a))
        if a.shape != (n,):
            got = f"has {_count(a.shape[0], 'entry', 'entries')}" if a.ndim == 1 \
                else f"is a {a.shape[0]}x{a.shape[1]} matrix"
            raise self.error(f"{key} {got} but the system has n1 + n2 = {n} states; expected a number "
                             f"or a vector of {n}", key)
        return a

    def model(self, make: Callable[..., _T], *args: Any, prefix: str = "", **kwargs: Any) -> _T:
        """Calls a model constructor, turning its ValueError (which names the field)
        into an InputError."""
        try:
            return make(*args, **kwargs)
        except ValueError as exc:
            raise self.error(prefix + str(exc)) from None

    def identified(self, doc: dict) -> None:
        """Checks the [identified] table (read for the reader, not used by the model)."""
        if "identified" not in doc:
            return
        t = doc["identified"]
        if not isinstance(t, dict):
            raise self.error(f"identified must be a table, got {_describe(t)}", "identified")
        for key, value in t.items():
            full = f"identified.{key}"
            kind = _IDENTIFIED_KEYS.get(key) or ("number" if re.fullmatch(r"play_y_[1-9][0-9]*(_std)?", key) else
                                                 "numbers" if re.fullmatch(r"offsets_y_[1-9][0-9]*", key) else None)
            if kind is None:
                raise self.error(f"unknown key {full!r} (expected one of {', '.join(_IDENTIFIED_KEYS)}, "
                                 "play_y_<j>, play_y_<j>_std, offsets_y_<j>)", full)
            if kind == "number":
                self.number(value, full)
            elif kind == "integer":
                self.integer(value, full, 0)
            elif kind == "boolean" and not isinstance(value, bool):
                raise self.error(f"{full} must be true or false, got {_describe(value)}", full)
            elif kind == "string":
                self.string(value, full)
            elif kind == "strings" and not (isinstance(value, list) and all(isinstance(v, str) for v in value)):
                raise self.error(f"{full} must be an array of strings, got {_describe(value)}", full)
            elif kind == "numbers":
                if not isinstance(value, list):
                    raise self.error(f"{full} must be an array of numbers, got {_describe(value)}", full)
                for i, v in enumerate(value):
                    self.number(v, full, f", entry {i + 1}")

    def scenario(self, doc: dict) -> Scenario:
        self.keys(doc, "", _TOP_KEYS, ("dt",))
        self.identified(doc)
        tables = {}
        for name in _TABLE_KEYS:
            allowed, required = _TABLE_KEYS[name]
            tables[name] = self.table(doc, name, required=bool(required))
            self.keys(tables[name], name + ".", allowed, required)

        dt = self.number(doc["dt"], "dt")
        subsystems = {}
        for name in ("l1", "l2"):
            t = tables[name]
            A, B, C = (self.array(t[k], f"{name}.{k}") for k in ("A", "B", "C"))
            # [l1] Cy: the measured rows over x1 (a motor encoder), listed first
            Cy = self.array(t["Cy"], f"{name}.Cy") if "Cy" in t else None
            block = self.model(LinearSubsystem, A, B, C, name=name, Cy=Cy)
            continuous = t.get("continuous", False)
            if not isinstance(continuous, bool):
                raise self.error(f"{name}.continuous must be true or false, got {_describe(continuous)}",
                                 f"{name}.continuous")
            if continuous:
                # dx/dt = A x + B s, discretised with dt by zero-order hold
                if not dt > 0:
                    raise self.error(f"dt must be > 0 to discretise the continuous {name}, got {dt:g}", "dt")
                block = self.model(_discretised, block, dt, name)
                if Cy is not None:
                    block = self.model(LinearSubsystem, block.A, block.B, block.C, name=name, Cy=Cy)
            subsystems[name] = block
        l1, l2 = subsystems["l1"], subsystems["l2"]
        b = tables["backlash"]
        params = {k: self.number(b[k], f"backlash.{k}") for k in _TABLE_KEYS["backlash"][0] if k in b}
        backlash = self.model(Backlash, prefix="backlash.", **params)
        n = l1.n + l2.n
        noise = tables["noise"]
        Q = self.model(covariance, self.array(noise["Q"], "noise.Q"), n, "noise.Q", definite=False)
        p = l1.py + l2.p
        R = self.model(covariance, self.array(noise["R"], "noise.R"), p, "noise.R", definite=True)
        offset = None
        if "offset" in tables["output"]:
            offset = self.array(tables["output"]["offset"], "output.offset")
            if offset.ndim == 0:
                offset = np.full(p, float(offset))
            if offset.shape != (p,):
                got = f"has {_count(offset.shape[0], 'entry', 'entries')}" if offset.ndim == 1 \
                    else f"is a {offset.shape[0]}x{offset.shape[1]} matrix"
                raise self.error(f"output.offset {got} but the system has p = {p} outputs ({l1.py} over l1.Cy, "
                                 f"{l2.p} over l2.C); expected a number or a vector of {p}", "output.offset")
        system = self.model(SandwichSystem, l1=l1, backlash=backlash, l2=l2, Q=Q, R=R, dt=dt, offset=offset)

        prior = tables["prior"]
        prior_x0 = self.state(prior.get("x0"), n, "prior.x0")
        P0 = self.array(prior["P0"], "prior.P0") if "P0" in prior else 1.0
        prior_P0 = np.array(self.model(covariance, P0, n, "prior.P0", definite=False))
        x0 = self.state(tables["initial"].get("x0"), n, "initial.x0")

        steps = self.integer(doc["steps"], "steps", 0) if "steps" in doc else None
        spec, u = self.input(doc, steps)
        name = self.string(doc["name"], "name") if "name" in doc else Path(self.path).stem
        description = self.string(doc["description"], "description") if "description" in doc else ""
        return Scenario(name=name, system=system, u=u, x0=x0, prior_x0=prior_x0, prior_P0=prior_P0,
                        steps=0 if steps is None else steps, description=description, input=spec)

    def input(self, doc: dict, steps: Optional[int]) -> tuple[Optional[InputSpec], NDArray[np.float64]]:
        if "input" not in doc:
            return None, np.zeros(0)
        t = doc["input"]
        if not isinstance(t, dict):
            raise self.error(f"input must be a table ([input] with kind = \"...\" and its parameters), "
                             f"got {_describe(t)}", "input")
        if "kind" not in t:
            raise self.error(f"missing key 'input.kind' (one of {', '.join(repr(k) for k in GENERATORS)})",
                             "input.kind")
        kind = self.string(t["kind"], "input.kind")
        if kind not in GENERATORS:
            raise self.error(f"input.kind: unknown input kind {kind!r}; known: {', '.join(GENERATORS)}",
                             "input.kind")
        allowed = _input_params(kind)
        self.keys(t, "input.", ["kind", *allowed], ())
        params: dict[str, Any] = {}
        for key in allowed:
            if key in t:
                value = self.number(t[key], f"input.{key}")
                params[key] = t[key] if isinstance(t[key], int) else value
        if steps is None:
            raise self.error("missing key 'steps' (the number of samples the [input] generates); it is a "
                             "top-level key, before the first [table]", "steps")
        spec = self.model(InputSpec, kind, params, prefix="input: ")
        try:
            room(steps, 16, f"steps = {steps} (the samples [input] generates)")
        except TooLargeError as exc:
            raise self.error(str(exc), "steps") from None
        try:
            u = spec.generate(steps)
        except ValueError as exc:
            message = str(exc)
            first = message.split(" ", 1)[0]
            raise self.error(("input." if first in allowed else "input: ") + message) from None
        if not np.all(np.isfinite(u)):
            raise self.error(f"input: {kind} with these parameters gives non-finite values of u", "input")
        return spec, u


def load_scenario(path: PathLike) -> Scenario:
    """Reads a system file (docs/system-toml.md).

    Parameters
    ----------
    path : str or os.PathLike
        A TOML file.

    Returns
    -------
    Scenario
        ``u`` is ``input.generate(steps)`` when the file has an ``[input]`` table, else
        empty (``steps`` as given, default 0); ``name`` defaults to the file's stem.

    Raises
    ------
    InputError
        The file is missing or not valid TOML (with the parser's message and position),
        has an unknown or a missing key, a value of the wrong type, or a value the model
        refuses (its message, naming the key, e.g. ``l2.C has 3 columns but l2.A is
        2x2``).
    """
    name = os.fspath(path)
    try:
        with open(name, "rb") as f:
            doc = tomllib.load(f)
    except FileNotFoundError:
        raise InputError("no such file", name) from None
    except IsADirectoryError:
        raise InputError("is a folder, expected a system TOML file", name) from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"TOML syntax error: {exc}", name) from None
    except UnicodeDecodeError:
        raise InputError("is not a text file (expected UTF-8 TOML)", name) from None
    except OSError as exc:
        raise InputError(f"cannot be read: {exc.strerror or exc}", name) from None
    with open(name, "rb") as f:
        text = f.read().decode("utf-8")  # tomllib read it as UTF-8 already
    found = _digit_separator(text)
    if found is not None:
        line, token = found
        raise InputError(f"{token}: digit separators '_' are not accepted in a system file; write "
                         f"{token.replace('_', '')}", name, line=line)
    return _Reader(name).scenario(doc)


_SEPARATED = re.compile(r"(?<![A-Za-z0-9_.+\-])[+-]?[0-9][0-9]*(?:_[0-9]+)+(?:\.[0-9_]*)?(?:[eE][+-]?[0-9_]+)?"
                        r"|(?<![A-Za-z0-9_.+\-])[+-]?[0-9]+\.[0-9]*_[0-9_]*(?:[eE][+-]?[0-9_]+)?"
                        r"|(?<![A-Za-z0-9_.+\-])[+-]?[0-9]+(?:\.[0-9]+)?[eE][+-]?[0-9]+_[0-9_]*")


def _digit_separator(text: str) -> Optional[tuple[int, str]]:
    """The line and text of the first number written with a digit separator
    (``1_000``, valid TOML) in a TOML text, outside strings and comments; None when
    there is none. The text must be valid TOML (strings closed)."""
    code = []
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if c == "#":
            j = text.find("\n", i)
            j = n if j < 0 else j
        elif text.startswith('"""', i) or text.startswith("'''", i):
            quote = text[i:i + 3]
            j = i + 3
            while True:
                j = text.find(quote, j)
                if j < 0:
                    j = n
                    break
                if quote == '"""' and _escaped(text, j):
                    j += 1
                    continue
                j += 3
                while j < n and text[j] == quote[0]:  # up to two quotes may end the content
                    j += 1
                break
        elif c in "\"'":
            j = i + 1
            while j < n and text[j] != c and text[j] != "\n":
                j += 2 if c == '"' and text[j] == "\\" else 1
            j += 1
        else:
            code.append(c)
            i += 1
            continue
        code.append("".join(ch if ch == "\n" else " " for ch in text[i:j]))  # keep the line count
        i = j
    stripped = "".join(code)
    m = _SEPARATED.search(stripped)
    if m is None:
        return None
    return stripped.count("\n", 0, m.start()) + 1, m.group(0)


def _escaped(text: str, j: int) -> bool:
    """Whether the character at j is escaped by an odd number of backslashes."""
    k = j - 1
    while k >= 0 and text[k] == "\\":
        k -= 1
    return (j - k - 1) % 2 == 1


# A small TOML writer: strings, integers, floats, and arrays of them, in flat tables.

_BARE_KEY = set("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789_-")
_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f", "\r": "\\r"}


def _toml_string(s: str) -> str:
    out = []
    for ch in s:
        if ch in _ESCAPES:
            out.append(_ESCAPES[ch])
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _toml_key(key: str) -> str:
    return key if key and set(key) <= _BARE_KEY else _toml_string(key)


def _toml_float(x: SupportsFloat, key: str) -> str:
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"{key} is {x}; a system file holds finite numbers only")
    return repr(x)  # the shortest text that reads back to the same double; valid TOML


def _toml_value(v: ArrayLike, key: str) -> str:
    if isinstance(v, str):
        return _toml_string(v)
    if isinstance(v, (bool, np.bool_)):
        raise ValueError(f"{key} is a boolean; expected a number")
    if isinstance(v, numbers.Integral):
        return str(int(v))
    if isinstance(v, numbers.Real):
        return _toml_float(v, key)
    a = np.asarray(v, dtype=np.float64)
    if a.ndim == 0:
        return _toml_float(a, key)
    if a.ndim == 1:
        return "[" + ", ".join(_toml_float(x, key) for x in a.tolist()) + "]"
    if a.ndim == 2:
        rows = [_toml_value(row, key) for row in a]
        if len(rows) == 1:
            return "[" + rows[0] + "]"
        return "[\n" + "".join(f"    {r},\n" for r in rows) + "]"
    raise ValueError(f"{key} has shape {a.shape}; a system file holds numbers, vectors and matrices")


def _compact_cov(M: ArrayLike) -> Union[float, NDArray[np.float64]]:
    """A covariance as a human would write it: a scalar when it is a multiple of the
    identity, its diagonal when it is diagonal, else the matrix. Loading gives back the
    same array exactly."""
    M = np.asarray(M, dtype=np.float64)
    d = np.diag(M)
    if np.array_equal(M, np.diag(d)):
        return float(d[0]) if np.all(d == d[0]) else d
    return M


def _check_shape(a: ArrayLike, shape: tuple[int, ...], field: str) -> NDArray[np.float64]:
    a = np.asarray(a, dtype=np.float64)
    if a.shape != shape:
        raise ValueError(f"scenario.{field} has shape {a.shape}, expected {shape}")
    return a


def scenario_to_toml(scenario: Scenario) -> str:
    """The text of a system file for a scenario.

    ``load_scenario`` on the text gives back a system equal (``==``) to
    ``scenario.system`` and the same ``u``, ``x0``, ``prior_x0``, ``prior_P0``, ``steps``,
    name, description and input: floats are written exactly. Matrices are written as
    arrays of rows; Q, R and P0 as a number when they are a multiple of the identity, as
    their diagonal when they are diagonal, else as matrices.

    Parameters
    ----------
    scenario : Scenario
        What the file holds: the system, the prior, the initial state, ``steps``, name,
        description and the input generator (``u`` itself is not written).

    Returns
    -------
    str
        The TOML text: a comment line, the top-level keys name, description, dt and
        steps, then the tables l1, backlash, l2, noise, prior, initial (and input when
        there is a generator); ends with a newline.


    Raises
    ------
    ValueError
        If the file could not give back the scenario: ``u`` has samples but there is no
        ``input`` generator (a system file holds the generator, not the samples: write
        ``u`` to a CSV file with :func:`write_csv`), ``u`` is not what the generator gives
        for ``steps`` samples, or a value is not finite.
    """
    s = scenario.system
    n = s.n
    x0 = _check_shape(scenario.x0, (n,), "x0")
    prior_x0 = _check_shape(scenario.prior_x0, (n,), "prior_x0")
    prior_P0 = _check_shape(scenario.prior_P0, (n, n), "prior_P0")
    steps = int(scenario.steps)
    u = np.asarray(scenario.u)
    if scenario.input is None:
        if u.size:
            raise ValueError(f"scenario {scenario.name!r} has {u.size} input samples but no input generator "
                             f"(scenario.input is None); a system file holds only a generator: write u to a CSV "
                             f"file with sandlash.io.write_csv, and give the scenario u = np.zeros(0)")
    elif not np.array_equal(scenario.input.generate(steps), u):
        raise ValueError(f"scenario {scenario.name!r}: u is not what its input {scenario.input.kind!r} generates "
                         f"for steps = {steps}; a system file holds only the generator")

    top: list[tuple[str, ArrayLike]] = [("name", scenario.name), ("description", scenario.description),
                                        ("dt", s.dt), ("steps", steps)]
    b = s.backlash
    tables: list[tuple[str, list[tuple[str, ArrayLike]]]] = [
        ("l1", [("A", s.l1.A), ("B", s.l1.B), ("C", s.l1.C)]),
        ("backlash", [("m1", b.m1), ("m2", b.m2), ("d1", b.d1), ("d2", b.d2), ("v0", b.v0)]),
        ("l2", [("A", s.l2.A), ("B", s.l2.B), ("C", s.l2.C)]),
        ("noise", [("Q", _compact_cov(s.Q)), ("R", _compact_cov(s.R))]),
        ("prior", [("x0", prior_x0), ("P0", _compact_cov(prior_P0))]),
        ("initial", [("x0", x0)]),
    ]
    # the L1-side rows and the offset only when there are any, so that a file of the
    # paper's kind is written as it always was
    if s.p1:
        tables[0][1].append(("Cy", s.l1.Cy))
    if np.any(s.offset != 0):
        tables.insert(3, ("output", [("offset", s.offset)]))
    if scenario.input is not None:
        tables.append(("input", [("kind", scenario.input.kind), *scenario.input.params.items()]))

    lines = ["# sandlash system file (docs/system-toml.md)"]
    lines += [f"{_toml_key(k)} = {_toml_value(v, k)}" for k, v in top]
    for name, items in tables:
        lines += ["", f"[{_toml_key(name)}]"]
        lines += [f"{_toml_key(k)} = {_toml_value(v, f'{name}.{k}')}" for k, v in items]
    return "\n".join(lines) + "\n"


def write_scenario(path: PathLike, scenario: Scenario) -> None:
    """Writes :func:`scenario_to_toml` to ``path``, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        The system file to write.
    scenario : Scenario
        What it holds.
    """
    write_text(path, scenario_to_toml(scenario))


def identification_to_toml(result: Identification, name: str = "identified", description: str = "",
                           dt_source: str = "") -> str:
    """The system file text of an identified model, with its standard errors and an
    ``[identified]`` table.

    The scenario of :func:`sandlash.scenarios.from_identification` as
    :func:`scenario_to_toml` writes it, with comment lines after the first one: the
    orders, the criterion, the simulation fit and ``result.table()`` (every parameter
    with its standard error); then the table ``[identified]``: ``play_u`` and
    ``play_u_std`` (the play referred to the input), ``play_y_1`` and ``play_y_1_std``
    (the lost motion at the output), ``fit``, ``converged``, ``criterion``,
    ``dt_source``, ``records`` (their names), ``offsets`` (each record's output offset; with several outputs ``offsets_y_1`` .. one list per output),
    ``offsets_estimated`` and ``steps`` (docs/identification.md defines them; a
    standard error that is withheld is left out). :func:`load_scenario` reads it back
    like any system file.

    Parameters
    ----------
    result : sandlash.identify.Identification
        What :func:`sandlash.identify.identify` returned.
    name : str, default "identified"
        The system's name in the file.
    description : str, optional
        Its description.
    dt_source : str, optional
        Where the sample time came from (e.g. "t column of rig.csv" or "--dt");
        left out of the table when empty.

    Returns
    -------
    str
        The TOML text of :func:`scenario_to_toml` with the comment lines on the
        identification inserted after its first line and the ``[identified]`` table
        at the end.
    """

    text = scenario_to_toml(from_identification(result, name, description))
    head, rest = text.split("\n", 1)
    norm = "m1 = 1, B22[0] = 1" if not result.structure.p1 else "m1 = 1, B22[0] free, y_1 = o (the motor encoder)"
    notes = [f"# identified with orders ({result.structure.n1}, {result.structure.n2}), criterion "
             f"{result.criterion}, normalised {norm} (docs/identification.md)",
             f"# simulation fit on the record {result.fit:.4f}; standard errors:"]
    notes += ["#   " + line for line in result.table().splitlines()]
    items: list[tuple[str, Any]] = [("play_u", result.play_u), ("play_u_std", result.play_u_std)]
    for j, (value, std) in enumerate(zip(result.play_y, result.play_y_std)):
        items += [(f"play_y_{j + 1}", value), (f"play_y_{j + 1}_std", std)]
    items += [("fit", result.fit), ("converged", bool(result.converged)), ("criterion", result.criterion)]
    if dt_source:
        items.append(("dt_source", dt_source))
    if result.sources:
        items.append(("records", list(result.sources)))
    if result.initial and result.structure.p == 1:
        items.append(("offsets", [s.offset for s in result.initial]))
    elif result.initial:  # one list per output: offsets_y_j holds each record's offset of y_j
        for j in range(result.structure.p):
            items.append((f"offsets_y_{j + 1}", [float(np.asarray(s.offset).reshape(-1)[j]) for s in result.initial]))
    items += [("offsets_estimated", bool(result.offsets_estimated)), ("steps", int(result.steps))]
    table = ["", "# what the identification found (docs/identification.md); the model does not use it",
             "[identified]"]
    for key, value in items:
        if isinstance(value, bool):
            table.append(f"{key} = {'true' if value else 'false'}")
        elif isinstance(value, list) and value and isinstance(value[0], str):
            table.append(f"{key} = [" + ", ".join(_toml_string(v) for v in value) + "]")
        elif isinstance(value, (float, np.floating)) and not math.isfinite(float(value)):
            continue  # a withheld standard error
        else:
            table.append(f"{key} = {_toml_value(value, 'identified.' + key)}")
    return "\n".join([head, *notes, rest]) + "\n".join(table) + "\n"


def write_identified(path: PathLike, result: Identification, name: str = "identified", description: str = "",
                     dt_source: str = "") -> Path:
    """Writes :func:`identification_to_toml` to ``path``, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        The system file to write.
    result : sandlash.identify.Identification
        What :func:`sandlash.identify.identify` returned.
    name : str, default "identified"
        The system's name in the file.
    description : str, optional
        Its description.
    dt_source : str, optional
        Where the sample time came from, for the ``[identified]`` table.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    return write_text(path, identification_to_toml(result, name, description, dt_source))


# ---------------------------------------------------------------------------------------
# Long records: CSV read and written in chunks of rows (sandlash.stream)
#
# The readers above hold the whole file as text; these read the same files (the same
# dialect, the same checks, the same messages) a chunk of rows at a time, so a record of
# any length is read in bounded memory. read_column_chunks is the one place that turns a
# file into number columns: a faster parser replaces its body and nothing else.

CHUNK_ROWS = 8192  # about 1.2 MB of text per column of the file held at a time


@dataclasses.dataclass(frozen=True)
class ColumnSpec:
    """A column :func:`read_column_chunks` parses, and how.

    Each parameter is also the field of that name.

    Parameters
    ----------
    name : str
        The column's name in the header.
    missing_ok : bool
        Whether an empty or NaN cell is accepted (as NaN, a missing value), as for
        ``y`` and the states; otherwise every cell must be a finite number.
    what : str
        What the column holds, for the error message ("the input u", "a measurement").
    """

    name: str
    missing_ok: bool
    what: str


@dataclasses.dataclass(frozen=True)
class ColumnChunk:
    """Consecutive data rows of a CSV file as number columns.

    Each parameter is also the field of that name.

    Parameters
    ----------
    start : int
        The 0-based index of the chunk's first data row in the file (its time step k).
    columns : dict of str to ndarray
        Each requested column's values for these rows, float64, NaN for a missing
        cell where that is allowed.
    """

    start: int
    columns: dict[str, NDArray[np.float64]]

    @property
    def rows(self) -> int:
        """The number of rows in the chunk."""
        return next(iter(self.columns.values())).shape[0] if self.columns else 0


def _open_error(exc: BaseException, name: str, line: Optional[int]) -> InputError:
    """The InputError of :func:`_read_table` for an exception met while reading."""
    if isinstance(exc, FileNotFoundError):
        return InputError("no such file", name)
    if isinstance(exc, IsADirectoryError):
        return InputError("is a folder, expected a CSV file", name)
    if isinstance(exc, UnicodeDecodeError):
        return InputError("is not a text file (expected UTF-8 CSV)", name)
    if isinstance(exc, csv.Error):
        return InputError(f"not readable as CSV: {exc}", name, line=line)
    assert isinstance(exc, OSError)
    return InputError(f"cannot be read: {exc.strerror or exc}", name)


def _check_header(name: str, line: int, header: list[str]) -> list[str]:
    """The header checks of :func:`_read_table` and :func:`csv_row_chunks`: the header
    on line 1, not numbers, every column named once; the stripped names."""
    if line != 1 or not header:
        raise InputError("expected the header naming the columns (e.g. 't,u,y') on line 1, got an empty line",
                         name, line=1)
    header = [h.strip() for h in header]
    if all(_is_number(h) for h in header):
        raise InputError(f"no header: line 1 holds numbers ({', '.join(header)}); the first line must name "
                         f"the columns, e.g. 't,u,y'", name, line=1)
    first: dict[str, int] = {}
    for j, h in enumerate(header):
        if not h:
            raise InputError(f"column {j + 1} of the header has no name", name, line=1)
        if h in first:
            raise InputError(f"column name {h!r} appears twice (columns {first[h] + 1} and {j + 1})", name, line=1)
        first[h] = j
    return header


def csv_row_chunks(path: PathLike, chunk_rows: int = CHUNK_ROWS) -> Generator[_Table, None, None]:
    """Reads a CSV file as :func:`read_csv` does, a chunk of rows at a time.

    The dialect and the checks are :func:`read_csv`'s: UTF-8 (a byte-order mark
    allowed), the header on line 1 (not empty, not all numbers, every column named
    once), every row as wide as the header, blank lines at the end ignored and a blank
    line between rows an error; the messages are the same. A file with several faults
    may be reported by another of them: this reader reports the first it meets (the
    header, then the selected columns, then row by row: the CSV syntax, the width, the
    cells), where :func:`read_data` reads the whole file first and reports any fault of
    the CSV syntax, then of the header, of any row's width, then a missing column, then
    the cells column by column.

    Parameters
    ----------
    path : str or os.PathLike
        The CSV file.
    chunk_rows : int, default CHUNK_ROWS
        The most data rows in one chunk (>= 1).

    Yields
    ------
    _Table
        First the header alone (no rows), then chunks of at most ``chunk_rows`` data
        rows, each with the raw cell text of every column and each row's 1-based line.

    Raises
    ------
    InputError
        As :func:`read_csv`, when the fault is met.
    """
    if isinstance(chunk_rows, bool) or int(chunk_rows) != chunk_rows or chunk_rows < 1:
        raise ValueError(f"chunk_rows must be an integer >= 1, got {chunk_rows!r}")
    chunk_rows = int(chunk_rows)
    name = os.fspath(path)
    reader = None
    try:
        with open(name, encoding="utf-8-sig", newline="") as f:
            reader = csv.reader(f, strict=True)
            header: Optional[list[str]] = None
            for cells in reader:  # blank lines before the first row: an error unless nothing follows
                if cells:
                    header = cells
                    break
            if header is None:
                raise InputError("the file is empty; expected a header line naming the columns, e.g. 't,u,y'", name)
            # blank lines before it, or a header spanning lines (a quoted line break): an error
            header = _check_header(name, reader.line_num, header)
            width = len(header)
            yield _Table(header=header, columns={h: [] for h in header}, lines=[])
            rows: list[list[str]] = []
            lines: list[int] = []
            blank: Optional[int] = None  # the first blank line not yet followed by a row
            for cells in reader:
                if len(cells) != width:
                    if not cells:
                        if blank is None:
                            blank = reader.line_num
                        continue
                    if blank is None:
                        raise InputError(f"the row has {_count(len(cells), 'cell', 'cells')} but the header "
                                         f"(line 1) has {_count(width, 'column', 'columns')} ({', '.join(header)})",
                                         name, line=reader.line_num)
                if blank is not None:
                    raise InputError(f"the row is empty but the header (line 1) has "
                                     f"{_count(width, 'column', 'columns')} ({', '.join(header)})", name, line=blank)
                rows.append(cells)
                lines.append(reader.line_num)
                if len(rows) == chunk_rows:
                    table = _chunk_table(header, rows, lines)
                    rows, lines = [], []  # the text of one chunk is held at a time
                    yield table
                    del table
            if rows:
                yield _chunk_table(header, rows, lines)
    except InputError:
        raise
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        line = reader.line_num if reader is not None else None
        raise _open_error(exc, name, line) from None


def _chunk_table(header: list[str], rows: list[list[str]], lines: list[int]) -> _Table:
    return _Table(header=header, columns={h: [r[j] for r in rows] for j, h in enumerate(header)}, lines=lines)


class _AskPython(Exception):
    """Arrow's CSV reader met something it may not read as the Python parser does: the
    Python parser reads on from the first row not yet yielded."""


class _CheckedBytes:
    """The bytes of a CSV file for Arrow's reader, watched as they pass: a quote or a NUL
    (which Arrow, reading without quoting, would take otherwise than :mod:`csv`) or
    bytes that are not UTF-8 (which Arrow need not look at in the columns not read)
    set ``doubt``."""

    def __init__(self, handle: IO[bytes]) -> None:
        import codecs

        self._handle = handle
        self._utf8 = codecs.getincrementaldecoder("utf-8")()
        self.doubt = False
        self.closed = False

    def read(self, size: int = -1) -> bytes:
        block = self._handle.read(size)
        if b'"' in block or b"\0" in block:
            self.doubt = True
        elif not block.isascii():
            try:
                self._utf8.decode(block, final=not block)
            except UnicodeDecodeError:
                self.doubt = True
        return block

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return False

    def close(self) -> None:
        self.closed = True


class _Rechunk:
    """Cuts number columns arriving in batches of any length into chunks of exactly
    ``rows`` rows (the last may be shorter), as the Python parser yields them."""

    def __init__(self, rows: int) -> None:
        self.rows = rows
        self._held: list[dict[str, NDArray[Any]]] = []
        self._count = 0

    def add(self, columns: dict[str, NDArray[Any]]) -> Iterator[dict[str, NDArray[Any]]]:
        m = next(iter(columns.values())).shape[0] if columns else 0
        if m:
            self._held.append(columns)
            self._count += m
        while self._count >= self.rows:
            yield self._take(self.rows)

    def rest(self) -> Iterator[dict[str, NDArray[Any]]]:
        if self._count:
            yield self._take(self._count)

    def _take(self, rows: int) -> dict[str, NDArray[Any]]:
        held = self._held[0] if len(self._held) == 1 else \
            {k: np.concatenate([h[k] for h in self._held]) for k in self._held[0]}
        out = {k: v[:rows] for k, v in held.items()}
        left = {k: v[rows:] for k, v in held.items()}
        self._count -= rows
        self._held = [left] if self._count else []
        return out


def _arrow_csv_chunks(path: PathLike, header: list[str], specs: Sequence[ColumnSpec], chunk_rows: int,
                      check_t: bool, dt: Optional[float]) -> Iterator[ColumnChunk]:
    """The chunks of :func:`read_column_chunks`, parsed by Arrow. Raises
    :class:`_AskPython` before yielding a chunk it has any doubt about: a row Arrow
    cannot parse, a cell that is not a finite number (or, where allowed, NaN or
    empty), a ``k`` or ``t`` that fails its check, a quote, a NUL, a byte that is not
    UTF-8, no data rows."""
    try:
        import pyarrow as pa
        import pyarrow.csv as pcsv
    except ImportError:  # pragma: no cover - pyarrow is a dependency
        raise _AskPython() from None
    names = [s.name for s in specs]
    wanted = names + (["k"] if "k" in header and "k" not in names else [])
    index = {h: j for j, h in enumerate(header)}
    keys = {name: f"c{index[name]}" for name in wanted}  # Arrow's names: the header's own may repeat once stripped
    types = {keys[name]: (pa.int64() if name == "k" and name not in names else pa.float64()) for name in wanted}
    try:
        raw = open(os.fspath(path), "rb")
    except OSError:
        raise _AskPython() from None
    watched = _CheckedBytes(raw)
    with raw:
        try:
            reader = pcsv.open_csv(
                watched,
                read_options=pcsv.ReadOptions(column_names=[f"c{j}" for j in range(len(header))], skip_rows=1,
                                              block_size=1 << 22, use_threads=False),
                parse_options=pcsv.ParseOptions(quote_char=False, ignore_empty_lines=False),
                convert_options=pcsv.ConvertOptions(column_types=types, include_columns=list(keys.values()),
                                                    null_values=[""], strings_can_be_null=False,
                                                    quoted_strings_can_be_null=False))
        except (pa.ArrowException, OSError, ValueError):
            raise _AskPython() from None
        rechunk = _Rechunk(chunk_rows)
        start = 0
        last: dict[str, float] = {}  # k and t of the last row yielded

        def checked(columns: dict[str, NDArray[Any]]) -> ColumnChunk:
            nonlocal start
            if watched.doubt:
                raise _AskPython()
            m = next(iter(columns.values())).shape[0]
            for spec in specs:
                v = columns[spec.name]
                bad = np.isinf(v) if spec.missing_ok else ~np.isfinite(v)
                if bad.any():
                    raise _AskPython()
            if "k" in columns:
                k = columns["k"].astype(np.float64)
                prev = last.get("k", None)
                if (prev is None and not k[0] >= 0) or (prev is not None and k[0] != prev + 1) \
                        or (m > 1 and not np.all(np.diff(k) == 1)):
                    raise _AskPython()
                last["k"] = float(k[-1])
            if check_t and "t" in columns:
                t = columns["t"]
                if "t" in last:
                    t = np.concatenate([[last["t"]], t])
                try:
                    _check_t(path, _Table(header=["t"], columns={}, lines=range(t.shape[0])), t, dt)
                except InputError:
                    raise _AskPython() from None
                last["t"] = float(t[-1])
            chunk = ColumnChunk(start=start, columns={s.name: columns[s.name] for s in specs})
            start += m
            return chunk

        while True:
            try:
                batch = reader.read_next_batch()
            except StopIteration:
                break
            except (pa.ArrowException, OSError, ValueError):
                raise _AskPython() from None
            columns: dict[str, NDArray[Any]] = {}
            for name in wanted:
                col = batch.column(keys[name])
                if col.null_count and (name == "k" or not next(s.missing_ok for s in specs if s.name == name)):
                    raise _AskPython()  # an empty cell (or a blank line) where a number is needed
                columns[name] = col.to_numpy(zero_copy_only=False)
            if "k" in columns and columns["k"].dtype.kind == "f":  # k selected as a number: integers only
                if not np.all(columns["k"] == np.round(columns["k"])):
                    raise _AskPython()
            for part in rechunk.add(columns):
                yield checked(part)
        if watched.doubt:
            raise _AskPython()
        for part in rechunk.rest():
            yield checked(part)
        if start == 0:
            raise _AskPython()  # no data rows: the Python parser's message


# ---------------------------------------------------------------------------------------
# Parquet records

def is_parquet(path: PathLike) -> bool:
    """Whether a record or an output is a Parquet file: its name ends in ``.parquet``
    (any case). Every other name is CSV.

    Parameters
    ----------
    path : str or os.PathLike
        The file's name.

    Returns
    -------
    bool
        True for ``*.parquet``.
    """
    return os.fspath(path).lower().endswith(".parquet")


def _parquet_file(path: PathLike) -> Any:
    """The open :class:`pyarrow.parquet.ParquetFile`, or the InputError naming the file."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    name = os.fspath(path)
    if os.path.isdir(name):
        raise InputError("is a folder, expected a Parquet file", name)
    try:
        return pq.ParquetFile(name)
    except FileNotFoundError:
        raise InputError("no such file", name) from None
    except OSError as exc:
        if getattr(exc, "strerror", None):
            raise InputError(f"cannot be read: {exc.strerror}", name) from None
        raise InputError(f"not readable as Parquet: {exc}", name) from None
    except pa.ArrowException as exc:
        raise InputError(f"not readable as Parquet: {exc}", name) from None


def _parquet_header(path: PathLike, pf: Any) -> _Table:
    """The header of a Parquet record (its column names) as a table without rows."""
    header = [str(h) for h in pf.schema_arrow.names]
    first: dict[str, int] = {}
    for j, h in enumerate(header):
        if not h.strip():
            raise InputError(f"column {j + 1} has no name", path)
        if h in first:
            raise InputError(f"column name {h!r} appears twice (columns {first[h] + 1} and {j + 1})", path)
        first[h] = j
    return _Table(header=header, columns={h: [] for h in header}, lines=[], unit="row")


def _parquet_numbers(path: PathLike, column: Any, name: str, start: int, missing_ok: bool,
                     what: str) -> NDArray[np.float64]:
    """A Parquet column as float64 with :func:`_parse_column`'s checks (a null is an
    empty cell); the messages name the 1-based data row."""
    import pyarrow as pa

    kind = column.type
    if not (pa.types.is_floating(kind) or pa.types.is_integer(kind)):
        raise InputError(f"the column holds {kind} values; {what} must be numbers (floating point or integer)",
                         path, column=name)
    v = column.to_numpy(zero_copy_only=False).astype(np.float64, copy=False)
    expected = "a finite number or an empty cell (missing)" if missing_ok else "a finite number"
    nulls = np.asarray(column.is_null().to_numpy(zero_copy_only=False), dtype=bool) if column.null_count else None
    if nulls is not None and not missing_ok:
        i = int(np.flatnonzero(nulls)[0])
        raise InputError(f"empty cell (null); {what} must be {expected}", path, row=start + i + 1, column=name)
    bad = np.isinf(v) if missing_ok else ~np.isfinite(v)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(f"{float(v[i])!r} is not finite; {what} must be {expected}", path, row=start + i + 1,
                         column=name)
    return v


def _parquet_column_chunks(path: PathLike, select: Callable[[_Table], Sequence[ColumnSpec]], chunk_rows: int,
                           check_t: bool, dt: Optional[float]) -> Iterator[ColumnChunk]:
    """:func:`read_column_chunks` of a Parquet file, in record batches."""
    import pyarrow as pa

    if isinstance(chunk_rows, bool) or int(chunk_rows) != chunk_rows or chunk_rows < 1:
        raise ValueError(f"chunk_rows must be an integer >= 1, got {chunk_rows!r}")
    pf = _parquet_file(path)
    head = _parquet_header(path, pf)
    specs = list(select(head))
    names = [s.name for s in specs]
    wanted = names + (["k"] if "k" in head.columns and "k" not in names else [])
    if "k" in wanted:
        kind = pf.schema_arrow.field("k").type
        if not pa.types.is_integer(kind):
            raise InputError(f"the column holds {kind} values; k must be integers >= 0 (the step numbers)", path,
                             column="k")
    rechunk = _Rechunk(int(chunk_rows))
    start = 0
    last: dict[str, float] = {}

    def checked(columns: dict[str, NDArray[Any]]) -> ColumnChunk:
        nonlocal start
        m = next(iter(columns.values())).shape[0]
        rows = range(start + 1, start + m + 1)
        if "k" in columns:
            k = columns["k"]
            prev = last.get("k")
            ks = k if prev is None else np.concatenate([[prev], k])
            at = rows if prev is None else range(start, start + m + 1)
            if prev is None and k[0] < 0:
                raise InputError(f"{int(k[0])} is not a step number; k must be an integer >= 0", path, row=rows[0],
                                 column="k")
            steps = np.diff(ks)
            off = np.flatnonzero(steps != 1)
            if off.size:
                i = int(off[0]) + 1
                a, b = int(ks[i - 1]), int(ks[i])
                how = "repeats" if b == a else "goes backwards" if b < a else f"skips {b - a - 1} " \
                    f"step{'s' if b - a > 2 else ''}"
                raise InputError(f"k = {b} after k = {a} on row {at[i - 1]}: k {how}; expected one row per step, k "
                                 f"rising by 1 (a missing measurement is an empty y cell, not a missing row)", path,
                                 row=at[i], column="k")
            last["k"] = float(k[-1])
        if check_t and "t" in columns:
            t = columns["t"]
            at = rows
            if "t" in last:
                t, at = np.concatenate([[last["t"]], t]), range(start, start + m + 1)
            _check_t(path, _Table(header=["t"], columns={}, lines=at, unit="row"), t, dt)
            last["t"] = float(t[-1])
        chunk = ColumnChunk(start=start, columns={s.name: columns[s.name] for s in specs})
        start += m
        return chunk

    done = 0
    try:
        batches = pf.iter_batches(batch_size=max(int(chunk_rows), 1024), columns=wanted)
        for batch in batches:
            columns: dict[str, NDArray[Any]] = {}
            for spec in specs:
                columns[spec.name] = _parquet_numbers(path, batch.column(spec.name), spec.name, done,
                                                      spec.missing_ok, spec.what)
            if "k" in wanted:
                kcol = batch.column("k")
                if kcol.null_count:
                    i = int(np.flatnonzero(np.asarray(kcol.is_null().to_numpy(zero_copy_only=False)))[0])
                    raise InputError("empty cell (null); k must be an integer >= 0", path, row=done + i + 1,
                                     column="k")
                columns["k"] = kcol.to_numpy(zero_copy_only=False).astype(np.int64)
            done += batch.num_rows
            for part in rechunk.add(columns):
                yield checked(part)
    except pa.ArrowException as exc:
        raise InputError(f"not readable as Parquet: {exc}", path) from None
    for part in rechunk.rest():
        yield checked(part)
    if start == 0:
        _require_rows(path, _Table(header=[], columns={}, lines=[]))


def write_parquet(path: PathLike, header: Sequence[str], columns: Sequence[ArrayLike]) -> None:
    """Writes columns of equal length as a Parquet file, atomically (as
    :func:`write_csv`, which calls it for a name ending in ``.parquet``).

    Parameters
    ----------
    path : str or os.PathLike
        The file to write; its folder must exist.
    header : list of str
        Column names, distinct and non-empty.
    columns : list of array_like, each (N,)
        One per name: floats as float64 (NaN kept: a missing value, as an empty CSV
        cell), integers as int64, booleans as booleans, strings as strings.

    Raises
    ------
    ValueError
        If the names and columns do not match (nothing is written then).
    """
    names = _checked_names(header)
    with write_csv_chunks(path, names) as writer:
        writer.write(columns)


# Rows a streamed Parquet file gathers into one row group (bounded memory, few groups).
PARQUET_GROUP_ROWS = 1 << 17


def _arrow_column(a: ArrayLike, name: str) -> Any:
    import pyarrow as pa

    v = np.asarray(a)
    if v.ndim != 1:
        raise ValueError(f"column {name!r} must be one-dimensional, got shape {v.shape}")
    kind = v.dtype.kind
    if kind == "f":
        return pa.array(v.astype(np.float64, copy=False))
    if kind in "iu":
        return pa.array(v.astype(np.int64, copy=False))
    if kind == "b":
        return pa.array(v)
    if kind in "USO":
        return pa.array([_format_cell(x, name) if not isinstance(x, str) else x for x in v.tolist()], pa.string())
    raise ValueError(f"column {name!r} has dtype {v.dtype}; expected numbers, booleans or strings")


class ParquetChunkWriter:
    """Writes the rows of a Parquet file chunk by chunk (made by :func:`write_csv_chunks`
    for a name ending in ``.parquet``), in row groups of :data:`PARQUET_GROUP_ROWS`.

    Parameters
    ----------
    handle : binary file object
        The open file (inside :func:`atomic_write`).
    header : list of str
        The checked column names.
    """

    def __init__(self, handle: IO[bytes], header: list[str]) -> None:
        self._handle = handle
        self._header = header
        self._writer: Any = None
        self._schema: Any = None
        self._held: list[Any] = []
        self._held_rows = 0
        self.rows = 0

    def write(self, columns: Sequence[ArrayLike]) -> None:
        """Writes the next rows: one array per column (the first call fixes each
        column's type).

        Parameters
        ----------
        columns : list of array_like, each (m,)
            One per column name, of equal length.
        """
        import pyarrow as pa

        header = self._header
        if len(columns) != len(header):
            raise ValueError(f"{len(header)} column names but {len(columns)} columns")
        arrays = [_arrow_column(c, h) for h, c in zip(header, columns)]
        lengths = {len(a) for a in arrays}
        if len(lengths) > 1:
            detail = ", ".join(f"{h}: {len(a)}" for h, a in zip(header, arrays))
            raise ValueError(f"columns have different lengths ({detail})")
        if self._schema is None:
            self._schema = pa.schema([pa.field(h, a.type) for h, a in zip(header, arrays)])
        else:
            arrays = [a.cast(f.type) for a, f in zip(arrays, self._schema)]
        batch = pa.RecordBatch.from_arrays(arrays, schema=self._schema)
        self._held.append(batch)
        self._held_rows += batch.num_rows
        self.rows += batch.num_rows
        if self._held_rows >= PARQUET_GROUP_ROWS:
            self._flush()

    def _flush(self) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        if self._writer is None:
            if self._schema is None:  # no rows at all: every column float64
                self._schema = pa.schema([pa.field(h, pa.float64()) for h in self._header])
            self._writer = pq.ParquetWriter(self._handle, self._schema)
        if self._held:
            self._writer.write_table(pa.Table.from_batches(self._held, schema=self._schema),
                                     row_group_size=max(self._held_rows, 1))
        self._held, self._held_rows = [], 0

    def close(self) -> None:
        """Writes the rows held and the file's footer."""
        self._flush()
        self._writer.close()


def _checked_names(header: Sequence[str]) -> list[str]:
    """The column names as str, each non-empty and given once (else ValueError)."""
    names = [str(h) for h in header]
    seen: set[str] = set()
    for h in names:
        if not h.strip():
            raise ValueError("column names must not be empty")
        if h in seen:
            raise ValueError(f"column name {h!r} appears twice")
        seen.add(h)
    return names


def read_column_chunks(path: PathLike, select: Callable[[_Table], Sequence[ColumnSpec]],
                       chunk_rows: int = CHUNK_ROWS, *, check_t: bool = False,
                       dt: Optional[float] = None) -> Iterator[ColumnChunk]:
    """Reads number columns of a record (CSV, or Parquet by the name's ending
    ``.parquet``) a chunk of rows at a time, with the checks and messages of
    :func:`read_data`.

    The one function that turns a file into numbers for the streaming commands. A CSV
    file is parsed by Arrow's streaming reader (:mod:`pyarrow.csv`); where it meets
    anything it does not read as Python's :mod:`csv` does (a quote, a NUL, a blank line,
    a cell that is not a plain number, a row of another width, a check that fails), the
    rest of the file from the first row not yet yielded is read by the Python parser,
    which gives the message (naming the line and column) or reads on. A Parquet file is
    read in record batches (:meth:`pyarrow.parquet.ParquetFile.iter_batches`).

    Parameters
    ----------
    path : str or os.PathLike
        The CSV file (as :func:`read_csv` reads it), or a Parquet file (``.parquet``,
        columns of numbers; its messages name the 1-based data row).
    select : callable
        Called once with the header (a table without rows: ``.header``, and
        ``.columns`` keyed by name); returns the columns to parse. It raises
        :class:`InputError` for a missing column.
    chunk_rows : int, default CHUNK_ROWS
        The most rows in one chunk.
    check_t : bool, default False
        Also check a parsed column ``t`` as the one-shot readers do (times >= 0,
        rising, and stepping by ``dt`` when given), across chunk boundaries too. A
        column ``k``, where present, is always checked (rising by 1 per row).
    dt : float, optional
        The sample time ``t`` must step by (``read_data``'s check).

    Yields
    ------
    ColumnChunk
        Consecutive chunks of the selected columns, at least one.

    Raises
    ------
    InputError
        As :func:`csv_row_chunks`, as ``select``, when a cell is not what its
        :class:`ColumnSpec` accepts (naming the file, the line and the column, as
        :func:`read_data` does), and when the file has no data rows.
    """
    if is_parquet(path):
        yield from _parquet_column_chunks(path, select, chunk_rows, check_t, dt)
        return
    chunks = csv_row_chunks(path, chunk_rows)
    head = next(chunks)  # the header, by the Python parser: its checks and messages
    specs = list(select(head))
    if not _regular_file(path):  # a pipe can be read once: the Python parser reads on
        yield from _python_column_chunks(path, specs, chunk_rows, check_t, dt, parsed=chunks)
        return
    chunks.close()
    done = 0
    try:
        for chunk in _arrow_csv_chunks(path, head.header, specs, int(chunk_rows), check_t, dt):
            yield chunk
            done += chunk.rows
        return
    except _AskPython:
        pass
    yield from _python_column_chunks(path, specs, chunk_rows, check_t, dt, skip=done)


def _regular_file(path: PathLike) -> bool:
    try:
        return stat.S_ISREG(os.stat(path).st_mode)
    except OSError:
        return False


def _python_column_chunks(path: PathLike, specs: Sequence[ColumnSpec], chunk_rows: int, check_t: bool,
                          dt: Optional[float], skip: int = 0,
                          parsed: Optional[Iterator[_Table]] = None) -> Iterator[ColumnChunk]:
    """:func:`read_column_chunks` by the Python parser (:func:`csv_row_chunks`), from
    the data row ``skip`` on (the rows before it are read and checked, not yielded);
    ``parsed``: the parser's chunks, its header already taken."""
    if parsed is None:
        parsed = csv_row_chunks(path, chunk_rows)
        next(parsed)
    chunks = parsed
    start = 0
    # the last row of the previous chunk (its line, k cell and t), so that the order
    # checks see across chunk boundaries
    last: Optional[tuple[int, Optional[str], Optional[float]]] = None
    for table in chunks:
        if "k" in table.columns:
            ks, lines = table.columns["k"], table.lines
            if last is not None and last[1] is not None:
                ks, lines = [last[1]] + ks, [last[0]] + list(lines)
            _check_k(path, _Table(header=["k"], columns={"k": ks}, lines=lines))
        columns = {s.name: _parse_column(path, table, s.name, missing_ok=s.missing_ok, what=s.what) for s in specs}
        if check_t and "t" in columns:
            t, lines = columns["t"], table.lines
            if last is not None and last[2] is not None:
                t, lines = np.concatenate([[last[2]], t]), [last[0]] + list(lines)
            _check_t(path, _Table(header=["t"], columns={}, lines=lines), t, dt)
        if table.lines:
            last = (table.lines[-1], table.columns["k"][-1] if "k" in table.columns else None,
                    float(columns["t"][-1]) if "t" in columns else None)
        rows = len(table.lines)
        del table  # the chunk's text, before the numbers are used
        if start + rows > skip:
            cut = max(0, skip - start)
            yield ColumnChunk(start=start + cut, columns={k: v[cut:] for k, v in columns.items()} if cut else columns)
        start += rows
    if start == 0:
        _require_rows(path, _Table(header=[], columns={}, lines=[]))


def data_columns(table: _Table, system: SandwichSystem, path: PathLike) -> tuple[list[ColumnSpec], list[str], bool,
                                                                                  list[str], list[str]]:
    """The columns :func:`read_data` reads, from a header, with its checks.

    Parameters
    ----------
    table : _Table
        The header (as the first item of :func:`csv_row_chunks`).
    system : SandwichSystem
        Says how many outputs and states to look for.
    path : str or os.PathLike
        The file, for the messages.

    Returns
    -------
    specs : list of ColumnSpec
        ``u``, the outputs, ``t`` and the states where present, in :func:`read_data`'s
        order.
    y_names : list of str
        The output columns.
    has_t : bool
        Whether there is a column ``t``.
    x_names, clean_names : list of str
        The true and the clean state columns when all of them are present, else empty.

    Raises
    ------
    InputError
        As :func:`read_data` for a missing ``u`` or output column.
    """
    y_names = _input_and_output_columns(path, table, system)
    specs = [ColumnSpec("u", False, "the input u")] + [ColumnSpec(n, True, "a measurement") for n in y_names]
    has_t = "t" in table.columns
    if has_t:
        specs.append(ColumnSpec("t", False, "the time t"))
    found: list[list[str]] = []
    for prefix in ("x", "clean_x"):
        names = _state_columns(prefix, system)
        present = all(n in table.columns for n in names)
        found.append(names if present else [])
        if present:
            specs += [ColumnSpec(n, True, "a state") for n in names]
    return specs, y_names, has_t, found[0], found[1]


def u_columns(table: _Table, path: PathLike) -> list[ColumnSpec]:
    """The column :func:`read_u` reads, from a header, with its check.

    Parameters
    ----------
    table : _Table
        The header (as the first item of :func:`csv_row_chunks`).
    path : str or os.PathLike
        The file, for the message.

    Returns
    -------
    list of ColumnSpec
        The column ``u`` alone.

    Raises
    ------
    InputError
        When there is no column ``u``.
    """
    _require(path, table, ["u"], "the input")
    return [ColumnSpec("u", False, "the input u")]


class CsvChunkWriter:
    """Writes the rows of a CSV file chunk by chunk (made by :func:`write_csv_chunks`).

    Parameters
    ----------
    handle : file object
        The open text file (inside :func:`atomic_write`).
    header : list of str
        The checked column names (already written).
    """

    def __init__(self, handle: IO, header: list[str]) -> None:
        self._handle = handle
        self._header = header
        self.rows = 0

    def write(self, columns: Sequence[ArrayLike]) -> None:
        """Writes the next rows: one array per column, as :func:`write_csv` formats them.

        Parameters
        ----------
        columns : list of array_like, each (m,)
            One per column name, of equal length.
        """
        text = _rows_text(self._header, columns)
        self._handle.write(text)
        self.rows += np.asarray(columns[0]).shape[0] if len(columns) else 0


@contextlib.contextmanager
def write_csv_chunks(path: PathLike, header: Sequence[str]) -> Iterator[CsvChunkWriter]:
    """Writes a CSV file chunk by chunk, atomically: the bytes :func:`write_csv` writes
    for the same columns, whatever the chunks. A name ending in ``.parquet`` is written
    as Parquet instead (a :class:`ParquetChunkWriter`, row groups of
    :data:`PARQUET_GROUP_ROWS` rows, the same table whatever the chunks).

    Parameters
    ----------
    path : str or os.PathLike
        The CSV (or Parquet) file to write; its folder must exist. The file appears when the ``with``
        block ends normally; when it raises, no file is left (an existing one is left
        untouched), as with :func:`atomic_write`.
    header : list of str
        Column names, distinct and non-empty; written as line 1.

    Yields
    ------
    CsvChunkWriter
        Its :meth:`~CsvChunkWriter.write` takes the next rows, one array per column.

    Raises
    ------
    ValueError
        If a name is empty or repeated (nothing is written then).
    """
    names = _checked_names(header)
    if is_parquet(path):
        with atomic_write(path, "wb") as fh:
            parquet = ParquetChunkWriter(fh, names)
            yield parquet  # type: ignore[misc]
            parquet.close()
        return
    with atomic_write(path) as f:
        writer = CsvChunkWriter(f, names)
        csv.writer(f, lineterminator="\n").writerow(names)
        yield writer


__all__ += ["SpooledColumn", "spool_column"]


class SpooledColumn:
    """A column of float64 numbers in a temporary file, to be read back in chunks any
    number of times, by any number of threads at once (made by :func:`spool_column`).

    Parameters
    ----------
    fd : int
        The open file holding the numbers (8 bytes each, native order).
    rows : int
        How many it holds.
    """

    def __init__(self, fd: int, rows: int) -> None:
        self._fd = fd
        self.rows = int(rows)

    def read(self, start: int, rows: int) -> NDArray[np.float64]:
        """Rows ``start .. start + rows - 1`` (fewer at the end).

        Parameters
        ----------
        start : int
            The first row.
        rows : int
            How many.

        Returns
        -------
        (m,) ndarray
            The numbers, a new array (m = ``rows``, or what is left).
        """
        rows = max(0, min(int(rows), self.rows - int(start)))
        out = np.empty(rows)
        view = out.data.cast("B")
        done = 0
        while done < view.nbytes:  # pread at an offset: no shared file position between threads
            got = os.preadv(self._fd, [view[done:]], 8 * int(start) + done)
            if got <= 0:
                raise OSError(errno.EIO, f"the spooled column ended after {(done + got) // 8} of {rows} rows")
            done += got
        return out

    def chunks(self, chunk_rows: int = CHUNK_ROWS) -> Iterator[NDArray[np.float64]]:
        """The whole column, from its first row, in chunks.

        Parameters
        ----------
        chunk_rows : int, default CHUNK_ROWS
            Rows per chunk (the last may be shorter).

        Yields
        ------
        (m,) ndarray
            Consecutive pieces of the column.
        """
        for start in range(0, self.rows, int(chunk_rows)):
            yield self.read(start, chunk_rows)


@contextlib.contextmanager
def spool_column(pieces: Iterable[ArrayLike]) -> Iterator[SpooledColumn]:
    """Holds a column given in pieces (such as a CSV column read in chunks) in a
    temporary file instead of memory, 8 bytes a row, for as long as the ``with`` block
    runs.

    The file is made with ``tempfile.TemporaryFile`` in ``tempfile.gettempdir()``: it
    has no name (it is unlinked as it is made), so nothing is left after the block,
    whatever ends it, a signal or a crash included.

    Parameters
    ----------
    pieces : iterable of (m,) array_like
        The column, in consecutive pieces; consumed before the block starts (an error
        it raises, such as the :class:`InputError` of a bad cell, propagates, and
        nothing remains).

    Yields
    ------
    SpooledColumn
        The column, to be read in chunks.

    Raises
    ------
    OSError
        When the temporary folder cannot hold the column (naming the folder).
    """
    folder = tempfile.gettempdir()
    try:
        handle = tempfile.TemporaryFile(dir=folder)
    except OSError as exc:
        raise OSError(exc.errno, f"cannot make a temporary file in {folder} to hold the input column: "
                                 f"{exc.strerror or exc}") from None
    with handle:
        rows = 0
        for piece in pieces:
            a = np.ascontiguousarray(piece, dtype=np.float64).reshape(-1)
            try:
                handle.write(a.tobytes())
            except OSError as exc:
                raise OSError(exc.errno, f"cannot hold the input column ({rows + a.shape[0]} rows, 8 bytes each) in "
                                         f"a temporary file in {folder}: {exc.strerror or exc}") from None
            rows += a.shape[0]
        handle.flush()
        yield SpooledColumn(handle.fileno(), rows)


# ---------------------------------------------------------------------------------------
# Checkpoints of streaming filters and trackers

__all__ += ["save_checkpoint", "load_checkpoint"]


def save_checkpoint(path: PathLike, obj: Union[StreamingFilter, StreamingTracker]) -> Path:
    """Writes the checkpoint of a streaming filter or tracker to a file, atomically.

    The file holds the bytes of ``obj.checkpoint()``: a marker, the format version, the
    system's core model, the running filter's whole state (for pf and rbpf the
    particles, their weights and the generator's state) and a checksum.

    Parameters
    ----------
    path : str or os.PathLike
        The file to write; its folder must exist. It appears whole or not at all (an
        existing file is replaced only when the new one is complete).
    obj : StreamingFilter or StreamingTracker
        What to save; it is not changed.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    if not isinstance(obj, (StreamingFilter, StreamingTracker)):
        raise ValueError(f"obj must be a sandlash.StreamingFilter or StreamingTracker, got {type(obj).__name__}")
    data = obj.checkpoint()
    with atomic_write(path, "wb") as fh:
        fh.write(data)
    return Path(path)


def load_checkpoint(path: PathLike, system: SandwichSystem) -> Union[StreamingFilter, StreamingTracker]:
    """Reads a checkpoint file written by :func:`save_checkpoint`: the filter or tracker,
    ready to continue bit for bit where it was saved.

    Parameters
    ----------
    path : str or os.PathLike
        The checkpoint file.
    system : SandwichSystem
        The system the filter or tracker was made for: the file must hold the same
        core model, bit for bit.

    Returns
    -------
    StreamingFilter or StreamingTracker
        Whichever the file holds.

    Raises
    ------
    InputError
        Naming the file: when it cannot be read, is not a checkpoint, has another format
        version, is truncated or corrupted (its checksum), or was made for another model
        (the first field that differs).
    """
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as exc:
        raise InputError(f"cannot read the checkpoint: {exc.strerror}", path) from None
    try:
        if _core.checkpoint_kind(data) == "tracker":
            return StreamingTracker.from_checkpoint(data, system)
        return StreamingFilter.from_checkpoint(data, system)
    except ValueError as exc:
        raise InputError(str(exc), path) from None


def one_line(exc: BaseException) -> str:
    """An exception as one line of text, naming the file where the exception knows it
    (an OSError's file name before its reason); the CLI's error line and a fleet's
    failed row both use it.

    Parameters
    ----------
    exc : BaseException
        The exception.

    Returns
    -------
    str
        Its message (or its type's name when it has none), whitespace collapsed.
    """
    if isinstance(exc, OSError) and exc.strerror:
        message = exc.strerror
        if exc.filename and str(exc.filename) not in message:
            message = f"{exc.filename}: {message}"
    else:
        message = str(exc) or type(exc).__name__
    return " ".join(message.split())


# --- a record's sample time (identify and fleet identify) ---------------------------------

def sample_time(data: Data, path: PathLike) -> Optional[float]:
    """The sample time a record's column t gives, for identification.

    Parameters
    ----------
    data : Data
        The record as :func:`read_record` reads it.
    path : str or os.PathLike
        Its file, for the message.

    Returns
    -------
    float or None
        The mean step of t, to 12 significant digits (the file's times carry
        rounding); None without a column t or with one row.

    Raises
    ------
    InputError
        A t that does not step evenly (to 1e-6 of the step), naming the file and the
        first line (CSV) or row (Parquet) whose step differs.
    """
    if data.t is None or data.t.shape[0] < 2:
        return None
    steps = np.diff(data.t)
    dt = float(f"{(data.t[-1] - data.t[0]) / (data.t.shape[0] - 1):.12g}")
    bad = np.flatnonzero(np.abs(steps - dt) > 1e-6 * abs(dt))
    if not dt > 0 or bad.size:
        i = int(bad[0]) if bad.size else 0
        # sample i + 1 is data row i + 2 (from 1), line i + 3 of a CSV (its header line 1)
        where = dict(row=i + 2, column="t") if is_parquet(path) else dict(line=i + 3)
        raise InputError(f"the column t is not evenly spaced (t steps by {steps[i]:.12g} there, by {dt:.12g} on "
                         "average): identification needs a uniform sample time", path, **where)
    return dt


def common_sample_time(found: Sequence[tuple[str, Optional[float]]], given: Optional[float],
                       what: str = "records of one model") -> tuple[float, str]:
    """The one sample time of several records, and where it came from.

    Parameters
    ----------
    found : sequence of (path, float or None)
        Each record's file and its :func:`sample_time`.
    given : float, optional
        The sample time given otherwise (``--dt``).
    what : str, default "records of one model"
        What the records are, for the message.

    Returns
    -------
    dt : float
        Their column t's step (all alike, and ``given`` when given must agree), else
        ``given``.
    source : str
        "t column of a.csv, b.csv" or "--dt".

    Raises
    ------
    InputError
        Records whose t step differently, a ``given`` that disagrees with them, or
        neither a column t nor ``given``.
    """
    timed = [(path, dt) for path, dt in found if dt is not None]
    for path, dt in timed[1:]:
        if abs(dt - timed[0][1]) > 1e-6 * timed[0][1]:
            raise InputError(f"{path} has the sample time {dt:g} (its column t), {timed[0][0]} has "
                             f"{timed[0][1]:g}: {what} must share the sample time")
    if timed:
        path, dt = timed[0]
        if given is not None and abs(given - dt) > 1e-6 * dt:
            raise InputError(f"--dt {given:g} disagrees with the column t of {path}, which steps by {dt:g}")
        return dt, "t column of " + ", ".join(os.path.basename(p) for p, _ in timed)
    if given is not None:
        return float(given), "--dt"
    raise InputError(f"{found[0][0]} has no column t: give the sample time with --dt (identification does not "
                     "assume one)")


# ---------------------------------------------------------------------------------------
# Tables as Parquet (the fleet's summaries and tracks), Parquet records, hashes, PNG bytes
#
# Kept apart from the record readers above: pyarrow is imported in these functions only.

from typing import Mapping  # noqa: E402  (here, beside its only users)

__all__ += ["write_table_parquet", "read_table_parquet", "read_parquet_arrays", "write_parquet_chunks",
            "ParquetTableWriter", "file_sha256", "remove_file", "png_bytes"]


def _arrow_table(columns: Mapping[str, Any], metadata: Optional[Mapping[str, str]] = None) -> Any:
    import pyarrow as pa

    names = [str(n) for n in columns]
    if not names:
        raise ValueError("a table needs at least one column")
    arrays = []
    for name, values in columns.items():
        if isinstance(values, (pa.Array, pa.ChunkedArray)):
            arrays.append(values)
        elif isinstance(values, np.ndarray):
            if values.ndim != 1:
                raise ValueError(f"column {name!r} must be one-dimensional, got shape {values.shape}")
            arrays.append(pa.array(values))
        else:
            arrays.append(pa.array(list(values)))
    lengths = {len(a) for a in arrays}
    if len(lengths) > 1:
        detail = ", ".join(f"{n}: {len(a)}" for n, a in zip(names, arrays))
        raise ValueError(f"columns have different lengths ({detail})")
    table = pa.Table.from_arrays(arrays, names=names)
    if metadata:
        table = table.replace_schema_metadata({str(k): str(v) for k, v in metadata.items()})
    return table


def write_table_parquet(path: PathLike, columns: Mapping[str, Any], *,
                        metadata: Optional[Mapping[str, str]] = None) -> Path:
    """Writes columns of equal length as a Parquet file, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        The file to write; its folder must exist. It appears whole or not at all.
    columns : mapping of str to array_like
        Column name to values: a one-dimensional numpy array, a list (None is a null:
        a float or string column may hold None), or a pyarrow array.
    metadata : mapping of str to str, optional
        Key-value pairs stored in the file's schema (:func:`read_table_parquet` returns
        them).

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    ValueError
        The columns differ in length, or a column is not one-dimensional (nothing is
        written then).
    """
    import pyarrow.parquet as pq

    table = _arrow_table(columns, metadata)
    with atomic_write(path, "wb") as fh:
        pq.write_table(table, fh)
    return Path(path)


def read_table_parquet(path: PathLike) -> tuple[dict[str, list[Any]], dict[str, str]]:
    """Reads a Parquet file written by :func:`write_table_parquet` (or any flat one).

    Parameters
    ----------
    path : str or os.PathLike
        The Parquet file.

    Returns
    -------
    columns : dict of str to list
        Each column as a list of Python values (None for a null).
    metadata : dict of str to str
        The schema's key-value metadata (pyarrow's own keys left out).

    Raises
    ------
    InputError
        Naming the file, when it cannot be read or is not a Parquet file.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(os.fspath(path))
    except OSError as exc:
        raise InputError(f"cannot read the table: {exc.strerror or exc}", path) from None
    except pa.ArrowException as exc:
        raise InputError(f"not a readable Parquet file ({' '.join(str(exc).split())})", path) from None
    meta = {k.decode("utf-8", "replace"): v.decode("utf-8", "replace")
            for k, v in (table.schema.metadata or {}).items() if not k.startswith(b"ARROW:") and k != b"pandas"}
    return table.to_pydict(), meta


def read_parquet_arrays(path: PathLike, columns: Sequence[str]) -> dict[str, NDArray[Any]]:
    """Reads some columns of a Parquet file as numpy arrays (nulls as NaN in a float
    column).

    Parameters
    ----------
    path : str or os.PathLike
        The Parquet file.
    columns : sequence of str
        The columns to read.

    Returns
    -------
    dict of str to ndarray
        Column name to its values.

    Raises
    ------
    InputError
        Naming the file: unreadable, not Parquet, or without one of the columns.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        pf = pq.ParquetFile(os.fspath(path))
        missing = [c for c in columns if c not in pf.schema_arrow.names]
        if missing:
            raise InputError(f"no column {missing[0]!r} (found {', '.join(pf.schema_arrow.names)})", path)
        table = pf.read(columns=list(columns))
    except OSError as exc:
        raise InputError(f"cannot read the table: {exc.strerror or exc}", path) from None
    except pa.ArrowException as exc:
        raise InputError(f"not a readable Parquet file ({' '.join(str(exc).split())})", path) from None
    return {c: table.column(c).to_numpy() for c in columns}


class ParquetTableWriter:
    """Writes row groups into the Parquet file of :func:`write_parquet_chunks`.

    Parameters
    ----------
    writer : pyarrow.parquet.ParquetWriter
        The open writer.
    names : sequence of str
        The column names, in the schema's order.
    """

    def __init__(self, writer: Any, names: Sequence[str]) -> None:
        self._writer = writer
        self._names = list(names)
        self.rows = 0

    def write(self, columns: Mapping[str, Any]) -> None:
        """Appends rows: one array per column of the schema, all of one length.

        Parameters
        ----------
        columns : mapping of str to array_like
            Column name to values, exactly the schema's names.
        """
        if list(columns) != self._names:
            raise ValueError(f"expected the columns {self._names}, got {list(columns)}")
        table = _arrow_table(columns).cast(self._writer.schema)
        self._writer.write_table(table)
        self.rows += table.num_rows


@contextlib.contextmanager
def write_parquet_chunks(path: PathLike, schema: Any) -> Iterator[ParquetTableWriter]:
    """Writes a Parquet file a chunk of rows at a time, atomically: the file appears,
    whole, when the block ends without an error.

    Parameters
    ----------
    path : str or os.PathLike
        The file to write; its folder must exist.
    schema : pyarrow.Schema
        The columns' names and types (its metadata is stored too).

    Yields
    ------
    ParquetTableWriter
        Its :meth:`~ParquetTableWriter.write` appends rows.
    """
    import pyarrow.parquet as pq

    with atomic_write(path, "wb") as fh:
        writer = pq.ParquetWriter(fh, schema)
        try:
            yield ParquetTableWriter(writer, schema.names)
        finally:
            writer.close()


def file_sha256(path: PathLike) -> str:
    """The SHA-256 of a file's content, in hexadecimal (read in 1 MiB blocks).

    Parameters
    ----------
    path : str or os.PathLike
        The file.

    Returns
    -------
    str
        64 hexadecimal digits.

    Raises
    ------
    InputError
        Naming the file, when it cannot be read.
    """
    import hashlib

    digest = hashlib.sha256()
    try:
        with open(path, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                digest.update(block)
    except OSError as exc:
        raise InputError(f"cannot read the file: {exc.strerror or exc}", path) from None
    return digest.hexdigest()


def remove_file(path: PathLike) -> bool:
    """Deletes a file (an output that is no longer valid) if it exists.

    Parameters
    ----------
    path : str or os.PathLike
        The file; a folder is refused.

    Returns
    -------
    bool
        Whether a file was deleted.
    """
    target = os.fspath(path)
    if os.path.isdir(target) and not os.path.islink(target):
        raise IsADirectoryError(errno.EISDIR, f"cannot remove {target}: it is a folder", target)
    try:
        os.unlink(target)
    except FileNotFoundError:
        return False
    except OSError as exc:
        raise _os_error(exc, target) from None
    return True


def png_bytes(image: ArrayLike, *, colors: Optional[int] = None) -> bytes:
    """The bytes of a PNG file of an image, in memory (what :func:`write_png` writes).

    Parameters
    ----------
    image : (H, W, 3) or (H, W, 4) uint8 array
        RGB or RGBA pixels, row 0 at the top.
    colors : int, optional
        A palette PNG of at most this many colours (RGB images only).

    Returns
    -------
    bytes
        The PNG file's content.
    """
    from io import BytesIO

    from PIL import Image

    a = np.asarray(image)
    if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] not in (3, 4):
        raise ValueError(f"image must be an (H, W, 3) or (H, W, 4) uint8 array, got {a.dtype} {a.shape}")
    img = Image.fromarray(a)
    if colors is not None:
        img = img.quantize(colors=int(colors), method=Image.Quantize.MEDIANCUT)
    buf = BytesIO()
    img.save(buf, format="png")
    return buf.getvalue()
