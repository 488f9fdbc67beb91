"""Generating grasp folders: grasp requests -> labelled grasps on all cores -> one folder.

A request is (participant, intent, object, repeat); each participant has one hand shape. Requests
are grouped by (object, participant) into shards that workers label in parallel (progress bar per
grasp); each finished shard is written atomically next to the target folder, so an interrupted
generation resumes with the shards it has, and the final folder is assembled in request order
(participant order: the first 80 % train) and written atomically. The folder name is a hash of
everything that generated it, so a second run with the same config loads instead of regenerating.
"""

from __future__ import annotations

import functools
import hashlib
import io
import json
import os
import shutil
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from s2contact.hand.synthetic import PCA_FILE, SyntheticHand
from s2contact.io import generation_lock, write_bytes_atomic
from s2contact.objects import load_object
from s2contact.sdf import signed_distance

from ..seeding import seed_for
from . import labels
from .grasp import INTENTS, GraspConfig, GraspStats, GraspSynthesizer
from .grasp_folder import GraspFolder, GraspRecords, write_grasp_folder

GENERATOR_VERSION = 2  # bump when generation changes what it writes
CACHE_ENV = "S2CONTACT_CACHE"
TRAIN_FRACTION = 0.8


def cache_root() -> Path:
    """Where generated worlds live: ``$S2CONTACT_CACHE``, default ``~/.cache/s2contact-bench``."""
    return Path(os.environ.get(CACHE_ENV) or Path.home() / ".cache" / "s2contact-bench")


def participant_betas(participant: int, seed: int) -> np.ndarray:
    """Hand shape (10,) of a participant: standard normal, fixed by (seed, participant)."""
    return np.random.default_rng(seed_for("participant", seed, participant)).standard_normal(10).astype(np.float32)


