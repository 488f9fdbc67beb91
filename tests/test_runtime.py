"""s2contact.util.runtime: the allocator setting is applied, reported, and can be turned off."""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from backbones import _kernels

TCMALLOC = Path("/usr/lib/x86_64-linux-gnu/libtcmalloc_minimal.so.4")
PROBE = "from s2contact.util.runtime import tune_allocator as t; a = t(); assert t() == a; print(a)"


def _run(**env: str) -> str:
    out = subprocess.run([sys.executable, "-c", PROBE], env={**os.environ, **env}, capture_output=True, text=True, check=True)
    return out.stdout.strip()


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc only")
def test_tunes_glibc_and_is_idempotent() -> None:
    env = {k: v for k, v in os.environ.items() if k != "S2CONTACT_MALLOC"}
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "glibc, freed memory kept (mallopt)"


KEEP_PROBE = """
import resource, torch
from s2contact.util.runtime import tune_allocator
tune_allocator()
def rss():  # resident bytes now (the second field of statm, in pages)
    return int(open("/proc/self/statm").read().split()[1]) * resource.getpagesize()
base = rss()  # read once first, so reading again allocates nothing above the block and it borders the heap's top
block = torch.empty(int(2.2 * 2**30), dtype=torch.uint8).fill_(1)  # above the old 2 GiB trim threshold
held = rss() - base
del block
print((rss() - base) / held)
"""


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc" or not Path("/proc/self/statm").exists(), reason="glibc on Linux only")
def test_freed_memory_stays_with_the_process() -> None:
    """Tuned, a freed 2.2 GiB block stays resident (the heap is never trimmed, so the next step does not
    fault it in again); glibc's default hands it back at once."""
    env = {k: v for k, v in os.environ.items() if k != "S2CONTACT_MALLOC"}

    def kept(**extra: str) -> float:
        out = subprocess.run([sys.executable, "-c", KEEP_PROBE], env={**env, **extra}, capture_output=True, text=True, check=True)
        return float(out.stdout.strip().splitlines()[-1])

    assert kept() > 0.9
    assert kept(S2CONTACT_MALLOC="default") < 0.5


def test_opt_out() -> None:
    assert _run(S2CONTACT_MALLOC="default") == "glibc default (S2CONTACT_MALLOC=default)"


@pytest.mark.skipif(not TCMALLOC.exists(), reason="tcmalloc not installed")
def test_leaves_preloaded_allocator_alone() -> None:
    assert _run(LD_PRELOAD=str(TCMALLOC)) == "tcmalloc (preloaded)"


def test_torch_threads_restores_the_callers_count() -> None:
    """The count is `n` inside the block and the caller's again afterwards, also after an error."""
    import torch

    from s2contact.util.runtime import torch_threads

    before = torch.get_num_threads()
    with torch_threads(1):
        assert torch.get_num_threads() == 1
    assert torch.get_num_threads() == before
    with pytest.raises(RuntimeError), torch_threads(1):
        raise RuntimeError("boom")
    assert torch.get_num_threads() == before


