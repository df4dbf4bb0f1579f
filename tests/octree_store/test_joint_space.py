"""The joint-space labelling against a dense grid, and the local refinement of the marked image."""
import functools

import numpy as np
import pytest
from scipy import ndimage

from kinematics import (WENGER_CHABLAT, forward_kinematics, inverse_kinematics, normalized_det_a, sample_poses,
                        within_limits)
from octree_store import DEFAULT_DEPTH
from octree_store.classify import COMPONENT_REACH
from octree_store.workspace import WorkspaceRefinement, straddling_children
from octree_store.joint_space import (IMAGE_WIDTH, _boxes_touching, _finer_image, build_joint_space, mark_boxes,
                                      touched_voxels)

from other_geometries import PRR_PARALLEL, RRR_EXAMPLE, SECOND
from independent_grid import steady_count_components
import independent_families as independent

DENSE = 128


@pytest.fixture(scope="module")
def dense_regions():
    """Components of equal FK count on a dense grid, one voxel clear of any count change."""
    g = WENGER_CHABLAT
    axes = [np.linspace(lo, hi, DENSE) for lo, hi in zip(g.rho_min, g.rho_max)]
    points = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    counts = np.concatenate([forward_kinematics(g, points[i:i + 2**17]).count
                             for i in range(0, len(points), 2**17)]).reshape((DENSE,) * 3)
    return points, counts.ravel(), steady_count_components(counts).ravel()


@pytest.mark.slow
def test_components_match_a_dense_grid(seed_analysis_depth7, dense_regions):
    # An independent labelling: FK counts on a 128^3 grid, face-connected
    # after removing every point next to a count change.  Its large
    # components and the octree's are the same sets, one to one.
    points, counts, labels = dense_regions
    space = seed_analysis_depth7.joint_space
    octree = space.component_of(points)
    sizes = np.bincount(labels)
    large = np.nonzero(sizes >= 2e-4 * len(labels))[0]
    large = large[large > 0]
    pairs = {}
    # Components below the dense grid's own threshold (version 7 keeps certified pieces down to 1e-5 of the box)
    # are matched by test_joint_space_exact.py's dense test from the grid's side.
    resolved = space.unmarked_volumes() >= 2e-4 * space.tree.volumes().sum()
    for component in np.flatnonzero(resolved):
        here = labels[(octree == component) & (labels > 0)]
        dominant = np.bincount(here).argmax()
        assert np.mean(here == dominant) > 0.99
        assert counts[labels == dominant][0] == space.solutions[component]
        pairs[component] = dominant
    assert sorted(pairs.values()) == sorted(large.tolist())


@pytest.mark.slow
def test_paper_joint_space_on_the_dense_grid(dense_regions):
    _, counts, labels = dense_regions
    sizes = np.bincount(labels)
    large = np.nonzero(sizes >= 2e-4 * len(labels))[0]
    by_count = np.bincount([counts[labels == k][0] for k in large[large > 0]], minlength=7)
    assert by_count[6] == 1 and by_count[4] == 4 and by_count[2] == 1


def test_boxes_touching_against_brute_force():
    g = WENGER_CHABLAT
    rng = np.random.default_rng(5)
    depth = 4
    voxels = rng.random((2**depth,) * 3) < 0.02
    lower = g.rho_min + rng.random((300, 3)) * (g.rho_max - g.rho_min)
    upper = lower + rng.random((300, 3)) * 3.0
    size = (g.rho_max - g.rho_min) / 2**depth
    centres = g.rho_min + (np.argwhere(voxels) + 0.5) * size
    # A closed box touches a voxel when their intervals overlap on every axis.
    overlap = np.all((lower[:, None, :] <= centres[None] + size / 2)
                     & (upper[:, None, :] >= centres[None] - size / 2), axis=2)
    np.testing.assert_array_equal(_boxes_touching(g, depth, voxels, lower, upper), overlap.any(axis=1))


