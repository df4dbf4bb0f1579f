"""The HTTP API on every family: the Geometry union, IK per working mode, FK's tags, classify, working-mode volumes.

The kinematic answers are checked against the issue's formulas written here
and in tests/independent_families.py (elbows, working-mode signs, the second
FK solver), never against the product's own code path.
"""
from __future__ import annotations

import csv
import io

import numpy as np
import pytest
from fastapi.testclient import TestClient

import independent_families as independent
from kinematics import CELL_INSIDE, CELL_OUTSIDE, WENGER_CHABLAT, Manipulator
from octree_store.analysis import analysis_key
from other_geometries import NEW_FAMILIES, PRR_EXAMPLE, PRR_EXAMPLE_SPEC, RRR_EXAMPLE, RRR_EXAMPLE_SPEC
from service.app import create_app
from service.schemas import SEED_GEOMETRY

DEPTH = 5
EXAMPLES = {"prr_example": PRR_EXAMPLE_SPEC, "rrr_example": RRR_EXAMPLE_SPEC}


@pytest.fixture(scope="module")
def family_api(tmp_path_factory, shared_analysis, make_settings_module):
    """An app holding the two example geometries' depth-5 analyses, registered under their names."""
    from octree_store.store import AnalysisStore

    url = f"sqlite:///{tmp_path_factory.mktemp('families') / 'service.db'}"
    store = AnalysisStore(url)
    for geometry in (PRR_EXAMPLE, RRR_EXAMPLE):
        store.save(shared_analysis(geometry, DEPTH))
    store.engine.dispose()
    with TestClient(create_app(make_settings_module(url))) as client:
        for name, spec in EXAMPLES.items():
            answer = client.post("/v1/manipulators", json={"geometry": spec, "depth": DEPTH, "name": name})
            assert answer.status_code == 202 and answer.json()["status"] == "ready", answer.text
        yield client


@pytest.fixture(scope="module")
def make_settings_module():
    from service.settings import Settings

    def make(url):
        return Settings(database_url=url, default_depth=DEPTH, max_poses=5000, compile_ahead=False)
    return make


@pytest.fixture
def api(sqlite_url, make_settings):
    with TestClient(create_app(make_settings(sqlite_url, max_poses=5000))) as client:
        yield client


def _spec(geometry: Manipulator):
    return geometry.to_dict()


def _platform_points(geometry, poses):
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    p = np.asarray(geometry.platform, float)
    return poses[:, None, :2] + np.stack([c[:, None] * p[:, 0] - s[:, None] * p[:, 1],
                                          s[:, None] * p[:, 0] + c[:, None] * p[:, 1]], axis=-1)


def _reachable(geometry, poses):
    """Whether each leg's IK has solutions at poses (n, 3), from the issue's geometry alone: bool (n, 3)."""
    legs = _platform_points(geometry, poses) - np.asarray(geometry.base, float)
    distal = np.asarray(geometry.distal, float)
    if geometry.family == "3-PRR":
        angles = np.asarray(geometry.rail_angles, float)
        across = legs[..., 1] * np.cos(angles) - legs[..., 0] * np.sin(angles)
        return np.abs(across) < distal
    reach = np.linalg.norm(legs, axis=-1)
    crank = np.asarray(geometry.proximal, float)
    return (reach < crank + distal) & (reach > np.abs(crank - distal))


def _sample_poses(geometry, n, rng):
    lower, upper = geometry.workspace_box()
    return lower + rng.random((n, 3)) * (upper - lower)


# -- the Geometry body ------------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(NEW_FAMILIES))
def test_every_family_geometry_is_accepted_as_it_is_written(api, name):
    geometry = NEW_FAMILIES[name]
    response = api.post("/v1/kinematics/inverse", json={"geometry": _spec(geometry), "poses": [[10, 6, 0.2]]})
    assert response.status_code == 200, response.text
    (result,) = response.json()["results"]
    assert len(result["working_modes"]) == 8


def test_the_three_rpr_keeps_its_ids(api):
    # family absent, "3-RPR" or null: one geometry, today's id (the seed's fingerprint at that depth).
    ids = {api.post("/v1/manipulators", json={"geometry": geometry, "depth": DEPTH}).json()["id"]
           for geometry in (SEED_GEOMETRY, {**SEED_GEOMETRY, "family": "3-RPR"}, {**SEED_GEOMETRY, "family": None})}
    assert ids == {analysis_key(WENGER_CHABLAT, DEPTH)}
    assert "family" not in WENGER_CHABLAT.to_dict()


