import numpy as np
import pytest
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from octree_store import _kernels
from octree_store.growth import grow_labels
from octree_store.labels import (
    component_sizes, first_of, label_components, sorted_unique, union_find_components)
from octree_store.octree import LinearOctree


def _scipy_labels(n_nodes, pairs):
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])),
                       shape=(n_nodes, n_nodes))
    return connected_components(graph, directed=False)[1]


def _assert_same_partition(labels, expected):
    """Equal up to renaming, both given as one label per node."""
    assert labels.shape == expected.shape
    n_joint = len(np.unique(np.stack([labels, expected]), axis=1).T)
    assert len(np.unique(labels)) == len(np.unique(expected)) == n_joint


def _assert_numbered_by_first_appearance(labels):
    inside = labels[labels >= 0]
    values, first = np.unique(inside, return_index=True)
    np.testing.assert_array_equal(values, np.arange(len(values)))
    assert np.all(np.diff(first) > 0)


def _random_graph(rng, n_nodes, n_edges):
    return rng.integers(0, n_nodes, size=(n_edges, 2))


@pytest.mark.parametrize("n_nodes, n_edges", [
    (1, 0), (1, 3), (50, 20), (1000, 600), (1000, 1500), (5000, 20000)])
def test_union_find_agrees_with_scipy(n_nodes, n_edges):
    rng = np.random.default_rng(n_nodes + n_edges)
    pairs = _random_graph(rng, n_nodes, n_edges)
    labels = union_find_components(n_nodes, pairs)
    assert labels.dtype == np.int64
    _assert_same_partition(labels, _scipy_labels(n_nodes, pairs))
    _assert_numbered_by_first_appearance(labels)


def test_union_find_joins_a_long_shuffled_path():
    rng = np.random.default_rng(8)
    order = rng.permutation(20000)
    pairs = np.stack([order[:-1], order[1:]], axis=1)
    np.testing.assert_array_equal(
        union_find_components(20000, pairs[rng.permutation(len(pairs))]), 0)
    descending = np.stack([np.arange(19999, 0, -1),
                           np.arange(19998, -1, -1)], axis=1)
    np.testing.assert_array_equal(union_find_components(20000, descending), 0)


def test_union_find_without_edges():
    assert union_find_components(0, []).shape == (0,)
    np.testing.assert_array_equal(union_find_components(4, []), np.arange(4))


@pytest.mark.parametrize("n_nodes, pairs", [
    (-1, []), (2.0, []), (3, [[0, 1, 2]]), (3, [[0, 3]]), (3, [[-1, 0]]),
    (3, [[0.0, 1.0]])])
def test_union_find_rejects_bad_graphs(n_nodes, pairs):
    with pytest.raises(ValueError):
        union_find_components(n_nodes, pairs)


@pytest.mark.parametrize("value_columns", [None, 0, 2])
def test_label_components_keeps_edges_inside_mask_with_equal_values(
        value_columns):
    rng = np.random.default_rng(9)
    n_nodes = 3000
    pairs = _random_graph(rng, n_nodes, 4000)
    mask = rng.random(n_nodes) < 0.7
    values = None
    if value_columns is not None:
        shape = (n_nodes,) if value_columns == 0 else (n_nodes, value_columns)
        values = rng.integers(0, 2, size=shape)
    labels = label_components(n_nodes, pairs, mask=mask, values=values)

    kept = [(a, b) for a, b in pairs if mask[a] and mask[b]
            and (values is None or np.array_equal(values[a], values[b]))]
    kept = np.array(kept).reshape(-1, 2)
    selected = np.flatnonzero(mask)
    renamed = np.full(n_nodes, -1)
    renamed[selected] = np.arange(len(selected))
    expected = _scipy_labels(len(selected), renamed[kept])
    np.testing.assert_array_equal(labels[~mask], -1)
    _assert_same_partition(labels[mask], expected)
    _assert_numbered_by_first_appearance(labels)


