"""Tables in the paper's shape: rows, blocks, groups and labels; the paper's bold reproduced and ours
ranked over model rows only; precision by standard error; captions that state the deviations; and a
real LaTeX compile of every table that measures the scale each needs to fit the line (>= 7 pt)."""

from __future__ import annotations

import re
import shutil
import subprocess
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bench.core.experiments import EXPERIMENTS, RECALIBRATED_FILTERS, SWEEP_PROFILES, Variant, get_experiment
from bench.core.store import RunStore
from bench.report.captions import Facts, companion_caption, main_caption, mdd_text, thresholds
from bench.report.experiment import build_table, frames, latex
from bench.report.latex_table import MIDRULE, header_lines
from bench.report.layout import LAYOUTS, layout
from bench.report.paper_table import companion_lines, main_lines
from bench.report.precision import decimals
from bench.report.tables import latex_escape
from s2contact.train.filters import FilterConfig

SMOKE = SWEEP_PROFILES["smoke"]
CONVERGED = SWEEP_PROFILES["converged"]
HOSTILE = r"a&b_c%d$e#f{g}h~i^j\k<l>m"
RESULTS = Path(__file__).resolve().parents[1] / "results"
MIN_PT = 7.0  # the smallest type a table may be scaled to


def table(name: str, tmp_path: Path, values: dict[str, float] | None = None, std: float = 0.3, seeds: int = 3) -> pd.DataFrame:
    """The experiment's `build_table` frame with every measured cell of the rows in `values` set to
    that mean, `std` over `seeds` seeds."""
    exp = get_experiment(name)
    df = build_table(exp, SMOKE, 1, RunStore(tmp_path / "runs"))
    for row, v in (values or {}).items():
        for c in exp.columns:
            df.loc[df["row"] == row, [c.metric, f"{c.metric}_std", f"{c.metric}_seeds"]] = [v, std, seeds]
    return df


def body(name: str, df: pd.DataFrame) -> list:
    exp = get_experiment(name)
    return main_lines(layout(exp.published_table), [(exp, df)])[1]


def line_of(lines: list, label: str, sub: str | None = None) -> list[str]:
    """The body line whose label cell is `label` (stacked: and the next line, `sub` = "paper")."""
    i = next(i for i, line in enumerate(lines) if line is not MIDRULE and label in line)
    return lines[i + 1] if sub == "paper" else lines[i]


def test_precision_follows_the_standard_error() -> None:
    assert decimals(0.25, 3) == 1 and decimals(0.04, 3) == 2 and decimals(1.0, 3) == 0 and decimals(7.3, 2) == 0
    assert decimals(0.0, 3) == 3 and decimals(float("nan"), 1) == 1  # deterministic or one seed: the paper's
    assert decimals(1e-6, 1) == 3  # never finer than the paper's finest


def test_table2_rows_blocks_and_the_papers_bold(tmp_path: Path) -> None:
    # Initial Pose (a reference) is the best everywhere; ContactOpt beats Ours
    df = table("ho3d", tmp_path, {"Initial Pose": 1.0, "ContactOpt": 5.0, "S2Contact": 6.0})
    lines = body("ho3d", df)
    labels = [line[0] for line in lines if line is not MIDRULE and line[0]]
    assert labels == ["Initial Pose [Hasson et al.]", "ContactOpt [Grady et al.]", "Liu et al.", "Ours"]
    assert lines.index(MIDRULE) == 4  # the paper's rule after ContactOpt (two lines a row)
    assert line_of(lines, "Liu et al.")[1:4] == [r"\textit{paper}", "9.9", "9.5"]  # the paper's row only
    initial = line_of(lines, "Initial Pose [Hasson et al.]")
    assert initial[2] == "1.0" and "textbf" not in " ".join(initial)  # a reference is never bold
    assert line_of(lines, "ContactOpt [Grady et al.]")[2] == r"\textbf{5.0}"  # hand error: lower is better
    ours = line_of(lines, "Ours")
    assert ours[2] == "6.0" and ours[4] == r"\textbf{6.0}"  # ADD: higher is better
    paper = line_of(lines, "Ours", "paper")
    assert paper[2] == r"\textbf{8.7}" and paper[-1] == r"\textbf{3.5$\pm$1.8}"  # bold and ± as printed
    assert line_of(lines, "ContactOpt [Grady et al.]", "paper")[-1] == r"6.0$\pm$6.7"
    assert line_of(lines, "ContactOpt [Grady et al.]")[-1] == r"\textbf{5.0$\pm$5.0}"  # mean ± spread in one cell


