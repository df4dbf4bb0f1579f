"""The octree_store suite runs on the seed analysis at the default depth (tests/conftest.py)."""
import pytest


@pytest.fixture(scope="session")
def seed_analysis(seed_analysis_default_depth):
    return seed_analysis_default_depth
