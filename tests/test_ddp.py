"""DistributedDataParallel training: two gloo processes agree with one on the same effective batch,
and ``torchrun -m bench.train_row`` trains a run's model."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import torch.multiprocessing as mp

from s2contact.data import build_dataset
from s2contact.geometry.contact import class_weights
from s2contact.train.trainer import SupervisedObjective, TrainConfig, Trainer, load_checkpoint, training_histogram

CFG = TrainConfig(epochs=2, batch_size=4, obj_points=64, max_steps_per_epoch=2)


class PerPoint(torch.nn.Module):
    """A per-point MLP: no BatchNorm and no dropout, so its training does not depend on how the
    batch is split (the networks of the registry have both, see `Trainer`)."""

    def __init__(self) -> None:
        super().__init__()
        self.mlp = torch.nn.Sequential(torch.nn.Linear(28, 32), torch.nn.ReLU(), torch.nn.Linear(32, 10))

    def forward(self, pos: torch.Tensor, feat: torch.Tensor) -> torch.Tensor:
        return self.mlp(torch.cat([pos, feat], -1))


def _train(root: str, folder: str) -> None:
    ds = build_dataset("synth_perturbed_contactpose", "train", profile="smoke", root=root)
    torch.manual_seed(0)
    model = PerPoint()
    objective = SupervisedObjective(class_weights(training_histogram(ds, CFG.obj_points)))
    Trainer(model, CFG, torch.device("cpu"), seed=0, checkpoint_dir=Path(folder)).fit(ds, objective)


def _worker(rank: int, world: int, root: str, folder: str, port: int) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    torch.set_num_threads(1)
    torch.distributed.init_process_group("gloo", rank=rank, world_size=world)
    try:
        _train(root, folder)
    finally:
        torch.distributed.destroy_process_group()


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_two_gloo_processes_agree_with_one(tmp_path: Path) -> None:
    root = str(tmp_path / "cache")
    build_dataset("synth_perturbed_contactpose", "train", profile="smoke", root=root)  # generated once, before the workers
    _train(root, str(tmp_path / "one"))
    mp.spawn(_worker, args=(2, root, str(tmp_path / "two"), _free_port()), nprocs=2, join=True)
    one, two = (load_checkpoint(tmp_path / d / "checkpoint.pt") for d in ("one", "two"))
    for k, v in one["model"].items():
        torch.testing.assert_close(two["model"][k], v, rtol=1e-5, atol=1e-6, msg=k)
    assert [h["train"]["loss"] for h in two["history"]] == pytest.approx([h["train"]["loss"] for h in one["history"]], rel=1e-5)
    assert not torch.equal(one["model"]["mlp.0.weight"], _initial()["mlp.0.weight"])  # it did train


def _initial() -> dict[str, torch.Tensor]:
    torch.manual_seed(0)
    return PerPoint().state_dict()


def test_an_uneven_split_is_refused(tmp_path: Path) -> None:
    from s2contact.data.batch import make_batch

    ds = build_dataset("synth_perturbed_contactpose", "train", profile="smoke", root=tmp_path)
    batch = make_batch([ds[i] for i in range(3)], CFG.batch_config(True))
    objective = SupervisedObjective(class_weights(training_histogram(ds, CFG.obj_points)))
    with pytest.raises(ValueError, match="does not split over 2 processes"):
        objective.shard_losses(PerPoint(), batch, 0, 2)
    whole = objective.losses(PerPoint(), batch)
    torch.manual_seed(0)
    model = PerPoint()
    parts = [objective.shard_losses(model, batch, r, 3) for r in range(3)]  # 3 rows over 3 "processes"
    for k, v in objective.losses(model, batch).items():
        assert sum(p[k] for p in parts).item() / 3 == pytest.approx(v.item(), rel=1e-5), k
    assert set(whole) == {"hand_nll", "obj_nll"}


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("torchrun") is None, reason="torchrun is not on PATH")
def test_torchrun_trains_a_run(tmp_path: Path) -> None:
    env = {**os.environ, "S2CONTACT_CACHE": str(tmp_path / "cache"), "OMP_NUM_THREADS": "1"}
    cmd = [
        shutil.which("torchrun"),
        "--nproc_per_node",
        "2",
        "--master_port",
        str(_free_port()),
        "-m",
        "bench.train_row",
        "ablation_d",
        "--row",
        "d=4",
        "train.max_steps_per_epoch=2",  # the default, given as an override: the same run and folder
        "--profile",
        "smoke",
        "--out",
        str(tmp_path / "out"),
    ]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600, cwd=Path(__file__).resolve().parent.parent)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "d=4: 1 epochs" in done.stderr  # logged (rank 0)
    assert len(list((tmp_path / "out" / "models").glob("gcn_contact-*/checkpoint.pt"))) == 1
    bad = subprocess.run(
        [sys.executable, "-m", "bench.train_row", "ablation_d", "--row", "d=5", "--profile", "smoke"],
        env=env,
        capture_output=True,
        text=True,
    )
    assert bad.returncode != 0 and "no row 'd=5'" in bad.stderr
