"""Contact-driven hand pose refinement (ContactOpt's DiffContact), batched over samples and restarts.

Per sample and restart, zero-initialised offsets of the hand's global axis-angle (3), pose
coefficients (P) and translation (3, scaled by `transl_scale`) are fitted with Adam (amsgrad) so
that the hand's and the object's capsule contact match target contact maps, with a penetration
penalty; hand shape stays fixed, and so does the object unless `refine_object` (the image-based
setting, where the object pose is an estimate too: a rotation offset about the object points'
centroid and a translation offset, scaled like the hand's, join the variables). Each restart starts from the initial hand turned
about the wrist by intrinsic XYZ Euler angles ~ N(0, `restart_rot_deg`) (R_euler · R_init) and
shifted by N(0, `restart_transl`); per sample the restart with the lowest final loss is kept.
All B samples x R restarts run as one (B·R)-row program per iteration. See docs/reference.md,
"Contact-driven pose refinement (DiffContact)".

Speed, same maths: the shape blend is done once (`SkinnedHand.with_shape`), the two nearest-point
searches per iteration are exact searches that keep their trees (one per sample, shared by its
restarts) and answers from one iteration to the next (`s2contact.geometry.nearest`), the capsule
contact, penetration and hand normals are compiled passes with their gradients written out
(`s2contact.refine.kernels`), and torch's small ops run on one thread while those passes keep
torch's thread count (`serial_torch`). tests/test_refine.py checks the loss and its gradients
against the straightforward form.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from backbones import CONTACT_BINS
from s2contact.geometry.contact import REFINE_CAPSULE, Capsule, class_to_contact
from s2contact.geometry.nearest import NearestSearch, serial_torch
from s2contact.hand.base import HAND_VERTICES, HandOutput
from s2contact.hand.lbs import SkinnedHand, rodrigues
from s2contact.refine.kernels import capsule_cost, compiled_vertex_normals


@dataclass(frozen=True)
class RefineConfig:
    """DiffContact's settings on ContactPose (docs/reference.md); `IMAGE_REFINE` is the HO-3D setting."""

    iterations: int = 250
    restarts: int = 8
    lr: float = 0.01  # Adam(amsgrad=True)
    transl_scale: float = 0.3  # optimised translation offsets are scaled by this
    hand_weight: float = 2.0  # contact loss weight of the hand term (object term weight 1)
    penetration_weight: float = 600.0
    penetration_margin: float = 0.002  # m
    restart_rot_deg: float = 5.0  # std of the Euler angles turning the hand per restart
    restart_transl: float = 0.04  # m, std of the translation shift per restart
    perturb_first: bool = True  # restart 0 is perturbed too (ContactOpt)
    capsule: Capsule = REFINE_CAPSULE
    asym: float = 2.0  # missing contact costs 1 + asym times excess contact (ContactOpt's w_cont_asym)
    sharpen: float | None = None  # targets -> clamp(2·target − sharpen, 0, 1) (ContactOpt's sharpen_contact)
    pose_dims: int | None = None  # only the first N pose coefficients move (None: all; a study's option)
    refine_object: bool = False  # also fit the object's rigid pose (image-based estimates)
    obj_scale: float = 0.1  # the object's rotation and translation offsets are scaled by this

    def __post_init__(self) -> None:
        if self.iterations < 0 or self.restarts < 1:
            raise ValueError(f"RefineConfig needs iterations >= 0 and restarts >= 1, got {self.iterations}, {self.restarts}")
        if self.pose_dims is not None and self.pose_dims < 0:
            raise ValueError(f"RefineConfig needs pose_dims >= 0 or None, got {self.pose_dims}")
        if self.asym < 0 or (self.sharpen is not None and not 0 <= self.sharpen < 2):
            raise ValueError(f"RefineConfig needs asym >= 0 and sharpen in [0, 2) or None, got {self.asym}, {self.sharpen}")

    def targets(self, target: torch.Tensor) -> torch.Tensor:
        """The contact the refinement fits for `target` contact: sharpened when `sharpen` is set."""
        return target if self.sharpen is None else (2 * target - self.sharpen).clamp(0, 1)


