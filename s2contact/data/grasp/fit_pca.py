"""Fit the synthetic hand's PCA pose space on its own grasps: ``python -m s2contact.data.grasp.fit_pca``.

Grasps are synthesised (45 axis-angle values, flat mean) on every procedural object for several
random hand shapes and both intents; the PCA mean is their mean pose (the analogue of MANO's
`hands_mean`) and the components are the orthonormal principal directions, largest first.
Writes `s2contact/hand/synthetic_pca.npz` (components, mean, explained variance ratio, count).
"""

from __future__ import annotations

import argparse
import logging
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from s2contact.hand.synthetic import PCA_FILE
from s2contact.util.cli import parse_logged, positive_int, refuses, seed_int, writable_dir
from s2contact.util.io import write_bytes_atomic
from s2contact.util.logs import progress

log = logging.getLogger(__name__)


def _poses(task: tuple[str, int, int, int]) -> np.ndarray:
    from s2contact.data.grasp import INTENTS, GraspSynthesizer
    from s2contact.geometry.objects import make_object
    from s2contact.util.seeding import seed_for

    name, shapes, per, seed = task
    syn = GraspSynthesizer(make_object(name))
    rng = np.random.default_rng(seed_for(seed, name))
    out = []
    for _ in range(shapes):
        betas = rng.standard_normal(10).astype(np.float32)
        for intent in INTENTS:
            grasps, _ = syn.sample(per, betas, intent, seed_for(seed, name, betas.tobytes().hex(), intent))
            out += [g.pose for g in grasps]
    return np.stack(out) if out else np.zeros((0, 45), np.float32)


def fit(poses: np.ndarray) -> dict[str, np.ndarray]:
    """PCA of poses (N, 45): orthonormal components (45, 45) as rows, mean (45,), variance ratio;
    ValueError for fewer than two poses, or poses that do not vary (no variance to explain)."""
    if len(poses) < 2:
        raise ValueError(f"the pose PCA needs at least 2 grasp poses, got {len(poses)}")
    mean = poses.mean(0)
    _, s, vt = np.linalg.svd(poses - mean, full_matrices=True)
    var = np.zeros(45)
    var[: len(s)] = s**2
    if not var.sum() > 0:
        raise ValueError(f"the {len(poses)} grasp poses are all the same: no variance for the pose PCA")
    return {"components": vt.astype(np.float32), "mean": mean.astype(np.float32), "explained": (var / var.sum()).astype(np.float32)}


@refuses
def main(argv: list[str] | None = None) -> None:
    from s2contact.geometry.objects import list_objects

    ap = argparse.ArgumentParser(prog="python -m s2contact.data.grasp.fit_pca", description=__doc__.splitlines()[0])
    ap.add_argument("--shapes", type=positive_int, default=6, help="random hand shapes per object")
    ap.add_argument("--per", type=positive_int, default=12, help="grasps per shape and intent")
    ap.add_argument("--seed", type=seed_int, default=0)
    ap.add_argument("--workers", type=positive_int, default=None)
    ap.add_argument("--out", type=Path, default=PCA_FILE, help="the .npz to write (default: the packaged PCA the synthetic hand reads)")
    args = parse_logged(ap, argv)
    if args.out.is_dir():
        ap.error(f"--out {args.out} is a folder; give the .npz file to write")
    try:
        writable_dir(args.out.parent)
    except ValueError as err:
        ap.error(str(err))
    tasks = [(name, args.shapes, args.per, args.seed) for name in list_objects()]
    with ProcessPoolExecutor(args.workers) as pool:
        poses = np.concatenate(list(progress(pool.map(_poses, tasks), total=len(tasks), desc="grasps for the pose PCA")))
    try:
        result = fit(poses)
    except ValueError as err:  # nothing is written over the PCA the hand reads
        ap.error(f"{err}; more --shapes or --per")
    result["count"] = np.array(len(poses))
    import io

    buf = io.BytesIO()
    np.savez(buf, **result)
    write_bytes_atomic(args.out, buf.getvalue())
    top = np.cumsum(result["explained"])
    log.info(
        f"{len(poses)} grasp poses; variance explained by 5/10/15 components: {top[4]:.3f} / {top[9]:.3f} / {top[14]:.3f}; wrote {args.out}"
    )


if __name__ == "__main__":
    main()
