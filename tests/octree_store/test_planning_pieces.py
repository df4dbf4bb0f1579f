"""The planner piece by piece: search, smoothing, discretisation and the singular crossing, each against an oracle.

Small synthetic graphs for the compiled A* (scipy's Dijkstra is the
oracle), and the depth-5 analyses of the seed and of the second geometry
(tests/other_geometries.py) for the pieces that read a planning graph:
brute-force sampling for the segment checks, a reference greedy for the
shortcuts, the metric for the discretisation, and the velocity model
``A t = 0`` for the crossing along the kernel of A.  All in the fast loop.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from kinematics import det_a, inverse_kinematics, jacobian_matrices, normalized_det_a, sample_poses, within_limits
from other_geometries import RRR_EXAMPLE, RRR_LIMITED
from octree_store import build_analysis
from octree_store.planning import _kernels, plan, planning_graph
from octree_store.planning.crossing import _crossing, singular_crossing
from octree_store.planning.graph import AllowedSet
from octree_store.planning.metric import metric, unwrap
from octree_store.planning.search import corridor_route, crossing_route, entries, route
from octree_store.planning import smoothing
from octree_store.planning.smoothing import (_SHORTCUT_REFINE, Checker, chord_lengths, chord_pieces, discretise,
                                             refine_near_singular, shortcut)
from octree_store.planning.verify import SINGULAR

PERIOD = 2 * np.pi
LENGTH = 0.7


@pytest.fixture(scope="module", params=["seed", "second"])
def graph(request):
    """The planning graph of the seed's and of the second geometry's depth-5 analysis."""
    return planning_graph(request.getfixturevalue(f"{request.param}_analysis_depth5"))


# ---- the compiled A* on synthetic graphs

def _random_graph(rng, n=80, neighbours=4):
    """Random centres and a symmetric graph joining each to its nearest ones, weights at least the metric."""
    centres = rng.uniform([-3.0, -3.0, -np.pi], [3.0, 3.0, np.pi], (n, 3))
    distance = metric(centres[:, None], centres[None], LENGTH, PERIOD)
    nearest = np.argsort(distance, axis=1)[:, 1:neighbours + 1]
    rows = np.repeat(np.arange(n), neighbours)
    cols = nearest.ravel()
    pairs = np.unique(np.sort(np.stack([rows, cols], axis=1), axis=1), axis=0)
    # Longer than the straight metric: the heuristic stays a lower bound.
    weight = distance[pairs[:, 0], pairs[:, 1]] * rng.uniform(1.0, 1.5, len(pairs))
    matrix = csr_matrix((np.concatenate([weight, weight]), (np.concatenate([pairs[:, 0], pairs[:, 1]]),
                                                            np.concatenate([pairs[:, 1], pairs[:, 0]]))), shape=(n, n))
    return centres, matrix


def _no_bridges(n):
    return np.zeros(n + 1, np.int64), np.zeros(0, np.int64), np.zeros(0), np.zeros(0, bool)


def _cost(matrix, path):
    return float(sum(matrix[u, v] for u, v in zip(path[:-1], path[1:])))


@pytest.mark.parametrize("seed", range(6))
def test_shortest_path_costs_what_dijkstra_says(seed):
    rng = np.random.default_rng(seed)
    centres, matrix = _random_graph(rng)
    n = len(centres)
    layer = np.ones(n, np.int8)
    for source, target in rng.integers(0, n, (10, 2)):
        path, bridge = _kernels.shortest_path(matrix.indptr, matrix.indices, matrix.data, layer, centres, LENGTH,
                                              PERIOD, source, target, *_no_bridges(n))
        expected = dijkstra(matrix, indices=int(source))[target]
        assert bridge == -1
        if not np.isfinite(expected):
            assert len(path) == 0
            continue
        assert path[0] == source and path[-1] == target
        assert all(matrix[u, v] > 0 for u, v in zip(path[:-1], path[1:]))
        assert _cost(matrix, path) == pytest.approx(expected, rel=1e-12)


def test_shortest_path_keeps_out_of_layer_zero_and_finds_no_path_across_it():
    rng = np.random.default_rng(11)
    centres, matrix = _random_graph(rng)
    n = len(centres)
    layer = (rng.random(n) < 0.7).astype(np.int8)
    nodes = np.nonzero(layer)[0]
    sub = matrix[nodes][:, nodes]
    distance = dijkstra(sub, indices=0)
    for k in range(1, len(nodes)):
        path, _ = _kernels.shortest_path(matrix.indptr, matrix.indices, matrix.data, layer, centres, LENGTH, PERIOD,
                                         nodes[0], nodes[k], *_no_bridges(n))
        if np.isfinite(distance[k]):
            assert layer[path].all()
            assert _cost(matrix, path) == pytest.approx(distance[k], rel=1e-12)
        else:
            assert len(path) == 0


@pytest.mark.parametrize("seed", range(4))
def test_a_path_across_layers_takes_one_bridge_and_costs_what_dijkstra_says(seed):
    rng = np.random.default_rng(100 + seed)
    centres, matrix = _random_graph(rng, n=90)
    n = len(centres)
    layer = np.where(centres[:, 0] < 0, 1, 2).astype(np.int8)
    ones, twos = np.nonzero(layer == 1)[0], np.nonzero(layer == 2)[0]
    start, to = rng.choice(ones, 12), rng.choice(twos, 12)
    bridge_weight = metric(centres[start], centres[to], LENGTH, PERIOD) * rng.uniform(1.0, 2.0, 12)
    order = np.argsort(start, kind="stable")
    pointer = np.searchsorted(start[order], np.arange(n + 1))
    # The oracle: the edges within each layer both ways, the bridges one way.
    coo = matrix.tocoo()
    same = layer[coo.row] == layer[coo.col]
    directed = csr_matrix((np.concatenate([coo.data[same], bridge_weight]),
                           (np.concatenate([coo.row[same], start]), np.concatenate([coo.col[same], to]))),
                          shape=(n, n))
    off = np.zeros(12, bool)
    for source, target in zip(rng.choice(ones, 6), rng.choice(twos, 6)):
        expected = dijkstra(directed, directed=True, indices=int(source))[target]
        path, bridge = _kernels.shortest_path(matrix.indptr, matrix.indices, matrix.data, layer, centres, LENGTH,
                                              PERIOD, source, target, pointer, to[order], bridge_weight[order],
                                              off[order])
        if not np.isfinite(expected):
            assert len(path) == 0 and bridge == -1
            continue
        crossings = np.nonzero(np.diff(layer[path]) != 0)[0]
        assert len(crossings) == 1
        k = int(order[bridge])
        assert (path[crossings[0]], path[crossings[0] + 1]) == (start[k], to[k])
        cost = _cost(matrix, path[:crossings[0] + 1]) + bridge_weight[k] + _cost(matrix, path[crossings[0] + 1:])
        assert cost == pytest.approx(expected, rel=1e-12)
        # With that bridge off, the next best route (Dijkstra without it).
        without = off.copy()
        without[k] = True
        keep = np.ones(directed.nnz, bool)
        pruned = directed.tocoo()
        keep &= ~((pruned.row == start[k]) & (pruned.col == to[k]) & np.isclose(pruned.data, bridge_weight[k]))
        pruned = csr_matrix((pruned.data[keep], (pruned.row[keep], pruned.col[keep])), shape=(n, n))
        again, _ = _kernels.shortest_path(matrix.indptr, matrix.indices, matrix.data, layer, centres, LENGTH, PERIOD,
                                          source, target, pointer, to[order], bridge_weight[order], without[order])
        second = dijkstra(pruned, directed=True, indices=int(source))[target]
        if np.isfinite(second):
            steps = np.nonzero(np.diff(layer[again]) != 0)[0][0]
            # No cheaper than the first; which bridge, only Dijkstra's cost says.
            assert second >= expected - 1e-12
            assert (_cost(matrix, again[:steps + 1]) + _cost(matrix, again[steps + 1:])) <= second + 1e-9
        else:
            assert len(again) == 0


# ---- the search on a planning graph

def _pairs_in_one_piece(graph, allowed, rng, count):
    """Leaf pairs of an allowed set that one connected piece of its coarse graph holds."""
    piece, _ = graph.pieces(allowed)
    leaves = np.nonzero(graph.mask(allowed))[0]
    pairs = []
    while len(pairs) < count:
        a, b = rng.choice(leaves, 2)
        if piece[graph.coarse.node[a]] == piece[graph.coarse.node[b]] >= 0:
            pairs.append((int(a), int(b)))
    return pairs


def test_route_stays_in_the_allowed_set_and_costs_dijkstra_within_its_corridor(graph):
    rng = np.random.default_rng(3)
    allowed = AllowedSet(0)
    mask = graph.mask(allowed)
    leaves = np.nonzero(mask)[0]
    matrix = graph.leaf_matrix()
    flat = matrix[leaves][:, leaves]
    for source, target in _pairs_in_one_piece(graph, allowed, rng, 12):
        path = route(graph, allowed, source, target)
        assert path[0] == source and path[-1] == target
        assert mask[path].all()
        assert all(matrix[u, v] > 0 for u, v in zip(path[:-1], path[1:]))
        cost = _cost(matrix, path)
        # The corridor's leaves: Dijkstra over them alone gives the same cost.
        corridor = np.unique(graph.coarse.node[path])
        within = np.sort(np.concatenate([graph.coarse.leaves[graph.coarse.start[c]:graph.coarse.start[c + 1]]
                                         for c in corridor]))
        s, t = np.searchsorted(within, [source, target])
        assert cost == pytest.approx(dijkstra(matrix[within][:, within], indices=int(s))[t], rel=1e-9)
        # Never shorter than the flat search over every allowed leaf.
        s, t = np.searchsorted(leaves, [source, target])
        assert cost >= dijkstra(flat, indices=int(s))[t] * (1 - 1e-12)


def test_route_refuses_a_leaf_outside_the_allowed_set(graph):
    allowed = AllowedSet(0)
    inside = int(np.nonzero(graph.mask(allowed))[0][0])
    outside = int(np.nonzero(~np.asarray(graph.mask(allowed)) & (graph.coarse.node < 0))[0][0])
    assert route(graph, allowed, inside, outside) is None
    assert corridor_route(graph, [graph.coarse.node[inside]], inside, inside) == [inside]


def test_crossing_route_takes_the_cheapest_crossing_of_two_full_searches(graph):
    """The oracle: Dijkstra over each aspect's whole coarse graph, then the cheapest crossing by its total."""
    if graph.n_aspects < 2:
        pytest.skip("one aspect")
    key_a, key_b = AllowedSet(0), AllowedSet(1)
    crossable, near_a, near_b = graph.crossable(0, 1)
    assert len(crossable)
    # A crossable leaf is singular, its neighbours lie in the two aspects and touch it.
    assert graph.singular[crossable].all()
    assert (graph.aspect[near_a] == 0).all() and (graph.aspect[near_b] == 1).all()
    matrix = graph.leaf_matrix()
    assert np.all(matrix[crossable, near_a] > 0) and np.all(matrix[crossable, near_b] > 0)
    rng = np.random.default_rng(5)
    coarse = graph.coarse
    checked = 0
    for source, target in zip(rng.choice(np.nonzero(graph.mask(key_a))[0], 10),
                              rng.choice(np.nonzero(graph.mask(key_b))[0], 10)):
        distances = []
        for key, leaf in ((key_a, source), (key_b, target)):
            matrix, nodes, position = graph.coarse_subgraph(key)
            out = np.full(coarse.size, np.inf)
            out[nodes] = dijkstra(matrix, indices=int(position[coarse.node[leaf]]))
            distances.append(out)
        ca, cb = coarse.node[near_a], coarse.node[near_b]
        total = (distances[0][ca] + distances[1][cb]
                 + metric(coarse.centre[ca], graph.centres_of(crossable), graph.length, graph.period)
                 + metric(graph.centres_of(crossable), coarse.centre[cb], graph.length, graph.period))
        found = crossing_route(graph, key_a, key_b, source, target, np.zeros(len(crossable), bool))
        if not np.isfinite(total.min()):
            assert found is None
            continue
        k, corridor_a, corridor_b = found
        assert total[k] == pytest.approx(total.min(), rel=1e-9)
        assert corridor_a[0] == coarse.node[source] and corridor_a[-1] == ca[k]
        assert corridor_b[0] == cb[k] and corridor_b[-1] == coarse.node[target]
        # Ruling the cheapest crossings out gives the next cheapest.
        off = total <= total[k] * (1 + 1e-12)
        again = crossing_route(graph, key_a, key_b, source, target, off)
        rest = total[~off]
        if np.isfinite(rest).any():
            assert total[again[0]] == pytest.approx(rest.min(), rel=1e-9)
        checked += 1
    assert checked >= 5


