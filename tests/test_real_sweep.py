"""Real data in an experiment: ``--data NAME=FOLDER`` swaps a synthetic stand-in for the user's copy
(fixtures in each dataset's own layout, MANO from a fixture file), with the checks before any work."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from _dataset_fixtures import write_contactpose, write_perturbed_contactpose
from _mano_fixture import write_mano_fixture

from bench import sweep
from bench.core.experiments import SWEEP_PROFILES, get_experiment
from bench.core.run_config import RunConfig, parse_overrides
from bench.core.store import RunStore
from s2contact.hand import MANO_ENV

pytestmark = pytest.mark.usefixtures("sweep_cache")


@pytest.fixture(scope="module")
def real_roots(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("real")
    write_mano_fixture(root / "MANO_RIGHT.pkl")
    (root / "pcp").mkdir()
    for split in ("train", "test"):
        write_perturbed_contactpose(root / "pcp" / f"perturbed_contactpose_{split}.pkl", root / "MANO_RIGHT.pkl")
    (root / "cp").mkdir()
    write_contactpose(root / "cp")
    return {"mano": root, "perturbed_contactpose": root / "pcp", "contactpose": root / "cp"}


def data_args(roots: dict[str, Path]) -> list[str]:
    return [w for name in ("perturbed_contactpose", "contactpose") for w in ("--data", f"{name}={roots[name]}")]


def test_data_root_override_swaps_every_stand_in(real_roots) -> None:
    exp, profile = get_experiment("contactpose"), SWEEP_PROFILES["smoke"]
    default = {s.name: s for s in exp.specs(profile, 1)}
    overrides = parse_overrides([f"data.root.perturbed_contactpose={real_roots['perturbed_contactpose']}"])
    for spec in exp.specs(profile, 1, overrides):
        cfg = spec.config
        assert spec.run_id != default[spec.name].run_id
        assert cfg.eval_sets == {"perturbed": ("perturbed_contactpose", "test"), "contactpose": ("synth_contactpose", "test")}
        assert cfg.data_roots == {"perturbed_contactpose": str(real_roots["perturbed_contactpose"].resolve())}
        if cfg.train is not None:
            assert cfg.train_set == ("perturbed_contactpose", "train")
            assert ("perturbed_contactpose", "test") in cfg.datasets()
        assert RunConfig.from_json(spec.config_json) == cfg  # the roots round-trip through the record
    with pytest.raises(
        ValueError, match=r"unknown override .data.root.h03d.; valid keys: .*data.profile, data.world, data.root.contactpose"
    ):
        parse_overrides(["data.root.h03d=/x"])


def test_real_data_sweep(real_roots, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(MANO_ENV, str(real_roots["mano"]))
    out = tmp_path / "out"
    assert sweep.main(["contactpose", "--profile", "smoke", "--out", str(out), *data_args(real_roots)]) == 0
    records = RunStore(out / "runs").records("contactpose")
    assert len(records) == 7  # five models, the untrained reference and the oracle
    for r in records:
        assert set(r.extra.data) >= {"perturbed_contactpose/test", "contactpose/test"}
        assert r.config.data_roots["contactpose"] == str(real_roots["contactpose"].resolve())
        if r.config.train is not None:
            assert "perturbed_contactpose/train" in r.extra.data
    tex = (out / "table1_contactpose.tex").read_text().splitlines()[0]
    assert f"--data perturbed_contactpose={real_roots['perturbed_contactpose']}" in tex
    table = (out / "table1_contactpose.csv").read_text()
    assert "before refinement" in table and "nan" not in table.lower()
    json.dumps([r.to_json() for r in records], allow_nan=False)  # the records stay plain JSON


def test_real_data_checked_before_any_work(real_roots, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    out = tmp_path / "out"

    def fails(*args: str, env: Path | None = real_roots["mano"]) -> str:
        if env is None:
            monkeypatch.delenv(MANO_ENV, raising=False)
        else:
            monkeypatch.setenv(MANO_ENV, str(env))
        with pytest.raises(SystemExit):
            sweep.main(["contactpose", "--profile", "smoke", "--out", str(out), *args])
        assert not out.exists()  # nothing ran, nothing written
        return capsys.readouterr().err

    assert "needs MANO for its hands and for refinement" in fails(*data_args(real_roots), env=None)
    assert f"{tmp_path / 'nowhere'} is not a folder" in fails("--data", f"contactpose={tmp_path / 'nowhere'}")
    assert "no synthetic set stands in for 'h03d'" in fails("--data", f"h03d={tmp_path}")
    assert "no run of this command reads a ho3d stand-in" in fails("--data", f"ho3d={tmp_path}")
    assert "is not NAME=FOLDER" in fails("--data", "contactpose")
    empty = tmp_path / "empty"
    empty.mkdir()
    assert f"--data perturbed_contactpose={empty.resolve()}: split 'test' does not open" in fails(
        "--data", f"perturbed_contactpose={empty}"
    )
