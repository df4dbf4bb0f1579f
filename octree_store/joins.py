"""Basic components that the marked image cut apart, joined again by joint paths the FK solutions follow.

A basic component is a connected piece of the joint space off the singular
image, and the FK count is constant on it.  The marked image covers the
singular image conservatively; where it is much thicker (the elbow
families' reach boundaries, whose image bounds grow as the square root of
the cell size), it can hide the neck through which one component goes
round the end of a thin lens of another count (near a cusp), and cut the
component into two pieces of one count that the pinch refinement, which
only looks a few voxels across the marked set, does not join.  Their
poses then take two basic regions of one sheet, and a joint vector of one
piece can have its solution in the other piece's region: the 3-PRR with
parallel rails at depth 8 had one such covering error, unexplained by the
labelling.

The test uses only the kinematics.  Two components of one count ``k`` are
one when :data:`CONFIRMATIONS` straight joint paths between leaves of the
two keep the count ``k`` at :data:`CONFIRM_POINTS_PER_VOXEL` points per voxel
and every FK solution at the start, followed by continuation along the
path (:func:`kinematics.track_assembly_mode`, which stops where ``det A``
changes sign, Newton's method fails or a leg leaves its working mode),
arrives at a distinct solution of the end: no solution met a fold or a
serial singularity on the way, and none was born.  The paths are drawn
between leaves beside the marked image, at most :data:`PATH_SHARE` of the
joint box long: the shortest ones (across a cut) and some drawn at random
(round the end of a lens), screened first at
:data:`SCREEN_POINTS_PER_VOXEL` points per voxel.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from kinematics import Manipulator, forward_kinematics, solution_counts, track_assembly_mode, wrap_angle

from .labels import union_find_components

__all__ = ["CONFIRMATIONS", "PATH_SHARE", "joined_components"]

PATH_SHARE = 0.25
"""Longest path tried, as a share of the joint box (each axis scaled to 1)."""
NEAREST_LEAVES = 4000
"""Leaves beside the marked image of each component searched for the nearest of another, at most (evenly strided)."""
NEAREST_TRIED = 16
"""The shortest paths tried between two components, from as many leaves: across a cut."""
LEAVES_DRAWN = 64
"""Leaves beside the marked image drawn at random from each component."""
PATHS_DRAWN = 32
"""Paths tried between drawn leaves of two components at most ``PATH_SHARE`` apart: round the end of a lens."""
SCREEN_POINTS_PER_VOXEL = 16
"""Points per voxel of the analysis depth at which the screened paths keep the count."""
CONFIRM_POINTS_PER_VOXEL = 256
"""Points per voxel at which a confirmed path keeps the count and its solutions are followed."""
CONFIRMATIONS = 2
"""Confirmed paths that join two components."""
_ARRIVAL = 1e-6
"""A followed solution arrives at an FK solution of the path's end within this share of the platform size."""
_SEED = 20261225
"""The leaves and paths are drawn from a stream of their own: the build's draws are the same with or without."""


