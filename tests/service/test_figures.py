"""Figures: every one renders from the seed analysis, the sections show the right thing,
and the route, the SDK and the CLI serve them."""
from __future__ import annotations

import asyncio
import io
from pathlib import Path

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from matplotlib.image import imread

from kinematics import (SEED_NAME, WENGER_CHABLAT, forward_kinematics, inverse_kinematics, joint_slice,
                        normalized_det_a, within_limits)
from service import figures
from service.app import create_app
from service.cli import main
from service.client import AsyncClient, Client, InvalidInput, NotFound, NotReady

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
SECTION_PHI = 0.7


def decode(png: bytes) -> np.ndarray:
    """RGB pixels in [0, 1], shape (height, width, 3)."""
    assert png.startswith(PNG_SIGNATURE)
    return imread(io.BytesIO(png))[..., :3]


def assert_picture(png: bytes, name: str) -> None:
    """The PNG has its spec's size and is not blank, over the whole and in its middle."""
    image = decode(png)
    width, height = figures.FIGURES[name].size
    assert image.shape[:2] == (height, width)
    grey = image.mean(axis=2)
    assert grey.var() > 0.003
    middle = grey[height // 4: 3 * height // 4, width // 4: 3 * width // 4]
    assert middle.var() > 0.003


def test_a_blank_picture_is_rejected():
    figure = Figure(figsize=(8, 7), dpi=figures.DPI)
    with pytest.raises(AssertionError):
        assert_picture(figures.to_png(figure), "workspace")


@pytest.mark.parametrize("name", list(figures.FIGURES))
@pytest.mark.slow
def test_every_figure_renders_from_the_seed_analysis(seed_analysis_depth7, name):
    analysis = seed_analysis_depth7
    variants = [params for _, figure, params in figures.figure_files(analysis, phi=SECTION_PHI) if figure == name]
    assert variants
    for params in variants:
        assert_picture(figures.render(analysis, name, SEED_NAME, **params), name)


# -- what the pictures show, checked against the kinematics -----------------

def _drawn_section(analysis, name, **params):
    """The section's pixels, and its axes (positioned as drawn)."""
    figure = figures.FIGURES[name].draw(analysis, SEED_NAME, phi=SECTION_PHI, **params)
    image = decode(figures.to_png(figure))
    return image, figure.axes[0]


def _pixels_at(image, ax, xy):
    """Pixel colours at (x, y) points of the axes, shape (n, 3)."""
    display = ax.transData.transform(xy)
    cols = np.floor(display[:, 0]).astype(int)
    rows = image.shape[0] - 1 - np.floor(display[:, 1]).astype(int)
    return image[rows, cols]


def _section_points(ax, rng, count):
    """Random poses at SECTION_PHI inside the axes, away from its edges and the base markers."""
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    xy = rng.uniform([x0, y0], [x1, y1], size=(count, 2))
    span = min(x1 - x0, y1 - y0)
    away = np.min(np.linalg.norm(xy[:, None] - WENGER_CHABLAT.base[None], axis=2), axis=1) > 0.06 * span
    inner = np.all((xy > [x0 + 0.01 * span, y0 + 0.01 * span]) & (xy < [x1 - 0.01 * span, y1 - 0.01 * span]), 1)
    xy = xy[away & inner]
    return xy, np.column_stack([xy, np.full(len(xy), SECTION_PHI)])


def _limit_margin(poses):
    joints = inverse_kinematics(WENGER_CHABLAT, poses)
    return np.min(np.minimum(joints - WENGER_CHABLAT.rho_min, WENGER_CHABLAT.rho_max - joints), axis=1)


def _close(pixels, colour, tol=0.06):
    return np.linalg.norm(pixels - np.asarray(colour)[:3], axis=1) < tol


@pytest.mark.slow
def test_workspace_section_is_the_leg_limit_set(seed_analysis_depth7):
    image, ax = _drawn_section(seed_analysis_depth7, "workspace")
    xy, poses = _section_points(ax, np.random.default_rng(7), 3000)
    margin = _limit_margin(poses)
    clear = np.abs(margin) > 0.4  # a few pixels away from the workspace boundary
    pixels = _pixels_at(image, ax, xy[clear])
    inside = margin[clear] > 0
    is_workspace = _close(pixels, figures.WORKSPACE_COLOUR)
    assert inside.sum() > 300 and (~inside).sum() > 300
    assert np.array_equal(is_workspace, inside)

    # The coloured share of the section equals the share of a grid over the same frame that IK puts
    # within the limits.
    box = ax.get_window_extent()
    height = image.shape[0]
    crop = image[int(height - box.y1) + 2:int(height - box.y0) - 2, int(box.x0) + 2:int(box.x1) - 2]
    coloured = _close(crop.reshape(-1, 3), figures.WORKSPACE_COLOUR).mean()
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    gx, gy = np.meshgrid(np.linspace(x0, x1, 400), np.linspace(y0, y1, 400))
    grid = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, SECTION_PHI)])
    share = within_limits(WENGER_CHABLAT, inverse_kinematics(WENGER_CHABLAT, grid)).mean()
    assert coloured == pytest.approx(share, abs=0.01)


