"""``python -m bench.studies.learnability``: how much of the contact labels the network's inputs can predict.

A backbone that stays near chance either fails to learn or has nothing to learn. This tells the two
apart with reference predictors that need no training recipe, scored by the trainer's
class-weighted NLL (as `s2contact.train.trainer.contact_nll`, training-set class weights) as a fraction of
chance (ln 10 per term):

- ``mlp: <features>``: a per-point MLP (two hidden layers of 128, ReLU) on standardised features
  of single points (no neighbourhood, no global context), trained with Adam on the points of the
  training set's first ``--train-samples`` samples. Feature groups are `FEATURE_GROUPS`.
- ``hand vertex prior``: for the hand term, the bin histogram of each of the 778 hand vertices over
  the training grasps (what vertex identity alone predicts, whatever the pose).

Sets: ``perturbed`` (the Perturbed ContactPose-like protocol: the input hand is perturbed, the labels
are the true grasp's) and ``contactpose`` (the input is the true grasp). Writes
``<out>/learnability/<set>-<world>.csv``; docs/training.md "Can the inputs predict contact?" quotes it.
"""

from __future__ import annotations

import argparse
import logging
import math
from pathlib import Path

import pandas as pd
import torch
from torch import nn

from bench.core.cli import shared_parser
from bench.core.experiments import SWEEP_PROFILES
from bench.report.tables import write_study
from s2contact.data import SampleDataset, build_dataset
from s2contact.data.batch import BatchConfig, make_batch
from s2contact.data.world import DEFAULT_WORLD
from s2contact.geometry.contact import class_weights, contact_to_class
from s2contact.hand.base import HAND_VERTICES
from s2contact.util.cli import HelpFormatter, parse_with_plugins, positive_int, refuses
from s2contact.util.logs import progress

log = logging.getLogger(__name__)

SETS = {"perturbed": "synth_perturbed_contactpose", "contactpose": "synth_contactpose"}
# columns of [pos (3), feat (25)] (s2contact.data.features): the hand flag goes with every group
FEATURE_GROUPS: dict[str, tuple[int, ...]] = {
    "distance": (3, 5),  # flag, distance to the other entity
    "geometry": (3, 4, 5, 6),  # flag, to-centroid along the normal, distance, nearest vector along the normal
    "all": tuple(range(28)),  # + position in the contact frame and the 21 joint distances
}
Points = tuple[torch.Tensor, torch.Tensor]  # ([pos, feat] (P, 28), class (P,))


def point_table(ds: SampleDataset, samples: int, obj_points: int, seed: int) -> Points:
    """([pos, feat] (P, 28), contact class (P,)) of every network input point of the first `samples`
    samples, `obj_points` object points each (the training draw: random rotation, no jitter)."""
    g = torch.Generator().manual_seed(seed)
    x, y = [], []
    for i in progress(range(min(samples, len(ds))), desc="points", leave=False):
        b = make_batch([ds[i]], BatchConfig.of(obj_points), g)
        x.append(torch.cat([b.pos[0], b.feat[0]], -1))
        y.append(contact_to_class(torch.cat([b.hand_contact[0], b.obj_contact[0]])))
    return torch.cat(x), torch.cat(y)


def _nll_by_term(logp: torch.Tensor, y: torch.Tensor, hand: torch.Tensor, w: torch.Tensor) -> dict[str, float]:
    """Class-weighted NLL / ln 10 of log-probabilities `logp` (P, 10), per term (hand, object)."""
    out = {}
    for term, mask in (("hand", hand), ("object", ~hand)):
        out[f"{term}_nll_over_chance"] = float(nn.functional.nll_loss(logp[mask], y[mask], weight=w)) / math.log(10)
    return out