def test_table5_bold_is_the_papers_not_recomputed(tmp_path: Path) -> None:
    """The paper bolds w/ semi although w/o L_Cham prints lower hand errors; ours ties all bold."""
    df = table("ablation_ssl", tmp_path, {"w/o semi": 9.0, "w/ semi": 9.04, "w/o L_Cham": 9.01, "before refinement": 1.0}, std=0.5)
    lines = body("ablation_ssl", df)
    assert line_of(lines, "w/ semi")[1] == r"\textbf{9.0} (\textbf{8.74})"
    assert line_of(lines, r"w/o $\mathcal{L}_{Cham}$")[1] == r"\textbf{9.0} (8.53)"  # a tie at the shown precision
    assert line_of(lines, "w/o semi")[1] == r"\textbf{9.0} (9.92)"
    assert not any("before" in " ".join(line) for line in lines if line is not MIDRULE)  # references: companion only
    head, rows = companion_lines(layout("table5_ablation_ssl"), [(get_experiment("ablation_ssl"), df)])
    before = line_of(rows, "before refinement")
    assert before[1] == "1.0" and "textbf" not in " ".join(before)


def test_table1_transposed_with_the_typo_marked(tmp_path: Path) -> None:
    df = table("contactpose", tmp_path, {"GCN-Contact": 5.0004, "DGCNN": 5.0001, "Baseline": 7.0}, std=0.0)
    lines = body("contactpose", df)
    assert [line[0] for line in lines if line[0]] == [r"\emph{Perturbed ContactPose}", r"\emph{ContactPose}"]
    ours, paper = line_of(lines, r"\emph{ContactPose}"), line_of(lines, r"\emph{ContactPose}", "paper")
    assert paper[2:] == ["8.880", "8.769", "8.767", r"32.988$^\dagger$", r"\textbf{5.878}", r"\textbf{5.765}"]
    # deterministic: the paper's 3 decimals; 5.0004 and 5.0001 print as 5.000, a tie, both bold
    assert ours[2:] == ["7.000", "7.000", r"\textbf{5.000}", r"\textbf{5.000}", r"\textbf{5.000}", r"\textbf{5.000}"]
    head, _ = main_lines(layout("table1_contactpose"), [(get_experiment("contactpose"), df)])
    assert r"\multicolumn{2}{c}{DGCNN [Wang et al.]}" in head[0] and r"\cmidrule(lr){3-4}" in head[1]
    _, rows = companion_lines(layout("table1_contactpose"), [(get_experiment("contactpose"), df)])
    assert [r[0] for r in rows if r is not MIDRULE][:5] == ["Baseline", "DGCNN [Wang et al.]", "Ours", "PointNet", "GCN-Contact combined"]


