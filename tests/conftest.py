"""Fixtures shared by every test package."""
import fcntl
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import sqlalchemy as sa

from kinematics import WENGER_CHABLAT
from octree_store import build_analysis
from octree_store.analysis import analysis_key
from octree_store.store import AnalysisStore

from other_geometries import SECOND


_COMPILE_KERNELS = [
    # Every kernel a build calls, and the late ones from the start beside it (service.warmup).
    [sys.executable, "-c", "from kinematics import WENGER_CHABLAT; from octree_store import build_analysis; "
                           "build_analysis(WENGER_CHABLAT, 5)"],
    [sys.executable, "-m", "service.warmup"],
]


def pytest_configure(config):
    """Under xdist, fill numba's cache before the workers start.

    On a fresh clone (CI) the cache is empty, and each xdist worker, and each
    worker or server process a test starts in the first minute, would
    compile the same kernels at once: minutes of CPU on two cores.  Two
    processes fill it first instead (about 15 s; a few when it is full).
    """
    if getattr(config, "workerinput", None) is not None or not config.getoption("numprocesses", None):
        return
    processes = [subprocess.Popen(command, cwd=TESTS.parent, stdout=subprocess.DEVNULL) for command in _COMPILE_KERNELS]
    for process in processes:
        if process.wait(600):
            raise pytest.UsageError(f"compiling the kernels failed: {process.args}")


@pytest.fixture(scope="session")
def shared_analysis(tmp_path_factory, worker_id):
    """``shared_analysis(geometry, depth)``: an analysis built once per test run, whichever xdist worker asks first.

    Several test files need the same depth-6 and depth-7 analyses (30-60 s each) and the two
    xdist workers would each build them.  The first to ask builds it under a file lock and saves
    it in a SQLite store of the run's temp base; every caller, the builder too, gets it loaded
    back from that store, as the service serves analyses.  ``shared_analysis.stages(geometry,
    depth)`` is that build's progress: its ``(fraction, stage)`` pairs.  Each call loads a fresh
    copy, so a module fixture's copy is freed with its module.  Round trips through the store are
    tested on fresh depth-5 builds (tests/octree_store/test_store.py).
    """
    root = tmp_path_factory.getbasetemp()
    if worker_id != "master":
        root = root.parent  # the run's temp base, which both workers' own bases sit under
    folder = root / "shared-analyses"
    folder.mkdir(exist_ok=True)

    def analysis(geometry, depth):
        key = analysis_key(geometry, depth)
        stages_path = folder / f"{key}.stages.json"
        # One database per key: the two workers never wait on each other's writes.
        store = AnalysisStore(f"sqlite:///{folder / key}.db")
        try:
            with open(folder / f"{key}.lock", "w") as lock:
                fcntl.flock(lock, fcntl.LOCK_EX)
                if not stages_path.exists():
                    stages = []
                    built = build_analysis(geometry, depth, progress=lambda f, s: stages.append((f, s)))
                    store.save(built)
                    loaded = store.load(key)
                    # The copy the tests see is the build itself.
                    assert loaded.summary == built.summary
                    arrays, expected = loaded.to_arrays(), built.to_arrays()
                    assert arrays.keys() == expected.keys()
                    assert all(np.array_equal(arrays[name], expected[name]) for name in expected)
                    stages_path.write_text(json.dumps(stages))
                else:
                    loaded = store.load(key)
        finally:
            store.engine.dispose()
        return loaded

    def stages(geometry, depth):
        analysis(geometry, depth)
        written = (folder / f"{analysis_key(geometry, depth)}.stages.json").read_text()
        return [tuple(stage) for stage in json.loads(written)]

    analysis.stages = stages
    return analysis


@pytest.fixture(scope="session")
def seed_analysis_depth7(shared_analysis):
    """The seed analysis at depth 7, the default, built once per test run (30-60 s), with its progress stages.

    Every test that uses it is marked slow (checked at collection, below).
    """
    return shared_analysis(WENGER_CHABLAT, 7)


