"""Bad input at the HTTP boundary, fuzzed with hypothesis.

Geometry, poses, joints, plan and registration bodies are damaged one field
at a time (NaN, infinities, huge numbers, empty lists, wrong shapes, wrong
types, unknown fields): the answer is always a 4xx whose errors point into
the damaged field, or a 2xx when the damage happens to leave valid input,
never a 5xx.  Also the request-size and nesting-depth limits.
"""
from __future__ import annotations

import copy
import json
import math

import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, is_hypothesis_test, settings
from hypothesis import strategies as st

from kinematics import SEED_NAME
from octree_store.store import AnalysisStore
from service.app import create_app
from service.schemas import SEED_GEOMETRY

CASES: dict[str, int] = {}  # the requests the running test posted, by what they damage
FUZZ = settings(max_examples=150, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

GEOMETRY_FIELDS = ("base", "platform", "platform_sides", "rho_min", "rho_max")

bad_numbers = st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 1e7, -1e7, 10**40, 0, -1, 0.0])
numbers = st.one_of(bad_numbers, st.floats(-100, 100), st.integers(-50, 50))
# Values no numeric, point or vector field accepts, whatever its shape.
wrong_types = st.one_of(st.text(max_size=4), st.dictionaries(st.text(max_size=3), numbers, max_size=2),
                        st.lists(st.text(max_size=2), min_size=1, max_size=3))
anything = st.recursive(st.one_of(st.none(), st.booleans(), numbers, st.text(max_size=4)),
                        lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=3), inner,
                                                                                   max_size=3),
                        max_leaves=12)
vectors = st.lists(st.lists(numbers, min_size=0, max_size=5), min_size=0, max_size=6)


@pytest.fixture(autouse=True)
def enough_cases(request):
    """A fuzz test must post a request for each of its examples at least: fewer means hypothesis gave up early."""
    CASES.clear()
    yield
    if is_hypothesis_test(request.function):
        print(f"\nhttp fuzz cases of {request.node.name}: {sum(CASES.values())} {CASES}")
        assert sum(CASES.values()) >= FUZZ.max_examples, CASES


@pytest.fixture
def api(sqlite_url, make_settings, seed_analysis_depth5):
    store = AnalysisStore(sqlite_url)
    store.save(seed_analysis_depth5)
    store.engine.dispose()
    with TestClient(create_app(make_settings(sqlite_url, max_poses=50, max_body_bytes=64 * 1024))) as client:
        yield client


def _post(api, what: str, path: str, body) -> tuple[int, dict]:
    CASES[what] = CASES.get(what, 0) + 1
    # json.dumps writes NaN and Infinity as bare words, which Python's JSON
    # parser (and so the server's) reads back: those reach the validation.
    answer = api.post(path, content=json.dumps(body), headers={"content-type": "application/json"})
    assert answer.status_code < 500, (answer.status_code, answer.text)
    return answer.status_code, answer.json()


def _assert_errors_within(status: int, body: dict, *prefixes: list):
    """A 4xx whose every error lies inside one of ``prefixes`` (a location list)."""
    assert status in (413, 422), (status, body)
    locs = [error["loc"] for error in body["detail"]]
    assert locs and all(error["msg"] for error in body["detail"])
    assert all(any(loc[:len(prefix)] == prefix for prefix in prefixes) for loc in locs), (locs, prefixes)


@st.composite
def damaged_geometries(draw):
    """The seed geometry with one field replaced, removed, or an unknown one added; and that field."""
    geometry = copy.deepcopy(SEED_GEOMETRY)
    field = draw(st.sampled_from(GEOMETRY_FIELDS + ("unknown",)))
    if field == "unknown":
        name = draw(st.text(min_size=1, max_size=8).filter(lambda text: text not in GEOMETRY_FIELDS))
        geometry[name] = draw(anything)
        return geometry, name, True
    kind = draw(st.sampled_from(["wrong_type", "anything", "element", "remove"]))
    if kind == "remove":
        geometry.pop(field, None)
    elif kind == "wrong_type":
        geometry[field] = draw(wrong_types)
    elif kind == "anything":
        geometry[field] = draw(anything)
    else:
        value = geometry.get(field) or [[1.0, 2.0]] * 3
        value = list(value) if isinstance(value, list) else [value] * 3
        value[draw(st.integers(0, 2))] = draw(st.one_of(numbers, wrong_types, st.lists(numbers, max_size=3)))
        geometry[field] = value
    return geometry, field, kind == "wrong_type"


@pytest.mark.slow
@FUZZ
@given(damaged=damaged_geometries())
def test_damaged_geometry_is_refused_naming_a_geometry_field(api, damaged):
    geometry, field, surely_invalid = damaged
    status, body = _post(api, "geometry", "/v1/kinematics/inverse", {"geometry": geometry, "poses": [[10, 12, 0.5]]})
    if status == 200:
        assert not surely_invalid
        return
    # Damage to one field can surface at a field it constrains (platform
    # against platform_sides, rho_min against rho_max), never outside geometry.
    _assert_errors_within(status, body, ["body", "geometry"])
    named = {error["loc"][2] for error in body["detail"] if len(error["loc"]) > 2}
    assert named <= set(GEOMETRY_FIELDS) | {field}, named
    if surely_invalid:
        assert field in named, (field, body)


