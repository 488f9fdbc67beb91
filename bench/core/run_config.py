"""One typed config per run: `RunConfig`, built from an experiment row, a profile and overrides.

The run store hashes `RunConfig.to_json()` into the run id, so a run with overridden settings never
mixes with a default one, and the JSON in each record reads back with `RunConfig.from_json`.
Overrides are ``key=value`` words, as on the command line::

    python -m bench.sweep ablation_k train.epochs=2 model.k=15 refine.iterations=250 data.profile=paper

Keys are ``model.<backbone config key>``, ``train.<field>``, ``eval.<field>``,
``image_eval.<field>``, ``semi.<field>``, ``semi_train.<field>`` (nested fields with more dots:
``semi.filters.chamfer``), ``refine.<field>`` (every refinement of the run: the grasp and image
evaluations and the pseudo-labelling), ``data.profile``, ``data.world`` (the world variant,
`s2contact.data.world`), ``data.set.<dataset>/<split>.profile`` and ``.samples`` (one set at its own
data profile, cut to that many samples spread over it: `SetSize`; rows that do not read the set
keep theirs), and ``data.root.<real dataset>=FOLDER`` (what ``--data NAME=FOLDER`` says):
the real dataset read from FOLDER replaces its synthetic stand-in in every set of the run (training,
validation, evaluation, unlabelled frames). A ``model.*`` key applies to the rows whose backbone has
it. Values are YAML scalars or lists (``0.01``, ``false``, ``[64, 64]``), checked against the
field's type. An unknown key fails with the valid ones. An override of a stage a row does not have
(``train.*`` on the untrained reference, ``semi.*`` on a supervised row) leaves that row alone.
"""

from __future__ import annotations

import argparse
import dataclasses
import typing
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

from backbones import build_backbone, get_backbone_spec
from backbones.registry import check_values
from backbones.values import coerce
from bench.core.configs import from_dict, set_path, with_overrides
from s2contact.data.registry import DATA_PROFILES, SampleDataset, SpreadSamples, build_dataset, list_datasets, real_for
from s2contact.data.world import DEFAULT_WORLD, LEGACY_WORLD, WORLDS
from s2contact.hand import HAND_VERTICES
from s2contact.refine.diffcontact import RefineConfig
from s2contact.refine.evaluate import EvalConfig
from s2contact.train.semi import SemiConfig
from s2contact.train.trainer import TrainConfig


@dataclass(frozen=True)
class SetSize:
    """One set's size where it differs from the run's data profile: built at data `profile` (None:
    the run's) and cut to `samples` spread evenly over it (`SpreadSamples`; None: all of them), so
    a test set can be sized by a power study and the unlabelled frames by what the semi-supervised
    stage needs, independently of the training world."""

    profile: str | None = None
    samples: int | None = None

    def __post_init__(self) -> None:
        if self.profile is not None and self.profile not in DATA_PROFILES:
            raise ValueError(f"set size: profile {self.profile!r} is not a data profile ({', '.join(DATA_PROFILES)})")
        if self.samples is not None and (isinstance(self.samples, bool) or not isinstance(self.samples, int) or self.samples < 1):
            raise ValueError(f"set size: samples must be a whole number of at least 1, got {self.samples!r}")