def test_working_mode_is_part_of_the_id(api):
    ids = {api.post("/v1/manipulators", json={"geometry": {**PRR_EXAMPLE_SPEC, "working_mode": mode},
                                              "depth": DEPTH}).json()["id"]
           for mode in ([1, 1, 1], [1, -1, 1], [-1, -1, -1])}
    assert len(ids) == 3
    default = {key: value for key, value in PRR_EXAMPLE_SPEC.items() if key != "working_mode"}
    assert api.post("/v1/manipulators", json={"geometry": default, "depth": DEPTH}).json()["id"] == \
        analysis_key(PRR_EXAMPLE, DEPTH)


def _error_locs(response):
    return [tuple(error["loc"]) for error in response.json()["detail"]]


@pytest.mark.parametrize("spec, change, loc, text", [
    (PRR_EXAMPLE_SPEC, {"distal": 0}, ("distal", 0), "greater than 0"),
    (PRR_EXAMPLE_SPEC, {"s_min": 25}, ("s_min",), "smaller than s_max"),
    (PRR_EXAMPLE_SPEC, {"rail_angles": [0, 1]}, ("rail_angles", 2), "required"),
    (PRR_EXAMPLE_SPEC, {"rail_angles": None}, ("rail_angles",), "tuple"),
    (PRR_EXAMPLE_SPEC, {"working_mode": [1, 0, 1]}, ("working_mode", 1), "1 or -1"),
    (PRR_EXAMPLE_SPEC, {"working_mode": [1, True, 1]}, ("working_mode", 1), "1 or -1"),
    (PRR_EXAMPLE_SPEC, {"rho_min": 3}, ("rho_min",), "not permitted"),
    (PRR_EXAMPLE_SPEC, {"family": "3-RRP"}, ("family",), "3-RPR, 3-PRR, 3-RRR"),
    (PRR_EXAMPLE_SPEC, {"family": {}}, ("family",), "3-RPR, 3-PRR, 3-RRR"),
    (PRR_EXAMPLE_SPEC, {"family": ["3-PRR"]}, ("family",), "3-RPR, 3-PRR, 3-RRR"),
    (RRR_EXAMPLE_SPEC, {"proximal": -2}, ("proximal", 0), "greater than 0"),
    (RRR_EXAMPLE_SPEC, {"theta_min": -1}, ("theta_max",), "give both theta_min and theta_max"),
    (RRR_EXAMPLE_SPEC, {"theta_min": 1, "theta_max": 0}, ("theta_min",), "smaller than theta_max"),
    (RRR_EXAMPLE_SPEC, {"theta_min": -4, "theta_max": 4}, ("theta_max",), "at most a turn"),
    (RRR_EXAMPLE_SPEC, {"platform": [[0, 0], [1, 0], [0, 1]]}, ("platform",), "exactly one"),
    (RRR_EXAMPLE_SPEC, {"s_max": 3}, ("s_max",), "not permitted"),
    (SEED_GEOMETRY, {"working_mode": [1, -1, 1]}, ("working_mode", 1), "the one working mode [1, 1, 1]"),
    (SEED_GEOMETRY, {"distal": 3}, ("distal",), "not permitted"),
])
def test_bad_family_fields_are_422_naming_the_field(api, spec, change, loc, text):
    response = api.post("/v1/kinematics/inverse", json={"geometry": {**spec, **change}, "poses": [[1, 2, 3]]})
    assert response.status_code == 422
    locs = _error_locs(response)
    assert ("body", "geometry", *loc) in locs, locs
    assert any(text in error["msg"] for error in response.json()["detail"]), response.json()


def test_openapi_shows_the_three_shapes(api):
    schemas = api.get("/openapi.json").json()["components"]["schemas"]
    assert schemas["Geometry"]["oneOf"] == [{"$ref": f"#/components/schemas/{name}Geometry"}
                                            for name in ("RPR", "PRR", "RRR")]
    families = {name: schemas[f"{name}Geometry"]["properties"]["family"] for name in ("RPR", "PRR", "RRR")}
    assert families["PRR"]["const"] == "3-PRR" and "family" in schemas["PRRGeometry"]["required"]
    assert families["RRR"]["const"] == "3-RRR" and "family" in schemas["RRRGeometry"]["required"]
    assert "family" not in schemas["RPRGeometry"].get("required", [])
    assert {"rail_angles", "distal", "s_min", "s_max"} <= set(schemas["PRRGeometry"]["required"])
    assert set(schemas["RRRGeometry"]["properties"]) >= {"proximal", "distal", "theta_min", "theta_max",
                                                          "working_mode"}


