"""``python -m bench.verify [EXPERIMENT ...] [--sample N] [--tolerance T]``: rerun recorded runs here; exit 1 if a metric drifts beyond T.

For each rerun it says how far the metrics drift, what differs between the two machines and whether
any claim's verdict would change.

Each chosen run of the store (``--store``, default ``results``) is executed again from scratch on
this machine into a scratch folder (``--out``: a new or empty folder, or an earlier verify's,
which is emptied first so that nothing of an older code's reruns is reused), with the same config and seed; with ``--trained``
the store's trained networks are copied there first, so the rerun only evaluates them (is an
evaluation reproducible, in minutes instead of hours). Per run it reports
the largest relative drift over the metrics both records have (and which metric), the environment
fields that differ (CPU model, vector ISA, threads, device, package versions: `bench.core.machine`)
and the data fingerprints that differ (`s2contact.data.fingerprint`: a different generated world
explains a drift that no model change does). Then the claims report (`bench.report.claims`) is computed
on the recorded store and on a copy in which the rerun records replace the recorded ones, and any
claim whose verdict changes is listed. Writes ``<out>/verify.csv``.

A metric's drift is relative, ``|recorded − rerun| / |recorded|`` (a metric finite in one record and
not in the other drifts infinitely). The last line is the verdict: ``verify: OK`` with exit status 0
when every shared metric of every rerun is within ``--tolerance`` (default 1e-6), else ``verify:
FAIL`` naming each drifting run and metric (and each recorded metric the rerun no longer produces),
with exit status 1. The default asks for the record
reproduced up to rounding, as a rerun on the machine that made it is (the same metrics bit for bit
between processes, and a smoke training the same checkpoint); a rerun on another machine retrains
and evaluates with other rounding (the quick profile's joint errors moved by up to 0.4 mm), so
state the drift you accept there, e.g. ``--tolerance 0.05`` for 5 %.
"""

from __future__ import annotations

import argparse
import logging
import math
import shutil
import tempfile
from pathlib import Path
from typing import Any

import pandas as pd

from bench.core.cli import shared_parser
from bench.core.configs import dotted
from bench.core.executors import run_and_record
from bench.core.experiments import EXPERIMENTS, SWEEP_PROFILES, get_experiment
from bench.core.machine import current_fields
from bench.core.runner import model_dir
from bench.core.store import RunSpec, RunStore
from bench.report.claims import check_claims
from s2contact.train.trainer import CHECKPOINT
from s2contact.util.cli import non_negative_float, non_negative_int, parse_with_plugins, refuses
from s2contact.util.io import write_text_atomic

log = logging.getLogger(__name__)

DEFAULT_TOLERANCE = 1e-6


def differences(a: dict[str, Any], b: dict[str, Any]) -> list[str]:
    """``key: a -> b`` for every flattened key whose value differs (absent shows as "not recorded")."""
    fa, fb = dotted(a, keep_empty=False), dotted(b, keep_empty=False)
    return [f"{k}: {fa.get(k, 'not recorded')} -> {fb.get(k, 'not recorded')}" for k in sorted(set(fa) | set(fb)) if fa.get(k) != fb.get(k)]


def drifts(recorded: dict[str, float], rerun: dict[str, float]) -> dict[str, float]:
    """|a − b| / max(|a|, 1e-12) of every metric both records have, in name order: infinite where
    one value is finite and the other not, 0 where neither is."""
    out = {}
    for k in sorted(set(recorded) & set(rerun)):
        a, b = recorded[k], rerun[k]
        if not (math.isfinite(a) and math.isfinite(b)):
            out[k] = math.inf if math.isfinite(a) != math.isfinite(b) else 0.0
        else:
            out[k] = abs(a - b) / max(abs(a), 1e-12)
    return out


def largest_drift(recorded: dict[str, float], rerun: dict[str, float]) -> tuple[float, str | None]:
    """(largest of `drifts`, its metric); (0.0, None) when no metric drifts."""
    metric, drift = max(drifts(recorded, rerun).items(), key=lambda kv: kv[1], default=(None, 0.0))
    return (drift, metric) if drift > 0 else (0.0, None)


