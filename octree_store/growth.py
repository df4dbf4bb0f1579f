"""Growing the basic regions through the bands the conservative marking leaves.

A workspace cell is *regular* when its centre and corners map to one basic
component, away from the marked singular image.  The marked image is
thick, and near the singular surface the inverse kinematics folds (joint
distance grows like the square of workspace distance), so a thin joint band
becomes a thick workspace band.  Those band cells still have a well-defined
count ``n(X)`` of same-aspect FK solutions, and crossing a characteristic
surface changes ``n`` by exactly one.  Growing each labelled region into the
band cells whose ``n`` equals the region's own count therefore stops at the
right surface; only where two regions of equal count meet (along the
crossing curve of two characteristic surfaces) can a cell go to the wrong
one, and the error stays local.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from kinematics import MAX_SOLUTIONS, forward_kinematics, inverse_kinematics
from kinematics.kernels import own_solutions

from . import _kernels as kernels
from .sampling import points_in_leaves, sample_per_group

__all__ = ["NearestAspectLeaves", "aspect_of_solutions", "same_aspect_siblings", "grow_labels",
           "aspect_counts_per_component"]


class NearestAspectLeaves:
    """The nearest leaf of each aspect sign's aspects, for poses off the aspects' leaves.

    A sign with several aspects (the 3-PRR example's four det A > 0
    pockets) cannot give its first aspect to every unlabelled pose of that
    sign: a pose on a band leaf of one pocket would count in another, and a
    basic component would then seem to hold solutions of aspects it never
    reaches.  The nearest aspect leaf of the pose's sign names it instead,
    as :func:`octree_store.classify.solution_aspects` does.  The KD-trees
    over the leaf centres (phi scaled by the characteristic length and
    wrapped) are built on first use, for the signs with several aspects only.

    Parameters
    ----------
    tree : LinearOctree
        The workspace octree.
    aspect_labels : array of int, shape (m,)
        Aspect of each leaf, -1 off the aspects.
    aspect_signs : array of int, shape (a,)
    characteristic_length : float
    """

    def __init__(self, tree, aspect_labels, aspect_signs, characteristic_length):
        self.tree, self.aspect_labels, self.aspect_signs = tree, aspect_labels, np.asarray(aspect_signs)
        self.scale = np.array([1.0, 1.0, characteristic_length])
        # x and y are not periodic: a box twice their extent never wraps a neighbour.
        self._box = (tree.upper - tree.lower) * self.scale * np.array([2.0, 2.0, 1.0])
        self._trees: dict[int, tuple[cKDTree, np.ndarray]] = {}

    def several(self, sign):
        """Whether the sign (+1 or -1) has several aspects."""
        return int((self.aspect_signs == sign).sum()) > 1

    def aspect(self, poses, sign):
        """Aspect of the nearest leaf of an aspect of the sign to each pose (k, 3), shape (k,).

        ``sign`` is +1 or -1, one for all poses or one each (k,); -1 where the sign has no aspect.
        """
        poses = np.asarray(poses, dtype=float).reshape(-1, 3)
        sign = np.broadcast_to(np.asarray(sign), (len(poses),))
        found = np.full(len(poses), -1, dtype=np.int64)
        for s in (-1, 1):
            rows = np.flatnonzero(sign == s)
            if not len(rows):
                continue
            if s not in self._trees:
                leaves = np.flatnonzero((self.aspect_labels >= 0)
                                        & (self.aspect_signs[np.maximum(self.aspect_labels, 0)] == s))
                self._trees[s] = (cKDTree(self._scaled(self.tree.centers(leaves)), boxsize=self._box),
                                  self.aspect_labels[leaves])
            kd_tree, aspect = self._trees[s]
            if len(aspect):
                found[rows] = aspect[kd_tree.query(self._scaled(poses[rows]))[1]]
        return found

    def _scaled(self, poses):
        scaled = (np.asarray(poses, dtype=float) - self.tree.lower) * self.scale
        # phi wrapped into the box, x and y clipped into it (a pose off the tree's box is rare and far).
        scaled[:, 2] %= self._box[2]
        scaled[:, :2] = np.clip(scaled[:, :2], 0.0, np.nextafter(self._box[:2], 0))
        return scaled


def aspect_of_solutions(analysis_tree, aspect_labels, aspect_signs, poses, det_values, nearest=None):
    """Aspect of FK solutions: the aspect of their leaf, or by det sign where unlabelled.

    Off the aspects' leaves, a solution takes the one aspect of its sign of
    det A; where that sign has several, the aspect of the nearest leaf of
    one of them (``nearest``, a :class:`NearestAspectLeaves`), or without
    ``nearest`` the largest (the first).
    """
    leaf = analysis_tree.locate(poses)
    aspect = np.where(leaf >= 0, aspect_labels[np.maximum(leaf, 0)], -1)
    unlabelled = aspect < 0
    if unlabelled.any() and len(aspect_signs):
        # The largest aspect of a sign (the first) stands in for an unlabelled solution.
        by_sign = np.full(3, -1)
        for sign in (-1, 1):
            match = np.nonzero(aspect_signs == sign)[0]
            if len(match):
                by_sign[sign + 1] = match[0]
        sign_of = np.sign(det_values).astype(int)
        aspect[unlabelled] = by_sign[sign_of[unlabelled] + 1]
        if nearest is not None:
            for sign in (-1, 1):
                rows = np.flatnonzero(unlabelled & (sign_of == sign))
                if len(rows) and nearest.several(sign):
                    aspect[rows] = nearest.aspect(poses[rows], sign)
    return aspect


def same_aspect_siblings(geometry, tree, aspect_labels, aspect_signs, poses, pose_aspect, nearest):
    """``n(X)`` and the same-aspect FK siblings of each pose.

    Parameters
    ----------
    poses : array, shape (k, 3)
    pose_aspect : array of int, shape (k,)
    nearest : NearestAspectLeaves
        For :func:`aspect_of_solutions`: the build makes one for all its calls.

    Returns
    -------
    counts : array of int, shape (k,)
        The FK solutions of ``IK(X)`` in X's own aspect, X included.
    pose : array of int, shape (s,)
        For each same-aspect sibling (a solution other than X itself), the row of its X.
    siblings : array, shape (s, 3)
        The siblings.
    """
    fk = forward_kinematics(geometry, inverse_kinematics(geometry, poses))
    valid = fk.valid
    aspect = np.full(valid.shape, -1)
    aspect[valid] = aspect_of_solutions(tree, aspect_labels, aspect_signs, fk.poses[valid], fk.det_a[valid],
                                        nearest)
    same = aspect == pose_aspect[:, None]
    # Without the (k, 6, 3) distance temporaries (a gigabyte over the bands at depth 8).
    itself = own_solutions(np.ascontiguousarray(fk.poses), np.ascontiguousarray(valid), np.ascontiguousarray(poses))
    sibling = same.copy()
    sibling[np.arange(len(poses)), itself] = False
    # Only the siblings are kept: the (k, 6, 3) table over the bands is most of a depth-8 build's memory.
    pose, slot = np.nonzero(sibling)
    return same.sum(axis=1), pose, fk.poses[pose, slot]


def aspect_counts_per_component(geometry, joint_space, tree, aspect_labels, aspect_signs, nearest, rng,
                                samples=32):
    """FK solutions of each basic component in each aspect, shape (c, a).

    The majority over ``samples`` random joint vectors of the component;
    ``nearest`` (a :class:`NearestAspectLeaves`) names the aspect of a
    solution off the aspects' leaves.
    """
    space = joint_space
    n_aspects = len(aspect_signs)
    table = np.zeros((space.n_components, n_aspects), dtype=np.int64)
    leaves = np.nonzero(space.component >= 0)[0]
    if not len(leaves) or not n_aspects:
        return table
    chosen = leaves[sample_per_group(space.component[leaves], space.tree.volumes()[leaves], samples, rng)]
    points = points_in_leaves(space.tree, chosen, rng)
    fk = forward_kinematics(geometry, points)
    valid = fk.valid
    aspect = np.full(valid.shape, -1)
    aspect[valid] = aspect_of_solutions(tree, aspect_labels, aspect_signs, fk.poses[valid], fk.det_a[valid],
                                        nearest)
    per_sample = np.stack([(aspect == a).sum(axis=1) for a in range(n_aspects)], axis=1)
    sample_component = space.component[chosen]
    for a in range(n_aspects):
        votes = np.zeros((space.n_components, MAX_SOLUTIONS + 1), dtype=np.int64)
        np.add.at(votes, (sample_component, per_sample[:, a]), 1)
        table[:, a] = votes.argmax(axis=1)
    return table


def grow_labels(pairs, labels, accepts):
    """Seeded region growth over a graph.

    Parameters
    ----------
    pairs : array of int, shape (e, 2)
        Undirected edges.
    labels : array of int, shape (n,)
        Seed labels, -1 for unlabelled nodes.
    accepts : callable(nodes, labels) -> array of bool
        Whether each unlabelled node may take the label offered to it.

    Returns
    -------
    labels : array of int, shape (n,)
        Every node reachable from a seed through accepting nodes is labelled;
        a node offered several labels at once takes the smallest.
    """
    labels = labels.copy()
    # Edges grouped by source, so that each round reads only the edges out
    # of the nodes labelled in the round before: an older labelled node's
    # offers were all accepted or refused already, and the answer to an
    # offer never changes.
    if len(pairs) and len(labels) >= 2**31:
        raise ValueError("grow_labels takes fewer than 2**31 nodes")
    start, target = kernels.neighbour_lists(len(labels), np.ascontiguousarray(pairs, dtype=np.int64).reshape(-1, 2))
    frontier = np.flatnonzero(labels >= 0)
    while len(frontier):
        nodes, offered = kernels.open_offers(start, target, frontier.astype(np.int64), labels)
        ok = accepts(nodes, offered)
        frontier = np.sort(kernels.take_smallest_offers(nodes[ok], offered[ok], labels))
    return labels
