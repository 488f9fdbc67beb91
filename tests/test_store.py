"""The run store (bench.core.store) and the paper's published numbers (bench.report.published)."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from bench.core.experiments import SWEEP_PROFILES, get_experiment
from bench.core.run_config import RunConfig
from bench.core.store import FORMAT, RecordError, RunRecord, RunSpec, RunStore, git_commit, running_commit, slug
from bench.report import published as pub
from s2contact.train.stages import RunExtra
from s2contact.train.trainer import EpochLog

REPO = Path(__file__).resolve().parent.parent
SEEDS = sorted(Path("/work/shared/seeds").glob("*.txt")) if Path("/work/shared/seeds").is_dir() else []

CONFIG = {
    **get_experiment("ablation_k").specs(SWEEP_PROFILES["smoke"], 1)[1].config.to_json(),
    "model": {"k": 10, "d": 4, "hidden": [64, 128]},
}


def spec(name: str = "K=10", seed: int = 0, config: dict | None = None, experiment: str = "ablation_k") -> RunSpec:
    """A spec with the typed config of the JSON `config` (a smoke K=10 run's by default)."""
    return RunSpec(experiment, name, RunConfig.from_json(CONFIG if config is None else config), seed)


# --- run ids ----------------------------------------------------------------------------------------


def test_run_id_form_and_stability_across_key_order() -> None:
    a = spec()
    reordered = {k: CONFIG[k] for k in reversed(CONFIG)} | {"model": {"hidden": [64, 128], "d": 4, "k": 10}}
    b = spec(config=reordered)
    assert a.run_id == b.run_id
    assert re.fullmatch(r"ablation_k/K10-s0-[0-9a-f]{10}", a.run_id)
    assert spec(config={**CONFIG, "model": {"k": 10, "d": 4, "hidden": (64, 128)}}).run_id == a.run_id  # tuple == list
    assert hash(a) == hash(b) and a == RunSpec("ablation_k", "K=10", RunConfig.from_json(json.loads(json.dumps(CONFIG))), 0)


def test_run_id_stable_across_processes() -> None:
    code = (
        "import json,sys; from bench.core.store import RunSpec; from bench.core.run_config import RunConfig; "
        "print(RunSpec('ablation_k', 'K=10', RunConfig.from_json(json.loads(sys.argv[1])), 0).run_id)"
    )
    ids = set()
    for hashseed in ("1", "2"):
        env = {**os.environ, "PYTHONHASHSEED": hashseed, "PYTHONPATH": str(REPO)}
        out = subprocess.run(
            [sys.executable, "-c", code, json.dumps(CONFIG)], env=env, cwd=REPO, capture_output=True, text=True, check=True
        )
        ids.add(out.stdout.strip())
    assert ids == {spec().run_id}


@pytest.mark.parametrize(
    "change",
    [
        lambda c: c["model"].__setitem__("k", 5),
        lambda c: c["model"].__setitem__("d", 4.0),  # 4 and 4.0 are different configs
        lambda c: c["train"].__setitem__("lr", 1.0001e-3),
        lambda c: c["model"]["hidden"].append(256),
        lambda c: c.__setitem__("data_profile", "quick"),
        lambda c: c["eval"]["refine"].__setitem__("iterations", 7),
        lambda c: c.__setitem__("backbone", "dgcnn"),
    ],
)
def test_run_id_changes_with_any_config_value(change) -> None:
    config = json.loads(json.dumps(CONFIG))
    change(config)
    assert spec(config=config).run_id != spec().run_id


def test_run_id_changes_with_seed_and_spec_is_a_copy() -> None:
    assert spec(seed=1).run_id != spec(seed=0).run_id
    assert spec(seed=1).run_id.startswith("ablation_k/K10-s1-")
    config = json.loads(json.dumps(CONFIG))
    s = spec(config=config)
    before = s.run_id
    config["model"]["k"] = 99  # mutating the caller's dict does not change the spec
    assert s.run_id == before and s.config_json["model"]["k"] == 10
    s.config_json["model"]["k"] = 98  # nor mutating the JSON it hands out
    assert s.run_id == before


def test_spec_rejects_bad_input() -> None:
    typed = RunConfig.from_json(CONFIG)
    with pytest.raises(TypeError, match="not JSON data"):
        RunSpec("ablation_k", "K=10", dataclasses.replace(typed, model={"path": Path("/tmp")}), 0)
    with pytest.raises(TypeError, match="non-string key"):
        RunSpec("ablation_k", "K=10", dataclasses.replace(typed, model={1: "a"}), 0)
    with pytest.raises(TypeError, match="config must be a RunConfig, got dict"):
        RunSpec("ablation_k", "K=10", CONFIG, 0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="experiment"):
        spec(experiment="../escape")
    with pytest.raises(TypeError, match="seed"):
        spec(seed="0")  # type: ignore[arg-type]


def test_slug() -> None:
    assert slug("K=5") == "K5"
    assert slug("K*=10") == "Kstar10"
    assert slug("w/o L_SSIM") == "w-o-L_SSIM"
    assert slug("///") == "run"


# --- store ------------------------------------------------------------------------------------------


def test_write_read_round_trip_and_has(tmp_path: Path) -> None:
    store = RunStore(tmp_path / "runs")
    s = spec()
    assert not store.has(s)
    history = (EpochLog(1, {"loss": 2.0}, {"loss": 2.5}, 0.5),)
    extra = RunExtra(params=7, history=history, resumed_from_epoch=0, data={"synth_contactpose/test": "abc"})
    path = store.write(s, {"joint_mm": 6.5, "mesh_mm": np.float32(6.25), "count": 3}, {"train_s": 12.0}, extra=extra)
    assert path == tmp_path / "runs" / "ablation_k" / f"{s.run_id.split('/')[1]}.json"
    assert path == store.path(s) == store.path(s.run_id)
    assert store.has(s) and store.has(s.run_id)
    rec = store.read(s)
    assert json.loads(path.read_text())["format"] == FORMAT
    assert (rec.experiment, rec.name, rec.seed, rec.run_id) == ("ablation_k", "K=10", 0, s.run_id)
    assert rec.config.to_json() == CONFIG and rec.spec == s
    assert rec.metrics == {"joint_mm": 6.5, "mesh_mm": 6.25, "count": 3.0}
    assert rec.timings == {"train_s": 12.0}
    assert rec.extra == extra and rec.extra.history[0].val == {"loss": 2.5}
    assert store.read(s.run_id) == rec
    assert rec.to_json() == json.loads(path.read_text())  # the typed record is the file
    assert not store.has(spec(seed=1))


def test_versions_commit_finished(tmp_path: Path) -> None:
    store = RunStore(tmp_path)
    store.write(spec(), {"m": 1.0}, {})
    rec = store.read(spec())
    v = rec.versions
    assert set(v) == {
        *("python", "torch", "numpy", "s2contact-bench", "platform", "cpu_count", "device"),
        *("cpu_model", "cpu_isa", "torch_kernels", "kernel_limits", "threads", "packages"),
    }
    assert set(v["kernel_limits"]) == {"ATEN_CPU_CAPABILITY", "MKL_ENABLE_INSTRUCTIONS", "DNNL_MAX_CPU_ISA"}
    assert v["torch"] == torch.__version__ and v["numpy"] == np.__version__
    assert v["threads"] == torch.get_num_threads() and v["torch_kernels"] == torch.backends.cpu.get_cpu_capability()
    assert v["packages"]["torch"] == torch.__version__ and v["packages"]["scipy"] and v["packages"]["trimesh"]
    assert {"point-cloud-utils", "scikit-image", "embreex", "s2contact-bench"} <= set(v["packages"])
    assert v["python"].count(".") == 2 and isinstance(v["cpu_count"], int)
    assert isinstance(v["s2contact-bench"], str) and v["s2contact-bench"]
    assert v["device"] is None or isinstance(v["device"], str)
    assert rec.commit == running_commit()  # this process's code, asked once
    if (Path(__file__).resolve().parents[1] / ".git").exists():  # a checkout (a worktree's .git is a file): a real commit
        assert re.fullmatch(r"[0-9a-f]{40}(\+dirty)?", rec.commit), rec.commit
    assert rec.finished.endswith("+00:00")
    assert git_commit(tmp_path) == "unknown"  # not a git checkout


def test_commit_is_dirty_only_for_changes_to_the_code(tmp_path: Path) -> None:
    """A sweep's own outputs (new records under results/) do not make its commit dirty; a change to
    the package code, staged or not, does."""
    git = lambda *a: subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *a], cwd=tmp_path, check=True, capture_output=True)  # noqa: E731
    git("init", "-q")
    (tmp_path / "s2contact").mkdir()
    (tmp_path / "s2contact" / "a.py").write_text("x = 1\n")
    git("add", "-A")
    git("commit", "-qm", "code")
    head = git_commit(tmp_path)
    assert re.fullmatch(r"[0-9a-f]{40}", head)
    (tmp_path / "results" / "runs").mkdir(parents=True)
    (tmp_path / "results" / "runs" / "r.json").write_text("{}")
    (tmp_path / "README.md").write_text("notes")
    assert git_commit(tmp_path / "results") == head  # outputs and docs: clean, from any folder of the checkout
    (tmp_path / "s2contact" / "new.py").write_text("y = 2\n")
    assert git_commit(tmp_path) == head + "+dirty"  # untracked code
    (tmp_path / "s2contact" / "new.py").unlink()
    (tmp_path / "s2contact" / "a.py").write_text("x = 2\n")
    assert git_commit(tmp_path / "results") == head + "+dirty"  # modified code


