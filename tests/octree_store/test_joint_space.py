"""The joint-space labelling against a dense grid, and the joins through the marked image."""
import numpy as np
import pytest
from scipy import ndimage

from kinematics import WENGER_CHABLAT, Geometry, forward_kinematics, track_assembly_mode, wrap_angle
from octree_store.analysis import _Workspace
from octree_store.joint_space import STEPS_PER_VOXEL, _fk_counts, band_merges, mark_boxes, marked_joint_space

SECOND = Geometry.from_dict({"base": [[0, 0], [20, 0], [8, 16]], "platform_sides": [10, 9, 12],
                             "rho_min": 8, "rho_max": 30})

DENSE = 128


@pytest.fixture(scope="module")
def dense_regions():
    """Components of equal FK count on a dense grid, one voxel clear of any count change."""
    g = WENGER_CHABLAT
    axes = [np.linspace(lo, hi, DENSE) for lo, hi in zip(g.rho_min, g.rho_max)]
    points = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    counts = np.concatenate([forward_kinematics(g, points[i:i + 2**17]).count
                             for i in range(0, len(points), 2**17)]).reshape((DENSE,) * 3)
    steady = (ndimage.minimum_filter(counts, size=3, mode="nearest")
              == ndimage.maximum_filter(counts, size=3, mode="nearest"))
    labels = np.zeros(counts.shape, np.int64)
    offset = 0
    for count in np.unique(counts):
        part, n = ndimage.label(steady & (counts == count))
        labels[part > 0] = part[part > 0] + offset
        offset += n
    return points, counts.ravel(), labels.ravel()


def test_components_match_a_dense_grid(seed_analysis, dense_regions):
    # An independent labelling: FK counts on a 128^3 grid, face-connected
    # after removing every point next to a count change.  Its large
    # components and the octree's are the same sets, one to one.
    points, counts, labels = dense_regions
    space = seed_analysis.joint_space
    octree = space.component_of(points)
    sizes = np.bincount(labels)
    large = np.nonzero(sizes >= 2e-4 * len(labels))[0]
    large = large[large > 0]
    pairs = {}
    for component in range(space.n_components):
        here = labels[(octree == component) & (labels > 0)]
        dominant = np.bincount(here).argmax()
        assert np.mean(here == dominant) > 0.99
        assert counts[labels == dominant][0] == space.solutions[component]
        pairs[component] = dominant
    assert sorted(pairs.values()) == sorted(large.tolist())


def test_paper_joint_space_on_the_dense_grid(dense_regions):
    _, counts, labels = dense_regions
    sizes = np.bincount(labels)
    large = np.nonzero(sizes >= 2e-4 * len(labels))[0]
    by_count = np.bincount([counts[labels == k][0] for k in large[large > 0]], minlength=7)
    assert by_count[6] == 1 and by_count[4] == 4 and by_count[2] == 1


@pytest.fixture(scope="module")
def unmerged_space():
    """The seed's joint space at depth 6 before any merging, and its marked image."""
    geometry, depth = WENGER_CHABLAT, 6
    workspace = _Workspace(geometry, depth)
    workspace.refine()
    centres, half, _ = workspace.singular_cells()
    space, marked, _ = marked_joint_space(geometry, depth, centres, half, rng=np.random.default_rng(3))
    return space, marked


def test_band_joins_are_constant_count_paths(unmerged_space):
    space, marked = unmerged_space
    found = band_merges(space, marked)
    assert len(found.joins) == len(found.paths) > 0
    geometry = space.geometry
    for (first, second), path in zip(found.joins, found.paths):
        assert space.solutions[first] == space.solutions[second]
        ends = space.component_of(path[[0, -1]])
        assert sorted(ends.tolist()) == sorted([first, second])
        # Re-checked at twice the continuation resolution, with FK counts
        # between the steps: no fold is met, every solution survives.
        fine = np.stack([np.interp(np.linspace(0, len(path) - 1, 2 * len(path) - 1), np.arange(len(path)),
                                   path[:, axis]) for axis in range(3)], 1)
        assert np.all(forward_kinematics(geometry, fine).count == space.solutions[first])
        fk = forward_kinematics(geometry, fine[:1])
        poses = fk.poses[0][fk.valid[0]]
        tracking = track_assembly_mode(geometry, poses, np.repeat(fine[None], len(poses), 0))
        assert tracking.ok.all()
        final = tracking.final
        gap = final[:, None, :] - final[None, :, :]
        gap[..., 2] = wrap_angle(gap[..., 2])
        distance = np.linalg.norm(gap, axis=2) + np.eye(len(final))
        assert distance.min() > 1e-6


def test_steady_voxels_take_a_component_only_when_unambiguous(unmerged_space):
    space, marked = unmerged_space
    found = band_merges(space, marked)
    identity = np.arange(space.n_components)
    voxel = found.component_map(identity)
    unmarked = ~marked
    np.testing.assert_array_equal(voxel[unmarked], found.voxel_component[unmarked])
    # A marked voxel given a component is steady, and its FK count is that component's.
    given = marked & (voxel >= 0)
    assert given.any()
    index = np.argwhere(given)
    rng = np.random.default_rng(0)
    index = index[rng.choice(len(index), min(2000, len(index)), replace=False)]
    size = (space.geometry.rho_max - space.geometry.rho_min) / marked.shape[0]
    centres = space.geometry.rho_min + (index + 0.5) * size
    counts = forward_kinematics(space.geometry, centres).count
    assert np.all(counts == space.solutions[voxel[tuple(index.T)]])


def test_steps_per_voxel_is_what_the_paths_use(unmerged_space):
    space, marked = unmerged_space
    found = band_merges(space, marked)
    voxel = float(np.min((space.geometry.rho_max - space.geometry.rho_min) / marked.shape[0]))
    for path in found.paths:
        step = np.linalg.norm(np.diff(path, axis=0), axis=1)
        assert step.max() <= voxel / STEPS_PER_VOXEL * (1 + 1e-9)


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


def test_fk_counts_over_threads_are_the_counts_of_one_call():
    rng = np.random.default_rng(22)
    joints = SECOND.rho_min + rng.random((5000, 3)) * (SECOND.rho_max - SECOND.rho_min)
    counts = _fk_counts(SECOND, joints, chunk=700)
    np.testing.assert_array_equal(counts, forward_kinematics(SECOND, joints).count)
    assert len(set(counts.tolist())) > 1
    assert _fk_counts(SECOND, joints[:0]).shape == (0,)
