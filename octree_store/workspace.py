"""The workspace octree and its refinement (steps 1 and 3 of :mod:`octree_store.build`).

Each leaf carries its leg-limit status (OUTSIDE, INSIDE or STRADDLE the
workspace boundary, by a rigorous bound on the leg lengths over the cell),
the sign of ``det A`` over it (0 where it may change) and, once the joint
space is known, the basic component that its centre and corners map to.
Leaves are split until each is decided or reaches its depth limit.
"""
from __future__ import annotations

import numpy as np

from kinematics import CELL_INSIDE, CELL_OUTSIDE, CELL_STRADDLE, Manipulator

from . import _kernels as octree_kernels
from .joint_space import PINCH_LEVELS, SPECK_SHARE, JointSpace
from .labels import drop_specks, first_of, label_components
from .octree import MAX_DEPTH_LIMIT, LinearOctree

__all__ = ["INSIDE", "OUTSIDE", "STRADDLE", "WorkspaceRefinement", "det_sign_over_cells", "straddling_children",
           "workspace_box", "workspace_status"]

OUTSIDE, INSIDE, STRADDLE = CELL_OUTSIDE, CELL_INSIDE, CELL_STRADDLE
_START_DEPTH = 3
# Face steps through leaves of no aspect within which two aspects of one sign are taken as pinched apart
# (at the depth; twice as many a level below it).
_PINCH_HOPS = 8
# How many levels below the depth the aspect pinches may split: one more than the joint space's pinches, for
# a neck of one sign region that runs along a reach boundary through leaves straddling it (the crank-limited
# 3-RRR's det A < 0 one, about a quarter of each level-9 leaf out of reach at depth 7).
ASPECT_PINCH_LEVELS = PINCH_LEVELS + 1
_CORNER_SIGNS = np.array([[(c >> a) & 1 for a in range(3)] for c in range(8)], dtype=float) * 2 - 1


def workspace_box(geometry: Manipulator):
    """Root box of the workspace octree: positions from the geometry, phi in [-pi, pi)."""
    return geometry.workspace_box()


def workspace_status(geometry, centres, half_sizes):
    """Workspace status of cells (OUTSIDE, INSIDE, STRADDLE), int8 (m,): :meth:`Manipulator.cell_status`, rigorous."""
    return geometry.cell_status(centres, half_sizes)


def cell_components(geometry, joint_tree, joint_component, centres, half_sizes):
    """The label of the joint leaves that a cell's centre and corners all map to, and the deepest of them.

    Parameters
    ----------
    geometry : Manipulator
    joint_tree : LinearOctree
        The joint-space octree.
    joint_component : array of int, shape (n,)
        A label of each of its leaves, -1 for none.
    centres, half_sizes : array, shape (m, 3)
        Workspace cells.

    Returns
    -------
    label, deepest : array of int64, shape (m,)
        The common label (-1 where the nine points disagree), and the deepest
        level of a labelled joint leaf among the nine (0 if none).
    """
    tree = joint_tree

    def joints_of(centres, half_sizes):
        return geometry.corner_joints(centres, half_sizes, _CORNER_SIGNS)
    return octree_kernels.cell_components(
        joints_of, np.ascontiguousarray(centres, dtype=float), np.ascontiguousarray(half_sizes, dtype=float),
        tree.lower, tree.upper, tree.periodic, tree.keys, tree.levels, tree.max_depth, *tree.directory,
        joint_component)


def det_sign_over_cells(geometry, centres, half_sizes):
    """Sign of ``det A`` over cells: +-1 where the centre and corners agree, else 0, int8 shape (m,)."""
    return geometry.cell_det_signs(centres, half_sizes, _CORNER_SIGNS)


# The 3x3x3 lattice of a cell (corners, edge and face midpoints, centre) holds
# the corners of all eight children: index of child k's corner j in it.
_LATTICE = np.array([[i, j, k] for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)], dtype=float)
_CHILD_CORNERS = np.array([[int(np.nonzero((_LATTICE == (c + d) / 2).all(axis=1))[0][0]) for d in _CORNER_SIGNS]
                           for c in _CORNER_SIGNS])


