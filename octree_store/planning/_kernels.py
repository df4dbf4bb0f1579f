"""Compiled kernels (numba) of the planner's graph searches: A* on the coarse graph and in a corridor.

Both are A* with the metric distance to the target as the heuristic, which
is consistent (every edge weighs the metric between the centres it joins,
and the metric obeys the triangle inequality): they return a shortest path,
the one ``scipy.sparse.csgraph.dijkstra`` would give up to ties, after
expanding only the nodes nearer the target than the path's length allows.
The node arrays of a search are allocated per call, so concurrent plans
share nothing mutable.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from kinematics.kernels import JIT_OPTIONS

__all__ = ["shortest_path", "corridor_path", "ring_members"]


# The metric and the heap's push and pop are inlined into the searches (numba's IR inlining): as
# calls, each passed and returned its arrays through reference counting, 10-15 % of a search.
@njit(**JIT_OPTIONS, inline="always")
def _metric(centres, u, v, length, period):
    """``sqrt(dx^2 + dy^2 + (L dphi)^2)`` between rows u and v of centres, dphi wrapped."""
    dx = centres[v, 0] - centres[u, 0]
    dy = centres[v, 1] - centres[u, 1]
    dphi = centres[v, 2] - centres[u, 2]
    # Centres lie within one period: one shift wraps the difference (no fmod on the hot path).
    if dphi >= 0.5 * period:
        dphi -= period
    elif dphi < -0.5 * period:
        dphi += period
    return math.sqrt(dx * dx + dy * dy + (length * dphi) ** 2)


@njit(**JIT_OPTIONS, inline="always")
def _push(keys, items, size, key, item):
    """Push onto a binary min-heap held in (keys, items), growing them when full; (keys, items, size)."""
    if size == len(keys):
        grown_keys, grown_items = np.empty(2 * size), np.empty(2 * size, np.int64)
        grown_keys[:size], grown_items[:size] = keys, items
        keys, items = grown_keys, grown_items
    k = size
    while k > 0:
        parent = (k - 1) // 2
        if keys[parent] <= key:
            break
        keys[k], items[k] = keys[parent], items[parent]
        k = parent
    keys[k], items[k] = key, item
    return keys, items, size + 1


@njit(**JIT_OPTIONS, inline="always")
def _pop(keys, items, size):
    """Remove the heap's smallest entry: (its item, new size)."""
    top = items[0]
    size -= 1
    key, item = keys[size], items[size]
    k = 0
    while True:
        child = 2 * k + 1
        if child >= size:
            break
        if child + 1 < size and keys[child + 1] < keys[child]:
            child += 1
        if keys[child] >= key:
            break
        keys[k], items[k] = keys[child], items[child]
        k = child
    if size > 0:
        keys[k], items[k] = key, item
    return top, size


@njit(**JIT_OPTIONS)
def shortest_path(indptr, indices, weights, layer, centres, length, period, source, target, bridge_ptr, bridge_to,
                bridge_weight, bridge_off):
    """Shortest path on a graph, within one layer or across one bridge from layer 1 to layer 2.

    Parameters
    ----------
    indptr, indices, weights : arrays
        The graph in CSR form, shape (c + 1,), (e,), (e,).
    layer : array of int8, shape (c,)
        0 for a node the path may not use; an edge joins two nodes of the same layer.
    centres : array, shape (c, 3)
        The nodes' centres, for the heuristic.
    length, period : float
        The metric's L and phi's period.
    source, target : int
        Nodes; the source's layer is where the path starts.
    bridge_ptr, bridge_to, bridge_weight : arrays, shape (c + 1,), (b,), (b,)
        Directed edges from layer-1 nodes to layer-2 nodes, in CSR form (none: ``bridge_ptr`` all 0).
    bridge_off : array of bool, shape (b,)
        Bridges the path may not take.

    Returns
    -------
    path : array of int64, shape (k,)
        Nodes from source to target; empty when the target is unreachable.
    bridge : int
        The bridge the path takes, -1 for none.
    """
    n = len(layer)
    dist = np.full(n, np.inf)
    pred = np.full(n, -1, np.int64)
    via = np.full(n, -1, np.int64)  # the bridge that reached a node, -1 for an edge
    # Each node's heuristic, computed once when it is first reached (-1 before).
    h = np.full(n, -1.0)
    keys, items = np.empty(1024), np.empty(1024, np.int64)
    dist[source] = 0.0
    h[source] = _metric(centres, source, target, length, period)
    keys, items, size = _push(keys, items, 0, h[source], source)
    found = False
    while size > 0:
        key = keys[0]
        u, size = _pop(keys, items, size)
        if key > dist[u] + h[u]:
            continue  # a stale entry: the node was reached shorter since (the same sum, bit for bit, otherwise)
        if u == target:
            found = True
            break
        for e in range(indptr[u], indptr[u + 1]):
            v = indices[e]
            if layer[v] != layer[u]:
                continue
            d = dist[u] + weights[e]
            if d < dist[v]:
                dist[v], pred[v], via[v] = d, u, -1
                if h[v] < 0:
                    h[v] = _metric(centres, v, target, length, period)
                keys, items, size = _push(keys, items, size, d + h[v], v)
        if layer[u] == 1:
            for b in range(bridge_ptr[u], bridge_ptr[u + 1]):
                v = bridge_to[b]
                if bridge_off[b] or layer[v] != 2:
                    continue
                d = dist[u] + bridge_weight[b]
                if d < dist[v]:
                    dist[v], pred[v], via[v] = d, u, b
                    if h[v] < 0:
                        h[v] = _metric(centres, v, target, length, period)
                    keys, items, size = _push(keys, items, size, d + h[v], v)
    if not found:
        return np.zeros(0, np.int64), -1
    count = 1
    v = target
    while v != source:
        v = pred[v]
        count += 1
    path = np.empty(count, np.int64)
    bridge = -1
    v = target
    for k in range(count - 1, -1, -1):
        path[k] = v
        if via[v] >= 0:
            bridge = via[v]
        v = pred[v]
    return path, bridge


