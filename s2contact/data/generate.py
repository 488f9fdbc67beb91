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
import logging
import os
import shutil
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from s2contact.data import labels
from s2contact.data.grasp import INTENTS, GraspConfig, GraspStats, GraspSynthesizer
from s2contact.data.grasp_folder import GraspFolder, GraspRecords, write_grasp_folder
from s2contact.geometry.objects import load_object
from s2contact.geometry.sdf import signed_distance
from s2contact.hand.synthetic import PCA_FILE, SyntheticHand
from s2contact.util.cli import folder_path, writable_dir
from s2contact.util.io import generation_lock, may_generate, remove_stale_temporaries, write_bytes_atomic
from s2contact.util.logs import progress
from s2contact.util.runtime import torch_threads
from s2contact.util.seeding import seed_for

log = logging.getLogger(__name__)

GENERATOR_VERSION = 2  # bump when generation changes what it writes
CACHE_ENV = "S2CONTACT_CACHE"
TRAIN_FRACTION = 0.8


def cache_root() -> Path:
    """Where generated worlds live: ``$S2CONTACT_CACHE``, default ``~/.cache/s2contact-bench``; a
    value naming a file (or a path under one) raises ValueError naming the variable."""
    value = os.environ.get(CACHE_ENV, "").strip()
    if not value:
        return Path.home() / ".cache" / "s2contact-bench"
    return writable_dir(folder_path(Path(value), f"${CACHE_ENV}="), f"${CACHE_ENV}")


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


LabelTask = tuple[str, int, list[dict[str, object]], int, GraspConfig, labels.ThermalConfig]


def label_grasps(task: LabelTask) -> tuple[dict[str, np.ndarray], GraspStats]:
    """One shard (object, participant, requests, seed, grasp config, label model): the grasps of one
    (object, participant), projected onto the 15-component pose space, re-checked against the
    penetration bound, labelled."""
    with torch_threads(1):  # one per worker; restored when the serial path runs in the caller's process
        return _label_grasps(*task)


def _label_grasps(
    name: str, participant: int, requests: list[dict[str, object]], seed: int, cfg: GraspConfig, thermal: labels.ThermalConfig
) -> tuple[dict[str, np.ndarray], GraspStats]:
    syn, hand = _synthesizer(name, cfg), pca_hand()
    betas = participant_betas(participant, seed)
    rows: dict[str, list[np.ndarray]] = {
        k: [] for k in ("hand_params", "hand_verts", "hand_joints", "hand_contact", "obj_contact", "index")
    }
    stats = GraspStats()
    for k, req in enumerate(requests):
        # the object's name, not its path (a mesh's path may be a temporary folder): reproducible seeds
        key = (seed, load_object_name(name), participant, req["intent"], req["repeat"])
        grasps, st = syn.sample(4, betas, str(req["intent"]), seed_for(*key))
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
            st.failed.append(f"{load_object_name(name)}/participant {participant}/{req['intent']}/{req['repeat']}")
            stats.merge(st)
            continue
        reading = np.random.default_rng(seed_for("thermal reading", *key))
        obj_contact = labels.object_contact(syn.obj.mesh.vertices, verts, hand.faces.numpy(), thermal, reading)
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
    force: bool = False,
    thermal: labels.ThermalConfig = labels.ThermalConfig(),
) -> GraspFolder:
    """Label `requests` on `objects` (procedural names or mesh paths) into the grasp folder `folder`
    (one process at a time: the others wait and load it), object contact by `thermal` (which
    `payload` must describe, as a world variant's does: the payload is what a folder is reused by).

    An existing grasp folder is reused only when it was generated with the same `payload` (its
    recorded config); another config raises naming both, unless `force` regenerates it. A folder
    that exists, is not empty and is not a grasp folder is never touched. Shards of an interrupted
    run are resumed only by the same request (they are keyed by a hash of its content, `shard_key`);
    once the folder is written, shard folders of other requests beside it are removed."""
    _check_target(folder)
    if (folder / "index.json").is_file() and not force:
        return _reuse(folder, payload)
    may_generate(folder)
    with generation_lock(folder):
        _check_target(folder)
        if (folder / "index.json").is_file() and not force:
            return _reuse(folder, payload)
        remove_stale_temporaries(folder)
        return _generate(folder, requests, objects, seed, cfg, payload, workers, thermal)


def _check_target(folder: Path) -> None:
    """Refuse a `folder` that holds something other than a grasp folder (it would be replaced)."""
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"{folder}: exists and is not a folder; give --out a new or grasp folder")
    if folder.is_dir() and any(folder.iterdir()) and not (folder / "index.json").is_file():
        raise ValueError(f"{folder}: exists, is not empty and is not a grasp folder (no index.json); refusing to replace it")