@pytest.fixture(scope="session")
def seed_analysis_depth5():
    """The seed analysis at depth 5, the smallest that builds: a real analysis in seconds, for the fast loop."""
    return build_analysis(WENGER_CHABLAT, 5)


@pytest.fixture(scope="session")
def second_analysis_depth5():
    """Issue 11's second geometry (tests/other_geometries.py) at depth 5, built in seconds.

    Since issue 23's aspect pinches its octree has the two aspects of the dense labelling;
    ``tests/octree_store/test_verify.py`` builds it with the earlier pinches where it needs an
    analysis whose aspect check fails.
    """
    return build_analysis(SECOND, 5)


POSTGRES = "postgresql+psycopg://postgres@127.0.0.1:5432/test"


@pytest.fixture(scope="session")
def postgres_admin():
    """An engine on the machine's PostgreSQL test database; the test is skipped, saying why, without one."""
    engine = sa.create_engine(POSTGRES)
    try:
        with engine.connect():
            pass
    except sa.exc.OperationalError as error:
        engine.dispose()
        pytest.skip(f"PostgreSQL unreachable at {POSTGRES}: {error}")
    yield engine
    engine.dispose()


TESTS = Path(__file__).resolve().parent
SLOWEST_FILES = [
    "service/test_figures.py", "service/test_worker_processes.py", "service/test_faults.py",
    "test_benchmarks_smoke.py", "service/test_family_routes.py",
    "service/test_explorer.py", "octree_store/test_safe_regions.py",
    "octree_store/test_correctness_targets.py", "octree_store/test_planning.py", "service/test_cli.py",
    "service/test_meshes.py", "service/test_worker_supervision.py", "service/test_designs.py",
    "octree_store/test_planning_pieces.py", "octree_store/test_verify.py", "test_readme.py",
    "service/test_manipulators.py",
]
"""The slowest test files, slowest first (measured with --durations on the 2-core machine: 20-190 s each).

They run first, every other file after them in collection order.  The README's command hands whole
files to the two xdist workers in this order (--dist loadfile --no-loadscope-reorder): taken last,
as xdist's own order (most tests first) did, a slow file kept one worker busy for minutes after the
other had finished.  The planner's pieces come after the family routes: both need the 3-RRR example's
depth-5 analysis, which the first to ask builds while the other would wait for it on the lock.
"""


FULL_MATRIX_ONLY = {
    "octree_store/test_correctness_targets.py": r"\[(third|prr_parallel)\]",
    "octree_store/test_planning_pieces.py": r"limited_cranks",
    "kinematics/test_families.py": r"ten_thousand_joint_vectors\[(prr_parallel|prr_skew|rrr_limited|rrr_wide)\]",
    "service/test_explorer.py": r"with_its_elbows",
    "service/test_figures.py": r"^test_cli_writes_every_figure|renders_from_the_seed_analysis\[path\]",
    "service/test_worker_processes.py": r"sweep_spreads|job_once\[sqlite\]|lease\[postgres\]|\[ctrl-c\]",
    "service/test_faults.py": r"\[graceful\]|locked\[postgres\]|stays_up\[postgres\]|rebuilt\[postgres",
    "service/test_worker_supervision.py": r"completes\[postgres\]",
    "service/test_warmup.py": r".",
    "test_benchmarks_smoke.py": r"compare_quick|figures_quick|runner_writes|compare_outputs|case3",
}
"""Tests that only the full matrix runs (marked ``acceptance`` here, by file and a regex of the test's name).

On the 2-core machine CI measured 24 minutes of pytest with them (2026-12-24), against its 15
minutes. Each leaves a cheaper sibling in the README's command: the same scenario on the other
database or signal, the correctness targets on the seed, the second geometry and the 3-PRR
example, the figures rendered in process, the benchmarks' analysis smoke run. ``pytest -m
acceptance`` runs them with the rest of the heavy measurements.
"""


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    """Mark the full matrix's tests, run the slowest files first; refuse a test on the depth-7 build that is not
    marked slow (it would make the fast loop wait for that build)."""
    full_matrix = {TESTS / name: re.compile(pattern) for name, pattern in FULL_MATRIX_ONLY.items()}
    for item in items:
        pattern = full_matrix.get(Path(item.path))
        if pattern is not None and pattern.search(item.name):
            item.add_marker(pytest.mark.acceptance)
    missing = [name for name in [*SLOWEST_FILES, *FULL_MATRIX_ONLY] if not (TESTS / name).is_file()]
    if missing:
        raise pytest.UsageError(f"SLOWEST_FILES or FULL_MATRIX_ONLY in {__file__} names files that are not there: "
                                f"{', '.join(missing)}")
    rank = {TESTS / name: k for k, name in enumerate(SLOWEST_FILES)}
    items.sort(key=lambda item: rank.get(Path(item.path), len(rank)))
    unmarked = [item.nodeid for item in items
                if "seed_analysis_depth7" in getattr(item, "fixturenames", ())
                and item.get_closest_marker("slow") is None]
    if unmarked:
        raise pytest.UsageError("tests on seed_analysis_depth7 must be marked slow (@pytest.mark.slow): "
                                + ", ".join(unmarked))


