"""bench.core.run_config: one typed config per run, overrides that change it and its run id, clear errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bench import sweep
from bench.core.experiments import EXPERIMENTS, SWEEP_PROFILES, get_experiment
from bench.core.run_config import OVERRIDES, RunConfig, override_family, parse_overrides, valid_keys
from bench.core.store import RunStore

pytestmark = pytest.mark.usefixtures("sweep_cache")


@pytest.mark.parametrize("profile", sorted(SWEEP_PROFILES))
def test_every_run_config_round_trips_through_json(profile: str) -> None:
    """to_json(from_json(x)) == x for every row of every experiment: the run ids do not move."""
    for exp in EXPERIMENTS.values():
        for spec in exp.specs(SWEEP_PROFILES[profile], 1):
            assert RunConfig.from_json(spec.config_json).to_json() == json.loads(json.dumps(spec.config_json))


def test_committed_records_are_all_read_by_the_current_experiments() -> None:
    """Every record under results/runs is read by its experiment's default grid at the profile it was
    made at (quick, converged-quick with up to 3 seeds, or the regeneration's converged with 3): by its
    own run id, or, written before the world variants and the `fine` preset changed the ids, as the
    record of its row and seed (`matching_records`). The one exception is a record the regeneration
    has superseded: its row and seed have a record under today's `converged` run id, and it stays
    until the regenerated tables replace the committed tables it is behind."""
    from bench.core.recorded import matching_records

    store = RunStore(Path(__file__).resolve().parents[1] / "results" / "runs")
    grids = ((SWEEP_PROFILES["quick"], 1), (SWEEP_PROFILES["converged-quick"], 3), (SWEEP_PROFILES["converged"], 3))
    read = {
        r.run_id
        for e in EXPERIMENTS
        for profile, seeds in grids
        for rows in matching_records(store, e, profile, seeds).rows.values()
        for r in rows
    }
    regenerated = {
        (e, s.name, s.seed) for e in EXPERIMENTS for s in get_experiment(e).specs(SWEEP_PROFILES["converged"], 3) if store.has(s)
    }
    unread = {r.run_id for e in EXPERIMENTS for r in store.records(e) if r.run_id not in read and (e, r.name, r.seed) not in regenerated}
    assert read and not unread, sorted(unread)[:5]


def test_overrides_change_the_config_and_the_run_id() -> None:
    exp, quick = get_experiment("ho3d"), SWEEP_PROFILES["quick"]
    words = [
        "train.lr=0.01",
        "model.k=15",
        "refine.iterations=250",
        "semi.filters.chamfer=false",
        "data.profile=paper",
        "eval.batch_size=8",
    ]
    default, changed = exp.specs(quick, 1)[2], exp.specs(quick, 1, parse_overrides(words))[2]
    assert default.name == changed.name == "S2Contact" and default.run_id != changed.run_id
    c = changed.config
    assert exp.specs(quick, 1, parse_overrides(words))[0].config.model == {}  # PointNet++ has no k
    assert (c.train.lr, c.model["k"], c.data_profile, c.eval.batch_size, c.semi.filters.chamfer) == (0.01, 15, "paper", 8, False)
    assert c.eval.refine.iterations == c.image_eval.refine.iterations == c.semi.refine.iterations == 250
    assert isinstance(exp.specs(quick, 1, parse_overrides(["model.xyz_channels=[32, 32]"]))[0].config.model, dict)
    same = exp.specs(quick, 1, parse_overrides([f"train.lr={quick.train.lr}"]))
    assert [s.run_id for s in same] == [s.run_id for s in exp.specs(quick, 1)]  # the default spelled out is the default run


def test_overrides_leave_rows_without_the_stage_alone() -> None:
    exp, quick = get_experiment("ablation_k"), SWEEP_PROFILES["quick"]
    specs = {s.name: s for s in exp.specs(quick, 1, parse_overrides(["train.epochs=1", "semi.ema_decay=0.5"]))}
    assert specs["untrained K=10"].config.train is None
    assert specs["K=5"].config.train.epochs == 1 and specs["K=5"].config.semi is None


@pytest.mark.parametrize(
    ("words", "match"),
    [
        (["train.epoch=2"], r"unknown override 'train.epoch'; valid keys: model.<backbone config key>, train.epochs, train.batch_size"),
        (["trian.lr=1"], r"unknown override 'trian.lr'; valid keys: .*data.profile, data.world, data.root.contactpose, .*train.epochs"),
        (["train.lr"], r"override 'train.lr' is not key=value"),
        (["train.epochs=2.5"], r"override train.epochs=2.5: expected a whole number"),
        (["train.lr=fast"], r"override train.lr='fast': expected a number"),
        (["model.kk=3"], r"unknown override 'model.kk' for backbone\(s\) gcn_contact; their keys: d, d_prime, dilation"),
        (["model.k=0"], r"override model.k: k=0 is invalid: expected a whole number >= 1"),
        (["data.profile=huge"], r"override data.profile='huge': the data profiles are smoke, quick, paper"),
        (["refine.restarts=0"], r"override refine.restarts=0: RefineConfig needs iterations >= 0 and restarts >= 1"),
        (["train.lr=[1"], r"override 'train.lr=\[1': the value is not YAML"),
    ],
)
def test_bad_overrides_fail_naming_the_key(words: list[str], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        get_experiment("ablation_k").specs(SWEEP_PROFILES["quick"], 1, parse_overrides(words))


def test_valid_keys_cover_every_stage() -> None:
    keys = valid_keys()
    assert {"data.profile", "train.lr", "eval.refine.iterations", "semi.filters.t_dist", "refine.iterations", "semi_train.epochs"} <= set(
        keys
    )


def test_a_sweep_with_overrides_records_them_apart(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The same row with and without an override: two records, each with its own config, and the
    table's command line names the override."""
    args = ["contactpose", "--profile", "smoke", "--out", str(tmp_path)]
    exp = get_experiment("contactpose")
    one_row = {"variants": exp.variants[2:3], "eval_sets": ("contactpose",)}  # GCN-Contact
    monkeypatch.setitem(EXPERIMENTS, "contactpose", type(exp)(**{**exp.__dict__, **one_row}))
    assert sweep.main(args) == 0
    assert sweep.main([*args, "train.lr=0.005"]) == 0
    records = RunStore(tmp_path / "runs").records("contactpose")
    assert sorted(r.config.train.lr for r in records) == [0.001, 0.005] and len({r.run_id for r in records}) == 2
    assert (
        (tmp_path / "table1_contactpose.tex")
        .read_text()
        .startswith("% python -m bench.sweep contactpose --profile smoke --seeds 1 train.lr=0.005")
    )
    printed = capsys.readouterr()  # the user's table (stdout) beside the maintainers' reference, named in the log (stderr)
    assert "(reference: the maintainers' results/)" in printed.out and "table1_contactpose.csv at the profile" in printed.err
    assert f"full table: {tmp_path / 'table1_contactpose.csv'} and " in printed.out
    with pytest.raises(SystemExit):
        sweep.main([*args, "train.epoch=2"])
    assert "unknown override 'train.epoch'" in capsys.readouterr().err


def test_a_set_can_have_its_own_size(monkeypatch: pytest.MonkeyPatch) -> None:
    """``data.set.<dataset>/<split>.*``: the semi-supervised rows' unlabelled frames at another data
    profile and a test set cut to N spread samples; rows that do not read the set keep their config
    and id, the sized set changes only the folders of what it feeds, and the sizes round-trip."""
    from bench.core.run_config import SetSize
    from bench.core.runner import model_dir, semi_dir

    exp, smoke = get_experiment("ho3d"), SWEEP_PROFILES["smoke"]
    words = ["data.set.synth_ho3d/train.profile=quick", "data.set.synth_ho3d/evaluation.samples=3"]
    default, sized = exp.specs(smoke, 1), exp.specs(smoke, 1, parse_overrides(words))
    assert sized[1].config.set_sizes == {"synth_ho3d/evaluation": SetSize(samples=3)}  # w/o semi reads no unlabelled set
    semi = sized[2].config
    assert semi.set_sizes == {"synth_ho3d/train": SetSize(profile="quick"), "synth_ho3d/evaluation": SetSize(samples=3)}
    assert RunConfig.from_json(sized[2].config_json) == semi and "set_sizes" not in default[2].config_json
    out = Path("out")
    assert model_dir(out, sized[2]) == model_dir(out, default[2]) == model_dir(out, sized[1])  # one pre-trained teacher
    assert semi_dir(out, sized[2]) != semi_dir(out, default[2])
    test, full = semi.dataset("synth_ho3d", "evaluation"), default[2].config.dataset("synth_ho3d", "evaluation")
    first, middle, last = test.indices
    assert len(full) > 3 and (first, last) == (0, len(full) - 1) and abs(middle - (len(full) - 1) / 2) <= 0.5
    assert test[1].hand_joints.tolist() == full[middle].hand_joints.tolist()
    built = []  # the unlabelled frames are built at their own profile, the other sets at the run's
    monkeypatch.setattr("bench.core.run_config.build_dataset", lambda name, split, **kw: built.append((name, split, kw["profile"])) or full)
    semi.dataset("synth_ho3d", "train"), semi.dataset("synth_ho3d", "evaluation")
    assert built == [("synth_ho3d", "train", "quick"), ("synth_ho3d", "evaluation", "smoke")]


@pytest.mark.parametrize(
    ("word", "match"),
    [
        ("data.set.synth_ho3d/train.size=3", r"is not data.set.<dataset>/<split>.<profile\|samples>"),
        ("data.set.synth_ho3d.profile=paper", r"is not data.set.<dataset>/<split>"),
        ("data.set.synth_hoo/train.profile=paper", r"no dataset 'synth_hoo'; registered: "),
        (
            "data.set.synth_ho3d/train.profile=huge",
            r"override data.set.synth_ho3d/train.profile='huge': profile 'huge' is not a data profile",
        ),
        ("data.set.synth_ho3d/train.samples=0", r"samples must be a whole number of at least 1, got 0"),
    ],
)
def test_bad_set_sizes_fail_naming_the_key(word: str, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        get_experiment("ho3d").specs(SWEEP_PROFILES["smoke"], 1, parse_overrides([word]))


def test_a_sized_unlabelled_set_keeps_its_hidden_contact() -> None:
    """The frames a subset of a video split keeps still know their hidden contact (pseudo-label
    quality), by the subset's own index; a lookup the base lacks stays an AttributeError."""
    from s2contact.data import SpreadSamples, build_dataset

    video = build_dataset("synth_ho3d", "train", profile="smoke")
    sub = SpreadSamples(video, 2)
    assert [a.tolist() for a in sub.hidden_contact(1)] == [a.tolist() for a in video.hidden_contact(sub.indices[1])]
    with pytest.raises(AttributeError, match="hidden_contact"):
        SpreadSamples(build_dataset("synth_perturbed_contactpose", "test", profile="smoke"), 2).hidden_contact(0)
    with pytest.raises(ValueError, match="at least 1 sample"):
        SpreadSamples(video, 0)


def test_every_override_key_has_one_family() -> None:
    """Each valid key is applied by the family of its longest prefix: stage fields by their stage,
    ``refine.*`` by the refinement family (not a stage), the data keys by their own."""
    for key in valid_keys() + ["model.k"]:
        assert override_family(key) in OVERRIDES, key
    assert override_family("train.epochs") == "train."
    assert override_family("refine.iterations") == "refine."
    assert override_family("eval.refine.iterations") == "eval."
    assert override_family("semi_train.epochs") == "semi_train."
    assert override_family("data.set.synth_ho3d/train.profile") == "data.set."
    assert override_family("data.world") == "data.world"
    assert override_family("data.worlds") is None
    assert override_family("trian.lr") is None
