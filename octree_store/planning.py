"""Path planning between two poses of an analysed manipulator (docs/design.md sections 2 and 4).

:func:`plan` decides the case of a start/goal pair from the analysis labels,
searches a path on the workspace octree, smooths and discretises it, and
verifies it by FK continuation along its joint path.  :func:`direct_joint_motion`
shows what a straight joint-space interpolation really does.

Cases
-----
0. A pose is outside the workspace, or the two lie in different workspace
   components: no path.
1. Different aspects: the path crosses the singular surface ``det A = 0``
   exactly once.
2. Same aspect, no uniqueness domain holds both: a non-singular change of
   assembly mode, crossing characteristic surfaces.
3. Some uniqueness domain holds both: a path within it exists and is
   returned.  This does not mean that the straight joint motion
   IK(start) -> IK(goal) arrives: the domains are connected transversals of
   the gluing graph, not closed under continuation, and that motion can
   leave the domain through a characteristic surface (every answer carries
   ``direct_joint_motion``, which says what it does).

A pose and its same-aspect FK sibling (same joint values within
``START_TOLERANCE * L``, same det A sign, poses more than ``1e-6 L`` apart)
are case 2 whatever the labels say: IK is one-to-one on a uniqueness domain,
so no domain holds both.

The labels are those of :meth:`Analysis.classify_arrays` (which gives a pose
in a boundary leaf point labels); a label still missing is taken from the
nearest labelled leaf.  Either way the reason says so.

Search
------
The search runs on the leaf face-adjacency graph (built once per analysis
and cached, bounded), with edge costs in the metric
``sqrt(dx^2 + dy^2 + (L dphi)^2)`` (``dphi`` wrapped,
``L = geometry.characteristic_length``) between leaf centres.  The allowed
leaves are

- case 3: the leaves of the domain's basic regions plus the unlabelled
  leaves of the same aspect (the bands on the characteristic surfaces);
- case 2: every leaf of the aspect;
- case 1: the start's aspect up to one singular leaf (``sign == 0``, inside
  the workspace, with face neighbours in both aspects), then the goal's
  aspect.  The crossing leaf minimises the sum of the two (coarse) graph
  distances.

Where that set does not join the two poses (a domain whose regions touch
only through leaves that straddle the joint limits), the search tries again
with the *limit band* added: leaves of constant det sign that straddle the
limits and whose centre is in the workspace.  Failing that, a case-3 path
may leave the domain through its aspect, and the reason says so.

Most leaves of a fine analysis sit at the deepest level, so the face graph
is close to a fine grid, on which A* with the (admissible) metric heuristic
expands a large share of the leaves: measured at depth 6, thousands of
expansions and 60-600 ms per search in pure Python (heapq).  The search is
therefore hierarchical, in compiled code (``scipy.sparse.csgraph``):

1. coarse nodes are the connected pieces of one label (a basic region, the
   band of an aspect, the singular leaves, a limit band) inside one block of
   the octree (``_BLOCK_LEVELS`` levels above the finest); an allowed set is
   a union of labels, hence of coarse nodes; Dijkstra on the coarse graph
   gives a corridor of coarse nodes;
2. Dijkstra on the leaves of the corridor gives the leaf path (the corridor
   is connected, so it always holds one).

A start or goal whose leaf is not allowed enters the allowed set at its
nearest allowed leaf in the connected piece that both ends reach.  A
polyline through the centres of face-adjacent leaves lies in those leaves
(the segment between two such centres crosses their shared face patch).

Smoothing and discretisation
----------------------------
Greedy shortcuts replace sub-paths by straight segments whose samples
(spaced at most half the finest leaf along every axis, and including the
final discretisation points) are all valid: in an allowed leaf, or in an
unlabelled leaf with the joint vector within the limits and det A of the
aspect's sign.  The result is cut into pieces of at most ``max_step`` in the
metric (default: half the smallest edge of the finest leaves, in the
metric).  Near the singular surface the steps shrink to a quarter of the
estimated distance to it (``|det A| / |grad det A|``), down to a sixteenth of
the step (or of ``1e-3 L``, whichever is smaller): there the joint-space
chord between two points could otherwise leave the FK branch the path lies
on.  A point that bulges out of the joint limits between two workspace
points is moved back in by a least-norm step.

For case 1 the crossing is built along the kernel of ``A`` at the singular
pose (Nenchev et al.'s singularity-consistent condition): the path reaches
the singular pose and leaves it along ``ker A``.  Where that is not
possible (near a cusp the kernel is tangent to the surface) the path
crosses along its own direction, and the response says so.

Events
------
Crossing a characteristic surface changes ``n``, the number of FK solutions
of IK(X) in X's aspect (same det A sign), by one.  ``n`` is computed at every
path point; each unit change between two points is one crossing, inserted
as a path point between them.  Where the labels change (basic region within
the aspect, or joint-space basic component) but ``n`` does not, those steps
are sampled four times finer, to catch two crossings within one step.  The
singular crossing is one ``singularity`` event.

Verification
------------
The joint path is IK of every point.  Every joint vector must be within the
limits.  FK continuation (:func:`kinematics.track_assembly_mode`, each step
of the joint path split into sub-steps of at most one joint-space voxel,
with a jump bound of four sub-step lengths) must carry every path point to
the next one, with ``det A`` keeping its sign; chained, this is the
continuation from the start pose, and it ends at the goal.  The steps run as
one batch (one track per step of the path, each from the path's exact
pose), which is the same continuation as a single track from the start:
each sub-track's end, polished by Newton's method to full precision, lies
within ``1e-7 L`` of the next point, where Newton's method converges to the
same solution.  For case 1, both sides of the
crossing are tracked that way; at the crossing, the joint vector alone
cannot tell the two merging branches apart (the joint path touches the
singular image and turns back), so the branch is the one the
singularity-consistent motion selects: the check is that the crossing pose
is singular, the poses either side are one step away with opposite det A
signs, and det A changes sign exactly once along the path.  ``verified`` is
True only when all of these hold.
"""
from __future__ import annotations

import math
import weakref
from collections import OrderedDict

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components, dijkstra

from kinematics.geometry import finite_array
from kinematics.tracking import START_TOLERANCE
from kinematics import (det_a, inverse_kinematics, jacobian_matrices, newton_polish, normalized_det_a,
                        same_aspect_counts, track_assembly_mode, track_joint_path, within_limits)

__all__ = ["plan", "direct_joint_motion", "pose_distance", "planning_graph",
           "DEFAULT_STEP_FRACTION", "MIN_STEP_FRACTION", "MAX_PATH_POINTS"]

INSIDE = 1

DEFAULT_STEP_FRACTION = 0.5
"""Default ``max_step``: this share of the smallest edge of the finest leaves, in the metric."""

MIN_STEP_FRACTION = 1e-3
"""Smallest accepted ``max_step``, as a share of the characteristic length L."""

MAX_PATH_POINTS = 100_000
"""Largest discretised path: a path that would need more points fails (verified False)."""

_CACHE_SIZE = 2
_MAX_SUBSTEPS = 4
_BLOCK_LEVELS = 3        # coarse blocks sit this many levels above the finest
_CROSSING_TRIES = 3
_SHORTCUT_REFINE = 8     # candidates tried between two rungs of the shortcut ladder
_EVENT_POINTS = 200      # at most this many path steps sampled finer for events
_NEAR_SINGULAR = 0.25    # near the singular surface, steps of at most this share of the distance to it
_NEAR_SINGULAR_SPLIT = 16  # ... but no smaller than this share of the step
_ARRIVAL = 1e-7          # arrival tolerance of the verification, times L
_GOAL_TOLERANCE = 1e-6   # "equals the goal", times L
_SINGULAR = 1e-6         # largest |normalized det A| of a crossing pose
_NENCHEV = ("Crossing the singular surface is feasible only under Nenchev et al.'s "
            "singularity-consistent condition: at the crossing the platform velocity must lie "
            "along the kernel of A.")


# --------------------------------------------------------------------------
# The metric.

def _wrap(values, period):
    return (values + period / 2) % period - period / 2


def _metric(a, b, length, period):
    """``sqrt(dx^2 + dy^2 + (L dphi)^2)`` between rows of a and b, dphi wrapped."""
    d = np.asarray(b, float) - np.asarray(a, float)
    dphi = _wrap(d[..., 2], period)
    return np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2 + (length * dphi) ** 2)


