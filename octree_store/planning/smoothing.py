"""Polylines from a leaf path to a discretised path: validity checks, shortcuts, discretisation.

Greedy shortcuts replace sub-paths by straight segments whose samples are
all valid; the result is cut into pieces of at most ``max_step`` in the
metric, refined near the singular surface, and points that bulge out of the
joint limits are moved back in.  Polylines here are *unwrapped* (phi
continuous), so chord lengths need no wrapping.
"""
from __future__ import annotations

import functools

import numpy as np

from kinematics import jacobian_matrices

from .metric import unwrap
from .search import entry_point
from .unchecked import det_signs, joints_of, normalized_det

__all__ = ["Checker", "PathTooLong", "shortcut", "discretise", "chord_lengths", "chord_pieces", "pull_inside",
           "keep_inside", "refine_near_singular", "polyline", "MIN_STEP_FRACTION", "MAX_PATH_POINTS"]

MIN_STEP_FRACTION = 1e-3
"""Smallest accepted ``max_step``, as a share of the characteristic length L."""

MAX_PATH_POINTS = 100_000
"""Largest discretised path: a path that would need more points fails (verified False)."""

_SHORTCUT_REFINE = 8     # candidates tried between two rungs of the shortcut ladder
_CHECK_BATCH = 4         # candidate segments checked at a time, the farthest first
_NEAR_SINGULAR = 0.25    # near the singular surface, steps of at most this share of the distance to it
_NEAR_SINGULAR_SPLIT = 16  # ... but no smaller than this share of the step


class PathTooLong(Exception):
    """The discretised path would need more than ``MAX_PATH_POINTS`` points."""


def chord_lengths(a, b, length):
    """Metric length of unwrapped chords a -> b (shape (..., 3) -> (...)), phi not wrapped."""
    d = np.asarray(b) - np.asarray(a)
    return np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2 + (length * d[..., 2]) ** 2)


def chord_pieces(a, b, step, length):
    """Pieces of at most ``step`` each unwrapped chord a -> b is cut into, at least 1."""
    return np.maximum(np.ceil(chord_lengths(a, b, length) / step * (1 - 1e-12)).astype(np.int64), 1)


