"""The bad-input corpus: every case is refused with a clear error naming the value, before any work.

Each row is (case id, the call, the exception type, a pattern its message must match). Command-line
cases run the real `main` and read its message from stderr (`UsageError`): argparse's for a flag,
the one line of `s2contact.util.cli.refuse` for what is found after parsing (a file's content, an
output folder). The cases come from probing the harness as a careless user would: configs of the
wrong type or range, inputs of the wrong dtype, broken meshes, grasp folders, MANO files, Perturbed
ContactPose entries and hand files, CLI numbers, output paths, the cache variable and checkpoints.
"""

from __future__ import annotations

import contextlib
import importlib
import io
import json
import os
import pickle
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh
from _dataset_fixtures import write_perturbed_contactpose
from _helpers import save_checkpoint
from _mano_fixture import write_mano_fixture

from backbones import build_contact_model
from bench import predict, sweep
from bench import train_row as bench_train
from bench.cost import table as cost
from bench.cost.pyg import main as pyg_main
from bench.cost.speedup import main as speedup_main
from bench.report.claims import main as claims_main
from bench.report.claims.cost import read_cost_tables
from bench.report.plots import main as plots_main
from bench.report.plots import plot_cost
from bench.studies.ceiling import main as ceiling_main
from bench.studies.convergence import main as convergence_main
from bench.studies.filter_stats import main as filter_stats_main
from bench.studies.margins import main as margins_main
from s2contact.data.generate import CACHE_ENV, cache_root
from s2contact.data.grasp.__main__ import main as grasp_main
from s2contact.data.grasp.fit_pca import main as fit_pca_main
from s2contact.data.grasp_folder import GraspFolder, GraspRecords, write_grasp_folder
from s2contact.data.real.perturbed_contactpose import FILES, PerturbedContactPoseDataset
from s2contact.data.show import main as show_main
from s2contact.geometry.objects import load_mesh, make_object
from s2contact.hand import MANO, MANO_ENV, load_mano_file
from s2contact.refine.pipeline import hand_model_for
from s2contact.train.trainer import CHECKPOINT, TrainConfig, Trainer, load_checkpoint, load_weights
from s2contact.util.safe_pickle import LoaderError


class UsageError(Exception):
    """A command line refused its arguments (argparse's message)."""


def cli(main: Callable[[list[str]], object], *argv: str) -> None:
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        try:
            main(list(argv))
        except SystemExit as exit_:
            if exit_.code:
                raise UsageError(err.getvalue()) from None


def gcn(**cfg: object) -> None:
    build_contact_model("gcn_contact", **cfg)


def forward(dtype: torch.dtype, n: int = 64, features: int = 25, value: float | None = None) -> None:
    model = build_contact_model("pointnet").eval()
    pos, feat = torch.rand(1, n, 3).to(dtype), torch.rand(1, n, features).to(dtype)
    if value is not None:
        feat[0, 0, 0] = value
    model(pos, feat)


def mesh_file(tmp: Path, name: str, verts: np.ndarray | None = None, extents: float = 0.05, watertight: bool = True) -> Path:
    box = trimesh.creation.box(extents=(extents,) * 3)
    if not watertight:
        box = trimesh.Trimesh(box.vertices, box.faces[:-6], process=False)  # three sides gone: hole filling cannot close it
    if verts is not None:
        box = trimesh.Trimesh(verts, box.faces, process=False)
    path = tmp / name
    box.export(path)
    return path


def nan_box(tmp: Path, value: float) -> Path:
    v = trimesh.creation.box(extents=(0.05,) * 3).vertices.copy()
    v[0, 0] = value
    path = tmp / "bad.ply"
    trimesh.Trimesh(v, trimesh.creation.box().faces, process=False).export(path)
    return path


def grasp_folder(tmp: Path, edit: Callable[[dict], None]) -> Path:
    """A valid two-grasp folder whose index.json `edit` then breaks."""
    G, apple = 2, make_object("apple")
    records = GraspRecords(
        [{"participant": 1, "intent": "use", "object": "apple"}] * G,
        np.zeros((G, 31), np.float32),
        np.zeros((G, 778, 3), np.float32),
        np.zeros((G, 21, 3), np.float32),
        np.zeros((G, 778), np.float32),
        [np.zeros(len(apple.mesh.vertices), np.float32)] * G,
    )
    root = write_grasp_folder(
        tmp / "g",
        records,
        {"apple": apple},
        {"train": [0], "test": [1]},
        {"model": "synthetic", "ncomps": 15, "flat_hand_mean": False},
        {},
        {},
    )
    index = json.loads((root / "index.json").read_text())
    edit(index)
    (root / "index.json").write_text(json.dumps(index))
    GraspFolder(root)
    return root


def checkpoint(tmp: Path, state: object) -> None:
    path = tmp / "checkpoint.pt"
    torch.save(state, path)
    load_checkpoint(path)


def _good_state(**model: torch.Tensor) -> dict:
    return {"model": model, "optimizer": {}, "epoch": 0, "config": {}, "history": []}


def a_file(tmp: Path) -> str:
    (tmp / "results.txt").write_text("not a folder")
    return str(tmp / "results.txt")


def a_csv(tmp: Path, text: str, name: str = "cost.csv") -> Path:
    (tmp / name).write_text(text)
    return tmp / name


def a_json(tmp: Path, value: object) -> Path:
    path = tmp / "hand.json"
    path.write_text(json.dumps(value))
    return path


def locked(tmp: Path) -> str:
    """An output folder nothing can be written in: under a read-only folder, or under /sys for
    root (whom permissions do not stop)."""
    if os.geteuid() == 0:
        return "/sys/s2contact-out"
    folder = tmp / "locked"
    folder.mkdir()
    folder.chmod(0o500)
    return str(folder / "out")


def under_a_file(tmp: Path) -> str:
    return str(Path(a_file(tmp)) / "out")


def with_env(name: str, value: str | None, call: Callable[[], object]) -> object:
    """`call()` with the environment variable `name` set to `value` (None: unset)."""
    with pytest.MonkeyPatch.context() as mp:
        if value is None:
            mp.delenv(name, raising=False)
        else:
            mp.setenv(name, value)
        return call()


# ------------------------------------------------------------------ MANO files, broken one field at a time
def mano(tmp: Path, edit: Callable[[dict[str, np.ndarray]], None]) -> Path:
    """A MANO_RIGHT.pkl (plain arrays, as the fixture's) with `edit` applied to its arrays."""
    arrays = write_mano_fixture(tmp / "fixture.pkl")
    edit(arrays)
    path = tmp / "mano" / "MANO_RIGHT.pkl"
    path.parent.mkdir(exist_ok=True)
    path.write_bytes(pickle.dumps(arrays, protocol=2))
    return path


def mano_load(tmp: Path, edit: Callable[[dict[str, np.ndarray]], None]) -> None:
    load_mano_file(mano(tmp, edit))


def setitem(key: str, index: tuple, value: object) -> Callable[[dict[str, np.ndarray]], None]:
    """An edit that sets `arrays[key][index] = value` (on a copy of a dtype that holds it)."""

    def edit(arrays: dict[str, np.ndarray]) -> None:
        a = arrays[key].astype(np.result_type(arrays[key], np.asarray(value)))
        a[index] = value
        arrays[key] = a

    return edit


def astype(key: str, dtype: object) -> Callable[[dict[str, np.ndarray]], None]:
    def edit(arrays: dict[str, np.ndarray]) -> None:
        arrays[key] = arrays[key].astype(dtype)

    return edit


def _complex(arrays: dict[str, np.ndarray]) -> None:
    arrays["weights"] = arrays["weights"] + 0.5j


def _one_face_everywhere(arrays: dict[str, np.ndarray]) -> None:
    arrays["f"] = np.repeat(arrays["f"][:1], len(arrays["f"]), 0)


def _joints_reordered(arrays: dict[str, np.ndarray]) -> None:
    arrays["kintree_table"] = arrays["kintree_table"][:, ::-1].copy()


# ------------------------------------------------------------------ Perturbed ContactPose, one entry broken
def perturbed(tmp: Path, is_left: object) -> None:
    """A one-grasp Perturbed ContactPose test pickle whose first ground truth has `is_left`."""
    write_perturbed_contactpose(
        tmp / FILES["test"],
        mano(tmp, lambda a: None),
        vertex_counts=(200,),
        per_grasp=1,
        edit=lambda state: state.update(is_left=is_left),
    )
    PerturbedContactPoseDataset(tmp, "test")


# ------------------------------------------------------------------ bench.predict
DROP = object()


