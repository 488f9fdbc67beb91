"""Training-curve statistics a claim compares (`CURVES`): epochs to converge, the largest rise of the
loss over the semi-supervised stage."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from bench.core.store import RunRecord
from bench.report.claims.verdicts import NotTestable

CONVERGENCE, INSTABILITY = "curve_epochs_to_converge", "curve_semi_max_rise"  # `CURVES`' statistics
CONVERGED_SHARE = 0.95  # "converged": the test-split loss has made this share of its fall from the first epoch to its lowest


def _losses(history: tuple | None) -> list[float]:
    return [float(h.val.get("loss", np.nan)) for h in history or ()]


def epochs_to_converge(record: RunRecord) -> float:
    """Epochs of supervised training until the labelled test-split loss first made `CONVERGED_SHARE`
    of its fall from the first epoch to its lowest: a model's own plateau, whatever its level."""
    loss = _losses(record.extra.history)
    if len(loss) < 2:
        raise NotTestable(f"{record.name!r} seed {record.seed}: its record holds no training curve (2 epochs or more)")
    target = loss[0] - CONVERGED_SHARE * (loss[0] - min(loss))
    return float(next(i for i, v in enumerate(loss, 1) if v <= target))


def semi_max_rise(record: RunRecord) -> float:
    """The largest rise of the labelled test-split loss from one epoch to the next over the
    semi-supervised stage, from the last supervised epoch on (0 where it only falls)."""
    if not record.extra.semi_history:
        raise NotTestable(f"{record.name!r} seed {record.seed}: its record holds no semi-supervised training curve")
    loss = _losses(record.extra.history)[-1:] + _losses(record.extra.semi_history)
    return float(np.max(np.diff(loss), initial=0.0))


CURVES: dict[str, Callable[[RunRecord], float]] = {CONVERGENCE: epochs_to_converge, INSTABILITY: semi_max_rise}
CURVE_NAMES = {CONVERGENCE: "epochs to converge", INSTABILITY: "largest loss rise, semi-supervised stage"}  # as a table prints them