@pytest.mark.slow
@FUZZ
@given(poses=st.one_of(vectors, anything))
def test_bad_poses_are_refused_at_poses(api, poses):
    for what, path in (("inverse poses", "/v1/kinematics/inverse"),
                       ("classify poses", f"/v1/manipulators/{SEED_NAME}/classify")):
        body = {"geometry": SEED_GEOMETRY, "poses": poses} if what == "inverse poses" else {"poses": poses}
        status, answer = _post(api, what, path, body)
        if status == 200:
            assert len(answer["results"]) == len(poses) > 0
            assert all(len(pose) == 3 and all(math.isfinite(v) and abs(v) <= 1e6 for v in pose) for pose in poses)
        else:
            _assert_errors_within(status, answer, ["body", "poses"])


@pytest.mark.slow
@FUZZ
@given(joints=st.one_of(vectors, anything))
def test_bad_joints_are_refused_at_joints(api, joints):
    status, answer = _post(api, "forward joints", "/v1/kinematics/forward",
                           {"geometry": SEED_GEOMETRY, "joints": joints})
    if status == 200:
        assert len(answer["results"]) == len(joints) > 0
        assert all(len(vector) == 3 and all(0 < v <= 1e6 for v in vector) for vector in joints)
    else:
        _assert_errors_within(status, answer, ["body", "joints"])


@pytest.mark.slow
@FUZZ
@given(field=st.sampled_from(["start", "goal", "max_step", "unknown"]),
       value=st.one_of(st.lists(numbers, max_size=4), wrong_types, bad_numbers))
def test_bad_plan_fields_are_refused_at_that_field(api, field, value):
    body = {"start": [10.0, 12.0, 0.5], "goal": [10.5, 12.0, 0.5], field: value}
    status, answer = _post(api, "plan", f"/v1/manipulators/{SEED_NAME}/plan", body)
    if status != 200:
        _assert_errors_within(status, answer, ["body", field])


@pytest.mark.slow
@FUZZ
@given(field=st.sampled_from(["depth", "name", "geometry", "unknown"]), value=anything)
def test_bad_registrations_are_refused_at_that_field(api, field, value):
    status, answer = _post(api, "create", "/v1/manipulators", {"geometry": SEED_GEOMETRY, field: value})
    if status not in (200, 202):
        _assert_errors_within(status, answer, ["body", field])


@pytest.mark.slow
@FUZZ
@given(body=st.one_of(anything.filter(lambda value: not isinstance(value, dict)),
                      st.dictionaries(st.text(max_size=6), anything, max_size=3)))
def test_bodies_of_the_wrong_shape_are_refused(api, body):
    for path in ("/v1/kinematics/inverse", "/v1/kinematics/forward", "/v1/manipulators",
                 f"/v1/manipulators/{SEED_NAME}/classify", f"/v1/manipulators/{SEED_NAME}/plan"):
        status, answer = _post(api, "whole body", path, body)
        _assert_errors_within(status, answer, ["body"])


def test_over_large_bodies_are_413_before_being_read(api):
    pose = "[10.0, 12.0, 0.5]"
    body = '{"poses": [' + ", ".join([pose] * 5000) + "]}"  # about 90 KB: over the 64 KiB limit
    headers = {"content-type": "application/json"}
    declared = api.post(f"/v1/manipulators/{SEED_NAME}/classify", content=body, headers=headers)
    streamed = api.post(f"/v1/manipulators/{SEED_NAME}/classify", headers=headers,
                        content=(body[i:i + 4096].encode() for i in range(0, len(body), 4096)))
    for answer in (declared, streamed):
        assert answer.status_code == 413, answer.text
        assert answer.json()["detail"][0]["loc"] == ["body"]
        assert "65536 bytes" in answer.json()["detail"][0]["msg"]
    # Under the size limit but over the count limit: 413 naming the field.
    counted = api.post(f"/v1/manipulators/{SEED_NAME}/classify", json={"poses": [[10.0, 12.0, 0.5]] * 51})
    assert counted.status_code == 413 and counted.json()["detail"][0]["loc"] == ["body", "poses"]


@pytest.mark.parametrize("depth", [100, 5000, 30_000])
def test_deeply_nested_bodies_are_422(api, depth):
    body = '{"poses": ' + "[" * depth + "]" * depth + "}"
    answer = api.post("/v1/kinematics/inverse", content=body, headers={"content-type": "application/json"})
    assert answer.status_code in (413, 422), answer.text
    assert answer.json()["detail"][0]["loc"][0] == "body"