def straddling_children(geometry, centres, half):
    """The children of cells over which ``det A`` may change sign.

    Equivalent to :func:`det_sign_over_cells` on the eight children, with the
    corners the children share evaluated once (35 evaluations, not 72).
    """
    straddle = geometry.straddling_children(centres, half, _LATTICE, _CHILD_CORNERS, _CORNER_SIGNS)
    # Only the kept children are built: at depth 8 all eight would take gigabytes.
    return octree_kernels.kept_children(np.ascontiguousarray(centres, dtype=float),
                                        np.ascontiguousarray(half, dtype=float), straddle, _CORNER_SIGNS)


class WorkspaceRefinement:
    """Refinement of the workspace octree, carrying per-leaf labels across splits."""

    def __init__(self, geometry, depth):
        self.geometry = geometry
        self.depth = depth
        lower, upper = workspace_box(geometry)
        self.tree = LinearOctree.uniform(lower, upper, _START_DEPTH, periodic=(False, False, True),
                                         max_depth=depth + ASPECT_PINCH_LEVELS)
        self.joint_space: JointSpace | None = None
        self.state = self._evaluate(np.arange(self.tree.n_leaves))
        self._adjacent = (None, None)

    def face_pairs(self):
        """Face-adjacent leaf pairs of the current tree (:meth:`LinearOctree.face_adjacency`).

        Kept until the tree is split: the last pinch check and the labels
        ask for the pairs of one tree.
        """
        tree, pairs = self._adjacent
        if tree is not self.tree:
            pairs = self.tree.face_adjacency()[0]
            self._adjacent = (self.tree, pairs)
        return pairs

    def _evaluate(self, index):
        centres = self.tree.centers(index)
        half = self.tree.half_sizes(index)
        workspace = workspace_status(self.geometry, centres, half)
        sign = det_sign_over_cells(self.geometry, centres, half)
        return {"workspace": workspace, "sign": sign, **self._components(centres, half, workspace, sign)}

    def _components(self, centres, half, workspace, sign):
        """Basic component (-1 if none) and depth limit of cells, from their centres, half sizes and status."""
        component = np.full(len(centres), -1, dtype=np.int64)
        limit = np.full(len(centres), self.depth, dtype=np.int64)
        if self.joint_space is not None:
            cells = np.nonzero((workspace == INSIDE) & (sign != 0))[0]
            component[cells], limit[cells] = self._basic_component(centres[cells], half[cells])
        return {"component": component, "limit": limit}

    def _basic_component(self, centres, half):
        """Basic component that a cell's centre and corners all map to (else -1), and the cell's depth limit.

        Sampling the corners, not a rigorous box, keeps the bands around the
        characteristic surfaces thin; the marked image itself is rigorous.
        Where the joint octree cleared sub-voxels below its base depth (the
        neck of a pinch of the marked image), the workspace cells that map
        there may be refined as many levels more, so that the neck has cells
        of its own in the workspace too.
        """
        space = self.joint_space
        label, deepest = cell_components(self.geometry, space.tree, space.component, centres, half)
        # Only the cleared sub-voxels of a pinch, not the marked ones, call for finer workspace cells.
        return label, self.depth + np.maximum(deepest - space.depth, 0)

    def _wants_split(self):
        s = self.state
        split = (s["workspace"] == STRADDLE) | ((s["workspace"] == INSIDE) & (s["sign"] == 0))
        if self.joint_space is not None:
            undecided = (s["workspace"] == INSIDE) & (s["sign"] != 0) & (s["component"] < 0)
            return (split & (self.tree.levels < self.depth)) | (undecided & (self.tree.levels < s["limit"]))
        return split & (self.tree.levels < self.depth)

    def refine(self):
        while True:
            split = self._wants_split()
            if not split.any():
                break
            self._split(split)
        for level in range(ASPECT_PINCH_LEVELS):
            split = self._aspect_pinches(_PINCH_HOPS << level)
            if not split.any():
                break
            self._split(split)

    def _split(self, split):
        self.tree, parent = self.tree.refine(split)
        fresh = np.nonzero(split[parent])[0]
        self.state = {k: v[parent] for k, v in self.state.items()}
        for k, v in self._evaluate(fresh).items():
            self.state[k][fresh] = v

    def aspects(self, pairs):
        """Aspect of each leaf (sign-definite inside leaves, face-connected, specks dropped), -1 elsewhere."""
        s = self.state
        in_aspect = (s["workspace"] == INSIDE) & (s["sign"] != 0)
        aspect = label_components(self.tree.n_leaves, pairs, mask=in_aspect, values=s["sign"])
        return drop_specks(aspect, self.tree.volumes(), SPECK_SHARE)

    def _aspect_pinches(self, hops):
        """Leaves at the depth limit that may cut one sign region of det A into several aspects.

        A leaf over which det A changes sign, or that straddles the
        workspace boundary, belongs to no aspect; at the depth limit a band
        of such leaves can cut a thin neck of one sign region (where the
        singular surface runs close to the workspace boundary).  The leaves
        of that band within ``hops`` face steps of two aspects of one sign
        are split, up to ``ASPECT_PINCH_LEVELS`` more times: the pieces then join
        through the decided children, or stay apart because the sign really
        changes between them.  :meth:`refine` doubles ``hops`` at each level
        below the depth: a band split ``k`` times is ``2**k`` times as many
        face steps across, and with a fixed count the split leaves of a neck
        longer than ``_PINCH_HOPS`` depth cells (the 3-RRR example's, where
        det A = 0 runs along a leg's reach boundary) were no longer reached
        from both sides, and the neck stayed cut.
        """
        pairs = self.face_pairs()
        aspect = self.aspects(pairs)
        sign = first_of(aspect, self.state["sign"].astype(np.int64))
        gap = (self.state["workspace"] != OUTSIDE) & (aspect < 0)
        pinched = np.zeros(self.tree.n_leaves, bool)
        # Steps into or within the gap only: reach spreads from an aspect through gap leaves.
        into_gap = gap[pairs[:, 0]] | gap[pairs[:, 1]]
        start, neighbour = octree_kernels.neighbour_lists(self.tree.n_leaves,
                                                          np.ascontiguousarray(pairs[into_gap], dtype=np.int64))
        gap_leaves = np.flatnonzero(gap)
        for s in (-1, 1):
            pieces = np.flatnonzero(sign == s)
            if len(pieces) < 2:
                continue
            reach = octree_kernels.spread_through(start, neighbour, gap_leaves, aspect[:, None] == pieces[None, :],
                                                  hops)
            pinched |= gap & (reach.sum(axis=1) >= 2)
        # Splitting a sign-definite inside leaf (a speck of an aspect) changes nothing.
        undecided = (self.state["workspace"] == STRADDLE) | (self.state["sign"] == 0)
        return pinched & undecided & (self.tree.levels < self.tree.max_depth)

    def singular_leaves(self):
        """Leaves that may hold singular poses: det A may change sign over them, inside or straddling."""
        s = self.state
        return np.nonzero((s["sign"] == 0) & (s["workspace"] != OUTSIDE))[0]

    def singular_cells(self, leaves=None, extra_levels=2) -> tuple[np.ndarray, np.ndarray]:
        """Cells of some leaves (default :meth:`singular_leaves`) that may hold singular poses, split
        ``extra_levels`` more times.

        Splitting the straddling leaves further before mapping them to the
        joint space shrinks the rigorous bound, hence the thickness of the
        marked singular image; only the sub-cells that still straddle are kept.

        Returns
        -------
        centres, half_sizes : array, shape (k, 3)
        """
        leaves = self.singular_leaves() if leaves is None else leaves
        centres = self.tree.centers(leaves)
        half = self.tree.half_sizes(leaves)
        for _ in range(extra_levels):
            centres, half = straddling_children(self.geometry, centres, half)
        return centres, half

    def leaf_ids(self, leaves):
        """Identity of leaves across refinements: a leaf and its first child share a key, not a level."""
        return self.tree.keys[leaves] * (MAX_DEPTH_LIMIT + 1) + self.tree.levels[leaves]

    def set_joint_space(self, joint_space):
        self.joint_space = joint_space
        # The leg-limit status and the sign of det A do not depend on the joint space.
        self.state.update(self._components(self.tree.centers(), self.tree.half_sizes(), self.state["workspace"],
                                           self.state["sign"]))
