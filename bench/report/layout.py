"""The paper's Tables 1-5 as it typesets them (transcribed from its LaTeX): rows and their blocks
between ``\\midrule``, column groups, labels, captions, ``\\label`` and number. `paper_table` fills them.

A `PaperLayout` is keyed by the published table (`bench.report.published`); the experiments whose
``published_table`` it is fill it (Table 4: three, one per block). A column is a paper column of that
table, or, where the paper transposes (Table 1), a column fixes the paper row (the model) and the body
rows are the datasets, the paper column being ``<dataset>_<key>``. ``intersection`` is the paper's one
"mean±std" cell (its ``intersection_mean`` and ``intersection_std``).
"""

from __future__ import annotations

from dataclasses import dataclass

from bench.report.published import PUBLISHED_TABLES

INTERSECTION = "intersection"  # one cell: mean and spread over frames, as the paper prints 15.3±21.1


@dataclass(frozen=True)
class Col:
    """A column: its paper column `key`, its header from the top group down, and (transposed) the
    paper row it shows."""

    key: str
    path: tuple[str, ...]
    row: str | None = None


@dataclass(frozen=True)
class Row:
    """A body row: its key (a paper row, or, transposed, a dataset prefix) and its printed label."""

    key: str
    label: str


@dataclass(frozen=True)
class Block:
    """Rows between two ``\\midrule``; `tag` ("(a)") printed in a first column beside its middle row."""

    rows: tuple[Row, ...]
    tag: str = ""


@dataclass(frozen=True)
class PaperLayout:
    """One paper table as printed. `stacked`: each row's measured values on one line and the paper's
    on the next (the tables whose "ours (paper)" pairs would not fit a line at 7 pt); otherwise one
    "ours (paper)" pair per cell. `contrast`: the paper rows (A, B) of the table's headline comparison,
    whose minimum detectable difference the caption states. `simulated`: paper rows whose measured
    values come from a simulated stand-in, and what simulates them."""

    table: str  # a `bench.report.published.PUBLISHED_TABLES` name, which gives its number
    label: str
    caption: str
    stub: str  # the header of the label column
    columns: tuple[Col, ...]
    blocks: tuple[Block, ...]
    contrast: tuple[str, str] = ()
    stacked: bool = False
    simulated: tuple[tuple[str, str], ...] = ()

    @property
    def number(self) -> str:
        """The paper's number of the table (``"4"``)."""
        return str(PUBLISHED_TABLES[self.table].number)

    @property
    def tagged(self) -> bool:
        return any(b.tag for b in self.blocks)


_DOWN, _UP = r"$\downarrow$", r"$\uparrow$"
_HAND = (Col("joint", ("Hand error", rf"joint {_DOWN}")), Col("mesh", ("Hand error", rf"mesh {_DOWN}")))
_IMAGE_COLUMNS = (
    *_HAND,
    *(Col(f"add_{o}", (rf"Object ADD-0.1D ({_UP})", o)) for o in ("bottle", "can", "bleach", "avg")),
    Col("coverage", ("Contact", rf"cover {_UP}")),
    Col(INTERSECTION, ("Contact", rf"inter {_DOWN}")),
)
_SIMULATED_INITIAL = (("Initial Pose", "a simulated image-based estimator standing in for Hasson et al.'s"),)


def _rows(*pairs: tuple[str, str]) -> tuple[Row, ...]:
    return tuple(Row(k, label) for k, label in pairs)


def _ablation_block(tag: str, symbol: str, values: tuple[int, ...]) -> Block:
    return Block(_rows(*((f"{symbol}={v}", f"${symbol.replace('*', '^*')}={v}$") for v in values)), tag)


