"""``sandlash``: the command line, a thin layer over the Python API.

    sandlash simulate SYSTEM --steps N --seed S --out sim.csv [--input u.csv]
    sandlash estimate SYSTEM --data data.csv --method mkf|skf|kf|ukf|pf|rbpf --out est.csv [--plot est.png]
    sandlash reproduce paper-sim|paper-xaxis --out DIR [--runs M] [--seed S]
    sandlash info SYSTEM [--toml]
    sandlash identify --data data.csv [--data more.csv ..] --orders N1,N2 --out system.toml [--validate other.csv]
    sandlash compare SYSTEM --methods mkf,skf,ukf,pf,rbpf:200 --runs M --seed S --out DIR [--input u.csv]
    sandlash track SYSTEM --data data.csv --out track.csv [--plot gap.png] [--alarm WIDTH]
    sandlash fleet identify RECORD... --orders N1,N2 --out DIR [--outputs P1,P2] [--scheduler ADDRESS]
    sandlash fleet track --models DIR/models RECORD... --out DIR2 [--alarm WIDTH] [--scheduler ADDRESS]
    sandlash report DIR [DIR ...] [--out report.html]

SYSTEM is a scenario name (paper-sim, paper-xaxis) or the path of a system TOML file
(docs/system-toml.md). Errors print one line on stderr and exit with status 2; a usage
error prints one line too. identify exits with 3 when the record does not determine the
model; track --alarm exits with 4 when the alarm fires (its output complete). SIGINT
exits with 130, SIGTERM with 143 (SIGHUP 129), after deleting every temporary file: an
interrupted run leaves nothing behind.

``sandlash --version`` prints the version. compare, reproduce and identify draw progress
bars on stderr when it is a terminal (:class:`ProgressBars`); ``--quiet`` (every
command) draws none and prints no warnings; ``--json`` (identify, compare, track)
prints the summary as one JSON object on standard output (:func:`print_json`).

Outputs never destroy inputs: an output that is the same file as an input (SYSTEM,
--data, --input, --validate) or as another output, through a hard or a symbolic link
too, is refused before any work. ``--out -`` (and ``--plot -``) writes to standard
output (the messages then go to stderr); a device or a FIFO is written straight into
(never replaced by a file). The folders of reproduce and compare are built beside their
name and renamed into place when complete; an existing folder is replaced whole, and
only when it holds nothing but a previous run's output (else refused).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import os
import re
import signal
import sys
import warnings
from typing import IO, TYPE_CHECKING, Any, Callable, Iterator, Optional, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import scenarios
from .estimators import METHODS
from .evaluate import rmse_table
from .simulate import simulate

if TYPE_CHECKING:  # pragma: no cover
    from .io import Data

EXIT_USAGE = 2
#: identify: the record does not determine the model (or the fit did not converge).
EXIT_UNDETERMINED = 3
#: track --alarm: the alarm fired (the output is complete); for a cron job to act on.
EXIT_ALARM = 4
#: 128 + the signal's number, as a shell reports a process the signal ended.
EXIT_SIGINT = 130
EXIT_SIGTERM = 143


class CliError(Exception):
    """An error to report in one line with exit status 2."""


class Terminated(KeyboardInterrupt):
    """Raised in the main thread by SIGTERM (and SIGHUP), so that it unwinds as Ctrl-C
    does: every atomic write deletes its temporary file or folder on the way out.

    Parameters
    ----------
    signum : int
        The signal's number.
    """

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def _raise_terminated(signum: int, frame: Any) -> None:
    # a second SIGTERM must not interrupt the cleanup the first one started
    signal.signal(signum, signal.SIG_IGN)
    raise Terminated(signum)


@contextlib.contextmanager
def _signals_unwind() -> Iterator[None]:
    """SIGTERM and SIGHUP raise :class:`Terminated` in the block (the main thread only;
    elsewhere, and for the previous handlers afterwards, nothing changes)."""
    names = [n for n in ("SIGTERM", "SIGHUP") if hasattr(signal, n)]
    previous = {}
    try:
        for n in names:
            sig = getattr(signal, n)
            previous[sig] = signal.signal(sig, _raise_terminated)
    except ValueError:  # not the main thread: signals stay as they are
        pass
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


class _Parser(argparse.ArgumentParser):
    """argparse with a usage error in one line: ``sandlash estimate: error: ... (see
    sandlash estimate --help)``, exit status 2."""

    def error(self, message: str) -> Any:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


_INTEGER = re.compile(r"[+-]?[0-9]+")


def _integer(minimum: int) -> Callable[[str], int]:
    """An argparse type: an integer >= minimum, in plain ASCII digits (int() would take
    '1_000' and non-ASCII digits)."""

    def parse(text: str) -> int:
        if not _INTEGER.fullmatch(text.strip()) or int(text) < minimum:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {text!r}")
        return int(text)

    parse.__name__ = f"integer >= {minimum}"
    return parse


def _number(minimum: float, *, strict: bool = False) -> Callable[[str], float]:
    """An argparse type: a finite number >= minimum (> minimum when strict), written as
    a record's cell would be (no '_', no 'infinity')."""
    from . import io

    relation = ">" if strict else ">="

    def parse(text: str) -> float:
        value = io.parse_number(text.strip())
        if value is None or not math.isfinite(value) or value < minimum or (strict and value == minimum):
            raise argparse.ArgumentTypeError(f"expected a finite number {relation} {minimum:g}, got {text!r}")
        return value

    parse.__name__ = f"number {relation} {minimum:g}"
    return parse


def _real(text: str) -> float:
    """An argparse type: a number as a record's cell writes it (no '_'); the command
    checks its range and says what is expected."""
    from . import io

    value = io.parse_number(text.strip())
    if value is None:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}")
    return value


def _is_scenario_name(spec: str) -> bool:
    return spec in scenarios.NAMES


def _load_system(spec: str) -> scenarios.Scenario:
    if spec in scenarios.NAMES:
        return scenarios.get(spec)
    if os.path.isdir(spec):
        raise CliError(f"SYSTEM {spec} is a folder; expected a scenario name ({', '.join(scenarios.NAMES)}) or a "
                       f"system TOML file")
    if os.path.isfile(spec):
        from . import io

        return io.load_scenario(spec)
    raise CliError(f"unknown system {spec!r}: neither a scenario name ({', '.join(scenarios.NAMES)}) "
                   f"nor an existing file")


def version() -> str:
    """The installed package's version, as ``sandlash --version`` prints it.

    Returns
    -------
    str
        The version from the package's metadata (importlib.metadata), e.g. "0.1.0";
        "unknown" when sandlash is imported from a source tree it was not installed
        from.
    """
    from importlib import metadata

    try:
        return metadata.version("sandlash")
    except metadata.PackageNotFoundError:
        return "unknown"


def progress_wanted(quiet: bool = False, stream: Optional[IO[str]] = None) -> bool:
    """Whether progress bars are drawn: only when the stream (stderr) is a terminal,
    never with ``--quiet``. ``SANDLASH_PROGRESS=1`` in the environment draws them on
    any stream (unless quiet).

    Parameters
    ----------
    quiet : bool, default False
        The command's ``--quiet``.
    stream : file object, optional
        Where the bars would go; default ``sys.stderr``.

    Returns
    -------
    bool
        True to draw them.
    """
    if quiet:
        return False
    stream = sys.stderr if stream is None else stream
    if os.environ.get("SANDLASH_PROGRESS") == "1":
        return True
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError, OSError):  # no isatty, or a closed stream
        return False


