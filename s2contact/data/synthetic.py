"""The embedded ContactPose-like world: grasps of the synthetic hand on the procedural objects.

`synth_contactpose` mirrors ContactPose (participants × intents × objects, one hand shape per
participant, grasps split by participant order: the first 80 % train) and
`synth_perturbed_contactpose` applies the Perturbed ContactPose protocol to it. Both come from one
grasp folder (`s2contact.data.grasp_folder`) generated on all cores with a progress bar, in shards
keyed by the generating config under the cache (``$S2CONTACT_CACHE``, default
``~/.cache/s2contact-bench``): a second run loads instead of regenerating and an interrupted one
keeps its finished shards.
"""
from __future__ import annotations

import functools
import hashlib
import io
import json
import os
import shutil
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from s2contact.hand.synthetic import PCA_FILE, SyntheticHand
from s2contact.io import write_bytes_atomic
from s2contact.objects import list_objects, make_object
from s2contact.sdf import signed_distance

from . import labels
from .grasp import INTENTS, GraspConfig, GraspStats, GraspSynthesizer, seed_for
from .grasp_folder import GraspDataset, GraspFolder, GraspRecords, PerturbedGraspDataset, write_grasp_folder
from .perturb import PerturbConfig
from .registry import SampleDataset, register_dataset

GENERATOR_VERSION = 1  # bump when generation changes what it writes
CACHE_ENV = "S2CONTACT_CACHE"
TRAIN_FRACTION = 0.8


def cache_root() -> Path:
    return Path(os.environ.get(CACHE_ENV) or Path.home() / ".cache" / "s2contact-bench")


@dataclass(frozen=True)
class ContactPoseProfile:
    """World size: `participants` × intents × `objects`, `grasps` in all (None: one per
    combination; more cycle over the combinations), and the perturbation counts."""

    participants: int
    objects: tuple[str, ...] = tuple(list_objects("contactpose"))
    grasps: int | None = None
    perturb: PerturbConfig = field(default_factory=PerturbConfig)


CONTACTPOSE_PROFILES = {
    "smoke": ContactPoseProfile(participants=2, objects=("mug", "apple"), perturb=PerturbConfig(per_train=2, per_test=1)),
    "quick": ContactPoseProfile(participants=8, perturb=PerturbConfig(per_train=4, per_test=2)),
    # ContactPose's 1,768 grasps: 1,414 train x 16 = 22,624 and 354 test x 4 = 1,416 perturbed
    "paper": ContactPoseProfile(participants=50, grasps=1768),
}


def participant_betas(participant: int, seed: int) -> np.ndarray:
    """Hand shape (10,) of a participant: standard normal, fixed by (seed, participant)."""
    return np.random.default_rng(seed_for("participant", seed, participant)).standard_normal(10).astype(np.float32)


