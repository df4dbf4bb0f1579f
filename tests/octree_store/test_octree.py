import io

import numpy as np
import pytest

from octree_store.octree import LinearOctree

# Dyadic bounds keep cell faces exact in floating point, so brute-force
# containment and locate agree even for points on faces.
LOWER = np.array([-2.0, -1.0, -4.0])
UPPER = np.array([2.0, 3.0, 4.0])
PERIODIC = (False, False, True)
BOX_VOLUME = 4.0 * 4.0 * 8.0


def _straddles_wrapped_sphere(tree, center, radius):
    """Leaves whose bounding ball meets the sphere or one of its z images."""
    centers, reach = tree.centers(), np.linalg.norm(tree.half_sizes(), axis=1)
    period = np.array([0.0, 0.0, UPPER[2] - LOWER[2]])
    hits = np.zeros(tree.n_leaves, dtype=bool)
    for image in (-1, 0, 1):
        distance = np.linalg.norm(centers - center - image * period, axis=1)
        hits |= np.abs(distance - radius) <= reach
    return hits


def _straddles_plane(tree, normal, offset):
    normal = np.asarray(normal, dtype=float)
    reach = np.abs(tree.half_sizes()) @ np.abs(normal)
    return np.abs(tree.centers() @ normal - offset) <= reach


def _adaptive_tree(depth, max_depth=8):
    """Tree refined to depth near a sphere crossing the periodic seam, and
    to depth 4 near a plane."""
    tree = LinearOctree.uniform(LOWER, UPPER, 1, periodic=PERIODIC,
                                max_depth=max_depth)
    for _ in range(depth - 1):
        mask = (_straddles_wrapped_sphere(tree, [0.3, 1.1, 3.5], 0.8)
                | (_straddles_plane(tree, [1.0, 0.5, -0.25], 0.3)
                   & (tree.levels < 4)))
        tree, _ = tree.refine(mask)
    return tree


def _brute_force_containment(tree, points, chunk=200):
    """Number of leaves containing each point and the last such leaf.

    Cells are half-open, except that the upper face of a non-periodic axis
    belongs to the cells touching it; periodic coordinates are wrapped first.
    """
    points = np.array(points, dtype=float)
    size = UPPER - LOWER
    with np.errstate(invalid="ignore"):
        wrapped = LOWER + np.mod(points - LOWER, size)
    points[:, 2] = wrapped[:, 2]
    corners = tree.corners()
    low, high = corners[:, 0], corners[:, 7]
    closed_top = (high == UPPER) & ~np.array(PERIODIC)
    counts = np.zeros(len(points), dtype=np.int64)
    last = np.full(len(points), -1, dtype=np.int64)
    for start in range(0, len(points), chunk):
        p = points[start:start + chunk, np.newaxis, :]
        inside = (low <= p) & ((p < high) | (closed_top & (p == high)))
        inside = inside.all(axis=2)
        counts[start:start + chunk] = inside.sum(axis=1)
        found = inside.any(axis=1)
        last[start:start + chunk][found] = (
            tree.n_leaves - 1 - np.argmax(inside[found, ::-1], axis=1))
    return counts, last


def _interleave(finest):
    """Morton key of one cell, bit by bit, axis 0 lowest."""
    key = 0
    for bit in range(21):
        for axis in range(3):
            key |= ((int(finest[axis]) >> bit) & 1) << (3 * bit + axis)
    return key


def test_uniform_tree_holds_every_cell_of_one_level():
    tree = LinearOctree.uniform(LOWER, UPPER, 2, periodic=PERIODIC,
                                max_depth=4)
    assert tree.n_leaves == 64
    assert tree.check_tiling()
    assert np.all(tree.levels == 2)
    assert tree.levels.dtype == np.uint8 and tree.coords.dtype == np.int64
    np.testing.assert_array_equal(tree.keys, np.arange(64) * 8 ** 2)
    grid = np.stack(np.meshgrid(*(np.arange(4),) * 3, indexing="ij"), -1)
    expected = LOWER + (UPPER - LOWER) * (grid.reshape(-1, 3) + 0.5) / 4
    actual = tree.centers()
    order = np.lexsort(actual.T)
    np.testing.assert_array_equal(actual[order],
                                  expected[np.lexsort(expected.T)])


