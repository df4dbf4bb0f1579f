"""Classifying poses: each pose labelled together with the FK solutions of its joint vector.

All FK solutions of one joint vector lie over one basic component, and the
``k`` of them in one aspect lie in ``k`` distinct sheets of it.  Labelling a
pose apart from its siblings can break both (each may take the other's
region, or each its own guess of the component), so the labels are decided
for all the solutions of the joint vector at once, from the joint vector
alone: the pose and its siblings, classified in different calls, get
consistent labels.  :func:`label_with_siblings` does it in four steps:

1. :func:`solution_aspects`: each solution's aspect is its leaf's; off the
   aspects' leaves, the one aspect of its sign of ``det A``, or where a sign
   has several, the nearest leaf's of that sign.  Its count ``n`` is the
   number of solutions in that aspect.
2. :func:`joint_components`: the component is the most frequent one of the
   solutions' leaf regions whose count in their aspect is the joint
   vector's there (a solution on the wrong side of a characteristic surface
   says otherwise); where none says, the one component with the joint
   vector's counts in every aspect, if only one has them; else the
   component nearest to the joint vector among those of its FK count
   (:meth:`JointSpace.component_near`, up to :data:`COMPONENT_REACH`
   voxels away); else the nearest point label of step 4 over a component
   of its FK count names it; else it has none, and neither have its
   solutions: every component near it has another FK count, so a label
   over one would be wrong by construction.
3. :func:`kept_leaf_labels`: a solution keeps its leaf's label when that
   region is a sheet of its aspect over that component (once step 2 named
   one) with its count, and
   no other solution keeps the same region (unless the region holds several
   sheets the octree did not resolve).  Only those are certified.
4. :func:`point_labels`: the others get point labels, the nearest sheet
   that fits and that no other solution of the joint vector holds, its
   distance measured to its nearest leaf (:func:`nearest_of_sheets`).
"""
from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from kinematics import as_poses, det_a, forward_kinematics, inverse_kinematics, within_limits, wrap_angle

from .labels import row_mode, sorted_unique
from .workspace import INSIDE

if TYPE_CHECKING:
    from .analysis import Analysis, LeafLabels
    from .octree import LinearOctree

__all__ = ["COMPONENT_REACH", "JointSolutions", "LeafIndex", "LeafRegions", "PoseLabels", "classify_arrays",
           "joint_components", "kept_leaf_labels", "label_with_siblings", "nearest_of_sheets", "point_labels",
           "solution_aspects"]

# Nearest inside leaves searched for a point label on a boundary leaf.
_NEIGHBOURS = 64
COMPONENT_REACH = 8
"""How far, in voxels of the joint octree's depth, a joint vector on the marked image looks for a component of
its FK count (:meth:`JointSpace.component_near`).

Twice the build's reach: the build asks whether a component is hidden
(refining where none is near), the classification which component a joint
vector lies in, and the 3-RRRs' marked set is several voxels thick: of the
3-RRR example's 21 poses over a component of another count in 5 000 at a
reach of four voxels, the 12 of two solutions lay 1.6 to 6.5 voxels from a
component of their count.
"""
# The KD-trees of leaf centres split at the middle of each box, not at the median: built in less
# than half the time (the centres lie on a dyadic lattice, so the middle splits them evenly),
# queried as fast, and a nearest neighbour is the nearest whatever the splits.
_KD_TREE = {"balanced_tree": False, "compact_nodes": False}


