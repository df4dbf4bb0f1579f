"""Issue 11's correctness targets, on the seed and on geometries nobody tuned the analysis for.

Issue 23 asks the same of the 3-PRR and the 3-RRR, on two geometries each
(``FAMILIES``).  Where a family's analysis at the default depth falls short,
the test says so with the figure measured (``xfail``, strict: it fails the
day the target is met, so the mark goes with the shortfall).

Each figure is checked against FK and the sign of det A directly, not against the construction:
- a pose and a same-aspect FK solution of its own joint vector (its sibling) never share a
  uniqueness domain off boundary leaves, and rarely at all;
- almost every workspace pose lies in some uniqueness domain;
- a labelled pose's joint vector has as many FK solutions of the pose's sign of det A as its
  basic component holds there (``sign_count``), and as many in all (``own_count``);
- the aspects are the sign regions of det A that a dense grid finds;
- every FK count that uniform joint vectors find on 0.005 % of the joint box has its basic
  components (issue 22, point 2; the 3-RPRs' in tests/octree_store/test_joint_space_exact.py).
"""
import functools

import numpy as np
import pytest
from scipy import ndimage

from kinematics import (WENGER_CHABLAT, forward_kinematics, inverse_kinematics, normalized_det_a, sample_poses,
                        solution_counts, within_limits, wrap_angle)
from octree_store import DEFAULT_DEPTH
from octree_store.workspace import workspace_box
from octree_store.labels import union_find_components

from other_geometries import PRR_EXAMPLE, PRR_PARALLEL, PRR_SKEW, RRR_EXAMPLE, RRR_LIMITED, RRR_WIDE, SECOND, THIRD

# Each figure is measured on an analysis at depth 7 (but for DEPTHS), or on a 128^3 grid.
pytestmark = pytest.mark.slow

POSES = 5000
FAMILIES = {"prr_example": PRR_EXAMPLE, "prr_parallel": PRR_PARALLEL, "prr_parallel_at_8": PRR_PARALLEL,
            "prr_skew_at_8": PRR_SKEW, "rrr_example": RRR_EXAMPLE, "rrr_wide": RRR_WIDE, "rrr_limited": RRR_LIMITED}
GEOMETRIES = {"seed": WENGER_CHABLAT, "second": SECOND, "third": THIRD, **FAMILIES}
# Each analysis is at the default depth but where named here: the parallel and the skew rails fail their checks
# at depth 7, so the deepening rule serves them at depth 8, where since version 13 they meet every target (the
# parallel rails' two pieces of one 2-solution component, cut apart by the marked image, joined:
# octree_store/joins.py; the skew rails' region alone over a component of two solutions, whose other sheet lies on
# boundary leaves, found to be one sheet: octree_store/sheets.single_sheets).
DEPTHS = {"prr_parallel_at_8": 8, "prr_skew_at_8": 8}
# The sibling-pair targets need pairs to count: a quarter of the poses on the 3-RPRs. The new
# families' aspects hold fewer solutions of one joint vector (the 3-PRR example 4 pairs of 5000
# poses, the parallel rails 1204, the 3-RRR example 243, the wide one 784, the crank-limited one 1213).
MIN_PAIRS = {"prr_example": 1, "prr_parallel": 500, "prr_parallel_at_8": 500, "prr_skew_at_8": 500, "rrr_example": 100,
             "rrr_wide": 300, "rrr_limited": 1000}
# Where the default depth falls short today (measured 2026-12-25 at algorithm versions 12 to 17; a strict xfail that
# passes says so). The 3-PRR example meets every target since version 8 (the aspects of one sign told apart off
# their leaves, and a leaf region naming only a component of the joint vector's count), the 3-RRR example since
# version 16 (over 90 % of its boundary poses' FK solutions labelled since version 10; since 16 no label over a
# component of another FK count than the joint vector's, and components looked for twice as far: own_count).
SHORT = {
    ("in_a_domain", "prr_parallel"): "4.0 % of poses in no domain (17 % at version 16, 3.7 % before it, labelled "
                                     "over components of another count): their joint vectors, of 2 and 3 "
                                     "solutions, lie deep in the marked image (13 % of the joint box), and no "
                                     "component of their count is near",
    ("distinct_regions", "prr_parallel"): "under 90 % of the boundary poses' FK solutions get a region (82 %)",
    ("verified", "prr_parallel"): "unassigned_share (4.4 %) and label_quality (98.8 %) fail",
}