def beyond(recorded: dict[str, float], rerun: dict[str, float], tolerance: float) -> list[str]:
    """``metric (drift)`` for each shared metric that drifts more than `tolerance`, then ``metric
    (missing from the rerun)`` for each recorded metric the rerun no longer produces. A metric only
    the rerun has is new code, not drift (`main` lists those apart)."""
    drifting = [f"{k} ({d:.3g})" for k, d in drifts(recorded, rerun).items() if d > tolerance]
    return drifting + [f"{k} (missing from the rerun)" for k in sorted(set(recorded) - set(rerun))]


SCRATCH_MARK = ".bench-verify"
SCRATCH = (SCRATCH_MARK, "runs", "models", "evals", "tensorboard", "with_reruns", "verify.csv")  # all a verify writes there


def scratch_folder(out: Path | None) -> Path:
    """The folder the reruns go to, emptied: a new temporary one, or `out` when it is new, empty or
    an earlier verify's (it holds `SCRATCH_MARK` and nothing but `SCRATCH`). An earlier verify's
    networks and evaluations are removed, so that every rerun is this code's; any other folder is
    refused (ValueError), as it may be the user's own store."""
    if out is None:
        out = Path(tempfile.mkdtemp(prefix="s2contact-verify-"))
    elif out.is_dir() and any(out.iterdir()):
        foreign = sorted(p.name for p in out.iterdir() if p.name not in SCRATCH)
        if not (out / SCRATCH_MARK).is_file() or foreign:
            what = f" ({', '.join(foreign[:3])})" if foreign else ""
            raise ValueError(f"--out {out} holds files that bench.verify did not write{what}; give a new or empty folder for its reruns")
        for child in out.iterdir():
            if child.name != SCRATCH_MARK:
                shutil.rmtree(child) if child.is_dir() and not child.is_symlink() else child.unlink()
    out.mkdir(parents=True, exist_ok=True)
    (out / SCRATCH_MARK).write_text("bench.verify's scratch folder: the next verify with this --out empties it\n")
    return out


def verdict(rows: list[dict[str, Any]], tolerance: float) -> tuple[bool, str]:
    """(passed, the one-line verdict) over the `rows` of `main`: which runs drift, in which metrics."""
    failed = [f"{row['run']}: {row['beyond_tolerance']}" for row in rows if row["beyond_tolerance"] != "none"]
    if failed:
        return False, f"verify: FAIL, {len(failed)} of {len(rows)} run(s) drift beyond the tolerance {tolerance:g}: " + "; ".join(failed)
    largest = max(row["largest_drift"] for row in rows)
    return True, f"verify: OK, all {len(rows)} run(s) within the tolerance {tolerance:g} (largest drift {largest:.3g})"


def choose(specs: list[RunSpec], sample: int) -> list[RunSpec]:
    """`sample` runs spread evenly over `specs` (all of them for 0 or more than there are)."""
    if sample <= 0 or sample >= len(specs):
        return specs
    step = len(specs) / sample
    return [specs[int(i * step)] for i in range(sample)]


def copy_trained(store_root: Path, out: Path, spec: RunSpec) -> None:
    """Copy `spec`'s trained model folder (with any semi-supervised stage inside it) from the store
    into `out`, so that running `spec` there loads the recorded network instead of training one."""
    if spec.config.train is None:
        return  # the oracle and untrained rows: nothing was trained
    src = model_dir(store_root, spec)
    if not (src / CHECKPOINT).is_file():
        raise FileNotFoundError(
            f"{src / CHECKPOINT}: the store has no trained network of {spec.run_id}; verify without --trained to train it again"
        )
    shutil.copytree(src, model_dir(out, spec), dirs_exist_ok=True)


def verdict_changes(store_root: Path, scratch_root: Path, reruns: list[dict], profile_name: str, seeds: int) -> list[str]:
    """Claims whose status differs between the recorded store and the store with `reruns` in place."""
    copy = scratch_root / "with_reruns"
    shutil.rmtree(copy, ignore_errors=True)
    shutil.copytree(store_root / "runs", copy / "runs")
    if (store_root / "cost.csv").is_file():
        shutil.copy(store_root / "cost.csv", copy / "cost.csv")
    replaced = RunStore(copy / "runs")
    for record in reruns:
        shutil.copy(RunStore(scratch_root / "runs").path(record.run_id), replaced.path(record.run_id))
    profile = SWEEP_PROFILES[profile_name]
    before = check_claims(store_root, profile, seeds).set_index("key")["status"]
    after = check_claims(copy, profile, seeds).set_index("key")["status"]
    return [f"{claim}: {before[claim]} -> {after.get(claim, 'missing')}" for claim in before.index if before[claim] != after.get(claim)]