class LeafIndex:
    """KD-trees over the centres of an analysis' leaves, in the planning metric, phi periodic.

    One over the inside leaves (:meth:`nearest`), and one per basic region
    over its leaves (:meth:`region_leaves`), built on first use: a
    classification asks for a few dozen sheets at most.

    Parameters
    ----------
    tree : LinearOctree
        The workspace octree.
    labels : LeafLabels
        Its leaves' labels.
    characteristic_length : float
        The scale of phi in the metric.

    Attributes
    ----------
    inside : array of int, shape (q,)
        The inside leaves.
    scale : array, shape (3,)
        The metric's scale of ``(x, y, phi)``.
    lower : array, shape (3,)
        The lower corner of the octree, where the metric's coordinates start.
    """

    def __init__(self, tree: LinearOctree, labels: LeafLabels, characteristic_length: float):
        self.tree, self.basic_region = tree, labels.basic_region
        self.inside = np.nonzero(labels.workspace == INSIDE)[0]
        self.scale = np.array([1.0, 1.0, characteristic_length])
        self.lower = tree.lower
        # x and y are not periodic: a box twice their extent never wraps a neighbour.
        self._box = (tree.upper - self.lower) * self.scale * np.array([2.0, 2.0, 1.0])
        self._inside_tree = self._kd_tree(self.inside)
        self._region_trees: dict[int, tuple[cKDTree, np.ndarray]] = {}

    def _kd_tree(self, leaves):
        return cKDTree((self.tree.centers(leaves) - self.lower) * self.scale, boxsize=self._box, **_KD_TREE)

    def nearest(self, poses, count=_NEIGHBOURS):
        """The ``count`` nearest inside leaves of each pose, shape (n, count), nearest first."""
        _, near = self._inside_tree.query((poses - self.lower) * self.scale, k=min(count, len(self.inside)))
        return self.inside[near.reshape(len(poses), -1)]

    def region_leaves(self, region):
        """A KD-tree over the centres of one basic region's leaves, and those leaves, shape (p,)."""
        if region not in self._region_trees:
            members = np.flatnonzero(self.basic_region == region)
            self._region_trees[region] = (self._kd_tree(members), members)
        return self._region_trees[region]


class _NearestLeaves:
    """The nearest inside leaves of each of some poses (:meth:`LeafIndex.nearest`), looked up on demand once."""

    def __init__(self, index, poses):
        self.index, self.poses = index, poses
        k = min(_NEIGHBOURS, len(index.inside))
        # Only the poses asked for are looked up and stored: most need no point label.
        self.position = np.full(len(poses), -1, dtype=np.int64)
        self.near = np.empty((0, k), dtype=np.int64)

    def of(self, rows):
        """The nearest leaves of the poses ``rows``, shape (len(rows), k), nearest first."""
        missing = sorted_unique(rows[self.position[rows] < 0])
        if len(missing):
            self.position[missing] = len(self.near) + np.arange(len(missing))
            self.near = np.concatenate([self.near, self.index.nearest(self.poses[missing])])
        return self.near[self.position[rows]]


def _first_match(values, mask):
    """First value along axis 1 where mask holds, -1 where it never does."""
    index = np.argmax(mask, axis=1)
    return np.where(mask.any(axis=1), values[np.arange(len(values)), index], -1)


def classify_arrays(analysis: Analysis, poses, *, fk=None):
    """Labels of each pose, as arrays of shape (n,) (region ids -1 where none): :meth:`Analysis.classify_arrays`."""
    poses = as_poses(poses).copy()
    poses[:, 2] = (poses[:, 2] + np.pi) % (2 * np.pi) - np.pi
    joints = inverse_kinematics(analysis.geometry, poses)
    inside = within_limits(analysis.geometry, joints)
    leaf = analysis.tree.locate(poses)
    found = inside & (leaf >= 0)
    safe = np.maximum(leaf, 0)
    labels = analysis.labels
    component, aspect, region = (np.where(found, column[safe], -1)
                                 for column in (labels.component, labels.aspect, labels.basic_region))
    certified = found & (region >= 0)
    index = np.nonzero(inside)[0]
    if len(index):
        joint = label_with_siblings(analysis, poses[index], joints[index], component[index],
                                    None if fk is None else fk.take(index))
        component[index], aspect[index], region[index] = joint.component, joint.aspect, joint.basic_region
        certified[index] &= joint.certified
    domains = np.zeros((len(poses), len(analysis.membership)), bool)
    has_region = region >= 0
    domains[has_region] = analysis.membership[:, region[has_region]].T
    safe_regions = analysis.safe_regions.membership
    in_safe = np.zeros((len(poses), len(safe_regions)), bool)
    in_safe[has_region] = safe_regions[:, region[has_region]].T
    return {
        "pose": poses, "joints": joints, "in_workspace": inside,
        "det_a": det_a(analysis.geometry, poses), "component": component,
        "aspect": aspect, "basic_region": region,
        "on_boundary": inside & ~certified, "domains": domains,
        "partial_domains": domains & ~analysis.domain_coverage.complete[None, :], "safe_regions": in_safe,
    }