def test_keys_interleave_coordinate_bits():
    rng = np.random.default_rng(0)
    for max_depth in (0, 3, 20):
        levels = rng.integers(0, max_depth + 1, size=50)
        coords = rng.integers(0, 2 ** levels[:, np.newaxis], size=(50, 3))
        coords[0], levels[0] = 2 ** max_depth - 1, max_depth
        tree = LinearOctree(LOWER, UPPER, levels, coords, max_depth=max_depth)
        finest = tree.coords << (max_depth - tree.levels.astype(int))[:, None]
        expected = [_interleave(f) for f in finest]
        np.testing.assert_array_equal(tree.keys, expected)
        assert np.all(np.diff(tree.keys) >= 0)


def test_constructor_sorts_leaves_by_key():
    rng = np.random.default_rng(1)
    tree = _adaptive_tree(4)
    order = rng.permutation(tree.n_leaves)
    shuffled = LinearOctree(LOWER, UPPER, tree.levels[order],
                            tree.coords[order], periodic=PERIODIC,
                            max_depth=tree.max_depth)
    np.testing.assert_array_equal(shuffled.levels, tree.levels)
    np.testing.assert_array_equal(shuffled.coords, tree.coords)
    np.testing.assert_array_equal(shuffled.keys, tree.keys)


@pytest.mark.parametrize("change", [
    {"lower": [0.0, 0.0]},
    {"upper": [2.0, 3.0, -4.0]},
    {"upper": [2.0, np.inf, 4.0]},
    {"periodic": (True, False)},
    {"max_depth": 21},
    {"max_depth": 2.5},
    {"levels": [[1]]},
    {"levels": [1.0]},
    {"levels": [4]},
    {"levels": [-1]},
    {"coords": [[0, 0]]},
    {"coords": [[2, 0, 0]]},
    {"coords": [[0, -1, 0]]},
])
def test_constructor_rejects_bad_input(change):
    args = {"lower": LOWER, "upper": UPPER, "levels": [1],
            "coords": [[1, 0, 1]], "periodic": PERIODIC, "max_depth": 3}
    args.update(change)
    with pytest.raises(ValueError):
        LinearOctree(args.pop("lower"), args.pop("upper"), args.pop("levels"),
                     args.pop("coords"), **args)


def test_arrays_are_read_only():
    tree = LinearOctree.uniform(LOWER, UPPER, 1, max_depth=2)
    for array in (tree.lower, tree.upper, tree.periodic, tree.levels,
                  tree.coords, tree.keys):
        with pytest.raises(ValueError):
            array[0] = 0


def test_geometry_follows_cell_definition():
    rng = np.random.default_rng(2)
    levels = rng.integers(0, 6, size=300)
    coords = rng.integers(0, 2 ** levels[:, np.newaxis], size=(300, 3))
    tree = LinearOctree(LOWER, UPPER, levels, coords, max_depth=6)
    cells = 2.0 ** tree.levels[:, np.newaxis]
    low = LOWER + (UPPER - LOWER) * tree.coords / cells
    high = LOWER + (UPPER - LOWER) * (tree.coords + 1) / cells
    np.testing.assert_allclose(tree.centers(), (low + high) / 2)
    np.testing.assert_allclose(tree.half_sizes(), (high - low) / 2)
    np.testing.assert_allclose(tree.volumes(), np.prod(high - low, axis=1))
    corners = tree.corners()
    assert corners.shape == (300, 8, 3)
    for j in range(8):
        upper_side = [(j >> axis) & 1 == 1 for axis in range(3)]
        np.testing.assert_allclose(corners[:, j],
                                   np.where(upper_side, high, low))


@pytest.mark.slow
def test_predicate_refinement_tiles_the_box():
    rng = np.random.default_rng(3)
    tree = _adaptive_tree(6)
    assert tree.levels.max() == 6 and tree.levels.min() < 3
    assert tree.check_tiling()
    assert tree.volumes().sum() == pytest.approx(BOX_VOLUME, rel=1e-12)
    # Points on leaf corners sit on faces, edges and the periodic seam.
    corners = tree.corners()[rng.integers(0, tree.n_leaves, 500),
                             rng.integers(0, 8, 500)]
    points = np.concatenate([rng.uniform(LOWER, UPPER, (2000, 3)), corners])
    counts, _ = _brute_force_containment(tree, points)
    np.testing.assert_array_equal(counts, 1)


