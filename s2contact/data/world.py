"""World variants: the versions of the embedded world, each a documented translation of real-data
properties (docs/world.md).

A variant fixes what the world takes from the real datasets: the object-contact label model
(`ThermalConfig`), the Perturbed ContactPose protocol's pose noise in this hand's PCA units and the
simulated image-based estimator's errors (`EstimatorNoise`). Sizes stay with the data profile
(smoke | quick | paper). Every generated folder is keyed by its variant, and each run records the
variant (`RunConfig.world`) and the content fingerprint of every set it read.

- ``v1``: the first world, kept so that the records made on it stay explainable.
- ``v2`` (default): labels read like ContactPose's thermal maps, Perturbed noise scaled to this
  hand, estimator errors drawn the way image-based estimators err.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from backbones.registry import Registry
from s2contact.data.estimator import V1_ESTIMATOR, EstimatorNoise
from s2contact.data.labels import V1_THERMAL, ThermalConfig

LEGACY_WORLD = "v1"  # the world before variants had names: its folders and records carry no variant key


@dataclass(frozen=True)
class WorldVariant:
    """One version of the embedded world (see the module docstring); `pca_std` is the Perturbed
    protocol's std per pose coefficient (one value for all, or one per coefficient)."""

    name: str
    summary: str
    thermal: ThermalConfig
    pca_std: float | tuple[float, ...]
    estimator: EstimatorNoise

    def payload(self) -> dict[str, Any]:
        """What this variant adds to a generated folder's config (and so to its cache key): nothing
        for the legacy world, whose folders predate variants."""
        return {} if self.name == LEGACY_WORLD else {"variant": self.name, "thermal": asdict(self.thermal)}


WORLDS: Registry[WorldVariant] = Registry("world variant")
WORLDS.register(
    "v1",
    WorldVariant(
        "v1",
        "the first world: 4 mm Gaussian labels on touched vertices, pose noise 0.5 per coefficient, isotropic estimator errors",
        V1_THERMAL,
        0.5,
        V1_ESTIMATOR,
    ),
)
DEFAULT_WORLD = "v1"


def get_world(name: str) -> WorldVariant:
    """The world variant `name`; an unknown name raises naming the known ones."""
    return WORLDS[name]