class PoseLabels(NamedTuple):
    """The labels :func:`label_with_siblings` gives some poses, each shape (k,)."""

    component: np.ndarray
    """Workspace component, -1 where none."""
    aspect: np.ndarray
    basic_region: np.ndarray
    """The pose's leaf label or its point label, -1 where none fits."""
    certified: np.ndarray
    """Whether the pose keeps its leaf's label (bool)."""


class JointSolutions(NamedTuple):
    """The FK solutions of the poses' joint vectors, the pose standing for its own, with their leaves.

    Each array is row i for pose i, slot j for its j-th solution.
    """

    poses: np.ndarray
    """shape (k, w, 3): the solutions, the pose itself in its own slot, 0 in invalid slots."""
    valid: np.ndarray
    """shape (k, w), bool."""
    itself: np.ndarray
    """shape (k,): the pose's own slot."""
    sign: np.ndarray
    """shape (k, w): the sign of det A, 0 in invalid slots."""
    leaf: np.ndarray
    """shape (k, w): the workspace leaf, -1 where none."""
    near: _NearestLeaves
    """The nearest inside leaves of each solution, by flat index ``i * w + j``."""


def _solutions(analysis, poses, fk):
    """The :class:`JointSolutions` of some poses, from the forward kinematics of their joint vectors."""
    rows = np.arange(len(poses))
    valid = fk.valid
    delta = fk.poses - poses[:, None, :]
    delta[..., 2] = wrap_angle(delta[..., 2])
    distance = np.where(valid, np.linalg.norm(np.nan_to_num(delta, nan=1e9), axis=2), np.inf)
    itself = np.argmin(distance, axis=1)
    # The pose stands for its own solution, so that its label is that of the leaf it lies in.
    solutions = np.nan_to_num(fk.poses)
    solutions[rows, itself] = poses
    leaf = np.full(valid.shape, -1)
    leaf[valid] = analysis.tree.locate(solutions[valid])
    return JointSolutions(poses=solutions, valid=valid, itself=itself,
                          sign=np.sign(np.nan_to_num(fk.det_a)).astype(np.int64),
                     leaf=leaf, near=_NearestLeaves(analysis.leaf_index, solutions.reshape(-1, 3)))


def label_with_siblings(analysis: Analysis, poses, joints, leaf_component, fk=None) -> PoseLabels:
    """Label the FK solutions of each pose's joint vector together, and give the pose its own label.

    The four steps of :mod:`octree_store.classify`.

    Parameters
    ----------
    analysis : Analysis
    poses, joints : array, shape (k, 3)
        Poses in the workspace and their joint vectors.
    leaf_component : array of int, shape (k,)
        The workspace component of each pose's leaf, -1 where it has none
        (then the nearest inside leaf's is taken).
    fk : ForwardSolutions, optional
        The forward kinematics of ``joints``, when the caller already solved it.

    Returns
    -------
    PoseLabels
    """
    if fk is None:
        fk = forward_kinematics(analysis.geometry, joints)
    solutions = _solutions(analysis, poses, fk)
    aspect = solution_aspects(analysis, solutions)
    component = _pose_components(analysis, solutions, leaf_component)
    rows, itself = np.arange(len(poses)), solutions.itself
    n = ((aspect[:, :, None] == aspect[:, None, :]) & (aspect[:, None, :] >= 0)).sum(axis=2)
    leaf_regions = _leaf_regions(analysis, solutions, aspect, n)
    basic_component = joint_components(analysis, aspect, leaf_regions, joints, fk.count)
    keep = kept_leaf_labels(analysis, leaf_regions, basic_component)
    held = point_labels(analysis, solutions, aspect, n, basic_component, keep, np.where(keep, leaf_regions.region, -1))
    return PoseLabels(component=component, aspect=aspect[rows, itself], basic_region=held[rows, itself],
                      certified=keep[rows, itself])


