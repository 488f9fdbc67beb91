"""bench.studies.readout: the readouts of a network's bin logits, analytically and end to end on a smoke run."""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd
import pytest
import torch
from _helpers import refusal, save_checkpoint

from backbones import CONTACT_BINS, build_contact_model
from bench.core.experiments import SWEEP_PROFILES, get_experiment
from bench.core.runner import model_dir
from bench.core.store import RunStore
from bench.studies import readout
from s2contact.geometry.contact import class_weights
from s2contact.train.trainer import CHECKPOINT


def test_contact_class_is_the_first_bin_read_as_contact() -> None:
    assert readout.CONTACT_CLASS == 5  # centres 0.05 ... 0.95: 0.55 is the first >= 0.5


def test_readouts_of_known_logits() -> None:
    """Logits equal to log w plus a constant are the training frequencies' posterior re-weighted
    back to uniform: P(contact) is exactly the share of contact bins (0.5) and the expected value
    of uniform logits is 0.5; a logit spike over log w picks its bin under the prior correction."""
    log_w = class_weights(torch.tensor([50.0, 20, 10, 5, 4, 3, 3, 2, 2, 1])).log()
    flat = (log_w + 3.0).expand(4, CONTACT_BINS)
    torch.testing.assert_close(readout.contact_probability(flat, log_w), torch.full((4,), 0.5))
    torch.testing.assert_close(readout.READOUTS["expected"](torch.zeros(3, CONTACT_BINS), log_w), torch.full((3,), 0.5))
    spike = log_w + 20.0 * torch.nn.functional.one_hot(torch.tensor([0, 7]), CONTACT_BINS)
    torch.testing.assert_close(readout.READOUTS["prior-corrected argmax"](spike, log_w), torch.tensor([0.05, 0.75]))
    # the plain argmax of the same logits follows the re-weighted prior: the rarest, heaviest bin
    torch.testing.assert_close(readout.READOUTS["argmax"](flat, log_w), torch.full((4,), 0.95))
    assert readout.thresholded(0.4)(flat, log_w).tolist() == [1.0] * 4 and readout.thresholded(0.6)(flat, log_w).tolist() == [0.0] * 4


def test_scores_are_mean_per_sample_prf() -> None:
    """Two samples: a perfect map (F1 1) and one with half its contact missed (precision 1, recall
    0.5, F1 2/3): the means."""
    log_w = torch.zeros(CONTACT_BINS)
    truth = [torch.tensor([1.0, 0.0, 0.0]), torch.tensor([1.0, 1.0, 0.0])]
    sure = torch.zeros(3, CONTACT_BINS)
    sure[0, 9] = sure[1, 0] = sure[2, 0] = 9.0  # contact, none, none
    logits = [sure, sure]
    precision, recall, f1 = readout.scores(logits, truth, readout.READOUTS["argmax"], log_w)
    assert (precision, recall) == (1.0, 0.75) and math.isclose(f1, (1 + 2 / 3) / 2)


@pytest.mark.usefixtures("sweep_cache")
def test_readout_of_a_smoke_run(tmp_path: Path) -> None:
    """End to end on a recorded smoke run of Table 1: one row per readout, the fitted threshold
    from the grid, scores in [0, 1], the CSV written; unknown runs and the oracle are refused."""
    specs = {s.name: s for s in get_experiment("contactpose").specs(SWEEP_PROFILES["smoke"], 1)}
    spec = specs["GCN-Contact"]
    cfg = spec.config
    torch.manual_seed(0)
    save_checkpoint(build_contact_model(cfg.backbone, **cfg.model), model_dir(tmp_path, spec) / CHECKPOINT)
    runs = RunStore(tmp_path / "runs")
    runs.write(spec, {}, {})
    runs.write(specs["ground-truth contact (oracle)"], {}, {})
    argv = [spec.run_id, "--store", str(tmp_path), "--samples", "2", "--fit-samples", "2", "--out", str(tmp_path / "o")]
    assert readout.main(argv) == 0
    df = pd.read_csv(tmp_path / "o" / "readout" / f"{spec.run_id.replace('/', '__')}__perturbed.csv")
    assert list(df["readout"][:3]) == ["argmax", "expected", "prior-corrected argmax"] and len(df) == 4
    fitted = float(df["readout"][3].split("> ")[1].split(" ")[0])
    assert fitted in readout.THRESHOLDS
    assert df[["precision", "recall", "f1"]].apply(lambda c: c.between(0, 1)).all().all() and set(df["samples"]) == {2}
    out = ["--store", str(tmp_path), "--out", str(tmp_path / "o")]
    assert "contactpose/nope-s0-0000000000: no such run recorded in" in refusal(readout.main, ["contactpose/nope-s0-0000000000", *out])
    assert "is the oracle: it has no network" in refusal(readout.main, [specs["ground-truth contact (oracle)"].run_id, *out])