def pose_distance(geometry, a, b):
    """Distance of poses in the planning metric (phi wrapped), over the last axis."""
    return _metric(a, b, geometry.characteristic_length, 2 * np.pi)


def _near(point, reference, period):
    """Point with phi moved by whole periods next to reference's phi."""
    out = np.array(point, float)
    out[2] = reference[2] + _wrap(out[2] - reference[2], period)
    return out


def _unwrap(points, period):
    points = np.array(points, dtype=float)
    if len(points) > 1:
        steps = _wrap(np.diff(points[:, 2]), period)
        points[1:, 2] = points[0, 2] + np.cumsum(steps)
    return points


# --------------------------------------------------------------------------
# The graph, once per analysis.

class _Graph:
    """Leaf adjacency, coarse graph and label masks of one analysis."""

    def __init__(self, analysis):
        tree = analysis.tree
        labels = analysis.labels
        self.geometry = analysis.geometry
        self.depth = int(analysis.depth)
        self.joint_space = analysis.joint_space
        self.tree = tree
        self.n = n = tree.n_leaves
        self.length = float(analysis.geometry.characteristic_length)
        self.period = float(tree.upper[2] - tree.lower[2])
        self.centres = tree.centers()
        self.half = tree.half_sizes()
        pairs, _, _ = tree.face_adjacency()
        weights = _metric(self.centres[pairs[:, 0]], self.centres[pairs[:, 1]], self.length, self.period)
        # Zero weights would vanish from the sparse matrix.
        weights = np.maximum(weights, 1e-12)
        rows = np.concatenate([pairs[:, 0], pairs[:, 1]])
        cols = np.concatenate([pairs[:, 1], pairs[:, 0]])
        order = np.argsort(rows, kind="stable")
        indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=n))])
        self.matrix = csr_matrix((np.concatenate([weights, weights])[order], cols[order], indptr), shape=(n, n))
        self.indices, self.indptr = self.matrix.indices, self.matrix.indptr
        del pairs, rows, cols, order, weights

        self.workspace = np.asarray(labels["workspace"])
        self.sign = np.asarray(labels["sign"]).astype(np.int64)
        self.component = np.asarray(labels["component"]).astype(np.int64)
        self.aspect = np.asarray(labels["aspect"]).astype(np.int64)
        self.region = np.asarray(labels["basic_region"]).astype(np.int64)
        self.inside = self.workspace == INSIDE
        self.singular = self.inside & (self.sign == 0)
        self.n_aspects = int(self.aspect.max()) + 1 if (self.aspect >= 0).any() else 0
        self.aspect_sign = np.zeros(self.n_aspects, np.int64)
        has = self.aspect >= 0
        self.aspect_sign[self.aspect[has]] = self.sign[has]
        self.membership = np.asarray(analysis.membership, bool)
        counts = getattr(analysis, "aspect_counts", None)
        self.aspect_counts = None if counts is None else np.asarray(counts, np.int64)
        # det sign -> aspect, where one aspect has that sign (else -1: n comes from FK).
        self._sign_aspect = np.full(3, -1, np.int64)
        for sign in (-1, 1):
            mine = np.nonzero(self.aspect_sign == sign)[0]
            if len(mine) == 1:
                self._sign_aspect[sign + 1] = mine[0]
        self.region_aspect = np.asarray(analysis.regions["aspect"]).astype(np.int64)
        self.n_regions = len(self.region_aspect)

        finest = int(tree.levels.max())
        self.finest_half = (tree.upper - tree.lower) * 0.5 ** (finest + 1)
        edges = 2 * self.finest_half * np.array([1.0, 1.0, self.length])
        self.finest_edge = float(edges.min())
        self.default_step = float(DEFAULT_STEP_FRACTION * self.finest_edge)
        self.spacing = self.finest_half.copy()
        self._cache = {}
        self._build_coarse(finest)

    # Labels: basic region r; band of aspect a (R + a); singular leaves (R + A);
    # limit band of det sign -1 / +1 (R + A + 1 / R + A + 2): leaves that
    # straddle the joint limits, of constant det sign, whose centre is in
    # the workspace.
    def _build_coarse(self, finest):
        n, tree = self.n, self.tree
        label = np.full(n, -1, np.int64)
        labelled = self.region >= 0
        label[labelled] = self.region[labelled]
        band = ~labelled & (self.aspect >= 0)
        label[band] = self.n_regions + self.aspect[band]
        label[self.singular] = self.n_regions + self.n_aspects
        straddle = np.nonzero((self.workspace != INSIDE) & (self.workspace != 0) & (self.sign != 0))[0]
        centre = self.centres[straddle]
        fits = within_limits(self.geometry, inverse_kinematics(self.geometry, centre)) & (
            np.sign(normalized_det_a(self.geometry, centre)) == self.sign[straddle])
        straddle = straddle[fits]
        label[straddle] = self.n_regions + self.n_aspects + np.where(self.sign[straddle] > 0, 2, 1)
        self.label = label
        block_level = max(finest - _BLOCK_LEVELS, 1)
        levels = tree.levels.astype(np.int64)
        fine = levels >= block_level
        shift = np.where(fine, levels - block_level, 0)[:, None]
        coords = tree.coords >> shift
        side = 1 << block_level
        block = coords[:, 0] + side * (coords[:, 1] + side * coords[:, 2])
        block = np.where(fine, block, side ** 3 + np.arange(n))
        r, c = self._rows(), self.indices
        same = (label[r] >= 0) & (label[r] == label[c]) & (block[r] == block[c])
        inner = csr_matrix((np.ones(int(same.sum())), (r[same], c[same])), shape=(n, n))
        _, piece = connected_components(inner, directed=False)
        valid = label >= 0
        _, node = np.unique(piece[valid], return_inverse=True)
        coarse = np.full(n, -1, np.int64)
        coarse[valid] = node
        self.coarse = coarse
        nc = int(node.max()) + 1 if len(node) else 0
        self.n_coarse = nc
        self.coarse_label = np.zeros(nc, np.int64)
        self.coarse_label[coarse[valid]] = label[valid]
        # Volume-weighted centroids; a block does not straddle the phi seam.
        volume = tree.volumes()[valid]
        total = np.bincount(coarse[valid], weights=volume, minlength=nc)
        self.coarse_centre = np.stack(
            [np.bincount(coarse[valid], weights=volume * self.centres[valid, k], minlength=nc) / total
             for k in range(3)], axis=1)
        cross = (coarse[r] >= 0) & (coarse[c] >= 0) & (coarse[r] != coarse[c])
        cr, cc = coarse[r[cross]], coarse[c[cross]]
        code = np.unique(cr * nc + cc)
        cr, cc = np.divmod(code, nc)
        w = np.maximum(_metric(self.coarse_centre[cr], self.coarse_centre[cc], self.length, self.period), 1e-12)
        self.coarse_matrix = csr_matrix((w, (cr, cc)), shape=(nc, nc))
        order = np.argsort(coarse, kind="stable")
        order = order[coarse[order] >= 0]
        self.coarse_leaves = order
        self.coarse_start = np.searchsorted(coarse[order], np.arange(nc + 1))

    def _rows(self):
        """Row (source leaf) of every stored edge, in CSR order."""
        return np.repeat(np.arange(self.n), np.diff(self.indptr))

    def aspect_of_sign(self, signs):
        """Aspect of each det sign (-1 where no single aspect has it)."""
        return self._sign_aspect[np.asarray(signs, np.int64) + 1]

    # ---- allowed sets
    def labels_of(self, key):
        """Label ids of an allowed set.

        ("aspect", a): the aspect's regions and band; ("domain", d, a): the
        domain's regions and the aspect's band.  A kind ending in "+" adds
        the limit band of the aspect's det sign.
        """
        kind = key[0].rstrip("+")
        if kind == "aspect":
            regions = np.nonzero(self.region_aspect == key[1])[0]
        elif kind == "domain":
            regions = np.nonzero(self.membership[key[1]])[0]
        else:  # pragma: no cover - internal
            raise KeyError(key)
        aspect = key[1] if kind == "aspect" else key[2]
        extra = [self.n_regions + aspect]
        if key[0].endswith("+"):
            extra.append(self.n_regions + self.n_aspects + (2 if self.aspect_sign[aspect] > 0 else 1))
        return np.concatenate([regions, extra])

    def mask(self, key):
        """Boolean mask over leaves, cached.

        ("aspect", a), ("domain", d, a), and for snapping ("component",),
        ("aspect_sign", s), ("labelled_aspect", a).
        """
        cache_key = ("mask",) + key
        if cache_key not in self._cache:
            kind = key[0]
            if kind.rstrip("+") in ("aspect", "domain"):
                value = np.isin(self.label, self.labels_of(key))
            elif kind == "labelled_aspect":
                value = (self.region >= 0) & (self.aspect == key[1])
            elif kind == "component":
                value = self.component >= 0
            elif kind == "aspect_sign":
                value = (self.aspect >= 0) & (self.aspect_sign[np.maximum(self.aspect, 0)] == key[1])
            else:  # pragma: no cover - internal
                raise KeyError(key)
            value.flags.writeable = False
            self._cache[cache_key] = value
        return self._cache[cache_key]

    def coarse_graph(self, key):
        """Coarse graph of an allowed set: (matrix, node ids, position of each coarse node or -1)."""
        cache_key = ("coarse",) + key
        if cache_key not in self._cache:
            nodes = np.nonzero(np.isin(self.coarse_label, self.labels_of(key)))[0]
            position = np.full(self.n_coarse, -1, np.int64)
            position[nodes] = np.arange(len(nodes))
            matrix = self.coarse_matrix[nodes][:, nodes]
            self._cache[cache_key] = (matrix, nodes, position)
        return self._cache[cache_key]

    def coarse_distances(self, key, leaf):
        """Coarse graph distances from a leaf's coarse node to every coarse node (inf elsewhere)."""
        matrix, nodes, position = self.coarse_graph(key)
        out = np.full(self.n_coarse, np.inf)
        start = position[self.coarse[leaf]]
        if start < 0:
            return out
        out[nodes] = dijkstra(matrix, indices=int(start))
        return out

    def route(self, key, source, target):
        """Leaf path from source to target, both in the allowed set; None if unreachable."""
        source, target = int(source), int(target)
        if source == target:
            return [source]
        matrix, nodes, position = self.coarse_graph(key)
        cs, ct = position[self.coarse[source]], position[self.coarse[target]]
        if cs < 0 or ct < 0:
            return None
        if cs == ct:
            corridor_nodes = [nodes[cs]]
        else:
            dist, pred = dijkstra(matrix, indices=int(cs), return_predecessors=True)
            if not np.isfinite(dist[ct]):
                return None
            chain = [int(ct)]
            while chain[-1] != cs:
                chain.append(int(pred[chain[-1]]))
            corridor_nodes = nodes[chain]
        leaves = np.sort(np.concatenate([self.coarse_leaves[self.coarse_start[c]:self.coarse_start[c + 1]]
                                         for c in corridor_nodes]))
        local = self.matrix[leaves][:, leaves]
        s, t = np.searchsorted(leaves, [source, target])
        dist, pred = dijkstra(local, indices=int(s), return_predecessors=True)
        if not np.isfinite(dist[t]):  # pragma: no cover - a corridor is connected
            return None
        chain = [int(t)]
        while chain[-1] != s:
            chain.append(int(pred[chain[-1]]))
        return leaves[chain[::-1]].tolist()

    def crossable(self, a, b):
        """Singular leaves with face neighbours in aspects a and b: (leaves, a-neighbour, b-neighbour)."""
        cache_key = ("crossable", a, b)
        if cache_key not in self._cache:
            r, c = self._rows(), self.indices
            single = self.singular[r]
            out = []
            for aspect in (a, b):
                hit = single & (self.aspect[c] == aspect)
                first = np.full(self.n, -1, np.int64)
                # The last write wins: any neighbour will do.
                first[r[hit]] = c[hit]
                out.append(first)
            leaves = np.nonzero((out[0] >= 0) & (out[1] >= 0))[0]
            self._cache[cache_key] = (leaves, out[0][leaves], out[1][leaves])
        return self._cache[cache_key]

    # ---- geometry helpers
    def neighbours(self, nodes):
        """All neighbours of a set of leaves (with repetitions)."""
        starts, ends = self.indptr[nodes], self.indptr[nodes + 1]
        counts = ends - starts
        total = int(counts.sum())
        if not total:
            return np.zeros(0, np.int64)
        offsets = np.repeat(starts - np.cumsum(counts) + counts, counts)
        return self.indices[offsets + np.arange(total)]

    def box_distance(self, point, leaves):
        """Metric distance from a point to the boxes of some leaves."""
        d = point - self.centres[leaves]
        d[:, 2] = _wrap(d[:, 2], self.period)
        gap = np.maximum(np.abs(d) - self.half[leaves], 0.0)
        gap[:, 2] *= self.length
        return np.linalg.norm(gap, axis=1)

    def candidates(self, point, leaf, mask, rings=48, extra=2):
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
                nb = np.unique(self.neighbours(frontier))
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
        candidates = np.concatenate(collected) if collected else np.nonzero(mask)[0]
        if not len(candidates):
            return candidates
        order = np.argsort(self.box_distance(point, candidates), kind="stable")
        return candidates[order]

    def nearest(self, point, leaf, mask):
        """Nearest leaf of a mask to a point (-1 if the mask is empty)."""
        if leaf >= 0 and mask[leaf]:
            return int(leaf)
        found = self.candidates(point, leaf, mask, extra=2)
        return int(found[0]) if len(found) else -1

    def pieces(self, key):
        """Connected pieces of an allowed set's coarse graph: (label per coarse node or -1, sizes)."""
        cache_key = ("pieces",) + key
        if cache_key not in self._cache:
            matrix, nodes, _ = self.coarse_graph(key)
            _, labels = connected_components(matrix, directed=False)
            piece = np.full(self.n_coarse, -1, np.int64)
            piece[nodes] = labels
            self._cache[cache_key] = (piece, np.bincount(labels, minlength=1))
        return self._cache[cache_key]

    def entries(self, key, points, leaves):
        """Allowed leaves where paths from some poses start, all in one connected piece.

        Each pose's candidates (its own leaf, else the nearest allowed ones)
        are grouped by piece; the largest piece that every pose reaches wins,
        and in it each pose takes its nearest candidate.  Returns a list of
        leaves, or None if no piece is shared.
        """
        mask = self.mask(key)
        piece, sizes = self.pieces(key)
        options = []
        for point, leaf in zip(points, leaves):
            found = self.candidates(point, int(leaf), mask)
            if not len(found):
                return None
            options.append((found, piece[self.coarse[found]]))
        shared = set(options[0][1].tolist())
        for _, labels in options[1:]:
            shared &= set(labels.tolist())
        shared.discard(-1)
        if not shared:
            return None
        best = max(shared, key=lambda p: sizes[p])
        return [int(found[np.nonzero(labels == best)[0][0]]) for found, labels in options]

    def entry_point(self, leaf, pose):
        """Point of a leaf's box nearest to a pose, moved slightly inside (phi next to the pose's)."""
        c = _near(self.centres[leaf], pose, self.period)
        h = self.half[leaf]
        point = np.clip(pose, c - h, c + h)
        return point + 1e-6 * (c - point)