def test_joint_vectors_follow_the_family(api):
    # A 3-RRR's crank angles and a 3-PRR's slider positions may be negative; a 3-RPR's leg lengths may not.
    for spec in (PRR_EXAMPLE_SPEC, RRR_EXAMPLE_SPEC):
        response = api.post("/v1/kinematics/forward", json={"geometry": spec, "joints": [[-1.0, 2.0, -3.0]]})
        assert response.status_code == 200, response.text
    response = api.post("/v1/kinematics/forward", json={"geometry": SEED_GEOMETRY, "joints": [[20, 20, 20],
                                                                                               [20, 0, 20]]})
    assert response.status_code == 422 and ("body", "joints", 1, 1) in _error_locs(response)


# -- ik, fk -------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(NEW_FAMILIES))
def test_ik_answers_every_working_mode(api, name):
    geometry = NEW_FAMILIES[name]
    poses = _sample_poses(geometry, 300, np.random.default_rng(23))
    response = api.post("/v1/kinematics/inverse", json={"geometry": _spec(geometry), "poses": poses.tolist()})
    assert response.status_code == 200
    results = response.json()["results"]
    reachable = _reachable(geometry, poses)
    points = _platform_points(geometry, poses)
    lower, upper = geometry.joint_box()
    modes_seen = set()
    for k, result in enumerate(results):
        entries = result["working_modes"]
        assert sorted(tuple(e["working_mode"]) for e in entries) == sorted(
            {(a, b, c) for a in (1, -1) for b in (1, -1) for c in (1, -1)})
        own = next(e for e in entries if tuple(e["working_mode"]) == tuple(geometry.working_mode))
        assert {key: own[key] for key in ("joints", "within_limits", "det_a")} == \
            {key: result[key] for key in ("joints", "within_limits", "det_a")}
        for entry in entries:
            # A mode's IK exists exactly where every leg can reach its platform point.
            assert (entry["joints"] is not None) == bool(reachable[k].all())
            if entry["joints"] is None:
                assert entry["det_a"] is None and entry["within_limits"] is False
                continue
            joints = np.array(entry["joints"])
            knees = independent.elbows(geometry, joints[None])[0]
            assert np.allclose(np.linalg.norm(points[k] - knees, axis=1), geometry.distal, rtol=0, atol=1e-8)
            assert independent.working_modes(geometry, joints[None], poses[k:k + 1])[0].tolist() == \
                entry["working_mode"]
            periodic = np.array(geometry.joint_periodic)
            inside = np.where(periodic, True, (joints >= lower) & (joints <= upper)).all()
            assert entry["within_limits"] == bool(inside)
            modes_seen.add(tuple(entry["working_mode"]))
    assert len(modes_seen) == 8


def test_ik_of_the_three_rpr_is_its_one_mode(api):
    response = api.post("/v1/kinematics/inverse", json={"geometry": SEED_GEOMETRY, "poses": [[10, 12, 0.5]]})
    (result,) = response.json()["results"]
    assert [entry["working_mode"] for entry in result["working_modes"]] == [[1, 1, 1]]
    assert result["working_modes"][0]["joints"] == result["joints"]