def test_table4_is_one_table_with_three_blocks(tmp_path: Path) -> None:
    store = RunStore(tmp_path / "runs")
    exp = get_experiment("ablation_k")
    fr = frames(exp, build_table(exp, SMOKE, 1, store), SMOKE, 1, store)
    assert [e.name for e, _ in fr] == ["ablation_k", "ablation_d", "ablation_combined"]
    head, lines = main_lines(layout("table4_ablation"), fr)
    assert r"\emph{HO-3D} w/o semi" in head[0] and lines.count(MIDRULE) == 2
    assert [line[0] for line in lines if line is not MIDRULE and line[0]] == ["(a)", "(b)", "(c)"]
    assert line_of(lines, "$K^*=10$")[2] == r"not run (\textbf{8.359})" and line_of(lines, "$K^*=25$")[3] == "not run (8.286)"
    main, companion = latex(exp, fr[0][1], SMOKE, 1, store=store)
    assert main.count(r"\begin{table}") == 1 and r"\renewcommand{\thetable}{4}" in main and r"\label{table:ab_graph}" in main
    assert r"\renewcommand{\thetable}{S4}" in companion
    assert companion.split(r"\begin{tabular}")[1].count("oracle (true contact)") == 1  # the shared references once
    assert "untrained $K=10$ & " in companion and "untrained K=10" not in companion  # as the paper writes its K = 10 row


def test_header_groups_are_underlined() -> None:
    lines = header_lines(["models"], [("A", "x"), ("A", "y"), ("B", "z")])
    assert lines == [r" & \multicolumn{2}{c}{A} & B \\", r"\cmidrule(lr){2-3} \cmidrule(lr){4-4}", r"models & x & y & z \\"]
    with pytest.raises(ValueError, match="unequal depth"):
        header_lines([""], [("A", "x"), ("y",)])


def test_captions_state_the_deviations(tmp_path: Path) -> None:
    exp = get_experiment("ho3d")
    fr = [(exp, table("ho3d", tmp_path))]
    caption = main_caption(layout("table2_ho3d"), fr, Facts(CONVERGED, 3, samples={"ho3d": 36}, mdd={"joint (mm)": 1.14}, worlds=("v1",)))
    assert "The semi-supervised rows filter pseudo labels with the paper's thresholds." in caption
    assert "synthetic stand-ins" in caption and r"\emph{HO-3D} 36" in caption and "3 seed(s)" in caption
    assert "(world v1, data profile quick)" in caption
    assert "Initial Pose [Hasson et al.]: a simulated" in caption and "Liu et al.: the paper's numbers only" in caption
    assert "between Ours and ContactOpt [Grady et al.]" in caption and "joint (mm) 1.1" in caption and r"S$^2$Contact" in caption
    ssl = [(get_experiment("ablation_ssl"), pd.DataFrame())]
    own = thresholds(ssl, CONVERGED)  # Table 5's recalibrated row states its thresholds and why, once
    paper, row = FilterConfig(), RECALIBRATED_FILTERS
    assert own.count("(the paper: ") == 1 and own.startswith("The semi-supervised rows filter pseudo labels with the paper's")
    stated = f"$t_{{pen}}$ = {row.t_pen:g} and $t_{{SSIM}}$ = {row.t_ssim:g} (the paper: {paper.t_pen:g} and {paper.t_ssim:g})"
    assert f"recalibrated thresholds uses {stated}: placed at" in own
    profile = replace(CONVERGED, semi=replace(CONVERGED.semi, filters=row))  # a profile's own thresholds, stated for every row
    assert thresholds(fr, profile).startswith(f"The semi-supervised rows filter pseudo labels with $t_{{pen}}$ = {row.t_pen:g}")
    assert "(the paper: " not in thresholds(ssl, profile).partition("(profile converged).")[2]  # the row agrees with its profile
    assert thresholds([(get_experiment("ablation_k"), pd.DataFrame())], CONVERGED) == ""  # no semi-supervised row
    real = latex(exp, fr[0][1], SMOKE, 1, {"data.root.ho3d": "/data"})[0]
    assert "synthetic" not in real and "--data ho3d=/data" in real and "the real datasets" in real