@dataclass(frozen=True)
class RunConfig:
    """The full config of one run: backbone and its overrides, data, and every stage's settings.

    `eval_sets` maps a table's set name to (dataset, split); the sets in `image_eval_sets` use
    `image_eval` (refining hand and object, hand-object metrics), the others `eval`. `train` is None
    for the untrained reference; `semi` (with `semi_train` and `unlabelled_set`) only for
    semi-supervised rows. `data_roots` maps each real dataset the run reads to its folder.
    """

    backbone: str | None  # None: the oracle (no network; refinement towards the true contact)
    model: Mapping[str, Any]
    data_profile: str
    train_set: tuple[str, str]
    train: TrainConfig | None
    eval: EvalConfig
    eval_sets: Mapping[str, tuple[str, str]]
    image_eval: EvalConfig | None = None
    image_eval_sets: tuple[str, ...] = ()
    eval_set_refine: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)  # set -> RefineConfig overrides
    semi: SemiConfig | None = None
    semi_train: TrainConfig | None = None
    unlabelled_set: tuple[str, str] | None = None
    data_roots: Mapping[str, str] = field(default_factory=dict)
    world: str = DEFAULT_WORLD  # the synthetic sets' world variant (s2contact.data.world)
    set_sizes: Mapping[str, SetSize] = field(default_factory=dict)  # "dataset/split" -> its own size

    def dataset(self, name: str, split: str) -> SampleDataset:
        """One of the run's sets: synthetic at the run's data profile (or the set's own, `set_sizes`)
        and world, real from its root; cut to the set's `samples` where given."""
        size = self.set_sizes.get(set_key(name, split), SetSize())
        ds = build_dataset(name, split, profile=size.profile or self.data_profile, root=self.data_roots.get(name), world=self.world)
        return ds if size.samples is None else SpreadSamples(ds, size.samples)

    def datasets(self) -> list[tuple[str, str]]:
        """Every (dataset, split) the run reads, training and validation sets included."""
        out = list(self.eval_sets.values()) + ([self.unlabelled_set] if self.unlabelled_set else [])
        if self.train is not None:
            out += [self.train_set, (self.train_set[0], VAL_SPLIT)]
        return list(dict.fromkeys(out))

    def eval_config(self, set_name: str) -> EvalConfig:
        """The evaluation settings of one of the run's sets (image-based ones for image sets), with
        the set's own refinement overrides (`eval_set_refine`) on top."""
        if set_name in self.image_eval_sets:
            assert self.image_eval is not None
            base = self.image_eval
        else:
            base = self.eval
        refine = self.eval_set_refine.get(set_name)
        return replace(base, refine=with_overrides(base.refine, dict(refine))) if refine else base

    def check_points(self) -> None:
        """The network's neighbourhood fits the run's smallest cloud (the hand's vertices and the
        object points of each stage), so ``model.k=100000`` fails before any work, naming the key."""
        if self.backbone is None:
            return
        need = build_backbone(self.backbone, **self.model).min_points
        stages = {"train": self.train, "semi_train": self.semi_train, "eval": self.eval, "image_eval": self.image_eval}
        for name, stage in stages.items():
            if stage is not None and HAND_VERTICES + stage.obj_points < need:
                keys = ", ".join(f"model.{k}={v}" for k, v in self.model.items()) or "its defaults"
                raise ValueError(
                    f"{self.backbone} with {keys} needs clouds of at least {need} points (its K-NN neighbourhood); "
                    f"{name} gives {HAND_VERTICES} hand + {stage.obj_points} object points ({name}.obj_points)"
                )

    def to_json(self) -> dict[str, Any]:
        """Plain JSON data (the run store's hash input); stages a run does not have are left out, and
        so is the world of the legacy variant, so records made before worlds had names keep their ids."""
        out: dict[str, Any] = {
            "backbone": self.backbone,
            "model": dict(self.model),
            "data_profile": self.data_profile,
            "train_set": list(self.train_set),
            "train": None if self.train is None else asdict(self.train),
            "eval": asdict(self.eval),
            "eval_sets": {k: list(v) for k, v in self.eval_sets.items()},
        }
        if self.image_eval is not None:
            out["image_eval"] = asdict(self.image_eval)
            out["image_eval_sets"] = list(self.image_eval_sets)
        if self.eval_set_refine:
            out["eval_set_refine"] = {k: dict(v) for k, v in self.eval_set_refine.items()}
        if self.semi is not None:
            out["semi"] = asdict(self.semi)
            out["semi_train"] = None if self.semi_train is None else asdict(self.semi_train)
            out["unlabelled_set"] = None if self.unlabelled_set is None else list(self.unlabelled_set)
        if self.data_roots:
            out["data_roots"] = dict(self.data_roots)
        if self.world != LEGACY_WORLD:
            out["world"] = self.world
        if self.set_sizes:
            out["set_sizes"] = {k: asdict(v) for k, v in sorted(self.set_sizes.items())}
        return out

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> RunConfig:
        """A record's config back as a `RunConfig`; unknown or missing keys raise naming them."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"run config: unknown key(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
        required = {"backbone", "model", "data_profile", "train_set", "train", "eval", "eval_sets"}
        missing = sorted(required - set(data))
        if missing:
            raise ValueError(f"run config: missing key(s) {', '.join(missing)}")

        def stage(cls_: type, key: str) -> Any:
            return None if data.get(key) is None else from_dict(cls_, data[key])

        def pair(key: str) -> tuple[str, str] | None:
            return None if data.get(key) is None else tuple(data[key])

        def mapping(key: str) -> dict[str, Any]:
            value = {} if data.get(key) is None else data[key]
            if not isinstance(value, dict):
                raise ValueError(f"run config: field {key!r} must be a JSON object, got {type(value).__name__}")
            return value

        return cls(
            backbone=data["backbone"],
            model=dict(mapping("model")),
            data_profile=data["data_profile"],
            train_set=pair("train_set"),
            train=stage(TrainConfig, "train"),
            eval=from_dict(EvalConfig, data["eval"]),
            eval_sets={k: tuple(v) for k, v in mapping("eval_sets").items()},
            image_eval=stage(EvalConfig, "image_eval"),
            image_eval_sets=tuple(data.get("image_eval_sets") or ()),
            eval_set_refine={k: dict(v) for k, v in mapping("eval_set_refine").items()},
            semi=stage(SemiConfig, "semi"),
            semi_train=stage(TrainConfig, "semi_train"),
            unlabelled_set=pair("unlabelled_set"),
            data_roots=dict(mapping("data_roots")),
            world=data.get("world", LEGACY_WORLD),
            set_sizes={k: from_dict(SetSize, v) for k, v in mapping("set_sizes").items()},
        )

    def with_overrides(self, overrides: Mapping[str, Any]) -> RunConfig:
        """This config with `overrides` (key -> value, see the module docstring) applied."""
        cfg = self
        for key, value in overrides.items():
            cfg = _apply(cfg, key, value)
        return cfg


VAL_SPLIT = "test"  # validated each epoch on the training set's test split, as ContactOpt does
DATA_ROOT = "data.root."  # data.root.<real dataset>=FOLDER
DATA_SET = "data.set."  # data.set.<dataset>/<split>.<profile|samples>=VALUE


def set_key(name: str, split: str) -> str:
    """The `RunConfig.set_sizes` key of a (dataset, split)."""
    return f"{name}/{split}"


STAGES: dict[str, type] = {
    "train": TrainConfig,
    "eval": EvalConfig,
    "image_eval": EvalConfig,
    "semi": SemiConfig,
    "semi_train": TrainConfig,
}


def parse_overrides(words: Sequence[str]) -> dict[str, Any]:
    """``["train.lr=0.01", "model.k=15"]`` -> ``{"train.lr": 0.01, "model.k": 15}`` (YAML values);
    every key is checked (`check_key`) so a typo fails before any run."""
    out: dict[str, Any] = {}
    for word in words:
        key, sep, text = word.partition("=")
        if not sep or not key:
            raise ValueError(f"override {word!r} is not key=value (e.g. train.epochs=2)")
        try:
            value = yaml.safe_load(text) if text else ""
        except yaml.YAMLError as err:
            raise ValueError(f"override {word!r}: the value is not YAML ({err})") from None
        check_key(key)
        out[key] = value
    return out


def add_run_arguments(ap: argparse.ArgumentParser) -> None:
    """The run-config arguments every run command takes: ``KEY=VALUE`` overrides and ``--data``."""
    ap.add_argument(
        "overrides", nargs="*", metavar="KEY=VALUE", help="override run settings, e.g. train.epochs=2 model.k=15 (bench.core.run_config)"
    )
    ap.add_argument(
        "--data",
        action="append",
        default=[],
        metavar="NAME=FOLDER",
        help=f"read the real dataset NAME ({', '.join(real_datasets())}) from FOLDER in place of its synthetic stand-in (repeatable)",
    )


def run_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The overrides of parsed `add_run_arguments` arguments; ``--data NAME=FOLDER`` becomes
    ``data.root.NAME=FOLDER`` (the folder must exist)."""
    overrides = parse_overrides(args.overrides)
    for word in args.data:
        name, sep, folder = word.partition("=")
        if not sep or not name or not folder:
            raise ValueError(f"--data {word!r} is not NAME=FOLDER (e.g. --data ho3d=/data/HO3D_v2)")
        if name not in real_datasets():
            known = ", ".join(real_datasets())
            raise ValueError(f"--data {word!r}: no synthetic set stands in for {name!r}; the real datasets are {known}")
        if not Path(folder).expanduser().is_dir():
            raise ValueError(f"--data {word!r}: {folder} is not a folder")
        overrides[DATA_ROOT + name] = folder
    return overrides