def solution_aspects(analysis: Analysis, solutions: JointSolutions):
    """Step 1: the aspect of each solution, shape (k, w), -1 in invalid slots.

    Its leaf's; off the aspects' leaves, the one aspect of its sign of
    ``det A``, or where a sign has several, the nearest leaf's of that sign
    (among the nearest inside leaves, else
    :class:`octree_store.growth.NearestAspectLeaves`).
    """
    labels, leaf, valid, sign = analysis.labels, solutions.leaf, solutions.valid, solutions.sign
    aspect = np.where(leaf >= 0, labels.aspect[np.maximum(leaf, 0)], -1)
    signs = analysis.aspect_signs
    single = np.array([np.flatnonzero(signs == s)[0] if (signs == s).sum() == 1 else -1 for s in (-1, 0, 1)])
    aspect = np.where(valid & (aspect < 0), single[sign + 1], aspect)
    row, slot = np.nonzero(valid & (aspect < 0))
    nearby = solutions.near.of(row * valid.shape[1] + slot)
    aspect_of = labels.aspect[nearby]
    aspect[row, slot] = _first_match(aspect_of, (aspect_of >= 0) & (labels.sign[nearby] == sign[row, slot, None]))
    # A solution none of whose nearest inside leaves is of its sign's aspects (on a band leaf of a thin pocket)
    # takes the nearest aspect leaf of its sign, however far.
    row, slot = np.nonzero(valid & (aspect < 0) & (sign != 0))
    aspect[row, slot] = analysis.aspect_leaves.aspect(solutions.poses[row, slot], sign[row, slot])
    return aspect


def _pose_components(analysis, solutions, leaf_component):
    """The workspace component of each pose: its leaf's, or its nearest inside leaf's; shape (k,)."""
    component = leaf_component.copy()
    missing = np.nonzero(component < 0)[0]
    width = solutions.valid.shape[1]
    component_of = analysis.labels.component[solutions.near.of(missing * width + solutions.itself[missing])]
    component[missing] = _first_match(component_of, component_of >= 0)
    return component


class LeafRegions(NamedTuple):
    """The basic region of each solution's leaf, and whether its count fits; each shape (k, w)."""

    region: np.ndarray
    """The leaf's basic region, -1 where none."""
    component: np.ndarray
    """That region's basic component, -1 where none."""
    count_fits: np.ndarray
    """Whether the region's component has the solution's count ``n`` in its aspect (bool)."""


def _leaf_regions(analysis, solutions, aspect, n):
    leaf = solutions.leaf
    region = np.where(leaf >= 0, analysis.labels.basic_region[np.maximum(leaf, 0)], -1)
    has = region >= 0
    component = np.where(has, analysis.regions.basic_component[np.maximum(region, 0)], -1)
    count_fits = has & (analysis.aspect_counts[np.maximum(component, 0), np.maximum(aspect, 0)] == n)
    return LeafRegions(region=region, component=component, count_fits=count_fits)


def joint_components(analysis: Analysis, aspect, leaf_regions: LeafRegions, joints, fk_count):
    """Step 2: the basic component of each joint vector, shape (k,), -1 where still unknown.

    The most frequent one of its solutions' leaf regions whose count fits (in
    the solution's aspect, and the component's FK count the joint vector's);
    else the one component with the joint vector's counts in every aspect,
    if only one has them; else the nearest one of its FK count within
    :data:`COMPONENT_REACH` voxels (:meth:`JointSpace.component_near`).
    """
    counts = analysis.aspect_counts
    # A leaf region names the component only where that component has the joint vector's FK count: with
    # several aspects of a sign (the 3-PRR example's pockets), a solution's count can fit its own aspect
    # over a component that lacks the solution of another.
    total_fits = analysis.joint_space.solutions[np.maximum(leaf_regions.component, 0)] == np.asarray(fk_count)[:, None]
    component = row_mode(np.where(leaf_regions.count_fits & total_fits, leaf_regions.component, -1))
    # Where the leaves do not say, the counts per aspect may name one component alone.
    per_aspect = (aspect[:, :, None] == np.arange(counts.shape[1])).sum(axis=1)
    named = (counts[None, :, :] == per_aspect[:, None, :]).all(axis=2)
    alone = (component < 0) & (named.sum(axis=1) == 1)
    component[alone] = np.argmax(named[alone], axis=1)
    unknown = np.flatnonzero(component < 0)
    component[unknown] = analysis.joint_space.component_near(joints[unknown], fk_count[unknown], COMPONENT_REACH)
    return component


