"""The joint space (the geometry's box of joint limits): the singular image and the basic components.

The basic components are the connected regions of the joint space that
the image of the parallel singular surface leaves; the number of
forward-kinematics solutions is constant on each.  The image is marked
conservatively: every singular workspace cell is mapped through the
inverse kinematics with a rigorous bound on how far the joints of its
singular poses move over the cell
(:meth:`kinematics.Manipulator.singular_image_bounds`), and every
joint voxel its image may touch is marked.  A
marked voxel is a boundary leaf of the joint octree; the unmarked region
coarsens into large leaves.  Conservative marking matters: a single
missed voxel on the singular image would join two components, which is
the failure the design warns about (regions touching along a curve).
Where the thick marking pinches a component, the marked voxels are refined
locally (:func:`build_joint_space`), conservatively at every level.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy import ndimage

from kinematics import (MAX_SOLUTIONS, Manipulator, forward_kinematics, solution_counts, straight_joint_paths,
                        track_assembly_mode, wrap_angle)
# Re-exported under the name it had when it was this module's own.
from kinematics import platform_point_variation as leg_variation
from kinematics.kernels import in_row_chunks

from . import _kernels as octree_kernels
from .joins import joined_components
from .labels import drop_specks, label_components, row_mode
from .octree import LinearOctree
from .sampling import points_in_leaves, sample_per_group

__all__ = ["JointSpace", "CrossingRays", "PINCH_LEVELS", "leg_variation", "mark_boxes", "build_joint_space",
           "certified_free",
           "crossing_rays", "length_groups", "touched_voxels", "voxel_edge"]

# Gluing rays march up to this many voxels across the marked image; one ray is kept for each ordered pair of
# components in each bin, and at least _MIN_RAYS_PER_PAIR of each pair
# (crossing_rays).  The bins are the grid of level _BIN_LEVEL over the
# joint box, one level finer for each level a marked leaf is refined below
# the octree's depth.
_MARCH_VOXELS = 48
# FK samples that give each component its solution count (the build's and a new marking's alike).
SAMPLES_PER_COMPONENT = 48
_BIN_LEVEL = 4
_MIN_RAYS_PER_PAIR = 24
# Joint paths advance a quarter voxel per continuation step.
STEPS_PER_VOXEL = 4
# A workspace component below this share of the labelled volume is below the
# octree's resolution and is left unlabelled.
SPECK_SHARE = 1e-3
# The same for the joint space, once the pinches are refined (the seed example
# has a true 4-solution region of share 7e-4 at depth 7).
JOINT_SPECK_SHARE = 1e-4
# Levels of local refinement of the joint octree, below its base depth, where
# the marked image pinches a component; and the window, in base voxels, in
# which two components of one FK count are taken as pinched apart.
PINCH_LEVELS = 2
# Where the marking is thin, the components above this share of the joint box
# whose pairs are not refined (:func:`_pinched_voxels`).
FRAGMENT_SHARE = 0.005
CERTIFIED_PINCH_LEVELS = 2
# Where the marking is certified, a component is a true one (or a piece of
# one): only those below this share of the joint box are dropped.
CERTIFIED_SPECK_SHARE = 1e-5
_PINCH_WINDOW = 7
# Joint vectors that share the marked set's volume among the components (a
# standard error of at most half a percent of the marked volume per component).
IMAGE_SAMPLES = 20000
# A workspace cell whose image box is wider than this many voxels of a pinch level is split to mark it (at 4,
# the crank-limited 3-RRR's poses in no domain went from 0.3 to 1.2 %).
IMAGE_WIDTH = 2.0
# Marked voxels this near a sampled joint vector near no component of its count are refined.
_HIDDEN_RADIUS = 1
# How far, in voxels, the build looks for the component of a joint vector on the marked image (its share of the
# marked volume, and the hidden components: one near no component of its count within this reach is refined).
_NEAR_VOXELS = 4
# Without certified counts, an FK count the marking swallows whole (the parallel rails' 4-solution component at
# depth 7): more than this share of its marked joint vectors lie near no component of their count.
SWALLOWED_SHARE = 0.5
_DIRECTIONS = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)
                        if (i, j, k) != (0, 0, 0)], dtype=float)


def _voxel_range(geometry, depth, lower, upper):
    """First and last voxel of boxes (k, 3) in the grid at ``depth``, clipped to it, and whether each meets it."""
    low, high = geometry.joint_box()
    return octree_kernels.voxel_ranges(np.ascontiguousarray(lower, dtype=float),
                                       np.ascontiguousarray(upper, dtype=float), low, (high - low) / 2**depth,
                                       2**depth - 1)


def _own_pieces(geometry, lower, upper):
    """Whether joint boxes (k, 3) are their own pieces (:func:`_piece_ranges`): no axis is an angle and no
    bound is NaN (a cell out of a leg's reach has no image, and the pieces drop it)."""
    return not np.isfinite(geometry.joint_periods).any() and np.isfinite(lower).all() and np.isfinite(upper).all()


def _piece_ranges(geometry, depth, lower, upper):
    """The voxel ranges (:func:`_voxel_range`) of joint boxes cut at the seam of each angle's axis into pieces
    within one period.

    A box a crank's bounds take beyond the period continues on the other
    side of the seam; one as wide as the period covers it; a box with a NaN
    bound (a cell partly out of a leg's reach) has none.  A crank with
    limits has its seam a period above its lower limit: the bounds of a
    cell that straddles that limit start just below the seam (the inverse
    kinematics puts its angles in ``[low, low + 2 pi)``), and their part
    above it is the part within the limits.

    Returns
    -------
    first, last : array of int, shape (k, 3)
    hit : array of bool, shape (k,)
    owner : array of int, shape (k,), or None
        The box each piece comes from; None where no axis is an angle and
        every bound is finite (the boxes are their own pieces).
    """
    if _own_pieces(geometry, lower, upper):
        return (*_voxel_range(geometry, depth, lower, upper), None)
    low, high = geometry.joint_box()
    # Compiled, and without the pieces' bounds: numpy's masks and copies over every axis took a fifth of the
    # 3-RRR's joint space build, and the pieces' bounds over a second pass a tenth of the rest.
    return octree_kernels.periodic_voxel_ranges(np.ascontiguousarray(lower, dtype=float),
                                                np.ascontiguousarray(upper, dtype=float), np.asarray(low, dtype=float),
                                                np.ascontiguousarray(geometry.joint_periods, dtype=float),
                                                (high - low) / 2**depth, 2**depth - 1)


def _per_box(touching, owner, n):
    """Whether each of ``n`` boxes has a piece (:func:`_piece_ranges`) that touches."""
    if owner is None:
        return touching
    out = np.zeros(n, bool)
    np.logical_or.at(out, owner, touching)
    return out


def mark_boxes(geometry: Manipulator, depth, lower, upper):
    """Voxels of the joint grid touched by a set of boxes.

    Parameters
    ----------
    geometry : Manipulator
    depth : int
        The grid has ``2**depth`` voxels along each leg.
    lower, upper : array, shape (m, 3)
        Boxes in joint space.

    Returns
    -------
    marked : array of bool, shape (2**depth,) * 3
    """
    return _marked_and_meeting(geometry, depth, lower, upper)[0]


def _marked_and_meeting(geometry, depth, lower, upper):
    """:func:`mark_boxes`, and whether each box (m,) meets the grid: the boxes that touch a marked voxel."""
    first, last, hit, owner = _piece_ranges(geometry, depth, lower, upper)
    return octree_kernels.covered_voxels(first, last, hit, 2**depth), _per_box(hit, owner, len(lower))


@dataclass
class JointSpace:
    """The labelled joint-space octree.

    Attributes
    ----------
    tree : LinearOctree
        Over the box of joint limits, periodic where the joints wrap.
    component : array of int, shape (m,)
        Basic component of each leaf, -1 on the singular image (boundary leaves).
    solutions : array of int, shape (c,)
        Number of FK solutions on each component.
    agreement : array, shape (c,)
        Share of the sampled joint vectors of the component whose FK count
        is ``solutions``.
    image_volume : array, shape (c,)
        The volume of the marked set that each component takes: a uniform
        sample of the marked leaves, each joint vector given to the nearest
        component of its FK count (:meth:`component_near`).
    on_image : array of bool, shape (m,), or None
        Whether each leaf is on the marked image; known only to the build
        (:meth:`holds_image_of`), not stored.
    image_faces : tuple of arrays, shapes (f, 2) and (f,), or None
        The face-adjacent leaf pairs with one leaf unlabelled (component
        -1) and the other labelled, and the axis of each shared face; known
        only to the build (:func:`crossing_rays`), not stored.
    free : array of bool, shape (2**depth,) * 3, or None
        The voxels of the base grid that the image of the cells touched but
        whose FK count is certified (:func:`certified_free`), None for a
        family without certified counts; known only to the build, not stored.
    certified : array of bool, shape (m,), or None
        The leaves below the base depth whose count is certified; known only
        to the build, not stored.
    speck_share : float, or None
        The share of the joint box below which the build dropped a
        component; known only to the build, not stored.
    """

    geometry: Manipulator
    depth: int
    tree: LinearOctree
    component: np.ndarray
    solutions: np.ndarray
    agreement: np.ndarray
    image_volume: np.ndarray
    on_image: np.ndarray | None = None
    image_faces: tuple[np.ndarray, np.ndarray] | None = None
    free: np.ndarray | None = None
    certified: np.ndarray | None = None
    speck_share: float | None = None

    @property
    def n_components(self):
        return len(self.solutions)

    def unmarked_volumes(self):
        """Volume of the unmarked leaves of each basic component, shape (c,): a lower bound of its volume."""
        return np.bincount(np.maximum(self.component, 0), weights=self.tree.volumes() * (self.component >= 0),
                           minlength=self.n_components)

    def component_volumes(self):
        """Volume of each basic component, shape (c,): its unmarked leaves and its share of the marked set."""
        return self.unmarked_volumes() + self.image_volume

    def component_of(self, joints):
        """Basic component of each joint vector, -1 on the image or outside."""
        leaf = self.tree.locate(joints)
        return np.where(leaf >= 0, self.component[np.maximum(leaf, 0)], -1)

    def component_near(self, joints, counts, reach=_NEAR_VOXELS):
        """Basic component of each joint vector, on the marked image the nearest one of its FK count.

        The marked image is thicker than the true one, so a joint vector on
        it usually lies inside a component that the marking covers there.
        Probes at 1 to ``reach`` voxels in the 26 grid directions find
        the nearest components; the most frequent one with the joint
        vector's own FK count is taken.

        Parameters
        ----------
        joints : array, shape (k, 3)
        counts : array of int, shape (k,)
            FK solution count of each joint vector.
        reach : int
            The farthest probe, in voxels of the depth.

        Returns
        -------
        component : array of int, shape (k,)
            -1 where no probe finds a component of that count.
        """
        joints = np.asarray(joints, dtype=float)
        found = self.component_of(joints)
        low, high = self.geometry.joint_box()
        voxel = (high - low) / 2**self.depth
        for radius in range(1, reach + 1):
            todo = np.flatnonzero(found < 0)
            if not len(todo):
                break
            probes = joints[todo, None, :] + radius * voxel * _DIRECTIONS[None]
            probed = self.component_of(probes.reshape(-1, 3)).reshape(len(todo), len(_DIRECTIONS))
            match = (probed >= 0) & (self.solutions[np.maximum(probed, 0)] == np.asarray(counts)[todo, None])
            found[todo] = row_mode(np.where(match, probed, -1))
        return found

    def holds_image_of(self, centres, half_sizes, refine_singular):
        """Whether marking the image of more workspace cells would leave this joint space as it is: no leaf of
        :meth:`image_touches`."""
        return not self.image_touches(centres, half_sizes, refine_singular).any()

    def image_touches(self, centres, half_sizes, refine_singular):
        """The leaves, neither marked nor certified, that the image of more workspace cells touches.

        Each test is the one :func:`build_joint_space` makes: the cells'
        rigorous image boxes on the base grid, and where they reach a voxel
        refined below it, the boxes at each pinch level
        (:func:`_finer_image`) on the sub-voxels the finer image cleared.

        Parameters
        ----------
        centres, half_sizes : array, shape (k, 3)
            Workspace cells that may hold singular poses.
        refine_singular : callable(centres, half_sizes) -> (centres, half_sizes)
            As for :func:`build_joint_space`.

        Returns
        -------
        touched : array of bool, shape (m,)
        """
        if self.on_image is None:
            raise ValueError("the marked image is known only while the joint space is built")
        geometry, tree, depth = self.geometry, self.tree, self.depth
        lower, upper = geometry.singular_image_bounds(centres, half_sizes)
        touched = mark_boxes(geometry, depth, lower, upper)
        free = self.free if self.free is not None else np.zeros(touched.shape, bool)
        at_base = tree.levels == depth
        marked = np.zeros(touched.shape, bool)
        marked[tuple(tree.coords[self.on_image & at_base].T)] = True
        below = tree.levels > depth
        refined = np.zeros(touched.shape, bool)
        refined[tuple((tree.coords[below] >> (tree.levels[below] - depth)[:, None].astype(np.int64)).T)] = True
        hit = np.zeros(tree.n_leaves, bool)
        # A voxel of the base grid lies in a leaf of its level or in a coarser one (the tree merges unmarked voxels).
        low, high = geometry.joint_box()
        unmarked = np.argwhere(touched & ~marked & ~refined & ~free)
        leaves = tree.locate(low + (unmarked + 0.5) * ((high - low) / 2**depth))
        hit[leaves[leaves >= 0]] = True
        relevant = _boxes_touching(geometry, depth, touched & refined, lower, upper)
        cells = (centres[relevant], half_sizes[relevant], lower[relevant], upper[relevant])
        certified = self.certified if self.certified is not None else np.zeros(tree.n_leaves, bool)
        for level in range(depth + 1, depth + PINCH_LEVELS + 1):
            if not len(cells[0]):
                break
            cells = _finer_image(geometry, level, refine_singular, *cells)
            cleared = np.flatnonzero(~self.on_image & ~certified & (tree.levels == level))
            keys = _level_keys(tree.coords[cleared], level)
            hit[cleared] = touched_voxels(geometry, level, cells[2], cells[3], keys)[0]
        return hit & ~self.on_image

    def marked_also(self, leaves, rng, samples_per_component=SAMPLES_PER_COMPONENT):
        """This joint space with some more leaves marked (bool (m,)), its components labelled again.

        For a few leaves that the image of new workspace cells touches
        (:meth:`image_touches`): rebuilding the whole joint space for them
        took the 3-RRR example's depth-6 build 13 s for one sub-voxel.  The
        marking stays conservative; a new pinch the leaves make is not
        refined, and a component they cut is joined again where joint paths
        keep its FK count (:func:`octree_store.joins.joined_components`).
        """
        return _labelled_space(self.geometry, self.depth, self.tree, self.on_image | leaves, self.certified,
                               self.free, self.speck_share, rng, samples_per_component)

    def to_arrays(self):
        arrays = {f"tree_{k}": v for k, v in self.tree.to_arrays().items()}
        arrays.update(component=self.component, solutions=self.solutions, agreement=self.agreement,
                      image_volume=self.image_volume)
        return arrays

    @classmethod
    def from_arrays(cls, geometry, depth, arrays):
        tree = LinearOctree.from_arrays({k[5:]: v for k, v in arrays.items() if k.startswith("tree_")})
        return cls(geometry, depth, tree, arrays["component"], arrays["solutions"], arrays["agreement"],
                   arrays["image_volume"])


def _tree_from_marked(geometry, marked, depth, max_depth):
    """Coarsest octree whose unmarked leaves contain no marked voxel, leaves allowed down to ``max_depth``."""
    pyramid = [marked]
    for _ in range(depth):
        m = pyramid[-1]
        n = m.shape[0] // 2
        pyramid.append(m.reshape(n, 2, n, 2, n, 2).any(axis=(1, 3, 5)))
    pyramid.reverse()  # pyramid[level]
    levels, coords, boundary = [], [], []
    for level in range(depth + 1):
        here = pyramid[level]
        if level == 0:
            open_cells = ~here
        else:
            parent = pyramid[level - 1]
            parent_marked = np.repeat(np.repeat(np.repeat(parent, 2, 0), 2, 1), 2, 2)
            open_cells = parent_marked & ~here
        index = np.argwhere(open_cells)
        levels.append(np.full(len(index), level))
        coords.append(index)
        boundary.append(np.zeros(len(index), bool))
    index = np.argwhere(marked)
    levels.append(np.full(len(index), depth))
    coords.append(index)
    boundary.append(np.ones(len(index), bool))
    low, high = geometry.joint_box()
    tree = LinearOctree(low, high, np.concatenate(levels), np.concatenate(coords), periodic=geometry.joint_periodic,
                        max_depth=max_depth)
    # The tree sorts its leaves by key; recover the boundary flag by location.
    spacing = (high - low) / 2**depth
    flag = np.zeros(tree.n_leaves, bool)
    flag[tree.locate(low + (index + 0.5) * spacing)] = True
    return tree, flag


# Coarsest level, below the base depth, at which the certified counts are tried on the marked voxels' ancestors.
_CERTIFY_LEVELS = 2


def certified_free(geometry: Manipulator, depth, marked):
    """The marked voxels whose box (or an ancestor's) has a certified FK count: free of the singular image.

    The marked voxels' ancestors ``_CERTIFY_LEVELS`` levels up are tried
    first (:meth:`kinematics.Manipulator.box_solution_counts`); the
    children of those not certified that hold marked voxels are tried one
    level down, and so on to the voxels themselves.  A certified box holds
    no joint vector of a singular pose, so its voxels are cleared.

    Parameters
    ----------
    geometry : Manipulator
    depth : int
    marked : array of bool, shape (2**depth,) * 3

    Returns
    -------
    free : array of bool, shape (2**depth,) * 3, or None
        The cleared voxels; None when the family certifies no counts.
    """
    low, high = geometry.joint_box()
    if geometry.box_solution_counts(low[None], high[None]) is None:
        return None
    pyramid = [marked]
    for _ in range(min(_CERTIFY_LEVELS, depth)):
        m = pyramid[-1]
        n = m.shape[0] // 2
        pyramid.append(m.reshape(n, 2, n, 2, n, 2).any(axis=(1, 3, 5)))
    pyramid.reverse()
    top = depth - len(pyramid) + 1
    pending = np.argwhere(pyramid[0])
    free = np.zeros(marked.shape, bool)
    offsets = np.array([(i, j, k) for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    for step in range(len(pyramid)):
        level = top + step
        size = (high - low) / 2**level
        lower = low + pending * size
        certified = _certified_boxes(geometry, lower, lower + size)
        scale = 2 ** (depth - level)
        coarse = np.zeros((2**level,) * 3, bool)
        coarse[tuple(pending[certified].T)] = True
        free |= coarse.repeat(scale, 0).repeat(scale, 1).repeat(scale, 2)
        if step + 1 < len(pyramid):
            children = (2 * pending[~certified][:, None, :] + offsets[None]).reshape(-1, 3)
            pending = children[pyramid[step + 1][tuple(children.T)]]
    return free & marked


def build_joint_space(geometry: Manipulator, depth, singular_centres, singular_half_sizes, refine_singular, *,
                      rng, samples_per_component=SAMPLES_PER_COMPONENT):
    """Mark the singular image, refine it where it pinches a component, label the basic components.

    The rigorous joint bounds of every singular workspace cell's singular poses
    (:meth:`kinematics.Manipulator.singular_image_bounds`) mark voxels of the grid of ``2**depth``
    voxels per leg.  The marking is thicker than the true image, so where
    two folds come close (near a cusp, where folds cross) it can cut one
    region into pieces.  There, marked voxels within ``_PINCH_WINDOW``
    voxels of two components of one FK count, the marked voxels are split
    ``PINCH_LEVELS`` times, the workspace cells whose image touches them
    are split alongside (so the bound shrinks with the voxels), and only
    the sub-voxels the finer image touches stay marked.  Pieces of one
    region then join through the cleared sub-voxels by face adjacency, and
    regions that only meet along the image stay apart: the marking remains
    conservative at every level.  Pieces of one component that the marking
    cut apart beyond the pinches' reach are joined last, where joint paths
    between them keep their FK count (:func:`octree_store.joins.joined_components`).

    Parameters
    ----------
    geometry : Manipulator
    depth : int
        Base depth of the joint octree; the pinches go ``PINCH_LEVELS`` deeper.
    singular_centres, singular_half_sizes : array, shape (m, 3)
        Workspace cells that may hold singular poses.
    refine_singular : callable(centres, half_sizes) -> (centres, half_sizes)
        The children of workspace cells that may still hold singular poses.
    rng : numpy.random.Generator
    samples_per_component : int
        FK samples that give each component its solution count.

    Returns
    -------
    JointSpace
    """
    lower, upper = geometry.singular_image_bounds(singular_centres, singular_half_sizes)
    marked, meeting = _marked_and_meeting(geometry, depth, lower, upper)
    free = certified_free(geometry, depth, marked)
    if free is not None:
        marked &= ~free
    tree, boundary = _tree_from_marked(geometry, marked, depth, depth + PINCH_LEVELS)
    pairs, axis, _ = tree.face_adjacency()
    component = label_components(tree.n_leaves, pairs, mask=~boundary)
    solutions, _ = _count_solutions(geometry, tree, component, rng, samples_per_component)
    # Thin (certified) marking: only the pieces below FRAGMENT_SHARE of the box call for a refinement.
    large = None if free is None else np.bincount(np.maximum(component, 0), weights=tree.volumes() * (component >= 0),
                                                  minlength=len(solutions)) >= FRAGMENT_SHARE * tree.volumes().sum()
    volumes = tree.volumes()
    reachable = float(volumes[(component >= 0) & (solutions[np.maximum(component, 0)] > 0)].sum())
    # Without certified counts, a band of more volume than the reachable components it bounds (the 3-RRR
    # example's crank torus, whose 3-solution slivers are 0.06 of its 248) swallows thin components: every
    # marked voxel is then refined one level, and those still hidden after it (:func:`_hidden_leaves`) two.
    thin_out = free is None and float(volumes[boundary].sum()) > reachable
    if thin_out:
        pinched = marked.copy()
    else:
        pinched = _pinched_voxels(_voxel_components(tree, component, depth), solutions, marked, large)
    # With certified counts the hidden voxels are refined CERTIFIED_PINCH_LEVELS deep, the other pinches one
    # level; without them every pinch goes PINCH_LEVELS deep, and only a count the thick band swallows whole is
    # hidden (refining around every far joint vector of the band took the parallel rails' build from 7.5 to 29 s).
    hidden = np.zeros(tree.n_leaves, bool)
    if not thin_out:
        first = JointSpace(geometry, depth, tree, component, solutions, np.ones(len(solutions)),
                           np.zeros(len(solutions)))
        hidden_voxels = _hidden_voxels(first, marked, rng, 0.0 if free is not None else SWALLOWED_SHARE)
        pinched |= hidden_voxels
        hidden = _voxels_of(tree, depth, hidden_voxels)
    certified = np.zeros(tree.n_leaves, bool)
    if pinched.any():
        # A band split everywhere is every voxel a box touches: each box that meets the grid touches it.
        relevant = meeting if thin_out else _boxes_touching(geometry, depth, pinched, lower, upper)
        cells = (singular_centres[relevant], singular_half_sizes[relevant], lower[relevant], upper[relevant])
        split = boundary & _voxels_of(tree, depth, pinched)
        last_level = depth + (PINCH_LEVELS if free is None else CERTIFIED_PINCH_LEVELS)
        for level in range(depth + 1, last_level + 1):
            cells = _finer_image(geometry, level, refine_singular, *cells)
            tree, parent = tree.refine(split)
            fresh = np.flatnonzero(split[parent])
            boundary, certified, hidden = boundary[parent], certified[parent], hidden[parent]
            # Only the boxes that touch a sub-voxel still marked can matter one level down.
            boxes = _LevelBoxes.of(geometry, level, cells[2], cells[3])
            boundary[fresh], keep = boxes.touch(_level_keys(tree.coords[fresh], level))
            if free is not None:
                # A sub-voxel the image of the cells touches is still free where its count is certified.
                touched = fresh[boundary[fresh]]
                certified[touched] = _certified_leaves(geometry, tree, touched)
                boundary[touched] = ~certified[touched]
            if level == last_level:
                break
            if thin_out and level == depth + 1:
                # Most components the band hid come out of it split once; only where one is still hidden
                # does the split go on (the 3-RRR example: far fewer cells than the base voxels' sample asks for).
                hidden = _hidden_leaves(geometry, tree, boundary, depth, level, rng, samples_per_component)
            split = np.zeros(tree.n_leaves, bool)
            split[fresh] = boundary[fresh] & (hidden[fresh] | (free is None and not thin_out))
            if thin_out or free is not None:
                # Only the hidden voxels go on (the band was split everywhere, or the certified pinches end
                # here): only the boxes that touch one can touch its sub-voxels (a box's children lie in
                # it), and the others need no split.
                keep &= boxes.touch(_level_keys(tree.coords[split], level))[1]
            cells = tuple(array[keep] for array in cells)
        pairs, axis, _ = tree.face_adjacency()
    # A band split everywhere measures every component one level finer: a speck is an eighth as large.
    speck_share = (JOINT_SPECK_SHARE / 8 if thin_out else JOINT_SPECK_SHARE) if free is None else CERTIFIED_SPECK_SHARE
    return _labelled_space(geometry, depth, tree, boundary, certified, free, speck_share, rng, samples_per_component,
                           (pairs, axis))


def _labelled_space(geometry, depth, tree, boundary, certified, free, speck_share, rng, samples_per_component,
                    adjacency=None):
    """The joint space of a tree and its marked leaves (bool (m,)): components without specks, their FK counts,
    the pieces the marking cut joined again, their share of the marked set.

    ``adjacency`` is the tree's ``(pairs, axis)`` when known.
    """
    pairs, axis = adjacency if adjacency is not None else tree.face_adjacency()[:2]
    component = drop_specks(label_components(tree.n_leaves, pairs, mask=~boundary), tree.volumes(), speck_share)
    if free is not None:
        component = _drop_fragments(tree, component, depth,
                                    _count_solutions(geometry, tree, component, rng, samples_per_component)[0])
    solutions, agreement = _count_solutions(geometry, tree, component, rng, samples_per_component)
    # The joins leave the marked image as it is, so its faces are found once.
    image_faces = _image_faces(component, pairs, axis)
    component, renumbered = joined_components(geometry, tree, component, solutions, image_faces[0], depth)
    if renumbered.max(initial=-1) + 1 < len(solutions):
        solutions, agreement = _joined_counts(renumbered, solutions, agreement)
    space = JointSpace(geometry, depth, tree, component, solutions, agreement, np.zeros(len(solutions)),
                       on_image=boundary, image_faces=image_faces, free=free,
                       certified=certified, speck_share=speck_share)
    space.image_volume = _image_volumes(space, rng)
    return space


def _joined_counts(renumbered, solutions, agreement):
    """The FK count and the agreement of each joined component (the pieces' counts are one, the least agreement).

    ``renumbered`` (c,) gives the new number of each old component.
    """
    joined = int(renumbered.max()) + 1
    joined_solutions = np.zeros(joined, dtype=solutions.dtype)
    joined_solutions[renumbered] = solutions
    joined_agreement = np.ones(joined)
    np.minimum.at(joined_agreement, renumbered, agreement)
    return joined_solutions, joined_agreement


def _drop_fragments(tree, component, depth, solutions):
    """Components below ``JOINT_SPECK_SHARE`` with a larger one of their FK count within ``_PINCH_WINDOW // 2``
    voxels: pieces of it that the marking cut off, taken into the marked set (component -1).

    A small component with no larger one of its count nearby is a component
    of its own (a sliver between close folds) and stays.
    """
    volumes = np.bincount(np.maximum(component, 0), weights=tree.volumes() * (component >= 0),
                          minlength=len(solutions))
    small = np.flatnonzero(volumes < JOINT_SPECK_SHARE * tree.volumes().sum())
    if not len(small):
        return component
    grid = _voxel_components(tree, component, depth)
    radius = _PINCH_WINDOW // 2
    dropped = np.zeros(len(solutions), bool)
    for piece in small:
        cells = np.argwhere(grid == piece)
        if not len(cells):
            continue
        first, last = np.maximum(cells.min(axis=0) - radius, 0), cells.max(axis=0) + radius + 1
        window = grid[tuple(slice(a, b) for a, b in zip(first, last))]
        near = ndimage.binary_dilation(window == piece, np.ones((3, 3, 3), bool), iterations=radius)
        others = np.unique(window[near & (window >= 0) & (window != piece)])
        dropped[piece] = np.any((solutions[others] == solutions[piece]) & (volumes[others] > volumes[piece]))
    renumbered = np.cumsum(~dropped) - 1
    return np.where((component >= 0) & ~dropped[np.maximum(component, 0)], renumbered[np.maximum(component, 0)], -1)


def _image_sample(space, rng, samples=IMAGE_SAMPLES):
    """A uniform sample of the marked set (component -1) and the nearest component of each point's FK count.

    Returns
    -------
    points : array, shape (samples, 3), or (0, 3) without a marked set
    counts : array of int, shape (samples,)
        The FK count of each point.
    near : array of int, shape (samples,)
        :meth:`JointSpace.component_near`, -1 where no component of the count is near.
    total : float
        The marked volume.
    """
    volumes = space.tree.volumes()
    marked = np.flatnonzero(space.component < 0)
    total = float(volumes[marked].sum())
    if not len(marked) or total <= 0.0:
        return np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros(0, np.int64), 0.0
    chosen = marked[rng.choice(len(marked), samples, p=volumes[marked] / total)]
    points = points_in_leaves(space.tree, chosen, rng)
    counts = solution_counts(space.geometry, points)
    return points, counts, space.component_near(points, counts), total


def _image_volumes(space, rng):
    """The volume of the marked set each component takes, shape (c,).

    Each point of :func:`_image_sample` carries an equal share of the
    marked volume to the nearest component of its FK count; the few near
    no component of their count are left out.
    """
    points, _, near, total = _image_sample(space, rng)
    counted = np.bincount(near[near >= 0], minlength=space.n_components)
    return counted * (total / max(len(points), 1))


def _hidden_voxels(space, marked, rng, swallowed_share=0.0):
    """Marked voxels within ``_HIDDEN_RADIUS`` of a sampled joint vector near no component of its FK count.

    Such a joint vector lies in a component the marking hides (a sliver
    between close folds, thinner than the marked set); refining there
    (:func:`build_joint_space`) brings it out.

    Parameters
    ----------
    space : JointSpace
    marked : array of bool, shape (2**depth,) * 3
    rng : numpy.random.Generator
    swallowed_share : float
        Only the joint vectors of an FK count of which more than this share
        of the sample lies near no component are taken: where the marking is
        thick, many lie far from a component of their count that is there.

    Returns
    -------
    hidden : array of bool, shape (2**depth,) * 3
    """
    points, counts, near, _ = _image_sample(space, rng)
    far = near < 0
    if swallowed_share > 0.0 and len(points):
        share_far = np.bincount(counts[far], minlength=counts.max() + 1) / np.maximum(np.bincount(counts), 1)
        far &= share_far[counts] > swallowed_share
    low, high = space.geometry.joint_box()
    n = 2**space.depth
    voxel = np.clip(np.floor((points[far] - low) / (high - low) * n).astype(np.int64), 0, n - 1)
    seen = np.zeros(marked.shape, bool)
    seen[tuple(voxel.T)] = True
    return ndimage.binary_dilation(seen, np.ones((3, 3, 3), bool), iterations=_HIDDEN_RADIUS) & marked


def _hidden_leaves(geometry, tree, boundary, depth, level, rng, samples_per_component):
    """The marked leaves at ``level`` within ``_HIDDEN_RADIUS`` voxels of the base ``depth`` of a sampled joint
    vector near no component of its FK count (:func:`_hidden_voxels` on a tree refined below its base depth).

    Parameters
    ----------
    geometry : Manipulator
    tree : LinearOctree
    boundary : array of bool, shape (m,)
        The marked leaves.
    depth, level : int
    rng : numpy.random.Generator
    samples_per_component : int

    Returns
    -------
    hidden : array of bool, shape (m,)
    """
    component = label_components(tree.n_leaves, tree.face_adjacency()[0], mask=~boundary)
    solutions, _ = _count_solutions(geometry, tree, component, rng, samples_per_component)
    space = JointSpace(geometry, level, tree, component, solutions, np.ones(len(solutions)), np.zeros(len(solutions)))
    points, _, near, _ = _image_sample(space, rng)
    low, high = geometry.joint_box()
    # Probes a voxel of the level apart reach the voxels around each point's own, as far as the dilation on the
    # base grid reaches (a component the first split still hides is as wide as the one it hid).
    reach = _HIDDEN_RADIUS * 2 ** (level - depth)
    steps = np.arange(-reach, reach + 1, dtype=float)
    offsets = np.stack(np.meshgrid(steps, steps, steps, indexing="ij"), axis=-1).reshape(-1, 3)
    probes = points[near < 0, None, :] + offsets[None] * ((high - low) / 2**level)
    leaves = tree.locate(probes.reshape(-1, 3))
    hidden = np.zeros(tree.n_leaves, bool)
    hidden[leaves[leaves >= 0]] = True
    return hidden & boundary & (tree.levels == level)


def _certified_leaves(geometry, tree, leaves):
    """Whether the FK count over each of some leaves (int (k,)) is certified (their boxes are free of the image)."""
    centres, half = tree.centers(leaves), tree.half_sizes(leaves)
    return _certified_boxes(geometry, centres - half, centres + half)


def _certified_boxes(geometry, lower, upper):
    """Whether the FK count over each joint box (m, 3) is certified; the family certifies counts."""
    counts = geometry.box_solution_counts(lower, upper)
    if counts is None:
        raise ValueError(f"{geometry.family} certifies no FK counts over joint boxes")
    return counts >= 0


def _image_faces(component, pairs, axis):
    """The pairs, and their face axes, that cross from a labelled leaf to an unlabelled one."""
    unlabelled = component < 0
    across = unlabelled[pairs[:, 0]] != unlabelled[pairs[:, 1]]
    return pairs[across], axis[across]


def _pinched_voxels(voxel_component, solutions, marked, large=None):
    """Marked voxels within ``_PINCH_WINDOW`` of two components of one FK count (one of them not ``large``).

    Across a generic fold the FK count changes by two, so two components of
    one count seen close together across the marked image are either one
    region pinched apart by the thick marking, or two regions meeting where
    folds cross or come close.  Refining there tells which.  Where the
    marking is thin (certified counts), two large components seen close
    together are folds crossing along a curve, all along it: those are
    left alone, and only a smaller piece beside a component of its count,
    a candidate fragment, is refined.

    Parameters
    ----------
    voxel_component : array of int, shape (n, n, n)
        Component of each voxel, -1 on the marked image.
    solutions : array of int, shape (c,)
    marked : array of bool, shape (n, n, n)
    large : array of bool, shape (c,), optional
        The components whose pairs are not refined: they take one label.

    Returns
    -------
    pinched : array of bool, shape (n, n, n)
    """
    # Small integer types: at depth 8 the grid has 16.8 million voxels, and two counts are filtered at once.
    count = np.where(voxel_component >= 0, solutions[np.maximum(voxel_component, 0)], -1).astype(np.int8)
    component = voxel_component.astype(np.int32)
    if large is not None and large.any():
        # Every large component of a count becomes the first large one of that count.
        merged = np.arange(len(solutions), dtype=np.int32)
        for k in np.unique(solutions[large]):
            of_count = np.flatnonzero(large & (solutions == k))
            merged[of_count] = of_count[0]
        component = np.where(component >= 0, merged[np.maximum(component, 0)], np.int32(-1))
    values, components_of_count = np.unique(solutions, return_counts=True)
    # A count held by one component alone cannot show two components.
    shared = values[components_of_count >= 2]

    def near(start, stop):
        of_count = (np.where(count == k, component, np.int32(-1)) for k in shared[start:stop])
        return np.stack([octree_kernels.two_labels_near(labels, _PINCH_WINDOW // 2) for labels in of_count]
                        or [np.zeros(marked.shape, bool)])
    # One count per chunk: the counts' filters run on both cores.
    pinched = in_row_chunks(near, len(shared), 1).any(axis=0) if len(shared) else np.zeros(marked.shape, bool)
    return pinched & marked


def _boxes_touching(geometry, depth, voxels, lower, upper):
    """Whether each joint box touches one of the given voxels of the grid at ``depth``.

    A summed-volume table answers each box in constant time.

    Parameters
    ----------
    geometry : Manipulator
    depth : int
    voxels : array of bool, shape (2**depth,) * 3
    lower, upper : array, shape (m, 3)

    Returns
    -------
    touches : array of bool, shape (m,)
    """
    n = 2**depth
    # int32 holds the 8**depth voxels of every allowed depth; summed in place, the
    # table has no temporaries (three of 130 MB each at depth 8 in int64).
    table = np.zeros((n + 1,) * 3, dtype=np.int32)
    summed = table[1:, 1:, 1:]
    summed[...] = voxels
    for axis in (2, 1, 0):
        np.cumsum(summed, axis=axis, out=summed)
    boxes = len(lower)
    first, last, hit, owner = _piece_ranges(geometry, depth, lower, upper)
    last = last + 1
    total = np.zeros(len(first), dtype=np.int64)
    for corner in range(8):
        bits = [(corner >> axis) & 1 for axis in range(3)]
        index = tuple(np.where(bit, last[:, axis], first[:, axis]) for axis, bit in enumerate(bits))
        total += (-1) ** (3 - sum(bits)) * table[index]
    return _per_box(hit & (total > 0), owner, boxes)


def _finer_image(geometry, level, refine_singular, centres, half_sizes, lower, upper):
    """The workspace cells and image boxes that mark the grid at ``level``: the cells whose box is wider
    than ``IMAGE_WIDTH`` voxels of it split (their children that may still hold singular poses), the others
    as they are.

    A box narrower than a voxel or two marks about what its children would: splitting every cell at every
    level quadrupled the cells (the 3-RRR example's 2.1 million became 8.6 million at its first pinch level,
    whose boxes were a fifth to a half of a voxel wide along each axis, medians) for a marked set a thirteenth
    thinner (1.63 % of the joint box at ``IMAGE_WIDTH`` 2, 1.51 % splitting every cell).

    Parameters
    ----------
    geometry : Manipulator
    level : int
    refine_singular : callable(centres, half_sizes) -> (centres, half_sizes)
    centres, half_sizes, lower, upper : array, shape (m, 3)
        The cells and their image boxes (:meth:`kinematics.Manipulator.singular_image_bounds`).

    Returns
    -------
    centres, half_sizes, lower, upper : array, shape (k, 3)
    """
    low, high = geometry.joint_box()
    width = ((upper - lower) / ((high - low) / 2**level)).max(axis=1)
    # A NaN bound marks nothing (a cell partly out of a leg's reach): its children may reach.
    wide = ~(width <= IMAGE_WIDTH)
    children, children_half = refine_singular(centres[wide], half_sizes[wide])
    children_lower, children_upper = geometry.singular_image_bounds(children, children_half)
    narrow = ~wide
    return (np.concatenate([centres[narrow], children]), np.concatenate([half_sizes[narrow], children_half]),
            np.concatenate([lower[narrow], children_lower]), np.concatenate([upper[narrow], children_upper]))


def _voxels_of(tree, depth, voxels):
    """Whether each leaf at level ``depth`` is one of the given voxels; False for other leaves."""
    at_depth = tree.levels == depth
    found = np.zeros(tree.n_leaves, bool)
    found[at_depth] = voxels[tuple(tree.coords[at_depth].T)]
    return found


def _level_keys(coords, level):
    """Row-major index of voxels of the grid at ``level``, coords shape (k, 3)."""
    return np.ravel_multi_index(tuple(np.asarray(coords, dtype=np.int64).T), (2**level,) * 3)


def touched_voxels(geometry, level, lower, upper, voxels):
    """Which of some voxels of the grid at ``level`` the joint boxes touch, and which boxes touch one.

    Parameters
    ----------
    geometry : Manipulator
    level : int
    lower, upper : array, shape (b, 3)
        Joint boxes.
    voxels : array of int, shape (v,)
        Row-major voxel indices (:func:`_level_keys`).

    Returns
    -------
    touched : array of bool, shape (v,)
        The voxels some box touches.
    touching : array of bool, shape (b,)
        The boxes that touch one of the voxels.
    """
    return _LevelBoxes.of(geometry, level, lower, upper).touch(voxels)


class _LevelBoxes(NamedTuple):
    """Joint boxes cut at the seams and their voxel ranges in the grid at one level, for several
    :func:`touched_voxels` questions on one set of boxes (the pinch levels ask two)."""

    level: int
    first: np.ndarray
    last: np.ndarray
    hit: np.ndarray
    owner: np.ndarray | None
    boxes: int

    @classmethod
    def of(cls, geometry, level, lower, upper):
        boxes = len(lower)
        first, last, hit, owner = _piece_ranges(geometry, level, lower, upper)
        return cls(level, first, last, hit, owner, boxes)

    def touch(self, voxels):
        """:func:`touched_voxels` of these boxes."""
        first, last, hit, level = self.first, self.last, self.hit, self.level
        order = np.argsort(voxels)
        in_order = voxels[order]

        def touch(start, stop):
            touched_sorted, touching = octree_kernels.touch_sorted(first[start:stop], last[start:stop],
                                                                   hit[start:stop], 2**level, in_order)
            return touched_sorted[np.newaxis], touching
        # Half the boxes on each core, each half marking its own copy of the voxels.
        touched_sorted, touching = in_row_chunks(touch, len(first), max(len(first) // 2, 1))
        touched = np.empty(len(voxels), bool)
        touched[order] = touched_sorted.any(axis=0)
        return touched, _per_box(touching, self.owner, self.boxes)


@dataclass(frozen=True)
class CrossingRays:
    """Short axis-aligned joint paths from a basic component across the marked image.

    Attributes
    ----------
    start, end : array, shape (k, 3)
        First and last joint vector; the end lies one voxel inside the first
        unmarked voxel met.
    start_component, end_component : array of int, shape (k,)
    constant_count : array of bool, shape (k,)
        The path crosses no fold: the FK count is the same at every voxel
        along it, and every FK solution at the start follows the path to a
        distinct solution at the end.  Sampling the count alone can miss a
        thin wedge where two folds cross; following the solutions cannot,
        since a fold met there kills one of them.
    """

    start: np.ndarray
    end: np.ndarray
    start_component: np.ndarray
    end_component: np.ndarray
    constant_count: np.ndarray


def _march(space, start, step):
    """March joint paths voxel by voxel to the first unmarked voxel, at most ``_MARCH_VOXELS``.

    Each path stops at its first unmarked voxel (:meth:`LinearOctree.march`):
    most leave the thin marked image within a voxel or two.

    Parameters
    ----------
    space : JointSpace
    start : array, shape (k, 3)
    step : array, shape (k, 3)
        One voxel along the path's axis.

    Returns
    -------
    first : array of int, shape (k,)
        Steps taken, less one, to the first unmarked voxel (at
        ``start + (first + 1) * step``); -1 where none was met.
    hit : array of int, shape (k,)
        The component there, -1 where none was met.
    """
    return space.tree.march(start, step, space.component, _MARCH_VOXELS)


def _spread_rays(geometry, bin_level, start, pair_id, across_fold, rng):
    """Rays spread along every shared boundary: one per ordered pair of components and bin, and a floor per pair.

    One ray, drawn at random, of each ordered pair in each bin puts rays
    along every patch of the boundary that two components share, in
    proportion to its area; at least ``_MIN_RAYS_PER_PAIR`` rays (or all it
    has) of each pair keep enough votes for a small component, whose whole
    boundary lies in a few bins.

    Parameters
    ----------
    geometry : Manipulator
    bin_level : array of int, shape (k,)
        Level of the grid of bins over the joint box that each ray is binned in.
    start : array, shape (k, 3)
    pair_id : array of int, shape (k,)
        The ordered pair of components of each ray, -1 for a ray not kept.
    across_fold : array of bool, shape (k,)
        The ray's components differ in FK count by two.  Only these are
        spread along the boundary: a ray between components of one count
        crosses no fold, and the floor per pair joins pieces of a sheet, as
        it did before rays were spread.
    rng : numpy.random.Generator

    Returns
    -------
    keep : array of int, shape (b,)
        Indices of the kept rays.
    """
    candidates = np.flatnonzero(pair_id >= 0)
    # A random order, then stable sorts: the first of each bin and the first of each pair are random picks.
    candidates = candidates[rng.permutation(len(candidates))]
    pair_id, start = pair_id[candidates], start[candidates]
    bin_level = np.maximum(np.asarray(bin_level, np.int64)[candidates], 0)
    low, high = geometry.joint_box()
    bins = 2**bin_level
    cell = np.clip(np.floor((start - low) / (high - low) * bins[:, None]).astype(np.int64), 0, bins[:, None] - 1)
    # Bins of every level in one key: the level, then the cell's row-major index within the finest level's span.
    levels = int(bin_level.max(initial=0)) + 1
    finest = 2 ** (levels - 1)
    key = (((pair_id * levels + bin_level) * finest + cell[:, 0]) * finest + cell[:, 1]) * finest + cell[:, 2]
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    first_in_bin = np.zeros(len(key), bool)
    first_in_bin[order] = np.concatenate(([True], sorted_key[1:] != sorted_key[:-1]))
    order = np.argsort(pair_id, kind="stable")
    sorted_pair = pair_id[order]
    rank = np.empty(len(key), np.int64)
    rank[order] = np.arange(len(order)) - np.searchsorted(sorted_pair, sorted_pair)
    keep = (first_in_bin & across_fold[candidates]) | (rank < _MIN_RAYS_PER_PAIR)
    return np.sort(candidates[keep])


def crossing_rays(space: JointSpace, rng):
    """Paths across the marked image, spread along every boundary patch it shares with two components.

    Rays start in an unmarked leaf next to a marked one, at every face
    between the two, and march along the joint axis of that face, voxel by
    voxel, to the first unmarked voxel.  A ray is kept only when both ends
    have FK solutions and their counts are equal or two apart (one fold);
    of those, one ray is kept for each ordered pair of components in each
    bin of the joint box (:func:`_spread_rays`).  A fold patch between two
    components thus draws rays in proportion to its area, down to one per
    side for a patch within one bin, however large the other patches of
    that pair: a fixed number of rays per pair, spread at random, missed
    the seed's small patch between regions 2 and 6.

    Parameters
    ----------
    space : JointSpace
    rng : numpy.random.Generator

    Returns
    -------
    CrossingRays
    """
    tree, component, solutions = space.tree, space.component, space.solutions
    # The build keeps the faces across the image; a loaded joint space finds them again.
    pairs, axis = space.image_faces or _image_faces(component, *tree.face_adjacency()[:2])
    marked = component < 0
    start_leaf = np.where(marked[pairs[:, 0]], pairs[:, 1], pairs[:, 0])
    band_leaf = np.where(marked[pairs[:, 0]], pairs[:, 0], pairs[:, 1])
    # A ray from a component without FK solutions carries none across.
    carries = solutions[component[start_leaf]] > 0
    start_leaf, band_leaf, axis = start_leaf[carries], band_leaf[carries], axis[carries]
    centres = tree.centers()
    rows = np.arange(len(axis))
    unit = np.eye(3)[axis]
    voxel = 2 * tree.half_sizes(band_leaf)[rows, axis]
    direction = np.sign(np.einsum("ki,ki->k", centres[band_leaf] - centres[start_leaf], unit))
    step = unit * (direction * voxel)[:, None]
    start = centres[band_leaf] - step
    first, end_component = _march(space, start, step)
    start_component = component[start_leaf]
    end_solutions = solutions[np.maximum(end_component, 0)]
    difference = np.abs(solutions[start_component] - end_solutions)
    # Only a path that keeps its count or crosses one fold can glue or join (domains.glue_sheets).
    ok = (end_component >= 0) & (end_solutions > 0) & ((difference == 0) | (difference == 2))
    ok[ok] &= space.component_of(start[ok] + (first[ok] + 2)[:, None] * step[ok]) == end_component[ok]
    pair_id = np.where(ok, start_component * (space.n_components + 1) + end_component, -1)
    # Bins of a fixed size in the joint box whatever the depth (fold patches do not shrink with it: the
    # rays, and the gluing's cost, stay about the same), finer where the octree is refined below the depth
    # (a pinch, a small component).
    bin_level = _BIN_LEVEL + tree.levels[band_leaf].astype(np.int64) - space.depth
    keep = _spread_rays(space.geometry, bin_level, start, pair_id, difference == 2, rng)
    start, step, first = start[keep], step[keep], first[keep]
    start_component, end_component = start_component[keep], end_component[keep]
    end = start + (first + 2)[:, None] * step
    # FK counts at every voxel of the path, the start and the end included.
    march = start[:, None, :] + np.arange(1, _MARCH_VOXELS + 1)[None, :, None] * step[:, None, :]
    inside = np.arange(_MARCH_VOXELS)[None, :] <= first[:, None]
    points = np.concatenate([start, march[inside], end])
    counts = solution_counts(space.geometry, points)
    n = len(start)
    start_count, end_count = counts[:n], counts[-n:] if n else counts[:0]
    path_count = np.full(inside.shape, -1)
    path_count[inside] = counts[n:len(counts) - n]
    constant = np.all((path_count == start_count[:, None]) | ~inside, axis=1) & (end_count == start_count)
    # Following the solutions is the costly part: only paths of constant count need it, grouped by length.
    steady = np.flatnonzero(constant)
    group, steps = length_groups(start[steady], end[steady], voxel_edge(space.geometry, space.depth))
    for index, points in enumerate(steps.tolist()):
        chosen = steady[group == index]
        paths = straight_joint_paths(start[chosen], end[chosen], points)
        constant[chosen] = _solutions_follow(space.geometry, paths)[0]
    return CrossingRays(start, end, start_component, end_component, constant)


def voxel_edge(geometry, depth):
    """Smallest edge of a joint-space voxel at ``depth``."""
    low, high = geometry.joint_box()
    return float(np.min((high - low) / 2**depth))


def length_groups(start, end, voxel):
    """Straight joint paths grouped by length, so that one long path does not set the steps of all.

    Each group's paths are followed in the same number of points, a power
    of two, at least ``STEPS_PER_VOXEL`` a voxel on its longest path.

    Parameters
    ----------
    start, end : array, shape (k, 3)
    voxel : float

    Returns
    -------
    group : array of int, shape (k,)
        The group of each path.
    steps : array of int, shape (g,)
        Points per path of each group.
    """
    length = np.linalg.norm(end - start, axis=1)
    needed = np.maximum(np.ceil(length / voxel * STEPS_PER_VOXEL), 2)
    exponent = np.ceil(np.log2(needed)).astype(np.int64)
    exponents, group = np.unique(exponent, return_inverse=True)
    return group.reshape(-1), (2**exponents).astype(np.int64)


def _solutions_follow(geometry, paths):
    """Whether every FK solution at the start of each joint path follows it to a distinct end solution.

    Parameters
    ----------
    geometry : Manipulator
    paths : array, shape (k, s, 3)
        Joint paths in steps small enough for continuation.

    Returns
    -------
    follows : array of bool, shape (k,)
    lost_at : array of int, shape (k,)
        First step where a solution was lost, ``s`` if none was.
    """
    k, steps = paths.shape[:2]
    fk = forward_kinematics(geometry, paths[:, 0])
    path, slot = np.nonzero(fk.valid)
    lost_at = np.full(k, steps)
    if not len(path):
        return np.ones(k, bool), lost_at
    tracking = track_assembly_mode(geometry, fk.poses[path, slot], paths[path])
    follows = np.ones(k, bool)
    np.logical_and.at(follows, path, tracking.ok)
    np.minimum.at(lost_at, path, tracking.lost_at)
    # Two tracks ending on one pose means one of them jumped.
    final = tracking.final
    order = np.lexsort((final[:, 2], final[:, 1], final[:, 0], path))
    a, b = order[:-1], order[1:]
    delta = final[a] - final[b]
    delta[:, 2] = wrap_angle(delta[:, 2])
    clash = (path[a] == path[b]) & (np.nan_to_num(np.abs(delta), nan=1.0).max(axis=1) < 1e-6)
    follows[path[a][clash]] = False
    return follows, lost_at


def _voxel_components(tree, component, depth):
    """Component of every voxel of the finest grid, -1 on the marked image.

    Returns
    -------
    voxel_component : array of int, shape (2**depth,) * 3
    """
    n = 2**depth
    painted = np.full((n,) * 3, -1, dtype=np.int32)
    levels = tree.levels.astype(np.int64)
    labelled = component >= 0
    # One pass per octree level, each painting all of its leaves at once.
    # A leaf below the depth (a pinch's sub-voxel) paints its voxel (the last such leaf's component wins).
    deeper = labelled & (levels > depth)
    painted[tuple((tree.coords[deeper] >> (levels[deeper] - depth)[:, None]).T)] = component[deeper]
    for level in np.unique(levels[labelled & ~deeper]):
        chosen = labelled & (levels == level)
        coarse = np.full((2**level,) * 3, -1, dtype=np.int32)
        coarse[tuple(tree.coords[chosen].T)] = component[chosen]
        scale = 2 ** (depth - int(level))
        fine = coarse.repeat(scale, 0).repeat(scale, 1).repeat(scale, 2)
        np.copyto(painted, fine, where=fine >= 0)
    return painted


def _count_solutions(geometry, tree, component, rng, per_component):
    """FK count of each component, from a sample of points in its leaves."""
    n_components = int(component.max()) + 1 if len(component) else 0
    leaves = np.nonzero(component >= 0)[0]
    # Leaves of each component in proportion to volume, then a uniform point
    # in the leaf: a uniform sample of the component.
    chosen = leaves[sample_per_group(component[leaves], tree.volumes()[leaves], per_component, rng)]
    points = points_in_leaves(tree, chosen, rng)
    counts = solution_counts(geometry, points)
    comp = component[chosen]
    table = np.zeros((n_components, MAX_SOLUTIONS + 1), dtype=np.int64)
    np.add.at(table, (comp, counts), 1)
    solutions = table.argmax(axis=1)
    agreement = table.max(axis=1) / np.maximum(table.sum(axis=1), 1)
    return solutions, agreement
