"""Characteristic-surface crossings along a planned path.

Crossing a characteristic surface changes ``n``, the number of FK solutions
of IK(X) in X's aspect (same det A sign), by one.  ``n`` is computed at every
path point; each unit change between two points is one crossing, inserted
as a path point between them.  Where the labels change (basic region within
the aspect, or joint-space basic component) but ``n`` does not, those steps
are sampled four times finer, to catch two crossings within one step.
"""
from __future__ import annotations

import numpy as np

from kinematics import same_aspect_counts

from .smoothing import pull_inside
from .unchecked import det_signs, joints_of

__all__ = ["characteristic_events"]

_EVENT_POINTS = 200      # at most this many path steps sampled finer for events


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


def _crossing_points(steps, before, after, p0, p1):
    """The crossings of some steps of a path: (the position of each in the path, its point).

    Step ``k`` (``steps[k]``) runs from ``p0[k]`` to ``p1[k]`` (shape (j, 3))
    with the counts ``before[k]`` and ``after[k]`` at its ends: ``m = |after -
    before|`` crossings, at ``p0 + f / (m + 1) * (p1 - p0)`` for ``f = 1..m``,
    each inserted after the step's first point (position ``steps[k] + 1``),
    in step order.
    """
    m = np.abs(np.asarray(after, np.int64) - np.asarray(before, np.int64))
    which = np.repeat(np.arange(len(m)), m)
    f = np.arange(len(which)) - np.repeat(np.cumsum(m) - m, m) + 1
    share = f / (m[which] + 1)
    return np.asarray(steps, np.int64)[which] + 1, p0[which] + share[:, None] * (p1[which] - p0[which])


def characteristic_events(graph, points, protect):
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
    component = graph.joint_space.component_of(joints_of(geometry, points))
    counts = np.full(len(points), -1, np.int64)
    aspect = graph.aspect_of_sign(det_signs(geometry, points))
    known = (component >= 0) & (aspect >= 0) & (component < graph.aspect_counts.shape[0])
    counts[known] = graph.aspect_counts[component[known], aspect[known]]
    # A point whose two steps are both left out is never compared (the singular crossing
    # itself): its count is not asked of FK, which is slowest right there.
    read = np.zeros(len(points), bool)
    read[:-1] |= usable
    read[1:] |= usable
    unknown = np.nonzero((counts < 0) & read)[0]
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
        joints = joints_of(geometry, batch)
        # A pose out of the working mode's reach (the 3-PRR's and 3-RRR's) has no joint vector,
        # so no FK count: it stays unknown (-1), and no crossing is counted next to it.
        reached = np.isfinite(joints).all(axis=1)
        found = np.full(len(batch), -1, np.int64)
        found[reached] = same_aspect_counts(geometry, joints[reached],
                                            det_signs(geometry, batch[reached]))
        counts[unknown] = found[:len(unknown)]
        fine_counts = found[len(unknown):].reshape(len(closer), sub - 1)
    plain = usable.copy()
    plain[closer] = False  # those steps are counted on their finer samples below
    known_steps = (counts[1:] >= 0) & (counts[:-1] >= 0)
    steps = np.nonzero(plain & known_steps & (counts[1:] != counts[:-1]))[0]
    found_plain = _crossing_points(steps, counts[steps], counts[steps + 1], points[steps], points[steps + 1])
    found_fine = [np.zeros(0, np.int64), np.zeros((0, 3))]
    if closer:
        # Each finer step's count chain, end to end; a crossing per unit change between two known counts.
        steps = np.array(closer, np.int64)
        chain = np.column_stack([counts[steps], fine_counts, counts[steps + 1]])
        row, q = np.nonzero((chain[:, 1:] != chain[:, :-1]) & (chain[:, 1:] >= 0) & (chain[:, :-1] >= 0))
        where = np.concatenate([[0.0], t, [1.0]])
        step = steps[row]
        a, d = points[step], points[step + 1] - points[step]
        found_fine = _crossing_points(step, chain[row, q], chain[row, q + 1], a + where[q][:, None] * d,
                                      a + where[q + 1][:, None] * d)
    positions = np.concatenate([found_plain[0], found_fine[0]])
    if not len(positions):
        return points, [], identity
    values = np.concatenate([found_plain[1], found_fine[1]])
    order = np.argsort(positions, kind="stable")
    positions = positions[order]
    old_to_new = identity + np.searchsorted(positions, identity, side="right")
    new_points = np.insert(points, positions, values[order], axis=0)
    new_points = pull_inside(geometry, new_points, graph.length)
    return new_points, (positions + np.arange(len(positions))).tolist(), old_to_new