def _requests(profile: ContactPoseProfile) -> list[dict[str, object]]:
    """Grasps to make, in participant order: (participant, intent, object, repeat)."""
    combos = [(p, i, o) for p in range(1, profile.participants + 1) for i in INTENTS for o in profile.objects]
    total = profile.grasps or len(combos)
    per = np.full(len(combos), total // len(combos))
    per[: total % len(combos)] += 1
    out = [
        {"participant": p, "intent": i, "object": o, "repeat": r}
        for (p, i, o), n in zip(combos, per) for r in range(n)
    ]
    return out


@functools.lru_cache(maxsize=2)
def _synthesizer(name: str, cfg: GraspConfig) -> GraspSynthesizer:
    return GraspSynthesizer(make_object(name), cfg)


@functools.lru_cache(maxsize=1)
def _pca_hand() -> SyntheticHand:
    return SyntheticHand(ncomps=15)


def label_grasps(task: tuple[str, int, list[dict[str, object]], int, GraspConfig]) -> tuple[dict[str, np.ndarray], GraspStats]:
    """One shard: the grasps of one (object, participant), projected onto the 15-component pose
    space, re-checked against the penetration bound, labelled."""
    name, participant, requests, seed, cfg = task
    torch.set_num_threads(1)
    syn, hand = _synthesizer(name, cfg), _pca_hand()
    betas = participant_betas(participant, seed)
    rows: dict[str, list[np.ndarray]] = {k: [] for k in ("hand_params", "hand_verts", "hand_joints", "hand_contact", "obj_contact", "index")}
    stats = GraspStats()
    for k, req in enumerate(requests):
        grasps, st = syn.sample(4, betas, str(req["intent"]), seed_for(seed, name, participant, req["intent"], req["repeat"]))
        st.failed = []
        for grasp in grasps:  # the first grasp that stays within the bound in the PCA space
            pose15 = (grasp.pose - hand.pose_mean.numpy()) @ hand.components.numpy().T
            t = lambda a: torch.as_tensor(np.asarray(a, dtype=np.float32))[None]  # noqa: E731
            with torch.no_grad():
                out = hand(t(grasp.global_orient), t(pose15), t(betas), t(grasp.transl))
            verts, joints = out.vertices[0].numpy(), out.joints[0].numpy()
            penetration = max(0.0, float(-signed_distance(verts, syn.obj.mesh).min()))
            if penetration <= cfg.max_penetration:
                break
        else:
            st.failed.append(f"{name}/participant {participant}/{req['intent']}/{req['repeat']}")
            stats.merge(st)
            continue
        obj_contact = labels.object_contact(syn.obj.mesh.vertices, verts, hand.faces.numpy())
        st.penetration = [penetration]
        st.contact_area = [labels.contact_area(syn.obj.mesh, obj_contact > 0.5)]
        stats.merge(st)
        rows["hand_params"].append(np.concatenate([grasp.global_orient, pose15, betas, grasp.transl]).astype(np.float32))
        rows["hand_verts"].append(verts)
        rows["hand_joints"].append(joints)
        rows["hand_contact"].append(labels.hand_contact(verts, syn.surface))
        rows["obj_contact"].append(obj_contact)
        rows["index"].append(np.array(k))
    return {k: np.stack(v) if v else np.zeros((0,)) for k, v in rows.items() if k != "obj_contact"} | {
        "obj_contact": np.concatenate(rows["obj_contact"]) if rows["obj_contact"] else np.zeros(0, np.float32)
    }, stats


def _config_key(name: str, payload: dict[str, object]) -> str:
    pca = hashlib.sha1(PCA_FILE.read_bytes()).hexdigest()[:8] if PCA_FILE.is_file() else "none"
    text = json.dumps({**payload, "generator": GENERATOR_VERSION, "pca": pca}, sort_keys=True, default=str)
    return f"{name}-{hashlib.sha1(text.encode()).hexdigest()[:12]}"


def generate_contactpose(
    profile: ContactPoseProfile, seed: int = 0, cfg: GraspConfig = GraspConfig(), workers: int | None = None,
    root: Path | None = None,
) -> GraspFolder:
    """The ContactPose-like grasp folder for `profile`, generated (or loaded from the cache)."""
    payload = {"profile": asdict(profile), "seed": seed, "grasp": asdict(cfg)}
    folder = (root or cache_root()) / _config_key("contactpose", payload)
    if (folder / "index.json").is_file():
        return GraspFolder(folder)
    requests = _requests(profile)
    groups: dict[tuple[str, int], list[int]] = {}
    for i, r in enumerate(requests):
        groups.setdefault((str(r["object"]), int(r["participant"])), []).append(i)
    shard_dir = folder.with_name(folder.name + ".shards")
    shard_dir.mkdir(parents=True, exist_ok=True)
    todo = [(key, ids) for key, ids in sorted(groups.items()) if not (shard_dir / f"{key[0]}-{key[1]}.npz").is_file()]
    tasks = [(o, p, [requests[i] for i in ids], seed, cfg) for (o, p), ids in todo]
    workers = workers or os.cpu_count() or 1
    bar = tqdm(total=len(requests), initial=len(requests) - sum(len(ids) for _, ids in todo), desc="synthesising grasps", unit="grasp")
    with ProcessPoolExecutor(workers) if workers > 1 else _Serial() as pool:
        for ((o, p), ids), (arrays, stats) in zip(todo, pool.map(label_grasps, tasks)):
            buf = io.BytesIO()
            request = np.asarray(ids, dtype=np.int64)[arrays.pop("index").astype(np.int64)]
            np.savez(buf, **arrays, request=request, stats=np.frombuffer(json.dumps(asdict(stats)).encode(), dtype=np.uint8))
            write_bytes_atomic(shard_dir / f"{o}-{p}.npz", buf.getvalue())
            bar.update(len(ids))
    bar.close()
    return _assemble(folder, shard_dir, requests, profile, payload)


class _Serial:
    """`ProcessPoolExecutor`'s `map` in this process (one worker: no pickling, easy to profile)."""

    def __enter__(self) -> _Serial:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    map = staticmethod(map)


def _assemble(folder: Path, shard_dir: Path, requests: list[dict[str, object]], profile: ContactPoseProfile, payload: dict[str, object]) -> GraspFolder:
    """Join the shards into one grasp folder, grasps in request (participant) order."""
    rows: dict[int, dict[str, np.ndarray]] = {}
    stats = GraspStats()
    for path in sorted(shard_dir.glob("*.npz")):
        with np.load(path, allow_pickle=False) as z:
            stats.merge(GraspStats(**json.loads(z["stats"].tobytes())))
            n = len(z["request"])
            contact = z["obj_contact"].reshape(n, -1)
            for row, req in enumerate(z["request"]):
                rows[int(req)] = {k: z[k][row] for k in ("hand_params", "hand_verts", "hand_joints", "hand_contact")} | {"obj_contact": contact[row]}
    order = sorted(rows)
    meta = [{k: requests[i][k] for k in ("participant", "intent", "object")} for i in order]
    pick = lambda key: np.stack([rows[i][key] for i in order])  # noqa: E731
    records = GraspRecords(meta, pick("hand_params"), pick("hand_verts"), pick("hand_joints"), pick("hand_contact"), [rows[i]["obj_contact"] for i in order])
    n_train = int(TRAIN_FRACTION * len(order))
    splits = {"train": list(range(n_train)), "test": list(range(n_train, len(order)))}
    objects = {n: make_object_cached(n) for n in profile.objects}
    hand = {"model": "synthetic", "ncomps": 15, "flat_hand_mean": False}
    write_grasp_folder(folder, records, objects, splits, hand, stats.summary() | {"failures": stats.failed}, payload)
    shutil.rmtree(shard_dir)
    return GraspFolder(folder)


make_object_cached = functools.lru_cache(maxsize=None)(make_object)


def _profile(profile: str) -> ContactPoseProfile:
    return CONTACTPOSE_PROFILES[profile]


@register_dataset("synth_contactpose", splits=("train", "test"), kind="synthetic", summary="ContactPose-like grasps of the synthetic hand, split by participant")
def _build_contactpose(split: str, profile: str, root: Path | None, seed: int = 0, workers: int | None = None) -> SampleDataset:
    ds = GraspDataset(generate_contactpose(_profile(profile), seed, workers=workers, root=root), split, "synth_contactpose")
    return ds


@register_dataset("synth_perturbed_contactpose", splits=("train", "test"), kind="synthetic", summary="Perturbed ContactPose protocol on synth_contactpose (16 / 4 perturbations per grasp at paper scale)")
def _build_perturbed(split: str, profile: str, root: Path | None, seed: int = 0, workers: int | None = None) -> SampleDataset:
    prof = _profile(profile)
    folder = generate_contactpose(prof, seed, workers=workers, root=root)
    return PerturbedGraspDataset(folder, split, prof.perturb, seed, "synth_perturbed_contactpose")
