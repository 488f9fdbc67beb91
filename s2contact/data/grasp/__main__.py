"""``python -m s2contact.data.grasp MESH --n N --out DIR [--seed S]``: grasps on a user's object."""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from s2contact.objects import load_mesh

from ..generate import generate_grasp_folder, grasp_requests
from ..show import show_sample
from .synthesis import GraspConfig


def main(argv: list[str] | None = None) -> None:
    """``python -m s2contact.data.grasp MESH --n N --out DIR [--seed S]``: N labelled grasps on a
    user's mesh as a grasp folder (``build_dataset("folder", split, root=DIR)``), with a picture."""
    ap = argparse.ArgumentParser(prog="python -m s2contact.data.grasp", description=main.__doc__.splitlines()[0])
    ap.add_argument("mesh", type=Path, help="object mesh (.ply, .obj, .stl), metres unless --scale")
    ap.add_argument("--n", type=int, required=True, help="number of grasps (participants x intents)")
    ap.add_argument("--out", type=Path, required=True, help="grasp folder to write")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scale", type=float, default=1.0, help="unit scale of the file, e.g. 0.001 for millimetres")
    ap.add_argument("--workers", type=int, default=None)
    args = ap.parse_args(argv)
    obj = load_mesh(args.mesh, scale=args.scale)
    payload = {"world": "user mesh", "mesh": str(args.mesh.resolve()), "scale": args.scale, "n": args.n, "seed": args.seed}
    with tempfile.TemporaryDirectory() as tmp:  # the validated mesh in metres, for the workers
        source = Path(tmp) / f"{obj.name}.ply"
        obj.mesh.export(source)
        requests = grasp_requests((args.n + 1) // 2, [str(source)], None)[: args.n]
        folder = generate_grasp_folder(args.out, requests, [str(source)], args.seed, GraspConfig(), payload, args.workers)
    stats = folder.index["stats"]
    print(json.dumps({k: v for k, v in stats.items() if k != "failures"}, indent=1))
    if stats["failures"]:
        print(f"{len(stats['failures'])} requested grasps were not found: {'; '.join(stats['failures'][:5])}")
    if len(folder.index["grasps"]):
        picture = args.out / "grasp0.png"
        show_sample(folder.sample(0), picture)
        print(f"wrote {folder.root} ({len(folder.index['grasps'])} grasps) and {picture}")


if __name__ == "__main__":
    main()