def test_escaping_hostile_text() -> None:
    escaped = latex_escape(HOSTILE)
    assert escaped == r"a\&b\_c\%d\$e\#f\{g\}h\textasciitilde{}i\textasciicircum{}j\textbackslash{}k\textless{}l\textgreater{}m"
    # OT1 prints | as an em dash; a Unicode minus is no text-mode glyph of the default fonts
    assert latex_escape("|effect| < 5 %, −2") == r"\textbar{}effect\textbar{} \textless{} 5 \%, $-$2"
    assert latex_escape("bench.cost --impl a---b") == r"bench.cost -{}-impl a-{}-{}-b"  # flags as typed, not en or em dashes


def test_minimum_detectable_differences_print_two_significant_digits() -> None:
    assert [mdd_text(v) for v in (1.0, 3.0, 1.14, 0.88, 0.0512, 9.96, 12.3, 104.2)] == [
        "1.0",
        "3.0",
        "1.1",
        "0.88",
        "0.051",
        "10",
        "12",
        "104",
    ]
    assert mdd_text(0.0) == "n/a (both rows agree on every sample)"  # a zero-width interval detects nothing


def test_captions_explain_only_what_their_table_shows(tmp_path: Path) -> None:
    exp1, exp2 = get_experiment("contactpose"), get_experiment("ho3d")
    fr1, fr2 = [(exp1, table("contactpose", tmp_path / "1"))], [(exp2, table("ho3d", tmp_path / "2"))]
    facts = Facts(CONVERGED, 3)
    one, two = main_caption(layout("table1_contactpose"), fr1, facts), main_caption(layout("table2_ho3d"), fr2, facts)
    assert "ADD-0.1D" not in one and "cm$^3$" not in one and "averaged over seeds" not in one  # hand errors only
    assert r"ADD-0.1D in \%, coverage in \%, intersection in cm$^3$." in two
    assert r"Ours after $\pm$: the standard deviation over test frames" in two  # Table 2's intersection cell
    c1, c2 = companion_caption(layout("table1_contactpose"), fr1, facts), companion_caption(layout("table2_ho3d"), fr2, facts)
    assert "untrained: the network with its initial weights" in c1 and "untrained" not in c2
    assert "before refinement: the input" in c1 and "Initial Pose: the input" in c2 and "oracle (true contact): refinement" in c2
    assert "PA: after Procrustes alignment" in c1 and "the true hand itself" not in c1  # no measured input here
    before = table("contactpose", tmp_path / "3")
    before.loc[before["row"] == "before refinement", ["perturbed_joint_unaligned_mm", "contactpose_joint_unaligned_mm"]] = [80.0, 0.0]
    c3 = companion_caption(layout("table1_contactpose"), [(exp1, before)], facts)
    assert r"before refinement: the input refinement starts from (on \emph{ContactPose} the true hand itself, hence 0)" in c3
    main, companion = latex(exp2, fr2[0][1], SMOKE, 1)
    assert r"\caption[Error rates on \emph{HO-3D} (s2contact-bench).]{Error rates on" in main  # the list of tables' entry
    assert r"\caption[Every measured row and column of Table 2 (s2contact-bench).]{" in companion


def test_unknown_layout() -> None:
    with pytest.raises(KeyError, match="the paper's tables: table1_contactpose"):
        layout("table9")


# every \resizebox reports its box's natural width, the line width and the type size before scaling
MEASURE = r"""\newsavebox{\fitbox}
\makeatletter
\let\fitresizebox\resizebox
\renewcommand{\resizebox}[3]{\sbox{\fitbox}{#3}%
  \typeout{FIT \thetable;\the\wd\fitbox;\the\linewidth;\f@size}\fitresizebox{#1}{#2}{\usebox{\fitbox}}}
\makeatother
"""