PACKAGES = ("kinematics", "octree_store", "service")
ENTRY_POINTS = {
    "service.cli.__main__": "`python -m service.cli`: tests/service/test_cli.py and the other CLI tests run it as a "
                            "subprocess, whose modules this process does not see",
}
"""Modules that only run as a program, in subprocesses of the tests."""


def package_modules() -> set[str]:
    """Every module of kinematics, octree_store and service, by its dotted name (a package by its own name)."""
    names = set()
    for package in PACKAGES:
        for path in (TESTS.parent / package).rglob("*.py"):
            parts = path.relative_to(TESTS.parent).with_suffix("").parts
            names.add(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return names


def _loaded_package_modules() -> list[str]:
    return sorted(name for name in sys.modules if name.partition(".")[0] in PACKAGES)


def _whole_run(config) -> bool:
    """The fast loop or the whole suite: every test file, no selection beyond ``-m "not slow"``."""
    return (config.args_source == pytest.Config.ArgsSource.TESTPATHS
            and config.getoption("markexpr") in ("", "not slow") and not config.getoption("keyword")
            and not config.getoption("deselect") and not config.getoption("lf", False))


_loaded_by_workers: set[str] = set()


def pytest_testnodedown(node, error):
    """Under xdist: the package modules each worker imported (sent in its ``workeroutput``)."""
    _loaded_by_workers.update(getattr(node, "workeroutput", {}).get("loaded_package_modules", ()))


def pytest_sessionfinish(session, exitstatus):
    """After a whole run that passed: fail it if some module of the packages was never imported.

    The fast loop must exercise every module (issue 25); a module that no
    test imports, not even through another, is untested there.  The
    modules each process imported are what counts (an xdist worker sends
    its own); programs run only as subprocesses are listed in ENTRY_POINTS.
    """
    config = session.config
    if getattr(config, "workerinput", None) is not None:
        config.workeroutput["loaded_package_modules"] = _loaded_package_modules()
        return
    if exitstatus != pytest.ExitCode.OK or config.getoption("collectonly") or not _whole_run(config):
        return
    missing = sorted(package_modules() - set(ENTRY_POINTS) - _loaded_by_workers - set(_loaded_package_modules()))
    reporter = config.pluginmanager.get_plugin("terminalreporter")
    if missing:
        reporter.write_line(f"modules no test imported: {', '.join(missing)}", red=True)
        session.exitstatus = pytest.ExitCode.TESTS_FAILED
    else:
        reporter.write_line(f"every module of {', '.join(PACKAGES)} was imported ({len(package_modules())})")