def kept_leaf_labels(analysis: Analysis, leaf_regions: LeafRegions, component):
    """Step 3: which solutions keep their leaf's label, shape (k, w) bool.

    Those whose leaf's region is a sheet of their aspect over the joint
    vector's component with their count, where no other solution of the
    joint vector keeps the same region (unless it holds several sheets).
    Where the component is still unknown, none does.
    """
    region, regions = leaf_regions.region, analysis.regions
    safe_region = np.maximum(region, 0)
    # A fragment left unjoined covers only part of its component and is
    # in no domain: its poses take the point label of the nearest sheet.  A component still unknown is one
    # that no leaf region with the joint vector's FK count named (step 2): a leaf region kept there would be
    # over a component of another count, the pose's own label alone, and the point labels of its siblings
    # could name another component (the crank-limited 3-RRR's siblings did, classified in separate calls).
    agree = leaf_regions.count_fits & regions.sheet[safe_region] & (leaf_regions.component == component[:, None])
    exclusive = agree & ~regions.several_sheets[safe_region]
    clash = ((region[:, :, None] == region[:, None, :]) & exclusive[:, :, None] & exclusive[:, None, :]
             & ~np.eye(region.shape[1], dtype=bool))
    return agree & ~clash.any(axis=2)


def point_labels(analysis: Analysis, solutions: JointSolutions, aspect, n, component, keep, held):
    """Step 4: the regions the solutions hold once those that keep no leaf label take point labels.

    Parameters
    ----------
    analysis : Analysis
    solutions : JointSolutions
    aspect, n : array of int, shape (k, w)
        Aspect and same-aspect count of each solution.
    component : array of int, shape (k,)
        Basic component of each joint vector, -1 where unknown (the nearest
        point label over a component of its FK count then names it; where
        there is none, its solutions get no region).
    keep : array of bool, shape (k, w)
        The solutions that keep their leaf's label.
    held : array of int, shape (k, w)
        Their regions, -1 elsewhere.

    Returns
    -------
    held : array of int, shape (k, w)
        The region of each solution, -1 where none fits.
    """
    held, component = held.copy(), component.copy()
    rows, itself, width = np.arange(len(held)), solutions.itself, held.shape[1]
    # Point labels are settled row by row: where the pose keeps its leaf's
    # label, the others' point labels cannot change it.
    row, slot = np.nonzero(solutions.valid & ~keep & (aspect >= 0) & ~keep[rows, itself][:, None])
    # Where the component is unknown, the nearest leaves that fit over a
    # component of the joint vector's FK count (whose nearest claim then
    # names the component; where none does, the solutions keep no region:
    # any other is over a component of another count), ...
    unnamed = np.flatnonzero(component[row] < 0)
    near = solutions.near.of(row[unnamed] * width + slot[unnamed])
    near_component = analysis.regions.basic_component[np.maximum(analysis.labels.basic_region[near], 0)]
    of_count = (near >= 0) & (analysis.joint_space.solutions[near_component]
                              == solutions.valid.sum(axis=1)[row[unnamed]][:, None])
    _claim(analysis, np.where(of_count, near, -1), solutions.poses, held, row[unnamed], slot[unnamed], aspect, n,
           component)
    # ... and where it is known, the nearest leaf of each sheet that could
    # hold the solution, however far: near a thin sheet, or near a cusp
    # where the solutions crowd into one sheet's leaves, every nearby leaf
    # can belong to the others.
    again = (held[row, slot] < 0) & (component[row] >= 0)
    row, slot = row[again], slot[again]
    if len(row):
        _claim(analysis, nearest_of_sheets(analysis, solutions.poses[row, slot], aspect[row, slot], n[row, slot],
                                           component[row]),
               solutions.poses, held, row, slot, aspect, n, component)
    return held