# One restart (S2Contact's setting) starts from the estimate itself: perturbing the only restart
# would only add error (measured with ground-truth contact on synth_ho3d: 10.5 vs 12.9 mm joint error).
IMAGE_REFINE = RefineConfig(
    hand_weight=2.5, penetration_weight=320.0, restart_transl=0.02, restarts=1, perturb_first=False, refine_object=True
)
# ContactOpt's `fine` preset, which both public codes use to refine the captured ContactPose grasps
# towards their ground-truth contact: small steps, no hand term, sharpened targets, one restart at
# the capture itself (docs/research-faithful-world.md, section 1.2)
FINE_REFINE = RefineConfig(
    lr=0.003,
    hand_weight=0.0,
    asym=4.0,
    transl_scale=0.03,
    sharpen=0.3,
    restarts=1,
    perturb_first=False,
    restart_rot_deg=0.0,
    restart_transl=0.0,
)
REFINE_CONFIGS = {"contactpose": RefineConfig(), "image": IMAGE_REFINE, "fine": FINE_REFINE}


@dataclass
class RefineResult:
    """Refined hands (detached), per sample the kept restart's values."""

    global_orient: torch.Tensor  # (B, 3)
    pose: torch.Tensor  # (B, P)
    transl: torch.Tensor  # (B, 3)
    vertices: torch.Tensor  # (B, 778, 3)
    joints: torch.Tensor  # (B, 21, 3)
    loss: torch.Tensor  # (B,) final loss = contact_loss + penetration_loss
    contact_loss: torch.Tensor  # (B,)
    penetration_loss: torch.Tensor  # (B,)
    initial_loss: torch.Tensor  # (B,) loss at the kept restart's (perturbed) start
    restart_loss: torch.Tensor  # (B, R) final loss of every restart
    obj_transform: torch.Tensor  # (B, 4, 4) rigid motion of the object (identity unless refine_object)

    def move_object(self, b: int, points: torch.Tensor) -> torch.Tensor:
        """Points (V, 3) of sample `b`'s input object moved by its refined object motion."""
        T = self.obj_transform[b].to(points)
        return points @ T[:3, :3].T + T[:3, 3]


def target_from_logits(logits: torch.Tensor) -> torch.Tensor:
    """Network logits (B, N, 10) -> target contact (B, N): the argmax bin's centre."""
    if logits.dim() != 3 or logits.shape[-1] != CONTACT_BINS:
        raise ValueError(f"target_from_logits expects logits (B, N, {CONTACT_BINS}), got {tuple(logits.shape)}")
    return class_to_contact(logits.argmax(-1))


def restart_noise(batch: int, restarts: int, generator: torch.Generator | None = None) -> torch.Tensor:
    """Standard-normal restart noise (B, R, 6): Euler angles (3) then translation (3), unscaled.

    Drawn sample by sample, so refining samples one at a time in order with one generator draws
    the same noise as refining them together.
    """
    return torch.stack([torch.randn(restarts, 6, generator=generator) for _ in range(batch)])


def contact_cost(target: torch.Tensor, current: torch.Tensor, asym: float = 2.0) -> torch.Tensor:
    """Mean over the last axis of |d + asym·relu(d)|, d = target − current: missing contact costs
    1 + asym times as much (3x at ContactOpt's default)."""
    d = target - current
    return (d + asym * d.relu()).abs().mean(-1)


