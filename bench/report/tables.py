"""Tables as CSV and their LaTeX, written atomically; LaTeX escaping for every generated table."""

from __future__ import annotations

import re
import sys
from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from bench.core.store import git_commit, short_commit
from s2contact.util.io import write_text_atomic

_LATEX_ESCAPES = {
    "\\": r"\textbackslash{}",
    "&": r"\&",
    "%": r"\%",
    "_": r"\_",
    "#": r"\#",
    "$": r"\$",
    "{": r"\{",
    "}": r"\}",
    "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
    "<": r"\textless{}",
    ">": r"\textgreater{}",
    "|": r"\textbar{}",
    "−": r"$-$",
    "×": r"$\times$",
    "±": r"$\pm$",
    "³": r"$^3$",
}


def latex_escape(text: str) -> str:
    """`text` as LaTeX that prints it (every special character, < > that OT1 prints as ¡ ¿, and the
    ``--`` of a command's flag, which TeX would print as an en dash)."""
    return re.sub(r"-(?=-)", "-{}", "".join(_LATEX_ESCAPES.get(ch, ch) for ch in text))


def write_table(df: pd.DataFrame, out_dir: str | Path, stem: str, latex: str) -> tuple[Path, Path]:
    """Write ``<stem>.csv`` (full precision) and ``<stem>.tex`` under `out_dir`, atomically."""
    out_dir = Path(out_dir)
    csv = write_text_atomic(out_dir / f"{stem}.csv", df.to_csv(index=False))
    tex = write_text_atomic(out_dir / f"{stem}.tex", latex)
    return csv, tex


def write_study(df: pd.DataFrame, path: Path, prog: str, argv: Sequence[str] | None, digits: int = 2) -> Path:
    """A measurement tool's result: `df` with the running commit as CSV at `path` (atomic), printed
    with the command that made it (`argv`: the tool's arguments, None for the command line's)."""
    df = df.assign(commit=short_commit(git_commit()))
    written = write_text_atomic(path, df.to_csv(index=False))
    print(df.to_string(index=False, float_format=lambda x: f"{x:.{digits}f}"))
    print(f"wrote {written} ({' '.join([prog, *(sys.argv[1:] if argv is None else argv)])})")
    return written
