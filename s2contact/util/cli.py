"""Argument types shared by the command lines: numbers and output folders are checked while the
arguments are parsed, so a bad value fails at once with argparse's usage line, before any work.

A user error found after parsing (a file's content, a folder that cannot be written) ends the
command the same way through `refuse`: one line ``prog: error: message`` and exit status 2, with
the traceback first under ``-v``."""

from __future__ import annotations

import argparse
import functools
import importlib
import importlib.util
import math
import sys
import tempfile
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn, TypeVar

from s2contact.util.logs import setup_logging


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """``--help`` with each option's default (where it has a meaningful one) and the epilog's
    examples kept line by line."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        quiet = (
            default is None
            or default is False
            or default == []
            or default == argparse.SUPPRESS
            or isinstance(action, argparse._CountAction)
        )
        return text if quiet or "%(default)" in text or not action.option_strings else f"{text} (default: %(default)s)"


def positive_int(text: str) -> int:
    """A whole number >= 1 (counts, batch sizes, seeds to run)."""
    value = _int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 1, got {value}")
    return value


def non_negative_int(text: str) -> int:
    """A whole number >= 0 (repeats, where 0 switches a measurement off)."""
    value = _int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 0, got {value}")
    return value


MAX_SEED = 2**32 - 1  # what every generator (NumPy, torch, Python) takes as a seed
MAX_POINTS = 1_000_000  # points of one cloud: beyond, a batch no longer fits a machine's memory


def non_negative_float(text: str) -> float:
    """A finite number >= 0 (tolerances)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text}")
    return value


def bounded_int(low: int, high: int, why: str = "") -> Callable[[str], int]:
    """An argparse type: a whole number in low..high (`why`: what the upper bound protects)."""

    def parse(text: str) -> int:
        value = _int(text)
        if value < low:
            raise argparse.ArgumentTypeError(f"must be a whole number >= {low}, got {value}")
        if value > high:
            raise argparse.ArgumentTypeError(f"must be a whole number <= {high}{why}, got {value}")
        return value

    parse.__name__ = "bounded_int"
    return parse


seed_int = bounded_int(0, MAX_SEED, " (a 32-bit seed)")
seed_int.__name__ = "seed"


def existing_dir(text: str) -> Path:
    """A folder that must exist (a store or data folder to read)."""
    path = Path(text)
    if not text or not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r}: no such folder" if not path.exists() else f"{text}: not a folder")
    return path


def output_dir(text: str) -> Path:
    """A folder to write into: it may not exist yet, but it may not be a file or lie under one."""
    if not text.strip():
        raise argparse.ArgumentTypeError("empty path; give a folder")
    try:
        return folder_path(Path(text))
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def folder_path(path: Path, what: str = "") -> Path:
    """`path` if it is a folder or could be made one; ValueError (`what` first, e.g. the variable
    that named it) when it or a folder above it is a file."""
    found = _nearest_existing(path)
    if not found.is_dir():
        where = "exists and is not a folder" if found == path else f"lies under {found}, which is a file"
        raise ValueError(f"{what}{path} {where}")
    return path


def writable_dir(path: Path, flag: str = "--out") -> Path:
    """`path` if files can be written in it or, while it does not exist, in the nearest folder above
    it that does; ValueError naming `flag` otherwise (a file on the way, no permission, a read-only
    disk). A check before any work, so that a command never fails at its first write."""
    folder_path(path, f"{flag} ")
    found = _nearest_existing(path)
    try:
        tempfile.TemporaryFile(dir=found).close()  # created and removed at once: the folder takes files
    except OSError as err:
        raise ValueError(f"{flag} {path}: cannot write in {found} ({err.strerror or err})") from None
    return path


def _nearest_existing(path: Path) -> Path:
    """`path` or the nearest folder above it that exists (a dangling link counts as existing)."""
    while not (path.exists() or path.is_symlink()) and path.parent != path:
        path = path.parent
    return path


def refuse(ap: argparse.ArgumentParser, err: BaseException, verbose: bool = False) -> NoReturn:
    """End the command on the user error `err` as argparse ends it on a bad flag, without the usage:
    one line ``prog: error: message`` on stderr, exit status 2; `verbose` (``-v``) prints the
    traceback first."""
    if verbose:
        traceback.print_exception(err)
    text = err.args[0] if isinstance(err, KeyError) and err.args else err  # str(KeyError) quotes its message
    ap.exit(2, f"{ap.prog}: error: {' '.join(str(text).split())}\n")


_PARSED: list[tuple[argparse.ArgumentParser, argparse.Namespace]] = []  # the command being run (`refuses`)
F = TypeVar("F", bound=Callable[..., Any])