def refine_loss(
    hand_verts: torch.Tensor,
    hand_faces: torch.Tensor,
    obj_points: torch.Tensor,
    obj_normals: torch.Tensor,
    target_hand: torch.Tensor,
    target_obj: torch.Tensor,
    cfg: RefineConfig = RefineConfig(),
    searches: tuple[NearestSearch, NearestSearch] | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """(contact loss (B,), penetration loss (B,)) of hands (B, 778, 3) against objects (B, M, 3).

    Hand contact is the hand vertices' against the object points' capsules, object contact the
    object points' against the hand vertices' (normals from `hand_faces`); the penetration term
    is ``w · mean relu(−(v − o)·n_o − margin)`` with o the nearest object point of each vertex.
    `searches` (hand -> object, object -> hand) carry the nearest-point searches from one call to
    the next (an optimisation's iterations); fresh ones by default. Either way they are exact.
    """
    to_obj_search, to_hand_search = searches or (NearestSearch(), NearestSearch())
    hand_normals = compiled_vertex_normals(hand_verts, hand_faces)
    to_obj = to_obj_search(hand_verts, obj_points)  # one search for hand contact and penetration
    to_hand = to_hand_search(obj_points, hand_verts)
    hand_cost, depth = capsule_cost(hand_verts, obj_points, obj_normals, to_obj, target_hand, cfg.capsule, cfg.penetration_margin, cfg.asym)
    obj_cost, _ = capsule_cost(obj_points, hand_verts, hand_normals, to_hand, target_obj, cfg.capsule, asym=cfg.asym)
    return obj_cost + cfg.hand_weight * hand_cost, cfg.penetration_weight * depth


def refine_searches(restarts: int) -> tuple[NearestSearch, NearestSearch]:
    """`refine_loss`'s searches (hand -> object, object -> hand) for rows that are `restarts`
    restarts per sample: one tree per sample, from its first restart, and leaves of 32 object points
    for the hand's queries (1.4x faster there than 8, measured; no faster for the object's queries)."""
    return NearestSearch(leaf=32, query_leaf=32, share=restarts), NearestSearch(share=restarts)


def _perturb(
    global_orient: torch.Tensor, transl: torch.Tensor, noise: torch.Tensor, cfg: RefineConfig
) -> tuple[torch.Tensor, torch.Tensor]:
    """Restart starts, orientation and translation (B·R, 3) each; constants, so SciPy composes them."""
    B, R, _ = noise.shape
    if not cfg.perturb_first:
        noise = torch.cat([torch.zeros_like(noise[:, :1]), noise[:, 1:]], 1)
    euler = noise[..., :3].reshape(-1, 3).double().cpu().numpy() * math.radians(cfg.restart_rot_deg)
    orient = global_orient.detach().double().cpu().numpy().repeat(R, 0)
    turned = (Rotation.from_euler("XYZ", euler) * Rotation.from_rotvec(orient)).as_rotvec()
    orient_r = torch.as_tensor(np.ascontiguousarray(turned)).to(global_orient)
    transl_r = transl.detach().repeat_interleave(R, 0) + cfg.restart_transl * noise[..., 3:].reshape(-1, 3).to(transl)
    return orient_r, transl_r


def _check_shapes(specs: dict[str, tuple[torch.Tensor, tuple[int | str, ...]]]) -> None:
    """Raise naming the argument unless every tensor has its shape; letters are sizes bound by
    their first use (e.g. B by global_orient)."""
    sizes: dict[str, tuple[int, str]] = {}
    for name, (value, spec) in specs.items():
        ok = value.dim() == len(spec)
        for dim, want in zip(value.shape, spec) if ok else ():
            if isinstance(want, str):
                sizes.setdefault(want, (dim, name))
                ok = ok and dim == sizes[want][0] and dim > 0
            else:
                ok = ok and dim == want
        if not ok:
            bound = ", ".join(f"{k}={v} from {src}" for k, (v, src) in sizes.items() if k in spec and src != name)
            shape = "(" + ", ".join(map(str, spec)) + ")"
            bound = f" ({bound})" if bound else ""
            raise ValueError(f"refine: {name} must have shape {shape}{bound}, got {tuple(value.shape)}")


def refine(
    hand: SkinnedHand,
    global_orient: torch.Tensor,
    pose: torch.Tensor,
    betas: torch.Tensor,
    transl: torch.Tensor,
    obj_points: torch.Tensor,
    obj_normals: torch.Tensor,
    target_hand: torch.Tensor,
    target_obj: torch.Tensor,
    cfg: RefineConfig = RefineConfig(),
    generator: torch.Generator | None = None,
    hand_faces: torch.Tensor | None = None,
    noise: torch.Tensor | None = None,
) -> RefineResult:
    """Refine initial hands (global_orient (B, 3), pose (B, P), betas (B, 10), transl (B, 3)) towards
    target contact `target_hand` (B, 778) and `target_obj` (B, M) on the object points (B, M, 3)
    with unit normals (B, M, 3).

    `noise` (B, R, 6) is the restarts' standard-normal noise (default `restart_noise(B, R,
    generator)`, a CPU generator; restart 0's is ignored unless `cfg.perturb_first`): sample b's
    result depends only on its own inputs and `noise[b]`. `hand_faces` (default
    `hand.closed_faces`) give the hand normals. Runs with gradients even when called under
    `no_grad` or `inference_mode`; returns detached tensors on the inputs' device.
    """
    R, P = cfg.restarts, hand.pose_width
    _check_shapes({"global_orient": (global_orient, ("B", 3))})
    if noise is None:
        noise = restart_noise(global_orient.shape[0], R, generator).to(global_orient.device)
    _check_shapes(
        {
            "global_orient": (global_orient, ("B", 3)),
            "pose": (pose, ("B", P)),
            "betas": (betas, ("B", 10)),
            "transl": (transl, ("B", 3)),
            "obj_points": (obj_points, ("B", "M", 3)),
            "obj_normals": (obj_normals, ("B", "M", 3)),
            "target_hand": (target_hand, ("B", HAND_VERTICES)),
            "target_obj": (target_obj, ("B", "M")),
            "noise": (noise, ("B", R, 6)),
        }
    )
    B = global_orient.shape[0]
    faces = hand.closed_faces if hand_faces is None else hand_faces
    with torch.inference_mode(False), torch.enable_grad(), serial_torch():  # new tensors: inference-mode inputs cannot enter autograd
        rows = lambda x: x.detach().repeat_interleave(R, 0)  # noqa: E731  (B, ...) -> (B·R, ...)
        orient0, transl0 = _perturb(global_orient, transl, noise, cfg)
        pose0 = rows(pose)
        pts, nrm, t_hand, t_obj = rows(obj_points), rows(obj_normals), rows(cfg.targets(target_hand)), rows(cfg.targets(target_obj))
        d_orient = torch.zeros_like(orient0, requires_grad=True)
        d_pose = torch.zeros_like(pose0[:, : cfg.pose_dims], requires_grad=True)
        fixed = pose0[:, d_pose.shape[1] :]  # coefficients beyond pose_dims keep their start
        posed = lambda: torch.cat([pose0[:, : d_pose.shape[1]] + d_pose, fixed], 1)  # noqa: E731
        d_transl = torch.zeros_like(transl0, requires_grad=True)
        d_obj = torch.zeros(B * R, 6, dtype=pts.dtype, device=pts.device, requires_grad=cfg.refine_object)
        centre = pts.mean(1, keepdim=True)
        variables = [d_orient, d_pose, d_transl] + ([d_obj] if cfg.refine_object else [])
        optimizer = torch.optim.Adam(variables, lr=cfg.lr, amsgrad=True)
        shaped = hand.with_shape(betas.detach().clone())  # betas stay fixed: the shape blend once
        searches = refine_searches(R)

        def obj_motion() -> torch.Tensor:
            """(B·R, 4, 4): x -> (x − c) Rᵀ + c + t for the current object offsets."""
            rot = rodrigues(cfg.obj_scale * d_obj[:, :3])
            shift = centre[:, 0] - (rot @ centre[:, 0, :, None])[..., 0] + cfg.obj_scale * d_obj[:, 3:]
            bottom = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=pts.dtype, device=pts.device).expand(B * R, 1, 4)
            return torch.cat([torch.cat([rot, shift[..., None]], 2), bottom], 1)

        def evaluate() -> tuple[torch.Tensor, torch.Tensor, HandOutput, torch.Tensor]:
            out = shaped(orient0 + d_orient, posed(), transl0 + cfg.transl_scale * d_transl)
            if cfg.refine_object:
                T = obj_motion()
                moved, turned = pts @ T[:, :3, :3].transpose(1, 2) + T[:, None, :3, 3], nrm @ T[:, :3, :3].transpose(1, 2)
            else:  # the object stays put: its motion is the identity, exactly
                T, moved, turned = torch.eye(4, dtype=pts.dtype, device=pts.device).expand(B * R, 4, 4), pts, nrm
            contact, pen = refine_loss(out.vertices, faces, moved, turned, t_hand, t_obj, cfg, searches)
            return contact, pen, out, T

        initial = None
        for _ in range(cfg.iterations):
            contact, pen, _, _ = evaluate()
            loss = contact + pen
            initial = loss.detach() if initial is None else initial
            optimizer.zero_grad(set_to_none=True)
            loss.sum().backward()  # rows are independent: each gets exactly its own gradient
            optimizer.step()
        with torch.no_grad():
            contact, pen, out, T = evaluate()
            final = (contact + pen).view(B, R)
            best = final.argmin(1)
            pick = lambda x: x.view(B, R, *x.shape[1:])[torch.arange(B, device=best.device), best]  # noqa: E731
            return RefineResult(
                global_orient=pick(orient0 + d_orient),
                pose=pick(posed()),
                transl=pick(transl0 + cfg.transl_scale * d_transl),
                vertices=pick(out.vertices),
                joints=pick(out.joints),
                loss=pick(final.view(-1)),
                contact_loss=pick(contact),
                penetration_loss=pick(pen),
                initial_loss=pick(final.view(-1) if initial is None else initial),
                restart_loss=final,
                obj_transform=pick(T),
            )
