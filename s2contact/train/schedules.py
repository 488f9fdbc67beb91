"""Learning-rate schedules of the trainer, by name (`TrainConfig.lr_schedule`), with linear warm-up.

A schedule maps the global step to a factor of `TrainConfig.lr`; it is a pure function of the step,
so a training resumed from a checkpoint continues on the same curve.

- ``step``: 1, then `lr_decay` from epoch `lr_decay_epoch` on (the paper's constant lr when that is
  None; ContactOpt's ×0.1 after epoch 10).
- ``cosine``: half a cosine from 1 down to `min_lr_ratio` over all the training's steps.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

from backbones.registry import Registry

if TYPE_CHECKING:
    from s2contact.train.trainer import TrainConfig

Schedule = Callable[["TrainConfig", int, int, int], float]  # (cfg, step, steps per epoch, total steps) -> factor
LR_SCHEDULES: Registry[Schedule] = Registry("learning-rate schedule")


def register_schedule(name: str) -> Callable[[Schedule], Schedule]:
    """Decorator: register a learning-rate `Schedule` as `name`, the value ``train.lr_schedule=NAME`` selects."""

    def decorate(fn: Schedule) -> Schedule:
        return LR_SCHEDULES.register(name, fn)

    return decorate


@register_schedule("step")
def step_schedule(cfg: TrainConfig, step: int, steps_per_epoch: int, total: int) -> float:
    decayed = cfg.lr_decay_epoch is not None and step // max(steps_per_epoch, 1) >= cfg.lr_decay_epoch
    return cfg.lr_decay if decayed else 1.0


@register_schedule("cosine")
def cosine_schedule(cfg: TrainConfig, step: int, steps_per_epoch: int, total: int) -> float:
    span = max(total - cfg.warmup_steps, 1)
    t = min(max(step - cfg.warmup_steps, 0) / span, 1.0)
    return cfg.min_lr_ratio + (1.0 - cfg.min_lr_ratio) * 0.5 * (1.0 + math.cos(math.pi * t))


def lr_at(cfg: TrainConfig, step: int, steps_per_epoch: int, total: int) -> float:
    """The learning rate at global `step` (0-based) of a training of `total` steps."""
    warm = min((step + 1) / cfg.warmup_steps, 1.0) if cfg.warmup_steps > 0 else 1.0
    return cfg.lr * warm * LR_SCHEDULES[cfg.lr_schedule](cfg, step, steps_per_epoch, total)