def _compile(tex_files: list[Path], folder: Path, contents: bool = False) -> subprocess.CompletedProcess:
    """pdflatex on a 10 pt article of `tex_files`; `contents`: with a list of tables first (two passes,
    the second typesetting the list)."""
    doc = folder / ("contents.tex" if contents else "all.tex")
    inputs = "\n".join(rf"\input{{{p.resolve()}}}\clearpage" for p in tex_files)
    doc.write_text(
        "\\documentclass[10pt]{article}\n\\usepackage[T1]{fontenc}\n\\usepackage{booktabs,graphicx}\n"
        + MEASURE
        + "\\begin{document}\n"
        + ("\\listoftables\\clearpage\n" if contents else "")
        + inputs
        + "\n\\end{document}\n"
    )
    run = ["pdflatex", "-interaction=nonstopmode", "-halt-on-error", doc.name]
    if contents:
        subprocess.run(run, cwd=folder, capture_output=True, text=True)
    return subprocess.run(run, cwd=folder, capture_output=True, text=True)


def fits(log: str) -> list[tuple[str, float]]:
    """(table number, the type size in pt it prints at once scaled to fit the line, never enlarged)
    of each measured table, in the document's order."""
    out = []
    for number, natural, line, size in re.findall(r"FIT (.*?);([\d.]+)pt;([\d.]+)pt;([\d.]+)", log):
        scale = min(1.0, float(line) / float(natural))
        out.append((number, float(size) * scale))
    return out


def test_fits_reads_the_scale() -> None:
    assert fits("FIT 2;690.0pt;345.0pt;10\nFIT 5;300pt;345.0pt;10") == [("2", 5.0), ("5", 10.0)]


@pytest.mark.skipif(shutil.which("pdflatex") is None, reason="no pdflatex here (Debian: apt-get install texlive-latex-recommended)")
def test_every_table_compiles_and_fits_the_line_at_7pt(tmp_path: Path) -> None:
    """Every generated table (wide numbers in every cell, a hostile row name) and every committed one
    compiles in a 10 pt article, and none needs scaling below 7 pt to fit the line."""
    files = []
    for table_name in LAYOUTS:
        exp = next(e for e in EXPERIMENTS.values() if e.published_table == table_name)
        df = table(exp.name, tmp_path)
        for c in exp.columns:
            df[c.metric], df[f"{c.metric}_std"], df[f"{c.metric}_seeds"] = np.linspace(10.123, 99.456, len(df)), 0.02, 3
        for suffix, tex in zip(("", "_companion"), latex(exp, df, SMOKE, 1)):
            files.append(tmp_path / f"{table_name}{suffix}.tex")
            files[-1].write_text(tex)
    committed = sorted(p for name in LAYOUTS for p in RESULTS.glob(f"{name}*.tex"))
    assert len(committed) == 2 * len(LAYOUTS)
    reports = [RESULTS / f"{name}.tex" for name in ("claims", "claims_paper", "cost")]  # the claims reports and the cost table
    committed += reports
    assert all(p.is_file() for p in reports)
    d = get_experiment("ablation_d")  # last: a row name of every special character (escaping, not width)
    hostile = replace(d, name="hostile", variants=(Variant(HOSTILE, "gcn_contact"), *d.variants))
    (tmp_path / "hostile.tex").write_text("\n".join(latex(hostile, build_table(hostile, SMOKE, 1, RunStore(tmp_path / "runs")), SMOKE, 1)))
    done = _compile([*files, *committed, tmp_path / "hostile.tex"], tmp_path)
    assert done.returncode == 0, done.stdout[-3000:]
    assert "a&b" not in done.stdout  # no raw special character reached TeX as text
    sizes = fits(done.stdout)[:-2]  # hostile.tex's two floats left out
    assert len(sizes) == len(files) + sum(p.read_text().count(r"\resizebox") for p in committed)  # every float measured
    assert min(s for _, s in sizes) >= MIN_PT, [(n, round(s, 2)) for n, s in sizes if s < MIN_PT]
    assert "Overfull \\hbox" not in done.stdout
    listed = _compile([*files, tmp_path / "hostile.tex"], tmp_path, contents=True)  # each float's entry fits its line
    assert listed.returncode == 0 and "Overfull \\hbox" not in listed.stdout, listed.stdout[-3000:]
    assert r"\numberline {S4}" in (tmp_path / "contents.lot").read_text()
