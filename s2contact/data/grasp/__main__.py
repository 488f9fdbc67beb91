"""``python -m s2contact.data.grasp MESH --n N --out DIR [--seed S]``: grasps on a user's object."""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import math
import tempfile
from pathlib import Path

import numpy as np

from s2contact.data.generate import generate_grasp_folder, grasp_requests
from s2contact.data.grasp.synthesis import GraspConfig
from s2contact.data.show import show_sample
from s2contact.data.world import DEFAULT_WORLD, get_world
from s2contact.geometry.objects import load_mesh
from s2contact.util.cli import output_dir, parse_logged, positive_int, refuse, refuses, seed_int, writable_dir
from s2contact.util.seeding import seed_for

log = logging.getLogger(__name__)
MAX_GRASPS = 1_000_000


@refuses
def main(argv: list[str] | None = None) -> None:
    """``python -m s2contact.data.grasp MESH --n N --out DIR [--seed S]``: N labelled grasps on a
    user's mesh as a grasp folder (``build_dataset("folder", split, root=DIR)``), with a picture."""
    ap = argparse.ArgumentParser(prog="python -m s2contact.data.grasp", description=main.__doc__.splitlines()[0])
    ap.add_argument("mesh", type=Path, help="object mesh (.ply, .obj, .stl), metres unless --scale")
    ap.add_argument("--n", type=int, required=True, help="number of grasps (participants x intents)")
    ap.add_argument("--out", type=output_dir, required=True, help="grasp folder to write")
    ap.add_argument("--seed", type=seed_int, default=0)
    ap.add_argument("--scale", type=float, default=1.0, help="unit scale of the file, e.g. 0.001 for millimetres")
    ap.add_argument("--workers", type=positive_int, default=None)
    ap.add_argument("--force", action="store_true", help="regenerate an --out grasp folder made with another config")
    args = parse_logged(ap, argv)
    if args.n < 2:
        ap.error(f"--n must be at least 2 (the first 80 % of the grasps train, the rest test), got {args.n}")
    if args.n > MAX_GRASPS:
        ap.error(f"--n must be at most {MAX_GRASPS}, got {args.n}")
    if not (math.isfinite(args.scale) and args.scale > 0):
        ap.error(f"--scale must be positive, got {args.scale}")
    try:  # user errors in one line, before any work
        writable_dir(args.out)
        obj = load_mesh(args.mesh, scale=args.scale)
    except (ValueError, FileNotFoundError) as err:
        refuse(ap, err, args.verbosity > 0)
    # what the grasps depend on, recorded in the folder: the mesh's content (in metres), never its path
    content = hashlib.sha1(
        np.ascontiguousarray(obj.mesh.vertices, np.float64).tobytes() + np.ascontiguousarray(obj.mesh.faces, np.int64).tobytes()
    )
    world = get_world(DEFAULT_WORLD)
    payload = {
        "world": "user mesh",
        "object": obj.name,
        "mesh_sha1": content.hexdigest(),
        "scale": args.scale,
        "n": args.n,
        "seed": args.seed,
    } | world.payload()  # labelled like the default world
    with tempfile.TemporaryDirectory() as tmp:  # the validated mesh in metres, for the workers
        source = Path(tmp) / f"{obj.name}.ply"
        obj.mesh.export(source)
        requests = grasp_requests((args.n + 1) // 2, [str(source)], None)[: args.n]
        seed = seed_for("user mesh", content.hexdigest(), args.seed)
        try:
            folder = generate_grasp_folder(
                args.out, requests, [str(source)], seed, GraspConfig(), payload, args.workers, args.force, thermal=world.thermal
            )
        except ValueError as err:  # --out holds something else: nothing was written
            refuse(ap, err, args.verbosity > 0)
    stats = folder.index["stats"]
    print(json.dumps({k: v for k, v in stats.items() if k != "failures"}, indent=1))
    if stats["failures"]:
        log.warning("%d requested grasps were not found: %s", len(stats["failures"]), "; ".join(stats["failures"][:5]))
    if len(folder.index["grasps"]):
        picture = args.out / "grasp0.png"
        show_sample(folder.sample(0), picture)
        log.info("wrote %s (%d grasps) and %s", folder.root, len(folder.index["grasps"]), picture)


if __name__ == "__main__":
    main()