@pytest.mark.parametrize("name", ["prr_example", "rrr_example", "prr_skew", "rrr_wide"])
def test_fk_tags_each_solution_with_its_working_mode(api, name):
    geometry = NEW_FAMILIES[name]
    rng = np.random.default_rng(7)
    poses = _sample_poses(geometry, 400, rng)
    poses = poses[_reachable(geometry, poses).all(axis=1)][:60]
    joints = np.array([result["joints"] for result in api.post("/v1/kinematics/inverse", json={
        "geometry": _spec(geometry), "poses": poses.tolist()}).json()["results"]])
    every = api.post("/v1/kinematics/forward", json={"geometry": _spec(geometry), "joints": joints.tolist(),
                                                     "every_working_mode": True}).json()["results"]
    own = api.post("/v1/kinematics/forward", json={"geometry": _spec(geometry),
                                                   "joints": joints.tolist()}).json()["results"]
    expected, _, ambiguous = independent.solve(geometry, joints)
    for k, (all_modes, in_mode) in enumerate(zip(every, own, strict=True)):
        found = np.array([s["pose"] for s in all_modes["solutions"]]).reshape(-1, 3)
        tags = np.array([s["working_mode"] for s in all_modes["solutions"]]).reshape(-1, 3)
        if not ambiguous[k]:
            assert len(found) == len(expected[k])
        # Each tag is the issue's sign, computed here; the pose reaches the joints.
        assert np.array_equal(tags, independent.working_modes(geometry, np.tile(joints[k], (len(found), 1)), found))
        knees = independent.elbows(geometry, joints[k][None])[0]
        assert np.allclose(np.linalg.norm(_platform_points(geometry, found) - knees, axis=-1), geometry.distal,
                           atol=1e-6)
        # By default: the solutions in the geometry's working mode, the start pose among them.
        mine = [s for s in all_modes["solutions"] if tuple(s["working_mode"]) == tuple(geometry.working_mode)]
        assert [s["working_mode"] for s in in_mode["solutions"]] == [list(geometry.working_mode)] * len(mine)
        assert np.allclose([s["pose"] for s in in_mode["solutions"]], [s["pose"] for s in mine], atol=1e-9)
        start = np.array(poses[k])
        start[2] = (start[2] + np.pi) % (2 * np.pi) - np.pi
        assert min(np.abs(np.array(s["pose"]) - start).max() for s in in_mode["solutions"]) < 1e-6


# -- classify and the working modes' volumes ---------------------------------------------------------


@pytest.mark.parametrize("name", sorted(EXAMPLES))
def test_classify_says_whether_a_pose_is_in_the_working_mode(family_api, name):
    geometry = Manipulator.from_dict(EXAMPLES[name])
    poses = _sample_poses(geometry, 400, np.random.default_rng(5))
    response = family_api.post(f"/v1/manipulators/{name}/classify", json={"poses": poses.tolist()})
    assert response.status_code == 200, response.text
    results = response.json()["results"]
    reachable = _reachable(geometry, poses).all(axis=1)
    lower, upper = geometry.joint_box()
    periodic = np.array(geometry.joint_periodic)
    counts = {True: 0, False: 0}
    for k, result in enumerate(results):
        assert result["in_working_mode"] == bool(reachable[k])
        counts[result["in_working_mode"]] += 1
        assert (list(geometry.working_mode) in result["working_modes"]) == result["in_workspace"]
        if not result["in_working_mode"]:
            assert result["in_workspace"] is False and result["aspect"] is None
        for mode in result["working_modes"]:
            joints = np.array(next(e for e in family_api.post("/v1/kinematics/inverse", json={
                "geometry": EXAMPLES[name], "poses": [poses[k].tolist()]}).json()["results"][0]["working_modes"]
                if e["working_mode"] == mode)["joints"])
            assert np.where(periodic, True, (joints >= lower - 1e-12) & (joints <= upper + 1e-12)).all()
        if k > 40:  # the inverse calls above are the slow part; the fields' rule holds on every pose
            break
    for k, result in enumerate(results):
        assert result["in_working_mode"] == bool(reachable[k])
    assert counts[True] and counts[False]


def _rigorous_volume_bounds(geometry, level=5):
    """The volume of the cells of a uniform grid wholly inside the mode's workspace, and of those not outside."""
    lower, upper = geometry.workspace_box()
    cells = 2**level
    axes = [lower[i] + (np.arange(cells) + 0.5) * (upper[i] - lower[i]) / cells for i in range(3)]
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    half = np.broadcast_to((upper - lower) / cells / 2, centres.shape).copy()
    status = geometry.cell_status(centres, half)
    cell_volume = float(np.prod(upper - lower)) / cells**3
    return (status == CELL_INSIDE).sum() * cell_volume, (status != CELL_OUTSIDE).sum() * cell_volume