def _claim(analysis, near, solutions, held, row, slot, aspect, n, component):
    """Point labels of some FK solutions, distinct among the solutions of one joint vector.

    Each solution takes the first of its ``near`` leaves whose region is
    a sheet of its aspect over its joint vector's component (where
    known) with its count ``n``, and that no other solution of the joint
    vector holds; where two want one region, the one nearer to the
    wanted leaf's centre takes it and the other looks again.  A region
    holding several sheets the octree did not resolve is no exception: a
    point label has no leaf of the region to say which of its sheets the
    solution is on, so only leaf labels (:func:`kept_leaf_labels`) share it.

    Parameters
    ----------
    near : array of int, shape (t, q)
        Leaves near each solution to label, nearest first, -1 for none.
    solutions : array, shape (k, w, 3)
        The FK solutions of each joint vector.
    held : array of int, shape (k, w)
        Region of each solution, -1 where none; updated in place.
    row, slot : array of int, shape (t,)
        The solutions to label.
    aspect, n : array of int, shape (k, w)
        Aspect and same-aspect count of each solution.
    component : array of int, shape (k,)
        Basic component of each joint vector, -1 where unknown; set in
        place where a point label names it.
    """
    regions = analysis.regions
    sheet = regions.sheet
    candidate = np.where(near >= 0, analysis.labels.basic_region[near], -1)
    safe = np.maximum(candidate, 0)
    cand_aspect = regions.aspect[safe]
    cand_component = regions.basic_component[safe]
    fits = ((candidate >= 0) & sheet[safe] & (cand_aspect == aspect[row, slot][:, None])
            & (analysis.aspect_counts[cand_component, cand_aspect] == n[row, slot][:, None]))
    scale = analysis.leaf_index.scale
    tree = analysis.tree
    open_ = np.arange(len(row))
    # Every round settles at least one solution of each joint vector that
    # still has open ones, so there are at most w rounds.
    while len(open_):
        want = component[row[open_]]
        free = (fits[open_] & ((want[:, None] < 0) | (cand_component[open_] == want[:, None]))
                & ~(candidate[open_, :, None] == held[row[open_]][:, None, :]).any(axis=2))
        first = np.argmax(free, axis=1)
        found = free[np.arange(len(open_)), first]
        open_, first = open_[found], first[found]
        if not len(open_):
            break
        wanted = candidate[open_, first]
        chosen = near[open_, first]
        centre = tree.lower + (tree.upper - tree.lower) * np.ldexp(
            tree.coords[chosen] + 0.5, -tree.levels[chosen].astype(np.int64)[:, None])
        gap = centre - solutions[row[open_], slot[open_]]
        gap[:, 2] = wrap_angle(gap[:, 2])
        gap = np.linalg.norm(gap * scale, axis=1)
        # Where neither the leaf labels nor the joint space named the
        # component, the nearest claim of the joint vector names it for all
        # of its solutions.
        order = np.lexsort((gap, row[open_]))
        nearest = order[np.r_[True, row[open_][order][1:] != row[open_][order][:-1]]]
        unnamed = nearest[component[row[open_][nearest]] < 0]
        component[row[open_][unnamed]] = cand_component[open_[unnamed], first[unnamed]]
        eligible = cand_component[open_, first] == component[row[open_]]
        # The nearest claimant of each (joint vector, region) wins.
        claim = row[open_] * len(sheet) + wanted
        order = np.lexsort((gap, claim))
        winner = np.zeros(len(open_), bool)
        winner[order] = np.r_[True, claim[order][1:] != claim[order][:-1]]
        winner &= eligible
        held[row[open_[winner]], slot[open_[winner]]] = wanted[winner]
        open_ = open_[~winner]


def nearest_of_sheets(analysis: Analysis, poses, aspect, n, component):
    """The nearest leaf of each sheet that could hold each pose, nearest first.

    Parameters
    ----------
    analysis : Analysis
    poses : array, shape (t, 3)
    aspect, n, component : array of int, shape (t,)
        The pose's aspect, same-aspect FK count and basic component.

    Returns
    -------
    leaves : array of int, shape (t, q)
        One leaf per sheet of the pose's aspect over its component whose
        count is ``n``, nearest first; -1 pads the rows.
    """
    regions, index = analysis.regions, analysis.leaf_index
    region_aspect, region_component = regions.aspect, regions.basic_component
    fit = (regions.sheet[None, :] & (region_aspect == aspect[:, None]) & (region_component == component[:, None])
           & (analysis.aspect_counts[region_component, region_aspect][None, :] == n[:, None]))
    width = max(int(fit.sum(axis=1).max()), 1)
    leaves = np.full((len(poses), width), -1, dtype=np.int64)
    distance = np.full((len(poses), width), np.inf)
    rank = np.cumsum(fit, axis=1) - 1
    # One query per sheet (a few dozen), over that sheet's leaves.
    for r in np.flatnonzero(fit.any(axis=0)):
        rows = np.flatnonzero(fit[:, r])
        tree, members = index.region_leaves(r)
        distance[rows, rank[rows, r]], nearest = tree.query((poses[rows] - index.lower) * index.scale)
        leaves[rows, rank[rows, r]] = members[nearest]
    return np.take_along_axis(leaves, np.argsort(distance, axis=1), axis=1)