def test_records_sorted_and_filtered(tmp_path: Path) -> None:
    store = RunStore(tmp_path)
    specs = [spec("K=5", 1), spec("K=15", 0), spec("K=5", 0), spec("d=4", 0, experiment="ablation_d")]
    for i, s in enumerate(specs):
        store.write(s, {"i": float(i)}, {})
    got = [(r.experiment, r.name, r.seed) for r in store.records()]
    assert got == [("ablation_d", "d=4", 0), ("ablation_k", "K=15", 0), ("ablation_k", "K=5", 0), ("ablation_k", "K=5", 1)]
    assert [r.name for r in store.records("ablation_d")] == ["d=4"]
    assert store.records("nothing_yet") == []
    assert RunStore(tmp_path / "absent").records() == []


def test_remove(tmp_path: Path) -> None:
    store = RunStore(tmp_path)
    s = spec()
    store.write(s, {"m": 1.0}, {})
    store.remove(s)
    assert not store.has(s) and store.records() == []
    store.remove(s)  # nothing there: no error
    with pytest.raises(FileNotFoundError, match=re.escape(str(store.path(s)))):
        store.read(s)


def test_crash_mid_write_leaves_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    store = RunStore(tmp_path)
    old, new = spec("K=5"), spec("K=10")
    store.write(old, {"m": 1.0}, {})
    before = store.path(old).read_bytes()

    def killed(src, dst):  # the temp file is complete, the process dies before the rename
        assert Path(src).is_file() and Path(src).stat().st_size > 0
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "replace", killed)
    with pytest.raises(KeyboardInterrupt):
        store.write(new, {"m": 2.0}, {})  # a new record
    with pytest.raises(KeyboardInterrupt):
        store.write(old, {"m": 3.0}, {})  # replacing an existing one
    monkeypatch.undo()
    assert not store.path(new).exists() and not store.has(new)
    assert store.path(old).read_bytes() == before
    assert sorted(p.name for p in (tmp_path / "ablation_k").iterdir()) == [store.path(old).name]  # no temp left
    assert [r.metrics["m"] for r in store.records()] == [1.0]