class ProgressBars:
    """Progress bars (tqdm) on stderr, one per stage of a command; nothing at all when
    not ``enabled``. A context manager: the bar in progress is closed on leaving.

    Call it as ``bars(done, total)`` (one loop, the progress callback of
    :func:`sandlash.compare.compare` and :func:`sandlash.reproduce.reproduce`) or as
    ``bars.stage(stage, done, total)`` (the callback of
    :func:`sandlash.identify.identify`: a new stage closes the previous bar).

    Parameters
    ----------
    label : str
        What the bars are of ("paper-sim Monte Carlo runs", "identify").
    enabled : bool
        Whether to draw them (:func:`progress_wanted`).
    stream : file object, optional
        Where to draw them; default ``sys.stderr``.
    """

    def __init__(self, label: str, enabled: bool, stream: Optional[IO[str]] = None) -> None:
        self.label = label
        self.enabled = enabled
        self.stream = stream
        self._bar: Any = None
        self._desc: Optional[str] = None

    def __call__(self, done: int, total: int) -> None:
        """Reports ``done`` of ``total`` (one loop).

        Parameters
        ----------
        done : int
            The items finished.
        total : int
            The number of items.
        """
        self.stage("", done, total)

    def stage(self, stage: str, done: int, total: int) -> None:
        """Reports ``done`` of ``total`` items of a stage; a stage other than the last
        one reported starts a new bar.

        Parameters
        ----------
        stage : str
            The stage's name ("" for none); the bar reads "label, stage".
        done : int
            The stage's items finished.
        total : int
            The stage's number of items.
        """
        if not self.enabled:
            return
        desc = f"{self.label}, {stage}" if stage else self.label
        if self._bar is None or desc != self._desc:
            self.close()
            from tqdm import tqdm

            stream = sys.stderr if self.stream is None else self.stream
            try:
                size = os.get_terminal_size(stream.fileno())
            except (AttributeError, ValueError, OSError):
                size = os.terminal_size((0, 0))
            # a terminal that reports no size (a pty nobody sized) gets 80 x 24: tqdm
            # would draw nothing on 0 columns or 0 rows
            shape = dict(dynamic_ncols=True) if size.columns > 0 and size.lines > 0 else dict(ncols=80, nrows=24)
            self._bar = tqdm(total=total, desc=desc, file=stream, leave=False, **shape)
            self._desc = desc
        bar = self._bar
        if bar.total != total:
            bar.total = total
        bar.update(done - bar.n)
        if done >= total:
            bar.refresh()  # the last step is shown whatever tqdm's rate limit

    def close(self) -> None:
        """Closes the bar in progress (it is erased from the terminal)."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None
            self._desc = None

    def __enter__(self) -> ProgressBars:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def progress_bars(label: str, args: argparse.Namespace) -> ProgressBars:
    """The progress bars of a command: drawn when stderr is a terminal and the command
    was not given ``--quiet``.

    Parameters
    ----------
    label : str
        What the bars are of.
    args : argparse.Namespace
        The parsed command line (its ``quiet``, False when absent).

    Returns
    -------
    ProgressBars
        To use with ``with``.
    """
    return ProgressBars(label, progress_wanted(getattr(args, "quiet", False)))


def warn(args: argparse.Namespace, text: str) -> None:
    """Prints ``sandlash: warning: text`` on stderr, unless the command was given
    ``--quiet``.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line (its ``quiet``, False when absent).
    text : str
        The warning, one line.
    """
    if not getattr(args, "quiet", False):
        print(f"sandlash: warning: {text}", file=sys.stderr)


def jsonable(value: Any) -> Any:
    """A value as JSON can hold it: numpy numbers and arrays as Python numbers and
    lists, tuples as lists, paths as text, NaN and infinities as null.

    Parameters
    ----------
    value : object
        A number, string, bool, None, numpy scalar or array, or a dict, list or tuple
        of them.

    Returns
    -------
    object
        The same structure made of dict, list, str, int, float (finite), bool and None.
    """
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if value is None or isinstance(value, str):
        return value
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    raise TypeError(f"cannot write a {type(value).__name__} as JSON")


def print_json(summary: dict[str, Any]) -> None:
    """Prints a command's summary as one JSON object, one line, on standard output
    (``--json``); floats keep every digit (they read back to the same double).

    Parameters
    ----------
    summary : dict
        The figures the text summary prints (:func:`jsonable` values).
    """
    sys.stdout.write(json.dumps(jsonable(summary), allow_nan=False) + "\n")
    sys.stdout.flush()


def add_output_options(p: argparse.ArgumentParser, *, json_summary: bool = False) -> None:
    """Adds ``--quiet`` (and, with ``json_summary``, ``--json``) to a command's parser.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The command's parser.
    json_summary : bool, default False
        Whether the command prints a summary that ``--json`` turns into JSON.
    """
    p.add_argument("--quiet", action="store_true",
                   help="no progress bars and no warnings on stderr (errors are still printed)")
    if json_summary:
        p.add_argument("--json", action="store_true",
                       help="print the summary as one JSON object on standard output instead of text")


def cmd_simulate(args: argparse.Namespace) -> int:
    from . import io, stream

    _check_output_folders(args.out)
    sc = _load_system(args.system)
    if args.steps is not None and args.steps < 0:
        raise CliError(f"--steps must be >= 0, got {args.steps}")
    # simulated and written a chunk at a time (sandlash.stream): any length in bounded memory
    if args.input:
        rows, u = stream.u_file(args.input)  # every row checked, as read_u checks them
        if args.steps is not None and args.steps > rows:
            raise CliError(f"--steps {args.steps} but {args.input} holds only {rows} rows of u")
        steps = rows if args.steps is None else args.steps
    else:
        if sc.input is None:
            raise CliError(f"{args.system} defines no [input]; give --input u.csv")
        steps = sc.steps if args.steps is None else args.steps
        u = stream.input_chunks(sc.input, steps)
    if steps == 0:
        raise CliError(f"nothing to simulate: {args.system} gives 0 steps; give --steps N (N >= 1)")
    # streamed, so memory does not limit the length; the output's file system does
    what = f"--steps {steps}" if args.steps is not None else f"{args.system}: steps = {steps}"
    io.check_output_room(args.out, steps, 3 + sc.system.n + sc.system.p, what)
    run = stream.simulate_file(sc.system, args.out, u, steps, seed=args.seed, x0=sc.x0)
    print(f"wrote {args.out}: {run.steps} steps of {sc.name}, noise seed {args.seed}")
    return 0


def _check_output_folders(*paths: Optional[str]) -> None:
    """Refuses before any work is done when an output file's folder does not exist."""
    for path in paths:
        if path and path != "-":
            folder = os.path.dirname(os.path.abspath(path))
            if not os.path.isdir(folder):
                raise CliError(f"cannot write {path}: the folder {folder} does not exist")


# The arguments of each command that name files: inputs, output files, output folders.
# SYSTEM counts as an input when it is a file. main checks them all before any work.
FILE_ARGUMENTS: dict[str, tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]]] = {
    "simulate": (("system", "input"), ("out",), ()),
    "estimate": (("system", "data"), ("out", "plot"), ()),
    "track": (("system", "data"), ("out", "plot"), ()),
    "identify": (("data", "validate"), ("out", "plot"), ()),
    "compare": (("system", "input"), (), ("out",)),
    "reproduce": ((), (), ("out",)),
    "info": (("system",), (), ()),
    "codegen": (("system",), ("out",), ()),
}

# The suffixes --plot may have (the figures are PNG).
PLOT_SUFFIXES = (".png",)


def _flag(name: str) -> str:
    return "SYSTEM" if name == "system" else f"--{name.replace('_', '-')}"


def _identity(path: str) -> Optional[tuple[Any, ...]]:
    """What makes two names the same file: standard output; (device, inode) of an existing
    file or folder (through links); the resolved name of one that does not exist yet.
    None for other devices and FIFOs, which two names may share harmlessly."""
    import stat

    if path == "-":
        return ("stdout",)
    try:
        st = os.stat(path)
    except OSError:
        real = os.path.realpath(path)  # 'd.csv/' resolves to d.csv: compare that file
        try:
            st = os.stat(real)
        except OSError:
            return ("new", os.path.normcase(real))
    try:
        if os.path.samestat(st, os.fstat(1)):
            return ("stdout",)
    except OSError:
        pass
    if stat.S_ISREG(st.st_mode) or stat.S_ISDIR(st.st_mode):
        return ("file", st.st_dev, st.st_ino)
    return None