def test_touched_voxels_are_the_marked_grid():
    g = WENGER_CHABLAT
    rng = np.random.default_rng(6)
    lower = g.rho_min - 1 + rng.random((500, 3)) * (g.rho_max - g.rho_min + 2)
    upper = lower + rng.random((500, 3)) * 2.0
    level = 5
    # Some voxels in no particular order: a quarter of the grid.
    voxels = rng.permutation(8**level)[:8**level // 4]
    touched, touching = touched_voxels(g, level, lower, upper, voxels)
    marked = mark_boxes(g, level, lower, upper).ravel()
    np.testing.assert_array_equal(touched, marked[voxels])
    assert touched.any() and not touched.all()
    chosen = np.zeros(8**level, bool)
    chosen[voxels] = True
    expected = [(mark_boxes(g, level, lower[b:b + 1], upper[b:b + 1]).ravel() & chosen).any() for b in range(60)]
    np.testing.assert_array_equal(touching[:60], expected)
    assert any(expected) and not all(expected)


def _singular_poses(geometry, count, rng):
    """Poses on det A = 0 inside the workspace: bisection along x between poses of opposite sign (both in reach of
    the working mode: an elbow family's det A is NaN out of a leg's reach)."""
    poses = sample_poses(geometry, 40 * count, rng)
    other = poses + np.array([2.0, 0.0, 0.0])
    a, b = normalized_det_a(geometry, poses), normalized_det_a(geometry, other)
    change = (np.sign(a) != np.sign(b)) & np.isfinite(a) & np.isfinite(b)
    low, high = poses[change], other[change]
    sign_low = np.sign(a[change])
    for _ in range(50):
        middle = (low + high) / 2
        same = np.sign(normalized_det_a(geometry, middle)) == sign_low
        low[same], high[~same] = middle[same], middle[~same]
    found = (low + high) / 2
    return found[within_limits(geometry, inverse_kinematics(geometry, found))][:count]


@pytest.mark.parametrize("geometry", [WENGER_CHABLAT, SECOND, RRR_EXAMPLE], ids=["seed", "second", "rrr_example"])
@pytest.mark.slow
def test_refined_marking_stays_conservative(geometry):
    # Every joint vector of a singular pose lies on the marked image, at the
    # base depth and in the locally refined sub-voxels alike (the 3-RRR
    # example's band is split everywhere, of cells split only where their
    # image is wide: _finer_image).
    depth = 6
    workspace = WorkspaceRefinement(geometry, depth)
    workspace.refine()
    centres, half = workspace.singular_cells()
    rng = np.random.default_rng(7)
    space = build_joint_space(geometry, depth, centres, half, functools.partial(straddling_children, geometry),
                              rng=rng)
    assert (space.tree.levels > depth).any()
    joints = inverse_kinematics(geometry, _singular_poses(geometry, 4000, rng))
    assert len(joints) > 1000
    assert np.all(space.component_of(joints) < 0)
    # Off the image, the FK count is the component's.
    inside = space.tree.centers()[space.component >= 0]
    pick = inside[rng.choice(len(inside), 2000, replace=False)]
    counts = forward_kinematics(geometry, pick).count
    assert np.mean(counts == space.solutions[space.component_of(pick)]) > 0.995


def test_finer_image_splits_the_cells_whose_box_is_wide_and_keeps_every_singular_joint_vector():
    """Against the rigorous bounds of every cell split once, and singular poses found by bisection: each cell's
    box is kept as it is when at most IMAGE_WIDTH voxels of the level wide, else replaced by its children's,
    and the boxes given mark every voxel that a singular pose's joint vector lies in."""
    geometry, depth = RRR_EXAMPLE, 5
    workspace = WorkspaceRefinement(geometry, depth)
    workspace.refine()
    centres, half = workspace.singular_cells(extra_levels=1)
    lower, upper = geometry.singular_image_bounds(centres, half)
    refine = functools.partial(straddling_children, geometry)
    level = depth + 1
    finer = _finer_image(geometry, level, refine, centres, half, lower, upper)
    low, high = geometry.joint_box()
    width = ((upper - lower) / ((high - low) / 2**level)).max(axis=1)
    narrow = width <= IMAGE_WIDTH
    assert 0.05 < narrow.mean() < 0.95, narrow.mean()
    children, children_half = refine(centres[~narrow], half[~narrow])
    expected = np.vstack([centres[narrow], children])
    np.testing.assert_array_equal(finer[0], expected)
    np.testing.assert_array_equal(finer[1], np.vstack([half[narrow], children_half]))
    np.testing.assert_array_equal(finer[2][:narrow.sum()], lower[narrow])
    np.testing.assert_array_equal(finer[3][narrow.sum():], geometry.singular_image_bounds(children, children_half)[1])
    # Conservative: the singular poses' joint vectors, on the grid of the level.
    joints = inverse_kinematics(geometry, _singular_poses(geometry, 3000, np.random.default_rng(23)))
    assert len(joints) > 1000
    voxel = np.floor((joints - low) / (high - low) * 2**level).astype(int) % 2**level
    marked = mark_boxes(geometry, level, finer[2], finer[3])
    assert marked[tuple(voxel.T)].all()
    assert marked.mean() < mark_boxes(geometry, level, lower, upper).mean()


@pytest.mark.slow
def test_component_near_names_a_component_of_the_joint_vectors_own_count(seed_analysis_depth7):
    space = seed_analysis_depth7.joint_space
    geometry = space.geometry
    rng = np.random.default_rng(8)
    joints = geometry.rho_min + rng.random((4000, 3)) * (geometry.rho_max - geometry.rho_min)
    counts = forward_kinematics(geometry, joints).count
    near = space.component_near(joints, counts)
    inside = space.component_of(joints) >= 0
    np.testing.assert_array_equal(near[inside], space.component_of(joints)[inside])
    on_image = ~inside & (near >= 0)
    assert on_image.sum() > 100
    assert np.all(space.solutions[near[on_image]] == counts[on_image])


@pytest.mark.slow
def test_a_farther_reach_keeps_the_nearer_names_and_finds_components_within_it(shared_analysis):
    """The parallel rails' thick marked image (13 % of the joint box at depth 7): the classification's reach
    (``COMPONENT_REACH``) against the build's (the default), and each component it names checked by a brute-force
    distance from the joint vector to that component's leaves (box to point, per axis in voxels of the depth)."""
    space = shared_analysis(PRR_PARALLEL, DEFAULT_DEPTH).joint_space
    geometry = space.geometry
    low, high = geometry.joint_box()
    joints = low + np.random.default_rng(13).random((20000, 3)) * (high - low)
    counts = forward_kinematics(geometry, joints).count
    nearer = space.component_near(joints, counts)  # the build's reach
    farther = space.component_near(joints, counts, COMPONENT_REACH)
    named = nearer >= 0
    np.testing.assert_array_equal(farther[named], nearer[named])
    # 111 of the 20 000 are named only at the farther reach.
    newly = np.flatnonzero(~named & (farther >= 0))
    assert len(newly) > 20, len(newly)
    assert np.all(space.solutions[farther[farther >= 0]] == counts[farther >= 0])
    voxel = (high - low) / 2**space.depth
    centres, half_sizes = space.tree.centers(), space.tree.half_sizes()
    for index in newly[:200]:
        own = space.component == farther[index]
        gap = np.maximum(np.abs(joints[index] - centres[own]) - half_sizes[own], 0) / voxel
        assert gap.max(axis=1).min() <= COMPONENT_REACH + 1e-9, index


@pytest.mark.slow
def test_a_count_the_marked_image_swallows_whole_comes_out_of_it(shared_analysis):
    """The parallel rails at depth 7: without certified counts their marked image (13 % of the joint box) held
    the whole 4-solution component (0.49 % of the box) until version 17; refining where most of a count's marked
    joint vectors lie near no component of it brings the component out.  Its volume against a uniform sample of
    200 000 joint vectors, their count-4 ones confirmed by the tests' second solver."""
    space = shared_analysis(PRR_PARALLEL, DEFAULT_DEPTH).joint_space
    geometry = space.geometry
    low, high = geometry.joint_box()
    joints = low + np.random.default_rng(17).random((200000, 3)) * (high - low)
    counts = forward_kinematics(geometry, joints).count
    four = np.flatnonzero(counts == 4)
    solutions, modes, ambiguous = independent.solve(geometry, joints[four[:60]])
    in_mode = [int((m == geometry.working_mode).all(axis=1).sum()) for m in modes]
    assert all(n == 4 for n, unsure in zip(in_mode, ambiguous) if not unsure), in_mode
    share = len(four) / len(joints)
    box = float(np.prod(high - low))
    standard_error = box * np.sqrt(share * (1 - share) / len(joints))
    volume = space.component_volumes()[space.solutions == 4].sum()
    # Measured 24.0 against 24.7 +- 0.8 (the component's share of the marked set is sampled too).
    assert abs(volume - share * box) <= max(4 * standard_error, 0.06 * share * box), (volume, share * box)
    inside = space.component_of(joints[four])
    assert np.all(space.solutions[inside[inside >= 0]] == 4)
    assert (inside >= 0).mean() > 0.2


@pytest.mark.parametrize("geometry", [WENGER_CHABLAT, SECOND], ids=["seed", "second"])
def test_marked_boxes_are_the_voxels_each_box_touches(geometry):
    """The compiled difference-array marking against painting every box's voxels one by one."""
    rng = np.random.default_rng(21)
    depth, n = 4, 16
    span = geometry.rho_max - geometry.rho_min
    centres = geometry.rho_min - 0.1 * span + rng.random((300, 3)) * 1.2 * span
    radius = rng.random((300, 1)) * 0.1 * span
    lower, upper = centres - radius, centres + radius
    expected = np.zeros((n,) * 3, bool)
    size = span / n
    for low, high in zip(lower, upper):
        first = np.floor((low - geometry.rho_min) / size).astype(int)
        last = np.floor((high - geometry.rho_min) / size).astype(int)
        if (last >= 0).all() and (first <= n - 1).all():
            first, last = np.clip(first, 0, n - 1), np.clip(last, 0, n - 1)
            expected[first[0]:last[0] + 1, first[1]:last[1] + 1, first[2]:last[2] + 1] = True
    assert 0 < expected.sum() < expected.size
    np.testing.assert_array_equal(mark_boxes(geometry, depth, lower, upper), expected)



def _first_pass(geometry, depth):
    """A workspace refined once with its first joint space, and the singular leaves that pass had."""
    workspace = WorkspaceRefinement(geometry, depth)
    workspace.refine()
    leaves = workspace.singular_leaves()
    known = workspace.leaf_ids(leaves)
    space = build_joint_space(geometry, depth, *workspace.singular_cells(leaves),
                              functools.partial(straddling_children, geometry), rng=np.random.default_rng(3))
    workspace.set_joint_space(space)
    workspace.refine()
    return workspace, space, known


@pytest.mark.parametrize("geometry, depth", [
    pytest.param(WENGER_CHABLAT, 6, id="seed-6"), pytest.param(SECOND, 7, id="second-7", marks=pytest.mark.slow)])
def test_joint_space_holds_the_new_singular_cells_exactly_when_a_rebuild_changes_nothing(geometry, depth):
    # The oracle is the rebuild itself: the joint space of every singular
    # cell, old and new, marked from scratch.  The second geometry at depth 7
    # has new cells whose image reaches a cleared sub-voxel: it must be rebuilt.
    workspace, space, known = _first_pass(geometry, depth)
    leaves = workspace.singular_leaves()
    new = leaves[~np.isin(workspace.leaf_ids(leaves), known)]
    refine = functools.partial(straddling_children, geometry)
    holds = space.holds_image_of(*workspace.singular_cells(new), refine)
    rebuilt = build_joint_space(geometry, depth, *workspace.singular_cells(leaves), refine,
                                rng=np.random.default_rng(3))
    same = (np.array_equal(rebuilt.tree.keys, space.tree.keys)
            and np.array_equal(rebuilt.tree.levels, space.tree.levels)
            and np.array_equal(rebuilt.on_image, space.on_image) and np.array_equal(rebuilt.component, space.component))
    assert holds == same
    assert holds == (depth == 6)


@pytest.mark.slow
def test_new_singular_cells_marked_in_the_joint_space_as_it_is_leave_it_holding_their_image():
    """The 3-RRR example at depth 6, whose first joint space does not hold the image of the singular cells its
    workspace refinement reveals: the leaves ``image_touches`` names, marked by ``marked_also``, make it hold
    them (the rebuild's own test), every singular pose's joint vector stays marked, and off the marked set the
    FK count is the component's (the solver's counts)."""
    geometry, depth = RRR_EXAMPLE, 6
    workspace, space, known = _first_pass(geometry, depth)
    leaves = workspace.singular_leaves()
    new = leaves[~np.isin(workspace.leaf_ids(leaves), known)]
    refine = functools.partial(straddling_children, geometry)
    cells = workspace.singular_cells(new)
    touched = space.image_touches(*cells, refine)
    assert touched.any() and not space.holds_image_of(*cells, refine)
    assert not (touched & space.on_image).any()
    remarked = space.marked_also(touched, np.random.default_rng(4))
    assert remarked.holds_image_of(*cells, refine)
    assert np.all(remarked.component[touched] < 0)
    np.testing.assert_array_equal(remarked.on_image, space.on_image | touched)
    rng = np.random.default_rng(9)
    joints = inverse_kinematics(geometry, _singular_poses(geometry, 3000, rng))
    assert len(joints) > 1000 and np.all(remarked.component_of(joints) < 0)
    low, high = geometry.joint_box()
    sample = low + rng.random((40000, 3)) * (high - low)
    component = remarked.component_of(sample)
    labelled = component >= 0
    agree = remarked.solutions[component[labelled]] == forward_kinematics(geometry, sample[labelled]).count
    assert agree.mean() > 0.995, agree.mean()


def test_joint_space_does_not_hold_the_image_of_a_cell_inside_a_component():
    # A workspace cell far from the singular surface: its image lies inside a
    # basic component, off the marked image, so marking it would change the joint space.
    workspace, space, _ = _first_pass(WENGER_CHABLAT, 5)
    regular = np.flatnonzero(workspace.state["component"] >= 0)
    cell = regular[np.argmax(workspace.tree.volumes()[regular])]
    assert not space.holds_image_of(workspace.tree.centers([cell]), workspace.tree.half_sizes([cell]) / 8,
                                    functools.partial(straddling_children, WENGER_CHABLAT))
    # Its own singular cells are held, by construction.
    assert space.holds_image_of(*workspace.singular_cells(workspace.singular_leaves()[:50]),
                                functools.partial(straddling_children, WENGER_CHABLAT))


@pytest.mark.parametrize("shape, radius, share",
                         [((5, 7, 9), 1, 0.3), ((16, 12, 20), 3, 0.05), ((33, 20, 11), 2, 0.02)])
def test_two_labels_near_is_where_scipy_max_and_min_filters_differ(shape, radius, share):
    from octree_store._kernels import two_labels_near

    rng = np.random.default_rng(21)
    labels = np.where(rng.random(shape) < share, rng.integers(0, 4, shape), -1)
    absent = np.iinfo(np.int32).max
    size = 2 * radius + 1
    highest = ndimage.maximum_filter(labels, size=size, mode="constant", cval=-1)
    lowest = ndimage.minimum_filter(np.where(labels >= 0, labels, absent), size=size, mode="constant", cval=absent)
    expected = (highest >= 0) & (lowest != highest)
    assert 0 < expected.sum() < expected.size
    np.testing.assert_array_equal(two_labels_near(labels, radius), expected)