def test_stray_temp_file_of_a_hard_kill_is_not_a_record(tmp_path: Path) -> None:
    store = RunStore(tmp_path)
    s = spec()
    path = store.path(s)
    path.parent.mkdir(parents=True)
    (path.parent / f".{path.name}.abc123.tmp").write_text('{"format": "s2con')
    assert not store.has(s)
    assert store.records() == []


def test_corrupt_record_raises_naming_the_file(tmp_path: Path) -> None:
    store = RunStore(tmp_path)
    s, other = spec("K=5"), spec("K=10")
    store.write(s, {"m": 1.0}, {})
    store.write(other, {"m": 1.0}, {})
    path = store.path(s)
    text = path.read_text()
    path.write_text(text[: len(text) // 2])  # truncated
    for call in (lambda: store.read(s), lambda: store.records(), lambda: store.records("ablation_k"), lambda: store.has(s)):
        with pytest.raises(RecordError, match=re.escape(str(path))):
            call()
    assert store.read(other).metrics == {"m": 1.0}  # the others still read
    rec = json.loads(text)
    del rec["metrics"]
    path.write_text(json.dumps(rec))
    with pytest.raises(RecordError, match=r"missing metrics"):
        store.read(s)
    # hand-edited fields of the wrong JSON type: one RecordError naming the file and the field
    for key, value, message in (
        ("eval_sets", [], r"eval_sets"),
        ("set_sizes", [1], r"set_sizes"),
        ("eval_set_refine", [1], r"eval_set_refine"),
    ):
        path.write_text(json.dumps({**rec, "metrics": {"m": 1.0}, "config": {**rec["config"], key: value}}))
        with pytest.raises(RecordError, match=re.escape(str(path)) + ".*" + message):
            store.read(s)
    for key, value, message in (
        ("versions", [1], r"field 'versions' must be a JSON object"),
        ("commit", 7, r"field 'commit' must be a string, got int"),
        ("finished", "yesterday", r"field 'finished' is 'yesterday', not an ISO 8601 time"),
    ):
        path.write_text(json.dumps({**rec, "metrics": {"m": 1.0}, key: value}))
        with pytest.raises(RecordError, match=re.escape(str(path)) + ": " + message):
            store.read(s)
    store.remove(s)  # --prune path: removing a corrupt record works
    assert [r.name for r in store.records()] == ["K=10"]


def test_record_in_wrong_file_is_rejected(tmp_path: Path) -> None:
    store = RunStore(tmp_path)
    a, b = spec("K=5"), spec("K=10")
    store.write(a, {"m": 1.0}, {})
    store.path(b).write_text(store.path(a).read_text())  # copied by hand
    with pytest.raises(RecordError, match="holds run id"):
        store.read(b)


@pytest.mark.parametrize(
    "metrics, match",
    [
        ({"joint": torch.tensor(1.0)}, r"metrics of .*\['joint'\].*torch.*Tensor.*\.item\(\)"),
        ({"joint": "6.5"}, r"\['joint'\] must be a number"),
        ({"joint": True}, r"\['joint'\] must be a number"),
        ({"joint": [1.0]}, r"\['joint'\] must be a number"),
        ({"joint": float("inf")}, r"infinite"),
        ({3: 1.0}, r"non-string key"),
    ],
)
def test_bad_metric_rejected_before_writing(tmp_path: Path, metrics: dict, match: str) -> None:
    store = RunStore(tmp_path / "runs")
    with pytest.raises((TypeError, ValueError), match=match):
        store.write(spec(), metrics, {})
    assert not (tmp_path / "runs").exists()


def test_bad_timing_or_extra_rejected(tmp_path: Path) -> None:
    store = RunStore(tmp_path / "runs")
    with pytest.raises(TypeError, match=r"timings of .*\['train_s'\]"):
        store.write(spec(), {}, {"train_s": np.array([1.0, 2.0])})
    with pytest.raises(TypeError, match=r"extra of .* must be a RunExtra, got dict"):
        store.write(spec(), {}, {}, extra={"model": torch.nn.Linear(1, 1)})  # type: ignore[arg-type]
    with pytest.raises(TypeError, match=r"extra of .*\['data'\]\['a/b'\].*not JSON"):
        store.write(spec(), {}, {}, extra=RunExtra(data={"a/b": torch.nn.Linear(1, 1)}))
    assert not (tmp_path / "runs").exists()


def test_nan_and_none_stored_as_null_read_as_nan(tmp_path: Path) -> None:
    store = RunStore(tmp_path)
    s = spec()
    store.write(
        s,
        {"coverage": float("nan"), "add": None, "joint": np.float64("nan"), "mesh": 5.0},
        {"refine_s": float("nan")},
        extra=RunExtra(per_sample={"contactpose": {"id": ["a", "b"], "joint_mm": [1.0, float("nan")]}}),
    )
    raw = json.loads(store.path(s).read_text())
    assert raw["metrics"] == {"coverage": None, "add": None, "joint": None, "mesh": 5.0}
    assert raw["extra"] == {"per_sample": {"contactpose": {"id": ["a", "b"], "joint_mm": [1.0, None]}}}
    rec = store.read(s)
    assert all(math.isnan(rec.metrics[k]) for k in ("coverage", "add", "joint"))
    assert rec.metrics["mesh"] == 5.0 and math.isnan(rec.timings["refine_s"])
    assert "NaN" not in store.path(s).read_text()  # strict JSON


# --- published numbers ------------------------------------------------------------------------------


def test_published_spot_checks() -> None:
    assert pub.published("table4_ablation").at["K=10", "contactpose_joint"] == 6.691
    assert pub.published("table2_ho3d").at["S2Contact", "add_avg"] == 81.4
    assert pub.published("table5_ablation_ssl").at["w/o L_SSIM", "joint"] == 9.71
    assert pub.published("table3_dexycb").at["semi-supervised", "coverage"] == 9.3
    assert pub.published("table1_contactpose").at["GCN-Contact", "perturbed_joint"] == 29.442
    assert pub.published("table1_contactpose").at["DGCNN", "contactpose_mesh"] == 32.988  # as printed (typo?)
    t2 = pub.published("table2_ho3d")
    assert (t2.at["Initial Pose", "intersection_mean"], t2.at["Initial Pose", "intersection_std"]) == (15.3, 21.1)
    assert math.isnan(t2.at["Liu et al.", "coverage"]) and math.isnan(t2.at["ContactOpt", "add_can"])
    assert pub.published("table4_ablation").at["K*=25", "ho3d_add_avg"] == 69.06


EXPECTED_ROWS = {
    "table1_contactpose": ["Baseline", "DGCNN", "GCN-Contact", "before refinement"],
    "table2_ho3d": ["Initial Pose", "ContactOpt", "Liu et al.", "S2Contact"],
    "table3_dexycb": ["w/o semi-supervised", "semi-supervised"],
    "table4_ablation": ["K=5", "K=10", "K=15", "d=2", "d=4", "d=6", "K*=5", "K*=10", "K*=25"],
    "table5_ablation_ssl": ["w/o semi", "w/ semi", "w/o L_Cham", "w/o L_SDF", "w/o L_cont", "w/o L_SSIM"],
}
HO = ["joint", "mesh", "add_bottle", "add_can", "add_bleach", "add_avg", "coverage", "intersection_mean", "intersection_std"]
EXPECTED_COLUMNS = {
    "table1_contactpose": ["perturbed_joint", "perturbed_mesh", "contactpose_joint", "contactpose_mesh"],
    "table2_ho3d": HO,
    "table3_dexycb": HO,
    "table4_ablation": ["contactpose_joint", "contactpose_mesh", "ho3d_joint", "ho3d_mesh", "ho3d_add_avg"],
    "table5_ablation_ssl": ["joint", "mesh", "add_avg", "coverage", "intersection_mean", "intersection_std"],
}
MISSING = {
    "table2_ho3d": 9,
    "table1_contactpose": 3,
}  # "-" cells: 6 per-object ADD, Liu et al. coverage and intersection (mean, std); the before row's 3


@pytest.mark.parametrize("table", list(pub.PUBLISHED_TABLES))
def test_published_tables_shape(table: str) -> None:
    df = pub.published(table)
    assert list(df.index) == EXPECTED_ROWS[table] and df.index.name == "row"
    assert list(df.columns) == EXPECTED_COLUMNS[table]
    assert df.dtypes.eq(float).all()
    assert int(df.isna().sum().sum()) == MISSING.get(table, 0)
    entries = [p for p in pub.PUBLISHED if p.table == table]
    assert len(entries) == df.size - MISSING.get(table, 0)


def test_unknown_table() -> None:
    with pytest.raises(KeyError, match="table4_ablation"):
        pub.published("table9")


def test_units_and_direction() -> None:
    assert pub.unit("perturbed_joint") == "mm" and pub.unit("ho3d_add_avg") == "%"
    assert pub.unit("intersection_std") == "cm³" and pub.unit("coverage") == "%"
    assert pub.better("joint") == "min" and pub.better("add_bottle") == "max" and pub.better("coverage") == "max"
    assert pub.better("intersection_mean") == "min"


def test_published_internal_consistency() -> None:
    t1, t2, t4, t5 = (pub.published(t) for t in ("table1_contactpose", "table2_ho3d", "table4_ablation", "table5_ablation_ssl"))
    assert list(t1.loc["GCN-Contact", ["contactpose_joint", "contactpose_mesh"]]) == list(
        t4.loc["d=4", ["contactpose_joint", "contactpose_mesh"]]
    )
    assert list(t4.loc["d=4", ["ho3d_joint", "ho3d_mesh", "ho3d_add_avg"]]) == list(t5.loc["w/o semi", ["joint", "mesh", "add_avg"]])
    for col in ("joint", "mesh", "add_avg", "coverage", "intersection_mean", "intersection_std"):
        assert round(t5.at["w/ semi", col], 1) == pytest.approx(t2.at["S2Contact", col])
    for table in ("table2_ho3d", "table3_dexycb"):
        df = pub.published(table).dropna(subset=["add_bottle"])
        mean = df[["add_bottle", "add_can", "add_bleach"]].mean(axis=1)
        assert (mean - df["add_avg"]).abs().max() < 0.05


@pytest.mark.skipif(not SEEDS, reason="the paper's LaTeX (/work/shared/seeds) is not here")
def test_published_matches_the_latex() -> None:
    tex = "\n".join(p.read_text() for p in SEEDS)
    labels = {
        "table1_contactpose": "contactpose",
        "table2_ho3d": "semisupervised",
        "table3_dexycb": "crossdataset",
        "table4_ablation": "ab_graph",
        "table5_ablation_ssl": "ab_ssl",
    }
    for table, label in labels.items():
        start = tex.index(rf"\label{{table:{label}}}")
        body = tex[start : tex.index(r"\end{tabular", start)]
        body = body[body.index(r"\midrule") :]
        cells = [c.replace(r"$\pm$", "±") for c in re.findall(r"\\footnotesize\s*(-|[\d.]+(?:\$\\pm\$[\d.]+)?)", body)]
        grid = pub.PUBLISHED_TABLES[table].grid
        if table == "table1_contactpose":  # printed transposed: dataset rows, model column groups
            mine = [grid[m][i + j] for i in (0, 2) for m in grid for j in (0, 1)]
        else:
            mine = [c for row in grid.values() for c in row]
        assert cells == mine, table


def test_two_sweeps_on_one_store_run_each_run_once(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Two workers given the same run at once: one executes it, the other waits on the run's claim,
    finds the record and does not execute it again."""
    import threading
    import time

    from bench.core import executors

    calls: list[str] = []

    def execute(s: RunSpec, out: Path, device: object, reevaluate: str | None = None) -> tuple[dict, dict, RunExtra]:
        calls.append(s.run_id)
        time.sleep(0.3)
        return {"contactpose_joint_mm": 1.0}, {}, RunExtra()

    monkeypatch.setattr(executors, "execute", execute)
    workers = [threading.Thread(target=executors.run_and_record, args=(spec(), str(tmp_path), "cpu")) for _ in range(2)]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    assert calls == [spec().run_id] and RunStore(tmp_path / "runs").has(spec())
    store = RunStore(tmp_path / "runs")
    with store.claim(spec("K=5")) as todo:
        assert todo
    with store.claim(spec()) as todo:
        assert not todo


def test_records_name_the_commit_of_the_code_that_ran(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A commit made while a sweep runs is not claimed by records of code loaded before it."""
    import bench.core.store as store_mod

    monkeypatch.setattr(store_mod, "git_commit", lambda where=None: "a" * 40)
    store_mod.running_commit.cache_clear()
    try:
        store = RunStore(tmp_path / "runs")
        monkeypatch.setattr(store_mod, "git_commit", lambda where=None: "b" * 40)  # HEAD moves mid-sweep
        one = RunSpec("exp", "row", RunConfig.from_json(CONFIG), 0)
        store.write(one, {"m": 1.0}, {"total_s": 1.0})
        assert store.read(one).commit == "a" * 40
    finally:
        store_mod.running_commit.cache_clear()


def test_every_committed_record_round_trips_as_a_typed_record() -> None:
    """`RunRecord` reads every record under results/runs/ and writes it back as the same JSON, its
    spec gives the run id the record was filed under, and its typed config loses nothing the file
    says (a record older than a config field reads that field's default)."""
    paths = sorted((REPO / "results" / "runs").rglob("*.json"))
    assert paths, "no committed records"
    for path in paths:
        data = json.loads(path.read_text())
        record = RunRecord.from_json(data, path)
        assert record.to_json() == data, path
        assert record.spec.run_id == record.run_id == f"{path.parent.name}/{path.stem}", path
        assert _subset(data["config"], record.config.to_json()), path


def _subset(old: object, new: object) -> bool:
    """Every key of `old` is in `new` with the same value, recursively (lists as sequences)."""
    if isinstance(old, dict):
        return isinstance(new, dict) and all(k in new and _subset(v, new[k]) for k, v in old.items())
    if isinstance(old, list):
        return isinstance(new, list | tuple) and len(old) == len(new) and all(map(_subset, old, new))
    return old == new


def test_an_extra_key_the_record_type_does_not_know_is_refused_by_name(tmp_path: Path) -> None:
    store = RunStore(tmp_path)
    s = spec()
    store.write(s, {"m": 1.0}, {})
    data = json.loads(store.path(s).read_text())
    data["extra"]["curve"] = [1.0]
    store.path(s).write_text(json.dumps(data))
    with pytest.raises(RecordError, match=r"extra has unknown key\(s\) curve"):
        store.read(s)
