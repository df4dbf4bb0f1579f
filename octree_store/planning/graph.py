"""The planning graph of one analysis: leaf adjacency, label masks and the coarse graph.

Labels of the coarse graph: basic region r; band of aspect a (``R + a``);
singular leaves (``R + A``); limit band of det sign -1 / +1 (``R + A + 1`` /
``R + A + 2``): leaves that straddle the joint limits, of constant det sign,
whose centre is in the workspace.  Coarse nodes are the connected pieces of
one label inside one block of the octree (``BLOCK_LEVELS`` levels above the
finest).

What the graph keeps is sized for a service that holds several analyses:
the face adjacency as unweighted neighbour lists (the searches weigh an
edge by the metric between its leaves' centres, which the tree computes for
the leaves a search reads), the analysis' own label arrays, one code per
leaf, and per allowed set a verdict table of a few dozen bytes over the
codes.  At depth 7 on the seed: 51 MiB, built in 1.5-3 s.
"""
from __future__ import annotations

import threading
import weakref
from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from .. import _kernels as kernels
from ..joint_space import voxel_edge

from kinematics import inverse_kinematics, normalized_det_a, within_limits

from .metric import metric

__all__ = ["AllowedSet", "LeafMask", "PlanningGraph", "planning_graph", "DEFAULT_STEP_FRACTION", "INSIDE"]

INSIDE = 1

DEFAULT_STEP_FRACTION = 0.5
"""Default ``max_step``: this share of the smallest edge of the finest leaves, in the metric."""

BLOCK_LEVELS = 4
"""Coarse blocks sit this many levels above the finest."""


@dataclass(frozen=True)
class AllowedSet:
    """The leaves a path may use.

    Without ``domain``: every leaf of the aspect (its basic regions and its
    band).  With ``domain``: the domain's basic regions and the aspect's
    band.  ``limit_band`` adds the limit band of the aspect's det sign.
    """

    aspect: int
    domain: int | None = None
    limit_band: bool = False


@dataclass(frozen=True)
class CoarseGraph:
    """The coarse nodes of a planning graph.

    ``node`` (shape (n,)) is each leaf's coarse node (-1 for unlabelled
    leaves); ``label``, ``centre`` (volume-weighted centroid) have one row per
    coarse node; ``matrix`` is the coarse adjacency, weighted by the metric
    between centroids; the leaves of node ``c`` are
    ``leaves[start[c]:start[c + 1]]``, and ``rank`` (shape (n,)) is each
    leaf's position there (0 for unlabelled leaves).
    """

    node: np.ndarray
    label: np.ndarray
    centre: np.ndarray
    matrix: csr_matrix
    leaves: np.ndarray
    start: np.ndarray
    rank: np.ndarray

    @property
    def size(self) -> int:
        return len(self.label)


def _blocks(tree, finest):
    """Block of each leaf, shape (n,): its ancestor ``BLOCK_LEVELS`` above the finest level, or itself if coarser."""
    block_level = max(finest - BLOCK_LEVELS, 1)
    levels = tree.levels.astype(np.int64)
    fine = levels >= block_level
    shift = np.where(fine, levels - block_level, 0)[:, None]
    coords = tree.coords >> shift
    side = 1 << block_level
    block = coords[:, 0] + side * (coords[:, 1] + side * coords[:, 2])
    return np.where(fine, block, side ** 3 + np.arange(tree.n_leaves))