_CACHE: "OrderedDict[int, tuple]" = OrderedDict()


def planning_graph(analysis) -> _Graph:
    """The planning graph of an analysis, built once and cached (bounded, by identity)."""
    key = id(analysis)
    entry = _CACHE.get(key)
    if entry is not None:
        ref, graph = entry
        if ref() is analysis:
            _CACHE.move_to_end(key)
            return graph
        del _CACHE[key]
    graph = _Graph(analysis)
    _CACHE[key] = (weakref.ref(analysis), graph)
    while len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return graph


# --------------------------------------------------------------------------
# Input validation.

def _pose(value, name):
    if isinstance(value, (str, bytes)):
        raise ValueError(f"{name} must be a list of 3 numbers [x, y, phi]")
    return finite_array(value, (3,), name)


def _step(value, graph):
    if value is None:
        return graph.default_step
    if isinstance(value, (bool, np.bool_, str, bytes)):
        raise ValueError("max_step must be a number")
    try:
        step = float(value)
    except (TypeError, ValueError):
        raise ValueError("max_step must be a number") from None
    if not math.isfinite(step) or step <= 0:
        raise ValueError("max_step must be a positive finite number")
    smallest = MIN_STEP_FRACTION * graph.length
    if step < smallest:
        raise ValueError(f"max_step must be at least {smallest:.3g} ({MIN_STEP_FRACTION:g} L)")
    return step