def hand_file(tmp: Path, **fields: object) -> Path:
    """A valid hand.json for the synthetic hand at the origin, with `fields` changed (`DROP`: removed)."""
    data = {"model": "synthetic", "ncomps": 15, "flat_hand_mean": False, "fingertips": None}
    data |= {"global_orient": [0.0] * 3, "pose": [0.0] * 15, "betas": [0.0] * 10, "transl": [0.0] * 3}
    data |= fields
    path = tmp / "hand.json"
    path.write_text(json.dumps({k: v for k, v in data.items() if v is not DROP}))
    return path


def predict_argv(tmp: Path, *argv: str, hand: Path | None = None, out: str | None = None) -> list[str]:
    """``bench.predict``'s arguments for a pointnet checkpoint, `hand` (default: a valid one) and a 5 cm box."""
    ckpt = save_checkpoint(build_contact_model("pointnet"), tmp / "ckpt.pt")
    hand = hand or hand_file(tmp)
    mesh = mesh_file(tmp, "mug.ply")
    return [str(ckpt), "--backbone", "pointnet", "--hand", str(hand), "--object", str(mesh), "--out", out or str(tmp / "prediction"), *argv]


def predict_cmd(tmp: Path, *argv: str, hand: Path | None = None, out: str | None = None) -> None:
    cli(predict.main, *predict_argv(tmp, *argv, hand=hand, out=out))


def predict_mano(tmp: Path, edit: Callable[[dict[str, np.ndarray]], None]) -> None:
    """``bench.predict`` of a MANO hand, MANO's file (``$S2CONTACT_MANO_DIR``) broken by `edit`."""
    folder = mano(tmp, edit).parent
    hand_model_for.cache_clear()  # a MANO layer read from another file must not answer
    with_env(MANO_ENV, str(folder), lambda: predict_cmd(tmp, hand=hand_file(tmp, model="mano")))


def foreign_folder(tmp: Path) -> str:
    (tmp / "mine").mkdir()
    (tmp / "mine" / "notes.txt").write_text("my own notes")
    return str(tmp / "mine")


# ------------------------------------------------------------------ checkpoints in a store's models/
def resume_misfit(tmp: Path) -> None:
    """A model folder holding a checkpoint of another backbone, made with the same training config."""
    cfg = TrainConfig(epochs=1)
    weights = build_contact_model("pointnet").state_dict()
    torch.save({"model": weights, "optimizer": {}, "epoch": 0, "config": asdict(cfg), "history": []}, tmp / CHECKPOINT)
    Trainer(build_contact_model("dgcnn"), cfg, torch.device("cpu"), checkpoint_dir=tmp).fit([], None)


def narrower_head(tmp: Path) -> None:
    path = save_checkpoint(build_contact_model("pointnet", head={"hidden": (512, 32)}), tmp / CHECKPOINT)
    load_weights(build_contact_model("pointnet"), path)


def _split(index: dict, name: str, ids: list) -> None:
    index["splits"][name] = ids


def _rename_object(index: dict) -> None:
    index["grasps"][0]["object"] = "teapot"


# ------------------------------------------------------------------ the fresh probe's classes (issue 29's target)
def store_with(tmp: Path, edit: Callable[[Path], None]) -> Path:
    """A copy of the reference store's Table 4b records with one record changed by `edit`."""
    import shutil

    shutil.copytree(Path(sweep.REFERENCE_DIR) / "runs" / "ablation_d", tmp / "st" / "runs" / "ablation_d")
    edit(tmp / "st" / "runs" / "ablation_d" / RECORD)
    return tmp / "st"


RECORD = "d2-s0-d5ebf6a735.json"


def record_edit(change: Callable[[dict], None]) -> Callable[[Path], None]:
    def edit(path: Path) -> None:
        data = json.loads(path.read_text())
        change(data)
        path.write_text(json.dumps(data))

    return edit


def read_record(tmp: Path, edit: Callable[[Path], None]) -> None:
    from bench.core.store import RunStore

    RunStore(store_with(tmp, edit) / "runs").records("ablation_d")


def sweep_store(tmp: Path, edit: Callable[[Path], None]) -> None:
    """Table 4b's sweep over a store whose record of the sweep's first run (the reference record's
    content, filed under the run id the current code gives it) is changed by `edit`."""
    import shutil

    from bench.core.experiments import SWEEP_PROFILES, get_experiment
    from bench.core.store import RunStore

    spec = get_experiment("ablation_d").specs(SWEEP_PROFILES["converged"], 3)[0]
    path = RunStore(tmp / "st" / "runs").path(spec)
    path.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy(Path(sweep.REFERENCE_DIR) / "runs" / "ablation_d" / RECORD, path)
    edit(path)
    cli(sweep.main, "ablation_d", "--profile", "converged", "--seeds", "3", "--out", str(tmp / "st"))


def _duplicate_seed(path: Path) -> None:
    path.write_text(path.read_text().replace('"seed": 0', '"seed": 0, "seed": 7', 1))


def _record_folder(path: Path) -> None:
    path.unlink()
    path.mkdir()


def has_record(tmp: Path) -> None:
    from bench.core.store import RunStore

    store_with(tmp, _record_folder)
    RunStore(tmp / "st" / "runs").has("ablation_d/" + RECORD.removesuffix(".json"))


def a_module(tmp: Path, name: str, text: str) -> str:
    (tmp / f"{name}.py").write_text(text)
    return name


def with_path(tmp: Path, call: Callable[[], object]) -> object:
    import sys

    sys.path.insert(0, str(tmp))
    try:
        return call()
    finally:
        sys.path.remove(str(tmp))


def real_copy(tmp: Path, kind: str, edit: Callable[[Path], None]) -> Path:
    """A small copy of a real dataset's layout (tests/_dataset_fixtures.py), `edit` applied to its root."""
    from _dataset_fixtures import write_contactpose, write_dexycb, write_ho3d

    root = tmp / kind
    {"contactpose": write_contactpose, "ho3d": write_ho3d, "dexycb": write_dexycb}[kind](root)
    edit(root)
    return root


def show_real(tmp: Path, kind: str, split: str, edit: Callable[[Path], None], index: int = 0) -> None:
    """``s2contact.data.show`` of one sample of a broken real-dataset copy (MANO from the fixture)."""
    root = real_copy(tmp, kind, edit)
    folder = mano(tmp, lambda a: None).parent
    argv = [kind, "--root", str(root), "--split", split, "--index", str(index), "--out", str(tmp / "s.png")]
    with_env(MANO_ENV, str(folder), lambda: cli(show_main, *argv))


def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: len(path.read_bytes()) // 2])


def _json_edit(rel: str, change: Callable[[object], None]) -> Callable[[Path], None]:
    def edit(root: Path) -> None:
        data = json.loads((root / rel).read_text())
        change(data)
        (root / rel).write_text(json.dumps(data))

    return edit


def _text_edit(rel: str, old: str, new: str) -> Callable[[Path], None]:
    def edit(root: Path) -> None:
        text = (root / rel).read_text()
        assert old in text
        (root / rel).write_text(text.replace(old, new))

    return edit


CP_GRASP = "full1_use/mug"
DEX_META = "20200709-subject-01/20200709_141754/meta.yml"


def show_grasp_folder(tmp: Path, edit: Callable[[dict], None]) -> None:
    root = grasp_folder(tmp, lambda i: None)
    index = json.loads((root / "index.json").read_text())
    edit(index)
    (root / "index.json").write_text(json.dumps(index))
    cli(show_main, "folder", "--root", str(root), "--out", str(tmp / "s.png"))


def _traversal(index: dict) -> None:
    for info in index["objects"].values():
        info["mesh"] = "../../../../etc/passwd"


def face_out_of_range(tmp: Path) -> Path:
    path = tmp / "tri.ply"
    head = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
    path.write_text(head + "element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n0.05 0 0\n0 0.05 0\n3 0 1 99\n")
    return path


