"""Project pytest options: ``pytest --benchmark`` runs the speed suite and saves its JSON.

pytest-benchmark has no ``--benchmark`` flag of its own; this one selects the benchmarks
(``--benchmark-only``) and writes ``results/benchmarks/benchmarks.json``. A plain ``pytest`` skips
the benchmarks (they take minutes at batch 64); ``pytest --benchmark-only`` works as usual.
Benchmark runs use the allocator setting of the harness's commands (`s2contact.util.runtime`), recorded
in the JSON's machine_info.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from s2contact.util.runtime import cpu_kernels, openmp_spin, tune_allocator

BENCHMARK_JSON = Path(__file__).resolve().parent.parent / "results" / "benchmarks" / "benchmarks.json"


ALLOCATOR = pytest.StashKey[str]()


def pytest_benchmark_update_machine_info(config: pytest.Config, machine_info: dict) -> None:
    machine_info["allocator"] = config.stash.get(ALLOCATOR, "glibc default")
    machine_info["openmp"] = openmp_spin()
    machine_info["cpu_kernels"] = cpu_kernels()


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--benchmark",
        action="store_true",
        default=False,
        help=f"run only the benchmark suite (tests/benchmarks) and save its JSON to {BENCHMARK_JSON}",
    )


@pytest.hookimpl(tryfirst=True)
def pytest_configure(config: pytest.Config) -> None:
    opt = config.option
    if opt.benchmark or opt.benchmark_only or opt.benchmark_enable:
        # time what the harness's commands run with (see s2contact.util.runtime)
        config.stash[ALLOCATOR] = tune_allocator()
    if opt.benchmark:
        opt.benchmark_only = True
        if opt.benchmark_json is None:
            BENCHMARK_JSON.parent.mkdir(parents=True, exist_ok=True)
            opt.benchmark_json = BENCHMARK_JSON
    elif not (opt.benchmark_only or opt.benchmark_enable):
        opt.benchmark_skip = True


@pytest.fixture(scope="session")
def sweep_cache(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """One data cache (``S2CONTACT_CACHE``) for every test that runs sweeps, subprocesses included:
    each smoke world is generated once per session, never in the user's own cache."""
    path = tmp_path_factory.mktemp("sweep-cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("S2CONTACT_CACHE", str(path))
        yield path
