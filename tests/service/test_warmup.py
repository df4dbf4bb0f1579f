"""Compiling the late kernels ahead (service.warmup): for the build's own argument types, into numba's cache."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def run_python(code, **env):
    """Run ``code`` in a new interpreter from this checkout; its stdout."""
    environment = {**os.environ, "PYTHONPATH": str(ROOT), **env}
    done = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], env=environment, capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return done.stdout


@pytest.mark.slow
def test_a_build_calls_the_late_kernels_with_the_signatures_the_warm_up_compiled():
    # A fresh process: the only signatures are those of the warm-up, then the build's.
    printed = run_python("""
        from kinematics import WENGER_CHABLAT
        from octree_store import build_analysis
        from service import warmup
        warmup.compile_late_kernels()
        warm = [list(kernel.signatures) for kernel in warmup._LATE_KERNELS]
        build_analysis(WENGER_CHABLAT, 5)
        built = [list(kernel.signatures) for kernel in warmup._LATE_KERNELS]
        print(*[len(s) for s in warm], warm == built)
    """)
    *counts, same = printed.split()
    assert len(counts) >= 3 and set(counts) == {"1"} and same == "True"


@pytest.mark.slow
def test_a_cold_cache_is_filled_by_the_second_process(tmp_path):
    printed = run_python("""
        from service import warmup
        before = warmup.late_kernels_cached()
        process = warmup.start()
        code = process.wait(600)
        print(before, code, warmup.late_kernels_cached(), warmup.start())
    """, NUMBA_CACHE_DIR=str(tmp_path))
    assert printed.split() == ["False", "0", "True", "None"]
    assert any(tmp_path.rglob("*_fast_solutions*.nbi"))
