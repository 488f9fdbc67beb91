"""``python -m bench.studies.readout RUN_ID``: the contact F1 a trained run's network holds under other readouts
than the argmax bin.

The harness reads a contact map as ContactOpt does, the centre of the argmax bin. Trained with the
class-weighted NLL (weights w ∝ 1 / bin frequency), the softmax q estimates the posterior under
*re-weighted* bin frequencies, so its argmax calls contact far more often than it occurs (recall
high, precision low). This scores, on the run's evaluation set and with its own trained network,
the mean per-sample precision, recall and F1 (contact = value >= 0.5, as `s2contact.geometry.metrics.contact_prf`)
of the readouts in `READOUTS`:

- ``argmax``: the harness's readout; ``expected``: the mean bin centre under q;
- ``prior-corrected argmax``: the argmax of ``q / w``, the posterior under the training set's own bin
  frequencies (Bayes' rule undoing the re-weighting);
- ``P(contact) > t``: the prior-corrected probability of a bin at or above 0.5, thresholded at the t
  of `THRESHOLDS` with the best mean F1 on the first ``--fit-samples`` samples of the run's
  *training* set, then applied to the evaluation set (the harness validates on the evaluation set's
  split, so fitting t there would score it on the samples it was fitted on).

Points are drawn with the run's evaluation settings (`EvalConfig.batch_config`) from this tool's own
seed. Writes ``<out>/readout/<experiment>__<run name>__<set>.csv``; README "Can the inputs predict contact?" quotes it.
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from backbones import CONTACT_BINS
from bench.core.cli import shared_parser
from bench.core.run_config import RunConfig
from bench.core.runner import recorded_network
from bench.report.tables import write_study
from s2contact.data import FirstSamples, SampleDataset
from s2contact.data.batch import make_batch
from s2contact.geometry.contact import class_to_contact, class_weights
from s2contact.geometry.metrics import contact_prf
from s2contact.train.trainer import training_histogram
from s2contact.util.cli import HelpFormatter, parse_with_plugins, positive_int, refuses
from s2contact.util.seeding import seed_for, seeded_global_rng

log = logging.getLogger(__name__)

CONTACT_CLASS = int(np.searchsorted(class_to_contact(torch.arange(CONTACT_BINS)).numpy(), 0.5))  # first bin read as contact
THRESHOLDS = tuple(float(t) for t in np.round(np.arange(0.02, 0.51, 0.02), 2))
Readout = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]  # (logits (..., 10), log w (10,)) -> contact (...)


def contact_probability(logits: torch.Tensor, log_w: torch.Tensor) -> torch.Tensor:
    """P(contact >= 0.5) under the prior-corrected posterior ``softmax(logits − log w)``."""
    return (logits.log_softmax(-1) - log_w).softmax(-1)[..., CONTACT_CLASS:].sum(-1)


READOUTS: dict[str, Readout] = {
    "argmax": lambda logits, log_w: class_to_contact(logits.argmax(-1)),
    "expected": lambda logits, log_w: (logits.softmax(-1) * class_to_contact(torch.arange(logits.shape[-1]))).sum(-1),
    "prior-corrected argmax": lambda logits, log_w: class_to_contact((logits.log_softmax(-1) - log_w).argmax(-1)),
}


def thresholded(t: float) -> Readout:
    """The readout ``P(contact) > t``: contact 1 or 0 per point."""
    return lambda logits, log_w: (contact_probability(logits, log_w) > t).float()


def scores(logits: list[torch.Tensor], truth: list[torch.Tensor], readout: Readout, log_w: torch.Tensor) -> tuple[float, float, float]:
    """Mean per-sample (precision, recall, F1) of `readout` over samples' logits (P, 10) and true
    contact (P,)."""
    rows = [contact_prf(readout(x, log_w).numpy(), y.numpy()) for x, y in zip(logits, truth)]
    return tuple(float(v) for v in np.mean(rows, axis=0))  # type: ignore[return-value]


@torch.no_grad()
def predict(model: torch.nn.Module, dataset: SampleDataset, cfg: RunConfig, batch_size: int, seed: int) -> tuple[list, list]:
    """Per sample: the network's logits (778 + M, 10) and the true contact (778 + M,), hand then
    object points, drawn with the run's evaluation settings."""
    g = torch.Generator().manual_seed(seed_for("readout", seed))
    logits, truth = [], []
    for start in range(0, len(dataset), batch_size):
        batch = make_batch([dataset[i] for i in range(start, min(start + batch_size, len(dataset)))], cfg.eval.batch_config(), g)
        if batch.hand_contact is None:
            raise ValueError(f"{dataset!r} has no contact labels: the readouts need the true contact")
        with seeded_global_rng(seed_for("readout network", seed, start), batch.pos.device):
            out = model(batch.pos, batch.feat)
        logits += list(out)
        truth += list(torch.cat([batch.hand_contact, batch.obj_contact], 1))
    return logits, truth


