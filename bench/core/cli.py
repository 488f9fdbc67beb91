"""The command-line vocabulary every bench command shares: ``--out``, ``--store``, ``--profile``,
``--world``, ``--seeds``, ``--device`` and ``--backbones`` are defined once here, as a parent parser
(``-q`` / ``-v`` and ``--import`` come from `s2contact.util.cli.parse_with_plugins`). A command
takes the flags it needs and changes only what differs for it, for example the default profile of
a study of the committed tables."""

from __future__ import annotations

import argparse
from typing import Any

from bench.core.experiments import SWEEP_PROFILES
from bench.core.store import REFERENCE_DIR, USER_DIR
from s2contact.data.world import DEFAULT_WORLD, WORLDS
from s2contact.util.cli import bounded_int, device_name, existing_dir, output_dir, refuse, writable_dir

MAX_SEEDS = 1000  # seeds per row: each is a full training


def _shared() -> dict[str, tuple[str, dict[str, Any]]]:
    return {
        "out": (
            "--out",
            {
                "type": output_dir,
                "default": USER_DIR,
                "help": "where the records are and the outputs go (outputs: your own store; results: the reference)",
            },
        ),
        "store": (
            "--store",
            {
                "type": existing_dir,
                "default": REFERENCE_DIR,
                "help": "the store a study reads: its runs/ (records) and models/ (trained networks) (default: results, the reference)",
            },
        ),
        "profile": (
            "--profile",
            {
                "default": "quick",
                "choices": sorted(SWEEP_PROFILES),
                "help": "sweep profile: smoke (CI), quick (minutes), converged (trained where data and steps stop paying), "
                "converged-quick (the tables before issue 26's regeneration), paper",
            },
        ),
        "world": (
            "--world",
            {"default": DEFAULT_WORLD, "choices": list(WORLDS), "help": "world variant of the synthetic sets (s2contact.data.world)"},
        ),
        "seeds": ("--seeds", {"type": bounded_int(1, MAX_SEEDS), "default": 1, "help": "seeds 0 .. N-1 per row"}),
        "device": ("--device", {"type": device_name, "default": "auto", "help": "auto | cpu | cuda | cuda:N"}),
        # read with `backbone_names` after parsing, when --import has registered a plugin's backbones
        "backbones": ("--backbones", {"default": None, "help": "comma-separated registered backbones (default: all)"}),
    }


def backbone_names(text: str | None) -> list[str]:
    """The registered backbones a ``--backbones`` value names, comma-separated (None: all of them);
    ValueError naming the unknown ones, or a value that names none."""
    from backbones import list_backbones

    registered = list_backbones()
    if text is None:
        return list(registered)
    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in registered]
    if unknown or not names:
        what = f"unknown backbone(s) {', '.join(unknown)}" if unknown else f"{text!r} names no backbone"
        raise ValueError(f"--backbones: {what}; registered: {', '.join(registered)}")
    return names


def report_store(ap: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Before a report is made from the records under ``--out``: the folder can be written and holds
    run records; else the command ends with one line (`refuse`)."""
    from pathlib import Path

    out = Path(args.out)
    try:
        writable_dir(out)
        if not any((out / "runs").glob("*/*.json")):
            raise ValueError(f"--out {out}: no run records in {out / 'runs'}; run python -m bench.sweep first, or give --out results")
    except ValueError as err:
        refuse(ap, err, args.verbosity > 0)


def shared_parser(*names: str, **changes: dict[str, Any]) -> argparse.ArgumentParser:
    """A parent parser (``ArgumentParser(parents=[...])``) with the shared flags `names` and those
    named in `changes`, each changed by its dict (``out={"default": None, "help": ...}``)."""
    shared = _shared()
    unknown = sorted((set(names) | set(changes)) - set(shared))
    if unknown:
        raise ValueError(f"unknown shared flag(s) {unknown}; the shared flags are {list(shared)}")
    parent = argparse.ArgumentParser(add_help=False)
    for name in shared:  # one order in every command's --help
        if name in names or name in changes:
            flag, kwargs = shared[name]
            parent.add_argument(flag, **(kwargs | changes.get(name, {})))
    return parent
