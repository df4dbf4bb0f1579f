"""Smoke runs of the benchmarks: the figures are consistent; timings are never asserted."""
import importlib
import importlib.util
import json
import re
import shutil
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def _load(name):
    spec = importlib.util.spec_from_file_location(f"_bench_{name}", BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def bench_analysis():
    return _load("bench_analysis")


@pytest.mark.slow
def test_bench_analysis_quick(bench_analysis, capsys):
    import kinematics.forward
    import octree_store.classify

    original = kinematics.forward.forward_kinematics
    figures = bench_analysis.main(["--quick"])
    assert "goals" in capsys.readouterr().out

    # The FK counter was removed again.
    assert octree_store.classify.forward_kinematics is original

    (row,) = figures["depths"]
    assert row["depth"] == 5
    octree, dense = row["octree"], row["dense"]
    assert octree["leaves"] > 0
    assert octree["joint_leaves"] > 0
    assert octree["fk_vectors"] > 0 and octree["fk_calls"] > 0
    assert set(bench_analysis.FK_MODULES) <= set(octree["fk_patched"])
    assert octree["peak_mib"] is not None and octree["peak_mib"] >= 0
    assert dense["cells"] == 8**5
    assert 0 < dense["inside_cells"] < dense["cells"]
    assert octree["workspace_components"] == dense["workspace_components"]
    assert row["agreement"]["workspace_components"] is True
    assert row["ratios"]["cells"] == pytest.approx(octree["leaves"] / dense["cells"])
    # Depth 5 alone: no growth, and the timing goals are not measured.
    assert figures["growth"] == {}
    assert all(goal["met"] is None for goal in figures["goals"].values())
    assert figures["moonshot"] is None and figures["kernels"] is None


def _row(bench_analysis, depth, octree_seconds, dense_seconds, peak_mib, leaves=10):
    octree = {"seconds": octree_seconds, "cpu_seconds": octree_seconds, "peak_mib": peak_mib, "leaves": leaves,
              "fk_vectors": 1}
    dense = {"seconds": dense_seconds, "cpu_seconds": dense_seconds, "cells": 8**depth}
    return {"depth": depth, "octree": octree, "dense": dense,
            "ratios": {"time": octree_seconds / dense_seconds, "speedup": dense_seconds / octree_seconds,
                       "fewer_cells": 8**depth / leaves}}


def test_issue_goals_are_the_ratios_to_the_dense_grid_the_leaves_growth_and_depth_9(bench_analysis):
    rows = [_row(bench_analysis, 7, 6.0, 2.0, 500.0, leaves=1000), _row(bench_analysis, 8, 10.0, 10.0, 1400.0,
                                                                        leaves=5000)]
    goals = bench_analysis.goals(rows, bench_analysis.growth(rows),
                                 {"depth": 9, "seconds": 70.0, "cpu_seconds": 70.0, "peak_mib": 3100.0})
    assert goals["depth 7 time <= 3x dense"] == {"value": 3.0, "limit": 3.0, "met": True}
    assert goals["depth 8 time <= 1x dense"] == {"value": 1.0, "limit": 1.0, "met": True}
    assert goals["leaves growth <= 4.5x per level (worst)"] == {"value": 5.0, "limit": 4.5, "met": False}
    # Depth 9 against 8x the dense grid's depth-8 time of the same run: 70 s over 10 s.
    assert goals["depth 9 time <= 8x dense depth 8"] == {"value": 7.0, "limit": 8.0, "met": True}
    assert goals["depth 9 peak memory <= 3 GiB (MiB)"] == {"value": 3100.0, "limit": 3072.0, "met": False}
    slower = bench_analysis.goals(rows[:1] + [_row(bench_analysis, 8, 10.5, 10.0, 1.0)], {}, None)
    assert slower["depth 8 time <= 1x dense"]["met"] is False
    assert slower["depth 9 time <= 8x dense depth 8"]["met"] is None


def test_moonshot_says_why_it_was_not_built(bench_analysis, monkeypatch):
    rows = [_row(bench_analysis, 7, 10.0, 1.0, 1.0), _row(bench_analysis, 8, 60.0, 10.0, 1.0)]
    skipped = bench_analysis.moonshot_run(None, rows)
    assert skipped["seconds"] is None and "MAX_DEPTH" in skipped["reason"]
    monkeypatch.setattr(bench_analysis, "MAX_DEPTH", 9)
    # 60 s at depth 8 after 10 s at depth 7 predicts 360 s, beyond twice the goal.
    assert "predicted 360 s" in bench_analysis.moonshot_run(None, rows)["reason"]
    assert "depth 8 was not run" in bench_analysis.moonshot_run(None, rows[:1])["reason"]


def test_merge_seam_joins_labels_across_phi(bench_analysis):
    import numpy as np

    mask = np.zeros((2, 2, 6), bool)
    mask[0, 0, :2] = True   # touches the first slab
    mask[0, 0, 4:] = True   # touches the last slab
    mask[1, 1, 2:4] = True  # interior, apart
    labels, count = bench_analysis.label_periodic(mask)
    assert count == 2
    assert labels[0, 0, 0] == labels[0, 0, 5] != labels[1, 1, 2]


@pytest.mark.slow
def test_bench_compare_quick(capsys):
    figures = _load("bench_compare").main(["--quick"])
    assert "with two" in capsys.readouterr().out
    for run, workers in zip(figures["sweeps"], (1, 2), strict=True):
        assert run["workers"] == workers and run["status"] == "complete" and run["ready"] == run["designs"] == 2
        assert sum(run["jobs_per_worker"]) == 2  # every job built exactly once
    assert figures["poll"]["designs"] == 64 and figures["poll"]["poll_ms_median"] > 0


@pytest.mark.slow
def test_bench_figures_quick(capsys):
    from service.figures import FIGURES

    figures = _load("bench_figures").main(["--quick"])
    out = capsys.readouterr().out
    assert "baseline: aspects as" in out and "goal:" in out
    assert figures["depth"] == 5 and figures["goal_met"] is None  # the goal is for depth 7 only
    rendered = {name for name in FIGURES if any(f.startswith(name) for f in figures["figures"])}
    assert rendered == set(FIGURES) and len(figures["figures"]) == len(FIGURES)  # quick: one file each
    assert all(r["bytes"] > 0 and r["seconds"] > 0 for r in figures["figures"].values())
    assert figures["baseline"]["voxel_bytes"] > 0


TINY = {"fk": ["--n", "200", "--baseline-n", "20", "--repeats", "1"], "analysis": ["--quick"],
        "plan": ["--depth", "5", "--pairs", "5", "--baseline-pairs", "2"],
        "load": ["--depth", "5", "--duration", "1", "--connections", "4", "--threads", "1"]}
MARKED = re.compile(r"<!-- generated:(\w+) -->\n.*?<!-- /generated:\1 -->", re.S)


@pytest.fixture(scope="module")
def runner():
    sys.path.insert(0, str(BENCHMARKS.parent))
    return importlib.import_module("benchmarks.__main__")


@pytest.mark.slow
def test_runner_writes_every_section_and_keeps_the_prose(runner, tmp_path):
    if shutil.which("wrk") is None:
        pytest.skip("wrk is not installed (apt-get install wrk; .ci/run does)")
    page = tmp_path / "performance.md"
    shutil.copy(BENCHMARKS.parent / "docs" / "performance.md", page)
    before = page.read_text()
    figures = runner.run(TINY)
    assert runner.write(page, figures) == list(TINY)
    after = page.read_text()
    # The hand-written text around the sections is untouched.
    assert MARKED.sub("", after) == MARKED.sub("", before)
    sections = dict(re.findall(r"<!-- generated:(\w+) -->\n(.*?)<!-- /generated:", after, re.S))
    assert set(sections) == set(TINY)
    assert all(section.startswith(f"`python benchmarks/bench_{name}.py {' '.join(TINY[name])}`: ")
               for name, section in sections.items())
    assert "| `kinematics.forward_kinematics` (batched) | 200 |" in sections["fk"]
    assert sections["analysis"].count("\n| 5 |") == 1
    # Each figure beside its baseline, from the same run.
    fk, load = figures["fk"], figures["load"]
    assert fk["speedup"] == pytest.approx(fk["baseline_us_per_vector"] / fk["fast_us_per_vector"])
    assert set(load["scenarios"]) == {"classify_one", "classify_1000", "plan"}
    for scenario in load["scenarios"].values():
        assert scenario["requests"] > 0 and scenario["errors"] == 0
        assert scenario["ratio_to_baseline"] == pytest.approx(scenario["rps"] / scenario["baseline_rps"])
    assert load["goals"]["no_errors"]["met"] is True
    # Rewriting with the same figures changes nothing: the sections are replaced, not appended.
    runner.write(page, figures)
    assert page.read_text() == after


def test_runner_refuses_a_page_without_the_markers(runner, tmp_path):
    page = tmp_path / "performance.md"
    page.write_text("# no markers\n")
    with pytest.raises(SystemExit, match="generated:fk"):
        runner.write(page, {"fk": {}})


@pytest.mark.slow
def test_measure_case3_quick(capsys):
    figures = _load("measure_case3").main(["--depth", "6", "--pairs", "300", "--geometries", "seed"])
    out = capsys.readouterr().out
    assert "| arrives |" in out and "closed under continuation" in out
    seed = figures["seed"]
    assert sum(seed["counts"]) == seed["case3"] > 0
    assert seed["counts"][3] == 0  # a straight segment stays in the box of joint limits
    assert sum(seed["safe_counts"]) == seed["safe_pairs"]
    assert 0.9 <= seed["half_step_agreement"] <= 1.0


@pytest.mark.slow
def test_compare_outputs_writes_the_same_files_twice(tmp_path):
    compare = _load("compare_outputs")
    first = compare.main([str(tmp_path / "first"), "--cases", "seed-5", "--poses", "300"])
    second = compare.main([str(tmp_path / "second"), "--cases", "seed-5", "--poses", "300"])
    assert [path.name for path in first] == ["seed-5-summary.json", "seed-5-arrays.json", "seed-5-classify.json"]
    # A build is reproducible, so the dumps are: a difference between two versions is theirs.
    assert [path.read_bytes() for path in first] == [path.read_bytes() for path in second]
    classified = json.loads(first[2].read_text())
    assert len(classified) == 600 and {entry["in_workspace"] for entry in classified} == {True, False}
    assert "build_seconds" not in json.loads(first[0].read_text())["octree"]
