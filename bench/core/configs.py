"""Dataclass configs to and from plain JSON data (run records hold configs as JSON), and the one
override dialect: dotted ``KEY=VALUE`` paths into nested frozen dataclasses. A nested dict of
overrides (``{"refine": {"iterations": 5}}``, as experiments write them) is the same thing as its
dotted keys (``refine.iterations=5``), applied and type-checked by the same code."""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Mapping
from typing import Any, TypeVar

from backbones.values import coerce
from s2contact.util.cli import MAX_POINTS

T = TypeVar("T")


def _check_fields(cls: type, keys: typing.Iterable[str], where: str) -> None:
    unknown = sorted(set(keys) - {f.name for f in dataclasses.fields(cls)})
    if unknown:
        raise ValueError(f"{where}: unknown field(s) {', '.join(unknown)}")


INF = math.inf
# (config class name, field) -> (lowest, highest, lowest excluded): the range a value set by an
# override must keep, for the configs whose own __post_init__ does not check it; every float set
# by an override must also be finite
RANGES: dict[tuple[str, str], tuple[float, float, bool]] = {
    ("EvalConfig", "batch_size"): (1, 1 << 16, False),
    **{(c, "obj_points"): (1, MAX_POINTS, False) for c in ("EvalConfig", "TrainConfig", "SemiConfig")},
    ("TrainConfig", "lr_decay_epoch"): (1, INF, False),
    **{("TrainConfig", f): (0, INF, False) for f in ("object_jitter", "hand_weight", "obj_weight")},
    ("SemiConfig", "label_batch_size"): (1, 1 << 16, False),
    **{("SemiConfig", f): (0, INF, False) for f in ("unsup_weight", "consistency_weight")},
    ("SemiConfig", "ema_decay"): (0, 1, False),
    ("RefineConfig", "iterations"): (0, 1_000_000, False),
    ("RefineConfig", "restarts"): (1, 1000, False),
    **{("RefineConfig", f): (0, INF, True) for f in ("lr", "transl_scale", "obj_scale")},
    **{
        ("RefineConfig", f): (0, INF, False)
        for f in ("hand_weight", "penetration_weight", "penetration_margin", "restart_rot_deg", "restart_transl")
    },
    **{("Capsule", f): (0, INF, False) for f in ("top", "bottom")},
    ("Capsule", "radius"): (0, INF, True),
}


def check_range(cls: type, name: str, value: Any) -> None:
    """ValueError unless `value` of field `name` of config `cls` is finite (a float) and within its
    `RANGES` range."""
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"{cls.__name__}.{name} must be finite, got {value}")
    bound = RANGES.get((cls.__name__, name))
    if bound is None or isinstance(value, bool) or not isinstance(value, (int, float)):
        return
    low, high, strict = bound
    if (value <= low if strict else value < low) or value > high:
        want = f"{'>' if strict else '>='} {low:g}" + ("" if math.isinf(high) else f" and <= {high:g}")
        raise ValueError(f"{cls.__name__}.{name} must be {want}, got {value}")


def from_dict(cls: type[T], data: dict[str, Any]) -> T:
    """Rebuild dataclass `cls` from `dataclasses.asdict` output, nested dataclass fields included;
    an unknown key raises naming it."""
    _check_fields(cls, data, cls.__name__)
    hints = typing.get_type_hints(cls)
    values = {k: from_dict(hints[k], v) if dataclasses.is_dataclass(hints[k]) and isinstance(v, dict) else v for k, v in data.items()}
    return cls(**values)


def dotted(nested: Mapping[str, Any], prefix: str = "", keep_empty: bool = True) -> dict[str, Any]:
    """``{"refine": {"iterations": 5}, "lr": 0.1}`` -> ``{"refine.iterations": 5, "lr": 0.1}``. An empty
    mapping stays a value (`keep_empty`: an override that sets ``model={}``) or goes (a record's config
    compared key by key, where ``model: {}`` holds no setting)."""
    out: dict[str, Any] = {}
    for key, value in nested.items():
        if isinstance(value, Mapping) and (value or not keep_empty):
            out |= dotted(value, f"{prefix}{key}.", keep_empty)
        else:
            out[f"{prefix}{key}"] = value
    return out


def set_path(obj: T, path: str, value: Any, key: str | None = None) -> T:
    """`obj` (a frozen dataclass) with the field at the dotted `path` set to `value`, checked
    against the field's type (`backbones.values.coerce`) and by the config's own ``__post_init__``.
    Errors name `key` (the override as the user wrote it; default `path`)."""
    key = key or path
    name, _, rest = path.partition(".")
    _check_fields(type(obj), [name], f"override {key}: {type(obj).__name__}")
    current = getattr(obj, name)
    if rest:
        if not dataclasses.is_dataclass(current):
            raise ValueError(f"override {key}: {type(obj).__name__}.{name} has no fields")
        return dataclasses.replace(obj, **{name: set_path(current, rest, value, key)})
    try:
        typed = coerce(value, typing.get_type_hints(type(obj))[name])
        new = dataclasses.replace(obj, **{name: typed})  # the config's own checks first
        check_range(type(obj), name, typed)
        return new
    except (ValueError, TypeError) as err:  # the checker's message, or the config's __post_init__
        raise ValueError(f"override {key}={value!r}: {err}") from None


def with_overrides(cfg: T, overrides: Mapping[str, Any]) -> T:
    """`cfg` with `overrides` applied: dotted keys, or nested dicts, which are the same keys."""
    for path, value in dotted(overrides).items():
        cfg = set_path(cfg, path, value)
    return cfg