def check_real_data(configs: Sequence[RunConfig], overrides: Mapping[str, Any]) -> None:
    """Before any work: every ``data.root.*`` is read by some run, MANO is found, and every real set
    the runs read opens (its loader checks the layout) and is not empty."""
    roots = {k.removeprefix(DATA_ROOT) for k in overrides if k.startswith(DATA_ROOT)}
    used = {name for cfg in configs for name in cfg.data_roots}
    unused = sorted(roots - used)
    if unused:
        raise ValueError(f"--data {unused[0]}=...: no run of this command reads a {unused[0]} stand-in")
    if not used:
        return
    from s2contact.hand.mano import resolve_mano_path

    try:
        resolve_mano_path(None)
    except FileNotFoundError as err:
        raise ValueError(f"real data ({', '.join(sorted(used))}) needs MANO for its hands and for refinement: {err}") from None
    sets = {(name, split, cfg.data_roots[name]): cfg for cfg in configs for name, split in cfg.datasets() if name in cfg.data_roots}
    for (name, split, root), cfg in sets.items():
        try:
            ds = cfg.dataset(name, split)
        except (OSError, ValueError, KeyError) as err:
            raise ValueError(f"--data {name}={root}: split {split!r} does not open: {err}") from None
        if len(ds) == 0:
            raise ValueError(f"--data {name}={root}: split {split!r} has no samples")