# --------------------------------------------------------------------------
# The case.

def _labels(graph, arrays, i, leaf):
    """Labels of one classified pose for the case decision.

    A pose in a boundary leaf carries the point labels of the classification
    (``on_boundary``); a label still missing is taken from the nearest
    labelled leaf.  ``snapped`` says whether either happened.
    """
    pose = arrays["pose"][i]
    out = {"component": int(arrays["component"][i]), "aspect": int(arrays["aspect"][i]),
           "region": int(arrays["basic_region"][i]), "snapped": bool(arrays["on_boundary"][i])}
    if out["component"] < 0:
        near = graph.nearest(pose, leaf, graph.mask(("component",)))
        out["component"] = int(graph.component[near]) if near >= 0 else -1
        out["snapped"] = True
    if out["aspect"] < 0:
        sign = int(np.sign(arrays["det_a"][i]))
        near = graph.nearest(pose, leaf, graph.mask(("aspect_sign", sign)))
        out["aspect"] = int(graph.aspect[near]) if near >= 0 else -1
        out["snapped"] = True
    if out["region"] < 0 and out["aspect"] >= 0:
        near = graph.nearest(pose, leaf, graph.mask(("labelled_aspect", out["aspect"])))
        out["region"] = int(graph.region[near]) if near >= 0 else -1
        out["snapped"] = True
    region = out["region"]
    out["domains"] = (np.nonzero(graph.membership[:, region])[0].tolist()
                      if region >= 0 and graph.membership.size else [])
    return out


def _outside_reason(geometry, joints, which):
    low = joints < geometry.rho_min
    leg = int(np.nonzero(low | (joints > geometry.rho_max))[0][0])
    bound = "below" if low[leg] else "above"
    return (f"The {which} pose is outside the workspace: leg {leg + 1} would need length "
            f"{joints[leg]:.4g}, {bound} its limits [{geometry.rho_min[leg]:g}, {geometry.rho_max[leg]:g}].")


# --------------------------------------------------------------------------
# Polylines: validity checks, shortcuts, discretisation.

class _Checker:
    """Validity of points: in an allowed leaf, or in an unlabelled leaf and passing a point check.

    The point check: the joint vector is within the limits and det A has the
    expected sign.
    """

    def __init__(self, graph, mask, sign):
        self.graph = graph
        self.mask = mask
        self.sign = int(sign)

    def points(self, points):
        graph = self.graph
        leaf = graph.tree.locate(points)
        safe = np.maximum(leaf, 0)
        ok = (leaf >= 0) & self.mask[safe]
        check = ~ok & (leaf >= 0) & (graph.region[safe] < 0)
        if check.any():
            p = points[check]
            joints = inverse_kinematics(graph.geometry, p)
            ok[check] = within_limits(graph.geometry, joints) & (
                np.sign(normalized_det_a(graph.geometry, p)) == self.sign)
        return ok

    def segments(self, a, b, pieces=None):
        """Whether each segment a[k] -> b[k] (unwrapped) is valid at its samples.

        The samples include the discretisation points of ``pieces[k]`` pieces.
        """
        a, b = np.atleast_2d(a), np.atleast_2d(b)
        span = np.abs(b - a) / self.graph.spacing
        count = np.maximum(np.ceil(span.max(axis=1)).astype(np.int64), 1)
        if pieces is not None:
            pieces = np.maximum(np.asarray(pieces, np.int64), 1)
            count = pieces * np.maximum(-(-count // pieces), 1)
        count = np.minimum(count, 50_000)
        seg = np.repeat(np.arange(len(a)), count + 1)
        first = np.cumsum(count + 1) - (count + 1)
        t = (np.arange(len(seg)) - first[seg]) / count[seg]
        samples = a[seg] + t[:, None] * (b - a)[seg]
        ok = self.points(samples)
        return np.bincount(seg[~ok], minlength=len(a)) == 0


def _pieces(a, b, step, length):
    d = b - a
    lengths = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2 + (length * d[..., 2]) ** 2)
    return np.maximum(np.ceil(lengths / step * (1 - 1e-12)).astype(np.int64), 1)


def _shortcut(vertices, checker, step, length):
    """Greedy shortcuts of an unwrapped polyline; endpoints are kept."""
    n = len(vertices)
    if n <= 2:
        return vertices
    keep = [0]
    i = 0
    while i < n - 1:
        ladder = {n - 1, i + 1}
        k = 1
        while i + 2 ** k < n - 1:
            ladder.add(i + 2 ** k)
            k += 1
        cands = np.array(sorted(ladder))
        ok = checker.segments(np.repeat(vertices[i:i + 1], len(cands), axis=0), vertices[cands],
                              _pieces(vertices[i], vertices[cands], step, length))
        good = cands[ok]
        best = int(good.max()) if len(good) else i + 1
        above = cands[cands > best]
        if len(above):
            inner = np.arange(best + 1, int(above.min()))
            if len(inner) > _SHORTCUT_REFINE:
                inner = np.unique(np.linspace(best + 1, int(above.min()) - 1,
                                              _SHORTCUT_REFINE).astype(np.int64))
            if len(inner):
                ok = checker.segments(np.repeat(vertices[i:i + 1], len(inner), axis=0), vertices[inner],
                                      _pieces(vertices[i], vertices[inner], step, length))
                if ok.any():
                    best = max(best, int(inner[ok].max()))
        keep.append(best)
        i = best
    return vertices[keep]


def _discretise(vertices, step, length):
    """Points along an unwrapped polyline, at most ``step`` apart; every vertex is kept."""
    if len(vertices) == 1:
        return vertices.copy()
    a, b = vertices[:-1], vertices[1:]
    pieces = _pieces(a, b, step, length)
    if int(pieces.sum()) > MAX_PATH_POINTS:
        raise _TooLong()
    seg = np.repeat(np.arange(len(a)), pieces)
    first = np.cumsum(pieces) - pieces
    t = (np.arange(int(pieces.sum())) - first[seg]) / pieces[seg]
    points = a[seg] + t[:, None] * (b - a)[seg]
    return np.vstack([points, vertices[-1:]])


class _TooLong(Exception):
    pass


def _pull_inside(geometry, points, length, iterations=4):
    """Move points whose legs leave the limits back inside, by least-norm steps in the metric.

    A straight pose segment between two poses of the workspace may bulge out
    of it where it runs along the joint limits; the moves are tiny.
    """
    points = np.array(points, float)
    margin = 1e-9 * float(np.max(geometry.rho_max))
    lo, hi = geometry.rho_min + margin, geometry.rho_max - margin
    scale = np.array([1.0, 1.0, 1.0 / length])
    for _ in range(iterations):
        joints = inverse_kinematics(geometry, points)
        bad = np.nonzero(np.any((joints < geometry.rho_min) | (joints > geometry.rho_max), axis=1))[0]
        if not len(bad):
            break
        a, _ = jacobian_matrices(geometry, points[bad])
        for row, k in enumerate(bad.tolist()):
            rho = joints[k]
            target = np.clip(rho, lo, hi)
            legs = np.nonzero(target != rho)[0]
            gradient = a[row][legs] / rho[legs, None] * scale  # d rho / d (x, y, L phi)
            move, *_ = np.linalg.lstsq(gradient, target[legs] - rho[legs], rcond=None)
            points[k] += move * scale
    return points


def _fill_gaps(geometry, points, step, length):
    """Split steps longer than ``step`` (after pulling points inside), pulling the new points inside."""
    for _ in range(4):
        d = points[1:] - points[:-1]
        lengths = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2 + (length * d[:, 2]) ** 2)
        long = np.nonzero(lengths > step)[0]
        if not len(long):
            break
        middle = _pull_inside(geometry, 0.5 * (points[long] + points[long + 1]), length)
        points = np.insert(points, long + 1, middle, axis=0)
    return points