def _folder_names(args: argparse.Namespace) -> Optional[list[str]]:
    """The files a folder command writes (an existing folder may hold only these)."""
    if args.command == "reproduce":
        from .reproduce import FIGURES, output_names

        return output_names(args.scenario) if args.scenario in FIGURES else None
    if args.command == "compare":
        from .compare import REPORT_FILES

        return list(REPORT_FILES)
    return None


def check_files(args: argparse.Namespace) -> bool:
    """Checks every file a command names before any work is done.

    Refused (:class:`CliError`): an output that is the same file as an input or as
    another output (compared as files: hard and symbolic links too); an input inside an
    output folder; SYSTEM a folder; an output file that is a folder or whose folder does
    not exist; a --plot name whose suffix is not .png; an output folder that is a file
    or holds files the command does not write.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line (``args.command`` names the command).

    Returns
    -------
    bool
        Whether an output goes to standard output (``-``, ``/dev/stdout``), so that the
        messages must go to stderr.
    """
    from . import io

    ins, outs, folders = FILE_ARGUMENTS.get(args.command, ((), (), ()))
    # an argument given several times (identify --data a.csv --data b.csv) names each file
    named = lambda names: [(n, p) for n in names if getattr(args, n, None) is not None  # noqa: E731
                           for p in (getattr(args, n) if isinstance(getattr(args, n), list) else [getattr(args, n)])]
    inputs = named(ins)
    outputs = named(outs)
    out_folders = named(folders)
    inputs = [(n, p) for n, p in inputs if not (n == "system" and _is_scenario_name(p))]
    for name, path in inputs:
        if os.path.isdir(path):
            what = "a scenario name (" + ", ".join(scenarios.NAMES) + ") or a system TOML file" \
                if name == "system" else "a file"
            raise CliError(f"{_flag(name)} {path} is a folder; expected {what}")
    for name, path in inputs + outputs + out_folders:
        if not path.strip():
            raise CliError(f"{_flag(name)} is an empty name; expected a file name")
    for name, path in outputs:
        if path == "-":
            continue
        if os.path.isdir(path):
            raise CliError(f"{_flag(name)} {path} is a folder; expected a file name")
        if path.endswith(("/", os.sep)) or os.path.basename(path) in (".", ".."):
            raise CliError(f"{_flag(name)} {path} ends as a folder's name does; expected a file name")
        _check_output_folders(path)
        if name == "plot" and not io.is_special_output(path) \
                and os.path.splitext(path)[1].lower() not in PLOT_SUFFIXES:
            raise CliError(f"--plot {path}: expected a file name ending in {' or '.join(PLOT_SUFFIXES)} (the figure "
                           f"is written as PNG)")
    for name, path in out_folders:
        if path == "-" or io.is_special_output(path):
            raise CliError(f"{_flag(name)} {path}: expected a folder name")
        try:
            io.check_output_folder(path, _folder_names(args))
        except FileExistsError as exc:
            raise CliError(exc.strerror) from None

    # pairwise: an output against every input and every earlier output
    entries = [("input", n, p, _identity(p)) for n, p in inputs] + [("output", n, p, _identity(p)) for n, p in outputs]
    for i, (role, name, path, key) in enumerate(entries):
        if role != "output" or key is None:
            continue
        for other_role, other_name, other_path, other_key in entries[:i]:
            if other_key == key:
                link = "" if os.path.abspath(path) == os.path.abspath(other_path) else " (the same file under " \
                                                                                     "another name, a link)"
                if key == ("stdout",):
                    link = " (both are standard output)"
                raise CliError(f"{_flag(name)} {path} is the same file as {other_role} {_flag(other_name)} "
                               f"{other_path}{link}: an output must not overwrite an input or another output; "
                               f"choose another name")
    for name, folder in out_folders:
        root = os.path.normcase(os.path.realpath(folder))
        for in_name, path in inputs:
            real = os.path.normcase(os.path.realpath(path))
            if real == root or real.startswith(root.rstrip(os.sep) + os.sep):
                raise CliError(f"input {_flag(in_name)} {path} lies in the output folder {_flag(name)} {folder}, "
                               f"which is replaced whole: move the input or choose another folder")
    return any(key == ("stdout",) for role, _, _, key in entries if role == "output")


def cmd_estimate(args: argparse.Namespace) -> int:
    from . import stream

    _check_output_folders(args.out, args.plot)
    sc = _load_system(args.system)
    # read, run and written a chunk at a time (sandlash.stream): any length in bounded memory
    run = stream.estimate_file(sc.system, args.data, args.out, args.method, x0=sc.prior_x0, P0=sc.prior_P0,
                               plot=args.plot, title=f"{sc.name}: {args.method}")
    print(f"wrote {args.out}: {args.method} on {run.steps} steps, measurement update at {run.updated} of them")
    names = sc.system.state_names
    for label, err in (("actual", run.rmse_actual), ("clean", run.rmse_clean)):
        if err is not None:
            print()
            print(rmse_table({args.method: err}, names, f"RMSE against the {label} states (k = 1 .. N-1)"))
    if args.plot:
        print(f"wrote {args.plot}" + (f" (min and max of every {run.plot_stride} samples)" if run.plot_stride > 1 else ""))
    if not run.consistency.ok:
        # the filter's own innovation check (no truth needed), docs/estimators.md
        advice = "; its reported std understates its error (see docs/estimators.md: ukf or rbpf stay honest)" \
            if run.consistency.verdict == "overconfident" else ""
        warn(args, f"{args.method} is {run.consistency.message()}{advice}")
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    from .reproduce import reproduce

    if args.scenario not in scenarios.NAMES:
        raise CliError(f"unknown scenario {args.scenario!r}; known: {', '.join(scenarios.NAMES)}")
    if args.runs < 1:
        raise CliError(f"--runs must be >= 1, got {args.runs}")
    with _scheduler_executor(args.scheduler) as executor, \
            progress_bars(f"{args.scenario} Monte Carlo runs", args) as bars:
        res = reproduce(args.scenario, args.out, runs=args.runs, seed=args.seed, progress=bars,
                        executor=executor)
    print(res.result.to_markdown())
    print()
    print(f"wrote {len(res.figures)} figures and {res.table_md.name} (these tables, the MSE over time "
          f"windows and the drawn run), {res.table_csv.name} to {res.out_dir}")
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from .compare import compare, write_report

    sc = _load_system(args.system)
    if not args.input and sc.u.shape[0] < 2:
        raise CliError(f"{args.system} defines no input to simulate (an [input] and steps); give --input u.csv "
                       "(a CSV with a column u, such as the record a model was identified from)")
    # with --input, the column is checked and parsed once into an unnamed temporary file
    # that every run reads in chunks: memory does not grow with the record
    with _scheduler_executor(args.scheduler) as executor, progress_bars(f"{sc.name} Monte Carlo runs", args) as bars:
        res = compare(sc, args.methods, runs=args.runs, seed=args.seed, reference=args.reference,
                      progress=bars, workers=args.workers, input_file=args.input or None, executor=executor)
    paths = write_report(res, args.out)
    if args.json:
        # the figures of the tables (compare.csv's rows), each method and state
        print_json({"command": "compare", "system": res.scenario_name, "runs": res.runs, "seed": res.seed,
                    "steps": res.steps, "reference": res.reference, "methods": list(res.labels),
                    "states": list(res.state_names), "rows": res.rows(), "out": args.out,
                    "files": [p.name for p in paths]})
        return 0
    print(res.to_markdown())
    print(f"wrote {', '.join(p.name for p in paths)} to {args.out}")
    return 0