def readout_scores(
    model: torch.nn.Module, cfg: RunConfig, eval_set: str, samples: int | None, fit_samples: int, seed: int = 0
) -> pd.DataFrame:
    """One row per readout: mean precision, recall and F1 on `eval_set`'s samples (the first
    `samples`, or all), the threshold of ``P(contact) > t`` fitted on the first `fit_samples`
    training samples."""
    if eval_set not in cfg.eval_sets:
        raise ValueError(f"the run has no evaluation set {eval_set!r}; it has {', '.join(cfg.eval_sets)}")
    train = cfg.dataset(*cfg.train_set)
    obj_points = (cfg.train or cfg.eval).obj_points  # the trainer's class weights: its own draw size
    log_w = class_weights(training_histogram(train, obj_points)).log()
    test = cfg.dataset(*cfg.eval_sets[eval_set])
    test = test if samples is None else FirstSamples(test, samples)
    model.eval()
    fit_logits, fit_truth = predict(model, FirstSamples(train, fit_samples), cfg, cfg.eval.batch_size, seed + 1)
    fit_p = [contact_probability(x, log_w).numpy() for x in fit_logits]  # once, not per threshold
    best = max(THRESHOLDS, key=lambda t: np.mean([contact_prf((p > t).astype(np.float32), y.numpy())[2] for p, y in zip(fit_p, fit_truth)]))
    logits, truth = predict(model, test, cfg, cfg.eval.batch_size, seed)
    rows = []
    for label, readout in (*READOUTS.items(), (f"P(contact) > {best:g} (fitted on training samples)", thresholded(best))):
        precision, recall, f1 = scores(logits, truth, readout, log_w)
        rows.append({"readout": label, "precision": precision, "recall": recall, "f1": f1})
    share = float(np.mean([float((y >= 0.5).float().mean()) for y in truth]))
    return pd.DataFrame(rows).assign(set=eval_set, samples=len(test), contact_share=share)


@refuses
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m bench.studies.readout",
        description=__doc__.splitlines()[0],
        formatter_class=HelpFormatter,
        parents=[shared_parser("out", "store")],
    )
    ap.add_argument("run", help="a run id of the store, e.g. contactpose/GCN-Contact-s0-2f5d2f672d")
    ap.add_argument("--set", default="perturbed", help="one of the run's evaluation sets")
    ap.add_argument("--samples", type=positive_int, default=None, help="the first N samples of the set (default: all)")
    ap.add_argument("--fit-samples", type=positive_int, default=64, help="training samples the threshold is fitted on")
    args = parse_with_plugins(ap, argv, writes="--out")
    try:
        model, spec = recorded_network(args.store, args.run)
    except ValueError as err:
        ap.error(str(err))
    cfg = spec.config
    df = readout_scores(model, cfg, args.set, args.samples, args.fit_samples, spec.seed).assign(run=args.run)
    stem = f"{args.run.replace('/', '__')}__{args.set}"
    write_study(df, Path(args.out) / "readout" / f"{stem}.csv", "python -m bench.studies.readout", argv, digits=3)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