CASES: list[tuple[str, Callable[[Path], object], type[Exception], str]] = [
    # backbone and head configs: type and range, before the network is built
    ("k-float", lambda t: gcn(k=2.5), ValueError, r"gcn_contact'?: k=2\.5 is invalid: expected a whole number, got float"),
    ("k-string", lambda t: gcn(k="10"), ValueError, r"k='10' is invalid: expected a whole number, got str"),
    ("k-bool", lambda t: gcn(k=True), ValueError, r"k=True is invalid: expected a whole number, got bool"),
    ("embed-zero", lambda t: gcn(embed_dim=0), ValueError, r"embed_dim=0 is invalid: expected a whole number >= 1"),
    ("in-features-negative", lambda t: gcn(in_features=-1), ValueError, r"in_features=-1 is invalid"),
    ("channel-zero", lambda t: gcn(xyz_channels=(64, 0)), ValueError, r"xyz_channels=\(64, 0\) is invalid: item 1"),
    (
        "channels-empty",
        lambda t: build_contact_model("pointnet", local_channels=()),
        ValueError,
        r"local_channels=\(\) is invalid: expected a non-empty tuple",
    ),
    ("d-prime-string", lambda t: gcn(d_prime="4"), ValueError, r"d_prime='4' is invalid"),
    ("dilation-unknown", lambda t: gcn(dilation="dense"), ValueError, r"dilation='dense' is invalid: expected one of"),
    ("unknown-key", lambda t: gcn(neighbours=10), TypeError, r"unknown config key\(s\) 'neighbours'.*valid keys"),
    ("pn2-max-neighbors-zero", lambda t: build_contact_model("pointnet2", max_neighbors=0), ValueError, r"max_neighbors=0 is invalid"),
    (
        "pn2-radius-negative",
        lambda t: build_contact_model("pointnet2", sa1_radius=-1.0),
        ValueError,
        r"sa1_radius must be a positive radius in metres, got -1",
    ),
    (
        "pn2-radius-nan",
        lambda t: build_contact_model("pointnet2", sa2_radius=float("nan")),
        ValueError,
        r"sa2_radius=nan is invalid: expected a finite number",
    ),
    ("dgcnn-k-float", lambda t: build_contact_model("dgcnn", k=15.0), ValueError, r"k=15\.0 is invalid"),
    (
        "head-dropout",
        lambda t: build_contact_model("dgcnn", head={"dropout": 1.5}),
        ValueError,
        r"head dropout must be in \[0, 1\), got 1\.5",
    ),
    (
        "head-hidden-zero",
        lambda t: build_contact_model("dgcnn", head={"hidden": (0,)}),
        ValueError,
        r"head of 'dgcnn': hidden=\(0,\) is invalid",
    ),
    ("head-unknown", lambda t: build_contact_model("dgcnn", head={"width": 3}), TypeError, r"unknown head key\(s\) 'width'"),
    # network inputs
    ("input-float64", lambda t: forward(torch.float64), TypeError, r"torch\.float64 on cpu, the model's parameters torch\.float32"),
    ("input-float16", lambda t: forward(torch.float16), TypeError, r"torch\.float16 on cpu, the model's parameters torch\.float32"),
    ("input-int", lambda t: forward(torch.int64), TypeError, r"pos must be a floating-point tensor, got dtype torch\.int64"),
    ("input-nan", lambda t: forward(torch.float32, value=float("nan")), ValueError, r"feat \(1, 64, 25\) contains NaN or inf"),
    ("input-features", lambda t: forward(torch.float32, features=24), ValueError, r"F=24 features per point.*in_features=25"),
    # user meshes
    ("mesh-nan", lambda t: load_mesh(nan_box(t, float("nan"))), ValueError, r"bad\.ply: 1 vertices have NaN or infinite coordinates"),
    ("mesh-inf", lambda t: load_mesh(nan_box(t, float("inf"))), ValueError, r"bad\.ply: 1 vertices have NaN or infinite"),
    (
        "mesh-tiny",
        lambda t: load_mesh(mesh_file(t, "grain.stl", extents=0.0001)),
        ValueError,
        r"grain\.stl: largest extent 0\.1 mm is too small",
    ),
    (
        "mesh-wrong-scale",
        lambda t: load_mesh(mesh_file(t, "cup.stl"), scale=0.001),
        ValueError,
        r"cup\.stl: largest extent 0\.05 mm is too small.*check --scale",
    ),
    (
        "mesh-huge",
        lambda t: load_mesh(mesh_file(t, "mm.stl", extents=50.0)),
        ValueError,
        r"mm\.stl: largest extent 50 m is implausible.*scale=0\.001",
    ),
    (
        "mesh-scale-zero",
        lambda t: load_mesh(mesh_file(t, "cup.stl"), scale=0.0),
        ValueError,
        r"cup\.stl: scale must be a positive number, got 0\.0",
    ),
    ("mesh-open", lambda t: load_mesh(mesh_file(t, "open.stl", watertight=False)), ValueError, r"open\.stl: the mesh is not watertight"),
    ("mesh-format", lambda t: load_mesh(t / "cup.fbx"), ValueError, r"cup\.fbx: unsupported mesh format '\.fbx'"),
    # grasp folders
    (
        "folder-id-past-end",
        lambda t: grasp_folder(t, lambda i: _split(i, "test", [1, 2])),
        ValueError,
        r"index\.json: split 'test' lists grasp ids \[2\] outside 0\.\.1",
    ),
    (
        "folder-id-negative",
        lambda t: grasp_folder(t, lambda i: _split(i, "train", [-1])),
        ValueError,
        r"split 'train' lists grasp ids \[-1\]",
    ),
    (
        "folder-id-string",
        lambda t: grasp_folder(t, lambda i: _split(i, "train", ["0"])),
        ValueError,
        r"split 'train' lists grasp ids \['0'\]",
    ),
    ("folder-unknown-object", lambda t: grasp_folder(t, _rename_object), ValueError, r"grasps name objects \['teapot'\]"),
    # the grasp command
    (
        "grasp-n-zero",
        lambda t: cli(grasp_main, str(t / "m.ply"), "--n", "0", "--out", str(t / "g")),
        UsageError,
        r"--n must be at least 2.*got 0",
    ),
    (
        "grasp-n-negative",
        lambda t: cli(grasp_main, str(t / "m.ply"), "--n", "-1", "--out", str(t / "g")),
        UsageError,
        r"--n must be at least 2.*got -1",
    ),
    (
        "grasp-n-one",
        lambda t: cli(grasp_main, str(t / "m.ply"), "--n", "1", "--out", str(t / "g")),
        UsageError,
        r"--n must be at least 2 \(the first 80 % of the grasps train",
    ),
    (
        "grasp-scale-zero",
        lambda t: cli(grasp_main, str(t / "m.ply"), "--n", "2", "--scale", "0", "--out", str(t / "g")),
        UsageError,
        r"--scale must be positive",
    ),
    # bench.cost.table numbers and names
    ("cost-batch-negative", lambda t: cli(cost.main, "--batch", "-3"), UsageError, r"--batch: must be a whole number >= 1, got -3"),
    (
        "cost-object-points-negative",
        lambda t: cli(cost.main, "--object-points", "-5"),
        UsageError,
        r"--object-points: must be a whole number >= 1, got -5",
    ),
    ("cost-batch-text", lambda t: cli(cost.main, "--batch", "lots"), UsageError, r"--batch: must be a whole number, got 'lots'"),
    ("cost-repeats-negative", lambda t: cli(cost.main, "--repeats", "-1"), UsageError, r"--repeats: must be a whole number >= 0"),
    ("cost-no-backbone", lambda t: cli(cost.main, "--backbones", ","), UsageError, r"--backbones: ',' names no backbone; registered"),
    (
        "cost-unknown-backbone",
        lambda t: cli(cost.main, "--backbones", "pointnet,resnet"),
        UsageError,
        r"unknown backbone\(s\) resnet; registered",
    ),
    ("cost-out-file", lambda t: cli(cost.main, "--out", a_file(t)), UsageError, r"--out: .*results\.txt exists and is not a folder"),
    ("cost-device-unknown", lambda t: cli(cost.main, "--device", "tpu"), UsageError, r"--device: device must be one of"),
    (
        "cost-world-inputs-other-hand",
        lambda t: cli(cost.main, "--inputs", "world", "--hand-points", "100", "--out", str(t)),
        UsageError,
        r"world inputs have 778 hand points and 25 features; got hand_points=100",
    ),
    ("cost-out-unwritable", lambda t: cli(cost.main, "--out", locked(t)), UsageError, r"--out .*: cannot write in"),
    (
        "pyg-unknown-backbone",
        lambda t: cli(pyg_main, "--backbones", "foo", "--out", str(t)),
        UsageError,
        r"--backbones: unknown backbone\(s\) foo; registered",
    ),
    ("pyg-no-impl", lambda t: cli(pyg_main, "--backbones", "pointnet", "--out", str(t)), UsageError, r"pointnet has no EdgeConv"),
    # a stale or broken cost.csv, as bench.report.plots, bench.report.claims and sweep all read it
    (
        "cost-csv-without-device",
        lambda t: plot_cost(a_csv(t, "model,config,batch,points,params,gmacs,mac_gb,peak_train_mib\nx,,1,2,3,4,5,6\n"), t),
        LoaderError,
        r"cost\.csv: lacks column\(s\) device; write it again",
    ),
    ("cost-csv-empty", lambda t: read_cost_tables(a_csv(t, "").parent), LoaderError, r"cost\.csv: not a readable CSV table"),
    ("cost-csv-header-only", lambda t: read_cost_tables(a_csv(t, "model,gmacs\n").parent), LoaderError, r"cost\.csv: has no rows"),
    ("pyg-out-unwritable", lambda t: cli(pyg_main, "--out", locked(t)), UsageError, r"--out .*: cannot write in"),
    ("fit-pca-out-folder", lambda t: cli(fit_pca_main, "--out", str(t)), UsageError, r"--out .* is a folder; give the \.npz file to write"),
    # bench.sweep and bench.train_row: refused while parsing, before any run
    (
        "sweep-out-file",
        lambda t: cli(sweep.main, "ablation_d", "--profile", "smoke", "--out", a_file(t)),
        UsageError,
        r"--out: .*exists and is not a folder",
    ),
    (
        "sweep-seeds-zero",
        lambda t: cli(sweep.main, "ablation_d", "--seeds", "0"),
        UsageError,
        r"--seeds: must be a whole number >= 1, got 0",
    ),
    (
        "sweep-workers-zero",
        lambda t: cli(sweep.main, "ablation_d", "--workers", "0"),
        UsageError,
        r"--workers: must be a whole number >= 1",
    ),
    ("sweep-unknown-experiment", lambda t: cli(sweep.main, "table9"), UsageError, r"unknown experiment 'table9'; available"),
    # overrides that the configs' own ranges refuse before any work (a smoke sweep would otherwise train)
    (
        "sweep-k-beyond-the-cloud",
        lambda t: cli(sweep.main, "ablation_k", "--profile", "smoke", "--out", str(t), "model.k=100000"),
        UsageError,
        r"gcn_contact with model.k=100000, model.d=1 needs clouds of at least 100000 points .*train gives 778 hand \+ 256 object points",
    ),
    ("sweep-lr-negative", lambda t: cli(sweep.main, "ablation_k", "--out", str(t), "train.lr=-1"), UsageError, r"train.lr=-1: .*lr > 0"),
    ("sweep-lr-nan", lambda t: cli(sweep.main, "ablation_k", "--out", str(t), "train.lr=.nan"), UsageError, r"train.lr=nan: .*lr > 0"),
    (
        "sweep-batch-zero",
        lambda t: cli(sweep.main, "ablation_k", "--out", str(t), "train.batch_size=0"),
        UsageError,
        r"train.batch_size=0: TrainConfig needs batch_size >= 1",
    ),
    ("sweep-epochs-negative", lambda t: cli(sweep.main, "ablation_k", "--out", str(t), "train.epochs=-1"), UsageError, r"epochs >= 1"),
    ("sweep-epochs-zero", lambda t: cli(sweep.main, "ablation_k", "--out", str(t), "train.epochs=0"), UsageError, r"epochs >= 1"),
    (
        "sweep-out-under-a-file",
        lambda t: (t / "f").write_text("x") and cli(sweep.main, "ablation_k", "--out", str(t / "f" / "x")),
        UsageError,
        r"--out: .*lies under .*f, which is a file",
    ),
    ("sweep-device-unknown", lambda t: cli(sweep.main, "ablation_d", "--device", "gpu"), UsageError, r"--device: device must be one of"),
    (
        "train-seed-negative",
        lambda t: cli(bench_train.main, "ablation_d", "--row", "d=4", "--seed", "-1"),
        UsageError,
        r"--seed: must be a whole number >= 0",
    ),
    # checkpoints
    (
        "checkpoint-nan",
        lambda t: checkpoint(t, _good_state(w=torch.tensor([1.0, float("nan")]))),
        ValueError,
        r"weights w hold NaN or infinite values",
    ),
    ("checkpoint-int", lambda t: checkpoint(t, 7), ValueError, r"checkpoint\.pt: not a checkpoint \(holds a int, not a dict\)"),
    (
        "checkpoint-model-not-tensors",
        lambda t: checkpoint(t, {**_good_state(), "model": {"w": [1.0]}}),
        ValueError,
        r"'model' is not a state dict of tensors",
    ),
    ("checkpoint-missing-keys", lambda t: checkpoint(t, {"model": {}}), ValueError, r"checkpoint misses config, epoch, history, optimizer"),
    (
        "checkpoint-other-backbone-in-models",
        resume_misfit,
        ValueError,
        r"checkpoint\.pt: the checkpoint's weights do not fit the model \(\S+ \(\d+, \d+\), the model's \(\d+, \d+\);.* more\): "
        "it was made for another model; delete it to train again",
    ),
    (
        "checkpoint-other-head-width",
        narrower_head,
        ValueError,
        r"checkpoint\.pt: .* do not fit the model \(head\.layers\.\d\.linear\.weight \(32, 512\), the model's \(256, 512\)",
    ),
    # MANO files: refused when read, naming the file and the field
    (
        "mano-face-out-of-range",
        lambda t: mano_load(t, setitem("f", (0, 0), 778)),
        ValueError,
        r"MANO_RIGHT\.pkl: field 'f' has vertex indices 0\.\.778, MANO's are 0\.\.777",
    ),
    (
        "mano-face-negative",
        lambda t: mano_load(t, setitem("f", (5, 1), -1)),
        ValueError,
        r"MANO_RIGHT\.pkl: field 'f' has vertex indices -1\.\.777",
    ),
    (
        "mano-faces-not-a-surface",
        lambda t: mano_load(t, _one_face_everywhere),
        ValueError,
        r"MANO_RIGHT\.pkl: field 'f' is not MANO's surface, open at the wrist only",
    ),
    (
        "mano-faces-float",
        lambda t: mano_load(t, astype("f", np.float64)),
        ValueError,
        r"field 'f' holds float64 values, MANO's are whole numbers",
    ),
    (
        "mano-parent-99",
        lambda t: mano_load(t, setitem("kintree_table", (0, 5), 99)),
        ValueError,
        r"MANO_RIGHT\.pkl: field 'kintree_table' gives joint 5 the parent 99, expected one of the joints 0\.\.4",
    ),
    (
        "mano-parent-after-child",
        lambda t: mano_load(t, setitem("kintree_table", (0, 1), 3)),
        ValueError,
        r"field 'kintree_table' gives joint 1 the parent 3, expected one of the joints 0\.\.0",
    ),
    (
        "mano-parent-negative",
        lambda t: mano_load(t, setitem("kintree_table", (0, 4), -1)),
        ValueError,
        r"field 'kintree_table' gives joint 4 the parent -1",
    ),
    (
        "mano-joints-reordered",
        lambda t: mano_load(t, _joints_reordered),
        ValueError,
        r"field 'kintree_table' row 1 is \[15, 14, .*MANO's is the joints 0\.\.15 in order",
    ),
    (
        "mano-weights-text",
        lambda t: mano_load(t, astype("weights", str)),
        ValueError,
        r"MANO_RIGHT\.pkl: field 'weights' holds <U\d+ values, MANO's are real numbers",
    ),
    ("mano-weights-complex", lambda t: mano_load(t, _complex), ValueError, r"field 'weights' holds complex128 values, MANO's are real"),
    (
        "mano-posedirs-complex64",
        lambda t: mano_load(t, astype("posedirs", np.complex64)),
        ValueError,
        r"field 'posedirs' holds complex64 values",
    ),
    ("mano-weights-bool", lambda t: mano_load(t, astype("weights", bool)), ValueError, r"field 'weights' holds bool values"),
    (
        "mano-template-nan",
        lambda t: mano_load(t, setitem("v_template", (3, 1), np.nan)),
        ValueError,
        r"MANO_RIGHT\.pkl: field 'v_template' has 1 NaN or infinite values, MANO's are finite",
    ),
    (
        "mano-shapedirs-inf",
        lambda t: mano_load(t, setitem("shapedirs", (0, 0, 0), np.inf)),
        ValueError,
        r"field 'shapedirs' has 1 NaN or infinite values",
    ),
    (
        "mano-mean-nan",
        lambda t: mano_load(t, setitem("hands_mean", (0,), np.nan)),
        ValueError,
        r"field 'hands_mean' has 1 NaN",
    ),
    (
        "mano-ncomps-negative",
        lambda t: MANO(mano(t, lambda a: None), ncomps=-1),
        ValueError,
        r"ncomps must be between 1 and 45 \(a whole number, or None for axis-angle\), got -1",
    ),
    ("mano-ncomps-float", lambda t: MANO(mano(t, lambda a: None), ncomps=2.5), ValueError, r"ncomps must be between 1 and 45 .*got 2\.5"),
    ("mano-ncomps-bool", lambda t: MANO(mano(t, lambda a: None), ncomps=True), ValueError, r"ncomps must be between 1 and 45 .*got True"),
    # Perturbed ContactPose: right hands only
    (
        "cpo-left-hand",
        lambda t: perturbed(t, True),
        ValueError,
        r"perturbed_contactpose_test\.pkl entry 0 ho_gt: field 'is_left' is True, expected False: a left hand",
    ),
    ("cpo-left-hand-numpy", lambda t: perturbed(t, np.True_), ValueError, r"entry 0 ho_gt: field 'is_left' is (np\.)?True_?"),
    ("cpo-left-hand-text", lambda t: perturbed(t, "left"), ValueError, r"entry 0 ho_gt: field 'is_left' is 'left', expected False"),
    # bench.predict's hand.json: every field but fingertips required, typed, finite and plausible
    ("predict-no-model", lambda t: predict_cmd(t, hand=hand_file(t, model=DROP)), UsageError, r"hand\.json: missing field\(s\) model"),
    ("predict-no-ncomps", lambda t: predict_cmd(t, hand=hand_file(t, ncomps=DROP)), UsageError, r"hand\.json: missing field\(s\) ncomps"),
    (
        "predict-no-flat-hand-mean",
        lambda t: predict_cmd(t, hand=hand_file(t, flat_hand_mean=DROP)),
        UsageError,
        r"missing field\(s\) flat_hand_mean",
    ),
    (
        "predict-model-unknown",
        lambda t: predict_cmd(t, hand=hand_file(t, model="smplx")),
        UsageError,
        r"hand\.json: field 'model' is \"smplx\", expected one of 'synthetic', 'mano'",
    ),
    (
        "predict-ncomps-negative",
        lambda t: predict_cmd(t, hand=hand_file(t, ncomps=-1)),
        UsageError,
        r"hand\.json: field 'ncomps' is -1, expected a whole number 1\.\.45 or null",
    ),
    ("predict-ncomps-46", lambda t: predict_cmd(t, hand=hand_file(t, ncomps=46)), UsageError, r"field 'ncomps' is 46, expected"),
    ("predict-ncomps-float", lambda t: predict_cmd(t, hand=hand_file(t, ncomps=15.0)), UsageError, r"field 'ncomps' is 15\.0, expected"),
    ("predict-ncomps-bool", lambda t: predict_cmd(t, hand=hand_file(t, ncomps=True)), UsageError, r"field 'ncomps' is true, expected"),
    (
        "predict-flat-hand-mean-text",
        lambda t: predict_cmd(t, hand=hand_file(t, flat_hand_mean="yes")),
        UsageError,
        r"hand\.json: field 'flat_hand_mean' is \"yes\", expected true or false",
    ),
    (
        "predict-flat-hand-mean-number",
        lambda t: predict_cmd(t, hand=hand_file(t, flat_hand_mean=1)),
        UsageError,
        r"field 'flat_hand_mean' is 1, expected true or false",
    ),
    (
        "predict-fingertips-nope",
        lambda t: predict_cmd(t, hand=hand_file(t, fingertips="nope")),
        UsageError,
        r"hand\.json: field 'fingertips' is \"nope\", expected null \(synthetic has its own\)",
    ),
    (
        "predict-fingertips-mano-unknown",
        lambda t: predict_cmd(t, hand=hand_file(t, model="mano", fingertips="openpose")),
        UsageError,
        r"field 'fingertips' is \"openpose\", expected one of 'manopth', 'contactpose' or null",
    ),
    (
        "predict-fingertips-list",
        lambda t: predict_cmd(t, hand=hand_file(t, model="mano", fingertips=["manopth"])),
        UsageError,
        r"field 'fingertips' is \[\"manopth\"\], expected one of",
    ),
    (
        "predict-transl-1e30",
        lambda t: predict_cmd(t, hand=hand_file(t, transl=[1e30, 0.0, 0.0])),
        UsageError,
        r"hand\.json: field 'transl' holds 1e\+30, expected finite values within ±1000 m",
    ),
    (
        "predict-transl-nan",
        lambda t: predict_cmd(t, hand=hand_file(t, transl=[0.0, float("nan"), 0.0])),
        UsageError,
        r"field 'transl' holds nan, expected finite values",
    ),
    (
        "predict-pose-infinite",
        lambda t: predict_cmd(t, hand=hand_file(t, pose=[0.0] * 14 + [float("-inf")])),
        UsageError,
        r"field 'pose' holds -inf, expected finite values within ±100",
    ),
    (
        "predict-orient-huge",
        lambda t: predict_cmd(t, hand=hand_file(t, global_orient=[0.0, 1e6, 0.0])),
        UsageError,
        r"field 'global_orient' holds 1e\+06, expected finite values within ±100 rad",
    ),
    (
        "predict-betas-implausible",
        lambda t: predict_cmd(t, hand=hand_file(t, betas=[0.0] * 9 + [50.0])),
        UsageError,
        r"field 'betas' holds 50, expected finite values within ±10 standard deviations",
    ),
    (
        "predict-betas-beyond-float",
        lambda t: predict_cmd(t, hand=hand_file(t, betas=[0] * 9 + [10**400])),
        UsageError,
        r"field 'betas' holds a number beyond any float",
    ),
    (
        "predict-pose-text",
        lambda t: predict_cmd(t, hand=hand_file(t, pose=["0"] * 15)),
        UsageError,
        r"field 'pose' is \[\"0\", .*expected a list of 15 numbers",
    ),
    (
        "predict-betas-bools",
        lambda t: predict_cmd(t, hand=hand_file(t, betas=[False] * 10)),
        UsageError,
        r"field 'betas' is \[false, .*expected a list of 10 numbers",
    ),
    (
        "predict-transl-object",
        lambda t: predict_cmd(t, hand=hand_file(t, transl={"x": 0})),
        UsageError,
        r"field 'transl' is \{\"x\": 0\}, expected a list of 3 numbers",
    ),
    (
        "predict-pose-width",
        lambda t: predict_cmd(t, hand=hand_file(t, ncomps=10)),
        UsageError,
        r"field 'pose' has 15 values, expected 10 \(ncomps is 10\)",
    ),
    (
        "predict-hand-far-away",
        lambda t: predict_cmd(t, hand=hand_file(t, transl=[5.0, 0.0, 0.0])),
        UsageError,
        r"hand\.json: the hand is [\d.]+ m from .*mug\.ply's bounding box, expected at most 0\.5 m",
    ),
    (
        "predict-transl-millimetres",
        lambda t: predict_cmd(t, hand=hand_file(t, transl=[0.0, 150.0, 0.0])),
        UsageError,
        r"the hand is 1\d\d m from .* in metres",
    ),
    ("predict-hand-not-object", lambda t: predict_cmd(t, hand=a_json(t, [1, 2])), UsageError, r"hand\.json: expected a JSON object"),
    # bench.predict's flags and output folder: checked before any work
    (
        "predict-obj-points-zero",
        lambda t: predict_cmd(t, "--obj-points", "0"),
        UsageError,
        r"--obj-points: must be a whole number >= 1, got 0",
    ),
    (
        "predict-obj-points-negative",
        lambda t: predict_cmd(t, "--obj-points", "-5"),
        UsageError,
        r"--obj-points: must be a whole number >= 1, got -5",
    ),
    ("predict-seed-negative", lambda t: predict_cmd(t, "--seed", "-1"), UsageError, r"--seed: must be a whole number >= 0, got -1"),
    ("predict-out-file", lambda t: predict_cmd(t, out=a_file(t)), UsageError, r"--out: .*results\.txt exists and is not a folder"),
    (
        "predict-out-under-file",
        lambda t: predict_cmd(t, out=under_a_file(t)),
        UsageError,
        r"out lies under .*results\.txt, which is a file",
    ),
    ("predict-out-unwritable", lambda t: predict_cmd(t, out=locked(t)), UsageError, r"--out \S+out: cannot write in \S+ \("),
    (
        "predict-out-foreign-folder",
        lambda t: predict_cmd(t, out=foreign_folder(t)),
        UsageError,
        r"--out \S+mine: a folder bench\.predict did not make, holding notes\.txt; give a new or empty folder",
    ),
    (
        "predict-checkpoint-other-backbone",
        lambda t: predict_cmd(t, "--backbone", "dgcnn"),
        UsageError,
        r"ckpt\.pt: the checkpoint's weights do not fit the model .*not 'dgcnn' with its defaults",
    ),
    # bench.predict of a MANO hand: MANO's errors in one line
    (
        "predict-mano-unset",
        lambda t: with_env(MANO_ENV, None, lambda: predict_cmd(t, hand=hand_file(t, model="mano"))),
        UsageError,
        r"MANO is not bundled \(licence\)",
    ),
    (
        "predict-mano-template-nan",
        lambda t: predict_mano(t, setitem("v_template", (0, 0), np.nan)),
        UsageError,
        r"MANO_RIGHT\.pkl: field 'v_template' has 1 NaN or infinite values",
    ),
    (
        "predict-mano-parent-99",
        lambda t: predict_mano(t, setitem("kintree_table", (0, 9), 99)),
        UsageError,
        r"MANO_RIGHT\.pkl: field 'kintree_table' gives joint 9 the parent 99",
    ),
    (
        "predict-mano-faces",
        lambda t: predict_mano(t, setitem("f", (0, 2), 10_000)),
        UsageError,
        r"MANO_RIGHT\.pkl: field 'f' has vertex indices 0\.\.10000",
    ),
    # the grasp command: its mesh's errors and its output folder, one line each
    (
        "grasp-mesh-missing",
        lambda t: cli(grasp_main, str(t / "m.ply"), "--n", "2", "--out", str(t / "g")),
        UsageError,
        r"m\.ply: no such mesh",
    ),
    (
        "grasp-mesh-nan",
        lambda t: cli(grasp_main, str(nan_box(t, float("nan"))), "--n", "2", "--out", str(t / "g")),
        UsageError,
        r"bad\.ply: 1 vertices have NaN or infinite coordinates",
    ),
    (
        "grasp-mesh-huge",
        lambda t: cli(grasp_main, str(mesh_file(t, "mm.stl", extents=50.0)), "--n", "2", "--out", str(t / "g")),
        UsageError,
        r"mm\.stl: largest extent 50 m is implausible",
    ),
    (
        "grasp-mesh-open",
        lambda t: cli(grasp_main, str(mesh_file(t, "open.stl", watertight=False)), "--n", "2", "--out", str(t / "g")),
        UsageError,
        r"open\.stl: the mesh is not watertight",
    ),
    (
        "grasp-mesh-format",
        lambda t: cli(grasp_main, str(t / "cup.fbx"), "--n", "2", "--out", str(t / "g")),
        UsageError,
        r"cup\.fbx: unsupported mesh format",
    ),
    (
        "grasp-out-file",
        lambda t: cli(grasp_main, str(mesh_file(t, "cup.stl")), "--n", "2", "--out", a_file(t)),
        UsageError,
        r"--out: .*results\.txt exists and is not a folder",
    ),
    (
        "grasp-out-under-file",
        lambda t: cli(grasp_main, str(mesh_file(t, "cup.stl")), "--n", "2", "--out", under_a_file(t)),
        UsageError,
        r"out lies under .*results\.txt, which is a file",
    ),
    (
        "grasp-out-unwritable",
        lambda t: cli(grasp_main, str(mesh_file(t, "cup.stl")), "--n", "2", "--out", locked(t)),
        UsageError,
        r"--out \S+out: cannot write in",
    ),
    (
        "grasp-workers-zero",
        lambda t: cli(grasp_main, str(t / "m.ply"), "--n", "2", "--workers", "0", "--out", str(t / "g")),
        UsageError,
        r"--workers: must be a whole number >= 1, got 0",
    ),
    (
        "grasp-scale-infinite",
        lambda t: cli(grasp_main, str(t / "m.ply"), "--n", "2", "--scale", "inf", "--out", str(t / "g")),
        UsageError,
        r"--scale must be positive, got inf",
    ),
    (
        "grasp-seed-negative",
        lambda t: cli(grasp_main, str(t / "m.ply"), "--n", "2", "--seed", "-3", "--out", str(t / "g")),
        UsageError,
        r"--seed: must be a whole number >= 0, got -3",
    ),
    # the data cache and the picture tool
    (
        "cache-file",
        lambda t: with_env(CACHE_ENV, a_file(t), cache_root),
        ValueError,
        r"\$S2CONTACT_CACHE=\S+results\.txt exists and is not a folder",
    ),
    (
        "cache-under-file",
        lambda t: with_env(CACHE_ENV, under_a_file(t), cache_root),
        ValueError,
        r"\$S2CONTACT_CACHE=\S+ lies under .*a file",
    ),
    (
        "show-cache-file",
        lambda t: with_env(
            CACHE_ENV, a_file(t), lambda: cli(show_main, "synth_contactpose", "--profile", "smoke", "--out", str(t / "s.png"))
        ),
        UsageError,
        r"\$S2CONTACT_CACHE=\S+results\.txt exists and is not a folder",
    ),
    ("show-out-folder", lambda t: cli(show_main, "--hand", "--out", str(t)), UsageError, r"--out \S+ is a folder; give a file name"),
    ("show-out-format", lambda t: cli(show_main, "--hand", "--out", str(t / "hand.txt")), UsageError, r"hand\.txt: not a picture format"),
    ("show-out-unwritable", lambda t: cli(show_main, "--hand", "--out", locked(t) + ".png"), UsageError, r"cannot write in"),
    (
        "show-index-outside",
        lambda t: cli(show_main, "folder", "--root", str(grasp_folder(t, lambda i: None)), "--index", "7", "--out", str(t / "s.png")),
        UsageError,
        r"--index 7 is outside .*expected 0\.\.0",
    ),
    # the fresh probe (issue 29's target): ranges of every stage an override reaches, before any work
    *[
        (f"sweep-{name}", lambda t, o=ov: cli(sweep.main, "ablation_d", "--profile", "smoke", "--out", str(t), o), UsageError, match)
        for name, ov, match in [
            ("eval-batch-zero", "eval.batch_size=0", r"eval\.batch_size=0: EvalConfig\.batch_size must be >= 1 and <= 65536, got 0"),
            ("eval-obj-points-zero", "eval.obj_points=0", r"eval\.obj_points=0: EvalConfig\.obj_points must be >= 1"),
            ("obj-points-huge", "train.obj_points=1000000000", r"train\.obj_points=1000000000: .*<= 1e\+06"),
            ("refine-lr-nan", "refine.lr=.nan", r"refine\.lr=nan: RefineConfig\.lr must be finite"),
            ("restart-deg-nan", "eval.refine.restart_rot_deg=.nan", r"restart_rot_deg=nan: .*must be finite"),
            ("margin-negative", "eval.refine.penetration_margin=-1", r"penetration_margin=-1: .*must be >= 0"),
            ("capsule-negative", "eval.refine.capsule.radius=-1", r"capsule\.radius=-1: Capsule\.radius must be > 0"),
            ("decay-epoch-negative", "train.lr_decay_epoch=-1", r"train\.lr_decay_epoch=-1: .*must be >= 1"),
            ("jitter-negative", "train.object_jitter=-1", r"train\.object_jitter=-1: .*must be >= 0"),
            ("hand-weight-nan", "train.hand_weight=.nan", r"train\.hand_weight=nan: .*must be finite"),
        ]
    ],
    (
        "sweep-seeds-huge",
        lambda t: cli(sweep.main, "ablation_d", "--seeds", "1000000000000"),
        UsageError,
        r"--seeds: must be a whole number <= 1000, got 1000000000000",
    ),
    (
        "sweep-workers-huge",
        lambda t: cli(sweep.main, "ablation_d", "--workers", "100000"),
        UsageError,
        r"--workers: must be a whole number <= 1024",
    ),
    ("sweep-out-empty", lambda t: cli(sweep.main, "ablation_d", "--out", ""), UsageError, r"--out: empty path"),
    (
        "sweep-import-syntax-error",
        lambda t: with_path(t, lambda: cli(sweep.main, "ablation_d", "--import", a_module(t, "badmod", "def (:\n"))),
        UsageError,
        r"--import badmod: importing \S+badmod\.py:1 failed \(SyntaxError",
    ),
    (
        "sweep-import-raises",
        lambda t: with_path(t, lambda: cli(sweep.main, "ablation_d", "--import", a_module(t, "boommod", "raise RuntimeError('boom')\n"))),
        UsageError,
        r"--import boommod: importing \S+boommod\.py failed \(RuntimeError: boom\)",
    ),
    ("cache-unwritable", lambda t: with_env(CACHE_ENV, locked(t), cache_root), ValueError, r"\$S2CONTACT_CACHE \S+: cannot write in"),
    (
        "train-row-unknown-at-the-largest-seed",  # one seed's grid, not every seed's below it
        lambda t: cli(bench_train.main, "ablation_d", "--row", "d=9", "--seed", str(2**32 - 1), "--profile", "smoke"),
        UsageError,
        r"ablation_d has no row 'd=9'; it has d=2, d=4, d=6",
    ),
    (
        "train-seed-huge",
        lambda t: cli(bench_train.main, "ablation_d", "--row", "d=4", "--seed", str(2**70)),
        UsageError,
        r"--seed: must be a whole number <= 4294967295 \(a 32-bit seed\)",
    ),
    # run records: one line naming the file, for every command that reads them
    ("store-sweep-truncated", lambda t: sweep_store(t, _truncate), UsageError, r"corrupt run record \S+/ablation_d/\S+: not valid JSON"),
    (
        "store-claims-not-an-object",
        lambda t: cli(claims_main, "--out", str(store_with(t, lambda p: p.write_text("[1]"))), "--profile", "converged", "--seeds", "3"),
        UsageError,
        rf"{RECORD}: not a JSON object",
    ),
    (
        "record-metric-bool",
        lambda t: read_record(t, record_edit(lambda d: d["metrics"].update(contactpose_joint_mm=True))),
        ValueError,
        r"metrics is not a dict of finite numbers or null \(contactpose_joint_mm=True\)",
    ),
    (
        "record-metric-infinite",
        lambda t: read_record(
            t, lambda p: p.write_text(p.read_text().replace('"contactpose_joint_mm": ', '"contactpose_joint_mm": 1e999, "x": ', 1))
        ),
        ValueError,
        r"contactpose_joint_mm=inf",
    ),
    (
        "record-seed-negative",
        lambda t: read_record(t, record_edit(lambda d: d.update(seed=-1))),
        ValueError,
        r"field 'seed' is -1, its run id",
    ),
    (
        "record-experiment-other",
        lambda t: read_record(t, record_edit(lambda d: d.update(experiment="ho3d"))),
        ValueError,
        r"field 'experiment' is 'ho3d'",
    ),
    ("record-duplicate-key", lambda t: read_record(t, _duplicate_seed), ValueError, r"not valid JSON \(key 'seed' is given twice\)"),
    (
        "record-extra-mistyped",
        lambda t: read_record(t, record_edit(lambda d: d["extra"].update(params="many"))),
        ValueError,
        r"extra\['params'\] is 'many'",
    ),
    ("record-a-folder", has_record, ValueError, rf"run record \S+{RECORD} is not a file"),
    # report commands: a store with records, an output folder that can be written
    (
        "claims-no-records",
        lambda t: cli(claims_main, "--out", str(t), "--profile", "smoke"),
        UsageError,
        r"--out \S+: no run records in \S+runs",
    ),
    ("plots-no-records", lambda t: cli(plots_main, "--out", str(t), "--profile", "smoke"), UsageError, r"no run records"),
    ("claims-out-unwritable", lambda t: cli(claims_main, "--out", locked(t)), UsageError, r"--out \S+: cannot write in"),
    # studies and tools
    (
        "speedup-unknown-revision",
        lambda t: cli(speedup_main, "--before", "no-such-rev", "--out", str(t)),
        UsageError,
        r"--before 'no-such-rev': no such git revision",
    ),
    (
        "speedup-option-as-revision",
        lambda t: cli(speedup_main, "--before=--help", "--out", str(t)),
        UsageError,
        r"--before '--help': not a git revision",
    ),
    (
        "speedup-unknown-backbone",
        lambda t: cli(speedup_main, "--before", "HEAD", "--backbones", "resnet", "--out", str(t)),
        UsageError,
        r"--backbones: unknown backbone\(s\) resnet; registered",
    ),
    (
        "filter-stats-dataset",
        lambda t: cli(filter_stats_main, "--dataset", "nope", "--out", str(t)),
        UsageError,
        r"--dataset: unknown dataset 'nope'",
    ),
    (
        "filter-stats-split",
        lambda t: cli(filter_stats_main, "--split", "nope", "--out", str(t)),
        UsageError,
        r"--split 'nope': synth_ho3d has the splits",
    ),
    (
        "margins-store-missing",
        lambda t: cli(margins_main, "ablation_d", "--store", str(t / "nope")),
        UsageError,
        r"--store: '\S+nope': no such folder",
    ),
    (
        "margins-metric-unknown",
        lambda t: cli(
            margins_main,
            "ablation_d",
            "--reference",
            "d=2",
            "--metrics",
            "bogus_mm",
            "--out",
            str(t),
            "--profile",
            "converged",  # the committed records
            "--seeds",
            "3",
        ),
        UsageError,
        r"--metrics: bogus_mm: not a metric of these records",
    ),
    ("ceiling-inputs-none", lambda t: cli(ceiling_main, "--inputs", ",", "--out", str(t)), UsageError, r"--inputs: names nothing"),
    (
        "convergence-tolerance-nan",
        lambda t: cli(convergence_main, "--tolerance", "nan", "--out", str(t)),
        UsageError,
        r"--tolerance: must be a finite number >= 0, got nan",
    ),
    (
        "convergence-override-named",
        lambda t: cli(convergence_main, "--out", str(t), "train.lr=-1"),
        UsageError,
        r"override train\.lr=-1: TrainConfig needs lr > 0",
    ),
    (
        "cost-batch-huge",
        lambda t: cli(cost.main, "--batch", "1000000000"),
        UsageError,
        r"--batch: must be a whole number <= 4096 \(clouds per batch\)",
    ),
    (
        "cost-points-huge",
        lambda t: cli(cost.main, "--hand-points", "1000000000"),
        UsageError,
        r"--hand-points: must be a whole number <= 1000000",
    ),
    (
        "grasp-n-huge",
        lambda t: cli(grasp_main, str(t / "m.ply"), "--n", "1000000000000", "--out", str(t / "g")),
        UsageError,
        r"--n must be at most 1000000",
    ),
    # bench.predict: the rest of its inputs
    (
        "predict-hand-folder",
        lambda t: predict_cmd(t, hand=(t / "hand.d").mkdir() or t / "hand.d"),
        UsageError,
        r"hand\.d: cannot read the hand file",
    ),
    (
        "predict-obj-points-huge",
        lambda t: predict_cmd(t, "--obj-points", "1000000000"),
        UsageError,
        r"--obj-points: must be a whole number <= 1000000",
    ),
    ("predict-seed-huge", lambda t: predict_cmd(t, "--seed", str(2**70)), UsageError, r"--seed: must be a whole number <= 4294967295"),
    ("predict-refine-lr-nan", lambda t: predict_cmd(t, "refine.lr=.nan"), UsageError, r"override lr=nan: RefineConfig\.lr must be finite"),
    (
        "predict-scale-overflow",
        lambda t: predict_cmd(t, "--scale", "1e308"),
        UsageError,
        r"mug\.ply: largest extent \S+ m at scale 1e\+308 is implausible",
    ),
    (
        "predict-checkpoint-missing",
        lambda t: cli(predict.main, *[str(t / "none.pt") if a.endswith("ckpt.pt") else a for a in predict_argv(t)]),
        UsageError,
        r"none\.pt does not exist: --backbone and model\.KEY=VALUE are for a checkpoint file",
    ),
    (
        "mesh-face-out-of-range",
        lambda t: load_mesh(face_out_of_range(t)),
        ValueError,
        r"tri\.ply: faces index vertices 0\.\.99, the mesh has 3",
    ),
    # data.show: a sample's file errors in one line; grasp and pseudo-label folders checked when opened
    (
        "show-contactpose-fits-truncated",
        lambda t: show_real(t, "contactpose", "train", lambda r: _truncate(r / CP_GRASP / "mano_fits_15.json"), 3),
        UsageError,
        r"mano_fits_15\.json: not valid JSON",
    ),
    (
        "show-contactpose-ply-missing",
        lambda t: show_real(t, "contactpose", "train", lambda r: (r / CP_GRASP / "mug.ply").unlink(), 3),
        UsageError,
        r"mug\.ply: no such file",
    ),
    (
        "contactpose-valid-text",
        lambda t: show_real(
            t, "contactpose", "train", _json_edit(f"{CP_GRASP}/annotations.json", lambda d: d["hands"][1].update(valid="yes"))
        ),
        UsageError,
        r"annotations\.json: field 'hands' must be a \[left, right\] list of dicts with 'valid' true or false",
    ),
    (
        "contactpose-betas-implausible",
        lambda t: show_real(
            t, "contactpose", "train", _json_edit(f"{CP_GRASP}/mano_fits_15.json", lambda d: d[1].update(betas=[1e30] * 10)), 3
        ),
        UsageError,
        r"mano_fits_15\.json: field 'betas' holds 1e\+30, expected within ±10",
    ),
    (
        "show-ho3d-meta-evil",
        lambda t: show_real(t, "ho3d", "train", lambda r: (r / "train/MC1/meta/0000.pkl").write_bytes(b"cos\nsystem\n(S'true'\ntR.")),
        UsageError,
        r"0000\.pkl: the pickle refers to os\.system",
    ),
    (
        "ho3d-frame-missing",
        lambda t: show_real(t, "ho3d", "train", lambda r: (r / "train.txt").write_text("MC1/0000\nMC1/0007\n")),
        UsageError,
        r"train\.txt lists MC1/0007, but \S+0007\.pkl is missing",
    ),
    (
        "ho3d-list-not-text",
        lambda t: show_real(t, "ho3d", "train", lambda r: (r / "train.txt").write_bytes(b"\xff\xfe\n")),
        UsageError,
        r"train\.txt: not a text file of SEQ/id lines",
    ),
    (
        "ho3d-list-parent",
        lambda t: show_real(t, "ho3d", "train", lambda r: (r / "train.txt").write_text("../0000\n")),
        UsageError,
        r"train\.txt: line 1 '\.\./0000' is not SEQ/id",
    ),
    (
        "dexycb-serials-number",
        lambda t: show_real(t, "dexycb", "s0_train", _text_edit(DEX_META, "serials:\n- '836212060125'", "serials: 836212060125")),
        UsageError,
        r"meta\.yml: field 'serials' must be a non-empty list",
    ),
    (
        "dexycb-frames-negative",
        lambda t: show_real(t, "dexycb", "s0_train", _text_edit(DEX_META, "num_frames: 3", "num_frames: -1")),
        UsageError,
        r"meta\.yml: field 'num_frames' is -1, expected a whole number >= 1",
    ),
    (
        "dexycb-ids-text",
        lambda t: show_real(t, "dexycb", "s0_train", _text_edit(DEX_META, "ycb_grasp_ind: 1", "ycb_grasp_ind: one")),
        UsageError,
        r"meta\.yml: field 'ycb_grasp_ind' is 'one', expected a whole number",
    ),
    (
        "grasp-folder-splits-null",
        lambda t: show_grasp_folder(t, lambda i: i.update(splits=None)),
        UsageError,
        r"index\.json: field 'splits' is null, expected an object",
    ),
    (
        "grasp-folder-mesh-outside",
        lambda t: show_grasp_folder(t, _traversal),
        UsageError,
        r"index\.json: object 'apple' names mesh '\.\./\.\./\.\./\.\./etc/passwd', which is not a file in",
    ),
    (
        "grasp-folder-hand-ncomps",
        lambda t: show_grasp_folder(t, lambda i: i.update(hand={"model": "synthetic"})),
        UsageError,
        r"index\.json: field 'hand' is .*expected an object \{model, ncomps, flat_hand_mean\}",
    ),
    (
        "grasp-folder-index-not-utf8",
        lambda t: (
            (grasp_folder(t, lambda i: None) / "index.json").write_bytes(b'{"a": "\xff"}')
            and cli(show_main, "folder", "--root", str(t / "g"), "--out", str(t / "s.png"))
        ),
        UsageError,
        r"index\.json: not valid JSON",
    ),
    (
        "pseudo-index-a-list",
        lambda t: (
            (t / "pl").mkdir()
            or (t / "pl" / "index.json").write_text("[1]")
            and cli(show_main, "pseudo_labels", "--root", str(t / "pl"), "--out", str(t / "s.png"))
        ),
        UsageError,
        r"pl/index\.json: expected a JSON object, got list",
    ),
    (
        "show-unknown-dataset",
        lambda t: cli(show_main, "synth_nothing", "--out", str(t / "s.png")),
        UsageError,
        r"unknown dataset 'synth_nothing'",
    ),
]