def _coarse_graph(graph, pairs, centres, finest):
    """The coarse nodes of a graph whose leaf labels are set (see the module docstring).

    ``pairs`` (shape (m, 2)) are the face pairs of the leaves.  Union-find
    over them (``octree_store._kernels``) with the label and the block as
    the values that must agree: no edge list is copied.
    """
    n, tree, label = graph.n, graph.tree, graph.label
    valid = label >= 0
    roots = kernels.component_roots(n, pairs, valid, np.stack([label, _blocks(tree, finest)], axis=1))
    # Numbered by their smallest leaf, as the order of the coarse nodes.
    node = kernels.number_roots(roots, valid)
    nc = int(node.max()) + 1 if n else 0
    node_label = np.zeros(nc, np.int64)
    node_label[node[valid]] = label[valid]
    # Volume-weighted centroids; a block does not straddle the phi seam.
    volume = tree.volumes()[valid]
    total = np.bincount(node[valid], weights=volume, minlength=nc)
    centre = np.stack([np.bincount(node[valid], weights=volume * centres[valid, k], minlength=nc) / total
                       for k in range(3)], axis=1)
    a, b = node[pairs[:, 0]], node[pairs[:, 1]]
    cross = (a >= 0) & (b >= 0) & (a != b)
    a, b = a[cross], b[cross]
    code = np.unique(np.concatenate([a * nc + b, b * nc + a]))
    cr, cc = np.divmod(code, nc)
    weights = np.maximum(metric(centre[cr], centre[cc], graph.length, graph.period), 1e-12)
    order = np.argsort(node, kind="stable")
    order = order[node[order] >= 0]
    start = np.searchsorted(node[order], np.arange(nc + 1))
    rank = np.zeros(n, np.int32)
    rank[order] = np.arange(len(order)) - start[node[order]]
    # 32 bits per leaf where the numbers fit (a coarse node or a leaf id below 2**31).
    return CoarseGraph(node.astype(np.int32), node_label, centre, csr_matrix((weights, (cr, cc)), shape=(nc, nc)),
                       order.astype(np.int32), start, rank)