@pytest.mark.parametrize("name", sorted(EXAMPLES))
def test_get_lists_the_eight_working_modes_volumes(family_api, name):
    manipulator = family_api.get(f"/v1/manipulators/{name}").json()
    geometry = Manipulator.from_dict(EXAMPLES[name])
    volumes = manipulator["working_modes"]
    assert [entry["working_mode"] for entry in volumes] == geometry.working_modes.tolist()
    assert [entry["analysed"] for entry in volumes] == [mode == list(geometry.working_mode)
                                                       for mode in geometry.working_modes.tolist()]
    for entry in volumes:
        # Within the interval bounds of a grid of cells (an independent, rigorous algorithm), up to 4 standard errors.
        inside, not_outside = _rigorous_volume_bounds(geometry.with_working_mode(entry["working_mode"]))
        assert 0 < entry["standard_error"] < 0.02 * entry["volume"]
        assert inside - 4 * entry["standard_error"] <= entry["volume"] <= not_outside + 4 * entry["standard_error"]
    # The analysed mode's estimate agrees with the octree's own workspace volume (depth 5: a few per cent).
    analysed = next(entry for entry in volumes if entry["analysed"])
    assert analysed["volume"] == pytest.approx(manipulator["summary"]["workspace"]["volume"], rel=0.05)
    # The same answer on every call; a page of manipulators leaves them out.
    assert family_api.get(f"/v1/manipulators/{name}").json()["working_modes"] == volumes
    page = family_api.get("/v1/manipulators", params={"summary": "true"}).json()
    assert all(entry["working_modes"] is None for entry in page)


def test_a_three_rpr_has_one_working_mode_volume(family_api):
    family_api.post("/v1/manipulators", json={"geometry": SEED_GEOMETRY, "depth": DEPTH})
    seed = family_api.get("/v1/manipulators/wenger-chablat").json()
    if seed["status"] == "ready":
        assert [entry["working_mode"] for entry in seed["working_modes"]] == [[1, 1, 1]]
    else:
        assert seed["working_modes"] is None


# -- trajectories ---------------------------------------------------------------------------------------


def test_plan_csv_names_the_family_joints(family_api):
    geometry = RRR_EXAMPLE
    poses = _sample_poses(geometry, 2000, np.random.default_rng(11))
    classified = family_api.post("/v1/manipulators/rrr_example/classify", json={"poses": poses.tolist()}).json()
    inside = [r for r in classified["results"] if r["basic_region"] is not None]
    start, goal = inside[0], next(r for r in inside[1:] if r["basic_region"] == inside[0]["basic_region"])
    response = family_api.post("/v1/manipulators/rrr_example/plan", json={"start": start["pose"], "goal": goal["pose"]},
                               headers={"accept": "text/csv"})
    assert response.status_code == 200, response.text
    rows = list(csv.DictReader(io.StringIO(response.text)))
    assert list(rows[0])[:7] == ["t", "x", "y", "phi", "theta1", "theta2", "theta3"]
    # Times follow the crank steps the short way round, at 1 rad/s.
    joints = np.array([[float(row[f"theta{i}"]) for i in (1, 2, 3)] for row in rows])
    times = np.array([float(row["t"]) for row in rows])
    steps = np.abs((np.diff(joints, axis=0) + np.pi) % (2 * np.pi) - np.pi).max(axis=1)
    assert np.allclose(np.diff(times), steps, atol=1e-9)


# -- the design comparison --------------------------------------------------------------------------------


def _expand(body, max_designs=64):
    from service.designs import expand_designs
    from service.schemas import CompareRequest

    return expand_designs(CompareRequest.model_validate(body), max_designs)


def test_sweeps_vary_the_family_fields():
    sliders = _expand({"base": PRR_EXAMPLE_SPEC, "sweep": [{"parameter": "s_max", "values": [16, 24]},
                                                            {"parameter": "distal[1]", "values": [8, 10]}]})
    assert [d.parameters for d in sliders] == [{"s_max": s, "distal[1]": b} for s in (16.0, 24.0) for b in (8.0, 10.0)]
    for design in sliders:
        geometry = design.geometry.to_kinematics()
        assert geometry.s_max.tolist() == [design.parameters["s_max"]] * 3
        assert geometry.distal.tolist() == [9, design.parameters["distal[1]"], 9]
        assert geometry == Manipulator.from_dict({**PRR_EXAMPLE_SPEC, "s_max": design.parameters["s_max"],
                                                  "distal": [9, design.parameters["distal[1]"], 9]})
    cranks = _expand({"base": RRR_EXAMPLE_SPEC, "sweep": [{"parameter": "proximal", "start": 8, "stop": 10,
                                                            "num": 3}]})
    assert [d.geometry.to_kinematics().proximal.tolist() for d in cranks] == [[8] * 3, [9] * 3, [10] * 3]
    rails = _expand({"base": PRR_EXAMPLE_SPEC, "sweep": [{"parameter": "rail_angles[2]", "values": [4.0]}]})
    assert rails[0].geometry.to_kinematics().rail_angles.tolist() == [0, 2.094, 4.0]