def _reuse(folder: Path, payload: dict[str, object]) -> GraspFolder:
    """The grasp folder at `folder`, if it was made with `payload`; else a ValueError naming both."""
    existing = GraspFolder(folder)
    wanted = json.loads(json.dumps(payload, default=str))
    if existing.index.get("config") != wanted:
        raise ValueError(
            f"{folder}: holds grasps generated with {json.dumps(existing.index.get('config'), sort_keys=True)}, "
            f"not the requested {json.dumps(wanted, sort_keys=True)}; choose another folder or regenerate it (--force)"
        )
    return existing


def _generate(
    folder: Path,
    requests: list[dict[str, object]],
    objects: list[str],
    seed: int,
    cfg: GraspConfig,
    payload: dict[str, object],
    workers: int | None,
    thermal: labels.ThermalConfig,
) -> GraspFolder:
    groups: dict[tuple[str, int], list[int]] = {}
    for i, r in enumerate(requests):
        groups.setdefault((str(r["object"]), int(r["participant"])), []).append(i)
    shard_dir = folder.with_name(f"{_shard_prefix(folder)}{shard_key(requests, objects, seed, cfg, payload)}")
    shard_dir.mkdir(parents=True, exist_ok=True)
    for stale in shard_dir.glob(".*.tmp"):  # a shard a killed worker was writing
        stale.unlink(missing_ok=True)
    shard = lambda o, p: shard_dir / f"{Path(o).stem}-{p}.npz"  # noqa: E731
    todo = [(key, ids) for key, ids in sorted(groups.items()) if not shard(*key).is_file()]
    tasks = [(o, p, [requests[i] for i in ids], seed, cfg, thermal) for (o, p), ids in todo]
    workers = min(workers or os.cpu_count() or 1, max(len(tasks), 1))
    done = len(requests) - sum(len(ids) for _, ids in todo)
    with progress(total=len(requests), initial=done, desc="synthesising grasps", unit="grasp") as bar:
        with ProcessPoolExecutor(workers) if workers > 1 else _Serial() as pool:
            for ((o, p), ids), (arrays, stats) in zip(todo, pool.map(label_grasps, tasks)):
                buf = io.BytesIO()
                request = np.asarray(ids, dtype=np.int64)[arrays.pop("index").astype(np.int64)]
                np.savez(buf, **arrays, request=request, stats=np.frombuffer(json.dumps(asdict(stats)).encode(), dtype=np.uint8))
                write_bytes_atomic(shard(o, p), buf.getvalue())
                bar.update(len(ids))
    return _assemble(folder, shard_dir, requests, objects, payload)


def shard_key(requests: list[dict[str, object]], objects: list[str], seed: int, cfg: GraspConfig, payload: dict[str, object]) -> str:
    """The hash that names a generation's shard folder: of the request, with each object mesh file
    by its name and content, never its path (the grasp tool's is a fresh temporary folder, and a
    key that changed with it would leave every killed run's shards behind, never resumed)."""
    sources = {o: _source_key(o) for o in objects} | {str(r["object"]): _source_key(str(r["object"])) for r in requests}
    text = json.dumps(
        {
            "payload": payload,
            "requests": [{**r, "object": sources[str(r["object"])]} for r in requests],
            "objects": [sources[o] for o in objects],
            "seed": seed,
            "cfg": asdict(cfg),
        },
        sort_keys=True,
        default=str,
    )
    return hashlib.sha1(text.encode()).hexdigest()[:12]


def _source_key(source: str) -> str:
    """A procedural object's name, or a mesh file's name and the SHA-1 of its bytes."""
    path = Path(source)
    return source if not path.suffix else f"{path.stem}:{hashlib.sha1(path.read_bytes()).hexdigest()}"


def _shard_prefix(folder: Path) -> str:
    return f".{folder.name}.shards-"


def _remove_orphan_shards(folder: Path) -> list[Path]:
    """Delete the shard folders of other requests beside a just-assembled `folder`: runs that were
    killed and then superseded, as `folder` now holds another request's grasps (shards are resumed
    only by the same request). Called under `folder`'s generation lock, so none is being written."""
    orphans = sorted(p for p in folder.parent.iterdir() if p.name.startswith(_shard_prefix(folder)) and p.is_dir())
    for path in orphans:
        shutil.rmtree(path, ignore_errors=True)
    return orphans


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
    for orphan in _remove_orphan_shards(folder):
        log.info("removed %s, the shards of an interrupted run with another config", orphan)
    return GraspFolder(folder)


def load_object_name(source: str) -> str:
    """The object name a source (procedural name or mesh path) gets in a grasp folder."""
    return source if not Path(source).suffix else Path(source).stem
