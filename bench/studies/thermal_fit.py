"""``python -m bench.studies.thermal_fit``: the object-contact label model calibrated on ContactPose's
label histogram, a property of the real data (docs/world.md).

ContactPose publishes the 10-bin histogram of its normalised object contact over 2,266 grasps
(`CONTACTPOSE_OBJECT_HISTOGRAM`). This reads the hand–object distances of a world's grasps once,
then scores each `ThermalConfig` of a grid by the L1 distance (percentage points) between its
object-label histogram over those grasps and ContactPose's, and writes
``<out>/world/thermal_fit.csv`` (the best configs per falloff) and ``<out>/world/label_histogram.csv``
(ContactPose, world v1 and the best fit, bin by bin; object vertices alone, and hand + object points
at 778 : 2,048 beside ContactOpt's histogram). The grasps are the same in every world variant, so
the distances are too.
"""

from __future__ import annotations

import argparse
import itertools
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import pandas as pd

from bench.core.cli import shared_parser
from bench.report.tables import write_study
from s2contact.data.labels import V1_THERMAL, ThermalConfig, surface_distance, thermal_reading
from s2contact.data.synthetic import CONTACTPOSE_PROFILES, generate_contactpose
from s2contact.data.world import DEFAULT_WORLD, get_world
from s2contact.geometry.contact import CONTACTPOSE_HISTOGRAM, CONTACTPOSE_OBJECT_HISTOGRAM
from s2contact.hand.synthetic import SyntheticHand
from s2contact.util.cli import HelpFormatter, parse_with_plugins, refuses
from s2contact.util.logs import progress

BINS = 10
GRID = {
    "falloff": ("exponential", "gaussian"),
    "length": (0.004, 0.006, 0.008, 0.009, 0.010, 0.011, 0.012, 0.014, 0.016),
    "plateau": (0.0, 0.001, 0.002, 0.003, 0.004),
    "ambient_noise": (0.02, 0.025, 0.03, 0.035, 0.04, 0.05),
}
OBJECT_POINTS, HAND_POINTS = 2048, 778  # ContactOpt's training inputs, for the hand + object histogram


def percent(values: np.ndarray) -> np.ndarray:
    """10-bin histogram (%) of contact values in [0, 1], bins as the network's classes."""
    counts = np.bincount(np.minimum((values * BINS).astype(int), BINS - 1), minlength=BINS)
    return 100 * counts / max(counts.sum(), 1)


def object_labels(distances: list[np.ndarray], cfg: ThermalConfig, seed: int = 0) -> list[np.ndarray]:
    """Each grasp's object labels under `cfg`, the reading noise drawn from one seeded stream."""
    rng = np.random.default_rng(seed)
    return [thermal_reading(d, cfg, rng) for d in distances]


def fit(distances: list[np.ndarray]) -> pd.DataFrame:
    """Every grid config's L1 distance to ContactPose's histogram, best first."""
    real = np.asarray(CONTACTPOSE_OBJECT_HISTOGRAM)
    rows = []
    combos = list(itertools.product(*GRID.values()))
    for values in progress(combos, desc="thermal grid", unit="config"):
        cfg = ThermalConfig(**dict(zip(GRID, values)))
        h = percent(np.concatenate(object_labels(distances, cfg)))
        rows.append(dict(zip(GRID, values)) | {"l1_pp": float(np.abs(h - real).sum())})
    return pd.DataFrame(rows).sort_values("l1_pp", kind="stable").reset_index(drop=True)


def histograms(
    distances: list[np.ndarray], hand: list[np.ndarray], models: dict[str, ThermalConfig], generated: np.ndarray
) -> pd.DataFrame:
    """Bin by bin (%): ContactPose beside each label model, object vertices alone and hand + object,
    and the default world's `generated` object labels as its folder holds them."""
    hand_h = percent(np.concatenate(hand))
    opt = 100 * np.asarray(CONTACTPOSE_HISTOGRAM) / sum(CONTACTPOSE_HISTOGRAM)
    cols = {"ContactPose object (ContactPose-ML)": np.asarray(CONTACTPOSE_OBJECT_HISTOGRAM)}
    mixed = {"ContactPose hand + object (ContactOpt)": opt}
    for name, cfg in models.items():
        obj_h = percent(np.concatenate(object_labels(distances, cfg)))
        cols[f"{name} object"] = obj_h
        mixed[f"{name} hand + object"] = (HAND_POINTS * hand_h + OBJECT_POINTS * obj_h) / (HAND_POINTS + OBJECT_POINTS)
    cols[f"{DEFAULT_WORLD} world as generated, object"] = percent(generated)
    df = pd.DataFrame({"bin": [f"{b / BINS:.1f}-{(b + 1) / BINS:.1f}" for b in range(BINS)]} | cols | mixed)
    return pd.concat([df, pd.DataFrame([{"bin": ">= 0.4"} | {k: float(v[4:].sum()) for k, v in (cols | mixed).items()}])])


@refuses
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m bench.studies.thermal_fit",
        description=__doc__.splitlines()[0],
        formatter_class=HelpFormatter,
        parents=[shared_parser("out")],
    )
    ap.add_argument(
        "--data", default="quick", choices=sorted(CONTACTPOSE_PROFILES), help="the ContactPose-like world size whose grasps to use"
    )
    args = parse_with_plugins(ap, argv, writes="--out")
    folder = generate_contactpose(CONTACTPOSE_PROFILES[args.data], world=get_world("v1"))  # the grasps; every variant has the same
    faces = SyntheticHand(ncomps=15).faces.numpy()
    grasps = folder.index["grasps"]
    distances = [
        surface_distance(np.asarray(folder.object(g["object"]).mesh.vertices), np.array(folder.arrays["hand_verts"][i]), faces)
        for i, g in enumerate(progress(grasps, desc="hand-object distances", unit="grasp"))
    ]
    hand = [np.asarray(folder.arrays["hand_contact"][i]) for i in range(len(grasps))]
    ranked = fit(distances)
    best = ranked.groupby("falloff", sort=False).head(3).assign(data=args.data, grasps=len(grasps))
    out = Path(args.out) / "world"
    write_study(best, out / "thermal_fit.csv", "python -m bench.studies.thermal_fit", argv, digits=4)
    top = ThermalConfig(**{k: ranked.loc[0, k] for k in GRID})
    models = {"v1": V1_THERMAL, "best fit": top, "default": ThermalConfig()}
    generated = np.asarray(generate_contactpose(CONTACTPOSE_PROFILES[args.data]).arrays["obj_contact"])
    write_study(histograms(distances, hand, models, generated), out / "label_histogram.csv", "python -m bench.studies.thermal_fit", argv)
    print(f"best: {asdict(top)}; default ThermalConfig() {'is' if replace(top) == ThermalConfig() else 'is NOT'} the best fit")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