def test_label_components_rejects_bad_mask_and_values():
    pairs = [[0, 1]]
    with pytest.raises(ValueError):
        label_components(3, pairs, mask=[1, 0, 1])
    with pytest.raises(ValueError):
        label_components(3, pairs, mask=np.ones(2, dtype=bool))
    with pytest.raises(ValueError):
        label_components(3, pairs, values=np.zeros(2))
    with pytest.raises(ValueError):
        label_components(3, pairs, values=np.zeros((3, 1, 1)))
    with pytest.raises(ValueError, match="integers"):
        label_components(3, pairs, values=np.array([0.5, 0.25, 0.5]))


def test_component_sizes_sum_weights_per_label():
    rng = np.random.default_rng(10)
    labels = rng.integers(-1, 6, size=200)
    labels[labels == 3] = 4
    weights = rng.random(200)
    expected_counts, expected_weights = [0] * 6, [0.0] * 6
    for label, weight in zip(labels, weights):
        if label >= 0:
            expected_counts[label] += 1
            expected_weights[label] += weight
    np.testing.assert_array_equal(component_sizes(labels), expected_counts)
    np.testing.assert_allclose(component_sizes(labels, weights),
                               expected_weights)
    assert component_sizes(np.full(3, -1)).shape == (0,)
    with pytest.raises(ValueError):
        component_sizes(labels, weights[:-1])
    with pytest.raises(ValueError):
        component_sizes(labels.astype(float))


def _indicator(depth):
    """Dense test region on the finest grid, periodic along axis 2.

    A ball centred on the periodic seam, which the unwrapped grid sees as two
    blobs; a box split in two by a one-cell wall; and a tube running round
    the whole period.
    """
    n = 2 ** depth
    index = np.indices((n, n, n))
    unit = (index + 0.5) / n
    dz = np.abs(unit[2])
    dz = np.minimum(dz, 1.0 - dz)
    ball = (unit[0] - 0.3) ** 2 + (unit[1] - 0.5) ** 2 + dz ** 2 < 0.2 ** 2
    walled = ((index[0] >= 18) & (index[0] <= 29) & (index[0] != 23)
              & (index[1] >= 4) & (index[1] <= 27)
              & (index[2] >= 10) & (index[2] <= 21))
    tube = ((index[0] >= 2) & (index[0] <= 4)
            & (index[1] >= 28) & (index[1] <= 30))
    return ball | walled | tube


def _periodic_grid_labels(indicator):
    """ndimage labels, 0 outside, merged across the seam of axis 2."""
    labels, n_labels = ndimage.label(indicator)
    bottom, top = labels[:, :, 0].ravel(), labels[:, :, -1].ravel()
    across = (bottom > 0) & (top > 0)
    seam_pairs = np.stack([bottom[across], top[across]], axis=1)
    merged = _scipy_labels(n_labels + 1, seam_pairs)
    return np.where(labels > 0, merged[labels] + 1, 0)


def _inside_counts(indicator, tree):
    """Number of inside finest cells within each leaf."""
    counts = np.zeros(tree.n_leaves, dtype=np.int64)
    for level in range(tree.max_depth + 1):
        n, block = 2 ** level, 2 ** (tree.max_depth - level)
        per_cell = indicator.reshape(n, block, n, block, n, block).sum(
            axis=(1, 3, 5))
        at_level = tree.levels == level
        counts[at_level] = per_cell[tuple(tree.coords[at_level].T)]
    return counts


def _adaptive_tree_of(indicator, lower, upper, depth):
    """Tree refined wherever a leaf holds both inside and outside cells, and
    which of its leaves are inside."""
    tree = LinearOctree.uniform(lower, upper, 0, periodic=(False, False, True),
                                max_depth=depth)
    while True:
        counts = _inside_counts(indicator, tree)
        capacity = 8 ** (depth - tree.levels.astype(np.int64))
        mixed = (counts > 0) & (counts < capacity)
        if not mixed.any():
            return tree, counts == capacity
        tree, _ = tree.refine(mixed)