@pytest.mark.parametrize(("call", "error", "match"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_refused_clearly(tmp_path: Path, call: Callable[[Path], object], error: type[Exception], match: str) -> None:
    with pytest.raises(error, match=match):
        call(tmp_path)


def test_the_corpus_is_large_and_its_ids_unique() -> None:
    assert len(CASES) >= 200 and len({c[0] for c in CASES}) == len(CASES)


def test_refused_commands_write_nothing(tmp_path: Path) -> None:
    """A refused sweep, grasp or predict command leaves its output path as it was, and a folder
    bench.predict did not make keeps its files."""
    out = tmp_path / "out"
    with pytest.raises(UsageError):
        cli(sweep.main, "ablation_d", "--seeds", "0", "--out", str(out))
    with pytest.raises(UsageError):
        cli(grasp_main, str(tmp_path / "m.ply"), "--n", "0", "--out", str(out))
    with pytest.raises(UsageError):
        cli(grasp_main, str(nan_box(tmp_path, float("nan"))), "--n", "2", "--out", str(out))
    with pytest.raises(UsageError):
        predict_cmd(tmp_path, hand=hand_file(tmp_path, transl=[1e30, 0.0, 0.0]), out=str(out))
    assert not out.exists()
    mine = foreign_folder(tmp_path)
    with pytest.raises(UsageError, match="did not make"):
        predict_cmd(tmp_path, out=mine)
    assert [p.name for p in Path(mine).iterdir()] == ["notes.txt"] and (Path(mine) / "notes.txt").read_text() == "my own notes"


def exit_and_stderr(main: Callable[[list[str]], object], argv: list[str]) -> tuple[object, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), pytest.raises(SystemExit) as exit_:
        main(argv)
    return exit_.value.code, err.getvalue()


REFUSALS: dict[str, Callable[[Path], tuple[Callable[[list[str]], object], list[str]]]] = {
    "predict-hand": lambda t: (predict.main, predict_argv(t, hand=hand_file(t, flat_hand_mean="yes"))),
    "predict-checkpoint": lambda t: (predict.main, predict_argv(t, "--backbone", "dgcnn")),
    "grasp-mesh": lambda t: (grasp_main, [str(nan_box(t, float("nan"))), "--n", "2", "--out", str(t / "g")]),
    "grasp-out": lambda t: (grasp_main, [str(mesh_file(t, "cup.stl")), "--n", "2", "--out", locked(t)]),
    "show-index": lambda t: (
        show_main,
        ["folder", "--root", str(grasp_folder(t, lambda i: None)), "--index", "7", "--out", str(t / "s.png")],
    ),
}


STUDIES = ["ceiling", "convergence", "data_scaling", "estimator_fit", "filter_stats", "learnability", "perturb_fit", "power"]
STUDIES += ["thermal_fit", "margins contactpose", "pseudo_quality ho3d", "readout contactpose/x"]


@pytest.mark.parametrize("command", STUDIES)
def test_every_study_refuses_an_unwritable_out_before_any_work(tmp_path: Path, command: str) -> None:
    """What a study writes is checked first, so that it never fails at its first write after hours."""
    module, *argv = command.split()
    main = importlib.import_module(f"bench.studies.{module}").main
    code, err = exit_and_stderr(main, [*argv, "--out", locked(tmp_path)])
    assert code == 2 and err.startswith(f"python -m bench.studies.{module}: error: --out ") and "cannot write in" in err, err


def test_verify_refuses_its_own_store_as_scratch(tmp_path: Path) -> None:
    from bench import verify

    code, err = exit_and_stderr(verify.main, ["--store", str(tmp_path), "--out", str(tmp_path)])
    assert code == 2 and "is the --store itself" in err


@pytest.mark.parametrize("name", REFUSALS)
def test_a_refusal_is_one_line_and_verbose_adds_the_traceback(tmp_path: Path, name: str) -> None:
    """A user error found after parsing: ``prog: error: message`` alone, exit status 2; ``-v``
    prints the traceback before the same line."""
    main, argv = REFUSALS[name](tmp_path)
    code, err = exit_and_stderr(main, argv)
    assert code == 2 and err.startswith("python -m ") and ": error: " in err and err.count("\n") == 1, err
    code, verbose = exit_and_stderr(main, [*argv, "-v"])
    assert code == 2 and "Traceback (most recent call last)" in verbose and verbose.endswith(err)
