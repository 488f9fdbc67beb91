"""Where a sweep stands, read from its store without running anything (``bench.sweep NAME --status``):
each run of the grid recorded (with the commit and CPU that evaluated it), running now (its claim is
held by a sweep), trained (its evaluation still to run), trained as far as an epoch checkpoint, or
not started. A sweep that spans sessions resumes from exactly this state. `time_left` prices what is
still to do (`bench.core.work`) at the unit costs ``bench.studies.power`` measured for the profile."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from filelock import FileLock, Timeout

from bench.core.experiments import Experiment, SweepProfile
from bench.core.runner import model_dir, semi_dir
from bench.core.store import RunSpec, RunStore, short_commit
from bench.core.work import Work, epochs_done, read_units, sweep_parts, sweep_work, units_file
from s2contact.util.io import NotGenerated, cached_only, lock_file

RECORDED, RUNNING, TRAINED, STARTED, PENDING = "recorded", "running", "trained", "started", "pending"


@dataclass(frozen=True)
class RunState:
    """One run of a grid: its state and what says more (the record's commit and CPU, or how far its
    training got)."""

    experiment: str
    name: str
    seed: int
    state: str  # RECORDED; RUNNING (a sweep holds its claim); TRAINED (every stage's checkpoint done,
    # the evaluation not recorded); STARTED (a checkpoint short of that, no sweep on it); PENDING
    detail: str = ""


def _epochs(folder: Path, epochs: int, stage: str) -> tuple[str, bool]:
    """How far the checkpoint in `folder` got (``supervised 4/8 epochs``; "" for none) and whether
    it is complete."""
    done = epochs_done(folder)
    if done is None:
        return "", False
    if isinstance(done, str):
        return f"{stage}: unreadable checkpoint ({done})", False
    return f"{stage} {done}/{epochs} epochs", done >= epochs


def _training(out: Path, spec: RunSpec) -> tuple[str, bool]:
    """How far an unrecorded run's training got, stage by stage, and whether every stage is done
    (a run that trains nothing: "", True)."""
    cfg = spec.config
    if cfg.train is None:
        return "", True
    detail, done = _epochs(model_dir(out, spec), cfg.train.epochs, "supervised")
    if done and cfg.semi is not None and cfg.semi_train is not None:
        semi, done = _epochs(semi_dir(out, spec), cfg.semi_train.epochs, "semi-supervised")
        detail += ", " + (semi or "semi-supervised not started")
    return detail, done


def _claimed(store: RunStore, spec: RunSpec) -> bool:
    """Whether a sweep holds the run's claim now (`RunStore.claim`'s lock, tried without waiting)."""
    path = lock_file(store.path(spec))
    if not path.exists():
        return False
    lock = FileLock(path)
    try:
        lock.acquire(timeout=0)
    except Timeout:
        return True
    lock.release()
    return False


def run_states(exp: Experiment, profile: SweepProfile, seeds: int, out: Path, overrides: dict | None = None) -> list[RunState]:
    """Every run of `exp`'s grid at `profile` and `seeds` with its state in the store under `out`."""
    store, states = RunStore(out / "runs"), []
    for spec in exp.specs(profile, seeds, overrides):
        if store.has(spec):
            r = store.read(spec)
            state, detail = RECORDED, f"{short_commit(r.commit)} on {r.versions.get('cpu_model', 'an unnamed CPU')}"
        else:
            detail, trained = _training(out, spec)
            state = RUNNING if _claimed(store, spec) else TRAINED if trained and detail else STARTED if detail else PENDING
        states.append(RunState(exp.name, spec.name, spec.seed, state, detail))
    return states


def status_lines(states: list[RunState]) -> list[str]:
    """A report: per experiment its recorded share and where the records were evaluated, then one line
    per run not recorded; last the total."""
    lines: list[str] = []
    for name in dict.fromkeys(s.experiment for s in states):
        mine = [s for s in states if s.experiment == name]
        done = [s for s in mine if s.state == RECORDED]
        where = ", ".join(f"{n} at {d}" for d, n in Counter(s.detail for s in done).items())
        lines.append(f"{name}: {len(done)}/{len(mine)} recorded" + (f" ({where})" if where else ""))
        lines += [f"  {s.state:<8} {s.name} seed {s.seed}" + (f": {s.detail}" if s.detail else "") for s in mine if s.state != RECORDED]
    counts = Counter(s.state for s in states)
    rest = ", ".join(f"{counts[k]} {k}" for k in (RUNNING, TRAINED, STARTED, PENDING) if counts[k])
    lines.append(f"in all: {counts[RECORDED]}/{len(states)} recorded" + (f"; {rest}" if rest else ""))
    return lines


def time_left(experiments: list[Experiment], profile: SweepProfile, seeds: int, out: Path, overrides: dict | None = None) -> str:
    """One line: the hours of work the store under `out` still needs, part by part, at the unit
    costs measured for `profile` (or why there is no estimate)."""
    path = units_file(out, profile)
    if not path.is_file():
        return f"time left: no estimate ({path} holds no unit costs; python -m bench.studies.power --profile {profile.name} measures them)"
    try:
        units, where = read_units(path)
    except ValueError as err:
        return f"time left: no estimate ({err})"
    work, unpriced = _countable_work(experiments, profile, seeds, out, overrides)
    if work is None:
        return f"time left: no estimate ({next(iter(unpriced.values()))}; the sweep generates it)"
    try:
        parts = sweep_parts(work, units)
    except KeyError as err:
        return f"time left: no estimate ({path} has no unit {err.args[0]!r})"
    evals = sum(v for k, v in parts.items() if k.startswith("eval "))
    split = ", ".join(f"{k} {parts[k]:.1f}" for k in ("training", "validation", "semi")) + f", evaluations {evals:.1f}"
    line = (
        f"time left: about {sum(parts.values()):.1f} h of work ({split}) at the unit costs of {path} ({where}); "
        "an evaluation kept by a run not yet recorded counts as left"
    )
    missing = {why: [e for e, w in unpriced.items() if w == why] for why in unpriced.values()}
    return line + "".join(f"; not counted: {', '.join(names)} ({why}; the sweep generates it)" for why, names in missing.items())


def _countable_work(
    experiments: list[Experiment], profile: SweepProfile, seeds: int, out: Path, overrides: dict | None
) -> tuple[Work | None, dict[str, str]]:
    """The work left in the experiments that can be counted from the worlds already generated (a
    status runs nothing; None where none can), and for each other experiment the folder it still
    needs: one world not generated yet (e.g. the semi-supervised stage's unlabelled frames) leaves
    the rest of a sweep priced."""

    def count(exps: list[Experiment]) -> Work:
        with cached_only():
            return sweep_work(exps, profile, seeds, overrides, left_in=out)

    try:
        return count(experiments), {}
    except NotGenerated:
        priced, unpriced = [], {}
    for exp in experiments:
        try:
            count([exp])
            priced.append(exp)
        except NotGenerated as err:
            unpriced[exp.name] = str(err)
    return (count(priced) if priced else None), unpriced