def cmd_track(args: argparse.Namespace) -> int:
    import math

    from . import stream
    from .track import DEFAULT_DRIFT

    _check_output_folders(args.out, args.plot)
    drift = DEFAULT_DRIFT if args.drift is None else args.drift
    if not (math.isfinite(drift) and drift >= 0):
        raise CliError(f"--drift must be a finite number >= 0 (a standard deviation per step), got {drift}")
    if args.alarm is not None and not math.isfinite(args.alarm):
        raise CliError(f"--alarm must be a finite number (a gap width in units of o), got {args.alarm}")
    if not (math.isfinite(args.alarm_sigmas) and args.alarm_sigmas >= 0):
        raise CliError(f"--alarm-sigmas must be a finite number >= 0, got {args.alarm_sigmas}")
    sc = _load_system(args.system)
    bound = f"gap - {args.alarm_sigmas:g} std"
    # read, run and written a chunk at a time (sandlash.stream): any length in bounded memory
    run = stream.track_file(sc.system, args.data, args.out, drift=drift, track_m2=args.track_m2, x0=sc.prior_x0,
                            P0=sc.prior_P0, alarm=args.alarm, alarm_sigmas=args.alarm_sigmas, plot=args.plot,
                            title=f"{sc.name}: tracked backlash gap d1 + d2, drift {drift:g} per step"
                                  + (f", alarm when {bound} > {args.alarm:g}" if args.alarm is not None else ""))
    code = EXIT_ALARM if run.alarm is not None else 0
    last = run.last
    if args.json:
        names = ("gap", "gap_std", "d1", "d1_std", "d2", "d2_std") + (("m2", "m2_std") if "m2" in run.tracked else ())
        print_json({"command": "track", "record": args.data, "steps": run.steps, "tracked": list(run.tracked),
                    "drift": drift,
                    "latest": {"step": run.steps - 1, "t": last["t"], **{name: last[name] for name in names}},
                    "alarm": None if args.alarm is None else {
                        "width": args.alarm, "sigmas": args.alarm_sigmas, "fired": run.alarm is not None,
                        "step": run.alarm, "t": run.alarm_time},
                    "out": args.out, "plot": args.plot})
        return code
    print(f"wrote {args.out}: backlash tracked over {run.steps} steps ({', '.join(run.tracked) or 'nothing'} as "
          f"states, drift {drift:g} per step)")
    line = f"final gap d1 + d2 = {last['gap']:.5f} ± {last['gap_std']:.5f} (d1 = {last['d1']:.5f} ± " \
           f"{last['d1_std']:.5f}, d2 = {last['d2']:.5f} ± {last['d2_std']:.5f})"
    if args.alarm is not None:
        if run.alarm is None:
            line += f"; {bound} never exceeded the alarm width {args.alarm:g}"
        else:
            line += f"; {bound} exceeded the alarm width {args.alarm:g} at step {run.alarm}, t = {run.alarm_time:g} s"
    print(line)
    if args.plot:
        print(f"wrote {args.plot}" + (f" (min and max of every {run.plot_stride} samples)" if run.plot_stride > 1 else ""))
    return code


def _fmt(a: ArrayLike) -> str:
    return np.array2string(np.asarray(a), precision=6, suppress_small=False, max_line_width=100)


def _span(first: int, last: int) -> str:
    """The output columns y_first .. y_last, one name when they are one."""
    return f"y_{first}" if first == last else f"y_{first} .. y_{last}"


def cmd_codegen(args: argparse.Namespace) -> int:
    from . import codegen, io

    _check_output_folders(args.out)
    try:
        prefix = codegen.check_prefix(args.prefix)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    sc = _load_system(args.system)
    source = args.system if args.system in scenarios.NAMES else os.path.basename(args.system)
    text = codegen.header_text(sc, source, prefix=prefix, version=version())
    io.write_text(args.out, text)
    if args.out != "-":
        print(f"wrote {args.out}: {sc.name} (n1 = {sc.system.n1}, n2 = {sc.system.n2}, p = {sc.system.p}) as C "
              f"constants and {prefix}_build(); include it after sandlash.h's folder is on the include path")
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    sc = _load_system(args.system)
    if args.toml:
        from . import io

        sys.stdout.write(io.scenario_to_toml(sc))
        return 0
    s = sc.system
    b = s.backlash
    sm = s.switched_model()
    lines = [
        f"{sc.name}: {sc.description}",
        f"n1 = {s.n1}, n2 = {s.n2}, p = {s.p}, dt = {s.dt}, steps = {sc.steps}",
        f"input: {sc.input.kind} {dict(sc.input.params)}" if sc.input else "input: none (give one with --input)",
        "",
        "L1:  x1(k+1) = A11 x1(k) + B11 u(k),  o(k) = C1 x1(k)",
        f"A11 =\n{_fmt(s.l1.A)}", f"B11 = {_fmt(s.l1.B)}", f"C1  = {_fmt(s.l1.C[0])}",
        *([f"measured on the L1 side: {_span(1, s.p1)}(k) = Cy1 x1(k), Cy1 =\n{_fmt(s.l1.Cy)}"] if s.p1 else []),
        "",
        f"backlash: m1 = {b.m1}, m2 = {b.m2}, d1 = {b.d1}, d2 = {b.d2}, v0 = {b.v0}",
        "",
        "L2:  x2(k+1) = A22 x2(k) + B22 v(k),  "
        + ("y(k) = C2 x2(k)" if not s.p1 else f"{_span(s.p1 + 1, s.p)}(k) = C2 x2(k)"),
        f"A22 =\n{_fmt(s.l2.A)}", f"B22 = {_fmt(s.l2.B)}", f"C2  =\n{_fmt(s.l2.C)}",
        "",
        *([f"output offset c = {_fmt(s.offset)}  (y = C x + c + e)"] if np.any(s.offset != 0) else []),
        f"Q =\n{_fmt(s.Q)}", f"R =\n{_fmt(s.R)}",
        f"prior: x0 = {_fmt(sc.prior_x0)}", f"P0 =\n{_fmt(sc.prior_P0)}",
        "",
        "switched model x(k+1) = A_i x(k) + B u(k) + eta_i, y(k) = C x(k)  (eqs. 8-11):",
    ]
    for i, (A, eta) in enumerate(((sm.A1, sm.eta1), (sm.A2, None), (sm.A3, sm.eta3)), start=1):
        lines.append(f"A{i} =\n{_fmt(A)}")
        lines.append(f"eta{i} = {_fmt(eta)}" if eta is not None else f"eta2 = {_fmt(sm.eta2)} * v(k-1)")
    lines += [f"B = {_fmt(sm.B)}", f"C =\n{_fmt(sm.C)}", f"A_kf (backlash as identity) =\n{_fmt(sm.A_kf)}"]
    print("\n".join(lines))
    return 0


