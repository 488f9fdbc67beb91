"""What the command lines say while they work: stdlib `logging` at the level ``-q`` / ``-v`` set,
and progress bars only where someone watches them (rank 0 of a distributed job, a terminal on
stderr, not ``-q``). Without a terminal (a sweep under ``nohup``, its stderr in a log file), a loop
that runs longer than `LOG_EVERY_S` logs a progress line at that interval instead of drawing a
bar. Results (tables, reports) are printed to stdout; everything else is logged to stderr, so
``python -m bench.sweep ... > table.txt`` keeps the table alone."""

from __future__ import annotations

import io
import logging
import os
import sys
from collections.abc import Iterable
from typing import Any

from tqdm import tqdm

VERBOSITY = {-1: logging.WARNING, 0: logging.INFO, 1: logging.DEBUG}  # -q, default, -v
LOG_EVERY_S = 120.0  # without a terminal: a progress line this often, for loops that run longer
LOG_FORMAT = "{desc}: {n_fmt}/{total_fmt} ({elapsed} elapsed, {remaining} left){postfix}"


class _Formatter(logging.Formatter):
    """Information as the bare message; warnings and errors prefixed by their level."""

    def format(self, record: logging.LogRecord) -> str:
        message = super().format(record)
        return message if record.levelno < logging.WARNING else f"{record.levelname.lower()}: {message}"


def setup_logging(verbosity: int = 0) -> None:
    """Log to stderr at `verbosity` (-1 quiet: warnings only, 0 progress, 1 debug); a worker process
    calls it with the verbosity of the command that started it."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_Formatter("%(message)s"))
    logging.basicConfig(level=VERBOSITY[max(-1, min(1, verbosity))], handlers=[handler], force=True)


def show_progress() -> bool:
    """Progress bars only on rank 0, on a terminal, at the default verbosity or above."""
    return int(os.environ.get("RANK", "0")) == 0 and sys.stderr.isatty() and logging.getLogger().isEnabledFor(logging.INFO)


def progress(iterable: Iterable[Any] | None = None, **kwargs: Any) -> tqdm:
    """`tqdm` that draws only where `show_progress` says someone watches; elsewhere, on rank 0 at
    the default verbosity, a loop still running after `LOG_EVERY_S` logs a line that often."""
    if show_progress():
        return tqdm(iterable, **kwargs)
    if int(os.environ.get("RANK", "0")) != 0 or not logging.getLogger().isEnabledFor(logging.INFO):
        return tqdm(iterable, disable=True, **kwargs)
    logged = {"file": _LogLines(), "mininterval": LOG_EVERY_S, "delay": LOG_EVERY_S, "bar_format": LOG_FORMAT, "ascii": True}
    return _LoggedBar(iterable, **(kwargs | logged))


class _LoggedBar(tqdm):
    """A bar whose lines go to the log at its own interval: a new postfix (the trainer sets one
    every step) waits for the next line rather than writing one."""

    def set_postfix(self, ordered_dict: Any = None, refresh: bool = True, **kwargs: Any) -> None:
        super().set_postfix(ordered_dict, refresh=False, **kwargs)


class _LogLines(io.TextIOBase):
    """tqdm's output as log lines: each refresh it writes is one INFO line, with no carriage
    returns or cursor moves for a log file to keep; the blank writes that clear a bar are dropped."""

    def write(self, text: str) -> int:
        line = text.replace("\x1b[A", "").strip("\r\n ")
        if line:
            logging.getLogger("s2contact.progress").info(line)
        return len(text)