def test_refine_parent_carries_leaves_across():
    rng = np.random.default_rng(4)
    tree = _adaptive_tree(4)
    mask = rng.random(tree.n_leaves) < 0.3
    refined, parent = tree.refine(mask)
    assert refined.check_tiling()
    assert refined.n_leaves == tree.n_leaves + 7 * mask.sum()
    assert parent.shape == (refined.n_leaves,) and parent.dtype == np.int64
    np.testing.assert_array_equal(np.bincount(parent), np.where(mask, 8, 1))
    np.testing.assert_array_equal(
        refined.levels, tree.levels[parent] + mask[parent])
    depth_gain = (refined.levels - tree.levels[parent])[:, np.newaxis]
    np.testing.assert_array_equal(refined.coords >> depth_gain,
                                  tree.coords[parent])
    np.testing.assert_allclose(
        np.bincount(parent, weights=refined.volumes()), tree.volumes())
    np.testing.assert_array_equal(
        tree.locate(refined.centers()), parent)
    # The children's keys are those the constructor computes from their coordinates.
    rebuilt = LinearOctree(LOWER, UPPER, refined.levels, refined.coords,
                           periodic=refined.periodic, max_depth=refined.max_depth)
    np.testing.assert_array_equal(rebuilt.keys, refined.keys)
    np.testing.assert_array_equal(rebuilt.coords, refined.coords)


def test_refine_rejects_max_depth_and_bad_mask():
    tree = LinearOctree.uniform(LOWER, UPPER, 1, max_depth=1)
    with pytest.raises(ValueError):
        tree.refine(np.ones(8, dtype=bool))
    with pytest.raises(ValueError):
        tree.refine(np.ones(7, dtype=bool))
    with pytest.raises(ValueError):
        tree.refine(np.ones(8, dtype=int))


def test_check_tiling_detects_gaps_and_overlaps():
    tree = _adaptive_tree(3)
    levels, coords = tree.levels, tree.coords

    def rebuilt(levels, coords):
        return LinearOctree(LOWER, UPPER, levels, coords, periodic=PERIODIC,
                            max_depth=tree.max_depth)

    assert rebuilt(levels, coords).check_tiling()
    assert not rebuilt(levels[1:], coords[1:]).check_tiling()
    assert not rebuilt(np.r_[levels, levels[:1]],
                       np.r_[coords, coords[:1]]).check_tiling()
    assert not rebuilt(np.r_[levels, [0]],
                       np.r_[coords, [[0, 0, 0]]]).check_tiling()
    assert not rebuilt([], np.empty((0, 3), dtype=int)).check_tiling()


def test_locate_agrees_with_brute_force():
    rng = np.random.default_rng(5)
    tree = _adaptive_tree(5, max_depth=6)
    size = UPPER - LOWER
    inside = rng.uniform(LOWER, UPPER, (1500, 3))
    beyond = rng.uniform(LOWER - 0.5 * size, UPPER + 0.5 * size, (600, 3))
    # Grid lines at level 6 are faces of the finest cells.
    grid = LOWER + size * rng.integers(0, 65, (600, 3)) / 64
    on_faces = np.where(rng.random((600, 3)) < 0.5, grid, inside[:600])
    box_faces = inside[:300].copy()
    face_axis = rng.integers(0, 3, 300)
    box_faces[np.arange(300), face_axis] = np.where(
        rng.random(300) < 0.5, LOWER[face_axis], UPPER[face_axis])
    seam = inside[:200].copy()
    seam[:, 2] = rng.choice([LOWER[2], UPPER[2], UPPER[2] + size[2],
                             LOWER[2] - 3 * size[2]], 200)
    invalid = inside[:60].copy()
    invalid[np.arange(60), np.arange(60) % 3] = np.where(
        np.arange(60) < 30, np.nan, np.inf)
    points = np.concatenate([inside, beyond, on_faces, box_faces, seam,
                             invalid])
    counts, expected = _brute_force_containment(tree, points)
    assert counts.max() == 1
    located = tree.locate(points)
    np.testing.assert_array_equal(located, expected)
    assert np.all(located[-60:] == -1)
    assert np.count_nonzero(located == -1) > 300
    # The upper z face is the lower one on the periodic axis.
    on_upper = seam[:, 2] == UPPER[2]
    np.testing.assert_array_equal(
        tree.locate(seam[on_upper]),
        tree.locate(np.c_[seam[on_upper, :2], np.full(on_upper.sum(),
                                                      LOWER[2])]))