LAYOUTS: dict[str, PaperLayout] = {
    layout.table: layout
    for layout in (
        PaperLayout(
            "table1_contactpose",
            "table:contactpose",
            r"Hand error rates (mm) on \emph{Perturbed ContactPose} and \emph{ContactPose} datasets.",
            "",
            tuple(
                Col(part, (group, rf"{part} {_DOWN}"), row)
                for row, group in (("Baseline", "Baseline"), ("DGCNN", "DGCNN [Wang et al.]"), ("GCN-Contact", "Ours"))
                for part in ("joint", "mesh")
            ),
            (Block(_rows(("perturbed", r"\emph{Perturbed ContactPose}"), ("contactpose", r"\emph{ContactPose}"))),),
            ("GCN-Contact", "Baseline"),
            stacked=True,
        ),
        PaperLayout(
            "table2_ho3d",
            "table:semisupervised",
            r"Error rates on \emph{HO-3D}. Note that Liu et al.\ is the current state-of-the-art semi-supervised method. "
            r"\textbf{ave}, \textbf{inter} and \textbf{cover} refers to average, intersection volume and contact coverage, respectively.",
            "Methods",
            _IMAGE_COLUMNS,
            (
                Block(_rows(("Initial Pose", "Initial Pose [Hasson et al.]"), ("ContactOpt", "ContactOpt [Grady et al.]"))),
                Block(_rows(("Liu et al.", "Liu et al."), ("S2Contact", "Ours"))),
            ),
            ("S2Contact", "ContactOpt"),
            stacked=True,
            simulated=_SIMULATED_INITIAL,
        ),
        PaperLayout(
            "table3_dexycb",
            "table:crossdataset",
            r"Error rates of the cross-dataset generalisation performance on \emph{DexYCB}.",
            "models",
            _IMAGE_COLUMNS,
            (Block(_rows(("w/o semi-supervised", "w/o semi-supervised"), ("semi-supervised", "semi-supervised"))),),
            ("semi-supervised", "w/o semi-supervised"),
            stacked=True,
        ),
        PaperLayout(
            "table4_ablation",
            "table:ab_graph",
            r"Performances of different GCN-Contact design choices on \emph{ContactPose} and \emph{HO-3D}. \textbf{semi} refers to "
            r"semi-supervised learning. We experiment on (a) number of $K$ neighbours without dilation, (b) size of dilation factor "
            r"$d$ with $K=10$ and (c) combining $K$-NN computation (denoted with *) with $d=4$.",
            "models",
            (
                Col("contactpose_joint", (r"\emph{ContactPose}", "Hand error", rf"joint {_DOWN}")),
                Col("contactpose_mesh", (r"\emph{ContactPose}", "Hand error", rf"mesh {_DOWN}")),
                Col("ho3d_joint", (r"\emph{HO-3D} w/o semi", "Hand error", rf"joint {_DOWN}")),
                Col("ho3d_mesh", (r"\emph{HO-3D} w/o semi", "Hand error", rf"mesh {_DOWN}")),
                Col("ho3d_add_avg", (r"\emph{HO-3D} w/o semi", "Object error", rf"add-$0.1$d ({_UP})")),
            ),
            (_ablation_block("(a)", "K", (5, 10, 15)), _ablation_block("(b)", "d", (2, 4, 6)), _ablation_block("(c)", "K*", (5, 10, 25))),
            ("K=10", "K=5"),
        ),
        PaperLayout(
            "table5_ablation_ssl",
            "table:ab_ssl",
            # "super\-vised": TeX finds no hyphenation after the explicit hyphen, and the caption's first
            # sentence, the float's list-of-tables entry, overruns its line without one
            r"Performances of different filtering constraints under semi-super\-vised learning on \emph{HO-3D}. \textbf{semi} refers "
            "to semi-supervised learning.",
            "models",
            (*_HAND, Col("add_avg", ("Object error", rf"add-0.1d ({_UP})")), *_IMAGE_COLUMNS[-2:]),
            (
                Block(_rows(("w/o semi", "w/o semi"), ("w/ semi", "w/ semi"))),
                Block(_rows(*((f"w/o L_{loss}", rf"w/o $\mathcal{{L}}_{{{loss}}}$") for loss in ("Cham", "SDF", "cont", "SSIM")))),
            ),
            ("w/ semi", "w/o semi"),
        ),
    )
}


def layout(table: str) -> PaperLayout:
    """The layout of published table `table`; one clear error for a table the paper does not have."""
    if table not in LAYOUTS:
        raise KeyError(f"no paper layout for table {table!r}; the paper's tables: {', '.join(LAYOUTS)}")
    return LAYOUTS[table]