def _keep_inside(geometry, points, step, length):
    """Points all within the joint limits, at most ``step`` apart."""
    inside = within_limits(geometry, inverse_kinematics(geometry, points))
    if inside.all():
        return points
    return _fill_gaps(geometry, _pull_inside(geometry, points, length), step, length)


def _det_gradient(geometry, points, length):
    """Normalized det A and the norm of its gradient in the metric coordinates (x, y, L phi)."""
    delta = 1e-4 * length
    offsets = np.zeros((7, 3))
    for k in range(3):
        h = delta / (length if k == 2 else 1.0)
        offsets[1 + 2 * k, k], offsets[2 + 2 * k, k] = h, -h
    values = normalized_det_a(geometry, (points[:, None, :] + offsets).reshape(-1, 3)).reshape(-1, 7)
    grad = (values[:, 1::2] - values[:, 2::2]) / (2 * delta)
    return values[:, 0], np.linalg.norm(grad, axis=1)


def _singular_distance(graph, points):
    """Estimated metric distance of each pose to the singular surface, ``|det| / |grad det|``."""
    value, gradient = _det_gradient(graph.geometry, points, graph.length)
    return np.abs(value) / np.maximum(gradient, 1e-300)


def _refine_near_singular(graph, points, step):
    """More points where the path runs close to the singular surface.

    Near a fold of the joint map the joint-space chord between two path
    points can leave the branch the path lies on; steps of at most a
    fraction of the distance to the singular surface keep it on.  A step
    too long for the distances at its ends is halved, and the distances are
    measured again, until every step fits: the points grade towards the
    surface.  (Dividing a long step evenly by the distance at its nearer end
    filled its whole length at the finest spacing, so that a larger
    ``max_step`` gave more points.)
    """
    length = graph.length
    # The floor is below the default step: at depth 7 on the seed the default
    # step is about 1e-3 L, and a floor there left a path that runs along the
    # singular surface (|det A| ~ 5e-4) in steps whose joint chords leave its branch.
    floor = min(MIN_STEP_FRACTION * length, step) / _NEAR_SINGULAR_SPLIT
    while len(points) >= 2:
        distance = _singular_distance(graph, points)
        local = np.maximum(np.minimum(step, _NEAR_SINGULAR * np.minimum(distance[:-1], distance[1:])), floor)
        d = points[1:] - points[:-1]
        lengths = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2 + (length * d[:, 2]) ** 2)
        # Halving stops at the floor: a step shorter than twice the floor is left whole.
        split = np.nonzero((lengths > local * (1 + 1e-12)) & (lengths >= 2 * floor))[0]
        if not len(split):
            break
        if len(points) + len(split) > MAX_PATH_POINTS:
            raise _TooLong()
        points = np.insert(points, split + 1, points[split] + 0.5 * d[split], axis=0)
    return points


def _polyline(graph, leaves, start, goal):
    """Unwrapped polyline from start through the centres of a leaf path to goal.

    A pose outside the path's end leaf reaches it through the nearest point
    of that leaf.
    """
    points = [start]
    s_leaf = graph.tree.locate(start[None])[0]
    if s_leaf != leaves[0]:
        points.append(graph.entry_point(leaves[0], start))
    points.extend(graph.centres[v] for v in leaves)
    g_leaf = graph.tree.locate(goal[None])[0]
    if g_leaf != leaves[-1]:
        points.append(graph.entry_point(leaves[-1], goal))
    points.append(goal)
    return _unwrap(points, graph.period)


# --------------------------------------------------------------------------
# Events: characteristic-surface crossings.

def _transitions(values, region_aspect=None):
    """(i, j) pairs: last labelled index before a change of label, first labelled index after."""
    labelled = np.nonzero(values >= 0)[0]
    if len(labelled) < 2:
        return []
    a, b = labelled[:-1], labelled[1:]
    change = values[a] != values[b]
    if region_aspect is not None:
        change &= region_aspect[values[a]] == region_aspect[values[b]]
    return list(zip(a[change].tolist(), b[change].tolist()))


def _characteristic_events(graph, points, protect):
    """Characteristic crossings along a path, inserted as points.

    A crossing changes ``n``, the number of FK solutions of IK(X) in X's
    aspect, by one.  Off the marked singular image the joint-space basic
    component gives ``n`` (the analysis' per-component counts); on it, FK
    does.  Each unit change of ``n`` between two points is one crossing,
    inserted between them.  Where the basic component changes but ``n`` does
    not, the step is sampled four times finer, to catch two crossings
    within it.

    Returns the refined points, the indices of the crossing points in them,
    and the new index of every old point.  Steps within ``protect`` (an
    index range around the singular crossing) are left out.
    """
    geometry = graph.geometry
    identity = np.arange(len(points))
    if len(points) < 2:
        return points, [], identity
    usable = np.ones(len(points) - 1, bool)
    if protect is not None:
        usable[max(protect[0], 0):protect[1]] = False
    component = graph.joint_space.component_of(inverse_kinematics(geometry, points))
    counts = np.full(len(points), -1, np.int64)
    if graph.aspect_counts is not None:
        aspect = graph.aspect_of_sign(np.sign(normalized_det_a(geometry, points)))
        known = (component >= 0) & (aspect >= 0) & (component < graph.aspect_counts.shape[0])
        counts[known] = graph.aspect_counts[component[known], aspect[known]]
    unknown = np.nonzero(counts < 0)[0]
    # Steps where the basic component or the basic region changes while n may
    # not (equal or not yet known at both ends): sampled finer, in the same FK batch.
    leaf = graph.tree.locate(points)
    region = np.where(leaf >= 0, graph.region[np.maximum(leaf, 0)], -1)
    closer = []
    for i, j in _transitions(component) + _transitions(region, graph.region_aspect):
        if usable[i:j].all() and (counts[i] == counts[j] or min(counts[i], counts[j]) < 0):
            closer.extend(range(i, j))
    closer = sorted(set(closer))[:_EVENT_POINTS]
    sub = 4
    t = np.arange(1, sub) / sub
    k = np.repeat(np.array(closer, np.int64), sub - 1)
    fine = points[k] + np.tile(t, len(closer))[:, None] * (points[k + 1] - points[k])
    batch = np.vstack([points[unknown], fine])
    if len(batch):
        found = same_aspect_counts(geometry, inverse_kinematics(geometry, batch),
                                   np.sign(normalized_det_a(geometry, batch)))
        counts[unknown] = found[:len(unknown)]
        fine_counts = found[len(unknown):].reshape(len(closer), sub - 1)
    positions, values = [], []

    def crossings(k, c0, c1, p0, p1):
        m = abs(int(c1) - int(c0))
        for f in range(1, m + 1):
            positions.append(k + 1)
            values.append(p0 + f / (m + 1) * (p1 - p0))

    plain = usable.copy()
    plain[closer] = False  # those steps are counted on their finer samples below
    for k in np.nonzero(plain & (counts[1:] != counts[:-1]))[0].tolist():
        crossings(k, counts[k], counts[k + 1], points[k], points[k + 1])
    where = np.concatenate([[0.0], t, [1.0]])
    for row, step in enumerate(closer):
        chain = np.concatenate([[counts[step]], fine_counts[row], [counts[step + 1]]])
        for q in np.nonzero(chain[1:] != chain[:-1])[0].tolist():
            p0 = points[step] + where[q] * (points[step + 1] - points[step])
            p1 = points[step] + where[q + 1] * (points[step + 1] - points[step])
            crossings(step, chain[q], chain[q + 1], p0, p1)
    if not positions:
        return points, [], identity
    positions = np.array(positions, np.int64)
    order = np.argsort(positions, kind="stable")
    positions = positions[order]
    old_to_new = identity + np.searchsorted(positions, identity, side="right")
    new_points = np.insert(points, positions, np.array(values)[order], axis=0)
    new_points = _pull_inside(geometry, new_points, graph.length)
    return new_points, (positions + np.arange(len(positions))).tolist(), old_to_new


# --------------------------------------------------------------------------
# The singular crossing.

def _kernel(geometry, pose, length):
    """Kernel direction of A at a pose, as (dx, dy, dphi), unit in the metric."""
    a, _ = jacobian_matrices(geometry, pose[None])
    scaled = a[0] / np.array([1.0, 1.0, length])  # A for the coordinates (x, y, L phi)
    _, _, vt = np.linalg.svd(scaled)
    return vt[-1] / np.array([1.0, 1.0, length])


