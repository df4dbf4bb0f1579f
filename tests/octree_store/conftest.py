"""One seed analysis at the default depth, built once for the whole octree_store suite."""
import pytest

from kinematics import WENGER_CHABLAT
from octree_store import DEFAULT_DEPTH, build_analysis


@pytest.fixture(scope="session")
def seed_analysis():
    stages = []
    analysis = build_analysis(WENGER_CHABLAT, DEFAULT_DEPTH, progress=lambda f, s: stages.append((f, s)))
    analysis.stages = stages
    return analysis
