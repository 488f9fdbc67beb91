"""s2contact.runtime: the allocator setting is applied, reported, and can be turned off."""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from pathlib import Path

import pytest

TCMALLOC = Path("/usr/lib/x86_64-linux-gnu/libtcmalloc_minimal.so.4")
PROBE = "from s2contact.runtime import tune_allocator as t; a = t(); assert t() == a; print(a)"


def _run(**env: str) -> str:
    out = subprocess.run([sys.executable, "-c", PROBE], env={**os.environ, **env}, capture_output=True, text=True, check=True)
    return out.stdout.strip()


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc only")
def test_tunes_glibc_and_is_idempotent() -> None:
    env = {k: v for k, v in os.environ.items() if k != "S2CONTACT_MALLOC"}
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "glibc, freed memory kept (mallopt)"


def test_opt_out() -> None:
    assert _run(S2CONTACT_MALLOC="default") == "glibc default (S2CONTACT_MALLOC=default)"


@pytest.mark.skipif(not TCMALLOC.exists(), reason="tcmalloc not installed")
def test_leaves_preloaded_allocator_alone() -> None:
    assert _run(LD_PRELOAD=str(TCMALLOC)) == "tcmalloc (preloaded)"