def mlp_bound(train: Points, test: Points, w: torch.Tensor, cols: tuple[int, ...], steps: int, seed: int) -> dict[str, float]:
    """Train and test NLL of a per-point MLP on the standardised columns `cols`."""
    (xtr, ytr), (xte, yte) = train, test
    mu, sd = xtr.mean(0), xtr.std(0).clamp(min=1e-9)
    a, b = (((x - mu) / sd)[:, list(cols)] for x in (xtr, xte))
    torch.manual_seed(seed)
    net = nn.Sequential(nn.Linear(len(cols), 128), nn.ReLU(), nn.Linear(128, 128), nn.ReLU(), nn.Linear(128, 10))
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    g = torch.Generator().manual_seed(seed)
    for _ in progress(range(steps), desc="mlp", leave=False):
        idx = torch.randint(len(a), (4096,), generator=g)
        loss = nn.functional.cross_entropy(net(a[idx]), ytr[idx], weight=w)  # the trainer's contact_nll on classes
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    with torch.no_grad():
        row = {f"train_{k}": v for k, v in _nll_by_term(net(a).log_softmax(-1), ytr, xtr[:, 3] == 1, w).items()}
        return row | _nll_by_term(net(b).log_softmax(-1), yte, xte[:, 3] == 1, w)


def hand_vertex_prior(train: SampleDataset, test: SampleDataset, samples: int, w: torch.Tensor) -> dict[str, float]:
    """Hand-term NLL of each hand vertex's bin histogram over the training grasps (add-½ smoothed,
    reweighted by the class weights as the loss weighs the bins)."""
    counts = torch.full((HAND_VERTICES, 10), 0.5)
    rows = torch.arange(HAND_VERTICES)
    for i in range(min(samples, len(train))):
        counts[rows, contact_to_class(torch.as_tensor(train[i].hand_contact))] += 1
    post = counts * w
    logp = (post / post.sum(1, keepdim=True)).log()
    nll = [
        float(nn.functional.nll_loss(logp, contact_to_class(torch.as_tensor(test[i].hand_contact)), weight=w))
        for i in range(min(samples, len(test)))
    ]
    return {"hand_nll_over_chance": sum(nll) / len(nll) / math.log(10)}


def probe_inputs(
    name: str, profile: str, train_samples: int, test_samples: int, obj_points: int, steps: int, seed: int = 0, world: str = DEFAULT_WORLD
) -> pd.DataFrame:
    """One row per reference predictor on set `name` (`SETS`) of data profile `profile` in `world`."""
    train, test = (build_dataset(SETS[name], split, profile=profile, world=world) for split in ("train", "test"))
    tr, te = point_table(train, train_samples, obj_points, seed), point_table(test, test_samples, obj_points, seed + 1)
    w = class_weights(torch.bincount(tr[1], minlength=10).clamp(min=1))
    rows = [{"predictor": f"mlp: {group}"} | mlp_bound(tr, te, w, cols, steps, seed) for group, cols in FEATURE_GROUPS.items()]
    rows.append({"predictor": "hand vertex prior"} | hand_vertex_prior(train, test, train_samples, w))
    meta = {"set": name, "world": world, "train_samples": min(train_samples, len(train)), "test_samples": min(test_samples, len(test))}
    return pd.DataFrame([meta | r for r in rows])


@refuses
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m bench.studies.learnability",
        description=__doc__.splitlines()[0],
        formatter_class=HelpFormatter,
        parents=[shared_parser("out", "world", profile={"help": "the sweep profile whose data to use"})],
    )
    ap.add_argument("--set", default="perturbed", choices=sorted(SETS), help="perturbed: a perturbed input hand; contactpose: the truth")
    ap.add_argument("--train-samples", type=positive_int, default=400, help="the training set's first N samples")
    ap.add_argument("--test-samples", type=positive_int, default=200, help="the test set's first N samples")
    ap.add_argument("--obj-points", type=positive_int, default=2048, help="object points per sample")
    ap.add_argument("--steps", type=positive_int, default=600, help="Adam steps of each MLP (batches of 4096 points)")
    args = parse_with_plugins(ap, argv, writes="--out")
    data = SWEEP_PROFILES[args.profile].data
    df = probe_inputs(args.set, data, args.train_samples, args.test_samples, args.obj_points, args.steps, world=args.world)
    path = Path(args.out) / "learnability" / f"{args.set}-{args.world}.csv"
    write_study(df, path, "python -m bench.studies.learnability", argv, digits=3)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