class PlanningGraph:
    """Leaf adjacency, coarse graph and label masks of one analysis.

    Verdict tables, coarse layers, pieces and bridges are computed on first
    use and kept (``_cache``): an analysis never changes once built.
    """

    def __init__(self, analysis):
        tree = analysis.tree
        labels = analysis.labels
        self.geometry = analysis.geometry
        self.depth = int(analysis.depth)
        self.joint_space = analysis.joint_space
        self.tree = tree
        self.n = tree.n_leaves
        self.length = float(analysis.geometry.characteristic_length)
        # The joint-space voxel at the analysis' depth: the verification's sub-step.
        self.voxel = voxel_edge(analysis.geometry, self.depth)
        self.period = float(tree.upper[2] - tree.lower[2])
        # The face adjacency as neighbour lists (a counting sort, int32 neighbours); the edge
        # weights, the metric between the centres, are computed where a search needs them.
        pairs, _, _ = tree.face_adjacency()
        self.indptr, self.indices = kernels.neighbour_lists(self.n, pairs)

        # The analysis' own label arrays where they are int64 already (asarray copies nothing).
        self.workspace = np.asarray(labels.workspace)
        self.sign = np.asarray(labels.sign)
        self.component = np.asarray(labels.component, np.int64)
        self.aspect = np.asarray(labels.aspect, np.int64)
        self.region = np.asarray(labels.basic_region, np.int64)
        self.inside = self.workspace == INSIDE
        self.singular = self.inside & (self.sign == 0)
        self.aspect_sign = np.asarray(analysis.aspect_signs, np.int64)
        self.n_aspects = len(self.aspect_sign)
        self.membership = np.asarray(analysis.membership, bool)
        self.aspect_counts = np.asarray(analysis.aspect_counts, np.int64)
        # det sign -> aspect, where one aspect has that sign (else -1: n comes from FK).
        self._sign_aspect = np.full(3, -1, np.int64)
        for sign in (-1, 1):
            mine = np.nonzero(self.aspect_sign == sign)[0]
            if len(mine) == 1:
                self._sign_aspect[sign + 1] = mine[0]
        self.region_aspect = np.asarray(analysis.regions.aspect).astype(np.int64)
        self.n_regions = len(self.region_aspect)

        finest = int(tree.levels.max())
        self.finest_half = (tree.upper - tree.lower) * 0.5 ** (finest + 1)
        edges = 2 * self.finest_half * np.array([1.0, 1.0, self.length])
        self.finest_edge = float(edges.min())
        self.default_step = float(DEFAULT_STEP_FRACTION * self.finest_edge)
        self.spacing = self.finest_half.copy()
        self._cache = {}
        # The leaf centres, for the coarse centroids only: the planner asks the tree for the few it needs.
        centres = tree.centers()
        self.label = self._leaf_labels(centres)
        # Each leaf's label (-1 first), shifted past them where a basic region's leaf took another
        # label (the singular and limit-band labels are given over the regions'): the index of the
        # allowed sets' verdict tables.
        labels = self.n_regions + self.n_aspects + 4
        self.code = (self.label + 1 + labels * ((self.region >= 0) & (self.label >= self.n_regions))).astype(np.int32)
        self.coarse = _coarse_graph(self, pairs, centres, finest)

    def _leaf_labels(self, centres):
        """Coarse-graph label of every leaf (see the module docstring), -1 for none."""
        label = np.full(self.n, -1, np.int64)
        labelled = self.region >= 0
        label[labelled] = self.region[labelled]
        band = ~labelled & (self.aspect >= 0)
        label[band] = self.n_regions + self.aspect[band]
        label[self.singular] = self.n_regions + self.n_aspects
        straddle = np.nonzero((self.workspace != INSIDE) & (self.workspace != 0) & (self.sign != 0))[0]
        centre = centres[straddle]
        fits = within_limits(self.geometry, inverse_kinematics(self.geometry, centre)) & (
            np.sign(normalized_det_a(self.geometry, centre)) == self.sign[straddle])
        straddle = straddle[fits]
        label[straddle] = self.limit_band_label(self.sign[straddle])
        return label

    def limit_band_label(self, signs):
        """Label of the limit band of each det sign (-1 or +1)."""
        return self.n_regions + self.n_aspects + np.where(np.asarray(signs) > 0, 2, 1)

    def leaf_matrix(self):
        """The face adjacency as a scipy CSR matrix (n, n) weighted by the metric between the leaf centres.

        Built on each call (a few hundred MB at depth 7, never kept): for
        baselines and checks; the planner's searches read the neighbour lists.
        """
        rows = np.repeat(np.arange(self.n), np.diff(self.indptr))
        centres = self.tree.centers()
        weights = np.maximum(metric(centres[rows], centres[self.indices], self.length, self.period), 1e-12)
        return csr_matrix((weights, self.indices, self.indptr), shape=(self.n, self.n))

    def centres_of(self, leaves):
        """Centres of some leaves, shape (k, 3) (the tree computes them: the graph keeps none)."""
        return self.tree.centers(np.asarray(leaves, np.int64))

    def corridor_leaves(self, corridor):
        """The leaves of some coarse nodes, node by node in the order given, shape (m,)."""
        coarse = self.coarse
        starts = coarse.start[corridor]
        counts = coarse.start[np.asarray(corridor) + 1] - starts
        return coarse.leaves[np.repeat(starts - np.cumsum(counts) + counts, counts) + np.arange(int(counts.sum()))]

    def edges_from(self, nodes):
        """The stored edges out of some leaves, in CSR order: (source leaves, target leaves), shape (k,) each."""
        nodes = np.asarray(nodes, np.int64)
        starts = self.indptr[nodes]
        counts = self.indptr[nodes + 1] - starts
        offsets = np.repeat(starts - np.cumsum(counts) + counts, counts) + np.arange(int(counts.sum()))
        return np.repeat(nodes, counts), self.indices[offsets].astype(np.int64)

    def aspect_of_sign(self, signs):
        """Aspect of each det sign (-1 where no single aspect has it)."""
        return self._sign_aspect[np.asarray(signs, np.int64) + 1]

    def cached(self, key, build):
        """``build()``, computed once per key."""
        if key not in self._cache:
            self._cache[key] = build()
        return self._cache[key]

    # ---- allowed sets
    def labels_of(self, allowed: AllowedSet):
        """Label ids of an allowed set."""
        if allowed.domain is None:
            regions = np.nonzero(self.region_aspect == allowed.aspect)[0]
        else:
            regions = np.nonzero(self.membership[allowed.domain])[0]
        extra = [self.n_regions + allowed.aspect]
        if allowed.limit_band:
            extra.append(int(self.limit_band_label(self.aspect_sign[allowed.aspect])))
        return np.concatenate([regions, extra])

    def mask(self, allowed: AllowedSet):
        """The leaves of an allowed set, indexable like a boolean mask of shape (n,) (:class:`LeafMask`), cached."""
        return self.cached(("mask", allowed), lambda: LeafMask(self.verdict_table(allowed), self.code))

    def verdict_table(self, allowed: AllowedSet):
        """What a sample of a path in an allowed set finds in each leaf, by its ``code``: int8, cached.

        ``verdict_table(allowed)[code[leaf]]`` is 1 in an allowed leaf; 2 in an
        unlabelled leaf, where the sample itself is checked (joints within
        the limits, det A of the aspect's sign); 0 in a leaf of another basic
        region.  A few bytes per allowed set, where a per-leaf mask was a
        megabyte at depth 7, and the planner meets hundreds of allowed sets
        (the aspects and every uniqueness domain, each with and without the
        limit band).
        """
        def build():
            labels = self.n_regions + self.n_aspects + 4
            allowed_label = np.zeros(labels, bool)
            allowed_label[self.labels_of(allowed) + 1] = True
            code_label = np.arange(2 * labels) % labels
            regional = (code_label >= 1) & (code_label <= self.n_regions) | (np.arange(2 * labels) >= labels)
            return _read_only(np.where(allowed_label[code_label], 1, np.where(regional, 0, 2)).astype(np.int8))
        return self.cached(("verdict", allowed), build)

    def component_mask(self):
        """Leaves of some workspace component (:class:`LeafMask`)."""
        return self.cached(("component",), lambda: LeafMask.of(self.component >= 0))

    def sign_mask(self, sign):
        """Leaves of the aspects of one det sign (:class:`LeafMask`)."""
        return self.cached(("aspect_sign", int(sign)), lambda: LeafMask.of(
            (self.aspect >= 0) & (self.aspect_sign[np.maximum(self.aspect, 0)] == sign)))

    def labelled_mask(self, aspect):
        """Leaves of one aspect's basic regions (:class:`LeafMask`)."""
        return self.cached(("labelled_aspect", int(aspect)), lambda: LeafMask.of(
            (self.region >= 0) & (self.aspect == aspect)))

    def coarse_layer(self, allowed: AllowedSet):
        """The coarse nodes of an allowed set as a search layer: 1 on them, 0 elsewhere, shape (c,) int8, cached."""
        return self.cached(("layer", allowed), lambda: _read_only(
            np.isin(self.coarse.label, self.labels_of(allowed)).astype(np.int8)))

    def crossing_layers(self, first: AllowedSet, second: AllowedSet):
        """Layer 1 on the first allowed set's coarse nodes, 2 on the second's (disjoint sets), shape (c,) int8."""
        return self.cached(("layers", first, second), lambda: _read_only(
            (self.coarse_layer(first) + 2 * self.coarse_layer(second)).astype(np.int8)))

    def bridges(self, a, b):
        """The crossings from aspect a to aspect b as directed coarse edges, in CSR form over the coarse nodes.

        Bridge ``k`` goes from the coarse node of ``crossable(a, b)[1][k]``
        to that of ``crossable(a, b)[2][k]`` through the singular leaf
        ``crossable(a, b)[0][k]``, and weighs the metric from the first
        node's centre to the leaf's and from there to the second's.
        Returns (pointer (c + 1,), to (m,), weight (m,), crossing (m,)):
        the bridges of node ``c`` are ``pointer[c]:pointer[c + 1]`` and
        ``crossing`` is their ``k``.
        """
        def build():
            leaves, near_a, near_b = self.crossable(a, b)
            ca, cb = self.coarse.node[near_a], self.coarse.node[near_b]
            centre = self.coarse.centre
            centres = self.centres_of(leaves)
            weight = (metric(centre[ca], centres, self.length, self.period)
                      + metric(centres, centre[cb], self.length, self.period))
            order = np.argsort(ca, kind="stable")
            pointer = np.searchsorted(ca[order], np.arange(self.coarse.size + 1))
            return pointer, cb[order], weight[order], order
        return self.cached(("bridges", a, b), build)

    def coarse_subgraph(self, allowed: AllowedSet):
        """Coarse graph of an allowed set: (matrix, node ids, position of each coarse node or -1), built on each call.

        The searches read the whole coarse graph through :meth:`coarse_layer`;
        only :meth:`pieces` (cached) and the checks need this.
        """
        nodes = np.nonzero(self.coarse_layer(allowed))[0]
        position = np.full(self.coarse.size, -1, np.int64)
        position[nodes] = np.arange(len(nodes))
        return self.coarse.matrix[nodes][:, nodes], nodes, position

    def pieces(self, allowed: AllowedSet):
        """Connected pieces of an allowed set's coarse graph: (piece of each coarse node or -1, sizes)."""
        def build():
            matrix, nodes, _ = self.coarse_subgraph(allowed)
            _, labels = connected_components(matrix, directed=False)
            piece = np.full(self.coarse.size, -1, np.int32)
            piece[nodes] = labels
            return _read_only(piece), np.bincount(labels, minlength=1)
        return self.cached(("pieces", allowed), build)

    def crossable(self, a, b):
        """Singular leaves with face neighbours in aspects a and b: (leaves, a-neighbour, b-neighbour)."""
        def build():
            r, c = self.edges_from(np.nonzero(self.singular)[0])
            out = []
            for aspect in (a, b):
                hit = self.aspect[c] == aspect
                first = np.full(self.n, -1, np.int64)
                # The last write wins: any neighbour will do.
                first[r[hit]] = c[hit]
                out.append(first)
            leaves = np.nonzero((out[0] >= 0) & (out[1] >= 0))[0]
            return leaves, out[0][leaves], out[1][leaves]
        return self.cached(("crossable", a, b), build)


