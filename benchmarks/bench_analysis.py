"""Benchmark of the workspace analysis against a dense-grid baseline.

For each depth ``d`` the analysis of the seed example is built once and
measured: wall time (and CPU time, the machine may be shared), workspace
octree leaves, joint-space octree leaves, FK evaluations (joint vectors
passed to ``forward_kinematics`` or ``solution_counts`` by the
``octree_store`` modules) and peak memory.

In the same run a dense-grid baseline labels the same workspace box at the
same effective resolution: ``2**d`` cells per axis.  At every cell centre
it computes the workspace membership (IK within the leg limits), the sign
of ``det A`` and the basic component from the analysis's own joint space,
then labels with ``scipy.ndimage.label`` (6-connectivity) the workspace,
the aspects (by sign) and the sheets (by sign and basic component),
merging labels across the phi seam (:func:`octree_store.verify.label_periodic`,
the labelling the analysis' aspect check uses).  The cells are
evaluated in chunks of x slabs, so memory stays bounded at depth 8
(``2**24`` cells); the labelling itself runs on the whole grid (a few bytes
per cell).

Usage::

    python benchmarks/bench_analysis.py                  # depths 6 7 8
    python benchmarks/bench_analysis.py --depths 6 7
    python benchmarks/bench_analysis.py --quick          # depth 5 only (smoke)
    python benchmarks/bench_analysis.py --json           # figures as JSON too
    python benchmarks/bench_analysis.py --moonshot       # and depth 9 if allowed and affordable
    python benchmarks/bench_analysis.py --cold-start     # and the numba kernels' compile time
    python benchmarks/bench_analysis.py --depths 7 --families   # and the 3-PRR and 3-RRR examples

``--families`` builds issue 23's example 3-PRR and 3-RRR (``examples/prr.json``,
``examples/rrr.json``) at the default depth in the same run, each with its
dense baseline, and their build time over the seed's at that depth (the
seed is built there too when ``--depths`` leaves it out): the issue's goal
is at most 2x.

Peak memory is the peak resident set size of each phase: the kernel's
high-water mark (``VmHWM``) reset through ``/proc/self/clear_refs`` before
the phase, so it is the true peak RSS of that phase.  Where that reset is
not available it falls back to the growth of ``resource.getrusage``
``ru_maxrss`` over the RSS at the start of the phase (a lower bound); the
figures say which.  ``--memory tracemalloc`` uses the tracemalloc peak
instead (Python and numpy allocations; slows the build down).

Timings are reported, never asserted; the goals are marked met / not met.
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import os
import re
import subprocess
import sys
import tempfile
import time
import tracemalloc
from contextlib import contextmanager
from pathlib import Path

import numpy as np

if importlib.util.find_spec("octree_store") is None:  # run from a checkout without installing
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import kinematics.forward
from kinematics import WENGER_CHABLAT, Manipulator, inverse_kinematics, normalized_det_a, within_limits
from octree_store import DEFAULT_DEPTH, MAX_DEPTH, build_analysis
from octree_store.workspace import workspace_box
from octree_store.verify import label_periodic

# Modules of octree_store that import forward_kinematics by name.
FK_MODULES = ("octree_store.classify", "octree_store.growth", "octree_store.joint_space",
              "octree_store.domains", "octree_store.sheets", "octree_store.verify")
# Components below this share of the labelled volume are dropped when
# comparing counts (the analysis drops the same specks: SPECK_SHARE).
TINY_SHARE = 1e-3
# Cells evaluated per chunk by the dense baseline.
CHUNK_CELLS = 1 << 18

GOALS = {
    # Issue 22, point 7: the octree's time over the dense grid's in the same run, the leaves' growth per level.
    "depth7_dense_ratio": 3.0,
    "depth8_dense_ratio": 1.0,
    "leaves_growth_per_level": 4.5,
    # Depth 9 within the dense grid's depth-9 time, taken as this many times its depth-8 time in the same run
    # (8x the cells), and its peak memory.
    "depth9_dense_depth8_ratio": 8.0,
    "depth9_peak_mib": 3072.0,
    # Issue 23, point 5: a new family's default-depth build over the seed's, same run.
    "family_seed_ratio": 2.0,
}
MOONSHOT_DEPTH = 9
EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
FAMILY_EXAMPLES = {"3-PRR": EXAMPLES / "prr.json", "3-RRR": EXAMPLES / "rrr.json"}


# --------------------------------------------------------------------------- FK counting

# The FK entry points counted: every solve, poses or counts only.
FK_FUNCTIONS = ("forward_kinematics", "solution_counts")


class FKCounter:
    """Counts the calls and joint vectors passed to the FK functions it wraps."""

    def __init__(self):
        self.calls = 0
        self.vectors = 0

    def wrap(self, function):
        def counted(geometry, joints, *args, **kwargs):
            self.calls += 1
            self.vectors += int(np.asarray(joints, dtype=float).reshape(-1, 3).shape[0])
            return function(geometry, joints, *args, **kwargs)
        return counted


@contextmanager
def count_fk():
    """Patch the FK functions (``FK_FUNCTIONS``) in the octree_store modules; restore on exit.

    Yields the counter; ``counter.patched`` lists the module names patched.
    """
    originals = {name: getattr(kinematics.forward, name) for name in FK_FUNCTIONS}
    counter = FKCounter()
    saved = {}  # (module name, function name) -> original
    names = set(FK_MODULES) | {name for name, module in sys.modules.items()
                               if name.startswith("octree_store.") and module is not None
                               and any(getattr(module, f, None) is originals[f] for f in FK_FUNCTIONS)}
    for name in sorted(names):
        module = sys.modules.get(name)
        if module is None:
            __import__(name)
            module = sys.modules[name]
        for function in FK_FUNCTIONS:
            if getattr(module, function, None) is originals[function]:
                saved[name, function] = originals[function]
                setattr(module, function, counter.wrap(originals[function]))
    counter.patched = sorted({name for name, _ in saved})
    counter.missing = sorted(set(FK_MODULES) - set(counter.patched))
    try:
        yield counter
    finally:
        for (name, function), original in saved.items():
            setattr(sys.modules[name], function, original)


# --------------------------------------------------------------------------- memory

def _status_kib(field):
    try:
        with open("/proc/self/status") as handle:
            match = re.search(rf"^{field}:\s+(\d+)\s+kB", handle.read(), re.M)
        return int(match.group(1)) if match else None
    except OSError:
        return None


def _reset_peak_rss():
    try:
        with open("/proc/self/clear_refs", "w") as handle:
            handle.write("5")
        return True
    except OSError:
        return False


class PeakMemory:
    """Peak memory of one phase, in MiB; ``method`` says how it was measured."""

    def __init__(self, mode="rss"):
        self.mode = mode
        self.method = None
        self.peak_mib = None

    def __enter__(self):
        if self.mode == "tracemalloc":
            self.method = "tracemalloc peak"
            tracemalloc.start()
            tracemalloc.reset_peak()
        elif _reset_peak_rss() and _status_kib("VmHWM") is not None:
            self.method = "peak RSS (VmHWM reset via /proc/self/clear_refs)"
        else:
            import resource
            self.method = "ru_maxrss growth over RSS at start (lower bound)"
            self._resource = resource
            self._start = _status_kib("VmRSS") or resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        return self

    def __exit__(self, *exc):
        if self.mode == "tracemalloc":
            _, peak = tracemalloc.get_traced_memory()
            tracemalloc.stop()
            self.peak_mib = peak / 2**20
        elif self.method.startswith("peak RSS"):
            self.peak_mib = _status_kib("VmHWM") / 1024
        else:
            maxrss = self._resource.getrusage(self._resource.RUSAGE_SELF).ru_maxrss
            self.peak_mib = max(maxrss - self._start, 0) / 1024
        return False


# --------------------------------------------------------------------------- dense baseline

def _sizes(labels, count):
    return np.bincount(labels.ravel(), minlength=count + 1)[1:]


def _kept(sizes, total):
    return sizes >= TINY_SHARE * total


def dense_baseline(geometry, depth, joint_space, chunk_cells=CHUNK_CELLS):
    """Label the workspace box on a uniform grid of ``2**depth`` cells per axis.

    Returns a dict of figures (counts raw and with tiny components dropped).
    """
    started, cpu = time.perf_counter(), time.process_time()
    n = 2**depth
    lower, upper = workspace_box(geometry)
    size = (upper - lower) / n
    axes = [lower[a] + (np.arange(n) + 0.5) * size[a] for a in range(3)]
    inside = np.zeros((n, n, n), bool)
    sign = np.zeros((n, n, n), np.int8)
    component = np.full((n, n, n), -1, np.int16)
    slabs = max(1, chunk_cells // (n * n))
    for i0 in range(0, n, slabs):
        i1 = min(n, i0 + slabs)
        x, y, phi = np.meshgrid(axes[0][i0:i1], axes[1], axes[2], indexing="ij")
        poses = np.column_stack([x.ravel(), y.ravel(), phi.ravel()])
        joints = inverse_kinematics(geometry, poses)
        ok = within_limits(geometry, joints)
        shape = (i1 - i0, n, n)
        inside[i0:i1] = ok.reshape(shape)
        sign[i0:i1] = np.sign(normalized_det_a(geometry, poses)).astype(np.int8).reshape(shape)
        comp = np.full(len(poses), -1, np.int16)
        comp[ok] = joint_space.component_of(joints[ok])
        component[i0:i1] = comp.reshape(shape)
    evaluate_seconds = time.perf_counter() - started

    total = int(inside.sum())
    ws_labels, ws_count = label_periodic(inside)
    ws_sizes = _sizes(ws_labels, ws_count)
    del ws_labels

    # Aspects: connected regions of one sign inside the workspace.
    aspect_labels = np.zeros((n, n, n), np.int32)
    aspect_sign, offset = [], 0
    for s in (1, -1):
        labels, count = label_periodic(inside & (sign == s))
        aspect_labels[labels > 0] = labels[labels > 0] + offset
        aspect_sign += [s] * count
        offset += count
    aspect_sizes = _sizes(aspect_labels, offset)
    aspect_keep = _kept(aspect_sizes, total)

    # Sheets: connected regions of one (sign, basic component); each lies in one aspect.
    sheets_per_aspect = np.zeros(offset, np.int64)
    sheets_raw = 0
    for s in (1, -1):
        for c in range(joint_space.n_components):
            mask = inside & (sign == s) & (component == c)
            if not mask.any():
                continue
            labels, count = label_periodic(mask)
            sheets_raw += count
            sizes = _sizes(labels, count)
            keep = np.nonzero(_kept(sizes, total))[0] + 1
            if not len(keep):
                continue
            # The aspect of each kept sheet: the aspect label of any of its cells.
            flat = labels.ravel()
            index = np.nonzero(np.isin(flat, keep))[0]
            _, first = np.unique(flat[index], return_index=True)
            owners = aspect_labels.ravel()[index[first]] - 1
            np.add.at(sheets_per_aspect, owners, 1)
    kept_aspects = np.nonzero(aspect_keep)[0]
    seconds = time.perf_counter() - started
    return {
        "cells": n**3,
        "seconds": seconds,
        "cpu_seconds": time.process_time() - cpu,
        "evaluate_seconds": evaluate_seconds,
        "label_seconds": seconds - evaluate_seconds,
        "inside_cells": total,
        "workspace_components_raw": int(ws_count),
        "workspace_components": int(_kept(ws_sizes, total).sum()),
        "aspects_raw": int(offset),
        "aspects": int(aspect_keep.sum()),
        "aspect_signs": [int(aspect_sign[a]) for a in kept_aspects],
        "sheets_raw": int(sheets_raw),
        "sheets_per_aspect": sorted((int(sheets_per_aspect[a]) for a in kept_aspects), reverse=True),
    }


# --------------------------------------------------------------------------- octree

def octree_run(geometry, depth, memory="rss"):
    """Build the analysis once; returns (analysis, figures)."""
    with count_fk() as fk, PeakMemory(memory) as peak:
        started, cpu = time.perf_counter(), time.process_time()
        analysis = build_analysis(geometry, depth)
        seconds = time.perf_counter() - started
        cpu_seconds = time.process_time() - cpu
    summary = analysis.summary
    figures = {
        "seconds": seconds,
        "cpu_seconds": cpu_seconds,
        "build_seconds": summary.octree.build_seconds,
        "leaves": summary.octree.leaves,
        "boundary_leaves": summary.octree.boundary_leaves,
        "joint_leaves": summary.joint_space.leaves,
        "basic_components": int(analysis.joint_space.n_components),
        "fk_calls": fk.calls,
        "fk_vectors": fk.vectors,
        "fk_patched": fk.patched,
        "peak_mib": peak.peak_mib,
        "memory_method": peak.method,
        "workspace_components": summary.workspace.components,
        "aspects": len(summary.aspects),
        "aspect_signs": [a.det_sign for a in summary.aspects],
        "sheets_per_aspect": sorted((a.basic_regions for a in summary.aspects), reverse=True),
        "uniqueness_domains": len(summary.uniqueness_domains),
        "unjoined_fragments": [a.fragments for a in summary.aspects],
        "verified": summary.verified,
        "failed_checks": [check.name for check in summary.failed_checks],
    }
    return analysis, figures


def run_depth(geometry, depth, memory="rss"):
    analysis, octree = octree_run(geometry, depth, memory)
    with PeakMemory(memory) as peak:
        dense = dense_baseline(geometry, depth, analysis.joint_space)
    dense["peak_mib"] = peak.peak_mib
    dense["memory_method"] = peak.method
    return {
        "depth": depth,
        "octree": octree,
        "dense": dense,
        "ratios": {
            "time": octree["seconds"] / dense["seconds"],
            "cpu_time": octree["cpu_seconds"] / dense["cpu_seconds"],
            "cells": octree["leaves"] / dense["cells"],
            "speedup": dense["seconds"] / octree["seconds"],
            "fewer_cells": dense["cells"] / octree["leaves"],
        },
        "agreement": {
            "workspace_components": octree["workspace_components"] == dense["workspace_components"],
            "aspects": octree["aspects"] == dense["aspects"],
            "sheets_per_aspect": octree["sheets_per_aspect"] == dense["sheets_per_aspect"],
        },
    }


def moonshot_run(geometry, rows, memory="rss"):
    """The depth-9 build, when the analysis allows that depth and depth 8 predicts it affordable.

    Returns ``{"depth", "seconds", "cpu_seconds", "peak_mib", "reason"}``; the
    figures are None and ``reason`` says why when it was not run.
    """
    figures = {"depth": MOONSHOT_DEPTH, "seconds": None, "cpu_seconds": None, "peak_mib": None, "reason": None}
    by_depth = {r["depth"]: r for r in rows}
    if MAX_DEPTH < MOONSHOT_DEPTH:
        return {**figures, "reason": f"the analysis allows depths up to {MAX_DEPTH} (MAX_DEPTH)"}
    if MOONSHOT_DEPTH - 1 not in by_depth:
        return {**figures, "reason": f"depth {MOONSHOT_DEPTH - 1} was not run, so there is no prediction"}
    last = by_depth[MOONSHOT_DEPTH - 1]["octree"]["seconds"]
    previous = by_depth.get(MOONSHOT_DEPTH - 2)
    # The measured growth of the last level, or the dense grid's 8x without it.
    predicted = last * (last / previous["octree"]["seconds"] if previous else 8.0)
    limit = GOALS["depth9_dense_depth8_ratio"] * by_depth[MOONSHOT_DEPTH - 1]["dense"]["seconds"]
    if predicted > 2 * limit:
        return {**figures, "reason": f"predicted {predicted:.0f} s from the last levels, beyond twice the goal's "
                                     f"{limit:.0f} s: not affordable"}
    _, octree = octree_run(geometry, MOONSHOT_DEPTH, memory)
    return {**figures, "seconds": octree["seconds"], "cpu_seconds": octree["cpu_seconds"],
            "peak_mib": octree["peak_mib"]}


def family_runs(rows, memory="rss"):
    """Issue 23's example of each new family at the default depth, beside the seed's build there.

    Returns one row per family: :func:`run_depth`'s figures, its ``name`` and
    ``seed_ratio``, the wall and CPU times over the seed's in this run.
    """
    seed = next((r for r in rows if r["depth"] == DEFAULT_DEPTH), None)
    seed_octree = seed["octree"] if seed else octree_run(WENGER_CHABLAT, DEFAULT_DEPTH, memory)[1]
    out = []
    for name, path in FAMILY_EXAMPLES.items():
        row = run_depth(Manipulator.from_dict(json.loads(path.read_text())), DEFAULT_DEPTH, memory)
        o = row["octree"]
        row.update(name=name, seed_seconds=seed_octree["seconds"], seed_cpu_seconds=seed_octree["cpu_seconds"],
                   seed_ratio={"time": o["seconds"] / seed_octree["seconds"],
                               "cpu_time": o["cpu_seconds"] / seed_octree["cpu_seconds"]})
        out.append(row)
        print(f"  {name} done: octree {o['seconds']:.1f} s", file=sys.stderr, flush=True)
    return out


_COLD_START = ("import time; started = time.perf_counter(); from kinematics import WENGER_CHABLAT; "
               "from octree_store import build_analysis; build_analysis(WENGER_CHABLAT, {depth}); "
               "print(time.perf_counter() - started)")


def kernel_start(depth=5):
    """Cost of compiling the numba kernels: a depth-``depth`` build in a fresh process, cold and cached.

    The first run has an empty numba cache (``NUMBA_CACHE_DIR`` set to a new
    directory), so it compiles every kernel; the second loads them from the
    cache the first left.  Returns the two wall times and their difference.
    """
    root = str(Path(__file__).resolve().parents[1])
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache,
               "PYTHONPATH": os.pathsep.join(filter(None, [root, os.environ.get("PYTHONPATH")]))}
        seconds = [float(subprocess.run([sys.executable, "-c", _COLD_START.format(depth=depth)], env=env,
                                        capture_output=True, text=True, check=True).stdout)
                   for _ in range(2)]
    return {"depth": depth, "cold_seconds": seconds[0], "cached_seconds": seconds[1],
            "compile_seconds": seconds[0] - seconds[1]}


# --------------------------------------------------------------------------- report

def growth(rows):
    out = {}
    by_depth = {r["depth"]: r for r in rows}
    for d, row in by_depth.items():
        if d - 1 in by_depth:
            prev = by_depth[d - 1]["octree"]
            out[d] = {"time": row["octree"]["seconds"] / prev["seconds"],
                      "cpu_time": row["octree"]["cpu_seconds"] / prev["cpu_seconds"],
                      "leaves": row["octree"]["leaves"] / prev["leaves"],
                      "fk_vectors": row["octree"]["fk_vectors"] / max(prev["fk_vectors"], 1)}
    return out


def goals(rows, growth_figures, moonshot=None, families=None):
    by_depth = {r["depth"]: r for r in rows}

    def check(value, limit):
        if value is None:
            return {"value": None, "limit": limit, "met": None}
        return {"value": value, "limit": limit, "met": bool(value <= limit)}

    def ratio(d):
        return by_depth[d]["ratios"]["time"] if d in by_depth else None

    worst = max((g["leaves"] for g in growth_figures.values()), default=None)
    d8 = by_depth.get(8)
    measured = moonshot is not None and moonshot["seconds"] is not None and d8 is not None
    # Depth 9 against the dense grid's depth-9 time, 8x its depth-8 time in this run.
    depth9_ratio = moonshot["seconds"] / d8["dense"]["seconds"] if measured else None
    return {
        "depth 7 time <= 3x dense": check(ratio(7), GOALS["depth7_dense_ratio"]),
        "depth 8 time <= 1x dense": check(ratio(8), GOALS["depth8_dense_ratio"]),
        "leaves growth <= 4.5x per level (worst)": check(worst, GOALS["leaves_growth_per_level"]),
        "depth 9 time <= 8x dense depth 8": check(depth9_ratio, GOALS["depth9_dense_depth8_ratio"]),
        "depth 9 peak memory <= 3 GiB (MiB)": check(moonshot["peak_mib"] if measured else None,
                                                    GOALS["depth9_peak_mib"]),
        **{f"{row['name']} default depth <= 2x the seed's": check(row["seed_ratio"]["time"], GOALS["family_seed_ratio"])
           for row in families or ()},
    }


def print_report(figures):
    rows = figures["depths"]
    print("analysis benchmark, wenger-chablat (times wall-clock; cpu in brackets)")
    print(f"  memory: {rows[0]['octree']['memory_method'] if rows else '-'}")
    if rows:
        print(f"  FK counted in: {', '.join(rows[0]['octree']['fk_patched'])}")
    head = (f"{'d':>2} | {'octree s':>15} {'leaves':>8} {'js leaves':>9} {'FK vecs':>9} {'peak MiB':>8}"
            f" | {'dense s':>15} {'cells':>9} {'peak MiB':>8} | {'t oct/den':>9} {'cell oct/den':>12}")
    print(head)
    print("-" * len(head))
    for r in rows:
        o, d, q = r["octree"], r["dense"], r["ratios"]
        print(f"{r['depth']:>2} | {o['seconds']:7.2f} ({o['cpu_seconds']:6.1f}) {o['leaves']:>8} "
              f"{o['joint_leaves']:>9} {o['fk_vectors']:>9} {o['peak_mib']:>8.0f}"
              f" | {d['seconds']:7.2f} ({d['cpu_seconds']:6.1f}) {d['cells']:>9} {d['peak_mib']:>8.0f}"
              f" | {q['time']:>9.3f} {q['cells']:>12.4f}")
    print()
    for r in rows:
        o = r["octree"]
        print(f"  d={r['depth']}: unjoined fragments per aspect {o['unjoined_fragments']}, sheets per aspect "
              f"{o['sheets_per_aspect']}, verified {o['verified']}"
              + (f" (failed: {', '.join(o['failed_checks'])})" if o["failed_checks"] else ""))
    print()
    print("labels, octree vs dense (dense: tiny components < 0.1% of the workspace dropped; raw in brackets)")
    for r in rows:
        o, d, a = r["octree"], r["dense"], r["agreement"]
        print(f"  d={r['depth']}: workspace components {o['workspace_components']} vs "
              f"{d['workspace_components']} ({d['workspace_components_raw']}) "
              f"[{'same' if a['workspace_components'] else 'DIFFERENT'}]; "
              f"aspects {o['aspects']} vs {d['aspects']} ({d['aspects_raw']}) "
              f"[{'same' if a['aspects'] else 'DIFFERENT'}]; "
              f"sheets per aspect {o['sheets_per_aspect']} vs {d['sheets_per_aspect']} "
              f"(raw sheets {d['sheets_raw']}) [{'same' if a['sheets_per_aspect'] else 'different'}]")
    if figures["growth"]:
        print()
        print("cost growth per level (octree)")
        for d, g in sorted(figures["growth"].items()):
            print(f"  {d - 1}->{d}: time x{g['time']:.2f} (cpu x{g['cpu_time']:.2f}), "
                  f"leaves x{g['leaves']:.2f}, FK vectors x{g['fk_vectors']:.2f}")
    moonshot, kernels = figures["moonshot"], figures["kernels"]
    if moonshot:
        print()
        if moonshot["seconds"] is None:
            print(f"depth {moonshot['depth']}: not built, {moonshot['reason']}")
        else:
            print(f"depth {moonshot['depth']}: octree {moonshot['seconds']:.1f} s "
                  f"({moonshot['cpu_seconds']:.1f} CPU s), peak {moonshot['peak_mib']:.0f} MiB")
    if kernels:
        print()
        print(f"numba kernels: a depth-{kernels['depth']} build in a fresh process takes "
              f"{kernels['cold_seconds']:.1f} s with an empty cache, {kernels['cached_seconds']:.1f} s with it: "
              f"{kernels['compile_seconds']:.1f} s of compilation, once per machine")
    for row in figures.get("families") or ():
        o, d, a = row["octree"], row["dense"], row["agreement"]
        if row is figures["families"][0]:
            print()
            print(f"new families at depth {row['depth']}, beside the seed's {row['seed_seconds']:.2f} s "
                  f"({row['seed_cpu_seconds']:.1f} CPU s)")
        print(f"  {row['name']}: octree {o['seconds']:.2f} s ({o['cpu_seconds']:.1f}), {o['leaves']} leaves, "
              f"x{row['seed_ratio']['time']:.2f} the seed (cpu x{row['seed_ratio']['cpu_time']:.2f}); aspects "
              f"{o['aspects']} vs dense {d['aspects']} [{'same' if a['aspects'] else 'DIFFERENT'}]; verified "
              f"{o['verified']}" + (f" (failed: {', '.join(o['failed_checks'])})" if o["failed_checks"] else ""))
    print()
    print("goals")
    for name, goal in figures["goals"].items():
        if goal["met"] is None:
            status = "not measured"
        else:
            status = f"{goal['value']:.2f} -> {'met' if goal['met'] else 'NOT met'}"
        print(f"  {name:<40} {status}")


def main(argv=None):
    """Run the benchmark; returns its figures as a dict."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--depths", type=int, nargs="+", default=[6, 7, 8])
    parser.add_argument("--quick", action="store_true", help="smoke run: depth 5 only")
    parser.add_argument("--memory", choices=("rss", "tracemalloc"), default="rss",
                        help="peak memory measure (tracemalloc slows the build)")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON too")
    parser.add_argument("--moonshot", action="store_true",
                        help=f"also build depth {MOONSHOT_DEPTH} when allowed and predicted affordable")
    parser.add_argument("--cold-start", action="store_true",
                        help="measure the numba kernels' compilation in fresh processes (about a minute)")
    parser.add_argument("--families", action="store_true",
                        help=f"also build the 3-PRR and 3-RRR examples at the default depth ({DEFAULT_DEPTH})")
    args = parser.parse_args(argv)
    depths = [5] if args.quick else sorted(set(args.depths))

    geometry = WENGER_CHABLAT
    kernels = kernel_start() if args.cold_start else None
    rows = []
    for depth in depths:
        rows.append(run_depth(geometry, depth, args.memory))
        print(f"  depth {depth} done: octree {rows[-1]['octree']['seconds']:.1f} s, "
              f"dense {rows[-1]['dense']['seconds']:.1f} s", file=sys.stderr, flush=True)
    growth_figures = growth(rows)
    moonshot = moonshot_run(geometry, rows, args.memory) if args.moonshot else None
    families = family_runs(rows, args.memory) if args.families else None
    figures = {"geometry": "wenger-chablat", "depths": rows, "growth": growth_figures, "moonshot": moonshot,
               "kernels": kernels, "families": families, "goals": goals(rows, growth_figures, moonshot, families)}
    print_report(figures)
    if args.json:
        print(json.dumps(figures, indent=2, default=float))
    return figures


if __name__ == "__main__":
    main()