@refuses
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m bench.verify",
        description=__doc__.splitlines()[0].replace("``", ""),
        parents=[
            shared_parser(
                "profile",
                "seeds",
                "device",
                "store",
                out={"help": "scratch folder for the reruns (default: a new temporary folder)", "default": None},
                store={"help": "the store whose runs/ holds the records to rerun (default: results, the reference)"},
            )
        ],
    )
    ap.add_argument("experiments", nargs="*", help=f"experiments to verify (default: all): {', '.join(EXPERIMENTS)}")
    ap.add_argument("--sample", type=non_negative_int, default=0, help="rerun this many recorded runs, spread over the grid (0: all)")
    ap.add_argument(
        "--trained", action="store_true", help="re-evaluate the store's trained networks (copied from its models/), not train them again"
    )
    ap.add_argument(
        "--tolerance",
        type=non_negative_float,
        default=DEFAULT_TOLERANCE,
        help=f"largest relative drift |recorded - rerun| / |recorded| a metric may have; beyond it the command fails with "
        f"exit status 1 naming the run and metric (default {DEFAULT_TOLERANCE:g}: reproduced up to rounding, as on the recording "
        "machine; another machine rounds differently, so give e.g. 0.05 there)",
    )
    args = parse_with_plugins(ap, argv, writes="--out")
    try:
        experiments = [get_experiment(n) for n in args.experiments] or list(EXPERIMENTS.values())
    except KeyError as err:
        ap.error(str(err.args[0]))
    if args.out is not None and Path(args.out).resolve() == Path(args.store).resolve():
        ap.error(f"--out {args.out} is the --store itself; the reruns go to a scratch folder, so the records they are compared with stay")
    store = RunStore(args.store / "runs")
    recorded = [s for e in experiments for s in e.specs(SWEEP_PROFILES[args.profile], args.seeds) if store.has(s)]
    if not recorded:
        ap.error(f"no recorded runs of {', '.join(e.name for e in experiments)} at profile {args.profile} in {store.root}")
    try:
        out = scratch_folder(args.out)
    except ValueError as err:
        ap.error(str(err))
    rows, reruns = [], []
    chosen = choose(recorded, args.sample)
    for i, spec in enumerate(chosen, 1):
        log.info("[%d/%d] rerunning %s", i, len(chosen), spec.run_id)
        if args.trained:
            try:
                copy_trained(args.store, out, spec)
            except FileNotFoundError as err:
                ap.error(str(err))
        run_and_record(spec, str(out), args.device)
        old, new = store.read(spec), RunStore(out / "runs").read(spec)
        reruns.append(new)
        drift, metric = largest_drift(old.metrics, new.metrics)
        rows.append(
            {
                "run": spec.run_id,
                "largest_drift": drift,
                "metric": metric,
                "beyond_tolerance": "; ".join(beyond(old.metrics, new.metrics, args.tolerance)) or "none",
                "only_in_rerun": "; ".join(sorted(set(new.metrics) - set(old.metrics))) or "none",
                "environment_differs": "; ".join(differences(current_fields(old.versions), new.versions)) or "none",
                "data_differs": "; ".join(differences(old.extra.data or {}, new.extra.data or {})) or "none",
                "recorded_commit": old.commit,
                "rerun_commit": new.commit,
            }
        )
        log.info("  largest drift %.3g (%s); environment: %s", drift, metric, rows[-1]["environment_differs"])
    df = pd.DataFrame(rows)
    write_text_atomic(out / "verify.csv", df.to_csv(index=False))
    changes = verdict_changes(args.store, out, reruns, args.profile, args.seeds)
    print(df[["run", "largest_drift", "metric"]].to_string(index=False))
    print("claims whose verdict would change: " + ("; ".join(changes) if changes else "none"))
    log.info("wrote %s", out / "verify.csv")
    passed, line = verdict(rows, args.tolerance)
    print(line)
    return 0 if passed else 1


if __name__ == "__main__":
    raise SystemExit(main())
