"""``python -m bench.claims``: each claim of the paper checked against what was measured.

Reads the run records (`bench.store`) and the cost claims of ``python -m bench.cost``
(``cost_claims.csv``) and writes ``claims.md`` and ``claims.tex``: per claim the numbers behind it,
the seeds, and "holds", "does not hold" or "not run" (some record or the cost table missing).
Comparisons are strict on the measured means: a tie or a difference in the wrong direction, however
small, is "does not hold".
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from s2contact.cli import output_dir, parse_with_plugins
from s2contact.io import write_text_atomic

from .experiments import SWEEP_PROFILES, SweepProfile, get_experiment
from .report import build_table
from .store import USER_DIR, RunStore
from .tables import booktabs

HOLDS, FAILS, NOT_RUN = "holds", "does not hold", "not run"
SATURATION = 0.02  # "K saturates at 10": K = 15 improves on K = 10 by less than 2 %


log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Claim:
    """One claim: which table it reads and the check on that table's rows (mean per row and metric)."""

    text: str
    experiments: tuple[str, ...]
    check: Callable[[dict[str, pd.DataFrame]], tuple[bool, str]]


def _v(tables: dict[str, pd.DataFrame], exp: str, row: str, metric: str) -> float:
    value = float(tables[exp].loc[row, metric])
    if not np.isfinite(value):
        raise KeyError(f"{exp}: {row} has no {metric}")
    return value


def _better(exp: str, a: str, b: str, metric: str, higher: bool = False) -> Callable[[dict], tuple[bool, str]]:
    """`a` beats `b` on `metric` (lower is better unless `higher`)."""

    def check(t: dict) -> tuple[bool, str]:
        va, vb = _v(t, exp, a, metric), _v(t, exp, b, metric)
        return (va > vb if higher else va < vb), f"{metric}: {a} {va:.3f} vs {b} {vb:.3f}"

    return check


def _all(*checks: Callable[[dict], tuple[bool, str]]) -> Callable[[dict], tuple[bool, str]]:
    def check(t: dict) -> tuple[bool, str]:
        results = [c(t) for c in checks]
        return all(ok for ok, _ in results), "; ".join(text for _, text in results)

    return check


def _k_saturates(t: dict) -> tuple[bool, str]:
    k5, k10, k15 = (_v(t, "ablation_k", f"K={k}", "contactpose_joint_mm") for k in (5, 10, 15))
    ok = k10 < k5 and k15 > k10 * (1 - SATURATION)
    return ok, f"contactpose_joint_mm: K=5 {k5:.3f}, K=10 {k10:.3f}, K=15 {k15:.3f} (saturated: K=15 gains < {SATURATION:.0%})"


def _d4_best(t: dict) -> tuple[bool, str]:
    v = {d: _v(t, "ablation_d", f"d={d}", "contactpose_joint_mm") for d in (2, 4, 6)}
    return v[4] < min(v[2], v[6]), "contactpose_joint_mm: " + ", ".join(f"d={d} {x:.3f}" for d, x in v.items())


def _semi_improves(exp: str, semi: str, base: str, prefix: str) -> Callable[[dict], tuple[bool, str]]:
    return _all(
        _better(exp, semi, base, f"{prefix}_joint_mm"),
        _better(exp, semi, base, f"{prefix}_add_avg", higher=True),
        _better(exp, semi, base, f"{prefix}_coverage", higher=True),
        _better(exp, semi, base, f"{prefix}_intersection_cm3"),
    )


def _helps(row: str) -> Callable[[dict], tuple[bool, str]]:
    return _all(
        _better("ablation_ssl", "w/ semi", row, "ho3d_joint_mm"), _better("ablation_ssl", "w/ semi", row, "ho3d_add_avg", higher=True)
    )