def refuses(main: F) -> F:
    """A command's `main` whose loader and record errors (`LoaderError`: a file it reads that it
    cannot use, the message naming it) end it as `refuse` does, wherever they are found: one line,
    exit status 2, the traceback first under ``-v``. Other exceptions are bugs and stay tracebacks."""
    from s2contact.util.safe_pickle import LoaderError

    @functools.wraps(main)
    def run(*a: Any, **kw: Any) -> Any:
        depth = len(_PARSED)
        try:
            return main(*a, **kw)
        except LoaderError as err:
            if len(_PARSED) <= depth:  # not parsed yet: not a user error of this command
                raise
            ap, args = _PARSED[-1]
            refuse(ap, err, getattr(args, "verbosity", 0) > 0)
        finally:
            del _PARSED[depth:]

    return run  # type: ignore[return-value]


def device_name(text: str) -> str:
    """``auto``, ``cpu``, ``cuda`` or ``cuda:N``, checked against this machine (kept as text so it can
    be handed on to workers)."""
    from s2contact.util.device import resolve_device

    try:
        resolve_device(text)
    except (ValueError, RuntimeError) as err:
        raise argparse.ArgumentTypeError(str(err)) from None
    return text


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None


def add_import_argument(ap: argparse.ArgumentParser) -> None:
    """``--import MODULE`` (repeatable): a user's module that registers backbones or experiments."""
    ap.add_argument(
        "--import",
        dest="imports",
        action="append",
        default=[],
        metavar="MODULE",
        help="import MODULE first (repeatable): your register_backbone / bench.core.experiments.register calls",
    )


def parse_logged(
    ap: argparse.ArgumentParser, argv: list[str] | None, intermixed: bool = False, writes: str | None = None
) -> argparse.Namespace:
    """Add ``-q`` / ``-v``, parse `argv` (`intermixed`: positionals may follow options) and set up
    logging at that verbosity (`s2contact.util.logs`); `args.verbosity` is -1, 0 or 1. `writes`: the
    flag of the folder the command writes in (``--out``), checked with `writable_dir` before any work
    when given."""
    ap.add_argument("-q", "--quiet", dest="quiet", action="count", default=0, help="warnings only, no progress bars")
    ap.add_argument("-v", "--verbose", dest="verbose", action="count", default=0, help="debug messages too")
    args = ap.parse_intermixed_args(argv) if intermixed else ap.parse_args(argv)
    args.verbosity = max(-1, min(1, args.verbose - args.quiet))
    setup_logging(args.verbosity)
    _PARSED.append((ap, args))
    folder = getattr(args, writes.lstrip("-").replace("-", "_")) if writes else None
    if folder is not None:
        try:
            writable_dir(Path(folder), writes)
        except ValueError as err:
            refuse(ap, err, args.verbosity > 0)
    return args


def parse_with_plugins(
    ap: argparse.ArgumentParser, argv: list[str] | None, intermixed: bool = False, writes: str | None = None
) -> argparse.Namespace:
    """`parse_logged` with ``--import``: the user's modules are imported; `args.plugin_paths` are the
    folders they came from, for workers. A module that cannot be imported fails with argparse's
    usage line."""
    add_import_argument(ap)
    args = parse_logged(ap, argv, intermixed, writes)
    try:
        args.plugin_paths = import_plugins(args.imports)
    except ValueError as err:
        ap.error(str(err))
    return args


def import_plugins(names: list[str] | tuple[str, ...], paths: list[str] | tuple[str, ...] = ()) -> list[str]:
    """Import the user's modules `names` (with `paths` put first on sys.path, as a worker of another
    process gets them); returns the folders they were found in, for forwarding to workers. A module
    that cannot be found raises ValueError naming it and where Python looked first."""
    for p in reversed(paths):
        if p not in sys.path:
            sys.path.insert(0, p)
    if "" not in sys.path and "." not in sys.path:  # `python -m` puts the working folder first; keep it
        sys.path.insert(0, str(Path.cwd()))
    found = []
    for name in names:
        try:
            spec = importlib.util.find_spec(name)
        except (ImportError, ValueError):
            spec = None
        if spec is None:
            raise ValueError(f"--import {name}: no such module (looked in {sys.path[0] or Path.cwd()} first); put it on PYTHONPATH")
        try:
            importlib.import_module(name)
        except Exception as err:  # the user's module: its error, in one line naming it
            where = f"{spec.origin}:{err.lineno}" if isinstance(err, SyntaxError) and spec.origin else spec.origin or name
            raise ValueError(f"--import {name}: importing {where} failed ({type(err).__name__}: {err})") from err
        if spec.origin:
            origin = Path(spec.origin).resolve()
            root = origin.parents[len(name.split(".")) - (0 if origin.name == "__init__.py" else 1)]
            found.append(str(root))
    return found
