"""timm-style registry: one decorated factory per backbone name, dataclass configs, clear errors."""

from __future__ import annotations

import dataclasses
import fnmatch
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from .base import PointBackbone
from .head import ContactHeadConfig


@dataclass(frozen=True)
class BackboneSpec:
    """What the registry knows of one name: its factory, config class, defaults and head."""

    name: str
    factory: Callable[[Any], PointBackbone]
    config_cls: type
    head: ContactHeadConfig
    defaults: dict[str, Any] = field(default_factory=dict)

    @property
    def summary(self) -> str:
        return (self.factory.__doc__ or "").strip().splitlines()[0]

    def config_keys(self) -> list[str]:
        return [f.name for f in dataclasses.fields(self.config_cls)]

    def make_config(self, **cfg: Any) -> Any:
        unknown = sorted(set(cfg) - set(self.config_keys()))
        if unknown:
            raise TypeError(
                f"unknown config key(s) {', '.join(map(repr, unknown))} for backbone {self.name!r}; "
                f"valid keys: {', '.join(self.config_keys())}"
            )
        return self.config_cls(**{**self.defaults, **cfg})


_REGISTRY: dict[str, BackboneSpec] = {}


def register_backbone(
    config_cls: type, head: ContactHeadConfig, **defaults: Any
) -> Callable[[Callable[[Any], PointBackbone]], Callable[[Any], PointBackbone]]:
    """Register the decorated factory ``fn(cfg) -> PointBackbone`` under ``fn.__name__``.

    `head` is the contact head that makes backbone + head match the reference network; `defaults`
    override the config class's own defaults for this name (e.g. ``graph="combined"``).
    """

    def decorate(fn: Callable[[Any], PointBackbone]) -> Callable[[Any], PointBackbone]:
        if fn.__name__ in _REGISTRY:
            raise ValueError(f"backbone {fn.__name__!r} is already registered")
        _REGISTRY[fn.__name__] = BackboneSpec(fn.__name__, fn, config_cls, head, dict(defaults))
        return fn

    return decorate


def list_backbones(pattern: str = "*") -> list[str]:
    """Registered names matching a shell-style `pattern`, in registration order."""
    return [n for n in _REGISTRY if fnmatch.fnmatch(n, pattern)]


def get_backbone_spec(name: str) -> BackboneSpec:
    try:
        return _REGISTRY[name]
    except KeyError:
        raise KeyError(f"unknown backbone {name!r}; registered: {', '.join(list_backbones())}") from None


def build_backbone(name: str, **cfg: Any) -> PointBackbone:
    """Build backbone `name` with config overrides `cfg` (unknown keys raise with the valid ones)."""
    spec = get_backbone_spec(name)
    return spec.factory(spec.make_config(**cfg))