def test_sweeps_vary_the_working_mode():
    every = _expand({"base": RRR_EXAMPLE_SPEC, "sweep": [{"parameter": "working_mode", "start": 0, "stop": 7,
                                                          "num": 8}]})
    modes = [d.geometry.to_kinematics().working_mode for d in every]
    assert modes == [tuple(mode) for mode in RRR_EXAMPLE.working_modes.tolist()] and len(set(modes)) == 8
    assert len({d.geometry.to_kinematics().fingerprint() for d in every}) == 8
    one_leg = _expand({"base": PRR_EXAMPLE_SPEC, "sweep": [{"parameter": "working_mode[1]", "values": [1, -1]},
                                                            {"parameter": "working_mode[2]", "values": [-1]}]})
    assert [d.geometry.to_kinematics().working_mode for d in one_leg] == [(1, 1, -1), (1, -1, -1)]


@pytest.mark.parametrize("base, axis, loc, text", [
    (PRR_EXAMPLE_SPEC, {"parameter": "rho_max", "values": [30]}, ("sweep", 0, "parameter"), "(3-PRR) has no rho_max"),
    (RRR_EXAMPLE_SPEC, {"parameter": "theta_min", "values": [0]}, ("sweep", 0, "parameter"), "turn freely"),
    (SEED_GEOMETRY, {"parameter": "distal", "values": [3]}, ("sweep", 0, "parameter"), "(3-RPR) has no distal"),
    (RRR_EXAMPLE_SPEC, {"parameter": "working_mode", "values": [8]}, ("sweep", 0), "0 to 7"),
    (RRR_EXAMPLE_SPEC, {"parameter": "working_mode", "values": [1.5]}, ("sweep", 0), "0 to 7"),
    (SEED_GEOMETRY, {"parameter": "working_mode", "values": [1]}, ("sweep", 0), "0 to 0"),
    (PRR_EXAMPLE_SPEC, {"parameter": "working_mode[0]", "values": [0]}, ("sweep", 0), "1 or -1"),
    (SEED_GEOMETRY, {"parameter": "working_mode[0]", "values": [-1]}, ("designs", 0, "working_mode", 0),
     "one working mode"),
    (PRR_EXAMPLE_SPEC, {"parameter": "s_min", "values": [30]}, ("designs", 0, "s_min"), "smaller than s_max"),
])
def test_family_sweep_errors_name_the_field(api, base, axis, loc, text):
    response = api.post("/v1/designs/compare", json={"base": base, "sweep": [axis], "depth": DEPTH})
    assert response.status_code == 422, response.text
    assert ("body", *loc) in _error_locs(response), response.json()
    assert any(text in error["msg"] for error in response.json()["detail"]), response.json()


def test_compare_a_family_design(family_api):
    response = family_api.post("/v1/designs/compare", json={
        "base": PRR_EXAMPLE_SPEC, "sweep": [{"parameter": "working_mode", "values": [0]}], "depth": DEPTH})
    assert response.status_code == 200, response.text
    (row,) = response.json()["designs"]
    assert row["parameters"] == {"working_mode": 0.0} and row["status"] == "ready"
    assert row["id"] == analysis_key(PRR_EXAMPLE, DEPTH)
    summary = family_api.get("/v1/manipulators/prr_example").json()["summary"]
    assert row["metrics"]["workspace_volume"] == summary["workspace"]["volume"]
    assert row["metrics"]["aspects"] == len(summary["aspects"])


# -- figures and meshes --------------------------------------------------------------------------------


@pytest.fixture(scope="module", params=sorted(EXAMPLES))
def family_analysis(request, shared_analysis):
    return shared_analysis(Manipulator.from_dict(EXAMPLES[request.param]), DEPTH)


@pytest.mark.slow  # 7-14 s each: every figure of an analysis
def test_every_figure_renders_on_the_families(family_analysis):
    from service import figures
    from test_figures import assert_picture

    for _, name, params in figures.figure_files(family_analysis, phi=0.4):
        if name == "path":
            pose = _default_pose_pair(family_analysis)
            params = {"start": ",".join(map(str, pose[0])), "goal": ",".join(map(str, pose[1]))}
        assert_picture(figures.render(family_analysis, name, "family", **params), name)


