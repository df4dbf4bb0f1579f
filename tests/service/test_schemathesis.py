"""Schema-driven fuzzing of the whole API: no 5xx, every answer as documented.

Hypothesis generates the cases from the app's own OpenAPI schema (valid and
invalid bodies alike); each answer must be a documented status with a body
and content type matching the schema.
"""
from __future__ import annotations

import atexit
import shutil
import tempfile

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import (
    content_type_conformance,
    not_a_server_error,
    response_schema_conformance,
    status_code_conformance,
)

from service.app import create_app
from service.settings import Settings

EXAMPLES_PER_OPERATION = 70  # per phase and operation: over 1000 cases in all
CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance, response_schema_conformance]
CASES: dict[str, int] = {}


# The schema is loaded when the module is collected (schemathesis's lazy
# fixture loader does not work with this pytest), so the app is built then,
# on a throw-away database.
_DATABASE_DIR = tempfile.mkdtemp(prefix="assembly-modes-fuzz-")
atexit.register(shutil.rmtree, _DATABASE_DIR, ignore_errors=True)  # even if no test here runs
APP = create_app(Settings(database_url=f"sqlite:///{_DATABASE_DIR}/fuzz.db", default_depth=5, max_poses=200))
schema = schemathesis.openapi.from_asgi("/openapi.json", APP)


@pytest.fixture(scope="module", autouse=True)
def ready_seed(seed_analysis):
    """The seed analysis stored, so that classify is fuzzed on a ready analysis too."""
    assert seed_analysis.key == APP.state.registry.register_seed()[0].id
    APP.state.registry.store.save(seed_analysis)
    APP.state.registry.queue.mark_ready(seed_analysis.key)
    yield
    APP.state.registry.close()


@schema.parametrize()
@settings(max_examples=EXAMPLES_PER_OPERATION, deadline=None, derandomize=True,
          suppress_health_check=list(HealthCheck))
def test_api_conforms_to_its_schema(case):
    CASES[case.operation.label] = CASES.get(case.operation.label, 0) + 1
    case.call_and_validate(checks=CHECKS)


def test_zz_enough_cases_ran():
    if len(CASES) < 8:
        pytest.skip("the schema tests did not all run in this session")
    print(f"\nschemathesis cases: {sum(CASES.values())} {CASES}")
    assert sum(CASES.values()) >= 1000