class Checker:
    """Validity of points: in an allowed leaf, or in an unlabelled leaf and passing a point check.

    The point check: the joint vector is within the limits and det A has the
    expected sign.
    """

    def __init__(self, graph, allowed, sign):
        self.graph = graph
        self.table = graph.verdict_table(allowed)
        self.sign = int(sign)

    def _passes(self, points):
        """The point check of points in unlabelled leaves, shape (m,) bool."""
        geometry = self.graph.geometry
        return geometry.within_limits(joints_of(geometry, points)) & (det_signs(geometry, points) == self.sign)

    def segments(self, a, b, pieces=None):
        """Whether each segment a[k] -> b[k] (unwrapped) is valid at its samples.

        The samples are spaced at most half the finest leaf along every axis
        and include the discretisation points of ``pieces[k]`` pieces.
        """
        a, b = np.atleast_2d(a), np.atleast_2d(b)
        span = np.abs(b - a) / self.graph.spacing
        count = np.maximum(np.ceil(span.max(axis=1)).astype(np.int64), 1)
        if pieces is not None:
            pieces = np.maximum(np.asarray(pieces, np.int64), 1)
            count = pieces * np.maximum(-(-count // pieces), 1)
        count = np.minimum(count, 50_000)
        refused, checks, points = self.graph.tree.walk_segments(a, b, count, self.graph.code, self.table)
        valid = ~refused
        if len(checks):
            valid[checks[~self._passes(points)]] = False
        return valid


def _farthest_valid(checker, origin, vertices, candidates, step, length):
    """The farthest of some candidate vertices (ascending indices) joined to ``origin`` by a valid segment, or -1.

    The candidates are checked from the farthest down, a few at a time: the
    first valid one ends the search, and the shorter segments below it are
    never sampled.
    """
    for stop in range(len(candidates), 0, -_CHECK_BATCH):
        batch = candidates[max(stop - _CHECK_BATCH, 0):stop]
        ok = checker.segments(np.repeat(origin[None], len(batch), axis=0), vertices[batch],
                              chord_pieces(origin, vertices[batch], step, length))
        if ok.any():
            return int(batch[ok].max())
    return -1


def shortcut(vertices, checker, step, length):
    """Greedy shortcuts of an unwrapped polyline; endpoints are kept.

    From each kept vertex the path jumps to the farthest vertex a valid
    segment reaches, among a ladder of candidates (the next vertex, then
    steps of 1, 2, 4, ... and the last), refined between the farthest valid
    rung and the rung above it.
    """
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
        best = max(_farthest_valid(checker, vertices[i], vertices, cands, step, length), i + 1)
        above = cands[cands > best]
        if len(above):
            inner = np.arange(best + 1, int(above.min()))
            if len(inner) > _SHORTCUT_REFINE:
                inner = np.unique(np.linspace(best + 1, int(above.min()) - 1,
                                              _SHORTCUT_REFINE).astype(np.int64))
            if len(inner):
                best = max(best, _farthest_valid(checker, vertices[i], vertices, inner, step, length))
        keep.append(best)
        i = best
    return vertices[keep]


def discretise(vertices, step, length):
    """Points along an unwrapped polyline, at most ``step`` apart; every vertex is kept."""
    if len(vertices) == 1:
        return vertices.copy()
    a, b = vertices[:-1], vertices[1:]
    pieces = chord_pieces(a, b, step, length)
    if int(pieces.sum()) > MAX_PATH_POINTS:
        raise PathTooLong()
    seg = np.repeat(np.arange(len(a)), pieces)
    first = np.cumsum(pieces) - pieces
    t = (np.arange(int(pieces.sum())) - first[seg]) / pieces[seg]
    points = a[seg] + t[:, None] * (b - a)[seg]
    return np.vstack([points, vertices[-1:]])


def pull_inside(geometry, points, length, iterations=4):
    """Move points whose legs leave the limits back inside, by least-norm steps in the metric.

    A straight pose segment between two poses of the workspace may bulge out
    of it where it runs along the joint limits; the moves are tiny.
    """
    points = np.array(points, float)
    lower, upper = geometry.joint_box()
    margin = 1e-9 * float(np.max(np.abs(np.concatenate([lower, upper]))))
    # A wrapping joint has no limit to be pulled back from.
    lower, upper = (np.where(geometry.joint_periodic, sign * np.inf, bound)
                    for sign, bound in zip((-1, 1), (lower, upper)))
    lo, hi = lower + margin, upper - margin
    scale = np.array([1.0, 1.0, 1.0 / length])
    for _ in range(iterations):
        joints = joints_of(geometry, points)
        # Without inverse kinematics in the working mode (NaN) there is no gradient to follow.
        bad = np.nonzero(np.any((joints < lower) | (joints > upper), axis=1) & np.isfinite(joints).all(axis=1))[0]
        if not len(bad):
            break
        a, b = jacobian_matrices(geometry, points[bad])
        for row, k in enumerate(bad.tolist()):
            q = joints[k]
            target = np.clip(q, lo, hi)
            legs = np.nonzero(target != q)[0]
            # d q / d (x, y, L phi) = -B^-1 A, row by row (B is diagonal).
            gradient = a[row][legs] / -b[row][legs, legs][:, None] * scale
            move, *_ = np.linalg.lstsq(gradient, target[legs] - q[legs], rcond=None)
            points[k] += move * scale
    return points


def _fill_gaps(geometry, points, step, length):
    """Split steps longer than ``step`` (after pulling points inside), pulling the new points inside."""
    for _ in range(4):
        lengths = chord_lengths(points[:-1], points[1:], length)
        long = np.nonzero(lengths > step)[0]
        if not len(long):
            break
        middle = pull_inside(geometry, 0.5 * (points[long] + points[long + 1]), length)
        points = np.insert(points, long + 1, middle, axis=0)
    return points


def keep_inside(geometry, points, step, length):
    """Points all within the joint limits, at most ``step`` apart."""
    inside = geometry.within_limits(joints_of(geometry, points))
    if inside.all():
        return points
    return _fill_gaps(geometry, pull_inside(geometry, points, length), step, length)


@functools.lru_cache(maxsize=16)
def _gradient_offsets(length):
    """The pose itself and its central differences along x, y and phi (``1e-4 L`` in the metric), shape (7, 3)."""
    delta = 1e-4 * length
    offsets = np.zeros((7, 3))
    for k in range(3):
        h = delta / (length if k == 2 else 1.0)
        offsets[1 + 2 * k, k], offsets[2 + 2 * k, k] = h, -h
    offsets.flags.writeable = False
    return offsets


def _det_gradient(geometry, points, length):
    """Normalized det A and the norm of its gradient in the metric coordinates (x, y, L phi)."""
    delta = 1e-4 * length
    values = normalized_det(geometry, (points[:, None, :] + _gradient_offsets(length)).reshape(-1, 3)).reshape(-1, 7)
    grad = (values[:, 1::2] - values[:, 2::2]) / (2 * delta)
    return values[:, 0], np.linalg.norm(grad, axis=1)


def _singular_distance(graph, points):
    """Estimated metric distance of each pose to the singular surface, ``|det| / |grad det|``."""
    value, gradient = _det_gradient(graph.geometry, points, graph.length)
    return np.abs(value) / np.maximum(gradient, 1e-300)


def refine_near_singular(graph, points, step):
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

    def too_long(a, b, distance_a, distance_b):
        local = np.maximum(np.minimum(step, _NEAR_SINGULAR * np.minimum(distance_a, distance_b)), floor)
        lengths = chord_lengths(a, b, length)
        # Halving stops at the floor: a step shorter than twice the floor is left whole.
        return (lengths > local * (1 + 1e-12)) & (lengths >= 2 * floor)

    # Only new points are measured (a point's distance does not change), and each round
    # measures two levels of halving at once: a step's midpoint and its halves' midpoints,
    # which the next round would insert exactly where its ends' distances call for them
    # (the same points, in half the rounds of numpy calls).
    distance = _singular_distance(graph, points)
    while len(points) >= 2:
        split = np.nonzero(too_long(points[:-1], points[1:], distance[:-1], distance[1:]))[0]
        if not len(split):
            break
        if len(points) + len(split) > MAX_PATH_POINTS:
            raise PathTooLong()
        a, b = points[split], points[split + 1]
        middle = a + 0.5 * (b - a)
        quarters = np.stack([a + 0.5 * (middle - a), middle, middle + 0.5 * (b - middle)], axis=1)
        measured = _singular_distance(graph, quarters.reshape(-1, 3)).reshape(-1, 3)
        keep = np.stack([too_long(a, middle, distance[split], measured[:, 1]), np.ones(len(split), bool),
                         too_long(middle, b, measured[:, 1], distance[split + 1])], axis=1)
        if len(points) + int(keep.sum()) > MAX_PATH_POINTS:
            raise PathTooLong()
        at = np.repeat(split + 1, keep.sum(axis=1))
        points = np.insert(points, at, quarters[keep], axis=0)
        distance = np.insert(distance, at, measured[keep])
    return points


def polyline(graph, leaves, start, goal):
    """Unwrapped polyline from start through the centres of a leaf path to goal.

    A pose outside the path's end leaf reaches it through the nearest point
    of that leaf.
    """
    points = [start]
    s_leaf = graph.tree.locate(start[None])[0]
    if s_leaf != leaves[0]:
        points.append(entry_point(graph, leaves[0], start))
    points.extend(graph.centres_of(leaves))
    g_leaf = graph.tree.locate(goal[None])[0]
    if g_leaf != leaves[-1]:
        points.append(entry_point(graph, leaves[-1], goal))
    points.append(goal)
    return unwrap(points, graph.period)


