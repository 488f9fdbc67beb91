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
# ContactOpt's N(0, 0.5²) per MANO coefficient, translated (docs/world.md): 0.9106 x each coefficient's
# spread over the world's grasps, so that the expected start is the paper's 82.947 mm
# (python -m bench.studies.perturb_fit --out results: results/world/perturb_fit.csv)
V2_PCA_STD = (0.6978, 0.4551, 0.4141, 0.2211, 0.2097, 0.1760, 0.0993, 0.1004, 0.0971, 0.0397, 0.0224, 0.0157, 0.0043, 0.0009, 0.0)
WORLDS.register(
    "v2",
    WorldVariant(
        "v2",
        "the faithful world: labels read like ContactPose's thermal maps, Perturbed noise in this hand's units, "
        "estimator errors along the viewing ray and the digits' closing paths",
        ThermalConfig(),
        V2_PCA_STD,
        EstimatorNoise(),
    ),
)
DEFAULT_WORLD = "v2"


def get_world(name: str) -> WorldVariant:
    """The world variant `name`; an unknown name raises naming the known ones."""
    return WORLDS[name]