def _bisect_singular(geometry, lo, hi, sign_lo):
    """A pose on the segment lo -> hi where det A vanishes (det A has sign sign_lo at lo)."""
    for _ in range(4):
        t = np.linspace(0.0, 1.0, 33)
        points = lo + t[:, None] * (hi - lo)
        signs = np.sign(normalized_det_a(geometry, points))
        if np.any(signs == 0):
            return points[int(np.nonzero(signs == 0)[0][0])]
        k = int(np.nonzero(signs != sign_lo)[0][0])
        lo, hi = points[k - 1], points[k]
    return 0.5 * (lo + hi)


def _crossing(graph, chain, sign_before, step):
    """Singular pose along a short unwrapped chain of points, and the points either side.

    Returns (q_before, singular, q_after, along_kernel, alignment) or None.
    """
    geometry, length = graph.geometry, graph.length
    samples = _discretise(chain, 0.125 * graph.finest_edge, length)
    signs = np.sign(normalized_det_a(geometry, samples))
    if signs[0] != sign_before or not np.any(signs == -sign_before):
        return None
    k = int(np.nonzero(signs != sign_before)[0][0])
    singular = samples[k] if signs[k] == 0 else _bisect_singular(geometry, samples[k - 1], samples[k],
                                                                   sign_before)
    direction = samples[min(k + 1, len(samples) - 1)] - samples[k - 1]
    scale = np.array([1.0, 1.0, length])
    epsilon = min(0.5 * step, 0.25 * graph.finest_edge)
    kernel = _kernel(geometry, singular, length)
    norm = np.linalg.norm(direction * scale)
    alignment = float(abs((direction * scale) @ (kernel * scale)) / norm) if norm > 0 else 0.0
    if (kernel * scale) @ (direction * scale) < 0:
        kernel = -kernel
    unit = direction / max(norm, 1e-300)
    candidates = [(singular - e * kernel, singular + e * kernel, True)
                  for e in (epsilon, 0.5 * epsilon, 0.25 * epsilon)]
    candidates.append((singular - epsilon * unit, singular + epsilon * unit, False))
    both = np.array([p for qa, qb, _ in candidates for p in (qa, qb)])
    signs = np.sign(normalized_det_a(geometry, both)).reshape(-1, 2)
    inside = within_limits(geometry, inverse_kinematics(geometry, both)).reshape(-1, 2)
    for (qa, qb, along), s, ins in zip(candidates, signs, inside):
        if s[0] == sign_before and s[1] == -sign_before and ins.all():
            return qa, singular, qb, along, (1.0 if along else alignment)
    return None


# --------------------------------------------------------------------------
# Verification.

def _track_segments(geometry, points, joints, segments, voxel, period):
    """FK continuation over the given steps of a path, as one batch.

    Each step is split into sub-steps of at most one joint-space ``voxel``.
    Returns a boolean array: each step's track arrived at the next point,
    det A keeping its sign.  The track's end is polished by Newton's method
    at full precision before it is compared with the next point: the
    continuation accepts a pose once its leg-length error is below its
    tolerance, and near the singular surface such a pose can still be
    ``1e-6 L`` off the point on the same branch (a path at ``|det A| ~ 1e-3``
    of the second geometry was reported lost for that reason alone).
    """
    length = geometry.characteristic_length
    segments = np.asarray(segments, np.int64)
    if not len(segments):
        return np.ones(0, bool)
    j0, j1 = joints[segments], joints[segments + 1]
    largest = float(np.abs(j1 - j0).max())
    substeps = int(min(max(math.ceil(largest / voxel), 1), _MAX_SUBSTEPS))
    fraction = np.linspace(0.0, 1.0, substeps + 1)
    paths = j0[:, None, :] + fraction[None, :, None] * (j1 - j0)[:, None, :]
    step_len = float(_metric(points[segments], points[segments + 1], length, period).max())
    max_jump = max(4.0 * step_len / substeps, 1e-3 * length)
    tracking = track_assembly_mode(geometry, points[segments], paths, max_jump=max_jump)
    arrived = tracking.ok.copy()
    if arrived.any():
        final, _ = newton_polish(geometry, tracking.final[arrived], j1[arrived])
        arrived[arrived] = _metric(final, points[segments + 1][arrived], length, period) <= _ARRIVAL * length
    return arrived


def _verify(graph, points, joints, sign, crossing=None):
    """Verification of a discretised path; returns (verified, why not)."""
    geometry, length = graph.geometry, graph.length
    if len(points) < 2:
        return False, "the path is empty"
    inside = within_limits(geometry, joints)
    if not inside.all():
        return False, f"joint vector {int(np.nonzero(~inside)[0][0])} is outside the limits"
    signs = np.sign(normalized_det_a(geometry, points))
    steps = np.arange(len(points) - 1)
    if crossing is None:
        if not np.all(signs == sign):
            return False, "det A changes sign along the path"
    else:
        c = crossing
        if not 0 < c < len(points) - 1:
            return False, "the crossing is not inside the path"
        steps = steps[(steps != c - 1) & (steps != c)]
        if not (np.all(signs[:c] == sign) and np.all(signs[c + 1:] == -sign)):
            return False, "det A does not change sign exactly once"
        if abs(float(normalized_det_a(geometry, points[c:c + 1])[0])) > _SINGULAR:
            return False, "the crossing pose is not singular"
        around = _metric(points[c - 1:c + 1], points[c:c + 2], length, graph.period)
        if np.any(around > _metric(points[:-1], points[1:], length, graph.period).max() + 1e-12):
            return False, "the crossing is longer than a step"
    voxel = float(np.min((geometry.rho_max - geometry.rho_min) / 2 ** graph.depth))
    arrived = _track_segments(geometry, points, joints, steps, voxel, graph.period)
    if not arrived.all():
        first = int(steps[np.nonzero(~arrived)[0][0]])
        return False, f"FK continuation lost the path between points {first} and {first + 1}"
    return True, ""


# --------------------------------------------------------------------------
# Planning.

def _result(case, reason, infos, connected, step, points=None, joints=None, events=(),
            verified=False, singularity=None, period=2 * np.pi):
    wrapped = None
    if points is not None:
        wrapped = np.array(points, float)
        wrapped[:, 2] = _wrap(wrapped[:, 2], period)
    out = {
        "case": int(case), "reason": reason, "start": infos[0], "goal": infos[1],
        "connected": bool(connected),
        "workspace_path": [] if wrapped is None else wrapped.tolist(),
        "joint_path": [] if joints is None else np.asarray(joints).tolist(),
        "events": [dict(e, pose=wrapped[e["index"]].tolist()) for e in events],
        "verified": bool(verified), "max_step": float(step),
    }
    if case == 1:
        out["singularity"] = singularity if singularity is not None else {"note": _NENCHEV}
    return out


def _finish(points, start, goal, period):
    points = np.array(points, float)
    points[0] = _near(start, points[0], period)
    points[-1] = _near(goal, points[-1], period)
    return points


def _plan_within(graph, start, goal, leaves_se, key, sign, step):
    """Cases 2 and 3: a discretised unwrapped path within an allowed set, or None."""
    mask = graph.mask(key)
    checker = _Checker(graph, mask, sign)
    a, b = start, _near(goal, start, graph.period)
    if checker.segments(a[None], b[None], _pieces(a, b, step, graph.length)[None])[0]:
        vertices = np.array([a, b])
    else:
        ends = graph.entries(key, (start, goal), leaves_se)
        if ends is None:
            return None
        leaves = graph.route(key, *ends)
        if leaves is None:
            return None
        vertices = _shortcut(_polyline(graph, leaves, start, goal), checker, step, graph.length)
    points = _discretise(vertices, step, graph.length)
    points = _refine_near_singular(graph, points, step)
    return _keep_inside(graph.geometry, points, step, graph.length)


