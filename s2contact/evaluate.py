"""Evaluate a contact model the way the paper does: predict contact, refine the input hand with
DiffContact towards it, and measure the refined hand against the truth.

Hand errors are reported after Procrustes alignment (the paper's convention, `joint_mm`,
`mesh_mm`) and without (ContactOpt's, `*_unaligned_mm`); the same for the input hand before
refinement (`before_*`). The predicted contact itself is scored against the labels (bin accuracy,
precision/recall/F1 at contact >= 0.5) where the dataset has labels.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np
import torch
from tqdm import tqdm

from .contact import contact_to_class
from .data.batch import BatchConfig, make_batch
from .data.features import FeatureConfig
from .data.grasp import seed_for
from .data.registry import SampleDataset
from .data.sample import HandParams, Sample
from .hand import build_hand_model
from .hand.base import HandModel
from .metrics import contact_prf, joint_error_mm, mesh_error_mm
from .refine import RefineConfig, refine, target_from_logits


@dataclass(frozen=True)
class EvalConfig:
    """Batch size, the refinement settings and the network input at test time (ContactOpt turns
    the frame randomly at test time too)."""

    batch_size: int = 16
    refine: RefineConfig = field(default_factory=RefineConfig)
    obj_points: int = 2048
    random_rotation: bool = True


@functools.lru_cache(maxsize=4)
def hand_model_for(model: str, ncomps: int | None, flat_hand_mean: bool) -> HandModel:
    """The hand model that rebuilds a dataset's parameters (cached: MANO loads a file)."""
    return build_hand_model(model, ncomps=ncomps, flat_hand_mean=flat_hand_mean)


def _input_params(s: Sample) -> HandParams:
    params = s.init_hand_params or s.hand_params
    if params is None:
        raise ValueError(f"sample {s.meta.get('id')!r} has no hand parameters to refine")
    return params


def _stack(params: list[HandParams], device: torch.device) -> list[torch.Tensor]:
    return [torch.as_tensor(np.stack([getattr(p, k) for p in params]), device=device) for k in ("global_orient", "pose", "betas", "transl")]


@torch.no_grad()
def evaluate(model: torch.nn.Module, dataset: SampleDataset, cfg: EvalConfig, device: torch.device, seed: int = 0) -> dict[str, float]:
    """Mean metrics of `model` + refinement over `dataset` (deterministic in `seed`)."""
    model.eval().to(device)
    g = torch.Generator().manual_seed(seed_for("eval", seed))
    batch_cfg = BatchConfig(cfg.obj_points, FeatureConfig(random_rotation=cfg.random_rotation, object_jitter=0.0))
    rows: dict[str, list[np.ndarray]] = {}
    add = lambda k, v: rows.setdefault(k, []).append(np.atleast_1d(np.asarray(v, dtype=np.float64)))  # noqa: E731
    starts = range(0, len(dataset), cfg.batch_size)
    for start in tqdm(starts, desc=f"evaluating {dataset.name} {dataset.split}", leave=False):
        samples = [dataset[i] for i in range(start, min(start + cfg.batch_size, len(dataset)))]
        params = [_input_params(s) for s in samples]
        kinds = {(p.model, p.ncomps, p.flat_hand_mean) for p in params}
        if len(kinds) != 1:
            raise ValueError(f"{dataset!r}: one batch mixes hand models {sorted(kinds)}")
        hand = hand_model_for(*kinds.pop()).to(device)
        batch = make_batch(samples, batch_cfg, g).to(device)
        logits = model(batch.pos, batch.feat)
        target_hand, target_obj = target_from_logits(logits[:, :778]), target_from_logits(logits[:, 778:])
        result = refine(hand, *_stack(params, device), batch.obj_points, batch.obj_normals, target_hand, target_obj, cfg.refine, g)
        if all(s.hand_joints is not None for s in samples):
            gt_j = np.stack([s.hand_joints for s in samples])
            gt_v = np.stack([s.hand_verts for s in samples])
            in_j = np.stack([s.input_hand[1] for s in samples])
            in_v = np.stack([s.input_hand[0] for s in samples])
            out_j, out_v = result.joints.cpu().numpy(), result.vertices.cpu().numpy()
            for aligned, suffix in ((True, ""), (False, "_unaligned")):
                add(f"joint{suffix}_mm", joint_error_mm(out_j, gt_j, aligned))
                add(f"mesh{suffix}_mm", mesh_error_mm(out_v, gt_v, aligned))
                add(f"before_joint{suffix}_mm", joint_error_mm(in_j, gt_j, aligned))
                add(f"before_mesh{suffix}_mm", mesh_error_mm(in_v, gt_v, aligned))
        if batch.hand_contact is not None:
            pred = torch.cat([target_hand, target_obj], 1).cpu()
            true = torch.cat([batch.hand_contact, batch.obj_contact], 1).cpu()
            add("contact_bin_accuracy", (contact_to_class(pred) == contact_to_class(true)).double().mean(1).numpy())
            for p, t in zip(pred.numpy(), true.numpy()):
                precision, recall, f1 = contact_prf(p, t)
                add("contact_precision", precision)
                add("contact_recall", recall)
                add("contact_f1", f1)
        add("refine_loss", result.loss.cpu().numpy())
    return {k: float(np.concatenate(v).mean()) for k, v in rows.items()}