def _orders(text: str) -> tuple[int, int]:
    parts = text.split(",")
    try:
        n1, n2 = (int(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected two orders N1,N2 such as 2,2, got {text!r}") from None
    if n1 < 1 or n2 < 1:
        raise argparse.ArgumentTypeError(f"orders must be >= 1, got {text!r}")
    return n1, n2


def _outputs_option(text: str) -> tuple[int, int]:
    parts = text.split(",")
    try:
        p1, p2 = (int(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected two counts P1,P2 such as 0,1 or 1,1, got {text!r}") from None
    if p2 == 0:
        raise argparse.ArgumentTypeError(f"{text!r} has no output on the L2 side: the motor encoder alone measures "
                                         "the backlash's input and never sees the backlash (use 1,1 with the load "
                                         "encoder)")
    if p1 not in (0, 1) or p2 != 1:
        raise argparse.ArgumentTypeError(f"expected 0,1 (the load encoder) or 1,1 (motor and load encoder), got "
                                         f"{text!r}")
    return p1, p2


def _record_outputs(data: Data, path: str, outputs: tuple[int, int]) -> None:
    """Refuses a record whose output columns are not the ones --outputs names."""
    p = data.y.shape[1]
    if p != sum(outputs):
        cols = "y" if p == 1 else ", ".join(f"y_{j + 1}" for j in range(p))
        want = ("one output column, y (the load encoder)" if outputs == (0, 1) else
                "two output columns, y_1 (the motor encoder) and y_2 (the load encoder)")
        raise CliError(f"{path} has the output column{'s' if p > 1 else ''} {cols}; --outputs "
                       f"{outputs[0]},{outputs[1]} reads {want}")


def _identify_sample_time(records: Sequence[Data], paths: Sequence[str], given: Optional[float]
                          ) -> tuple[float, str]:
    """The sample time of the records and where it came from: their column t (all
    alike), else --dt; neither is an error (exit 2): :func:`io.common_sample_time`."""
    from . import io

    return io.common_sample_time([(path, io.sample_time(rec, path)) for rec, path in zip(records, paths)], given)


def cmd_identify(args: argparse.Namespace) -> int:
    import warnings

    from . import io
    from .identify import IdentificationError, identify, white_limit
    from .identify.batch import Record
    from .identify.records import fit_records, rest_start, simulate_record

    _check_output_folders(args.out, args.plot)
    paths: list[str] = list(args.data)
    records = [io.read_record(path) for path in paths]
    for data, path in zip(records, paths):
        _record_outputs(data, path, args.outputs)
    dt, dt_source = _identify_sample_time(records, paths, args.dt)
    validation = io.read_record(args.validate) if args.validate else None
    if validation is not None:
        _record_outputs(validation, args.validate, args.outputs)
    if validation is not None:
        dt_val = io.sample_time(validation, args.validate)
        if dt_val is not None and abs(dt_val - dt) > 1e-6 * dt:
            raise CliError(f"{args.validate} has the sample time {dt_val:g}, {paths[0]} has {dt:g}: the model "
                           "cannot be validated on a record sampled differently")
    offsets = not args.no_offset
    with warnings.catch_warnings(record=True) as caught, progress_bars("identify", args) as bars:
        warnings.simplefilter("always")
        try:
            result = identify([r.u for r in records], [r.y for r in records], args.orders, outputs=args.outputs,
                              dt=dt, offsets=offsets,
                              criterion=args.criterion, starts=args.starts, rounds=args.rounds, seed=args.seed,
                              stop_early=not args.all_rounds, source=paths, progress=bars.stage)
        except IdentificationError as exc:
            # the record does not determine the model (or the fit did not converge):
            # no file, one line, status 3 (bad input is status 2)
            bars.close()
            for w in caught:
                warn(args, str(w.message))
            caught.clear()
            print(f"sandlash: identify: {exc}", file=sys.stderr)
            return EXIT_UNDETERMINED  # the record does not determine the model: not a usage error (2)
        except ValueError as exc:
            raise CliError(str(exc)) from None
        finally:
            bars.close()
            for w in caught:
                warn(args, str(w.message))
    st, theta = result.structure, result.theta
    name = args.name or os.path.splitext(os.path.basename(paths[0]))[0]
    samples = sum(r.u.shape[0] for r in records)
    files = ", ".join(os.path.basename(p) for p in paths)
    text = io.identification_to_toml(result, name=name, dt_source=dt_source,
                                     description=f"identified by sandlash identify from {files} ({samples} samples)")
    fit_val = None
    val_start = None
    if validation is not None:
        vy = validation.y[:, 0] if st.p == 1 else validation.y
        vrec = Record(validation.u, vy)
        miss = vy - simulate_record(st, theta, validation.u)
        level: Any = (float(np.nanmean(miss)) if st.p == 1 else np.nanmean(miss, axis=0)) if offsets else \
            (0.0 if st.p == 1 else np.zeros(st.p))
        sim_val, (val_start,) = fit_records(st, [vrec], theta, [rest_start(st, theta, vrec.u, vrec.y, level)],
                                            offsets=offsets, fixed=True)
        y_val = simulate_record(st, theta, validation.u, val_start)
        bad = np.flatnonzero(~np.isfinite(y_val))
        if bad.size:
            raise CliError(f"{args.validate}: the identified model's simulation is not finite from row {int(bad[0])} "
                           "on; it cannot be validated on this record")
        fit_val = sim_val.fit
    if args.plot:
        # the figure first: a failure leaves no output at all
        from . import plots

        shown = []
        for path, rec, start, fit in [(p, r, s, result.fit) for p, r, s in zip(paths, records, result.initial)] + \
                [(args.validate, validation, val_start, fit_val)]:
            if rec is None or start is None:
                continue
            system = dataclasses.replace(result.system,
                                         backlash=dataclasses.replace(result.system.backlash, v0=start.v0))
            traj = simulate(system, rec.u, x0=start.x0, w=np.zeros((rec.u.shape[0], system.n)),
                            r=np.zeros((rec.u.shape[0], system.p)))
            t = rec.t if rec.t is not None else np.arange(rec.u.shape[0]) * dt
            # the load-side output (the last column), without its offset
            shown.append(dict(name=os.path.basename(path), t=t,
                              y=rec.y[:, -1] - float(np.asarray(start.offset).reshape(-1)[-1]),
                              y_sim=traj.y_clean[:, -1], fit=fit, o=traj.o, v=traj.v))
        fig = plots.identification_figure(shown, result.system.backlash,
                                          title=f"identified from {files}: orders "
                                                f"{args.orders[0]},{args.orders[1]}, criterion {result.criterion}")
        plots.save_figure(fig, args.plot, clear=True)
    io.write_text(args.out, text)
    if args.json:
        names = list(result.names)
        noise = list(zip(result.structure.noise_names, (result.q1, result.q2) + (result.rs or (result.r,)),
                         result.noise_se))
        print_json({"command": "identify", "records": paths, "samples": samples, "orders": list(args.orders),
                    "outputs": list(args.outputs), "criterion": result.criterion, "starts": result.starts,
                    "dt": dt, "dt_source": dt_source,
                    "parameters": {name: {"value": result.theta[i], "std": result.se[i]} for i, name in
                                   enumerate(names)},
                    "noise": {name: {"value": value, "std": se} for name, value, se in noise},
                    "play_u": result.play_u, "play_u_std": result.play_u_std,
                    "play_y": result.play_y, "play_y_std": result.play_y_std,
                    "offsets": {path: np.asarray(start.offset).reshape(-1) for path, start in
                                zip(paths, result.initial)},
                    "offsets_estimated": result.offsets_estimated, "converged": result.converged,
                    "fit": result.fit, "whiteness": result.whiteness, "white_limit": white_limit(result.steps),
                    "validation": None if fit_val is None else {"record": args.validate, "fit": fit_val},
                    "out": args.out, "plot": args.plot})
        return 0
    print(f"identified orders {args.orders[0]},{args.orders[1]}, outputs {args.outputs[0]},{args.outputs[1]} from "
          f"{', '.join(paths)} ({samples} samples, {result.starts} starts, criterion {result.criterion})")
    print()
    print(result.table())
    print()
    print(f"dt = {dt:.12g} ({dt_source})")
    print(f"play referred to the input: play_u = {result.play_u:.6g} +/- {result.play_u_std:.2g} (units of u)")
    for j, (value, std) in enumerate(zip(result.play_y, result.play_y_std)):
        print(f"lost motion at output {j + 1}: play_y_{j + 1} = {value:.6g} +/- {std:.2g} (units of y_{j + 1})")
    for path, start in zip(paths, result.initial):
        what = "estimated" if result.offsets_estimated else "taken as 0 (--no-offset)"
        value = ", ".join(f"{c:.6g}" for c in np.asarray(start.offset).reshape(-1))
        print(f"output offset{'s' if st.p > 1 else ''} of {path}: {value} ({what})")
    print(f"converged: {'yes' if result.converged else 'no'}")
    print(f"simulation fit on {', '.join(paths)}: {result.fit:.4f}")
    print(f"innovations of the ukf on the model: largest |autocorrelation| at lags 1..20 {result.whiteness:.3f} "
          f"(the check: below 6 / sqrt(N) = {white_limit(result.steps):.3f})")
    if fit_val is not None:
        print(f"simulation fit on {args.validate}: {fit_val:.4f} (its start and offset fitted, the model held)")
    print(f"wrote {args.out}")
    if args.plot:
        print(f"wrote {args.plot}")
    return 0


# --- fleets of axes on Dask (sandlash.fleet) and their report (sandlash.report) ----------

def _row_json(row: dict[str, Any]) -> dict[str, Any]:
    """A fleet summary row for --json: NaN (no value) as null."""
    out = {}
    for key, value in row.items():
        if isinstance(value, float) and not math.isfinite(value):
            value = None
        out[key] = value
    return out


def _failed_lines(run: Any) -> None:
    for row in run.rows:
        if row["status"] != "ok":
            print(f"sandlash: fleet: failed: {row['error']}", file=sys.stderr)


def cmd_fleet_identify(args: argparse.Namespace) -> int:
    from . import fleet

    options = fleet.IdentifyOptions(orders=args.orders, outputs=args.outputs, dt=args.dt, offsets=not args.no_offset,
                                    criterion=args.criterion, starts=args.starts, rounds=args.rounds,
                                    stop_early=not args.all_rounds, seed=args.seed)
    fleet.group_records(args.records)  # a bad list is refused before a cluster starts
    fleet.check_output(args.out, "identify")
    with fleet.dask_client(args.scheduler, args.workers) as client, \
            progress_bars("fleet identify, axes", args) as bars:
        run = fleet.identify_fleet(args.records, args.out, options, client, progress=bars)
    _failed_lines(run)
    models = sum(1 for r in {row["axis"]: row for row in run.rows if row["status"] == "ok"})
    if args.json:
        print_json({"command": "fleet identify", "axes": run.axes, "records": len(run.rows), "workers": run.workers,
                    "seconds": run.seconds, "models": models, "reused": run.reused, "failed": run.failed,
                    "summary": str(run.summary), "rows": [_row_json(r) for r in run.rows]})
        return 0
    print(f"fleet identify: {run.axes} axes from {len(run.rows)} records on {run.workers} Dask worker"
          f"{'s' if run.workers != 1 else ''} in {run.seconds:.1f} s: {models} models, {run.reused} axes reused, "
          f"{run.failed} records failed")
    print(f"wrote {os.path.join(args.out, fleet.MODELS)} ({models} models) and {run.summary}")
    return 0


def cmd_fleet_track(args: argparse.Namespace) -> int:
    from . import fleet
    from .track import DEFAULT_DRIFT

    if args.alarm is not None and not math.isfinite(args.alarm):
        raise CliError(f"--alarm must be a finite number (a gap width in units of o), got {args.alarm}")
    if not (math.isfinite(args.alarm_sigmas) and args.alarm_sigmas >= 0):
        raise CliError(f"--alarm-sigmas must be a finite number >= 0, got {args.alarm_sigmas}")
    drift = DEFAULT_DRIFT if args.drift is None else args.drift
    if not (math.isfinite(drift) and drift >= 0):
        raise CliError(f"--drift must be a finite number >= 0 (a standard deviation per step), got {drift}")
    options = fleet.TrackOptions(alarm=args.alarm, alarm_sigmas=args.alarm_sigmas, drift=drift,
                                 track_m2=args.track_m2)
    if not os.path.isdir(args.models):  # before a cluster starts
        what = "is a file" if os.path.exists(args.models) else "does not exist"
        raise CliError(f"--models {args.models} {what}; expected the folder of the axes' models (<axis>.toml, as "
                       f"fleet identify writes into DIR/{fleet.MODELS})")
    fleet.group_records(args.records)
    fleet.check_output(args.out, "track")
    with fleet.dask_client(args.scheduler, args.workers) as client, progress_bars("fleet track, axes", args) as bars:
        run = fleet.track_fleet(args.models, args.records, args.out, options, client, progress=bars)
    _failed_lines(run)
    alarms = [r for r in run.rows if r["status"] == "ok" and r["alarm"]]
    if args.json:
        print_json({"command": "fleet track", "axes": run.axes, "workers": run.workers, "seconds": run.seconds,
                    "reused": run.reused, "failed": run.failed, "alarm": args.alarm, "alarms": len(alarms),
                    "summary": str(run.summary), "rows": [_row_json(r) for r in run.rows]})
        return EXIT_ALARM if alarms else 0
    print(f"fleet track: {run.axes} axes on {run.workers} Dask worker{'s' if run.workers != 1 else ''} in "
          f"{run.seconds:.1f} s: {run.axes - run.failed} tracked, {run.reused} reused, {run.failed} failed"
          + (f"; alarm width {args.alarm:g}: {len(alarms)} alarm{'s' if len(alarms) != 1 else ''}"
             if args.alarm is not None else ""))
    for r in alarms:
        print(f"alarm: {r['axis']} at step {r['alarm_step']} (t = {r['alarm_time']:g} s, row {r['alarm_row']} of "
              f"{r['alarm_record']}); latest play {r['play']:.5f} ± {r['play_std']:.5f}")
    print(f"wrote {os.path.join(args.out, fleet.TRACKS)} and {run.summary}")
    return EXIT_ALARM if alarms else 0  # as track: a cron job can act on an alarm


def cmd_report(args: argparse.Namespace) -> int:
    from . import report

    out = args.out or os.path.join(args.folders[0], report.REPORT)
    if out != "-" and not out.lower().endswith((".html", ".htm")):
        raise CliError(f"--out {out}: expected a file name ending in .html (the report is one HTML page)")
    _check_output_folders(out)
    path = report.write_report(args.folders, out)
    print(f"wrote {path}")
    return 0


def _scheduler_executor(scheduler: Optional[str]) -> Any:
    """A context manager giving None (the threads) or, with --scheduler, the executor
    of a Dask client connected to it (one line, exit 2, when it cannot be reached)."""
    if scheduler is None:
        return contextlib.nullcontext(None)

    @contextlib.contextmanager
    def connected() -> Iterator[Any]:
        from . import fleet

        with fleet.dask_client(scheduler) as client:
            yield client.get_executor(pure=False)

    return connected()


def _add_fleet_parsers(sub: Any) -> None:
    scheduler = dict(metavar="ADDRESS", help="a running Dask scheduler, e.g. tcp://host:8786 (default: an embedded "
                                             "local cluster of worker processes, one per core)")
    workers = dict(type=_integer(1), metavar="N", help="worker processes of the embedded local cluster (default: one "
                                                       "per core)")
    p = sub.add_parser("fleet", help="identify or track many axes at once on Dask",
                       description="Fleets of axes on Dask distributed: one task per axis (the record's file stem, "
                                   "or the part before an @). See docs/fleet.md.")
    fsub = p.add_subparsers(dest="fleet_command", metavar="COMMAND", required=True)
    q = fsub.add_parser("identify", help="one model per axis, from all its records",
                        description="Identify every axis from its records (several records of one axis give one "
                                    "model) and write DIR/models/<axis>.toml and DIR/summary.parquet (one row per "
                                    "record: status ok or failed, its error, play_u, play_u_std, fit, converged, "
                                    "seconds, worker). A failing record is a failed row. A rerun with the same --out "
                                    "skips the axes whose model is there and whose records and options are "
                                    "unchanged (content hash).")
    q.add_argument("records", nargs="+", metavar="RECORD", help="records (.csv or .parquet) with u and y (and t)")
    q.add_argument("--orders", required=True, type=_orders, metavar="N1,N2", help="orders of L1 and L2, e.g. 2,2")
    q.add_argument("--outputs", type=_outputs_option, default=(0, 1), metavar="P1,P2",
                   help="outputs on the L1 and the L2 side, as for sandlash identify (default 0,1)")
    q.add_argument("--out", required=True, metavar="DIR", help="output folder (created when missing)")
    q.add_argument("--dt", type=_number(0.0, strict=True), help="sample time of records without a column t")
    q.add_argument("--criterion", choices=("prediction", "simulation"), default="prediction",
                   help="last stage of the identification (default prediction)")
    q.add_argument("--starts", type=_integer(1), default=12, help="seeded starting models per round (default 12)")
    q.add_argument("--rounds", type=_integer(1), default=3, help="the most rounds of starts (default 3)")
    q.add_argument("--all-rounds", action="store_true", help="run every round")
    q.add_argument("--seed", type=_integer(0), default=0, help="seed of the starting models (default 0)")
    q.add_argument("--no-offset", action="store_true", help="y has no offset (as for sandlash identify)")
    q.add_argument("--scheduler", **scheduler)
    q.add_argument("--workers", **workers)
    add_output_options(q, json_summary=True)
    q.set_defaults(func=cmd_fleet_identify)

    q = fsub.add_parser("track", help="track every axis's backlash on its model",
                        description="Track every axis over its records (in name order, one tracker through them "
                                    "all) on the model --models/<axis>.toml; write DIR2/tracks/<axis>.parquet and "
                                    "DIR2/summary.parquet (one row per axis: the latest play d1 + d2, its std, the "
                                    "alarm's step and time). An axis without a model is a failed row.")
    q.add_argument("records", nargs="+", metavar="RECORD", help="records (.csv or .parquet) with u and y (and t)")
    q.add_argument("--models", required=True, metavar="DIR/models", help="the folder of the axes' system files")
    q.add_argument("--out", required=True, metavar="DIR2", help="output folder (created when missing)")
    q.add_argument("--alarm", type=_number(0.0), metavar="WIDTH", help="alarm width of the gap (units of o), >= 0")
    q.add_argument("--alarm-sigmas", type=_real, default=2.0, metavar="SIGMAS",
                   help="the alarm's lower bound lies SIGMAS standard deviations below the gap (default 2)")
    q.add_argument("--drift", type=_real, metavar="STD", help="random-walk std per step of d1, d2 (default 1e-4)")
    q.add_argument("--track-m2", action="store_true", help="also track m2")
    q.add_argument("--scheduler", **scheduler)
    q.add_argument("--workers", **workers)
    add_output_options(q, json_summary=True)
    q.set_defaults(func=cmd_fleet_track)

    p = sub.add_parser("report", help="one self-contained HTML page of fleet results",
                       description="Write one HTML page (figures embedded) of fleet identify and fleet track "
                                   "folders: the play of every axis with its uncertainty, the alarms, the failed "
                                   "records and their errors.")
    p.add_argument("folders", nargs="+", metavar="DIR", help="output folders of fleet identify or fleet track")
    p.add_argument("--out", help="the page (default DIR/report.html in the first DIR)")
    p.set_defaults(func=cmd_report)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="sandlash",
        description="State estimation for sandwich systems with backlash (L1 -> backlash -> L2).",
        epilog="SYSTEM is a scenario name (" + ", ".join(scenarios.NAMES) + ") or a system TOML file. An output "
               "named - is standard output. No output may be an input or another output (links included). "
               "Exit status: 0 done; 2 an error (one line); 3 identify: the record does not determine the model; "
               "4 track --alarm: the alarm fired; 130 after SIGINT, 143 after SIGTERM, leaving no temporary file. "
               "Progress bars are drawn on stderr when it is a terminal (--quiet: none).",
    )
    parser.add_argument("--version", action="version", version=f"sandlash {version()}",
                        help="print the version (sandlash X.Y.Z) and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser("simulate", help="simulate a system and write its record as CSV",
                       description="Simulate SYSTEM (noisy and clean) and write k, t, u, y, the states, "
                                   "the clean states, o, v and zone as CSV.")
    p.add_argument("system", metavar="SYSTEM")
    p.add_argument("--steps", type=_integer(1), help="number of steps, >= 1 (default: the system's steps, or all of "
                                                     "--input)")
    p.add_argument("--seed", type=_integer(0), default=0, help="noise seed, an integer >= 0 (default 0)")
    p.add_argument("--out", required=True, help="output CSV (- for standard output)")
    p.add_argument("--input", help="CSV with a column u to use instead of the system's input")
    add_output_options(p)
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("estimate", help="estimate the states from a CSV of u and y",
                       description="Run a filter on the columns u and y (or y_1 .. y_p) of a CSV. An empty or "
                                   "NaN y cell is a missing measurement. When the file also holds the true "
                                   "states (as simulate writes them) the RMSE of each state is printed.")
    p.add_argument("system", metavar="SYSTEM")
    p.add_argument("--data", required=True, help="CSV with u and y")
    p.add_argument("--method", choices=METHODS, default="mkf", help="filter (default mkf)")
    p.add_argument("--out", required=True, help="output CSV of the estimates (- for standard output)")
    p.add_argument("--plot", help="also draw the estimates to this PNG (a name ending in .png)")
    add_output_options(p)
    p.set_defaults(func=cmd_estimate)

    p = sub.add_parser("reproduce", help="the paper's figures and a Monte Carlo RMSE table",
                       description="Write the analogues of the paper's figures (PNG) and the RMSE table "
                                   "(Markdown and CSV) over Monte Carlo runs, and print the table.")
    p.add_argument("scenario", metavar="SCENARIO", help=" or ".join(scenarios.NAMES))
    p.add_argument("--out", required=True, help="output folder: built beside it and renamed into place when "
                                                "complete; an existing folder is replaced whole, and only when it "
                                                "holds nothing but a previous run's output")
    p.add_argument("--runs", type=_integer(1), default=50, help="Monte Carlo runs (default 50)")
    p.add_argument("--seed", type=_integer(0), default=0, help="base seed, an integer >= 0 (default 0)")
    add_output_options(p)
    p.add_argument("--scheduler", metavar="ADDRESS", help="run the Monte Carlo runs on this Dask scheduler "
                                                          "(tcp://host:8786) instead of threads")
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("compare", help="Monte Carlo comparison of estimators",
                       description="Simulate SYSTEM --runs times and run every method on each record: RMSE per "
                                   "state (actual and clean), efficiency against a reference particle filter, "
                                   "mean NEES and NIS, time per step. Writes compare.md, compare.csv and figures.")
    p.add_argument("system", metavar="SYSTEM")
    p.add_argument("--methods", default="mkf,skf,kf,ukf,rbpf:200",
                   help="comma-separated, a particle count after a colon (default mkf,skf,kf,ukf,rbpf:200)")
    p.add_argument("--runs", type=_integer(1), default=50, help="Monte Carlo runs (default 50)")
    p.add_argument("--seed", type=_integer(0), default=0, help="base seed, an integer >= 0 (default 0)")
    p.add_argument("--reference", default="pf:20000", help="the method of efficiency 1.0 (default pf:20000)")
    p.add_argument("--workers", type=_integer(1), default=2, help="worker threads (default 2)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="run the Monte Carlo runs on this Dask scheduler "
                                                          "(tcp://host:8786) instead of --workers threads")
    p.add_argument("--input", help="CSV with a column u to simulate with instead of the system's input")
    p.add_argument("--out", required=True, help="output folder: built beside it and renamed into place when "
                                                "complete; an existing folder is replaced whole, and only when it "
                                                "holds nothing but a previous report")
    add_output_options(p, json_summary=True)
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("info", help="print a system and its switched model",
                       description="Print SYSTEM and its switched model; with --toml write it as a system file "
                                   "to standard output.")
    p.add_argument("system", metavar="SYSTEM")
    p.add_argument("--toml", action="store_true", help="print as a system TOML file")
    add_output_options(p)
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("codegen", help="write a system as a C header for firmware (sandlash.h's C API)",
                       description="Write SYSTEM (a scenario name, a system TOML, or the file `identify` wrote) "
                                   "as a C header: its matrices, backlash, noise and the filters' prior as "
                                   "full-precision constants, and static inline functions PREFIX_build() and "
                                   "PREFIX_filter_init() that build the model and start a filter through "
                                   "include/sandlash.h (docs/firmware.md).")
    p.add_argument("system", metavar="SYSTEM")
    p.add_argument("--out", required=True, help="the header to write (.h), or - for standard output")
    p.add_argument("--prefix", default="sandlash_model",
                   help="prefix of the header's symbols, a C identifier (default sandlash_model)")
    add_output_options(p)
    p.set_defaults(func=cmd_codegen)

    p = sub.add_parser("track", help="track a growing backlash (d1, d2) online from a CSV of u and y",
                       description="Track the backlash half-widths d1 and d2 (and with --track-m2 the falling "
                                   "slope m2) of SYSTEM as slowly drifting states, with an unscented filter, "
                                   "from the columns u and y of a CSV. Writes k, t, d1, d1_std, d2, d2_std, "
                                   "(m2, m2_std), gap = d1 + d2 (the dead band at v = 0) and gap_std per step, "
                                   "and with --alarm a column alarm (1 from the first step whose lower bound "
                                   "gap - SIGMAS gap_std exceeds WIDTH on). See docs/identification.md. "
                                   f"When the alarm fires the command exits with status {EXIT_ALARM} (the output "
                                   "complete), so that a cron job can act on it; 0 when it does not.")
    p.add_argument("system", metavar="SYSTEM")
    p.add_argument("--data", required=True, help="CSV with u and y")
    p.add_argument("--out", required=True, help="output CSV of the tracked parameters (- for standard output)")
    p.add_argument("--plot", help="also draw the gap over time to this PNG (a name ending in .png)")
    p.add_argument("--alarm", type=_number(0.0), metavar="WIDTH",
                   help=f"alarm width of the gap (units of o), >= 0; exit status {EXIT_ALARM} when it fires")
    p.add_argument("--alarm-sigmas", type=_real, default=2.0, metavar="SIGMAS",
                   help="the alarm's lower bound lies SIGMAS standard deviations below the gap (default 2)")
    p.add_argument("--drift", type=_real, metavar="STD",
                   help="random-walk standard deviation per step of d1, d2 (and m2) "
                        "(default sandlash.track.DEFAULT_DRIFT = 1e-4)")
    p.add_argument("--track-m2", action="store_true", help="also track m2")
    add_output_options(p, json_summary=True)
    p.set_defaults(func=cmd_track)

    p = sub.add_parser("identify", help="identify a system from a CSV of u and y",
                       description="Identify the sandwich model (L1 of order N1, backlash, L2 of order N2; "
                                   "normalised m1 = 1, B22[0] = 1, observer form) from the columns u and y of one "
                                   "or more CSV records (each may start anywhere: its initial state, backlash memory "
                                   "and output offset are estimated), write it as a system TOML that estimate and "
                                   "compare take, and print every parameter with its standard error and the play in "
                                   "the input's and the output's units. Exits with status 3, "
                                   "writing nothing, when the record does not determine some parameters or the "
                                   "fit does not converge (the line says which and why).")
    p.add_argument("--data", required=True, action="append",
                   help="CSV with u and y (and t); give --data several times for several records of one system")
    p.add_argument("--orders", required=True, type=_orders, metavar="N1,N2", help="orders of L1 and L2, e.g. 2,2")
    p.add_argument("--outputs", type=_outputs_option, default=(0, 1), metavar="P1,P2",
                   help="outputs on the L1 side (0, or 1: a motor encoder measuring the backlash's input, the "
                        "column y_1) and on the L2 side (1: the load encoder, the last column); default 0,1 (the "
                        "load encoder alone, column y); with 1,1 the play d1, d2 comes in the motor encoder's units")
    p.add_argument("--out", required=True, help="output system TOML (- for standard output)")
    p.add_argument("--validate", help="CSV of another record: print the model's simulation fit on it")
    p.add_argument("--criterion", choices=("prediction", "simulation"), default="prediction",
                   help="last stage: likelihood of the ukf's innovations (default) or simulation error")
    p.add_argument("--starts", type=_integer(1), default=12, help="seeded starting models per round (default 12)")
    p.add_argument("--rounds", type=_integer(1), default=3,
                   help="the most rounds of starts; every fit is a rival the best is checked against (default 3)")
    p.add_argument("--all-rounds", action="store_true",
                   help="run every round (by default the search stops after a round whose best fit is white and "
                        "reached from two different starts)")
    p.add_argument("--seed", type=_integer(0), default=0, help="seed of the starting models, >= 0 (default 0)")
    p.add_argument("--dt", type=_number(0.0, strict=True),
                   help="sample time, > 0, for records without a column t (a record's t gives it otherwise)")
    p.add_argument("--no-offset", action="store_true",
                   help="y has no offset: its zero is the model's (then d1 and d2 are determined apart; by default "
                        "each record's output offset is estimated and the band is given centred, d1 = d2)")
    p.add_argument("--name", help="name written into the system file (default: the data file's name)")
    p.add_argument("--plot", help="also draw the fit (and the validation fit) and the identified backlash to this PNG "
                                  "(a name ending in .png)")
    add_output_options(p, json_summary=True)
    p.set_defaults(func=cmd_identify)
    _add_fleet_parsers(sub)
    return parser


class _Discard:
    """A text stream that drops what is written (--quiet's messages)."""

    def write(self, text: str) -> int:
        return len(text)

    def flush(self) -> None:
        pass


@contextlib.contextmanager
def _one_line_warnings(held: list[str], quiet: bool = False) -> Iterator[None]:
    """Every warning is printed as one line, ``sandlash: warning: ...`` (none when
    ``quiet``). numpy's floating-point RuntimeWarnings are held in ``held`` instead:
    main prints them after a command that succeeds and drops them when an error (which
    says what went wrong) follows."""
    previous = warnings.showwarning

    def show(message: Any, category: type, filename: str, lineno: int, file: Any = None, line: Any = None) -> None:
        text = " ".join(str(message).split())
        if issubclass(category, RuntimeWarning):
            if text not in held:
                held.append(text)
            return
        if not quiet:
            print(f"sandlash: warning: {text}", file=sys.stderr)

    warnings.showwarning = show
    try:
        yield
    finally:
        warnings.showwarning = previous


def _message(exc: BaseException) -> str:
    """An exception as one line, naming the file where the exception knows it."""
    from . import io

    return io.one_line(exc)


def _kept(args: argparse.Namespace) -> str:
    """What an interrupted command leaves: nothing, or for fleet the finished axes."""
    if args.command == "fleet":
        return "the axes finished are in the summary (a rerun with the same --out does the rest)"
    return "no output was written"


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Runs the ``sandlash`` command.

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit status: 0, 2 for an error (one line on stderr), 3 when identify finds
        the model undetermined, 4 when the alarm of track --alarm fired, 130 after
        SIGINT, 143 after SIGTERM (129 after SIGHUP); a usage error exits 2 from
        argparse.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    held: list[str] = []
    data_out = sys.stdout
    quiet = getattr(args, "quiet", False)
    try:
        with _signals_unwind(), _one_line_warnings(held, quiet):
            if check_files(args):
                if getattr(args, "json", False):
                    raise CliError("--json prints the summary on standard output, where an output (-) writes its "
                                   "data too: name an output file")
                # an output is standard output: the data goes there, the messages to
                # stderr (with --quiet nowhere)
                from . import io

                with contextlib.redirect_stdout(_Discard() if quiet else sys.stderr), io.data_stdout(data_out):
                    code = args.func(args)
            else:
                code = args.func(args)
        if not quiet:
            for text in held:
                print(f"sandlash: warning: {text}", file=sys.stderr)
        return code
    except BrokenPipeError:
        # the reader went away (e.g. `sandlash info paper-sim | head`): stop quietly
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    except Terminated as exc:
        name = signal.Signals(exc.signum).name
        print(f"sandlash: terminated by {name}; {_kept(args)}", file=sys.stderr)
        return 128 + exc.signum
    except KeyboardInterrupt:
        print(f"sandlash: interrupted (SIGINT); {_kept(args)}", file=sys.stderr)
        return EXIT_SIGINT
    except (CliError, ValueError, OSError, ArithmeticError) as exc:
        print(f"sandlash: error: {_message(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except MemoryError as exc:
        print(f"sandlash: error: out of memory{': ' + _message(exc) if str(exc) else ''}; the run needs more memory "
              f"than is available (fewer steps or particles)", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    raise SystemExit(main())
