"""Fixtures shared by every test package."""
import pytest
import sqlalchemy as sa

from kinematics import WENGER_CHABLAT
from octree_store import DEFAULT_DEPTH, build_analysis


@pytest.fixture(scope="session")
def seed_analysis_default_depth():
    """The seed analysis at the default depth, built once per session (30-60 s), with its progress stages."""
    stages = []
    analysis = build_analysis(WENGER_CHABLAT, DEFAULT_DEPTH, progress=lambda f, s: stages.append((f, s)))
    analysis.stages = stages
    return analysis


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