class LeafMask:
    """A set of leaves as a per-leaf ``code`` and a ``table`` over the codes: a leaf is in it where
    ``table[code[leaf]] == 1``.

    ``mask[leaves]`` (bool), ``mask.nonzero()``, and ``np.asarray(mask)`` for
    the whole boolean array (shape (n,), computed on each call).  An allowed
    set's mask reads the graph's codes through its verdict table; a plain
    boolean mask is its own code (:meth:`of`).
    """

    _PLAIN = np.array([0, 1], np.int8)

    def __init__(self, table, code):
        self.table, self.code = table, code

    @classmethod
    def of(cls, mask):
        """A boolean array of shape (n,) as a LeafMask, without a copy."""
        return cls(cls._PLAIN, _read_only(np.ascontiguousarray(mask, bool).view(np.int8)))

    def __getitem__(self, leaves):
        return self.table[self.code[leaves]] == 1

    def __array__(self, dtype=None, copy=None):
        whole = self.table[self.code] == 1
        return whole if dtype is None else whole.astype(dtype)

    def nonzero(self):
        return np.nonzero(np.asarray(self))


def _read_only(mask):
    mask.flags.writeable = False
    return mask


# Each analysis' graph, for as long as the analysis lives: whatever bounds the loaded analyses (the
# service's analysis cache, ``cache_size``) bounds the graphs.  A graph holds the analysis' arrays,
# never the analysis, so it does not keep its key alive.
_GRAPHS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
# One graph built at a time, so that concurrent plans on one analysis build it once.
_BUILDING = threading.Lock()


def planning_graph(analysis) -> PlanningGraph:
    """The planning graph of an analysis: built on first use, kept as long as the analysis lives."""
    with _BUILDING:
        graph = _GRAPHS.get(analysis)
        if graph is None:
            graph = _GRAPHS[analysis] = PlanningGraph(analysis)
    return graph