def valid_keys() -> list[str]:
    """Every override key but ``model.*`` (which depends on the backbone)."""
    keys = ["data.profile", "data.world"] + [DATA_ROOT + name for name in real_datasets()]
    keys += [f"{DATA_SET}<dataset>/<split>.{f.name}" for f in dataclasses.fields(SetSize)]
    for section, cls in STAGES.items():
        keys += [f"{section}.{k}" for k in _field_paths(cls)]
    keys += [f"refine.{k}" for k in _field_paths(RefineConfig)]
    return keys


def real_datasets() -> list[str]:
    """The real datasets a run can read in place of a synthetic stand-in (``data.root.*``)."""
    return sorted({r for name in list_datasets("synthetic") if (r := real_for(name)) is not None})


def check_key(key: str) -> None:
    """Raise naming the valid keys when `key` is no override key."""
    section, _, rest = key.partition(".")
    if section == "model" and rest:
        return  # checked against each row's backbone when applied
    if key.startswith(DATA_SET):
        _check_set_key(key)
        return
    if key not in valid_keys():
        near = [k for k in valid_keys() if k.startswith(f"{section}.")] or valid_keys()
        raise ValueError(f"unknown override {key!r}; valid keys: model.<backbone config key>, {', '.join(near)}")


def _check_set_key(key: str) -> None:
    """``data.set.<dataset>/<split>.<field>``: a registered dataset and a `SetSize` field."""
    pair, _, name = key.removeprefix(DATA_SET).rpartition(".")
    dataset, sep, split = pair.partition("/")
    fields_ = [f.name for f in dataclasses.fields(SetSize)]
    if not sep or not split or name not in fields_:
        example = f"{DATA_SET}synth_ho3d/train.profile=paper"
        raise ValueError(f"override {key!r} is not {DATA_SET}<dataset>/<split>.<{'|'.join(fields_)}> (e.g. {example})")
    if dataset not in list_datasets():
        raise ValueError(f"override {key!r}: no dataset {dataset!r}; registered: {', '.join(list_datasets())}")


def check_model_keys(overrides: Mapping[str, Any], backbones: Sequence[str]) -> None:
    """Every ``model.<key>`` override must be a config key of at least one of `backbones` (the
    rows of an experiment; rows whose backbone lacks it keep their config)."""
    for key in overrides:
        section, _, rest = key.partition(".")
        if section == "model" and not any(rest in get_backbone_spec(b).config_keys() for b in backbones):
            keys = sorted({k for b in backbones for k in get_backbone_spec(b).config_keys()})
            raise ValueError(f"unknown override {key!r} for backbone(s) {', '.join(sorted(set(backbones)))}; their keys: {', '.join(keys)}")


def _field_paths(cls: type, prefix: str = "") -> list[str]:
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        if dataclasses.is_dataclass(hints[f.name]):
            out += _field_paths(hints[f.name], f"{prefix}{f.name}.")
        else:
            out.append(f"{prefix}{f.name}")
    return out


Override = typing.Callable[[RunConfig, str, str, Any], RunConfig]
"""Applies one override: (config, the key, the key after its family's prefix, the value) -> config."""


def override_family(key: str) -> str | None:
    """The `OVERRIDES` entry that applies `key`: the longest whole key or dotted prefix it matches."""
    matches = [p for p in OVERRIDES if key == p or (p.endswith(".") and key.startswith(p))]
    return max(matches, key=len, default=None)


def _apply(cfg: RunConfig, key: str, value: Any) -> RunConfig:
    """`cfg` with one override, applied by its `override_family`."""
    prefix = override_family(key)
    if prefix is None:
        check_key(key)  # raises naming the valid keys
        raise AssertionError(f"override {key!r} passed check_key but no family applies it")
    return OVERRIDES[prefix](cfg, key, key.removeprefix(prefix), value)