def joined_components(geometry: Manipulator, tree, component, solutions, image_faces, depth):
    """The components with the pieces of one component joined under one number.

    Parameters
    ----------
    geometry : Manipulator
    tree : LinearOctree
        The joint-space octree.
    component : array of int, shape (m,)
        Basic component of each leaf, -1 on the marked image.
    solutions : array of int, shape (c,)
        FK count of each component.
    image_faces : array of int, shape (f, 2)
        The face-adjacent leaf pairs with one leaf on the marked image
        (:attr:`~octree_store.joint_space.JointSpace.image_faces`).
    depth : int
        Depth of the joint grid whose voxels set the sampling of the paths.

    Returns
    -------
    component : array of int, shape (m,)
        Renumbered in the order of each joined component's first piece;
        ``component`` itself when nothing joins.
    renumbered : array of int, shape (c,)
        The new number of each old component.
    """
    low, high = geometry.joint_box()
    periodic = np.array(geometry.joint_periodic, dtype=bool)
    marked = component < 0
    beside = np.zeros(tree.n_leaves, bool)
    beside[image_faces.ravel()] = True
    beside &= ~marked
    leaves = np.flatnonzero(beside)
    # In units of the joint box, each axis [0, 1); a periodic axis wraps at 1.
    centres = (tree.centers(leaves) - low) / (high - low)
    owner = component[leaves]
    rng = np.random.default_rng(_SEED)
    beside_of, drawn, kd_trees = {}, {}, {}
    for c in np.unique(owner).tolist():
        mine = centres[owner == c]
        beside_of[c] = mine[::max(1, -(-len(mine) // NEAREST_LEAVES))]
        drawn[c] = mine[np.sort(rng.choice(len(mine), min(LEAVES_DRAWN, len(mine)), replace=False))]
        kd_trees[c] = cKDTree(beside_of[c], boxsize=np.where(periodic, 1.0, 2.0))
    joins = []
    for count in np.unique(solutions[solutions > 0]).tolist():
        of_count = [c for c in np.flatnonzero(solutions == count).tolist() if c in drawn]
        for i, first in enumerate(of_count):
            for second in of_count[i + 1:]:
                nearest = _nearest_paths(beside_of[first], kd_trees[second], periodic)
                drawn_paths = _drawn_paths(drawn[first], drawn[second], periodic, rng)
                begin, step = (np.concatenate(part) for part in zip(nearest, drawn_paths))
                if _confirmed(geometry, begin, step, count, low, high, periodic, depth):
                    joins.append((first, second))
    if not joins:
        return component, np.arange(len(solutions))
    renumbered = union_find_components(len(solutions), np.array(joins, dtype=np.int64))
    return np.where(marked, -1, renumbered[np.maximum(component, 0)]), renumbered


def _short_way(step, periodic):
    """Steps (..., 3) in box units taken the short way round a periodic axis."""
    step[..., periodic] -= np.round(step[..., periodic])
    return step


def _nearest_paths(first, other, periodic):
    """The ``NEAREST_TRIED`` shortest paths from points of ``first`` to their nearest in ``other`` (a cKDTree)."""
    distance, nearest = other.query(first, distance_upper_bound=PATH_SHARE)
    close = np.flatnonzero(np.isfinite(distance))
    shortest = close[np.argsort(distance[close], kind="stable")[:NEAREST_TRIED]]
    return first[shortest], _short_way(other.data[nearest[shortest]] - first[shortest], periodic)


def _drawn_paths(first, second, periodic, rng):
    """Up to ``PATHS_DRAWN`` paths between drawn points of ``first`` and ``second`` at most ``PATH_SHARE`` apart."""
    step = _short_way(second[None, :, :] - first[:, None, :], periodic)
    rows, cols = np.nonzero(np.linalg.norm(step, axis=2) <= PATH_SHARE)
    chosen = np.sort(rng.choice(len(rows), min(PATHS_DRAWN, len(rows)), replace=False))
    return first[rows[chosen]], step[rows[chosen], cols[chosen]]


def _along(begin, step, points, low, high, periodic):
    """Joint vectors of each path at ``points`` evenly spaced points, shape (p, points, 3)."""
    t = np.linspace(0.0, 1.0, points)
    along = begin[:, None, :] + t[None, :, None] * step[:, None, :]
    along[..., periodic] %= 1.0
    return low + along * (high - low)


def _points(step, per_voxel, depth):
    """Points of the longest of the paths at ``per_voxel`` points per voxel of the grid at ``depth``."""
    return int(np.ceil(np.abs(step).max(initial=0.0) * 2**depth * per_voxel)) + 2


def _confirmed(geometry, begin, step, count, low, high, periodic, depth):
    """Whether :data:`CONFIRMATIONS` of the paths keep ``count`` and carry every FK solution to a distinct end."""
    if len(begin) < CONFIRMATIONS:
        return False
    points = _points(step, SCREEN_POINTS_PER_VOXEL, depth)
    screened = _steady(geometry, _along(begin, step, points, low, high, periodic), count)
    confirmations = 0
    for path in np.flatnonzero(screened):
        joints = _along(begin[path:path + 1], step[path:path + 1],
                        _points(step[path:path + 1], CONFIRM_POINTS_PER_VOXEL, depth), low, high, periodic)
        if _steady(geometry, joints, count)[0] and _followed(geometry, joints[0], count):
            confirmations += 1
            if confirmations == CONFIRMATIONS:
                return True
    return False


def _steady(geometry, joints, count):
    """Whether the FK count is ``count`` at every point of each path, shape (p,)."""
    return (solution_counts(geometry, joints.reshape(-1, 3)).reshape(joints.shape[:2]) == count).all(axis=1)


def _followed(geometry, path, count):
    """Whether the ``count`` FK solutions at the start of ``path`` (s, 3) arrive at ``count`` distinct ends."""
    ends = forward_kinematics(geometry, path[[0, -1]])
    if ends.valid.sum(axis=1).tolist() != [count, count]:
        return False
    starts, finals = ends.poses[0][ends.valid[0]], ends.poses[1][ends.valid[1]]
    tracking = track_assembly_mode(geometry, starts, np.repeat(path[None], count, axis=0))
    if not tracking.ok.all():
        return False
    gap = tracking.final[:, None, :] - finals[None, :, :]
    gap[..., 2] = wrap_angle(gap[..., 2]) * geometry.characteristic_length
    distance = np.linalg.norm(gap, axis=2)
    arrived = distance.min(axis=1) <= _ARRIVAL * geometry.characteristic_length
    return bool(arrived.all()) and len(np.unique(distance.argmin(axis=1))) == count