def test_march_stops_at_the_first_sample_that_locate_finds_in_a_labelled_leaf():
    rng = np.random.default_rng(11)
    tree = _adaptive_tree(5, max_depth=6)
    # About a third of the leaves labelled, so that rays cross several unlabelled ones.
    label = np.where(rng.random(tree.n_leaves) < 0.3, rng.integers(0, 5, tree.n_leaves), -1)
    size = UPPER - LOWER
    starts = rng.uniform(LOWER - 0.1 * size, UPPER + 0.1 * size, (3000, 3))
    steps = rng.normal(size=(3000, 3)) * size / 64
    count = 12
    found, hit = tree.march(starts, steps, label, count)
    # The numpy formulation: every sample located, the first labelled one taken.
    samples = starts[:, None, :] + np.arange(1, count + 1)[None, :, None] * steps[:, None, :]
    leaf = tree.locate(samples.reshape(-1, 3)).reshape(len(starts), count)
    labels = np.where(leaf >= 0, label[np.maximum(leaf, 0)], -1)
    met = labels >= 0
    first = np.argmax(met, axis=1)
    rows = np.arange(len(starts))
    np.testing.assert_array_equal(found, np.where(met.any(axis=1), first, -1))
    np.testing.assert_array_equal(hit, np.where(met.any(axis=1), labels[rows, first], -1))
    # Both outcomes occur, and some rays meet their first labelled leaf after a few samples.
    assert (found == -1).any() and (found > 2).any()


def test_locate_rejects_bad_shape():
    tree = LinearOctree.uniform(LOWER, UPPER, 1, max_depth=2)
    with pytest.raises(ValueError):
        tree.locate([0.0, 0.0, 0.0])


def _brute_force_faces(tree):
    """Shared face area of every leaf pair, by testing all pairs."""
    n_cells = 2 ** tree.max_depth
    extent = 2 ** (tree.max_depth - tree.levels.astype(int))
    low = tree.coords * extent[:, np.newaxis]
    high = low + extent[:, np.newaxis]
    cell = (tree.upper - tree.lower) / n_cells
    area = np.zeros((tree.n_leaves, tree.n_leaves))
    axis_of = np.full((tree.n_leaves, tree.n_leaves), -1)
    for axis in range(3):
        top = high[:, axis] % n_cells if tree.periodic[axis] else high[:, axis]
        # Patches where leaf i's upper face meets leaf j's lower face.
        touches = top[:, np.newaxis] == low[np.newaxis, :, axis]
        patch = np.ones_like(area)
        for other in {0, 1, 2} - {axis}:
            overlap = (np.minimum(high[:, None, other], high[None, :, other])
                       - np.maximum(low[:, None, other], low[None, :, other]))
            patch *= np.clip(overlap, 0, None) * cell[other]
        directed = np.where(touches, patch, 0.0)
        area += directed + directed.T
        axis_of[(directed + directed.T) > 0] = axis
    np.fill_diagonal(area, 0.0)
    pairs = np.argwhere(np.triu(area) > 0)
    return pairs, axis_of[tuple(pairs.T)], area[tuple(pairs.T)]


def test_face_adjacency_agrees_with_brute_force():
    rng = np.random.default_rng(6)
    tree = LinearOctree.uniform(LOWER, UPPER, 1, periodic=PERIODIC,
                                max_depth=5)
    # Unsplit level-1 leaves keep z-pairs that touch on both sides.
    tree, _ = tree.refine(tree.coords[:, 0] == 1)
    while tree.n_leaves < 250:
        tree, _ = tree.refine((rng.random(tree.n_leaves) < 0.15)
                              & (tree.levels < tree.max_depth)
                              & (tree.levels > 1))
    assert 250 <= tree.n_leaves <= 600
    pairs, axis, contact_area = tree.face_adjacency()
    assert pairs.dtype == np.int64 and axis.dtype == np.int8
    assert np.all(pairs[:, 0] < pairs[:, 1])
    assert len(np.unique(pairs, axis=0)) == len(pairs)
    expected_pairs, expected_axis, expected_area = _brute_force_faces(tree)
    np.testing.assert_array_equal(pairs, expected_pairs)
    np.testing.assert_array_equal(axis, expected_axis)
    np.testing.assert_allclose(contact_area, expected_area)
    crossing = (tree.coords[pairs[:, 0], 2] == 0) & (tree.coords[
        pairs[:, 1], 2] == 2 ** tree.levels[pairs[:, 1]] - 1)
    assert np.any(crossing & (axis == 2))