@njit(**JIT_OPTIONS)
def corridor_path(indptr, indices, leaves, centres, length, period, node, rank, start, corridor, source, target):
    """Shortest leaf path within a corridor of coarse nodes.

    Parameters
    ----------
    indptr, indices : arrays
        The leaf graph in CSR form, unweighted.
    leaves : array of int, shape (m,)
        The corridor's leaves, coarse node by coarse node in corridor order,
        each node's in its own order (``graph.corridor_leaves``).
    centres : array, shape (m, 3)
        Their centres: an edge weighs the metric between its two ends, and
        they give the heuristic.
    length, period : float
    node : array of int, shape (n,)
        Each leaf's coarse node (-1 for none).
    rank : array of int32, shape (n,)
        Each leaf's position among its coarse node's leaves.
    start : array of int64, shape (c + 1,)
        Coarse node ``c`` has ``start[c + 1] - start[c]`` leaves.
    corridor : array of int64, shape (k,)
        The corridor's coarse nodes.
    source, target : int
        Leaves of the corridor.

    Returns
    -------
    path : array of int64
        Leaves from source to target; empty when the corridor does not join them.
    """
    # The corridor's leaves numbered 0..m-1, node by node, and its graph in those numbers.
    position = np.full(len(start) - 1, -1, np.int64)
    base = np.zeros(len(corridor) + 1, np.int64)
    for k in range(len(corridor)):
        position[corridor[k]] = k
        base[k + 1] = base[k] + start[corridor[k] + 1] - start[corridor[k]]
    m = base[-1]
    local_ptr = np.zeros(m + 1, np.int64)
    for i in range(m):
        local_ptr[i + 1] = local_ptr[i] + indptr[leaves[i] + 1] - indptr[leaves[i]]
    local_indices = np.empty(local_ptr[m], np.int64)
    local_weights = np.empty(local_ptr[m])
    count = 0
    for i in range(m):
        for e in range(indptr[leaves[i]], indptr[leaves[i] + 1]):
            v = indices[e]
            c = node[v]
            if c >= 0 and position[c] >= 0:
                j = base[position[c]] + rank[v]
                local_indices[count] = j
                local_weights[count] = _metric(centres, i, j, length, period)
                count += 1
        local_ptr[i + 1] = count
    no_bridges = np.zeros(m + 1, np.int64)
    path, _ = shortest_path(local_ptr, local_indices, local_weights, np.ones(m, np.int8), centres, length,
                          period, base[position[node[source]]] + rank[source],
                          base[position[node[target]]] + rank[target], no_bridges, np.zeros(0, np.int64),
                          np.zeros(0), np.zeros(0, np.bool_))
    return leaves[path]


@njit(**JIT_OPTIONS)
def ring_members(indptr, indices, code, table, leaf, rings, extra):
    """Members of a leaf set met by rings of face neighbours around a leaf.

    Ring 0 is the leaf's face neighbours, ring ``r + 1`` the new neighbours
    of ring ``r``; the walk stops ``extra`` rings after the first that meets
    the set (the leaf itself, if a member, meets it at ring 0), after
    ``rings`` rings, or when no leaf is left.

    Parameters
    ----------
    indptr, indices : arrays
        The leaf graph in CSR form.
    code : array of int, shape (n,)
    table : array of int8
        A leaf is a member where ``table[code[leaf]] == 1`` (``LeafMask``).
    leaf, rings, extra : int

    Returns
    -------
    members : array of int64
        The leaf if a member, then each ring's members in increasing order.
    """
    seen = np.zeros(len(indptr) - 1, np.bool_)
    seen[leaf] = True
    out = np.empty(64, np.int64)
    kept = 0
    found_ring = -1
    if table[code[leaf]] == 1:
        out[0] = leaf
        kept = 1
        found_ring = 0
    frontier = np.full(1, leaf, np.int64)
    for ring in range(rings):
        if found_ring >= 0 and ring > found_ring + extra:
            break
        size = 0
        for u in frontier:
            size += indptr[u + 1] - indptr[u]
        ring_leaves = np.empty(size, np.int64)
        count = 0
        for u in frontier:
            for e in range(indptr[u], indptr[u + 1]):
                v = indices[e]
                if not seen[v]:
                    seen[v] = True
                    ring_leaves[count] = v
                    count += 1
        if count == 0:
            break
        frontier = np.sort(ring_leaves[:count])
        hits = 0
        for v in frontier:
            if table[code[v]] == 1:
                if kept == len(out):
                    grown = np.empty(2 * kept, np.int64)
                    grown[:kept] = out
                    out = grown
                out[kept] = v
                kept += 1
                hits += 1
        if hits and found_ring < 0:
            found_ring = ring
    return out[:kept].copy()
