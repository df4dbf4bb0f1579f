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
def test_a_build_calls_the_late_kernels_with_the_signatures_the_warm_up_compiled(tmp_path):
    # A fresh process and an empty cache: every kernel and every callee is
    # compiled here, so each signature it has is one it was compiled for.
    printed = run_python("""
        import numba
        from kinematics import WENGER_CHABLAT
        from kinematics import _kernels
        from octree_store import _kernels as octree_kernels, build_analysis, joint_space
        from service import warmup
        warmup.compile_late_kernels(early=True)
        ahead = warmup._EARLY_KERNELS + warmup._LATE_KERNELS
        warm = [list(kernel.signatures) for kernel in ahead]
        build_analysis(WENGER_CHABLAT, 5)
        built = [list(kernel.signatures) for kernel in ahead]
        kernels = [kernel for module in (_kernels, octree_kernels, joint_space) for kernel in vars(module).values()
                   if isinstance(kernel, numba.core.registry.CPUDispatcher)]
        twice = [kernel.__name__ for kernel in kernels if len(kernel.signatures) > 1]
        print(*[len(s) for s in warm], warm == built, len(kernels), "twice:", *twice)
    """, NUMBA_CACHE_DIR=str(tmp_path))
    counts, twice = printed.split("twice:")
    *counts, same, n_kernels = counts.split()
    assert len(counts) >= 3 and set(counts) == {"1"} and same == "True"
    # A callee called with a literal argument (an index, a flag) is compiled
    # once per literal: seconds of a machine's first build each.
    assert int(n_kernels) > 30 and twice.split() == []


@pytest.mark.slow
def test_a_cold_cache_is_filled_by_the_second_process(tmp_path):
    printed = run_python("""
        from service import warmup
        before = warmup.late_kernels_cached()
        process = warmup.start()
        code = process.wait(600)
        print(before, code, warmup.late_kernels_cached(), warmup.start(), warmup.late_kernels_cached(early=True))
    """, NUMBA_CACHE_DIR=str(tmp_path))
    # The early kernels are compiled only when asked for.
    assert printed.split() == ["False", "0", "True", "None", "False"]
    assert any(tmp_path.rglob("*_fast_solutions*.nbi"))