def _apply_model(cfg: RunConfig, key: str, rest: str, value: Any) -> RunConfig:
    """``model.<key>``: a config key of the row's backbone, coerced and checked."""
    if cfg.backbone is None:  # the oracle has no network
        return cfg
    spec = get_backbone_spec(cfg.backbone)
    if rest not in spec.config_keys():  # another row's backbone has it (`check_model_keys`)
        return cfg
    value = _coerce(value, typing.get_type_hints(spec.config_cls)[rest], key)
    check_values(spec.config_cls, {rest: value}, f"override {key}")
    return dataclasses.replace(cfg, model={**cfg.model, rest: value})


def _apply_set_size(cfg: RunConfig, key: str, rest: str, value: Any) -> RunConfig:
    """``data.set.<dataset>/<split>.<field>``: one set's `SetSize`, on rows that read that set."""
    pair, _, name = rest.rpartition(".")
    if pair not in {set_key(*p) for p in cfg.datasets()}:  # a set this row does not read
        return cfg
    try:
        size = replace(cfg.set_sizes.get(pair, SetSize()), **{name: value})
    except ValueError as err:
        raise ValueError(f"override {key}={value!r}: {str(err).removeprefix('set size: ')}") from None
    return dataclasses.replace(cfg, set_sizes={**cfg.set_sizes, pair: size})


def _choice(name: str, allowed: Sequence[str], what: str) -> Override:
    """An override of the field `name` to one of `allowed` (`what` names them in the error)."""

    def apply(cfg: RunConfig, key: str, rest: str, value: Any) -> RunConfig:
        if value not in allowed:
            raise ValueError(f"override {key}={value!r}: the {what} are {', '.join(allowed)}")
        return dataclasses.replace(cfg, **{name: value})

    return apply


def _apply_refine(cfg: RunConfig, key: str, rest: str, value: Any) -> RunConfig:
    """``refine.<field>``: every refinement of the run (the evaluations and the pseudo-labelling)."""
    stages = [s for s in ("eval", "image_eval", "semi") if getattr(cfg, s) is not None]
    return dataclasses.replace(cfg, **{s: set_path(getattr(cfg, s), f"refine.{rest}", value, key) for s in stages})


def _stage(section: str) -> Override:
    """``<section>.<field>``: a field of one stage's config; rows without the stage keep theirs."""

    def apply(cfg: RunConfig, key: str, rest: str, value: Any) -> RunConfig:
        check_key(key)
        current = getattr(cfg, section)
        if current is None:  # the row has no such stage (untrained reference, supervised row)
            return cfg
        return dataclasses.replace(cfg, **{section: set_path(current, rest, value, key)})

    return apply


OVERRIDES: dict[str, Override] = {
    "model.": _apply_model,
    DATA_ROOT: lambda cfg, key, rest, value: _with_root(cfg, rest, value),
    DATA_SET: _apply_set_size,
    "data.profile": _choice("data_profile", DATA_PROFILES, "data profiles"),
    "data.world": _choice("world", WORLDS, "world variants"),
    "refine.": _apply_refine,
    **{f"{section}.": _stage(section) for section in STAGES},
}
"""The override families by key prefix (ending in a dot) or whole key; the longest match applies."""


def _with_root(cfg: RunConfig, real: str, root: Any) -> RunConfig:
    """`cfg` reading the real dataset `real` from folder `root` wherever it used its stand-in."""
    if not isinstance(root, str) or not root:
        raise ValueError(f"override {DATA_ROOT}{real}={root!r}: expected a folder")
    swap = lambda pair: (real, pair[1]) if pair is not None and real_for(pair[0]) == real else pair  # noqa: E731
    used = [pair for pair in (cfg.train_set, *cfg.eval_sets.values(), cfg.unlabelled_set) if swap(pair) != pair]
    if not used:  # the row has no set of that kind
        return cfg
    return dataclasses.replace(
        cfg,
        train_set=swap(cfg.train_set),
        eval_sets={k: swap(v) for k, v in cfg.eval_sets.items()},
        unlabelled_set=swap(cfg.unlabelled_set),
        data_roots={**cfg.data_roots, real: str(Path(root).expanduser().resolve())},
    )


def _coerce(value: Any, hint: Any, key: str) -> Any:
    """`value` as the type `hint` wants (`backbones.values.coerce`); else a ValueError naming `key`."""
    try:
        return coerce(value, hint)
    except ValueError as err:
        raise ValueError(f"override {key}={value!r}: {err}") from None


__all__ = [
    "DATA_ROOT",
    "OVERRIDES",
    "STAGES",
    "VAL_SPLIT",
    "RunConfig",
    "add_run_arguments",
    "check_real_data",
    "run_overrides",
    "check_key",
    "check_model_keys",
    "override_family",
    "parse_overrides",
    "real_datasets",
    "valid_keys",
]