def _plan_crossing(graph, start, goal, leaves_se, aspects, signs, step, kind="aspect"):
    """Case 1: (unwrapped points, crossing index, along_kernel, alignment) or None."""
    key_a, key_b = (kind, aspects[0]), (kind, aspects[1])
    mask_a, mask_b = graph.mask(key_a), graph.mask(key_b)
    crossable, near_a, near_b = graph.crossable(aspects[0], aspects[1])
    if not len(crossable):
        return None
    # Each side starts in the piece of its aspect that holds the most crossable leaves' neighbours.
    ends = []
    for key, pose, leaf, near in ((key_a, start, leaves_se[0], near_a), (key_b, goal, leaves_se[1], near_b)):
        piece, sizes = graph.pieces(key)
        found = graph.candidates(pose, int(leaf), graph.mask(key))
        if not len(found):
            return None
        near_piece = piece[graph.coarse[near]]
        reach = np.bincount(near_piece[near_piece >= 0], minlength=len(sizes))
        labels = piece[graph.coarse[found]]
        score = np.where(labels >= 0, reach[np.maximum(labels, 0)], -1)
        ends.append(int(found[np.argmax(score)]) if score.max() > 0 else int(found[0]))
    source, target = ends
    dist_a = graph.coarse_distances(key_a, source)
    dist_b = graph.coarse_distances(key_b, target)
    ca, cb = graph.coarse[near_a], graph.coarse[near_b]
    centres = graph.centres
    cost = (dist_a[ca] + dist_b[cb]
            + _metric(graph.coarse_centre[ca], centres[crossable], graph.length, graph.period)
            + _metric(centres[crossable], graph.coarse_centre[cb], graph.length, graph.period))
    order = np.argsort(cost)[:_CROSSING_TRIES]
    for k in order[np.isfinite(cost[order])].tolist():
        first = graph.route(key_a, source, near_a[k])
        second = graph.route(key_b, near_b[k], target)
        if first is None or second is None:
            continue
        cross_leaf = int(crossable[k])
        va = _polyline(graph, first, start, centres[cross_leaf])[:-1]
        vb = _polyline(graph, second, centres[cross_leaf], goal)[1:]
        chain = _unwrap([va[-1], centres[cross_leaf], vb[0]], graph.period)
        found = _crossing(graph, chain, signs[0], step)
        if found is None:
            continue
        qa, ps, qb, along, alignment = found
        va = np.vstack([va, _near(qa, va[-1], graph.period)])
        ps = _near(ps, va[-1], graph.period)
        vb = _unwrap(np.vstack([_near(qb, ps, graph.period), vb]), graph.period)
        va = _shortcut(va, _Checker(graph, mask_a, signs[0]), step, graph.length)
        vb = _shortcut(vb, _Checker(graph, mask_b, signs[1]), step, graph.length)
        pa = _refine_near_singular(graph, _discretise(va, step, graph.length), step)
        pb = _refine_near_singular(graph, _discretise(vb, step, graph.length), step)
        pa = _keep_inside(graph.geometry, pa, step, graph.length)
        pb = _keep_inside(graph.geometry, pb, step, graph.length)
        pb = _unwrap(np.vstack([ps, pb]), graph.period)[1:]
        return np.vstack([pa, ps[None], pb]), len(pa), along, alignment
    return None


def plan(analysis, start, goal, *, max_step=None) -> dict:
    """Plan and verify a path from start to goal.

    Parameters
    ----------
    analysis : Analysis
    start, goal : array-like, shape (3,)
        Poses ``[x, y, phi]``.
    max_step : float, optional
        Largest distance between consecutive path points in the metric
        ``sqrt(dx^2 + dy^2 + (L dphi)^2)``; by default half the smallest edge
        of the finest leaves, in that metric.  At least ``1e-3 L``.

    Returns
    -------
    dict
        The contract's Plan: ``case``, ``reason``, ``start``, ``goal``
        (PoseInfo), ``connected``, ``workspace_path``, ``joint_path``,
        ``events``, ``verified``, ``direct_joint_motion`` (see
        :func:`direct_joint_motion`); plus ``max_step`` and, for case 1,
        ``singularity``.  Where the labels say case 2 but the straight
        joint motion arrives, or case 3 and it does not, the reason says so.

    Raises
    ------
    ValueError
        On a malformed pose or max_step.
    """
    start = _pose(start, "start")
    goal = _pose(goal, "goal")
    graph = planning_graph(analysis)
    step = _step(max_step, graph)
    arrays = analysis.classify_arrays(np.stack([start, goal]))
    start, goal = arrays["pose"][0].copy(), arrays["pose"][1].copy()
    direct = direct_joint_motion(analysis.geometry, start, goal)
    result = _plan_case(analysis, graph, arrays, step)
    result["direct_joint_motion"] = direct
    arrives = direct["outcome"] == "arrives"
    if result["case"] == 2 and arrives:
        result["reason"] += (" The straight joint motion IK(start) -> IK(goal) nevertheless arrives at the goal: "
                             "the labels separate the poses, the kinematics along that segment do not.")
    elif result["case"] == 3 and not arrives:
        result["reason"] += (f" The straight joint motion IK(start) -> IK(goal) does not arrive (outcome "
                             f"{direct['outcome']}): case 3 guarantees the returned path within the domain, "
                             "not the straight joint motion.")
    return result


def _same_aspect_siblings(geometry, arrays):
    """Whether the goal is a same-aspect FK sibling of the start: same joints, same det sign, another pose."""
    length = geometry.characteristic_length
    joints, signs = arrays["joints"], np.sign(arrays["det_a"])
    return bool(np.abs(joints[0] - joints[1]).max() <= START_TOLERANCE * length and signs[0] == signs[1] != 0
                and pose_distance(geometry, arrays["pose"][0], arrays["pose"][1]) > _GOAL_TOLERANCE * length)


def _plan_case(analysis, graph, arrays, step):
    """The case, path and verification of a classified start/goal pair (without the direct motion)."""
    geometry = analysis.geometry
    infos = [_pose_info(arrays, i) for i in range(2)]
    start, goal = arrays["pose"][0].copy(), arrays["pose"][1].copy()
    for i, which in enumerate(("start", "goal")):
        if not arrays["in_workspace"][i]:
            return _result(0, _outside_reason(geometry, arrays["joints"][i], which), infos, False, step)
    leaf = analysis.tree.locate(np.stack([start, goal]))
    lab = [_labels(graph, arrays, i, leaf[i]) for i in range(2)]
    snapped = [w for w, entry in zip(("start", "goal"), lab) if entry["snapped"]]
    note = ""
    if snapped:
        note = (f" ({' and '.join(snapped)} pose in an unlabelled boundary leaf: labels taken from the "
                "nearest labelled leaf)")
    singular = np.abs(normalized_det_a(geometry, np.stack([start, goal]))) <= _SINGULAR
    if singular.any():
        which = " and ".join(w for w, flag in zip(("start", "goal"), singular) if flag)
        note += f" (the {which} pose is singular, so its assembly mode is not defined)"
    if min(lab[0]["component"], lab[1]["component"]) < 0 or lab[0]["component"] != lab[1]["component"]:
        return _result(0, f"The poses lie in different workspace components ({lab[0]['component']} and "
                       f"{lab[1]['component']}), so no path joins them{note}.", infos, False, step)
    aspects = (lab[0]["aspect"], lab[1]["aspect"])
    if min(aspects) < 0:
        signs = np.sign(arrays["det_a"])
        return _result(1 if signs[0] != signs[1] else 2,
                       f"The analysis gives no aspect to the {'start' if aspects[0] < 0 else 'goal'} pose, so no "
                       f"path was planned{note}.", infos, True, step)
    # A pose and its same-aspect FK sibling are never in one uniqueness domain
    # (IK would not be one-to-one on it), whatever the labels say.
    siblings = _same_aspect_siblings(geometry, arrays)
    if aspects[0] != aspects[1]:
        case = 1
    else:
        case = 3 if set(lab[0]["domains"]) & set(lab[1]["domains"]) and not siblings else 2
    try:
        if case == 1:
            return _plan_singular(graph, start, goal, leaf, aspects, infos, step, note)
        return _plan_regular(graph, start, goal, leaf, aspects[0], lab, infos, step, note, siblings)
    except _TooLong:
        return _result(case, f"The path would need more than {MAX_PATH_POINTS} points at max_step {step:g}{note}.",
                       infos, True, step)


