"""A booktabs ``tabular`` from header paths and body lines: spans merged into ``\\multicolumn`` with a
``\\cmidrule`` under every group header, ``\\midrule`` between blocks, shrunk to the line only when
wider than it (never enlarged), in a ``table`` float with a fixed number (the paper's)."""

from __future__ import annotations

from collections.abc import Sequence

MIDRULE = None  # a body line that is a \midrule
COLSEP = "4pt"  # between columns (LaTeX's default 6pt widens a 10-column table by 40pt)
# graphicx: scale down to \linewidth when wider, keep the natural size otherwise
FIT = r"\resizebox{\ifdim\width>\linewidth\linewidth\else\width\fi}{!}{%"

Line = Sequence[str] | None


def header_lines(stub: Sequence[str], paths: Sequence[Sequence[str]]) -> list[str]:
    """Header rows of columns named by `paths` (top group first, equal depth), after the label columns
    `stub` (their names on the last row): consecutive columns that share a path prefix share a
    centred ``\\multicolumn`` at that level, underlined by ``\\cmidrule(lr)`` above the last row."""
    depth = len(paths[0])
    if any(len(p) != depth for p in paths):
        raise ValueError(f"header paths of unequal depth: {paths}")
    lines = []
    for level in range(depth):
        last = level == depth - 1
        cells = list(stub) if last else [""] * len(stub)
        rules, col = [], len(stub) + 1
        i = 0
        while i < len(paths):
            j = i + 1
            while j < len(paths) and paths[j][: level + 1] == paths[i][: level + 1]:
                j += 1
            text, width = paths[i][level], j - i
            cells.append(text if width == 1 else rf"\multicolumn{{{width}}}{{c}}{{{text}}}")
            if text and not last:
                rules.append(rf"\cmidrule(lr){{{col}-{col + width - 1}}}")
            col, i = col + width, j
        lines.append(" & ".join(cells) + r" \\")
        if rules:
            lines.append(" ".join(rules))
    return lines


def tabular(align: str, head: list[str], body: Sequence[Line]) -> list[str]:
    """The tabular: `head` lines, a midrule, `body` lines (`MIDRULE` for a rule between blocks)."""
    rows = [r"\midrule" if line is MIDRULE else " & ".join(line) + r" \\" for line in body]
    return [rf"\begin{{tabular}}{{{align}}}", r"\toprule", *head, r"\midrule", *rows, r"\bottomrule", r"\end{tabular}"]


def table_float(number: str, caption: str, label: str, lines: list[str], comment: str = "", short: str = "") -> str:
    """A ``table`` float numbered `number` (the paper's; local to the float), its caption above;
    `short`, where given, is its entry in a list of tables (the full caption runs to a paragraph)."""
    out = [f"% {comment}"] if comment else []
    out += [
        r"\begin{table}[t]",
        r"\centering",
        rf"\renewcommand{{\thetable}}{{{number}}}",
        rf"\setlength{{\tabcolsep}}{{{COLSEP}}}",
        rf"\caption[{short}]{{{caption}}}" if short else rf"\caption{{{caption}}}",
        rf"\label{{{label}}}",
        FIT,
        *lines[:-1],
        lines[-1] + "}",
        r"\end{table}",
        "",
    ]
    return "\n".join(out)