# The 3-RRRs' depth-7 builds and the 3-PRRs' depth-8 ones take about a minute of CPU each: acceptance runs
# (pyproject.toml, markers).
HEAVY = {"prr_parallel_at_8", "prr_skew_at_8", "rrr_example", "rrr_wide", "rrr_limited"}


def names(target, among=tuple(GEOMETRIES)):
    """The names ``among`` the geometries', a known shortfall of ``target`` marked as such."""
    return [pytest.param(name, marks=[*([pytest.mark.xfail(strict=True, reason=SHORT[target, name])]
                                        if (target, name) in SHORT else []),
                                      *([pytest.mark.acceptance] if name in HEAVY else [])])
            for name in among]


@pytest.fixture(scope="module")
def analyses(request, shared_analysis):
    """The analysis of a geometry at its depth (:data:`DEPTHS`), built once per run (the seed's is the session's)."""
    built = {}

    def analysis(name):
        if name not in built:
            built[name] = (request.getfixturevalue("seed_analysis_depth7") if name == "seed"
                           else shared_analysis(GEOMETRIES[name], DEPTHS.get(name, DEFAULT_DEPTH)))
        return built[name]
    return analysis


def sibling_pairs(analysis, poses):
    """Each pose with each of its same-aspect FK siblings, classified.

    Returns
    -------
    pose : array of int, shape (p,)
        Index of the pose of each pair.
    common : array of bool, shape (p,)
        Pose and sibling share a uniqueness domain.
    off_boundary : array of bool, shape (p,)
        Neither lies on a boundary leaf.
    """
    geometry = analysis.geometry
    own = analysis.classify_arrays(poses)
    fk = forward_kinematics(geometry, own["joints"])
    gap = fk.poses - poses[:, None, :]
    gap[..., 2] = wrap_angle(gap[..., 2]) * geometry.characteristic_length
    distance = np.where(fk.valid, np.linalg.norm(np.nan_to_num(gap, nan=1e9), axis=2), np.inf)
    itself = np.argmin(distance, axis=1)
    assert np.all(distance[np.arange(len(poses)), itself] < 1e-6)
    sibling = fk.valid.copy()
    sibling[np.arange(len(poses)), itself] = False
    sibling &= np.sign(np.nan_to_num(fk.det_a)) == np.sign(own["det_a"])[:, None]
    pose, slot = np.nonzero(sibling)
    other = analysis.classify_arrays(fk.poses[pose, slot])
    common = (own["domains"][pose] & other["domains"]).any(axis=1)
    return pose, common, ~own["on_boundary"][pose] & ~other["on_boundary"]


@pytest.fixture(scope="module")
def pairs_of(analyses):
    """The sibling pairs of 5000 random workspace poses of a geometry, computed once."""
    @functools.cache
    def pairs(name):
        analysis = analyses(name)
        return sibling_pairs(analysis, sample_poses(analysis.geometry, POSES, np.random.default_rng(11)))
    return pairs