def test_worker_tasks_run_on_one_thread_and_leave_none_behind(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The grasp-labelling and frame-rendering tasks, run in this process (the serial path), work
    on one thread and give the caller back its own count (they used to leave 1 set)."""
    import torch

    from s2contact.data import generate, video

    seen: list[int] = []
    monkeypatch.setattr(generate, "_label_grasps", lambda *task: seen.append(torch.get_num_threads()) or ({}, None))
    monkeypatch.setattr(video, "render_sequence", lambda *args: seen.append(torch.get_num_threads()))
    original = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        generate.label_grasps(("mug", 1, [], 0, None, None))
        video._task((None, None, "train", 0, 0, None, None, str(tmp_path)))
        assert seen == [1, 1] and torch.get_num_threads() == 2
        assert (tmp_path / "00000" / "FAILED").is_file()  # the task still wrote its (stubbed) result
    finally:
        torch.set_num_threads(original)


SPIN_PROBE = "import os, {first}; from backbones import _openmp; print(_openmp.STATE); print(os.environ.get('GOMP_SPINCOUNT'))"
OPENMP_VARS = ("GOMP_SPINCOUNT", "OMP_WAIT_POLICY", "S2CONTACT_OMP_SPIN")


@pytest.mark.parametrize(
    ("first", "env", "state", "spin"),
    [
        ("s2contact", {}, "GOMP_SPINCOUNT=10000", "10000"),  # any of the three packages, before torch
        ("bench", {}, "GOMP_SPINCOUNT=10000", "10000"),
        ("torch", {}, "OpenMP default (torch was imported before backbones, too late to set GOMP_SPINCOUNT)", "None"),
        ("s2contact", {"GOMP_SPINCOUNT": "77"}, "GOMP_SPINCOUNT=77 (from the environment)", "77"),
        ("s2contact", {"GOMP_SPINCOUNT": "10000"}, "GOMP_SPINCOUNT=10000", "10000"),  # a harness parent's, inherited
        ("s2contact", {"OMP_WAIT_POLICY": "PASSIVE"}, "OMP_WAIT_POLICY=PASSIVE (from the environment)", "None"),
        ("s2contact", {"S2CONTACT_OMP_SPIN": "default"}, "OpenMP default (S2CONTACT_OMP_SPIN=default)", "None"),
    ],
)
def test_openmp_spin_is_set_before_torch_loads(first: str, env: dict[str, str], state: str, spin: str) -> None:
    """Importing a package of the harness first caps OpenMP's idle spin in the environment, where
    GNU OpenMP reads it as torch loads; a user's own setting, the opt-out and a torch imported
    earlier (too late) leave it alone, and the state says which."""
    base = {k: v for k, v in os.environ.items() if k not in OPENMP_VARS}
    out = subprocess.run(
        [sys.executable, "-c", SPIN_PROBE.format(first=first)], env={**base, **env}, capture_output=True, text=True, check=True
    )
    assert out.stdout.splitlines() == [state, spin]


KERNELS_PROBE = (
    "import os; {first}; import torch; from backbones import _kernels as k; print(k.state()); "
    "print(torch.backends.cpu.get_cpu_capability()); print(os.environ.get('MKL_ENABLE_INSTRUCTIONS'), os.environ.get('DNNL_MAX_CPU_ISA'))"
)
KERNEL_VARS = ("ATEN_CPU_CAPABILITY", "MKL_ENABLE_INSTRUCTIONS", "DNNL_MAX_CPU_ISA", "S2CONTACT_CPU_KERNELS")


def _python(code: str, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    """Run `code` in a fresh interpreter with none of the kernel variables but those in `env`."""
    base = {k: v for k, v in os.environ.items() if k not in KERNEL_VARS}
    return subprocess.run([sys.executable, "-c", code], env={**base, **env}, capture_output=True, text=True, check=True)


def _kernels_probe(first: str, env: dict[str, str]) -> tuple[list[str], str]:
    out = _python(KERNELS_PROBE.format(first=first), env)
    return out.stdout.splitlines(), out.stderr


@pytest.mark.skipif("avx2" not in _kernels.cpu_flags(), reason="the kernels' level is held on x86-64 CPUs with AVX2 only")
def test_the_kernels_are_held_at_avx2_and_the_state_says_what_is_in_effect() -> None:
    """Importing a package of the harness holds torch's, MKL's and oneDNN's kernels at AVX2 whatever
    wider ISA the CPU has, before torch loads or after (each library reads its variable at first
    use); a level the user set is kept and shown, the opt-out leaves every library's choice, and an
    unknown opt-out value is named in a warning."""
    held = (["AVX2", "AVX2", "AVX2 AVX2"], "")
    native = _python("import torch; print(torch.backends.cpu.get_cpu_capability())", {}).stdout.strip()  # no harness: the CPU's widest
    assert _kernels_probe("import s2contact", {}) == held
    assert _kernels_probe("import bench", {}) == held
    assert _kernels_probe("import torch", {}) == held  # torch loaded first, no op run yet: still in time
    assert _kernels_probe("import s2contact", {"ATEN_CPU_CAPABILITY": "default"})[0] == [
        "torch DEFAULT, MKL AVX2, oneDNN AVX2",
        "DEFAULT",
        "AVX2 AVX2",
    ]
    opted_out = [f"torch {native}, MKL native, oneDNN native (S2CONTACT_CPU_KERNELS=native)", native, "None None"]
    assert _kernels_probe("import s2contact", {"S2CONTACT_CPU_KERNELS": "native"})[0] == opted_out
    assert _kernels_probe("import s2contact", {"S2CONTACT_CPU_KERNELS": "Native"})[0] == opted_out
    out, err = _kernels_probe("import s2contact", {"S2CONTACT_CPU_KERNELS": "fast"})
    assert out == held[0] and "S2CONTACT_CPU_KERNELS='fast' is neither of avx2, native: holding the kernels at AVX2" in err


def test_the_cpu_isa_is_the_hardware_s_and_the_kernel_level_torch_s(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """`cpu_isa` reads the CPU's flags (AVX-512 as torch's AVX512 kernels need it), `torch_kernels`
    torch's level, and a machine line names the kernel level where it is lower."""
    from bench.core import machine

    cpuinfo = tmp_path / "cpuinfo"
    monkeypatch.setattr(_kernels, "CPUINFO", cpuinfo)
    monkeypatch.setattr(_kernels.platform, "machine", lambda: "x86_64")
    for flags, isa in [("fpu avx avx2 fma", "AVX2"), ("avx2 avx512f avx512bw avx512vl avx512dq", "AVX512"), ("sse4_2 avx", "DEFAULT")]:
        cpuinfo.write_text(f"processor\t: 0\nflags\t\t: {flags}\n")
        assert machine.cpu_isa() == isa
    cpuinfo.write_text("avx512f only outside a flags line\n")
    assert machine.cpu_isa() == torch.backends.cpu.get_cpu_capability()  # no flags: torch's own level
    fields = {"cpu_model": "EPYC", "cpu_isa": "AVX512", "torch_kernels": "AVX2", "threads": 2}
    assert machine.describe_machine(fields) == "EPYC (AVX512, torch kernels AVX2, 2 threads, cpu)"
    assert machine.describe_machine({**fields, "torch_kernels": "AVX512"}) == "EPYC (AVX512, 2 threads, cpu)"
    assert machine.describe_machine({k: v for k, v in fields.items() if k != "torch_kernels"}) == "EPYC (AVX512, 2 threads, cpu)"
    old = {"cpu_model": "EPYC", "cpu_isa": "AVX2", "threads": 2}  # before torch_kernels was kept: torch's level
    assert machine.current_fields(old) == {"cpu_model": "EPYC", "torch_kernels": "AVX2", "threads": 2}
    assert machine.current_fields(fields) == fields