def test_face_adjacency_wraps_only_periodic_axes():
    tree = LinearOctree.uniform(LOWER, UPPER, 2, periodic=PERIODIC,
                                max_depth=3)
    pairs, axis, contact_area = tree.face_adjacency()
    np.testing.assert_array_equal(np.bincount(axis), [48, 48, 64])
    ends = tree.coords[pairs]
    for a in range(3):
        gap = np.abs(ends[axis == a, 0, a] - ends[axis == a, 1, a])
        assert np.any(gap == 3) == (a == 2)
    face = (UPPER - LOWER) / 4
    np.testing.assert_allclose(
        contact_area, np.prod(face) / face[axis])


def test_face_adjacency_on_one_and_two_cell_periodic_axes():
    single = LinearOctree.uniform(LOWER, UPPER, 0, periodic=(True,) * 3,
                                  max_depth=2)
    pairs, axis, contact_area = single.face_adjacency()
    assert pairs.shape == (0, 2) and axis.shape == (0,)
    assert contact_area.dtype == float
    halves = LinearOctree.uniform(LOWER, UPPER, 1, periodic=(True,) * 3,
                                  max_depth=2)
    pairs, axis, contact_area = halves.face_adjacency()
    assert len(pairs) == 12
    face = (UPPER - LOWER) / 2
    # Halves of a periodic axis touch across the middle and the seam.
    np.testing.assert_allclose(contact_area, 2 * np.prod(face) / face[axis])


def test_arrays_round_trip_bit_exact():
    rng = np.random.default_rng(7)
    lower = np.array([-np.pi, -1.0 / 3.0, 0.1])
    upper = lower + rng.uniform(0.5, 2.0, 3)
    tree = LinearOctree.uniform(lower, upper, 1, periodic=(False, True, True),
                                max_depth=9)
    for _ in range(4):
        tree, _ = tree.refine(rng.random(tree.n_leaves) < 0.3)
    stored = {}
    for name, array in tree.to_arrays().items():
        buffer = io.BytesIO()
        np.save(buffer, array, allow_pickle=False)
        buffer.seek(0)
        stored[name] = np.load(buffer, allow_pickle=False)
    restored = LinearOctree.from_arrays(stored)
    for name in ("lower", "upper", "periodic", "levels", "coords", "keys"):
        original, copy = getattr(tree, name), getattr(restored, name)
        assert original.dtype == copy.dtype
        np.testing.assert_array_equal(original, copy)
    assert restored.max_depth == tree.max_depth
    assert restored.lower.tobytes() == tree.lower.tobytes()
    del stored["coords"]
    with pytest.raises(ValueError):
        LinearOctree.from_arrays(stored)


@pytest.mark.parametrize("lower, upper", [(LOWER, UPPER), ([-17.3, 0.1, -np.pi], [23.9, 31.7, np.pi])],
                         ids=["dyadic", "workspace-like"])
def test_centers_kernel_is_the_numpy_formulation_to_the_last_bit(lower, upper):
    # More leaves than one chunk, so the kernel runs on threads too.
    tree = LinearOctree.uniform(lower, upper, 1, periodic=PERIODIC, max_depth=8)
    rng = np.random.default_rng(5)
    for _ in range(6):
        tree, _ = tree.refine((rng.random(tree.n_leaves) < 0.5) & (tree.levels < 8))
    assert tree.n_leaves > 2**15

    def numpy_centers(index):
        exponents = -tree.levels[index].astype(np.int64)[:, np.newaxis]
        unit = np.ldexp(tree.coords[index] + 0.5, exponents)
        return tree.lower + (tree.upper - tree.lower) * unit

    some = rng.integers(0, tree.n_leaves, 5000)
    for index in (slice(None), slice(3, None, 7), some, -1 - some, some.astype(np.int32),
                  tree.levels > 5, np.zeros(0, np.int64)):
        np.testing.assert_array_equal(tree.centers(index), numpy_centers(index))
    with pytest.raises(IndexError):
        tree.centers(np.array([tree.n_leaves]))
