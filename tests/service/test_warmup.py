"""Compiling the late kernels ahead (service.warmup, octree_store.precompile): for the build's own argument types."""
from __future__ import annotations

import json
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
        import json
        from numba.extending import is_jitted
        from kinematics import WENGER_CHABLAT, precompile as precompile_kinematics
        from kinematics.kernels import KERNEL_MODULES
        from octree_store import _kernels as octree_kernels, build_analysis, precompile
        report = precompile(early=True)
        also = precompile_kinematics()
        kernels = {f"{kernel.py_func.__module__}.{kernel.py_func.__qualname__}": kernel
                   for module in (*KERNEL_MODULES, octree_kernels)
                   for kernel in vars(module).values() if is_jitted(kernel)}
        warm = {name: list(kernels[name].signatures) for name in report}
        build_analysis(WENGER_CHABLAT, 5)
        built = {name: list(kernels[name].signatures) for name in report}
        twice = [name for name, kernel in kernels.items() if len(kernel.signatures) > 1]
        print(json.dumps({"report": report, "also": also, "signatures": [len(s) for s in warm.values()],
                          "same": warm == built, "kernels": len(kernels), "twice": twice}))
    """, NUMBA_CACHE_DIR=str(tmp_path))
    found = json.loads(printed)
    report = list(found["report"])
    # The early kernels first, then the forward kinematics, then the rest in the order a build needs them.
    assert set(found["report"].values()) == {"compiled"}
    assert report.index("octree_store._kernels._face_hits") < report.index("kinematics._root_kernels._fast_solutions") \
        < report.index("octree_store._kernels._cell_components") < report.index("kinematics._kernels._track_paths")
    # kinematics.precompile() had nothing left to compile: octree_store's compiled all of it.
    assert found["also"] == {}
    assert len(report) >= 14 and set(found["signatures"]) == {1} and found["same"]
    # A callee called with a literal argument (an index, a flag) is compiled
    # once per literal: seconds of a machine's first build each.
    assert found["kernels"] > 30 and found["twice"] == []


@pytest.mark.slow
def test_a_cold_cache_is_filled_by_the_second_process(tmp_path):
    printed = run_python("""
        import json
        from service import warmup
        code = warmup.start().wait(600)
        from octree_store import precompile
        late = precompile()
        early = precompile(early=True)
        print(json.dumps({"code": code, "late": late, "early": early}))
    """, NUMBA_CACHE_DIR=str(tmp_path))
    found = json.loads(printed)
    assert found["code"] == 0 and any(tmp_path.rglob("*_fast_solutions*.nbi"))
    # A process that needs them next loads them all from the cache ...
    assert "kinematics._root_kernels._fast_solutions" in found["late"] and set(found["late"].values()) == {"loaded"}
    # ... and the early kernels were compiled only when asked for.
    assert found["early"]["octree_store._kernels._face_hits"] == "compiled"