def _default_pose_pair(analysis):
    """Two poses of the largest basic region (the path figure's default needs a labelled FK sibling)."""
    regions = analysis.regions
    region = int(np.argmax(regions.volume))
    leaves = np.nonzero(analysis.labels.basic_region == region)[0]
    centres = analysis.tree.centers()[leaves[np.argsort(analysis.tree.levels[leaves], kind="stable")[:2]]]
    return centres[0].tolist(), centres[1].tolist()


def test_the_manipulator_figure_draws_the_legs_through_the_elbows(family_analysis):
    from kinematics import inverse_kinematics
    from service import figures

    geometry = family_analysis.geometry
    pose = np.array(_default_pose_pair(family_analysis)[0])
    figure = figures.FIGURES["manipulator"].draw(family_analysis, "family", pose=pose)
    here = figure.axes[0]
    joints = inverse_kinematics(geometry, pose[None])
    knees = independent.elbows(geometry, joints)[0]           # the issue's C_i(q_i), computed apart
    points = _platform_points(geometry, pose[None])[0]
    segments = [line.get_xydata() for line in here.lines if len(line.get_xydata()) == 2]
    for i in range(3):
        assert any(np.allclose(s, [geometry.base[i], knees[i]]) for s in segments), f"A{i + 1}C{i + 1}"
        assert any(np.allclose(s, [knees[i], points[i]]) for s in segments), f"C{i + 1}B{i + 1}"
    assert np.allclose(np.linalg.norm(points - knees, axis=1), geometry.distal)
    with pytest.raises(figures.FigureParameterError) as error:
        figures.render(family_analysis, "manipulator", "family", pose="1000,1000,0")
    assert error.value.param == "pose"


def test_the_manipulator_figure_tells_every_assembly_mode_apart(family_analysis):
    """Each assembly mode its own colour, two of one working mode included; the pose's own in the left panel's."""
    from matplotlib.colors import to_hex

    from kinematics import forward_kinematics, inverse_kinematics
    from service import figures

    geometry = family_analysis.geometry
    pose = np.array(_default_pose_pair(family_analysis)[0])
    figure = figures.FIGURES["manipulator"].draw(family_analysis, "family", pose=pose)
    here, every = figure.axes[:2]
    count = forward_kinematics(geometry, inverse_kinematics(geometry, pose[None]), every_working_mode=True).count[0]
    platforms = [to_hex(patch.get_edgecolor()) for patch in every.patches]
    assert count >= 2 and len(platforms) == count and len(set(platforms)) == count
    own = [p for p in every.patches if np.allclose(p.get_xy()[:3], here.patches[0].get_xy()[:3])]
    assert [to_hex(p.get_edgecolor()) for p in own] == [to_hex(here.patches[0].get_edgecolor())]


def test_meshes_of_the_families_hold_the_analysis_volumes(family_analysis):
    from service.meshes import MESH_GRID, AnalysisMeshes

    meshes = AnalysisMeshes(family_analysis)
    solids = [entry for entry in meshes.available() if entry["volume"] is not None]
    assert solids and any(entry["kind"] == "basic-region" for entry in solids)
    # A solid of a few dozen grid cells (a region in a thin det A > 0 pocket of the 3-PRR, 30 cells at
    # depth 5, or a 3-RRR's small region, 53) is off by up to the marching cubes' half-cell layer over its
    # surface, more than 10 % of it.
    steps = (family_analysis.tree.upper - family_analysis.tree.lower) / (MESH_GRID - 1)
    for entry in solids:
        mesh = meshes.mesh(entry["name"])
        if mesh.is_watertight:  # a solid cut by the grid's box is open there
            layer = 0.5 * float(np.sum(mesh.area_faces * np.abs(mesh.face_normals @ steps)))
            assert mesh.volume == pytest.approx(entry["volume"], rel=0.1, abs=layer), entry["name"]


# -- the SDK and the CLI -----------------------------------------------------------------------------------


