"""Compiled kernels (numba) of the octree's key and graph work: location, face adjacency, components, joint voxel marks.

Each kernel computes exactly what the numpy formulation in
:mod:`octree_store.octree` computed before (Morton keys, a binary search
over the sorted leaf keys, a sort of the face pairs), one query at a time
and without the temporaries: on millions of queries the numpy version spent
most of its time allocating and re-reading key arrays.  ``cache=True``
keeps the compiled code on disk.  The queries of one call are independent,
so large calls run over chunks of rows on all cores
(:func:`kinematics.kernels.in_row_chunks`: serial ``nogil`` kernels on
threads, which compile in about half the time of ``parallel=True``).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from kinematics.kernels import JIT_OPTIONS, in_row_chunks

__all__ = ["cell_components", "component_roots", "covered_voxels", "face_pairs", "finest_keys", "kept_children",
           "leaf_centres", "locate_points", "march_rays", "neighbour_lists", "number_roots", "open_offers",
           "periodic_voxel_ranges", "refine_leaves", "spread_through", "take_smallest_offers", "touch_sorted",
           "two_labels_near", "values_by_label", "walk_segments"]


@njit(**JIT_OPTIONS)
def _spread(value):
    """Two zero bits inserted above each of the lowest 21 bits."""
    value &= 0x1FFFFF
    value = (value | (value << 32)) & 0x001F00000000FFFF
    value = (value | (value << 16)) & 0x001F0000FF0000FF
    value = (value | (value << 8)) & 0x100F00F00F00F00F
    value = (value | (value << 4)) & 0x10C30C30C30C30C3
    value = (value | (value << 2)) & 0x1249249249249249
    return value


@njit(**JIT_OPTIONS)
def _morton(c0, c1, c2):
    """Morton key of finest-level coordinates, axis 0 in the lowest bit."""
    return _spread(c0) | (_spread(c1) << 1) | (_spread(c2) << 2)


@njit(**JIT_OPTIONS)
def finest_keys(levels, coords, max_depth):
    """Morton key of each leaf's lowest corner at the finest level (``LinearOctree.keys``).

    Parameters
    ----------
    levels : array of int64, shape (m,)
    coords : array of int64, shape (m, 3)
        In ``[0, 2**level)``.
    max_depth : int
        At most 20: the 63 bits of a key.

    Returns
    -------
    keys : array of int64, shape (m,)
    """
    keys = np.empty(len(levels), np.int64)
    for i in range(len(levels)):
        shift = max_depth - levels[i]
        keys[i] = _morton(coords[i, 0] << shift, coords[i, 1] << shift, coords[i, 2] << shift)
    return keys


@njit(**JIT_OPTIONS)
def _leaf_in(leaf_keys, levels, max_depth, key, low, high):
    """Index of the leaf whose key range holds ``key``, -1 in a gap.

    It is the last leaf key <= key, sought in ``[low, high)``.
    """
    while low < high:
        middle = (low + high) >> 1
        if leaf_keys[middle] <= key:
            low = middle + 1
        else:
            high = middle
    leaf = low - 1
    if leaf >= 0 and key < leaf_keys[leaf] + (np.int64(1) << (3 * (max_depth - np.int64(levels[leaf])))):
        return leaf
    return -1


@njit(**JIT_OPTIONS)
def _leaf_near(leaf_keys, levels, max_depth, key, hint):
    """:func:`_leaf_in` over all leaves, galloping outwards from the ``hint`` index first.

    A face neighbour is mostly close to the leaf in Morton order, and a few
    steps near the hint stay in cache where a search over all keys would not.
    """
    low, high = 0, len(leaf_keys)
    step = 1
    if leaf_keys[hint] <= key:
        low = hint
        while low + step < high and leaf_keys[low + step] <= key:
            low += step
            step *= 2
        high = min(low + step, high)
    else:
        high = hint
        while high - step >= 0 and leaf_keys[high - step] > key:
            high -= step
            step *= 2
        low = max(high - step, 0)
    return _leaf_in(leaf_keys, levels, max_depth, key, low, high)


@njit(**JIT_OPTIONS)
def _leaf_of(leaf_keys, levels, max_depth, key, first, shift):
    """:func:`_leaf_in` over the leaves that can hold ``key``, from the tree's directory.

    ``first[c]`` is the first leaf whose key is at least ``c << shift``
    (``LinearOctree.directory``): the leaf holding a key of coarse cell
    ``c`` is the last one before ``first[c]`` or one of the cell's own, a
    few where a search over all keys would take twenty steps out of cache.
    """
    coarse = key >> shift
    return _leaf_in(leaf_keys, levels, max_depth, key, max(first[coarse] - 1, 0), first[coarse + 1])


def leaf_centres(lower, upper, levels, coords, leaves):
    """Centre of each given leaf (``LinearOctree.centers``), bit for bit the numpy formulation's.

    Parameters
    ----------
    lower, upper : array, shape (3,)
        The box.
    levels : array of uint8, shape (m,)
    coords : array of int64, shape (m, 3)
    leaves : array of int64, shape (k,)
        Leaf indices, negative ones counted from the end as numpy does.

    Returns
    -------
    centres : array, shape (k, 3)

    Raises
    ------
    IndexError
        For an index outside ``[-m, m)``.
    """
    span = upper - lower
    return in_row_chunks(lambda start, stop: _leaf_centres(lower, span, levels, coords, leaves[start:stop]),
                         len(leaves))


@njit(**JIT_OPTIONS)
def _leaf_centres(lower, span, levels, coords, leaves):
    """Centres of some leaves (:func:`leaf_centres` on one chunk), shape (k, 3)."""
    n_leaves = len(levels)
    centres = np.empty((len(leaves), 3))
    for i in range(len(leaves)):
        leaf = leaves[i] + n_leaves if leaves[i] < 0 else leaves[i]
        if leaf < 0 or leaf >= n_leaves:
            raise IndexError("leaf index out of range")
        # A power of two's reciprocal is exact, so the scaling is numpy's ldexp;
        # the sum and product round in numpy's order (numba fuses no multiply-add).
        scale = 1.0 / (np.int64(1) << np.int64(levels[leaf]))
        for axis in range(3):
            centres[i, axis] = lower[axis] + span[axis] * ((coords[leaf, axis] + 0.5) * scale)
    return centres


def locate_points(lower, upper, periodic, leaf_keys, levels, max_depth, first, shift, points):
    """Leaf containing each point (``LinearOctree.locate``).

    Parameters
    ----------
    lower, upper : array, shape (3,)
        The box.
    periodic : array of bool, shape (3,)
    leaf_keys : array of int64, shape (m,)
        Increasing Morton keys of the leaves.
    levels : array of uint8, shape (m,)
    max_depth : int
    first : array of int64, shape (8**l + 1,)
    shift : int
        The tree's directory (``LinearOctree.directory``).
    points : array, shape (k, 3)

    Returns
    -------
    indices : array of int64, shape (k,)
        Leaf index, -1 outside the box on a non-periodic axis, for a NaN or
        infinite periodic coordinate and in gaps.
    """
    return in_row_chunks(lambda start, stop: _locate(lower, upper, periodic, leaf_keys, levels, max_depth, first,
                                                     shift, points[start:stop]), len(points))


@njit(**JIT_OPTIONS)
def _locate(lower, upper, periodic, leaf_keys, levels, max_depth, first, shift, points):
    """Leaf of each point, -1 outside (:func:`locate_points` on one chunk), int64 (k,)."""
    n_cells = np.int64(1) << max_depth
    indices = np.empty(len(points), np.int64)
    for i in range(len(points)):
        indices[i] = -1
        c0 = _finest_cell(points[i, 0], lower[0], upper[0], periodic[0], n_cells)
        c1 = _finest_cell(points[i, 1], lower[1], upper[1], periodic[1], n_cells)
        c2 = _finest_cell(points[i, 2], lower[2], upper[2], periodic[2], n_cells)
        if c0 >= 0 and c1 >= 0 and c2 >= 0:
            indices[i] = _leaf_of(leaf_keys, levels, max_depth, _morton(c0, c1, c2), first, shift)
    return indices


def march_rays(lower, upper, periodic, leaf_keys, levels, max_depth, first, shift, starts, steps, label, count):
    """:meth:`octree_store.octree.LinearOctree.march` on the tree's arrays and directory (:func:`locate_points`).

    Each ray stops at its first sample in a labelled leaf: a ray leaving the
    marked image in a voxel or two costs those samples, not ``count``.
    """
    return in_row_chunks(lambda start, stop: _march_rays(lower, upper, periodic, leaf_keys, levels, max_depth, first,
                                                         shift, starts[start:stop], steps[start:stop], label, count),
                         len(starts))


@njit(**JIT_OPTIONS)
def _march_rays(lower, upper, periodic, leaf_keys, levels, max_depth, first, shift, starts, steps, label, count):
    """:func:`march_rays` on one chunk of rays."""
    n_cells = np.int64(1) << max_depth
    found = np.full(len(starts), -1, np.int64)
    hit = np.full(len(starts), -1, np.int64)
    for k in range(len(starts)):
        # Each sample lies a voxel from the last: the last leaf starts the next search.
        hint = np.int64(-1)
        for j in range(1, count + 1):
            c0 = _finest_cell(starts[k, 0] + j * steps[k, 0], lower[0], upper[0], periodic[0], n_cells)
            c1 = _finest_cell(starts[k, 1] + j * steps[k, 1], lower[1], upper[1], periodic[1], n_cells)
            c2 = _finest_cell(starts[k, 2] + j * steps[k, 2], lower[2], upper[2], periodic[2], n_cells)
            if c0 < 0 or c1 < 0 or c2 < 0:
                continue
            key = _morton(c0, c1, c2)
            leaf = (_leaf_near(leaf_keys, levels, max_depth, key, hint) if hint >= 0
                    else _leaf_of(leaf_keys, levels, max_depth, key, first, shift))
            if leaf < 0:
                continue
            hint = leaf
            if label[leaf] >= 0:
                found[k], hit[k] = j - 1, label[leaf]
                break
    return found, hit


@njit(**JIT_OPTIONS)
def _finest_cell(value, lower, upper, periodic, n_cells):
    """Cell at the finest level holding one coordinate, -1 outside: the float steps of the numpy formulation."""
    size = upper - lower
    offset = value - lower
    if periodic:
        # Floored modulo, as np.mod: the result takes the sign of the period.
        offset = offset % size
    unit = offset / size
    if not (unit >= 0.0 and unit <= 1.0):
        return -1
    # Clipping puts the closed upper face, and periodic values that round
    # up to the period, into the last cell.
    return np.int64(min(max(math.floor(unit * n_cells), 0.0), n_cells - 1.0))


@njit(**JIT_OPTIONS)
def _face_hits(leaf_keys, levels, coords, max_depth, periodic, first, stop):
    """The neighbour each leaf ``first:stop`` keeps through each of its six faces, -1 for none.

    A probe cell just outside the face centre lies in any neighbour as large
    as the leaf or larger; smaller neighbours find this leaf from their own
    side, and of two equal leaves only the one stepping up keeps the pair.

    Returns
    -------
    hits : array of int32, shape (stop - first, 6)
        Column ``2 * axis`` steps up along ``axis``, ``2 * axis + 1`` down
        (int32 halves the largest temporary of a depth-8 build's adjacency).
    """
    n_cells = np.int64(1) << max_depth
    hits = np.empty((stop - first, 6), np.int32)
    for leaf in range(first, stop):
        for column in range(6):
            hits[leaf - first, column] = -1
        shift = max_depth - np.int64(levels[leaf])
        extent = np.int64(1) << shift
        lowest = (coords[leaf, 0] << shift, coords[leaf, 1] << shift, coords[leaf, 2] << shift)
        for axis in range(3):
            for direction in range(2):
                probe = lowest[axis] + extent if direction == 0 else lowest[axis] - 1
                if periodic[axis]:
                    probe %= n_cells
                elif probe < 0 or probe >= n_cells:
                    continue
                middle = extent >> 1
                key = _morton(probe if axis == 0 else lowest[0] + middle, probe if axis == 1 else lowest[1] + middle,
                              probe if axis == 2 else lowest[2] + middle)
                hit = _leaf_near(leaf_keys, levels, max_depth, key, np.int64(leaf))
                if hit < 0 or hit == leaf:
                    continue
                if levels[hit] < levels[leaf] or (levels[hit] == levels[leaf] and direction == 0):
                    hits[leaf - first, 2 * axis + direction] = hit
    return hits


def face_pairs(leaf_keys, levels, coords, max_depth, periodic, face_units):
    """Pairs of leaves sharing a face patch, sorted, each once (``LinearOctree.face_adjacency``).

    Parameters
    ----------
    leaf_keys : array of int64, shape (m,)
    levels : array of uint8, shape (m,)
    coords : array of int64, shape (m, 3)
    max_depth : int
    periodic : array of bool, shape (3,)
    face_units : array of float, shape (3,)
        Area of the root box's faces normal to each axis: a leaf of level
        ``l`` has ``4**-l`` of it (computed here, not stored per leaf: three
        arrays of the leaves' size at depth 8).

    Returns
    -------
    pairs : array of int64, shape (e, 2)
        Lexicographically sorted, ``pairs[:, 0] < pairs[:, 1]``.
    axis : array of int8, shape (e,)
    contact_area : array of float, shape (e,)
        The smaller leaf's face area, summed over the two patches of leaves
        that touch on both sides of a periodic axis.
    """
    hits = in_row_chunks(lambda first, stop: _face_hits(leaf_keys, levels, coords, max_depth, periodic, first, stop),
                         len(leaf_keys))
    return _sorted_pairs(hits, levels, face_units)


@njit(**JIT_OPTIONS)
def _sorted_pairs(hits, levels, face_units):
    """:func:`face_pairs` from the face hits (int32 (m, 6)), the leaf levels and the root's face areas (3,)."""
    m = len(hits)
    # The pairs (low, high) found from low are at hand in low's row; those
    # found from high are bucketed by low, in increasing high since the
    # rows are read in order (a stable counting sort).
    start = np.zeros(m + 1, np.int64)
    n_hits = 0
    for leaf in range(m):
        for column in range(6):
            n_hits += hits[leaf, column] >= 0
            if 0 <= hits[leaf, column] < leaf:
                start[hits[leaf, column] + 1] += 1
    for leaf in range(m):
        start[leaf + 1] += start[leaf]
    n_up = n_hits - start[m]
    found_from = np.empty(start[m], np.int64)
    found_column = np.empty(start[m], np.int8)
    fill = np.empty(m, np.int64)
    for leaf in range(m):
        fill[leaf] = start[leaf]
    for leaf in range(m):
        for column in range(6):
            hit = hits[leaf, column]
            if 0 <= hit < leaf:
                found_from[fill[hit]], found_column[fill[hit]] = leaf, column
                fill[hit] += 1
    total = n_up + start[m]
    pairs = np.empty((total, 2), np.int64)
    axis = np.empty(total, np.int8)
    contact_area = np.empty(total)
    own = np.empty(6, np.int64)
    own_column = np.empty(6, np.int64)
    n = 0
    for leaf in range(m):
        n_own = 0
        for column in range(6):
            hit = hits[leaf, column]
            if hit > leaf:
                # Insertion into the (at most six) pairs found from this leaf, by high.
                at = n_own
                while at and own[at - 1] > hit:
                    own[at], own_column[at] = own[at - 1], own_column[at - 1]
                    at -= 1
                own[at], own_column[at] = hit, column
                n_own += 1
        i, j = 0, start[leaf]
        while i < n_own or j < start[leaf + 1]:
            if j == start[leaf + 1] or (i < n_own and own[i] <= found_from[j]):
                high, source, column = own[i], leaf, own_column[i]
                i += 1
            else:
                high, source, column = found_from[j], found_from[j], found_column[j]
                j += 1
            face_axis = column // 2
            # Scaling by a power of two is exact: the product of the leaf's edges.
            area = math.ldexp(face_units[face_axis], -2 * np.int64(levels[source]))
            if n and pairs[n - 1, 0] == leaf and pairs[n - 1, 1] == high:
                contact_area[n - 1] += area
                continue
            pairs[n, 0], pairs[n, 1] = leaf, high
            axis[n] = face_axis
            contact_area[n] = area
            n += 1
    return pairs[:n], axis[:n], contact_area[:n]


def cell_components(joints_of, centres, half_sizes, joint_lower, joint_upper, joint_periodic, leaf_keys, levels,
                    max_depth, first, shift, component):
    """Basic component that the centre and the corners of each workspace cell all map to, and their deepest leaf.

    The joint vectors of the nine points and ``LinearOctree.locate`` in the
    joint octree, chunk by chunk: the nine joint vectors of all cells are
    never stored at once.

    Parameters
    ----------
    joints_of : callable(centres, half_sizes) -> array, shape (k, 9, 3)
        The joint vectors at the centre and the corners of cells (the
        geometry's ``corner_joints``); NaN where there is none.
    centres, half_sizes : array, shape (m, 3)
        Workspace cells.
    joint_lower, joint_upper : array, shape (3,)
        Box of the joint octree.
    joint_periodic : array of bool, shape (3,)
        Its wrapping axes.
    leaf_keys, levels, max_depth, first, shift
        Its leaves and directory (:func:`locate_points`).
    component : array of int, shape (n,)
        Basic component of each joint leaf, -1 on the marked image.

    Returns
    -------
    label : array of int64, shape (m,)
        The common component, -1 where the nine points disagree.
    deepest : array of int64, shape (m,)
        The deepest level of a labelled joint leaf among the nine, 0 if none.
    """
    return in_row_chunks(lambda start, stop: _cell_components(
        joints_of(centres[start:stop], half_sizes[start:stop]), joint_lower, joint_upper, joint_periodic,
        leaf_keys, levels, max_depth, first, shift, component), len(centres))


@njit(**JIT_OPTIONS)
def _cell_components(joints, joint_lower, joint_upper, joint_periodic, leaf_keys, levels, max_depth, first, shift,
                     component):
    """:func:`cell_components` on one chunk of cells, their nine joint vectors ``joints`` (k, 9, 3)."""
    n_cells = np.int64(1) << max_depth
    m = len(joints)
    label = np.empty(m, np.int64)
    deepest = np.empty(m, np.int64)
    for cell in range(m):
        centre_label = np.int64(-1)
        agree = True
        deep = np.int64(0)
        # The corners' joint vectors lie near the centre's: its leaf starts their searches.
        hint = np.int64(-1)
        for point in range(9):
            c0 = _finest_cell(joints[cell, point, 0], joint_lower[0], joint_upper[0], joint_periodic[0], n_cells)
            c1 = _finest_cell(joints[cell, point, 1], joint_lower[1], joint_upper[1], joint_periodic[1], n_cells)
            c2 = _finest_cell(joints[cell, point, 2], joint_lower[2], joint_upper[2], joint_periodic[2], n_cells)
            leaf = -1
            if c0 >= 0 and c1 >= 0 and c2 >= 0:
                key = _morton(c0, c1, c2)
                leaf = (_leaf_near(leaf_keys, levels, max_depth, key, hint) if hint >= 0
                        else _leaf_of(leaf_keys, levels, max_depth, key, first, shift))
            if point == 0:
                hint = leaf
            here = component[leaf] if leaf >= 0 else -1
            if point == 0:
                centre_label = here
            agree = agree and here == centre_label
            if here >= 0:
                deep = max(deep, np.int64(levels[leaf]))
        label[cell] = centre_label if agree else -1
        deepest[cell] = deep
    return label, deepest


@njit(**JIT_OPTIONS)
def number_roots(roots, selected):
    """Components numbered 0..k-1 by their smallest node, -1 off ``selected``.

    A component with a selected node must consist of selected nodes only.

    Parameters
    ----------
    roots : array of int64, shape (n,)
        Smallest node of each node's component (:func:`component_roots`).
    selected : array of bool, shape (n,)

    Returns
    -------
    labels : array of int64, shape (n,)
        The number of a node's root among the selected roots up to it.
    """
    rank = np.empty(len(roots), np.int64)
    count = 0
    for node in range(len(roots)):
        if selected[node] and roots[node] == node:
            count += 1
        rank[node] = count - 1
    labels = np.empty(len(roots), np.int64)
    for node in range(len(roots)):
        labels[node] = rank[roots[node]] if selected[node] else -1
    return labels


@njit(**JIT_OPTIONS)
def component_roots(n_nodes, pairs, mask, values):
    """Smallest node of each node's connected component (``labels._roots``), by union-find.

    Only the edges whose two nodes are in ``mask`` and have equal rows of
    ``values`` join: filtering here, edge by edge, spares the copies of the
    edge list a filter in numpy makes (a few hundred MB at depth 8).

    A root always hooks onto the smaller of two roots, so ``parent[i] <= i``
    throughout and each root is the smallest node of its component; one
    pass in increasing order then flattens every path.

    Parameters
    ----------
    n_nodes : int
    pairs : array of int64, shape (e, 2)
        Edges.
    mask : array of bool, shape (n_nodes,)
    values : array of int64, shape (n_nodes, k)

    Returns
    -------
    roots : array of int64, shape (n_nodes,)
    """
    parent = np.arange(n_nodes)
    for edge in range(len(pairs)):
        a, b = pairs[edge, 0], pairs[edge, 1]
        if not (mask[a] and mask[b]):
            continue
        same = True
        for column in range(values.shape[1]):
            same = same and values[a, column] == values[b, column]
        if not same:
            continue
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        while parent[b] != b:
            parent[b] = parent[parent[b]]
            b = parent[b]
        if a < b:
            parent[b] = a
        elif b < a:
            parent[a] = b
    for node in range(n_nodes):
        parent[node] = parent[parent[node]]
    return parent


@njit(**JIT_OPTIONS)
def neighbour_lists(n_nodes, pairs):
    """Both ends of each undirected edge as lists of neighbours per node (CSR), by a counting sort.

    Parameters
    ----------
    n_nodes : int
    pairs : array of int64, shape (e, 2)
        Edges.

    Returns
    -------
    start : array of int64, shape (n_nodes + 1,)
        The neighbours of node ``i`` are ``neighbour[start[i]:start[i + 1]]``.
    neighbour : array of int32, shape (2 e,)
        In edge order for each node; 32 bits halve the largest array of a
        depth-8 growth.
    """
    start = np.zeros(n_nodes + 1, np.int64)
    for edge in range(len(pairs)):
        start[pairs[edge, 0] + 1] += 1
        start[pairs[edge, 1] + 1] += 1
    for node in range(n_nodes):
        start[node + 1] += start[node]
    fill = start[:-1].copy()
    neighbour = np.empty(2 * len(pairs), np.int32)
    for edge in range(len(pairs)):
        a, b = pairs[edge, 0], pairs[edge, 1]
        neighbour[fill[a]] = b
        fill[a] += 1
        neighbour[fill[b]] = a
        fill[b] += 1
    return start, neighbour


@njit(**JIT_OPTIONS)
def open_offers(start, neighbour, frontier, labels):
    """The offers of one round of region growth: each unlabelled neighbour of a frontier node, with its label.

    Parameters
    ----------
    start, neighbour : arrays of int64 and int32
        The graph (:func:`neighbour_lists`).
    frontier : array of int64, shape (f,)
        The nodes labelled in the round before.
    labels : array of int64, shape (n,)
        -1 for unlabelled nodes.

    Returns
    -------
    nodes : array of int32, shape (k,)
        The unlabelled neighbours, in the order of the frontier and of each node's neighbours.
    offered : array of int64, shape (k,)
        The label of the frontier node each offer comes from.
    """
    total = 0
    for f in range(len(frontier)):
        for edge in range(start[frontier[f]], start[frontier[f] + 1]):
            total += labels[neighbour[edge]] < 0
    nodes = np.empty(total, np.int32)
    offered = np.empty(total, np.int64)
    at = 0
    for f in range(len(frontier)):
        node = frontier[f]
        for edge in range(start[node], start[node + 1]):
            if labels[neighbour[edge]] < 0:
                nodes[at], offered[at] = neighbour[edge], labels[node]
                at += 1
    return nodes, offered


@njit(**JIT_OPTIONS)
def spread_through(start, neighbour, nodes, reach, steps):
    """Sets of seeds spread through some nodes, one face step a round, all nodes at once.

    Parameters
    ----------
    start, neighbour : arrays of int64 and int32
        The graph (:func:`neighbour_lists`); it must hold every edge of ``nodes``.
    nodes : array of int64, shape (g,)
        The nodes a set may spread into.
    reach : array of bool, shape (n, p)
        Whether each node is in each of ``p`` sets at the start.
    steps : int
        Rounds; in each, each of ``nodes`` joins every set one of its
        neighbours was in after the round before.

    Returns
    -------
    reach : array of bool, shape (n, p)
        The sets after the last round.
    """
    current = reach.copy()
    joined = reach.copy()
    for _ in range(steps):
        for i in range(len(nodes)):
            node = nodes[i]
            for edge in range(start[node], start[node + 1]):
                other = neighbour[edge]
                for s in range(current.shape[1]):
                    if current[other, s]:
                        joined[node, s] = True
        for i in range(len(nodes)):
            for s in range(current.shape[1]):
                current[nodes[i], s] = joined[nodes[i], s]
    return current


@njit(**JIT_OPTIONS)
def values_by_label(labels, values):
    """``labels.first_of`` in one pass, its arguments and result: the last node's value of each label,
    as numpy's scatter gives, 0 for a label no node has; ``labels`` of int64.
    """
    count = 0
    for i in range(len(labels)):
        count = max(count, labels[i] + 1)
    by_label = np.zeros(count, values.dtype)
    for i in range(len(labels)):
        if labels[i] >= 0:
            by_label[labels[i]] = values[i]
    return by_label


@njit(**JIT_OPTIONS)
def take_smallest_offers(nodes, offered, labels):
    """The accepted offers of one round of region growth taken: each node the smallest label offered to it.

    Parameters
    ----------
    nodes : array of int32, shape (k,)
        Unlabelled nodes (:func:`open_offers`), some several times.
    offered : array of int64, shape (k,)
        The label offered to each, non-negative.
    labels : array of int64, shape (n,)
        Updated in place.

    Returns
    -------
    labelled : array of int32, shape (u,)
        The distinct nodes, in the order of their first offer.
    """
    labelled = np.empty(len(nodes), np.int32)
    count = 0
    for i in range(len(nodes)):
        node = nodes[i]
        # A node is unlabelled until its first offer of the round.
        if labels[node] < 0:
            labelled[count] = node
            count += 1
            labels[node] = offered[i]
        elif offered[i] < labels[node]:
            labels[node] = offered[i]
    return labelled[:count]


@njit(**JIT_OPTIONS)
def refine_leaves(levels, coords, keys, mask, max_depth):
    """``LinearOctree.refine``: each masked leaf replaced by its eight children, in key order.

    Child ``j`` is offset by bit ``i`` of ``j`` along axis ``i`` and keyed
    ``j * 8**(max_depth - level)`` after its parent, so the leaves stay
    sorted; in one pass, without the temporaries of the numpy formulation
    (a few per leaf of a depth-8 tree, for each of a build's splits).

    Parameters
    ----------
    levels : array of uint8, shape (m,)
    coords : array of int64, shape (m, 3)
    keys : array of int64, shape (m,)
    mask : array of bool, shape (m,)
    max_depth : int

    Returns
    -------
    levels, coords, keys : arrays of the refined tree, shapes (m_new,), (m_new, 3), (m_new,)
    parent : array of int64, shape (m_new,)
        The leaf each new leaf is or came from.
    """
    m = len(levels)
    total = m + 7 * np.int64(mask.sum())
    new_levels = np.empty(total, np.uint8)
    new_coords = np.empty((total, 3), np.int64)
    new_keys = np.empty(total, np.int64)
    parent = np.empty(total, np.int64)
    at = 0
    for leaf in range(m):
        if not mask[leaf]:
            new_levels[at] = levels[leaf]
            for axis in range(3):
                new_coords[at, axis] = coords[leaf, axis]
            new_keys[at] = keys[leaf]
            parent[at] = leaf
            at += 1
            continue
        level = np.int64(levels[leaf]) + 1
        span = np.int64(1) << (3 * (max_depth - level))
        for child in range(8):
            new_levels[at] = level
            for axis in range(3):
                new_coords[at, axis] = 2 * coords[leaf, axis] + ((child >> axis) & 1)
            new_keys[at] = keys[leaf] + child * span
            parent[at] = leaf
            at += 1
    return new_levels, new_coords, new_keys, parent


_NO_LABEL = np.iinfo(np.int32).max


def two_labels_near(labels, radius):
    """Whether the box of ``2 * radius + 1`` voxels around each voxel holds two different labels.

    What ``scipy.ndimage.maximum_filter`` and ``minimum_filter`` of size
    ``2 * radius + 1`` (the grid's outside holding no label) say where they
    differ, with the two filters fused in one pass per axis and without the
    GIL: the callers run several of them on the cores at once.

    Parameters
    ----------
    labels : array of int32, shape (nx, ny, nz)
        A label >= 0, or -1 for none.
    radius : int

    Returns
    -------
    array of bool, shape (nx, ny, nz)
    """
    return _two_labels_near(np.ascontiguousarray(labels, dtype=np.int32), np.int64(radius))


@njit(**JIT_OPTIONS)
def _two_labels_near(labels, radius):
    """:func:`two_labels_near`: the box filter one axis after the other, the innermost loop along contiguous rows.

    Element loops only, no slice assignments: numba compiles those into
    broadcasting code several times slower to compile.
    """
    nx, ny, nz = labels.shape
    high, low = np.empty_like(labels), np.empty_like(labels)
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                hi, lo = np.int32(-1), np.int32(_NO_LABEL)
                for q in range(max(k - radius, 0), min(k + radius + 1, nz)):
                    hi = max(hi, labels[i, j, q])
                    if labels[i, j, q] >= 0:
                        lo = min(lo, labels[i, j, q])
                high[i, j, k], low[i, j, k] = hi, lo
    plane_high, plane_low = np.empty((ny, nz), np.int32), np.empty((ny, nz), np.int32)
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                plane_high[j, k], plane_low[j, k] = high[i, j, k], low[i, j, k]
        for j in range(ny):
            for k in range(nz):
                high[i, j, k], low[i, j, k] = -1, _NO_LABEL
            for q in range(max(j - radius, 0), min(j + radius + 1, ny)):
                for k in range(nz):
                    high[i, j, k] = max(high[i, j, k], plane_high[q, k])
                    low[i, j, k] = min(low[i, j, k], plane_low[q, k])
    near = np.empty(labels.shape, np.bool_)
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                plane_high[j, k], plane_low[j, k] = -1, _NO_LABEL
        for q in range(max(i - radius, 0), min(i + radius + 1, nx)):
            for j in range(ny):
                for k in range(nz):
                    plane_high[j, k] = max(plane_high[j, k], high[q, j, k])
                    plane_low[j, k] = min(plane_low[j, k], low[q, j, k])
        for j in range(ny):
            for k in range(nz):
                near[i, j, k] = plane_high[j, k] >= 0 and plane_low[j, k] != plane_high[j, k]
    return near


@njit(**JIT_OPTIONS)
def _box_intervals(lower, upper, low, period, row, intervals, counts):
    """One box's one or two intervals on each axis, in ``intervals`` (3, 2, 2) and ``counts`` (3,); its number of
    pieces, 0 for a box with a NaN bound."""
    for axis in range(3):
        if not (math.isfinite(lower[row, axis]) and math.isfinite(upper[row, axis])):
            return 0
    pieces = 1
    for axis in range(3):
        lo, hi = lower[row, axis], upper[row, axis]
        counts[axis] = 1
        if math.isfinite(period[axis]):
            # A crank turning freely spans one period, so its seam is its upper limit.
            seam = low[axis] + period[axis]
            full = hi - lo >= period[axis]
            shift = np.floor((lo - low[axis]) / period[axis]) * period[axis]
            lo, hi = lo - shift, hi - shift
            if full:
                lo, hi = low[axis], seam
            if hi > seam:
                intervals[axis, 1, 0], intervals[axis, 1, 1] = low[axis], hi - period[axis]
                hi = seam
                counts[axis] = 2
        intervals[axis, 0, 0], intervals[axis, 0, 1] = lo, hi
        pieces *= counts[axis]
    return pieces


def periodic_voxel_ranges(lower, upper, low, period, size, top):
    """:func:`octree_store.joint_space._piece_ranges`: the :func:`voxel_ranges` of the finite boxes cut at the
    seams into pieces, and the box of each piece.

    On each axis of finite ``period`` a box is shifted by whole periods to
    start in ``[low, low + period)`` (one as wide as the period takes all of
    it), and the part beyond that seam is a second interval from ``low``; a
    box's pieces are the products of its intervals, next to each other.
    Returns ``first, last`` int64 (k, 3), ``hit`` bool (k,) and ``owner``
    (k,), the boxes in chunks of rows on all cores, in order.
    """
    def chunk(start, stop):
        first, last, hit, owner = _periodic_voxel_ranges(lower[start:stop], upper[start:stop], low, period, size,
                                                         top)
        return first, last, hit, owner + start
    return in_row_chunks(chunk, len(lower))


@njit(**JIT_OPTIONS)
def _periodic_voxel_ranges(lower, upper, low, period, size, top):
    """:func:`periodic_voxel_ranges` on one chunk of boxes.

    Two passes, one to count the pieces and one to write them, each finding
    the intervals again: cheaper than storing them.
    """
    intervals = np.empty((3, 2, 2))
    counts = np.empty(3, dtype=np.int64)
    total = 0
    for row in range(lower.shape[0]):
        total += _box_intervals(lower, upper, low, period, row, intervals, counts)
    first, last = np.empty((total, 3), dtype=np.int64), np.empty((total, 3), dtype=np.int64)
    hit = np.empty(total, dtype=np.bool_)
    owner = np.empty(total, dtype=np.int64)
    at = 0
    for row in range(lower.shape[0]):
        if not _box_intervals(lower, upper, low, period, row, intervals, counts):
            continue
        for i in range(counts[0]):
            for j in range(counts[1]):
                for k in range(counts[2]):
                    hit[at] = (_voxel_range_on(intervals[0, i, 0], intervals[0, i, 1], low, size, top, first, last,
                                               at, 0)
                               & _voxel_range_on(intervals[1, j, 0], intervals[1, j, 1], low, size, top, first,
                                                 last, at, 1)
                               & _voxel_range_on(intervals[2, k, 0], intervals[2, k, 1], low, size, top, first,
                                                 last, at, 2))
                    owner[at] = row
                    at += 1
    return first, last, hit, owner


@njit(**JIT_OPTIONS)
def _voxel_range_on(lo, hi, low, size, top, first, last, row, axis):
    """The first and last voxel of ``[lo, hi]`` on one axis into ``first, last`` (k, 3) at ``row``, clipped to
    ``[0, top]``, and whether the interval meets the grid there."""
    a = np.int64(np.floor((lo - low[axis]) / size[axis]))
    b = np.int64(np.floor((hi - low[axis]) / size[axis]))
    first[row, axis], last[row, axis] = min(max(a, 0), top), min(max(b, 0), top)
    return b >= 0 and a <= top


def voxel_ranges(lower, upper, low, size, top):
    """:func:`octree_store.joint_space._voxel_range`: each box's first and last voxel (clipped to ``[0, top]``)
    and whether it meets the grid, int64 (k, 3) twice and bool (k,), in chunks of rows on all cores."""
    return in_row_chunks(lambda start, stop: _voxel_ranges(lower[start:stop], upper[start:stop], low, size, top),
                         len(lower))


@njit(**JIT_OPTIONS)
def _voxel_ranges(lower, upper, low, size, top):
    """:func:`voxel_ranges` on one chunk of boxes."""
    k = lower.shape[0]
    first, last = np.empty((k, 3), dtype=np.int64), np.empty((k, 3), dtype=np.int64)
    hit = np.empty(k, dtype=np.bool_)
    for row in range(k):
        meets = True
        for axis in range(3):
            meets &= _voxel_range_on(lower[row, axis], upper[row, axis], low, size, top, first, last, row, axis)
        hit[row] = meets
    return first, last, hit


@njit(**JIT_OPTIONS)
def covered_voxels(first, last, hit, n):
    """Voxels of an ``n**3`` grid that boxes touch, from their voxel ranges (:func:`voxel_ranges`, clipped to the
    grid) and whether each meets it.

    A difference array, +-1 at the corners of each box's voxel range, and
    a running sum along each axis in place give every voxel's coverage
    count.
    """
    diff = np.zeros((n + 1, n + 1, n + 1), dtype=np.int32)
    for box in range(first.shape[0]):
        if not hit[box]:
            continue
        for corner in range(8):
            i = last[box, 0] + 1 if corner & 1 else first[box, 0]
            j = last[box, 1] + 1 if corner & 2 else first[box, 1]
            k = last[box, 2] + 1 if corner & 4 else first[box, 2]
            diff[i, j, k] += -1 if ((corner & 1) + (corner >> 1 & 1) + (corner >> 2 & 1)) % 2 else 1
    # Plain loops, not array expressions on views: the same speed, and a
    # fraction of the compile time.
    covered = np.empty((n, n, n), dtype=np.bool_)
    for i in range(n + 1):
        for j in range(n + 1):
            for k in range(1, n + 1):
                diff[i, j, k] += diff[i, j, k - 1]
    for i in range(n + 1):
        for j in range(1, n + 1):
            for k in range(n + 1):
                diff[i, j, k] += diff[i, j - 1, k]
    for i in range(1, n + 1):
        for j in range(n):
            for k in range(n):
                diff[i, j, k] += diff[i - 1, j, k]
    for i in range(n):
        for j in range(n):
            for k in range(n):
                covered[i, j, k] = diff[i, j, k] > 0
    return covered


@njit(**JIT_OPTIONS)
def touch_sorted(first, last, hit, n, voxels):
    """:func:`octree_store.joint_space.touched_voxels` on sorted voxel indices, each box's voxel range walked in place.

    The contacts of all boxes are never stored: at depth 8 they number in
    the hundreds of millions.
    """
    touched = np.zeros(len(voxels), np.bool_)
    touching = np.zeros(len(first), np.bool_)
    for box in range(len(first)):
        if not hit[box]:
            continue
        for i in range(first[box, 0], last[box, 0] + 1):
            for j in range(first[box, 1], last[box, 1] + 1):
                row = (i * n + j) * n
                # The voxels of one (i, j) row of the box are consecutive indices: one search, then a walk.
                at = _first_at_least(voxels, row + first[box, 2])
                while at < len(voxels) and voxels[at] <= row + last[box, 2]:
                    touched[at] = True
                    touching[box] = True
                    at += 1
    return touched, touching


@njit(**JIT_OPTIONS)
def _first_at_least(values, value):
    """``np.searchsorted(values, value)`` on increasing values, by bisection (far less to compile)."""
    low, high = 0, len(values)
    while low < high:
        middle = (low + high) >> 1
        if values[middle] < value:
            low = middle + 1
        else:
            high = middle
    return low


@njit(**JIT_OPTIONS)
def walk_segments(lower, upper, periodic, leaf_keys, levels, max_depth, first, shift, starts, ends, count, code,
                  verdict):
    """Straight segments walked through the leaves, each up to its first sample in a refused leaf.

    Segment ``k`` is sampled at ``starts[k] + (j / count[k]) * (ends[k] - starts[k])``,
    ``j = 0..count[k]`` (``LinearOctree.walk_segments``): every 64th sample
    first, then every 8th, then the rest, so that a refused stretch anywhere
    ends the walk early.  A sample in no leaf, or in a leaf of verdict 0,
    refuses its segment; a sample in a leaf of verdict 2 is collected for
    the caller to check.

    Returns
    -------
    refused : array of bool, shape (k,)
    checks : array of int64, shape (m,)
        The segment of each collected sample, of segments not refused.
    points : array, shape (m, 3)
        The collected samples.
    """
    n_cells = np.int64(1) << max_depth
    refused = np.zeros(len(starts), np.bool_)
    checks = np.empty(64, np.int64)
    points = np.empty((64, 3))
    kept = 0
    for k in range(len(starts)):
        mine = kept
        for stride in (64, 8, 1):
            for j in range(0, count[k] + 1, stride):
                if stride < 64 and j % (8 * stride) == 0:
                    continue  # walked in the round before
                t = j / count[k]
                x = starts[k, 0] + t * (ends[k, 0] - starts[k, 0])
                y = starts[k, 1] + t * (ends[k, 1] - starts[k, 1])
                z = starts[k, 2] + t * (ends[k, 2] - starts[k, 2])
                c0 = _finest_cell(x, lower[0], upper[0], periodic[0], n_cells)
                c1 = _finest_cell(y, lower[1], upper[1], periodic[1], n_cells)
                c2 = _finest_cell(z, lower[2], upper[2], periodic[2], n_cells)
                leaf = -1
                if c0 >= 0 and c1 >= 0 and c2 >= 0:
                    leaf = _leaf_of(leaf_keys, levels, max_depth, _morton(c0, c1, c2), first, shift)
                found = verdict[code[leaf]] if leaf >= 0 else 0
                if found == 0:
                    refused[k] = True
                    break
                if found == 2:
                    if kept == len(checks):
                        grown, grown_points = np.empty(2 * kept, np.int64), np.empty((2 * kept, 3))
                        grown[:kept], grown_points[:kept] = checks, points
                        checks, points = grown, grown_points
                    checks[kept] = k
                    points[kept, 0], points[kept, 1], points[kept, 2] = x, y, z
                    kept += 1
            if refused[k]:
                kept = mine  # its samples need no check
                break
    return refused, checks[:kept].copy(), points[:kept].copy()


@njit(**JIT_OPTIONS)
def kept_children(centres, half_sizes, keep, corner_signs):
    """The centres and half sizes, (k, 3) each, of the children ``keep`` (m, 8) bool marks of cells (m, 3), in
    order of cell then child: ``centre + corner_signs[child] * half / 2``, the floats numpy's gather gives.

    One pass, no index arrays: numpy's nonzero and gathers over the 3-RRR's eight million children took
    seconds.
    """
    m = keep.shape[0]
    n = 0
    for cell in range(m):
        for child in range(8):
            n += keep[cell, child]
    children, child_half = np.empty((n, 3)), np.empty((n, 3))
    row = 0
    for cell in range(m):
        for child in range(8):
            if keep[cell, child]:
                for axis in range(3):
                    half = half_sizes[cell, axis] / 2
                    child_half[row, axis] = half
                    children[row, axis] = centres[cell, axis] + corner_signs[child, axis] * half
                row += 1
    return children, child_half
