"""The written tables as Markdown for a results page: ``python -m bench.report.summary [--out results]
[--into FILE] [NAME ...]``.

Each experiment's CSV (`bench.report.experiment.write_experiment_table`) is read back, and its rows
are printed with each headline column as mean ± std over seeds, rounded to the first significant
digit of the standard error as the LaTeX tables round it (`bench.report.precision`), the paper's
value beside (``--all``: the other alignment's columns too). With ``--into FILE`` the text between
``<!-- summary:NAME -->`` (or ``<!-- summary:NAME all -->``) and ``<!-- /summary:NAME -->`` in FILE
is replaced by NAME's table (the file written atomically, nothing else in it touched), so that a
results page states the numbers of the files and none typed by hand.
"""

from __future__ import annotations

import argparse
import logging
import math
import re
import sys
from pathlib import Path

import pandas as pd

from bench.core.cli import shared_parser
from bench.core.experiments import EXPERIMENTS, Column, Experiment, get_experiment
from bench.report.names import metric_label
from bench.report.paper_table import SPREAD, TYPOS, measured, paper_rows
from bench.report.precision import shown
from s2contact.util.cli import parse_with_plugins, refuse, refuses
from s2contact.util.io import read_csv_checked, write_text_atomic

log = logging.getLogger(__name__)

BLOCK = re.compile(r"(<!-- summary:(?P<name>[\w-]+)(?P<all> all)? -->\n)(?P<body>.*?)(<!-- /summary:(?P=name) -->)", re.DOTALL)


def _columns(exp: Experiment, every: bool) -> list[Column]:
    """The headline columns in the table's order (`every`: the other alignment's too), never a spread."""
    return [c for c in exp.columns if (every or not c.beside) and not c.metric.endswith(SPREAD)]


def _cell(r: pd.Series, c: Column, typo: bool) -> str:
    """``mean ± std`` over seeds as the LaTeX tables round the mean (`paper_table.measured`; no ± for
    one seed or a deterministic row) and the paper's value (`typo`: with a dagger, as the LaTeX table
    marks it)."""
    mean = measured(r, c, 2, missing="--")
    text = mean.text
    if math.isfinite(mean.value):
        std, seeds = float(r[f"{c.metric}_std"]), int(r[f"{c.metric}_seeds"])
        text += f" ± {shown(std, mean.digits)}" if seeds > 1 and std > 0 else ""
    paper = float(r.get(f"{c.metric}_paper", math.nan))
    return text + (f" (paper {paper:g}{'†' if typo else ''})" if math.isfinite(paper) else "")


def markdown(exp: Experiment, df: pd.DataFrame, source: str, every: bool = False) -> str:
    """`exp`'s table `df` (its CSV) as a Markdown table (`every`: with the other alignment's columns),
    with a line naming `source`, the seeds and the commits of its runs."""
    cols = [c for c in _columns(exp, every) if c.metric in df.columns]
    printed = paper_rows(exp)
    typos = {
        (r, c.metric): TYPOS[key] for r in df["row"] for c in cols if (key := (exp.published_table, printed.get(r), c.published)) in TYPOS
    }
    lines = ["| row | " + " | ".join(metric_label(c.metric) for c in cols) + " |", "|---" * (len(cols) + 1) + "|"]
    lines += [f"| {r['row']} | " + " | ".join(_cell(r, c, (r["row"], c.metric) in typos) for c in cols) + " |" for _, r in df.iterrows()]
    seeds = sorted({int(r["runs"]) for _, r in df.iterrows() if r["runs"] > 0})
    commits = sorted({c for v in df["commits"].dropna() for c in str(v).split()})
    lines += [
        "",
        f"Mean ± std over seeds ({', '.join(map(str, seeds)) or 'no'} run(s) per row), rounded to the first significant digit of "
        f"the standard error; from `{source}`, runs at {', '.join(f'`{c}`' for c in commits) or 'no commit'}."
        + "".join(f" †: {why}." for why in dict.fromkeys(typos.values())),
    ]
    return "\n".join(lines) + "\n"


def table_of(name: str, out: Path, every: bool = False) -> str:
    """Experiment `name`'s Markdown table from its CSV under `out` (`every`: every alignment)."""
    exp = get_experiment(name)
    path = out / f"{exp.table}.csv"
    return markdown(exp, read_csv_checked(path, ("row", "runs", "commits")), str(path), every)


def fill(text: str, out: Path, path: str = "the file") -> tuple[str, list[str]]:
    """`text` with every ``summary:NAME`` block replaced by NAME's table, and the names filled; a
    ValueError naming `path` when it has no block or names an unknown experiment."""
    blocks = list(BLOCK.finditer(text))
    if not blocks:
        raise ValueError(f"{path}: no <!-- summary:NAME --> ... <!-- /summary:NAME --> block to fill")
    unknown = [m["name"] for m in blocks if m["name"] not in EXPERIMENTS]
    if unknown:
        raise ValueError(f"{path}: summary block(s) {', '.join(unknown)} name no experiment; known: {', '.join(EXPERIMENTS)}")
    tables = {(m["name"], bool(m["all"])): table_of(m["name"], out, bool(m["all"])) for m in blocks}
    filled = BLOCK.sub(lambda m: m.group(1) + tables[m["name"], bool(m["all"])] + m.group(5), text)
    return filled, list(dict.fromkeys(m["name"] for m in blocks))


@refuses
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m bench.report.summary",
        description="The written tables as Markdown, printed or filled into a results page's summary blocks.",
        parents=[shared_parser("out")],
    )
    ap.add_argument("names", nargs="*", metavar="NAME", help="experiments to print (default: all); not with --into")
    ap.add_argument("--all", action="store_true", help="print the other alignment's columns too (in a block: <!-- summary:NAME all -->)")
    ap.add_argument("--into", type=Path, help="fill this Markdown file's <!-- summary:NAME --> blocks instead of printing")
    args = parse_with_plugins(ap, argv)
    try:
        if args.into is not None:
            if args.names:
                raise ValueError("--into fills the blocks its file names; give no NAME with it")
            text, filled = fill(args.into.read_text(encoding="utf-8"), args.out, str(args.into))
            write_text_atomic(args.into, text)
            log.info("filled %s in %s", ", ".join(filled), args.into)
            return 0
        for name in args.names or list(EXPERIMENTS):
            get_experiment(name)  # an unknown name fails before any output
        print("\n".join(f"## {name}\n\n{table_of(name, args.out, args.all)}" for name in args.names or list(EXPERIMENTS)))
    except (ValueError, KeyError, OSError) as err:
        refuse(ap, err, args.verbosity > 0)
    return 0


if __name__ == "__main__":
    sys.exit(main())
