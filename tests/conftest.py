"""Fixtures shared by every test package."""
import pytest
import sqlalchemy as sa

from kinematics import WENGER_CHABLAT
from octree_store import build_analysis

from other_geometries import SECOND


@pytest.fixture(scope="session")
def seed_analysis_depth7():
    """The seed analysis at depth 7, the default, built once per session (30-60 s), with its progress stages.

    Every test that uses it is marked slow (checked at collection, below).
    """
    stages = []
    analysis = build_analysis(WENGER_CHABLAT, 7, progress=lambda f, s: stages.append((f, s)))
    analysis.stages = stages
    return analysis


@pytest.fixture(scope="session")
def seed_analysis_depth5():
    """The seed analysis at depth 5, the smallest that builds: a real analysis in seconds, for the fast loop."""
    return build_analysis(WENGER_CHABLAT, 5)


@pytest.fixture(scope="session")
def second_analysis_depth5():
    """Issue 11's second geometry (tests/other_geometries.py) at depth 5: too coarse to verify, built in seconds."""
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


def pytest_collection_modifyitems(config, items):
    """Refuse a test on the depth-7 build that is not marked slow: it would make the fast loop wait for that build."""
    unmarked = [item.nodeid for item in items
                if "seed_analysis_depth7" in getattr(item, "fixturenames", ()) and item.get_closest_marker("slow") is None]
    if unmarked:
        raise pytest.UsageError("tests on seed_analysis_depth7 must be marked slow (@pytest.mark.slow): "
                                + ", ".join(unmarked))