def test_octree_components_match_dense_grid_labelling():
    rng = np.random.default_rng(11)
    depth = 5
    lower, upper = np.array([-1.0, -1.0, -np.pi]), np.array([1.0, 1.0, np.pi])
    indicator = _indicator(depth)
    expected = _periodic_grid_labels(indicator)
    assert ndimage.label(indicator)[1] == 5
    assert len(np.unique(expected[expected > 0])) == 4

    tree, inside = _adaptive_tree_of(indicator, lower, upper, depth)
    assert tree.check_tiling() and tree.n_leaves < 8 ** depth / 2
    pairs, _, _ = tree.face_adjacency()
    labels = label_components(tree.n_leaves, pairs, mask=inside)
    assert labels.max() + 1 == 4

    # Every finest cell centre, plus random points inside random cells.
    n = 2 ** depth
    centres = np.indices((n, n, n)).reshape(3, -1).T
    random_cells = rng.integers(0, n, size=(5000, 3))
    cells = np.concatenate([centres, random_cells])
    offsets = np.concatenate([np.full((len(centres), 3), 0.5),
                              rng.uniform(0.01, 0.99, (5000, 3))])
    points = lower + (upper - lower) * (cells + offsets) / n
    found = labels[tree.locate(points)]
    oracle = expected[tuple(cells.T)]
    np.testing.assert_array_equal(found == -1, oracle == 0)
    _assert_same_partition(found[oracle > 0], oracle[oracle > 0])

    cell_counts = np.bincount(expected.ravel())[1:]
    cell_volume = np.prod(upper - lower) / n ** 3
    np.testing.assert_allclose(
        np.sort(component_sizes(labels, tree.volumes())),
        np.sort(cell_counts[cell_counts > 0]) * cell_volume)


def test_neighbour_lists_hold_both_ends_of_every_edge():
    rng = np.random.default_rng(21)
    pairs = rng.integers(0, 300, (2000, 2))
    start, neighbour = _kernels.neighbour_lists(300, pairs)
    assert neighbour.dtype == np.int32 and start[-1] == 2 * len(pairs)
    for node in rng.choice(300, 40, replace=False):
        expected = np.sort(np.concatenate([pairs[pairs[:, 0] == node, 1], pairs[pairs[:, 1] == node, 0]]))
        np.testing.assert_array_equal(np.sort(neighbour[start[node]:start[node + 1]]), expected)


def test_grow_labels_against_a_breadth_first_oracle():
    # The oracle grows one round at a time in plain Python: every unlabelled
    # neighbour of a node labelled in the last round that accepts the label
    # takes the smallest label offered to it.
    rng = np.random.default_rng(22)
    n = 400
    pairs = rng.integers(0, n, (900, 2))
    seeds = np.full(n, -1)
    seeds[rng.choice(n, 6, replace=False)] = np.arange(6)
    allowed = rng.random((n, 6)) < 0.7

    def accepts(nodes, labels):
        return allowed[nodes, labels]

    expected = seeds.copy()
    frontier = set(np.flatnonzero(seeds >= 0).tolist())
    while frontier:
        offers = {}
        for a, b in pairs.tolist():
            for source, node in ((a, b), (b, a)):
                if source in frontier and expected[node] < 0 and allowed[node, expected[source]]:
                    offers[node] = min(offers.get(node, 99), expected[source])
        for node, label in offers.items():
            expected[node] = label
        frontier = set(offers)
    np.testing.assert_array_equal(grow_labels(pairs, seeds, accepts), expected)
    assert (expected >= 0).sum() > 50


