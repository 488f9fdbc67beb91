"""``python -m bench.studies.perturb_fit``: the Perturbed ContactPose protocol's pose noise translated
into this hand's PCA units (docs/world.md).

ContactOpt adds N(0, 0.5²) to each of MANO's 15 PCA coefficients. This hand's PCA is fitted on the
world's own grasps, whose coefficients spread far less (and not at all from the 11th component on),
so 0.5 here is a different perturbation. The translation keeps the noise in the grasps' own
directions, ``σ_k = c · s_k`` with s_k the std of coefficient k over the training grasps, and takes
its size from the protocol's published start: the paper's mean joint error before refinement,
82.947 mm (unaligned, 21 joints). With translation noise t ~ N(0, (5 cm)² I), a joint displaced by d
has ``E|t + d| = σ_t [√(2/π) e^{−a²/2} + (a + 1/a) erf(a / √2)]``, a = |d| / σ_t, so the expected
start is exact given the displacements; c is found by bisection over `draws` rotation + pose draws
per test grasp. Writes ``<out>/world/perturb_fit.csv`` (the start, unaligned and PA, of each rule:
world v1's 0.5 and the fitted one, drawn as the protocol draws it) and ``<out>/world/grasp_spectrum.csv``.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from scipy.special import erf

from bench.core.cli import shared_parser
from bench.report.tables import write_study
from s2contact.data.grasp_folder import GraspFolder
from s2contact.data.perturb import PerturbConfig
from s2contact.data.sample import split_params
from s2contact.data.synthetic import CONTACTPOSE_PROFILES, generate_contactpose
from s2contact.data.world import get_world
from s2contact.geometry.metrics import joint_error_mm
from s2contact.hand.synthetic import SyntheticHand
from s2contact.util.cli import HelpFormatter, parse_with_plugins, positive_int, refuses

PAPER_START_MM = 82.947  # the paper's Perturbed ContactPose joint error before refinement (its section 4.2)
NCOMPS = 15


def expected_norm(d: np.ndarray, sigma: float) -> np.ndarray:
    """E|t + d| (same unit as d) for t ~ N(0, σ² I₃) and fixed offsets `d` (..., 3)."""
    a = np.maximum(np.linalg.norm(d, axis=-1) / sigma, 1e-9)
    return sigma * (math.sqrt(2 / math.pi) * np.exp(-(a**2) / 2) + (a + 1 / a) * erf(a / math.sqrt(2)))


def grasp_spread(folder: GraspFolder) -> np.ndarray:
    """s_k (15,): std of each pose coefficient over the training grasps."""
    params = np.asarray(folder.arrays["hand_params"])[folder.split("train")]
    return split_params(params, NCOMPS)[1].std(0)


class Displacements:
    """Joint displacements (G·draws, 21, 3) of the test grasps under rotation noise (fixed draws)
    plus pose noise σ (15,) · unit draws, the translation left out (it is integrated exactly)."""

    def __init__(self, folder: GraspFolder, cfg: PerturbConfig, draws: int, seed: int):
        params = np.asarray(folder.arrays["hand_params"])[folder.split("test")]
        go, pose, betas, transl = (torch.as_tensor(np.repeat(a, draws, 0)) for a in split_params(params, NCOMPS))
        g = torch.Generator().manual_seed(seed)
        self.go, self.pose, self.betas, self.transl = go, pose, betas, transl
        self.rot = cfg.rot_std * torch.randn(go.shape, generator=g)
        self.unit = torch.randn(pose.shape, generator=g)
        self.shift = cfg.transl_std * torch.randn(transl.shape, generator=g)
        self.hand, self.transl_std = SyntheticHand(ncomps=NCOMPS), cfg.transl_std
        with torch.no_grad():
            self.truth = self.hand(go, pose, betas, transl).joints.numpy()

    def joints(self, sigma: np.ndarray, shifted: bool = False) -> np.ndarray:
        noise = self.unit * torch.tensor(sigma, dtype=torch.float32)
        with torch.no_grad():
            return self.hand(self.go + self.rot, self.pose + noise, self.betas, self.transl + (self.shift if shifted else 0)).joints.numpy()

    def expected_start(self, sigma: np.ndarray) -> float:
        """The expected unaligned start (mm) over the translation noise, exactly."""
        return float(expected_norm(self.joints(sigma) - self.truth, self.transl_std).mean() * 1000)

    def drawn_start(self, sigma: np.ndarray) -> tuple[float, float]:
        """The start (mm, unaligned and PA) of the drawn perturbations, translation included."""
        pred = self.joints(sigma, shifted=True)
        return float(joint_error_mm(pred, self.truth, aligned=False).mean()), float(joint_error_mm(pred, self.truth).mean())


def scale_for_start(disp: Displacements, spread: np.ndarray, target: float = PAPER_START_MM, steps: int = 40) -> float:
    """c with expected start (c · spread) = `target` mm, by bisection (the start grows with c)."""
    lo, hi = 0.0, 8.0
    if disp.expected_start(hi * spread) < target:
        raise ValueError(f"no scale up to {hi} reaches a start of {target} mm")
    for _ in range(steps):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if disp.expected_start(mid * spread) < target else (lo, mid)
    return (lo + hi) / 2


@refuses
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m bench.studies.perturb_fit",
        description=__doc__.splitlines()[0],
        formatter_class=HelpFormatter,
        parents=[shared_parser("out")],
    )
    ap.add_argument("--data", default="quick", choices=sorted(CONTACTPOSE_PROFILES), help="the world size whose grasps to use")
    ap.add_argument("--draws", type=positive_int, default=200, help="rotation + pose draws per test grasp")
    args = parse_with_plugins(ap, argv, writes="--out")
    folder = generate_contactpose(CONTACTPOSE_PROFILES[args.data], world=get_world("v1"))  # the grasps; every variant has the same
    spread = grasp_spread(folder)
    disp = Displacements(folder, PerturbConfig(), args.draws, seed=0)
    c = scale_for_start(disp, spread)
    rules = {"v1: 0.5 per coefficient": np.full(NCOMPS, 0.5), f"fitted: {c:.4f} x grasp spread": c * spread}
    rules["v2 (the default world)"] = np.broadcast_to(np.asarray(get_world("v2").pca_std, dtype=np.float64), (NCOMPS,))
    rows = []
    for name, sigma in rules.items():
        unaligned, pa = disp.drawn_start(sigma)
        rows.append(
            {"rule": name, "expected_start_mm": disp.expected_start(sigma), "drawn_start_mm": unaligned, "drawn_start_pa_mm": pa}
            | {"rms_pose_noise_rad": float(np.sqrt((sigma**2).sum())), "paper_start_mm": PAPER_START_MM, "samples": len(disp.truth)}
        )
    out = Path(args.out) / "world"
    write_study(pd.DataFrame(rows), out / "perturb_fit.csv", "python -m bench.studies.perturb_fit", argv)
    spectrum = pd.DataFrame(
        {"component": np.arange(1, NCOMPS + 1), "grasp_std_rad": spread, "v2_noise_std": c * spread, "v1_noise_std": 0.5}
        | {"noise_over_spread_v1": np.where(spread > 1e-6, 0.5 / np.maximum(spread, 1e-6), np.inf)}
        | {"mano_std": "not public (needs MANO_RIGHT.pkl hands_coeffs)"}
    )
    write_study(spectrum, out / "grasp_spectrum.csv", "python -m bench.studies.perturb_fit", argv, digits=4)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