@pytest.mark.slow
def test_aspects_section_follows_the_sign_of_det_a(seed_analysis_depth7):
    analysis = seed_analysis_depth7
    image, ax = _drawn_section(analysis, "aspects")
    xy, poses = _section_points(ax, np.random.default_rng(8), 3000)
    keep = _limit_margin(poses) > 0.4
    xy, poses = xy[keep], poses[keep]
    det = normalized_det_a(WENGER_CHABLAT, poses)
    pixels = _pixels_at(image, ax, xy)
    colours = [figures.ASPECT_COLOURS[a] for a in range(len(analysis.aspect_signs))]
    expected = np.array([to_rgba(colours[int(np.nonzero(analysis.aspect_signs == np.sign(d))[0][0])]) for d in det])
    opposite = np.array([to_rgba(colours[int(np.nonzero(analysis.aspect_signs == -np.sign(d))[0][0])]) for d in det])
    right = np.linalg.norm(pixels - expected[:, :3], axis=1) < 0.06
    wrong = np.linalg.norm(pixels - opposite[:, :3], axis=1) < 0.06
    assert len(xy) > 500
    # No point shows the other aspect; the few that show neither are on the boundary band.
    assert not wrong.any()
    assert right.mean() > 0.9


def test_isosurface_of_a_sphere_is_closed_and_on_the_sphere():
    axis = np.linspace(-1.5, 1.5, 41)
    x, y, z = np.meshgrid(axis, axis, axis, indexing="ij")
    radius = np.sqrt(x**2 + y**2 + z**2)
    triangles = figures.isosurface(radius, [axis] * 3, level=1.0)
    assert np.abs(np.linalg.norm(triangles.reshape(-1, 3), axis=1) - 1.0).max() < 0.01
    normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    assert 0.5 * np.linalg.norm(normals, axis=1).sum() == pytest.approx(4 * np.pi, rel=0.02)
    # Wound towards the values above the level: outwards here.
    assert np.all(np.einsum("ij,ij->i", normals, triangles.mean(axis=1)) > 0)
    # Watertight: every edge is shared by exactly two triangles.
    _, vertex = np.unique(np.round(triangles.reshape(-1, 3), 9), axis=0, return_inverse=True)
    vertex = vertex.reshape(-1, 3)
    edges = np.sort(np.concatenate([vertex[:, [0, 1]], vertex[:, [1, 2]], vertex[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert np.all(counts == 2)
    assert len(figures.isosurface(radius + 10.0, [axis] * 3, level=1.0)) == 0
    # Axes need not be evenly spaced: the vertices still lie on the sphere.
    uneven = np.sign(axis) * np.abs(axis) ** 1.3 * 1.5 ** -0.3
    x, y, z = np.meshgrid(uneven, uneven, uneven, indexing="ij")
    triangles = figures.isosurface(np.sqrt(x**2 + y**2 + z**2), [uneven] * 3, level=1.0)
    assert np.abs(np.linalg.norm(triangles.reshape(-1, 3), axis=1) - 1.0).max() < 0.01
    with pytest.raises(ValueError):
        figures.isosurface(radius, [axis] * 2, level=1.0)


def test_hidden_triangles_of_a_closed_solid_are_skipped_without_changing_the_picture():
    # Two overlapping balls, one in front of the other from the default view.
    axis = np.linspace(-1.0, 1.0, 24)
    x, y, z = np.meshgrid(axis, axis, axis, indexing="ij")
    balls = [np.hypot(np.hypot(x - dx, y - dy), z) < 0.45 for dx, dy in ((-0.3, -0.3), (0.3, 0.3))]
    solids = [(figures._solid(ball, [axis] * 3), colour) for ball, colour in zip(balls, ("#1f77b4", "#d62728"))]

    def drawn(closed):
        figure = Figure(figsize=(4, 4), dpi=figures.DPI)
        ax = figures._axes_3d(figure, (1, 1, 1), [(-1, 1)] * 3, "")
        figures._draw_solids(ax, solids, np.full(3, 2.0), closed=closed)
        canvas = FigureCanvasAgg(figure)
        canvas.draw()
        return np.asarray(canvas.buffer_rgba())[..., :3].astype(int), len(ax.collections[0].get_paths())

    culled, kept = drawn(True)
    whole, total = drawn(False)
    assert total == sum(len(t) for t, _ in solids)
    assert 0.35 * total < kept < 0.65 * total
    # A few silhouette pixels may differ (depth-sort ties), no more.
    assert np.mean(np.abs(culled - whole).sum(axis=2) > 30) < 0.002


@pytest.mark.slow
def test_default_path_poses_are_a_same_aspect_sibling_pair(seed_analysis_depth7):
    analysis = seed_analysis_depth7
    start, goal = figures.default_path_poses(analysis)
    again = figures.default_path_poses(analysis)
    assert np.array_equal(start, again[0]) and np.array_equal(goal, again[1])
    np.testing.assert_allclose(inverse_kinematics(WENGER_CHABLAT, start[None]),
                               inverse_kinematics(WENGER_CHABLAT, goal[None]), atol=1e-8)
    info = analysis.classify_arrays(np.stack([start, goal]))
    assert info["aspect"][0] == info["aspect"][1] >= 0
    assert not (info["domains"][0] & info["domains"][1]).any()


@pytest.mark.parametrize("name", ["seed", "second"])
def test_without_a_connected_sibling_the_path_figure_takes_two_aspects_of_one_component(
        name, seed_analysis_depth5, second_analysis_depth5):
    analysis = {"seed": seed_analysis_depth5, "second": second_analysis_depth5}[name]
    start, goal = figures._two_aspects(analysis)
    info = analysis.classify_arrays(np.stack([start, goal]))
    assert info["in_workspace"].all() and info["component"][0] == info["component"][1] >= 0
    assert info["aspect"][0] != info["aspect"][1] and (info["aspect"] >= 0).all()
    # The two largest aspects of that component, by the leaves' volume.
    labels, volume = analysis.labels, analysis.tree.volumes()
    mine = labels.component == info["component"][0]
    by_aspect = np.bincount(labels.aspect[mine & (labels.aspect >= 0)], weights=volume[mine & (labels.aspect >= 0)])
    assert set(info["aspect"].tolist()) == set(np.argsort(-by_aspect)[:2].tolist())


@pytest.mark.parametrize("params, param", [
    ({"phi": "nan"}, "phi"), ({"phi": "abc"}, "phi"), ({"phi": float("inf")}, "phi"),
    ({"aspect": 9}, "aspect"), ({"aspect": 0.5}, "aspect"),
    ({"start": "1,2", "goal": "1,2,3"}, "start"), ({"start": "1,2,3"}, "goal"), ({"goal": "1,2,x"}, "goal"),
    ({"start": "1,2,3", "goal": "1,2,inf"}, "goal"), ({"nope": 1}, "nope"),
])
def test_bad_parameters_name_themselves(seed_analysis_depth5, params, param):
    name = "path" if {"start", "goal"} & set(params) else "basic-regions"
    with pytest.raises(figures.FigureParameterError) as error:
        figures.parse_params(name, seed_analysis_depth5, params)
    assert error.value.param == param and isinstance(error.value, ValueError)


@pytest.mark.parametrize("params, param", [
    ({"leg": 4}, "leg"), ({"leg": True}, "leg"), ({"leg": "x"}, "leg"),
    ({"value": 9}, "value"), ({"value": "nan"}, "value"), ({"leg": 2, "value": 33}, "value"), ({"phi": 1}, "phi"),
])
def test_bad_joint_slice_parameters_name_themselves(seed_analysis_depth5, params, param):
    with pytest.raises(figures.FigureParameterError) as error:
        figures.parse_params("joint-slice", seed_analysis_depth5, params)
    assert error.value.param == param


@pytest.mark.slow
def test_joint_slice_pixels_are_the_fk_counts(seed_analysis_depth7):
    # The left panel's colour at a joint vector is the colour of its FK
    # solution count, computed here directly, away from the curves.
    analysis = seed_analysis_depth7
    figure = figures.FIGURES["joint-slice"].draw(analysis, SEED_NAME, leg=1, value=14.98)
    image = decode(figures.to_png(figure))
    ax = figure.axes[0]
    section = joint_slice(WENGER_CHABLAT, 1, 14.98)
    rng = np.random.default_rng(2)
    ab = rng.uniform(10.3, 31.7, size=(600, 2))
    curve_points = np.concatenate(section.singular_curves)
    clear = np.min(np.linalg.norm(ab[:, None] - curve_points[None], axis=2), axis=1) > 0.5
    if len(section.cusps):
        clear &= np.min(np.linalg.norm(ab[:, None] - section.cusps[None], axis=2), axis=1) > 1.0
    ab = ab[clear]
    counts = forward_kinematics(WENGER_CHABLAT, np.column_stack([np.full(len(ab), 14.98), ab])).count
    pixels = _pixels_at(image, ax, ab)
    expected = np.array([to_rgba(figures._COUNT_COLOURS[c])[:3] for c in counts])
    assert len(ab) > 300
    assert np.mean(np.linalg.norm(pixels - expected, axis=1) < 0.06) > 0.98


def test_parameters_are_canonical(seed_analysis_depth5):
    assert figures.parse_params("workspace", seed_analysis_depth5, {"phi": "4"}) == {
        "phi": pytest.approx(4 - 2 * np.pi)}
    assert figures.parse_params("basic-regions", seed_analysis_depth5, {}) == {"aspect": 0}
    assert figures.parse_params("path", seed_analysis_depth5, {"start": "1,2,7", "goal": [1, 2, 3]}) == {
        "start": (1.0, 2.0, pytest.approx(7 - 2 * np.pi)), "goal": (1.0, 2.0, 3.0)}
    with pytest.raises(figures.FigureParameterError, match="takes no phi"):
        figures.parse_params("joint-space", seed_analysis_depth5, {"phi": 0.0})


# -- the route, the SDK and the CLI ------------------------------------------

URL = f"/v1/manipulators/{SEED_NAME}/figures"


def test_route_serves_a_cached_png(api, ready_app):
    response = api.get(f"{URL}/workspace.png", params={"phi": SECTION_PHI})
    assert response.status_code == 200 and response.headers["content-type"] == "image/png"
    assert_picture(response.content, "workspace")
    cache = ready_app.state.registry.figures.cache
    assert len(cache) == 1
    assert api.get(f"{URL}/workspace.png", params={"phi": SECTION_PHI}).content == response.content
    assert len(cache) == 1
    # The same section given another way (phi + 2 pi) is the same cached figure.
    assert api.get(f"{URL}/workspace.png", params={"phi": SECTION_PHI + 2 * np.pi}).content == response.content
    assert len(cache) == 1
    for phi in (0.1, 0.2):
        assert api.get(f"{URL}/aspects.png", params={"phi": phi}).status_code == 200
    assert len(cache) == 2  # bounded


def test_route_lists_the_figures(api, seed_analysis_depth5):
    body = api.get(URL).json()
    assert [f["name"] for f in body["figures"]] == list(figures.FIGURES)
    path = next(f for f in body["figures"] if f["name"] == "path")
    assert {p["name"] for p in path["parameters"]} == {"start", "goal"}
    assert path["path"] == f"/v1/manipulators/{seed_analysis_depth5.key}/figures/path.png"
    assert api.get("/v1/manipulators/nobody/figures").status_code == 404


@pytest.mark.parametrize("path, status, loc", [
    ("nope.png", 404, None),
    ("workspace.png?phi=nan", 422, ["query", "phi"]),
    ("workspace.png?phi=abc", 422, ["query", "phi"]),
    ("path.png?start=1,2&goal=1,2,3", 422, ["query", "start"]),
    ("path.png?start=1,2,3", 422, ["query", "goal"]),
    ("basic-regions.png?aspect=7", 422, ["query", "aspect"]),
    ("joint-space.png?phi=0", 422, ["query", "phi"]),
    ("joint-slice.png?leg=1&value=99", 422, ["query", "value"]),
    ("joint-slice.png?leg=4", 422, ["query", "leg"]),
    ("joint-slice.png?leg=1.5", 422, ["query", "leg"]),
    ("joint-slice.png?value=abc", 422, ["query", "value"]),
    ("joint-slice.png?bogus=1", 422, ["query", "bogus"]),
    ("workspace.png?phi=0&bogus=1", 422, ["query", "bogus"]),
])
def test_route_errors(api, path, status, loc):
    response = api.get(f"{URL}/{path}")
    assert response.status_code == status
    if loc is not None:
        assert response.json()["detail"][0]["loc"] == loc
    assert api.get("/v1/manipulators/nobody/figures/workspace.png").status_code == 404


@pytest.mark.slow
def test_route_joint_slice_honours_leg_and_value(api, seed_analysis_depth5):
    # Issue 13: every parameter set used to give the same rho1 = 21 image.
    served = {params: api.get(f"{URL}/joint-slice.png", params=dict(params)).content
              for params in ((("leg", "1"), ("value", "14.98")), (("leg", "2"), ("value", "20")), ())}
    assert len(set(served.values())) == 3
    # Each is the figure drawn directly with those parameters (the default: leg 1 at the middle of its range).
    for params, png in served.items():
        given = {"leg": int(dict(params)["leg"]), "value": float(dict(params)["value"])} if params else {}
        direct = figures.render(seed_analysis_depth5, "joint-slice", SEED_NAME, **figures.parse_params(
            "joint-slice", seed_analysis_depth5, given))
        assert np.array_equal(decode(png), decode(direct))


def test_route_answers_409_while_queued(sqlite_url, make_settings):
    with TestClient(create_app(make_settings(sqlite_url))) as client:
        response = client.get(f"{URL}/workspace.png")
    assert response.status_code == 409 and response.json()["status"] == "queued"


def test_sdk_figure_is_the_route_body(api, ready_app):
    start, goal = [-8.73, 12.18, -0.99], [-14.9, 1.58, 0.25]
    body = api.get(f"{URL}/path.png", params={"start": ",".join(map(str, start)),
                                              "goal": ",".join(map(str, goal))}).content
    sdk = Client(http_client=api)
    assert sdk.figure(SEED_NAME, "path", start=start, goal=goal) == body
    assert [f.name for f in sdk.figures(SEED_NAME).figures] == list(figures.FIGURES)
    with pytest.raises(InvalidInput) as error:
        sdk.figure(SEED_NAME, "workspace", phi=float("nan"))
    assert error.value.errors[0]["loc"] == ["query", "phi"]
    with pytest.raises(NotFound):
        sdk.figure(SEED_NAME, "nope")

    async def scenario():
        transport = httpx.ASGITransport(app=ready_app)
        async with AsyncClient("http://testserver", transport=transport) as client:
            return await client.figure(SEED_NAME, "path", start=start, goal=goal)

    assert asyncio.run(scenario()) == body


def test_sdk_raises_not_ready_while_queued(sqlite_url, make_settings):
    with TestClient(create_app(make_settings(sqlite_url))) as client:
        with pytest.raises(NotReady):
            Client(http_client=client).figure(SEED_NAME, "workspace")


@pytest.mark.slow
def test_cli_writes_every_figure(capsys, monkeypatch, sqlite_url, tmp_path):
    monkeypatch.setenv("ASSEMBLY_MODES_DATABASE_URL", sqlite_url)
    out = tmp_path / "figures"
    code = main(["figures", "--out", str(out), "--depth", "5", "--phi", "-1.2"])
    printed, err = capsys.readouterr()
    assert code == 0 and "100% ready" in err
    paths = [Path(line) for line in printed.splitlines()]
    assert sorted(paths) == sorted(out.glob("*.png"))
    names = {figure for figure in figures.FIGURES}
    written = {p.name for p in paths}
    assert {"workspace.png", "workspace-phi-1_20.png", "basic-regions-aspect0.png", "path.png"} <= written
    for path in paths:
        name = next(n for n in sorted(names, key=len, reverse=True) if path.name.startswith(n))
        assert_picture(path.read_bytes(), name)
    with pytest.raises(SystemExit):
        main(["figures", "--out", str(out), "--phi", "nan"])
