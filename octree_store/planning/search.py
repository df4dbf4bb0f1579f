"""Corridor search on a planning graph, and where paths enter an allowed set.

Dijkstra on the coarse graph of an allowed set gives a corridor of coarse
nodes; Dijkstra on the leaves of the corridor gives the leaf path (the
corridor is connected, so it always holds one).  Both run in compiled code
(``scipy.sparse.csgraph``).
"""
from __future__ import annotations

import numpy as np
from scipy.sparse.csgraph import dijkstra

from .graph import AllowedSet, PlanningGraph
from .metric import near, wrap

__all__ = ["route", "coarse_distances", "candidates", "nearest", "entries", "entry_point"]


def _chain(pred, source, target):
    """Nodes from target back to source along a predecessor array."""
    chain = [int(target)]
    while chain[-1] != source:
        chain.append(int(pred[chain[-1]]))
    return chain


def coarse_distances(graph: PlanningGraph, allowed: AllowedSet, leaf):
    """Coarse graph distances from a leaf's coarse node to every coarse node, shape (c,) (inf elsewhere)."""
    matrix, nodes, position = graph.coarse_subgraph(allowed)
    out = np.full(graph.coarse.size, np.inf)
    start = position[graph.coarse.node[leaf]]
    if start < 0:
        return out
    out[nodes] = dijkstra(matrix, indices=int(start))
    return out


def route(graph: PlanningGraph, allowed: AllowedSet, source, target):
    """Leaf path (list of leaf ids) from source to target, both in the allowed set; None if unreachable."""
    source, target = int(source), int(target)
    if source == target:
        return [source]
    coarse = graph.coarse
    matrix, nodes, position = graph.coarse_subgraph(allowed)
    cs, ct = position[coarse.node[source]], position[coarse.node[target]]
    if cs < 0 or ct < 0:
        return None
    if cs == ct:
        corridor_nodes = [nodes[cs]]
    else:
        dist, pred = dijkstra(matrix, indices=int(cs), return_predecessors=True)
        if not np.isfinite(dist[ct]):
            return None
        corridor_nodes = nodes[_chain(pred, cs, ct)]
    leaves = np.sort(np.concatenate([coarse.leaves[coarse.start[c]:coarse.start[c + 1]] for c in corridor_nodes]))
    local = graph.matrix[leaves][:, leaves]
    s, t = np.searchsorted(leaves, [source, target])
    dist, pred = dijkstra(local, indices=int(s), return_predecessors=True)
    if not np.isfinite(dist[t]):  # pragma: no cover - a corridor is connected
        return None
    return leaves[_chain(pred, s, t)[::-1]].tolist()


def _neighbours(graph: PlanningGraph, nodes):
    """All neighbours of a set of leaves (with repetitions), shape (k,)."""
    starts, ends = graph.indptr[nodes], graph.indptr[nodes + 1]
    counts = ends - starts
    total = int(counts.sum())
    if not total:
        return np.zeros(0, np.int64)
    offsets = np.repeat(starts - np.cumsum(counts) + counts, counts)
    return graph.indices[offsets + np.arange(total)]


def _box_distance(graph: PlanningGraph, point, leaves):
    """Metric distance from a point (shape (3,)) to the boxes of some leaves, shape (k,)."""
    d = point - graph.centres[leaves]
    d[:, 2] = wrap(d[:, 2], graph.period)
    gap = np.maximum(np.abs(d) - graph.half[leaves], 0.0)
    gap[:, 2] *= graph.length
    return np.linalg.norm(gap, axis=1)


def candidates(graph: PlanningGraph, point, leaf, mask, rings=48, extra=2):
    """Leaves of a mask near a point, nearest first.

    Rings of face neighbours around the point's leaf are searched until
    they meet the mask, then ``extra`` rings more; with no leaf found,
    every leaf of the mask is a candidate.
    """
    collected = []
    if leaf >= 0:
        if mask[leaf]:
            collected.append(np.array([leaf]))
        seen = {int(leaf)}
        frontier = np.array([leaf])
        found_ring = 0 if collected else None
        for ring in range(rings):
            if found_ring is not None and ring > found_ring + extra:
                break
            nb = np.unique(_neighbours(graph, frontier))
            nb = np.array([v for v in nb.tolist() if v not in seen], np.int64)
            if not len(nb):
                break
            seen.update(nb.tolist())
            frontier = nb
            hits = nb[mask[nb]]
            if len(hits):
                collected.append(hits)
                if found_ring is None:
                    found_ring = ring
    found = np.concatenate(collected) if collected else np.nonzero(mask)[0]
    if not len(found):
        return found
    return found[np.argsort(_box_distance(graph, point, found), kind="stable")]


def nearest(graph: PlanningGraph, point, leaf, mask):
    """Nearest leaf of a mask to a point (-1 if the mask is empty)."""
    if leaf >= 0 and mask[leaf]:
        return int(leaf)
    found = candidates(graph, point, leaf, mask, extra=2)
    return int(found[0]) if len(found) else -1


def entries(graph: PlanningGraph, allowed: AllowedSet, points, leaves):
    """Allowed leaves where paths from some poses start, all in one connected piece.

    Each pose's candidates (its own leaf, else the nearest allowed ones)
    are grouped by piece; the largest piece that every pose reaches wins,
    and in it each pose takes its nearest candidate.  Returns a list of
    leaves, or None if no piece is shared.
    """
    mask = graph.mask(allowed)
    piece, sizes = graph.pieces(allowed)
    options = []
    for point, leaf in zip(points, leaves):
        found = candidates(graph, point, int(leaf), mask)
        if not len(found):
            return None
        options.append((found, piece[graph.coarse.node[found]]))
    shared = set(options[0][1].tolist())
    for _, labels in options[1:]:
        shared &= set(labels.tolist())
    shared.discard(-1)
    if not shared:
        return None
    best = max(shared, key=lambda p: sizes[p])
    return [int(found[np.nonzero(labels == best)[0][0]]) for found, labels in options]


def entry_point(graph: PlanningGraph, leaf, pose):
    """Point of a leaf's box nearest to a pose, moved slightly inside (phi next to the pose's), shape (3,)."""
    c = near(graph.centres[leaf], pose, graph.period)
    h = graph.half[leaf]
    point = np.clip(pose, c - h, c + h)
    return point + 1e-6 * (c - point)