@pytest.mark.parametrize("dtype", [np.int32, np.int64, np.float64])
def test_sorted_unique_is_numpys_unique(dtype):
    rng = np.random.default_rng(23)
    for values in (rng.integers(-5, 1000, 5000).astype(dtype), np.zeros(0, dtype), np.array([7], dtype)):
        expected = np.unique(values)
        found = sorted_unique(values)
        assert found.dtype == expected.dtype
        np.testing.assert_array_equal(found, expected)


def test_take_smallest_offers_is_the_minimum_at_formulation():
    rng = np.random.default_rng(23)
    n = 5000
    labels = np.where(rng.random(n) < 0.3, rng.integers(0, 50, n), -1)
    open_nodes = np.flatnonzero(labels < 0)
    nodes = rng.choice(open_nodes, 20000).astype(np.int32)
    offered = rng.integers(0, 50, len(nodes))
    best = np.full(n, np.iinfo(np.int64).max)
    np.minimum.at(best, nodes, offered)
    expected = labels.copy()
    expected[sorted_unique(nodes)] = best[sorted_unique(nodes)]
    taken = _kernels.take_smallest_offers(nodes, offered, labels)
    np.testing.assert_array_equal(labels, expected)
    np.testing.assert_array_equal(np.sort(taken), sorted_unique(nodes))
    assert taken.dtype == np.int32


@pytest.mark.parametrize("n", [0, 1, 300000])
def test_first_of_is_the_numpy_scatter(n):
    rng = np.random.default_rng(24)
    labels = np.where(rng.random(n) < 0.2, -1, rng.integers(0, max(n // 50, 1), n))
    # Values constant on a label, as the build's are, and values that are not: the last node's wins.
    for values in (labels * 7 - 3, rng.integers(-5, 5, n)):
        valid = labels >= 0
        expected = np.zeros(int(labels.max()) + 1 if valid.any() else 0, dtype=values.dtype)
        expected[labels[valid]] = values[valid]
        np.testing.assert_array_equal(first_of(labels, values), expected)
    assert first_of(np.full(4, -1), np.arange(4)).shape == (0,)


def test_spread_through_is_the_sparse_step_formulation():
    # The formulation it replaced: sets as float columns, a sparse step matrix of
    # the edges into the gap, each round the union of the neighbours' columns.
    rng = np.random.default_rng(25)
    n, steps = 3000, 5
    pairs = rng.integers(0, n, (7000, 2))
    gap = rng.random(n) < 0.6
    seeds = np.where(gap, -1, rng.integers(-1, 3, n))
    into_gap = gap[pairs[:, 0]] | gap[pairs[:, 1]]
    step = coo_matrix((np.ones(2 * into_gap.sum()), (np.concatenate([pairs[into_gap, 0], pairs[into_gap, 1]]),
                                                     np.concatenate([pairs[into_gap, 1], pairs[into_gap, 0]]))),
                      shape=(n, n)).tocsr()
    expected = (seeds[:, None] == np.arange(3)[None, :]).astype(float)
    for _ in range(steps):
        expected = np.maximum(expected, (step @ expected > 0) * gap[:, None])
    start, neighbour = _kernels.neighbour_lists(n, np.ascontiguousarray(pairs[into_gap]))
    reach = _kernels.spread_through(start, neighbour, np.flatnonzero(gap), seeds[:, None] == np.arange(3)[None, :],
                                    steps)
    np.testing.assert_array_equal(reach, expected > 0)
    assert 0 < (reach.sum(axis=1) >= 2).sum() < gap.sum()


def test_number_roots_is_the_cumsum_formulation():
    rng = np.random.default_rng(26)
    n = 20000
    pairs = rng.integers(0, n, (15000, 2))
    mask = rng.random(n) < 0.7
    roots = _kernels.component_roots(n, pairs, mask, np.zeros((n, 0), np.int64))
    is_root = (roots == np.arange(n)) & mask
    expected = np.where(mask, (np.cumsum(is_root) - 1)[roots], -1)
    np.testing.assert_array_equal(_kernels.number_roots(roots, mask), expected)
