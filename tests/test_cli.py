"""The shared command-line vocabulary (`bench.core.cli`) and the console scripts."""

from __future__ import annotations

import argparse
import importlib
import shutil
import subprocess
import tomllib
from pathlib import Path

import pytest

from bench.core.cli import shared_parser

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]


def test_a_shared_flag_is_one_definition_a_command_may_change() -> None:
    ap = argparse.ArgumentParser(parents=[shared_parser("seeds", profile={"default": "converged"})])
    args = ap.parse_args([])
    assert (args.seeds, args.profile) == (1, "converged")
    assert not hasattr(args, "out") and not hasattr(args, "device")
    assert ap.parse_args(["--seeds", "3", "--profile", "smoke"]).seeds == 3


@pytest.mark.parametrize("argv", [["--seeds", "0"], ["--profile", "huge"], ["--device", "tpu"]])
def test_the_shared_flags_check_their_values(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    ap = argparse.ArgumentParser(parents=[shared_parser("seeds", "profile", "device")])
    with pytest.raises(SystemExit) as exit_:
        ap.parse_args(argv)
    assert exit_.value.code == 2
    assert f"argument {argv[0]}:" in capsys.readouterr().err  # the error line names the refused flag


def test_an_unknown_shared_flag_is_refused_by_name() -> None:
    with pytest.raises(ValueError, match=r"unknown shared flag\(s\) \['outt'\]"):
        shared_parser("out", outt={})


def test_the_out_flag_refuses_a_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "f").write_text("")
    with pytest.raises(SystemExit):
        argparse.ArgumentParser(parents=[shared_parser("out")]).parse_args(["--out", str(tmp_path / "f")])
    assert "exists and is not a folder" in capsys.readouterr().err


@pytest.mark.parametrize("script", sorted(SCRIPTS))
def test_each_console_script_is_its_python_m_command(script: str, capsys: pytest.CaptureFixture[str]) -> None:
    """The installed script runs ``--help`` and names every option its module's `main` has (the
    module's help is read in this process; one subprocess per script)."""
    exe = shutil.which(script)
    if exe is None:
        pytest.skip(f"{script} is not installed (pip install -e . installs the console scripts)")
    module, _, func = SCRIPTS[script].partition(":")
    with pytest.raises(SystemExit) as done:
        getattr(importlib.import_module(module), func)(["--help"])
    assert done.value.code == 0
    options = [line.split()[0] for line in capsys.readouterr().out.splitlines() if line.strip().startswith("--")]
    by_script = subprocess.run([exe, "--help"], capture_output=True, text=True, timeout=120)
    assert by_script.returncode == 0, by_script.stderr
    assert options and all(o in by_script.stdout for o in options)