def _plan_regular(graph, start, goal, leaf, aspect, lab, infos, step, note, siblings):
    common = [] if siblings else sorted(set(lab[0]["domains"]) & set(lab[1]["domains"]))
    sign = int(graph.aspect_sign[aspect])
    if common:
        case = 3
        # The domain's leaves, then with the limit band, then (leaving the domain) the aspect.
        attempts = [(("domain", d, aspect), d) for d in common[:2]]
        attempts += [(("domain+", d, aspect), d) for d in common[:2]]
        attempts += [(("aspect+", aspect), None)]
    else:
        case = 2
        orphans = [w for w, entry in zip(("start", "goal"), lab) if entry["region"] >= 0 and not entry["domains"]]
        gap = (f"; the analysis puts the {' and '.join(orphans)} pose's basic region in no uniqueness domain"
               if orphans else "")
        if siblings:
            domains = f"start in {lab[0]['domains']}, goal in {lab[1]['domains']}"
            clash = (f"; the labels ({domains}) share a domain, which this overrides"
                     if set(lab[0]["domains"]) & set(lab[1]["domains"]) else f" ({domains})")
            head = (f"The goal is a same-aspect FK sibling of the start (the same joint values, another pose, "
                    f"in aspect {aspect}): no uniqueness domain holds both, since IK is one-to-one on a "
                    f"domain{clash}, so a non-singular change of assembly mode is needed, around a cusp"
                    f"{note}{gap}")
        else:
            head = (f"Both poses lie in aspect {aspect} but no uniqueness domain holds both (start in "
                    f"{lab[0]['domains']}, goal in {lab[1]['domains']}): a non-singular change of assembly "
                    f"mode is needed, crossing characteristic surfaces{note}{gap}")
        attempts = [(("aspect", aspect), None), (("aspect+", aspect), None)]
    best = None
    for key, domain in attempts:
        points = _plan_within(graph, start, goal, leaf, key, sign, step)
        if points is None:
            continue
        points, event_idx, _ = _characteristic_events(graph, points, None)
        points = _finish(points, start, goal, graph.period)
        joints = inverse_kinematics(graph.geometry, points)
        ok, why = _verify(graph, points, joints, sign)
        events = [{"index": k, "kind": "characteristic_surface"} for k in event_idx]
        if best is None or ok:
            best = (points, joints, events, ok, why, key, domain)
        if ok:
            break
    if case == 3:
        if best is not None and best[6] is None:
            head = (f"Both poses lie in uniqueness domain {common[0]} of aspect {aspect}, but no path was "
                    f"found within the domain's leaves, so the path leaves the domain through the aspect{note}")
        else:
            domain = best[6] if best is not None else common[0]
            head = (f"Both poses lie in uniqueness domain {domain} of aspect {aspect}: the robot keeps its "
                    f"assembly mode along a path within the domain{note}")
    if best is None:
        return _result(case, f"{head}; no path was found within the allowed leaves.", infos, True, step)
    points, joints, events, ok, why, _, _ = best
    reason = f"{head}." if ok else f"{head}; the path found failed verification ({why})."
    return _result(case, reason, infos, True, step, points, joints, events, ok, period=graph.period)


def _plan_singular(graph, start, goal, leaf, aspects, infos, step, note):
    geometry = graph.geometry
    signs = (int(graph.aspect_sign[aspects[0]]), int(graph.aspect_sign[aspects[1]]))
    head = (f"The poses lie in different aspects ({aspects[0]} and {aspects[1]}, det A of opposite "
            f"signs): a singular change of assembly mode is needed, and the path crosses det A = 0 once{note}")
    if signs[0] != -signs[1]:
        return _result(1, f"{head}; the two aspects have the same det A sign, so no single crossing "
                       "joins them.", infos, True, step)
    best = None
    for kind in ("aspect", "aspect+"):
        found = _plan_crossing(graph, start, goal, leaf, aspects, signs, step, kind)
        if found is None:
            continue
        points, c, along, alignment = found
        points, event_idx, old_to_new = _characteristic_events(graph, points, (c - 1, c + 1))
        c = int(old_to_new[c])
        points = _finish(points, start, goal, graph.period)
        joints = inverse_kinematics(geometry, points)
        ok, why = _verify(graph, points, joints, signs[0], crossing=c)
        if best is None or ok:
            best = (points, joints, event_idx, c, along, alignment, ok, why)
        if ok:
            break
    if best is None:
        return _result(1, f"{head}; no crossing path was found.", infos, True, step)
    points, joints, event_idx, c, along, alignment, ok, why = best
    events = [{"index": k, "kind": "characteristic_surface"} for k in event_idx if k != c]
    events.append({"index": c, "kind": "singularity"})
    events.sort(key=lambda e: e["index"])
    pose = _near(points[c], np.zeros(3), graph.period)
    singularity = {
        "index": c, "pose": pose.tolist(), "joints": joints[c].tolist(),
        "det_a": float(det_a(geometry, points[c:c + 1])[0]),
        "det_sign_before": signs[0], "det_sign_after": signs[1],
        "kernel": _kernel(geometry, points[c], graph.length).tolist(),
        "along_kernel": bool(along), "kernel_alignment": float(alignment),
        "note": _NENCHEV + (" The planned path crosses along the kernel of A." if along else
                            " Here the path could not cross along the kernel (near a cusp the kernel is "
                            "tangent to the surface), so this crossing is not singularity-consistent."),
    }
    reason = f"{head}." if ok else f"{head}; the path found failed verification ({why})."
    return _result(1, reason, infos, True, step, points, joints, events, ok, singularity, graph.period)


def _pose_info(arrays, i):
    from .analysis import pose_info
    return pose_info(arrays, i)


# --------------------------------------------------------------------------
# Direct joint motion.

def direct_joint_motion(geometry, start, goal, *, max_step=None) -> dict:
    """What the straight joint motion IK(start) -> IK(goal) does, by FK continuation from the start.

    The robot keeps the start's assembly mode along the segment (see
    :func:`kinematics.track_joint_path`): it arrives at the goal, completes
    the segment in another assembly mode, stops at the singular surface (a
    fold of the joint map), or leaves the joint limits (only when a pose is
    outside the workspace: the limits are a box, so a segment between two
    joint vectors within them stays within them).

    Parameters
    ----------
    geometry : Geometry
    start, goal : array-like, shape (3,)
    max_step : float, optional
        Largest joint-space step, by default
        ``kinematics.tracking.DEFAULT_TRACK_STEP * L``.

    Returns
    -------
    dict
        The contract's DirectJointMotion: ``outcome`` (``arrives``,
        ``other_assembly_mode``, ``singularity``, ``joint_limits``),
        ``final_pose`` (None unless the motion completes), ``stop_fraction``,
        ``stop_joints``, ``stop_pose``, ``min_normalized_abs_det``,
        ``joint_path``, ``tracked_poses`` and ``reason``.  "Arrives" means
        within ``ARRIVAL_TOLERANCE * L`` of the goal.
    """
    start = _pose(start, "start")
    goal = _pose(goal, "goal")
    track = track_joint_path(geometry, start, inverse_kinematics(geometry, np.stack([start, goal])), goal=goal,
                             max_step=max_step)
    at = f"at {track.stop_fraction:.3g} of the segment"
    if track.outcome == "arrives":
        reason = "The straight joint motion arrives at the goal, keeping the start's assembly mode."
    elif track.outcome == "other_assembly_mode":
        reason = (f"The straight joint motion completes in another assembly mode, "
                  f"{float(pose_distance(geometry, track.final_pose, goal)):.4g} from the goal: the robot "
                  "reaches the goal's joint values but not the goal.")
    elif track.outcome == "singularity":
        reason = (f"The straight joint motion meets the singular surface {at} (FK continuation loses the "
                  "assembly mode at a fold of the joint map), where the robot stops.")
    else:
        limit = next(e for e in track.events if e.kind == "joint_limit")
        reason = (f"The straight joint segment leaves the actuator limits {at}: leg {limit.detail['leg']} "
                  f"reaches {limit.detail['bound']}.")
    return {
        "outcome": track.outcome,
        "final_pose": None if track.final_pose is None else track.final_pose.tolist(),
        "stop_fraction": track.stop_fraction, "stop_joints": track.stop_joints.tolist(),
        "stop_pose": track.stop_pose.tolist(), "min_normalized_abs_det": track.min_normalized_abs_det,
        "joint_path": track.joints.tolist(), "tracked_poses": track.poses.tolist(), "reason": reason,
    }
