"""Logging levels (-q / -v) and where progress bars are drawn."""

from __future__ import annotations

import argparse
import io
import logging

import pytest

from s2contact.util import logs
from s2contact.util.cli import parse_logged


@pytest.fixture(autouse=True)
def restore_logging():
    root = logging.getLogger()
    level, handlers = root.level, list(root.handlers)
    yield
    root.handlers[:] = handlers
    root.setLevel(level)


@pytest.mark.parametrize(
    ("argv", "level", "verbosity"),
    [
        ([], logging.INFO, 0),
        (["-q"], logging.WARNING, -1),
        (["-v"], logging.DEBUG, 1),
        (["-qq"], logging.WARNING, -1),
        (["-q", "-v"], logging.INFO, 0),
    ],
)
def test_verbosity_flags(argv: list[str], level: int, verbosity: int) -> None:
    args = parse_logged(argparse.ArgumentParser(), argv)
    assert args.verbosity == verbosity and logging.getLogger().level == level


def test_messages_go_to_stderr_with_levels(capsys: pytest.CaptureFixture[str]) -> None:
    logs.setup_logging(0)
    log = logging.getLogger("s2contact.test")
    log.debug("hidden")
    log.info("wrote %s", "x.csv")
    log.warning("%d grasps were not found", 3)
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err == "wrote x.csv\nwarning: 3 grasps were not found\n"
    logs.setup_logging(-1)
    log.info("progress")
    assert capsys.readouterr().err == ""


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_only_on_rank_zero_terminals(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("RANK", raising=False)
    logs.setup_logging(0)
    assert not logs.show_progress()  # pytest's captured stderr is no terminal
    monkeypatch.setattr("sys.stderr", _Terminal())
    assert logs.show_progress() and not logs.progress(range(3)).disable
    monkeypatch.setenv("RANK", "1")  # torchrun's other ranks
    assert not logs.show_progress() and logs.progress(range(3)).disable
    monkeypatch.setenv("RANK", "0")
    logs.setup_logging(-1)  # -q
    assert not logs.show_progress()


def test_without_a_terminal_a_long_loop_logs_progress_lines(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    """A sweep under nohup has no terminal: its loops log a line per interval, with no carriage
    returns, and a new postfix waits for the next line."""
    monkeypatch.delenv("RANK", raising=False)
    logs.setup_logging(0)
    assert not logs.show_progress()  # pytest's captured stderr is no terminal
    for _ in logs.progress(range(5), desc="short"):  # shorter than LOG_EVERY_S: nothing
        pass
    assert capsys.readouterr().err == ""
    monkeypatch.setattr(logs, "LOG_EVERY_S", 0.0)  # a line at every update
    bar = logs.progress(range(3), desc="epoch 1/8", leave=False)
    for _ in bar:
        bar.set_postfix(loss="4.1000")
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert [line.split(" (")[0] for line in lines] == ["epoch 1/8: 0/3", "epoch 1/8: 1/3", "epoch 1/8: 2/3", "epoch 1/8: 3/3"]
    assert "\r" not in err and all("elapsed" in line for line in lines) and lines[-1].endswith(", loss=4.1000")
    monkeypatch.setenv("RANK", "1")  # other ranks log nothing
    assert list(logs.progress(range(2), desc="x")) == [0, 1] and capsys.readouterr().err == ""
    monkeypatch.setenv("RANK", "0")
    logs.setup_logging(-1)  # -q: nothing either
    assert list(logs.progress(range(2), desc="x")) == [0, 1] and capsys.readouterr().err == ""
