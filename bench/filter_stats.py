"""Where the pseudo-label filters' thresholds fall on a dataset: `python -m bench.filter_stats`.

Scores every frame of a video split twice, at its ground-truth pose and at the estimator's initial
pose, with each filter of `s2contact.filters` (and the SSIM filter on the whole frame too), and
writes the 10th / 50th / 90th percentiles and the share each threshold keeps to
``results/filter_stats.csv`` (the measurements behind the units chosen for t_dist and t_pen; README
"Semi-supervised S2Contact").
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import numpy as np
import pandas as pd

from s2contact.cli import parse_logged
from s2contact.data import build_dataset
from s2contact.data.batch import hand_faces
from s2contact.filters import FILTERS, FilterConfig, PoseCandidate
from s2contact.io import write_text_atomic
from s2contact.logs import progress

from .store import git_commit, short_commit

log = logging.getLogger(__name__)


def filter_stats(dataset: str, split: str, profile: str, cfg: FilterConfig = FilterConfig(), root: Path | None = None) -> pd.DataFrame:
    """One row per (filter, pose): percentiles of the score and the share kept by its threshold
    (`root`: a real dataset's folder or a synthetic cache)."""
    ds = build_dataset(dataset, split, profile=profile, root=root)
    full = FilterConfig(**{**cfg.__dict__, "ssim_crop": False})
    rows: dict[tuple[str, str], list[float]] = {}
    for i in progress(range(len(ds)), desc=f"scoring {dataset} {split}"):
        s = ds[i]
        faces = hand_faces((s.init_hand_params or s.hand_params).model).numpy()
        poses = {"ground truth": (s.hand_verts, s.obj_verts), "initial estimate": (s.input_hand[0], s.input_obj_verts)}
        for pose, (hand, obj) in poses.items():
            c = PoseCandidate(s, hand, faces, obj)
            for f in FILTERS.values():
                rows.setdefault((f.name, pose), []).append(f.score(c, cfg))
            rows.setdefault(("ssim full frame", pose), []).append(FILTERS["ssim"].score(c, full))
    out = []
    for (name, pose), values in rows.items():
        f, v = FILTERS[name.split()[0]], np.asarray(values)
        threshold = getattr(cfg, f.threshold)
        p10, p50, p90 = np.percentile(v, [10, 50, 90])
        out.append(
            {
                "filter": name,
                "unit": f.unit,
                "pose": pose,
                "frames": len(v),
                "p10": p10,
                "p50": p50,
                "p90": p90,
                "threshold": threshold,
                "kept_pct": float(np.mean(v <= threshold) * 100),
            }
        )
    return pd.DataFrame(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", default="synth_ho3d")
    ap.add_argument("--split", default="train")
    ap.add_argument("--profile", default="quick")
    ap.add_argument("--out", type=Path, default=Path("results"))
    args = parse_logged(ap, argv)
    df = filter_stats(args.dataset, args.split, args.profile).assign(commit=short_commit(git_commit()))
    path = write_text_atomic(args.out / "filter_stats.csv", df.to_csv(index=False))
    print(df.to_string(index=False, float_format=lambda x: f"{x:.3f}"))
    log.info("wrote %s", path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