# ---- segment checks, shortcuts, discretisation

def _brute_force_segments(graph, allowed, sign, a, b, pieces):
    """Every sample of every segment located and checked one by one in numpy (the checker's documented rule)."""
    mask = np.isin(graph.label, graph.labels_of(allowed))
    out = []
    for start, end, k in zip(a, b, pieces):
        count = int(np.ceil((np.abs(end - start) / graph.spacing).max()))
        count = min(k * max(-(-max(count, 1) // k), 1), 50_000)
        samples = start + (np.arange(count + 1) / count)[:, None] * (end - start)
        leaf = graph.tree.locate(samples)
        ok = True
        for point, v in zip(samples, leaf):
            if v < 0 or (not mask[v] and graph.region[v] >= 0):
                ok = False
            elif not mask[v]:
                joints = inverse_kinematics(graph.geometry, point[None])
                ok = bool(within_limits(graph.geometry, joints)[0]
                          and np.sign(normalized_det_a(graph.geometry, point[None])[0]) == sign)
            if not ok:
                break
        out.append(ok)
    return np.array(out)


def test_segment_checks_agree_with_sampling_one_point_at_a_time(graph):
    rng = np.random.default_rng(8)
    allowed = AllowedSet(0, limit_band=True)
    sign = int(graph.aspect_sign[0])
    leaves = np.nonzero(graph.mask(allowed))[0]
    a = graph.centres_of(rng.choice(leaves, 40))
    # Short and long segments, some leaving the allowed set.
    b = a + rng.normal(0.0, 1.0, (40, 3)) * np.array([1.0, 1.0, 0.3]) * rng.choice([0.05, 0.5, 3.0], (40, 1))
    pieces = rng.integers(1, 6, 40)
    got = Checker(graph, allowed, sign).segments(a, b, pieces)
    expected = _brute_force_segments(graph, allowed, sign, a, b, pieces)
    np.testing.assert_array_equal(got, expected)
    assert 0 < got.sum() < len(got)


class _DiscChecker:
    """A segment is valid when it keeps out of a disc in (x, y); counts the segments it was asked about."""

    def __init__(self, centre, radius):
        self.centre, self.radius, self.asked = np.asarray(centre), radius, 0

    def valid(self, a, b):
        d = b[:2] - a[:2]
        t = np.clip(np.dot(self.centre - a[:2], d) / max(np.dot(d, d), 1e-300), 0.0, 1.0)
        return bool(np.linalg.norm(a[:2] + t * d - self.centre) > self.radius)

    def segments(self, a, b, pieces=None):
        self.asked += len(b)
        return np.array([self.valid(p, q) for p, q in zip(np.atleast_2d(a), np.atleast_2d(b))])


def _reference_shortcut(vertices, checker):
    """The documented greedy, each candidate checked alone: the farthest valid rung, refined below the next."""
    n = len(vertices)
    keep, i = [0], 0
    while i < n - 1:
        ladder = sorted({n - 1, i + 1} | {i + 2 ** k for k in range(1, n) if i + 2 ** k < n - 1})
        valid = [c for c in ladder if checker.valid(vertices[i], vertices[c])]
        best = max(valid) if valid else i + 1
        above = [c for c in ladder if c > best]
        if above:
            inner = np.arange(best + 1, min(above))
            if len(inner) > _SHORTCUT_REFINE:
                inner = np.unique(np.linspace(best + 1, min(above) - 1, _SHORTCUT_REFINE).astype(np.int64))
            valid = [int(c) for c in inner if checker.valid(vertices[i], vertices[c])]
            best = max([best] + valid)
        keep.append(best)
        i = best
    return vertices[keep]


@pytest.mark.parametrize("seed", range(5))
def test_shortcut_is_the_documented_greedy(seed):
    rng = np.random.default_rng(seed)
    # A wiggly polyline around a disc it must not cut through.
    angle = np.linspace(0.2, 2 * np.pi - 0.2, 70)
    radius = 2.0 + 0.3 * rng.standard_normal(70)
    vertices = np.stack([radius * np.cos(angle), radius * np.sin(angle), 0.01 * np.arange(70)], axis=1)
    checker = _DiscChecker([0.0, 0.0], 1.2)
    got = shortcut(vertices, checker, 0.5, LENGTH)
    expected = _reference_shortcut(vertices, _DiscChecker([0.0, 0.0], 1.2))
    np.testing.assert_array_equal(got, expected)
    assert np.array_equal(got[0], vertices[0]) and np.array_equal(got[-1], vertices[-1])
    assert all(checker.valid(p, q) for p, q in zip(got[:-1], got[1:]))


@pytest.mark.parametrize("step", [0.05, 0.3, 2.0])
def test_discretise_keeps_every_vertex_and_no_step_exceeds_max_step(step):
    rng = np.random.default_rng(4)
    vertices = np.cumsum(rng.normal(0.0, 0.4, (25, 3)), axis=0)
    points = discretise(vertices, step, LENGTH)
    lengths = chord_lengths(points[:-1], points[1:], LENGTH)
    assert lengths.max() <= step * (1 + 1e-9)
    # Every vertex is a point, in order, and the pieces are the fewest the bound allows.
    chords = chord_lengths(vertices[:-1], vertices[1:], LENGTH)
    at = np.concatenate([[0], np.cumsum(chord_pieces(vertices[:-1], vertices[1:], step, LENGTH))])
    np.testing.assert_allclose(points[at], vertices, atol=1e-12)
    assert len(points) - 1 == int(np.ceil(chords / step * (1 - 1e-12)).clip(min=1).sum())
    # Between two vertices the points lie on the segment, evenly spaced.
    for k in range(len(vertices) - 1):
        piece = points[at[k]:at[k + 1] + 1]
        spacing = np.broadcast_to((vertices[k + 1] - vertices[k]) / (len(piece) - 1), (len(piece) - 1, 3))
        np.testing.assert_allclose(np.diff(piece, axis=0), spacing, atol=1e-12)


def _singular_distance(geometry, points, length, delta=1e-6):
    """|det| / |grad det| in the metric, by forward differences of another step than the planner's."""
    base = normalized_det_a(geometry, points)
    gradient = np.stack([(normalized_det_a(geometry, points + delta * np.eye(3)[k] / (length if k == 2 else 1.0))
                          - base) / delta for k in range(3)], axis=1)
    return np.abs(base) / np.linalg.norm(gradient, axis=1)


def test_refining_near_the_singular_surface_grades_the_steps(graph):
    """Near det A = 0 each step is at most a quarter of the distance to it (or at the floor), never over max_step."""
    crossable, near_a, near_b = graph.crossable(0, 1)
    assert len(crossable)
    step = graph.default_step
    floor = min(1e-3 * graph.length, step) / 16
    for k in range(0, len(crossable), max(len(crossable) // 6, 1)):
        chain = unwrap(graph.centres_of([near_a[k], crossable[k], near_b[k]]), graph.period)
        points = discretise(chain, step, graph.length)
        refined = refine_near_singular(graph, points, step)
        # The original points are all kept, in order.
        kept = [int(np.nonzero(np.all(refined == p, axis=1))[0][0]) for p in points]
        assert kept == sorted(kept)
        lengths = chord_lengths(refined[:-1], refined[1:], graph.length)
        assert lengths.max() <= step * (1 + 1e-9)
        distance = _singular_distance(graph.geometry, refined, graph.length)
        bound = np.maximum(np.minimum(step, 0.25 * np.minimum(distance[:-1], distance[1:])), floor)
        assert np.all((lengths <= bound * (1 + 1e-3)) | (lengths < 2 * floor))
        assert len(refined) > len(points)  # the chain crosses the surface: some steps were halved


def _halving(graph, points, step):
    """The refinement's rule, one halving a round, every distance measured afresh (the reference).

    With the planner's own distance estimate: this checks the bookkeeping of its rounds, the test
    above the estimate.
    """
    floor = min(1e-3 * graph.length, step) / 16
    while True:
        distance = smoothing._singular_distance(graph, points)
        local = np.maximum(np.minimum(step, 0.25 * np.minimum(distance[:-1], distance[1:])), floor)
        lengths = chord_lengths(points[:-1], points[1:], graph.length)
        split = np.nonzero((lengths > local * (1 + 1e-12)) & (lengths >= 2 * floor))[0]
        if not len(split):
            return points
        points = np.insert(points, split + 1, points[split] + 0.5 * (points[split + 1] - points[split]), axis=0)


def test_refining_is_the_halving_rule_bit_for_bit(graph):
    crossable, near_a, near_b = graph.crossable(0, 1)
    step = graph.default_step
    for k in range(0, len(crossable), max(len(crossable) // 5, 1)):
        chain = unwrap(graph.centres_of([near_a[k], crossable[k], near_b[k]]), graph.period)
        points = discretise(chain, step, graph.length)
        np.testing.assert_array_equal(refine_near_singular(graph, points, step), _halving(graph, points, step))


# ---- the singular crossing

def test_the_crossing_lies_on_det_a_zero_and_leaves_along_the_kernel_of_a(graph):
    crossable, near_a, near_b = graph.crossable(0, 1)
    sign = int(graph.aspect_sign[0])
    step = graph.default_step
    found = along = 0
    # Spread over the crossable leaves: those first in key order can all lie near one cusp.
    for k in np.unique(np.linspace(0, len(crossable) - 1, min(len(crossable), 40)).astype(int)):
        chain = unwrap(graph.centres_of([near_a[k], crossable[k], near_b[k]]), graph.period)
        crossing = _crossing(graph, chain, sign, step)
        if crossing is None:
            continue
        before, pose, after, on_kernel, alignment = crossing
        found += 1
        assert abs(normalized_det_a(graph.geometry, pose[None])[0]) <= SINGULAR
        signs = np.sign(normalized_det_a(graph.geometry, np.stack([before, after])))
        assert signs.tolist() == [sign, -sign]
        assert within_limits(graph.geometry, inverse_kinematics(graph.geometry, np.stack([before, after]))).all()
        assert 0.0 <= alignment <= 1.0 + 1e-12
        # The velocity model: a crossing along the kernel moves the platform with A t = 0.
        a, _ = jacobian_matrices(graph.geometry, pose[None])
        motion = after - before
        residual = np.linalg.norm(a[0] @ motion) / (np.linalg.norm(a[0]) * np.linalg.norm(motion))
        if on_kernel:
            along += 1
            assert alignment == 1.0
            assert residual <= 1e-5
        # Either way the crossing is symmetric about the singular pose.
        np.testing.assert_allclose(before + after, 2 * pose, atol=1e-12)
        if found >= 25:
            break
    # Near a cusp the kernel is tangent to the surface and the crossing goes straight: not every time along.
    assert found >= 10 and along >= 3


def test_the_reported_kernel_is_the_kernel_of_a(graph):
    crossable, near_a, near_b = graph.crossable(0, 1)
    sign = int(graph.aspect_sign[0])
    for k in range(0, len(crossable), max(len(crossable) // 8, 1)):
        chain = unwrap(graph.centres_of([near_a[k], crossable[k], near_b[k]]), graph.period)
        crossing = _crossing(graph, chain, sign, graph.default_step)
        if crossing is None:
            continue
        before, pose, after, on_kernel, alignment = crossing
        points = np.stack([before, pose, after])
        report = singular_crossing(graph, points, inverse_kinematics(graph.geometry, points), 1, (sign, -sign),
                                   on_kernel, alignment)
        a, _ = jacobian_matrices(graph.geometry, pose[None])
        scale = np.array([1.0, 1.0, graph.length])
        assert np.linalg.norm(report.kernel * scale) == pytest.approx(1.0)
        assert np.linalg.norm(a[0] @ report.kernel) <= 1e-5 * np.linalg.norm(a[0])
        assert abs(normalized_det_a(graph.geometry, report.pose[None])[0]) <= SINGULAR and report.index == 1
        assert report.det_a == pytest.approx(det_a(graph.geometry, pose[None])[0], rel=1e-9, abs=1e-12)
        assert (report.det_sign_before, report.det_sign_after) == (sign, -sign)


def test_entries_are_allowed_leaves_of_one_piece(graph):
    rng = np.random.default_rng(2)
    allowed = AllowedSet(0)
    piece, _ = graph.pieces(allowed)
    poses = graph.centres_of(rng.integers(0, graph.n, 20)).reshape(10, 2, 3)
    for pair in poses:
        leaves = graph.tree.locate(pair)
        ends = entries(graph, allowed, pair, leaves)
        if ends is None:
            continue
        assert graph.mask(allowed)[ends].all()
        assert piece[graph.coarse.node[ends[0]]] == piece[graph.coarse.node[ends[1]]] >= 0


def test_the_masks_of_allowed_sets_are_their_labels(graph):
    """The verdict tables give each leaf of an allowed set, and only those: np.isin over the labels is the oracle."""
    aspects = range(graph.n_aspects)
    domains = [None] + list(range(min(len(graph.membership), 4)))
    for allowed in [AllowedSet(a, d, band) for a in aspects for d in domains for band in (False, True)]:
        expected = np.isin(graph.label, graph.labels_of(allowed))
        np.testing.assert_array_equal(np.asarray(graph.mask(allowed)), expected)
        table = graph.verdict_table(allowed)[graph.code]
        np.testing.assert_array_equal(table == 1, expected)
        np.testing.assert_array_equal(table == 0, ~expected & (graph.region >= 0))


def _reference_rings(graph, leaf, member, rings=48, extra=2):
    """Breadth-first rings of face neighbours in numpy, with a set of seen leaves: the ring walk's oracle."""
    collected = [np.array([leaf])] if member[leaf] else []
    seen, frontier = {int(leaf)}, np.array([leaf])
    found_ring = 0 if collected else None
    for ring in range(rings):
        if found_ring is not None and ring > found_ring + extra:
            break
        nb = np.unique(np.concatenate([graph.indices[graph.indptr[u]:graph.indptr[u + 1]] for u in frontier]))
        nb = np.array([v for v in nb.tolist() if v not in seen], np.int64)
        if not len(nb):
            break
        seen.update(nb.tolist())
        frontier = nb
        hits = nb[member[nb]]
        if len(hits):
            collected.append(hits)
            found_ring = ring if found_ring is None else found_ring
    return np.concatenate(collected) if collected else np.zeros(0, np.int64)


def test_the_ring_walk_meets_the_members_breadth_first(graph):
    rng = np.random.default_rng(9)
    for mask in (graph.mask(AllowedSet(0)), graph.mask(AllowedSet(graph.n_aspects - 1, limit_band=True)),
                 graph.labelled_mask(0)):
        member = np.asarray(mask)
        for leaf in rng.integers(0, graph.n, 12):
            got = _kernels.ring_members(graph.indptr, graph.indices, mask.code, mask.table, int(leaf), 48, 2)
            np.testing.assert_array_equal(got, _reference_rings(graph, int(leaf), member))


@pytest.fixture(scope="module")
def rrr_analysis_depth5(shared_analysis):
    """The 3-RRR example of tests/other_geometries.py at depth 5, built once per run (the family routes' too)."""
    return shared_analysis(RRR_EXAMPLE, 5)


def test_plans_of_a_3_rrr_with_limited_cranks_answer(rrr_limited_depth5):
    """Samples out of the working mode's reach have no joint vector: the events leave them uncounted, no FK fails."""
    geometry = rrr_limited_depth5.geometry
    rng = np.random.default_rng(1)
    starts, goals = sample_poses(geometry, 30, rng), sample_poses(geometry, 30, rng)
    results = [plan(rrr_limited_depth5, start, goal) for start, goal in zip(starts, goals)]
    assert {result.case for result in results} >= {1, 2, 3}
    for result in results:
        joints = np.asarray(result.joint_path)
        assert not result.verified or np.isfinite(joints).all()


@pytest.fixture(scope="module")
def rrr_limited_depth5():
    """The 3-RRR with limited cranks of tests/other_geometries.py at depth 5."""
    return build_analysis(RRR_LIMITED, 5)


def test_a_plan_of_a_3_rrr_says_where_the_straight_motion_leaves_its_working_mode(rrr_analysis_depth5):
    """The 3-RRR's straight joint motion can stop at a serial singularity: the plan says so instead of failing."""
    geometry = rrr_analysis_depth5.geometry
    rng = np.random.default_rng(0)
    poses = sample_poses(geometry, 40, rng)
    outcomes = set()
    for start, goal in zip(poses[::2], poses[1::2]):
        result = plan(rrr_analysis_depth5, start, goal)
        motion = result.direct_joint_motion
        outcomes.add(motion.outcome)
        if motion.outcome == "working_mode":
            assert "working mode" in motion.reason and motion.final_pose is None
            assert 0.0 <= motion.stop_fraction <= 1.0
    assert "working_mode" in outcomes