@pytest.mark.parametrize("name", names("sibling_off_boundary"))
def test_no_pose_shares_a_domain_with_its_sibling_off_boundary_leaves(pairs_of, name):
    pose, common, off_boundary = pairs_of(name)
    assert len(pose) >= MIN_PAIRS.get(name, POSES // 4)
    assert not np.any(common & off_boundary)


@pytest.mark.parametrize("name", names("sibling_share"))
def test_at_most_two_per_mille_of_poses_share_a_domain_with_a_sibling(pairs_of, name):
    pose, common, _ = pairs_of(name)
    assert len(np.unique(pose[common])) <= 0.002 * POSES


@pytest.mark.parametrize("name", names("distinct_regions"))
def test_the_solutions_of_one_joint_vector_lie_in_distinct_regions_over_one_component(analyses, name):
    """The FK solutions of point-labelled poses' joint vectors, each classified in a call without the others.

    All solutions of one joint vector lie over one basic component, and those of one aspect in
    distinct sheets.  A pose on a boundary leaf and its siblings, point-labelled one by one, used to
    take one region, or regions over two components, both in a common domain.
    """
    analysis = analyses(name)
    poses = sample_poses(analysis.geometry, 2000, np.random.default_rng(13))
    on_boundary = analysis.classify_arrays(poses)["on_boundary"]
    fk = forward_kinematics(analysis.geometry, inverse_kinematics(analysis.geometry, poses[on_boundary]))
    region = np.full(fk.valid.shape, -1)
    aspect = np.full(fk.valid.shape, -1)
    # One call per solution slot: no two solutions of one joint vector are classified together.
    for slot in range(fk.valid.shape[1]):
        rows = np.flatnonzero(fk.valid[:, slot])
        classified = analysis.classify_arrays(fk.poses[rows, slot])
        region[rows, slot], aspect[rows, slot] = classified["basic_region"], classified["aspect"]
    labelled = region >= 0
    component = np.where(labelled, analysis.regions.basic_component[np.maximum(region, 0)], -1)
    assert labelled.sum() > 0.9 * fk.valid.sum()
    lowest, highest = np.where(labelled, component, 10**6).min(axis=1), component.max(axis=1)
    assert np.all(~labelled.any(axis=1) | (lowest == highest))
    # Only a region holding sheets the octree did not tell apart may hold two of them, and only by the
    # labels of their own leaves: a point label cannot tell which sheet it is on (version 10; before, the
    # parallel rails' 3-PRR had 1.9 % of its poses in a domain with a sibling so).
    several = analysis.regions.several_sheets[np.maximum(region, 0)]
    leaf = analysis.locate(np.where(fk.valid[..., None], fk.poses, 0.0).reshape(-1, 3)).reshape(fk.valid.shape)
    by_leaf = labelled & (analysis.labels.basic_region[leaf] == region)
    shared = ((region[:, :, None] == region[:, None, :]) & (labelled & ~(several & by_leaf))[:, :, None]
              & ~np.eye(fk.valid.shape[1], dtype=bool))
    assert not shared.any()
    assert np.all(~labelled | (aspect == analysis.regions.aspect[np.maximum(region, 0)]))


@pytest.mark.parametrize("name", names("in_a_domain"))
def test_almost_every_pose_is_in_a_domain(analyses, name):
    analysis = analyses(name)
    poses = sample_poses(analysis.geometry, POSES, np.random.default_rng(12))
    in_none = ~analysis.classify_arrays(poses)["domains"].any(axis=1)
    assert in_none.mean() <= 0.01


@pytest.fixture(scope="module")
def classified_of(analyses):
    """The classification of 5000 random workspace poses of a geometry, computed once for the count targets."""
    @functools.cache
    def classified(name):
        analysis = analyses(name)
        return analysis.classify_arrays(sample_poses(analysis.geometry, POSES, np.random.default_rng(17)))
    return classified


@pytest.mark.parametrize("name", names("own_count"))
def test_a_labelled_pose_lies_over_a_component_of_its_joint_vectors_fk_count(analyses, classified_of, name):
    """The FK solver's count at each labelled pose's joint vector is its basic component's, but for two per mille.

    No check of the analysis sees this: a pose whose own component the
    marked image hides takes a neighbouring region through the growth or a
    point label, over a component of another count, and still counts as in
    a domain (``unassigned_share``).
    """
    analysis, classified = analyses(name), classified_of(name)
    region = classified["basic_region"]
    labelled = region >= 0
    counts = solution_counts(analysis.geometry, classified["joints"][labelled])
    component = analysis.regions.basic_component[region[labelled]]
    other_count = np.mean(analysis.joint_space.solutions[component] != counts)
    assert other_count <= 0.002, other_count


@pytest.mark.parametrize("name", names("sign_count"))
def test_a_labelled_pose_has_as_many_fk_solutions_of_its_sign_as_its_component(analyses, classified_of, name):
    """The FK solutions of each labelled pose's joint vector with the pose's sign of det A are as many as its basic
    component holds in the aspects of that sign, but for one per mille.

    The count in the pose's aspect, ``n(X)``, is what the basic regions, the
    sheets and the uniqueness domains are built on; the sign of det A tells
    the aspects apart without the analysis where a sign has one (a sign with
    several sums their counts).  Where ``own_count`` failed on the 3-RRRs
    (before version 16), this still held (0 misses of about 5 000 on each,
    as on every geometry here at its depth): the solution the component
    lacked was of the other sign, so the pose's sheet and domains were those
    of its count.
    """
    analysis, classified = analyses(name), classified_of(name)
    labelled = np.flatnonzero(classified["basic_region"] >= 0)
    fk = forward_kinematics(analysis.geometry, classified["joints"][labelled])
    sign = np.sign(classified["det_a"][labelled])
    of_sign = (fk.valid & (np.sign(np.nan_to_num(fk.det_a)) == sign[:, None])).sum(axis=1)
    component = analysis.regions.basic_component[classified["basic_region"][labelled]]
    held = (analysis.aspect_counts[component] * (analysis.aspect_signs[None, :] == sign[:, None])).sum(axis=1)
    other_count = np.mean(of_sign != held)
    assert other_count <= 0.001, other_count


def sign_labels(geometry, n):
    """The face-connected regions of each det A sign on an n^3 grid of the workspace, phi wrapped.

    Returns
    -------
    points : array, shape (n, n, n, 3)
    labels : dict sign -> array of int, shape (n, n, n)
        The region of each grid point of that sign (one label across the phi seam), 0 elsewhere.
    """
    lower, upper = workspace_box(geometry)
    axes = [lower[i] + (np.arange(n) + 0.5) * (upper[i] - lower[i]) / n for i in range(3)]
    points = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    inside = within_limits(geometry, inverse_kinematics(geometry, points)).reshape((n,) * 3)
    sign = np.sign(normalized_det_a(geometry, points)).reshape((n,) * 3)
    labels = {}
    for s in (-1, 1):
        raw, count = ndimage.label(inside & (sign == s))
        first, last = raw[:, :, 0].ravel(), raw[:, :, -1].ravel()
        seam = (first > 0) & (last > 0)
        merged = union_find_components(count + 1, np.stack([first[seam], last[seam]], 1))
        labels[s] = np.where(raw > 0, merged[raw] + 1, 0)
    return points.reshape((n,) * 3 + (3,)), labels


def sign_regions(geometry, n):
    """Sizes in grid points of the regions of :func:`sign_labels`, by sign, largest first."""
    sizes = {}
    for s, labels in sign_labels(geometry, n)[1].items():
        size = np.bincount(labels[labels > 0])
        sizes[s] = sorted(size[size > 0].tolist(), reverse=True)
    return sizes


def large_sign_regions(geometry, n=128, share=1e-3):
    """Signs of the dense grid's regions above ``share`` of the grid's workspace points."""
    sizes = sign_regions(geometry, n)
    total = sum(sum(v) for v in sizes.values())
    return sorted(s for s, v in sizes.items() for size in v if size >= share * total)


@pytest.mark.parametrize("name", names("aspects"))
def test_aspects_are_the_sign_regions_of_a_dense_grid(analyses, name):
    """On the 3-PRR and 3-RRR: of the working mode's workspace (its inverse kinematics exists, within limits)."""
    analysis = analyses(name)
    assert sorted(a.det_sign for a in analysis.summary.aspects) == large_sign_regions(analysis.geometry)


def test_the_crank_limited_3_rrrs_det_a_below_zero_is_one_region():
    """A 160^3 grid cuts a piece of 1.6 % off it, which the 128^3, 192^3 and 256^3 grids join to it: a
    shortest path of 256^3 grid points between the two, every pose sampled along it in the workspace with
    det A < 0, says that they are one region, as the octree's aspects say since version 12."""
    geometry = RRR_LIMITED
    coarse_points, coarse = sign_labels(geometry, 160)
    sizes = np.bincount(coarse[-1].ravel())
    sizes[0] = 0
    main, piece = np.argsort(sizes)[::-1][:2]
    assert sizes[piece] > 0.01 * sizes[main]
    n = 256
    points, fine = sign_labels(geometry, n)
    lower, upper = workspace_box(geometry)

    def fine_cells(label):
        cells = np.floor((coarse_points[coarse[-1] == label] - lower) / (upper - lower) * n).astype(int)
        cells = np.clip(cells, 0, n - 1)
        return cells[fine[-1][tuple(cells.T)] > 0]

    start, goal = fine_cells(piece), fine_cells(main)
    assert fine[-1][tuple(start[0])] == fine[-1][tuple(goal[0])]
    path = shortest_grid_path(fine[-1] > 0, start, goal)
    steps = np.linspace(0.0, 1.0, 50, endpoint=False)[:, None]
    samples = []
    for a, b in zip(points[tuple(path[:-1].T)], points[tuple(path[1:].T)]):
        d = b - a
        d[2] = wrap_angle(d[2])
        samples.append(a + steps * d)
    samples = np.vstack(samples)
    assert within_limits(geometry, inverse_kinematics(geometry, samples)).all()
    assert (normalized_det_a(geometry, samples) < 0).all()


def shortest_grid_path(mask, start, goal):
    """A shortest face-step path through ``mask`` (n, n, n), the last axis periodic, from one of the
    ``start`` cells (k, 3) to one of the ``goal`` cells: the cells, shape (length, 3)."""
    n = mask.shape[0]
    previous = np.full(mask.shape, -1, np.int64)
    seen = np.zeros(mask.shape, bool)
    is_goal = np.zeros(mask.shape, bool)
    is_goal[tuple(goal.T)] = True
    frontier = np.unique(np.ravel_multi_index(tuple(start.T), mask.shape))
    seen.flat[frontier] = True
    moves = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
    while len(frontier) and not is_goal.flat[frontier].any():
        cells = np.stack(np.unravel_index(frontier, mask.shape), 1)
        nexts, froms = [], []
        for move in moves:
            step = cells + move
            step[:, 2] %= n
            ok = (step[:, :2] >= 0).all(1) & (step[:, :2] < n).all(1)
            nexts.append(np.ravel_multi_index(tuple(step[ok].T), mask.shape))
            froms.append(frontier[ok])
        nexts, froms = np.concatenate(nexts), np.concatenate(froms)
        fresh = mask.flat[nexts] & ~seen.flat[nexts]
        nexts, index = np.unique(nexts[fresh], return_index=True)
        previous.flat[nexts] = froms[fresh][index]
        seen.flat[nexts] = True
        frontier = nexts
    assert len(frontier), "no path"
    cell = frontier[is_goal.flat[frontier]][0]
    path = [cell]
    while previous.flat[path[-1]] >= 0:
        path.append(previous.flat[path[-1]])
    return np.stack(np.unravel_index(np.array(path[::-1]), mask.shape), 1)


# Issue 22, point 2: the smallest share of the joint box whose FK count must have a basic component.
SMALLEST_COMPONENT = 5e-5


@pytest.mark.parametrize("name", names("every_count", among=tuple(FAMILIES)))
def test_every_sampled_fk_count_has_its_basic_components(analyses, name):
    analysis = analyses(name)
    geometry, space = analysis.geometry, analysis.joint_space
    low, high = geometry.joint_box()
    joints = low + np.random.default_rng(23).random((200_000, 3)) * (high - low)
    counts = solution_counts(geometry, joints)
    found = np.unique(counts, return_counts=True)
    # Three standard errors above the share: a count sampled fewer times may hold less of the box (the 3-PRR
    # example's 3 solutions, 8 to 12 times in 200 000, about 0.005 %).
    expected = SMALLEST_COMPONENT * len(joints)
    held = found[0][found[1] >= expected + 3 * np.sqrt(expected)]
    assert set(held.tolist()) <= {r.solutions for r in analysis.summary.joint_space.regions}
    assert analysis.summary.fk_max_solutions == held.max()
    # Off the marked set, every joint vector lies in a component of its own count.
    component = space.component_of(joints)
    labelled = component >= 0
    np.testing.assert_array_equal(space.solutions[component[labelled]], counts[labelled])


@pytest.mark.parametrize("name", names("verified", among=("prr_example", "prr_parallel", "prr_parallel_at_8",
                                                          "prr_skew_at_8", "rrr_example", "rrr_limited")))
def test_the_analysis_verifies(analyses, name):
    """Issue 23: the examples' analyses and two more geometries' at the default depth pass their own checks, and the
    parallel and skew rails' at the depth the deepening rule serves them."""
    summary = analyses(name).summary
    assert summary.verified, [check.name for check in summary.failed_checks]


def test_second_geometry_at_depth_6_has_two_aspects_or_says_it_is_unverified(shared_analysis):
    analysis = shared_analysis(SECOND, 6)
    assert large_sign_regions(SECOND) == [-1, 1]
    if analysis.summary.verified:
        assert sorted(a.det_sign for a in analysis.summary.aspects) == [-1, 1]
