"""Fixtures shared by every test package."""
import pytest

from kinematics import WENGER_CHABLAT
from octree_store import DEFAULT_DEPTH, build_analysis


@pytest.fixture(scope="session")
def seed_analysis_default_depth():
    """The seed analysis at the default depth, built once per session (30-60 s), with its progress stages."""
    stages = []
    analysis = build_analysis(WENGER_CHABLAT, DEFAULT_DEPTH, progress=lambda f, s: stages.append((f, s)))
    analysis.stages = stages
    return analysis