def grasp_requests(participants: int, objects: list[str], grasps: int | None = None) -> list[dict[str, object]]:
    """Grasps to make, in participant order: one per (participant, intent, object), or `grasps`
    in all spread over those combinations (the first ones get one more)."""
    combos = [(p, i, o) for p in range(1, participants + 1) for i in INTENTS for o in objects]
    total = grasps or len(combos)
    per = np.full(len(combos), total // len(combos))
    per[: total % len(combos)] += 1
    return [{"participant": p, "intent": i, "object": o, "repeat": r} for (p, i, o), n in zip(combos, per) for r in range(n)]


@functools.lru_cache(maxsize=2)
def _synthesizer(name: str, cfg: GraspConfig) -> GraspSynthesizer:
    return GraspSynthesizer(load_object(name), cfg)


@functools.lru_cache(maxsize=1)
def pca_hand() -> SyntheticHand:
    """The synthetic hand in its 15-component pose space (one per process)."""
    return SyntheticHand(ncomps=15)


def label_grasps(task: tuple[str, int, list[dict[str, object]], int, GraspConfig]) -> tuple[dict[str, np.ndarray], GraspStats]:
    """One shard: the grasps of one (object, participant), projected onto the 15-component pose
    space, re-checked against the penetration bound, labelled."""
    name, participant, requests, seed, cfg = task
    torch.set_num_threads(1)
    syn, hand = _synthesizer(name, cfg), pca_hand()
    betas = participant_betas(participant, seed)
    rows: dict[str, list[np.ndarray]] = {
        k: [] for k in ("hand_params", "hand_verts", "hand_joints", "hand_contact", "obj_contact", "index")
    }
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


def config_key(name: str, payload: dict[str, object]) -> str:
    pca = hashlib.sha1(PCA_FILE.read_bytes()).hexdigest()[:8] if PCA_FILE.is_file() else "none"
    text = json.dumps({**payload, "generator": GENERATOR_VERSION, "pca": pca}, sort_keys=True, default=str)
    return f"{name}-{hashlib.sha1(text.encode()).hexdigest()[:12]}"


def generate_grasp_folder(
    folder: Path,
    requests: list[dict[str, object]],
    objects: list[str],
    seed: int,
    cfg: GraspConfig,
    payload: dict[str, object],
    workers: int | None = None,
) -> GraspFolder:
    """Label `requests` on `objects` (procedural names or mesh paths) into the grasp folder `folder`
    (one process at a time: the others wait and load it)."""
    if (folder / "index.json").is_file():
        return GraspFolder(folder)
    with generation_lock(folder):
        if (folder / "index.json").is_file():
            return GraspFolder(folder)
        return _generate(folder, requests, objects, seed, cfg, payload, workers)


def _generate(
    folder: Path,
    requests: list[dict[str, object]],
    objects: list[str],
    seed: int,
    cfg: GraspConfig,
    payload: dict[str, object],
    workers: int | None,
) -> GraspFolder:
    groups: dict[tuple[str, int], list[int]] = {}
    for i, r in enumerate(requests):
        groups.setdefault((str(r["object"]), int(r["participant"])), []).append(i)
    shard_dir = folder.with_name(folder.name + ".shards")
    shard_dir.mkdir(parents=True, exist_ok=True)
    shard = lambda o, p: shard_dir / f"{Path(o).stem}-{p}.npz"  # noqa: E731
    todo = [(key, ids) for key, ids in sorted(groups.items()) if not shard(*key).is_file()]
    tasks = [(o, p, [requests[i] for i in ids], seed, cfg) for (o, p), ids in todo]
    workers = min(workers or os.cpu_count() or 1, max(len(tasks), 1))
    done = len(requests) - sum(len(ids) for _, ids in todo)
    with tqdm(total=len(requests), initial=done, desc="synthesising grasps", unit="grasp") as bar:
        with ProcessPoolExecutor(workers) if workers > 1 else _Serial() as pool:
            for ((o, p), ids), (arrays, stats) in zip(todo, pool.map(label_grasps, tasks)):
                buf = io.BytesIO()
                request = np.asarray(ids, dtype=np.int64)[arrays.pop("index").astype(np.int64)]
                np.savez(buf, **arrays, request=request, stats=np.frombuffer(json.dumps(asdict(stats)).encode(), dtype=np.uint8))
                write_bytes_atomic(shard(o, p), buf.getvalue())
                bar.update(len(ids))
    return _assemble(folder, shard_dir, requests, objects, payload)


class _Serial:
    """`ProcessPoolExecutor`'s `map` in this process (one worker: no pickling, easy to profile)."""

    def __enter__(self) -> _Serial:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    map = staticmethod(map)


def _assemble(
    folder: Path, shard_dir: Path, requests: list[dict[str, object]], objects: list[str], payload: dict[str, object]
) -> GraspFolder:
    """Join the shards into one grasp folder, grasps in request (participant) order."""
    rows: dict[int, dict[str, np.ndarray]] = {}
    stats = GraspStats()
    for path in sorted(shard_dir.glob("*.npz")):
        with np.load(path, allow_pickle=False) as z:
            stats.merge(GraspStats(**json.loads(z["stats"].tobytes())))
            n = len(z["request"])
            contact = z["obj_contact"].reshape(n, -1)
            for row, req in enumerate(z["request"]):
                rows[int(req)] = {k: z[k][row] for k in ("hand_params", "hand_verts", "hand_joints", "hand_contact")} | {
                    "obj_contact": contact[row]
                }
    order = sorted(rows)
    meta = [
        {"participant": requests[i]["participant"], "intent": requests[i]["intent"], "object": load_object_name(str(requests[i]["object"]))}
        for i in order
    ]
    pick = lambda key: np.stack([rows[i][key] for i in order])  # noqa: E731
    records = GraspRecords(
        meta, pick("hand_params"), pick("hand_verts"), pick("hand_joints"), pick("hand_contact"), [rows[i]["obj_contact"] for i in order]
    )
    n_train = int(TRAIN_FRACTION * len(order))
    splits = {"train": list(range(n_train)), "test": list(range(n_train, len(order)))}
    meshes = {o.name: o for o in map(load_object, objects)}
    hand = {"model": "synthetic", "ncomps": 15, "flat_hand_mean": False}
    write_grasp_folder(folder, records, meshes, splits, hand, stats.summary() | {"failures": stats.failed}, payload)
    shutil.rmtree(shard_dir)
    return GraspFolder(folder)


def load_object_name(source: str) -> str:
    """The object name a source (procedural name or mesh path) gets in a grasp folder."""
    return source if not Path(source).suffix else Path(source).stem