CLAIMS = (
    Claim("K saturates at 10 (Table 4a)", ("ablation_k",), _k_saturates),
    Claim("d = 4 is the best dilation (Table 4b)", ("ablation_d",), _d4_best),
    Claim(
        "separate K-NN beats one combined K-NN (Table 4b d=4 vs 4c K*=10)",
        ("ablation_d", "ablation_combined"),
        lambda t: (lambda a, b: (a < b, f"contactpose_joint_mm: d=4 {a:.3f} vs K*=10 {b:.3f}"))(
            _v(t, "ablation_d", "d=4", "contactpose_joint_mm"), _v(t, "ablation_combined", "K*=10", "contactpose_joint_mm")
        ),
    ),
    Claim(
        "GCN-Contact beats the Baseline and DGCNN on Table 1",
        ("contactpose",),
        _all(
            *(
                _better("contactpose", "GCN-Contact", other, f"{s}_joint_mm")
                for other in ("Baseline", "DGCNN")
                for s in ("perturbed", "contactpose")
            )
        ),
    ),
    Claim(
        "semi-supervision improves hand error, ADD-0.1D, coverage and intersection on HO-3D (Table 2)",
        ("ho3d",),
        _semi_improves("ho3d", "S2Contact", "GCN-Contact w/o semi", "ho3d"),
    ),
    Claim(
        "semi-supervision improves them across datasets, on DexYCB (Table 3)",
        ("dexycb",),
        _semi_improves("dexycb", "semi-supervised", "w/o semi-supervised", "dexycb"),
    ),
    Claim(
        "semi-supervision improves them in the ablation (Table 5)",
        ("ablation_ssl",),
        _semi_improves("ablation_ssl", "w/ semi", "w/o semi", "ho3d"),
    ),
    *(
        Claim(f"{what} helps: w/ semi beats {row} on hand error and ADD-0.1D (Table 5)", ("ablation_ssl",), _helps(row))
        for what, row in (
            ("the Chamfer filter", "w/o L_Cham"),
            ("the penetration filter", "w/o L_SDF"),
            ("the consistency loss", "w/o L_cont"),
            ("the SSIM filter", "w/o L_SSIM"),
        )
    ),
)


def check_claims(out: Path, profile: SweepProfile, seeds: int) -> pd.DataFrame:
    """One row per claim: claim, status, the numbers, seeds behind them, source."""
    store = RunStore(out / "runs")
    tables: dict[str, pd.DataFrame] = {}
    runs: dict[str, int] = {}
    for name in {e for c in CLAIMS for e in c.experiments}:
        exp = get_experiment(name)
        df = build_table(exp, profile, seeds, store)
        tables[name] = df.set_index("row")
        measured = df[df["row"].isin([v.name for v in exp.variants])]
        runs[name] = int(measured["runs"].min()) if len(measured) else 0
    rows = []
    made = sorted({c for name in tables for c in " ".join(tables[name]["commits"]).split()})
    for c in CLAIMS:
        try:
            ok, numbers = c.check(tables)
            status = HOLDS if ok else FAILS
        except KeyError as err:
            status, numbers = NOT_RUN, f"missing: {err.args[0]}"
        seeds_behind = min(runs[e] for e in c.experiments)
        rows.append(
            {
                "claim": c.text,
                "status": status,
                "measured": numbers,
                "seeds": seeds_behind,
                "source": ", ".join(f"python -m bench.sweep {e} --profile {profile.name}" for e in c.experiments),
            }
        )
    cost = out / "cost_claims.csv"
    if cost.is_file():
        for _, r in pd.read_csv(cost).iterrows():
            rows.append(
                {
                    "claim": r["claim"],
                    "status": r["status"],
                    "measured": f"{r['measured']:.3f} (bound {r['bound']})",
                    "seeds": 1,
                    "source": "python -m bench.cost",
                }
            )
    else:
        rows.append(
            {
                "claim": "cost claims (parameters, memory, memory access in d)",
                "status": NOT_RUN,
                "measured": f"{cost} missing",
                "seeds": 0,
                "source": "python -m bench.cost",
            }
        )
    df = pd.DataFrame(rows)
    df.attrs["commits"] = " ".join(made) or "none"
    return df


def markdown(df: pd.DataFrame, profile: SweepProfile, seeds: int) -> str:
    lines = [
        f"# Claims of the S2Contact paper, checked (profile {profile.name}, {seeds} seed(s))",
        "",
        f"`python -m bench.claims --profile {profile.name} --seeds {seeds}`; runs from commit(s) {df.attrs.get('commits', 'none')}.",
        "",
        "| claim | status | measured | seeds | source |",
        "|---|---|---|---|---|",
    ]
    lines += [f"| {r.claim} | **{r.status}** | {r.measured} | {r.seeds} | `{r.source}` |" for r in df.itertuples()]
    counts = df["status"].value_counts()
    lines += ["", ", ".join(f"{counts.get(s, 0)} {s}" for s in (HOLDS, FAILS, NOT_RUN)) + ".", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.claims", description="Check the paper's claims against the run records.")
    ap.add_argument("--profile", default="quick", choices=sorted(SWEEP_PROFILES))
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument(
        "--out", type=output_dir, default=USER_DIR, help="where to write (default: your own store, outputs/; results: the reference)"
    )
    args = parse_with_plugins(ap, argv)
    profile = SWEEP_PROFILES[args.profile]
    df = check_claims(args.out, profile, args.seeds)
    md = write_text_atomic(args.out / "claims.md", markdown(df, profile, args.seeds))
    tex = write_text_atomic(
        args.out / "claims.tex",
        booktabs(
            df[["claim", "status", "measured", "seeds"]], f"Claims of the S2Contact paper checked at profile {profile.name}.", "tab:claims"
        ),
    )
    print(markdown(df, profile, args.seeds))
    log.info("wrote %s and %s", md, tex)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