def test_the_sdk_takes_any_family(family_api, shared_analysis):
    from service import client as sdk

    with sdk.Client(http_client=family_api) as client:
        for name, spec in EXAMPLES.items():
            geometry = Manipulator.from_dict(spec)
            pose = _default_pose_pair(shared_analysis(geometry, DEPTH))[0]
            # A dict, the kinematics object and the schema give one answer.
            answers = [client.inverse(form, [pose]) for form in (spec, geometry)]
            assert answers[0] == answers[1] and len(answers[0].results[0].working_modes) == 8
            joints = answers[0].results[0].joints
            every = client.forward(geometry, [joints], every_working_mode=True).results[0].solutions
            own = client.forward(geometry, [joints]).results[0].solutions
            assert {s.working_mode for s in own} == {geometry.working_mode} and len(own) <= len(every)
            manipulator = client.get_manipulator(name)
            assert len(manipulator.working_modes) == 8
            classified = client.classify(name, [pose]).results[0]
            assert classified.in_working_mode and classified.in_workspace
            with pytest.raises(sdk.InvalidInput) as caught:
                client.inverse({**spec, "distal": -1}, [pose])
            assert caught.value.errors[0]["loc"][:3] == ["body", "geometry", "distal"]


@pytest.mark.parametrize("name", sorted(EXAMPLES))
def test_the_cli_takes_a_family_geometry_file(name, tmp_path, capsys):
    import json

    from service.cli import main

    path = tmp_path / "geometry.json"
    path.write_text(json.dumps(EXAMPLES[name]))
    geometry = Manipulator.from_dict(EXAMPLES[name])
    pose = [10.0, 6.0, 0.2]
    assert main(["ik", "--geometry", str(path), "--poses", *map(str, pose), "--json"]) == 0
    (result,) = json.loads(capsys.readouterr().out)["results"]
    assert len(result["working_modes"]) == 8
    assert main(["ik", "--geometry", str(path), "--poses", *map(str, pose)]) == 0
    table = capsys.readouterr().out
    assert " ".join(f"{name:>10}" for name in geometry.joint_names) in table
    joints = [str(v) for v in result["joints"]]
    assert main(["fk", "--geometry", str(path), "--joints", *joints, "--every-working-mode", "--json"]) == 0
    solutions = json.loads(capsys.readouterr().out)["results"][0]["solutions"]
    assert any(np.allclose(s["pose"], pose, atol=1e-6) and s["working_mode"] == list(geometry.working_mode)
               for s in solutions)
    assert main(["slice", "--geometry", str(path), "--leg", "2", "--value", str(result["joints"][1]),
                 "--resolution", "11"]) == 0
    assert capsys.readouterr().out.startswith(f"slice {geometry.joint_symbol}2 = ")


def test_the_manipulator_figure_over_http(family_api):
    listed = {figure["name"]: figure for figure in family_api.get("/v1/manipulators/rrr_example/figures").json()[
        "figures"]}
    assert [parameter["name"] for parameter in listed["manipulator"]["parameters"]] == ["pose"]
    answer = family_api.get("/v1/manipulators/rrr_example/figures/manipulator.png", params={"pose": "10,6,0.2"})
    assert answer.status_code == 200 and answer.headers["content-type"] == "image/png"
    refused = family_api.get("/v1/manipulators/rrr_example/figures/manipulator.png", params={"pose": "90,90,0"})
    assert refused.status_code == 422 and refused.json()["detail"][0]["loc"][-1] == "pose"


def test_a_plan_from_out_of_reach_is_case_0(family_api):
    # A pose no leg of the 3-PRR can reach in its working mode: no joint vector, case 0, not a 500.
    inside = family_api.post("/v1/manipulators/prr_example/classify", json={"poses": [[10, 6, 0.2]]}).json()
    assert inside["results"][0]["in_workspace"]
    answer = family_api.post("/v1/manipulators/prr_example/plan", json={"start": [60, 60, 0], "goal": [10, 6, 0.2]})
    assert answer.status_code == 200, answer.text
    body = answer.json()
    assert body["case"] == 0 and body["start"]["joints"] == [None, None, None] and body["start"]["det_a"] is None
    motion = body["direct_joint_motion"]
    assert motion["outcome"] == "working_mode" and motion["stop_joints"] == [None, None, None]
    assert "start pose has no inverse kinematics" in motion["reason"]
    back = family_api.post("/v1/manipulators/prr_example/plan", json={"start": [10, 6, 0.2], "goal": [60, 60, 0]})
    assert back.status_code == 200 and back.json()["case"] == 0
    motion = back.json()["direct_joint_motion"]
    assert motion["outcome"] == "working_mode" and "goal pose" in motion["reason"]
    assert motion["stop_joints"] == inside["results"][0]["joints"]
