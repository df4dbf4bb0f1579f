"""The joint space ``[rho_min, rho_max]^3``: the singular image and the basic components.

The basic components are the connected regions of the joint space that
the image of the parallel singular surface leaves; the number of
forward-kinematics solutions is constant on each.  The image is marked
conservatively: every singular workspace cell is mapped through the
inverse kinematics with a rigorous bound on how far the leg lengths move
over the cell, and every joint voxel its image may touch is marked.  A
marked voxel is a boundary leaf of the joint octree; the unmarked region
coarsens into large leaves.  Conservative marking matters: a single
missed voxel on the singular image would join two components, which is
the failure the design warns about (regions touching along a curve).
"""
from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace

import numpy as np
from numba import njit
from scipy import ndimage, sparse
from scipy.sparse import csgraph

from kinematics import (Geometry, forward_kinematics, inverse_kinematics, solution_counts, track_assembly_mode,
                        wrap_angle)

from .labels import label_components, union_find_components
from .octree import LinearOctree
from .sampling import points_in_leaves, sample_per_group

__all__ = ["JointSpace", "CrossingRays", "SteadySets", "leg_variation", "mark_boxes", "marked_joint_space",
           "build_joint_space", "band_merges", "crossing_rays"]

_RAYS = 6000
_RAYS_PER_PAIR = 24
_MARCH_VOXELS = 48
# Joint paths advance a quarter voxel per continuation step.
STEPS_PER_VOXEL = 4
# A workspace component below this share of the labelled volume is below the
# octree's resolution and is left unlabelled.
SPECK_SHARE = 1e-3
# The same for the joint space, once the pieces that the marked image pinched
# off have been merged back (the seed example has a true 4-solution region of
# share 7e-4 at depth 7, and nothing else below 1e-2 but specks of 2e-5).
JOINT_SPECK_SHARE = 1e-4
# Threads counting FK solutions over chunks of joint vectors.
_FK_THREADS = min(os.cpu_count() or 1, 4)


def leg_variation(geometry: Geometry, half_sizes):
    """Largest change of each leg length over workspace cells.

    Over a cell of half-sizes ``(h_x, h_y, h_phi)`` the platform point
    ``B_i`` moves by at most ``sqrt(h_x^2 + h_y^2) + |p_i| h_phi`` and the leg
    length, a 1-Lipschitz function of ``B_i``, by no more.

    Parameters
    ----------
    geometry : Geometry
    half_sizes : array, shape (m, 3)

    Returns
    -------
    delta : array, shape (m, 3)
    """
    half_sizes = np.asarray(half_sizes, dtype=float)
    planar = np.hypot(half_sizes[:, 0], half_sizes[:, 1])
    return planar[:, None] + geometry.platform_radii[None, :] * half_sizes[:, 2:3]


def mark_boxes(geometry: Geometry, depth, lower, upper):
    """Voxels of the joint grid touched by a set of boxes.

    Parameters
    ----------
    geometry : Geometry
    depth : int
        The grid has ``2**depth`` voxels along each leg.
    lower, upper : array, shape (m, 3)
        Boxes in joint space.

    Returns
    -------
    marked : array of bool, shape (2**depth,) * 3
    """
    n = 2**depth
    return _covered(np.ascontiguousarray(lower, dtype=float), np.ascontiguousarray(upper, dtype=float),
                    geometry.rho_min, (geometry.rho_max - geometry.rho_min) / n, n)


@njit(cache=True, nogil=True)
def _covered(lower, upper, rho_min, size, n):
    """Voxels of an ``n**3`` grid of voxel edges ``size`` from ``rho_min`` that boxes ``[lower, upper]`` touch.

    A difference array, +-1 at the corners of each box's voxel range, and
    a running sum along each axis in place give every voxel's coverage
    count.
    """
    diff = np.zeros((n + 1, n + 1, n + 1), dtype=np.int32)
    first = np.empty(3, dtype=np.int64)
    last = np.empty(3, dtype=np.int64)
    for box in range(lower.shape[0]):
        hit = True
        for axis in range(3):
            first[axis] = math.floor((lower[box, axis] - rho_min[axis]) / size[axis])
            last[axis] = math.floor((upper[box, axis] - rho_min[axis]) / size[axis])
            hit = hit and last[axis] >= 0 and first[axis] <= n - 1
        if not hit:
            continue
        for axis in range(3):
            first[axis] = min(max(first[axis], 0), n - 1)
            last[axis] = min(max(last[axis], 0), n - 1) + 1
        for corner in range(8):
            i = last[0] if corner & 1 else first[0]
            j = last[1] if corner & 2 else first[1]
            k = last[2] if corner & 4 else first[2]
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


@dataclass
class JointSpace:
    """The labelled joint-space octree.

    Attributes
    ----------
    tree : LinearOctree
        Over ``[rho_min, rho_max]^3``, not periodic.
    component : array of int, shape (m,)
        Basic component of each leaf, -1 on the singular image (boundary leaves).
    solutions : array of int, shape (c,)
        Number of FK solutions on each component.
    agreement : array, shape (c,)
        Share of the sampled joint vectors of the component whose FK count
        is ``solutions``.
    voxel_component : array of int, shape (2**depth,) * 3, or None
        The component of every voxel of the finest grid, including the
        marked voxels deep inside one component by their FK counts (see
        :meth:`SteadySets.component_map`).  Not rigorous, so it only ever
        vetoes a label, never certifies one.  Build-time only: not stored.
    """

    geometry: Geometry
    depth: int
    tree: LinearOctree
    component: np.ndarray
    solutions: np.ndarray
    agreement: np.ndarray
    voxel_component: np.ndarray | None = None

    def voxel_component_of(self, joints):
        """Component of the finest voxel holding each joint vector, -1 if none or outside.

        Parameters
        ----------
        joints : array, shape (k, 3)

        Returns
        -------
        component : array of int, shape (k,)
        """
        if self.voxel_component is None:
            return np.full(len(joints), -1)
        n = self.voxel_component.shape[0]
        size = (self.geometry.rho_max - self.geometry.rho_min) / n
        index = np.floor((np.asarray(joints) - self.geometry.rho_min) / size).astype(np.int64)
        inside = ((index >= 0) & (index < n)).all(axis=1)
        found = np.full(len(index), -1)
        found[inside] = self.voxel_component[tuple(index[inside].T)]
        return found

    @property
    def n_components(self):
        return len(self.solutions)

    def component_of(self, joints):
        """Basic component of each joint vector, -1 on the image or outside."""
        leaf = self.tree.locate(joints)
        return np.where(leaf >= 0, self.component[np.maximum(leaf, 0)], -1)

    def to_arrays(self):
        arrays = {f"tree_{k}": v for k, v in self.tree.to_arrays().items()}
        arrays.update(component=self.component, solutions=self.solutions, agreement=self.agreement)
        return arrays

    @classmethod
    def from_arrays(cls, geometry, depth, arrays):
        tree = LinearOctree.from_arrays({k[5:]: v for k, v in arrays.items() if k.startswith("tree_")})
        return cls(geometry, depth, tree, arrays["component"], arrays["solutions"], arrays["agreement"])


def _tree_from_marked(geometry, marked, depth):
    """Coarsest octree whose unmarked leaves contain no marked voxel."""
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
    tree = LinearOctree(geometry.rho_min, geometry.rho_max, np.concatenate(levels),
                        np.concatenate(coords), max_depth=depth)
    # The tree sorts its leaves by key; recover the boundary flag by location.
    flag = np.zeros(tree.n_leaves, bool)
    flag[tree.locate(_VoxelGrid.of_joint_space(geometry, depth).centres(index))] = True
    return tree, flag


def marked_joint_space(geometry: Geometry, depth, singular_centres, singular_half_sizes, *,
                       rng, samples_per_component=48):
    """The joint space labelled before any merging, with the marked image.

    Parameters
    ----------
    geometry : Geometry
    depth : int
    singular_centres, singular_half_sizes : array, shape (m, 3)
        Workspace cells that may hold singular poses.
    rng : numpy.random.Generator
    samples_per_component : int

    Returns
    -------
    space : JointSpace
    marked : array of bool, shape (2**depth,) * 3
    pairs : array of int, shape (e, 2)
        Face adjacency of the joint octree's leaves.
    """
    joints = inverse_kinematics(geometry, singular_centres)
    delta = leg_variation(geometry, singular_half_sizes)
    marked = mark_boxes(geometry, depth, joints - delta, joints + delta)
    tree, boundary = _tree_from_marked(geometry, marked, depth)
    pairs, _, _ = tree.face_adjacency()
    component = label_components(tree.n_leaves, pairs, mask=~boundary)
    solutions, agreement = _count_solutions(geometry, tree, component, rng, samples_per_component)
    return JointSpace(geometry, depth, tree, component, solutions, agreement), marked, pairs


def build_joint_space(geometry: Geometry, depth, singular_centres, singular_half_sizes, *,
                      rng, samples_per_component=48):
    """Mark the singular image and label the basic components.

    The marked image is thicker than the true one, so near a cusp, where
    two folds meet at a vanishing angle, it can pinch a thin wedge of one
    region into pieces.  Pieces that a joint path joins with a constant
    FK count are one component and are merged.

    The parameters are those of :func:`marked_joint_space`; ``rng`` also
    picks the rays.

    Returns
    -------
    JointSpace
    """
    space, marked, pairs = marked_joint_space(geometry, depth, singular_centres, singular_half_sizes,
                                              rng=rng, samples_per_component=samples_per_component)
    tree, component = space.tree, space.component
    rays = crossing_rays(space, rng, pairs=pairs)
    same = rays.constant_count & (rays.start_component != rays.end_component)
    necks = band_merges(space, marked)
    joins = np.concatenate([np.stack([rays.start_component[same], rays.end_component[same]], 1), necks.joins])
    merged = union_find_components(space.n_components, joins)
    first = component
    component = np.where(first >= 0, merged[np.maximum(first, 0)], -1)
    component = _drop_specks(component, tree.volumes(), JOINT_SPECK_SHARE)
    final = np.full(space.n_components, -1, dtype=np.int64)
    final[first[first >= 0]] = component[first >= 0]
    solutions, agreement = _count_solutions(geometry, tree, component, rng, samples_per_component)
    return replace(space, component=component, solutions=solutions, agreement=agreement,
                   voxel_component=necks.component_map(final))


def _drop_specks(labels, volumes, share):
    """Unlabel the components smaller than ``share`` of the labelled volume; renumber the rest."""
    valid = labels >= 0
    total = np.bincount(labels[valid], weights=volumes[valid])
    keep = total >= share * total.sum()
    new = np.cumsum(keep) - 1
    return np.where(valid & keep[np.maximum(labels, 0)], new[np.maximum(labels, 0)], -1)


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


def crossing_rays(space: JointSpace, rng, *, pairs=None, axis=None):
    """Paths across the marked image, from every side of it.

    Rays start in an unmarked leaf next to a marked one and march along the
    joint axis of their shared face, voxel by voxel, to the first unmarked
    voxel.  At most ``_RAYS_PER_PAIR`` rays are kept for each ordered pair of
    components.

    Parameters
    ----------
    space : JointSpace
    rng : numpy.random.Generator

    Returns
    -------
    CrossingRays
    """
    tree, component = space.tree, space.component
    if pairs is None or axis is None:
        pairs, axis, _ = tree.face_adjacency()
    marked = component < 0
    across = marked[pairs[:, 0]] != marked[pairs[:, 1]]
    pairs, axis = pairs[across], axis[across]
    start_leaf = np.where(marked[pairs[:, 0]], pairs[:, 1], pairs[:, 0])
    band_leaf = np.where(marked[pairs[:, 0]], pairs[:, 0], pairs[:, 1])
    if len(start_leaf) > _RAYS:
        keep = rng.choice(len(start_leaf), _RAYS, replace=False)
        start_leaf, band_leaf, axis = start_leaf[keep], band_leaf[keep], axis[keep]
    centres = tree.centers()
    rows = np.arange(len(axis))
    unit = np.eye(3)[axis]
    voxel = 2 * tree.half_sizes()[band_leaf][rows, axis]
    direction = np.sign(np.einsum("ki,ki->k", centres[band_leaf] - centres[start_leaf], unit))
    step = unit * (direction * voxel)[:, None]
    start = centres[band_leaf] - step
    march = start[:, None, :] + np.arange(1, _MARCH_VOXELS + 1)[None, :, None] * step[:, None, :]
    hit = space.component_of(march.reshape(-1, 3)).reshape(march.shape[:2])
    found = hit >= 0
    first = np.argmax(found, axis=1)
    end_component = hit[rows, first]
    end = march[rows, first] + step
    start_component = component[start_leaf]
    ok = found.any(axis=1) & (space.component_of(end) == end_component)
    # Cap the rays of each ordered pair of components, keeping a random subset.
    pair_id = np.where(ok, start_component * (space.n_components + 1) + end_component, -1)
    order = np.lexsort((rng.random(len(pair_id)), pair_id))
    sorted_id = pair_id[order]
    rank = np.arange(len(order)) - np.searchsorted(sorted_id, sorted_id)
    keep = order[(rank < _RAYS_PER_PAIR) & (sorted_id >= 0)]
    start, end, march, first = start[keep], end[keep], march[keep], first[keep]
    start_component, end_component = start_component[keep], end_component[keep]
    # FK counts at every voxel of the path, the start and the end included.
    inside = np.arange(_MARCH_VOXELS)[None, :] <= first[:, None]
    points = np.concatenate([start, march[inside], end])
    counts = forward_kinematics(space.geometry, points).count
    n = len(start)
    start_count, end_count = counts[:n], counts[-n:] if n else counts[:0]
    path_count = np.full(inside.shape, -1)
    path_count[inside] = counts[n:len(counts) - n]
    constant = np.all((path_count == start_count[:, None]) | ~inside, axis=1) & (end_count == start_count)
    constant &= _solutions_follow(space.geometry, _straight_paths(space.geometry, start, end, space.depth))[0]
    return CrossingRays(start, end, start_component, end_component, constant)


def _straight_paths(geometry, start, end, depth):
    """Straight joint paths, a quarter voxel per step, shape (k, s, 3)."""
    voxel = float(np.min((geometry.rho_max - geometry.rho_min) / 2**depth))
    length = np.linalg.norm(end - start, axis=1)
    steps = max(int(np.ceil(length.max(initial=0.0) / voxel * STEPS_PER_VOXEL)), 2)
    fraction = np.linspace(0.0, 1.0, steps)
    return start[:, None, :] + fraction[None, :, None] * (end - start)[:, None, :]


def _solutions_follow(geometry, paths):
    """Whether every FK solution at the start of each joint path follows it to a distinct end solution.

    Parameters
    ----------
    geometry : Geometry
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
    for level in np.unique(levels[labelled]):
        chosen = labelled & (levels == level)
        coarse = np.full((2**level,) * 3, -1, dtype=np.int32)
        coarse[tuple(tree.coords[chosen].T)] = component[chosen]
        scale = 2 ** (depth - int(level))
        fine = coarse.repeat(scale, 0).repeat(scale, 1).repeat(scale, 2)
        np.copyto(painted, fine, where=fine >= 0)
    return painted


def _fk_counts(geometry, joints, chunk=2**15):
    """FK solution count of each joint vector, in chunks that bound memory, on every core.

    ``solution_counts`` spends its time in a compiled kernel and numpy loops
    over whole chunks, which release the GIL, so threads over the chunks
    share the cores.
    """
    starts = range(0, len(joints), chunk)
    with ThreadPoolExecutor(min(_FK_THREADS, max(len(starts), 1))) as pool:
        counts = list(pool.map(lambda start: solution_counts(geometry, joints[start:start + chunk]), starts))
    return np.concatenate(counts or [np.zeros(0, np.int64)])


@dataclass(frozen=True)
class _VoxelGrid:
    """A regular grid of joint voxels: ``lower`` corner, edge ``spacing``, ``shape``."""

    lower: np.ndarray
    spacing: np.ndarray
    shape: tuple

    @classmethod
    def of_joint_space(cls, geometry, depth):
        """The finest grid of the joint octree: ``2**depth`` voxels per leg over the limits."""
        n = 2**depth
        return cls(geometry.rho_min, (geometry.rho_max - geometry.rho_min) / n, (n,) * 3)

    def centres(self, index):
        """Joint vector at the centre of each voxel, index shape (k, 3)."""
        return self.lower + (np.asarray(index) + 0.5) * self.spacing

    def all_centres(self):
        return self.centres(np.stack(np.unravel_index(np.arange(np.prod(self.shape)), self.shape), 1))


@dataclass(frozen=True)
class SteadySets:
    """The connected sets of steady voxels of a grid and the components they join.

    Attributes
    ----------
    joins : array of int, shape (k, 2)
        Pairs of components joined by a verified path.
    paths : tuple of arrays, shape (s, 3)
        The joint path of each join.
    unresolved : list of (lower, upper) voxel index bounds
        Where a candidate's paths lost a solution and no path was verified.
    band_label : array of int, shape grid.shape
        The steady set of each voxel, -1 for none.
    touching : array of int, shape (t, 2)
        Pairs ``(steady set, component)`` that share a rim voxel.
    voxel_component : array of int, shape grid.shape
        The component of each unmarked voxel, -1 on the marked image.
    """

    joins: np.ndarray
    paths: tuple
    unresolved: list
    band_label: np.ndarray
    touching: np.ndarray
    voxel_component: np.ndarray

    def component_map(self, final):
        """Component of every voxel after merging, marked steady voxels included.

        A steady voxel of the marked image takes the component of its
        steady set when the set touches one component only.

        Parameters
        ----------
        final : array of int, shape (c,)
            The merged component of each component, -1 if dropped.

        Returns
        -------
        voxel_component : array of int, shape grid.shape
        """
        touching = np.unique(np.stack([self.touching[:, 0], final[self.touching[:, 1]]], 1), axis=0)
        touching = touching[touching[:, 1] >= 0]
        n_sets = int(self.band_label.max()) + 1
        reach = np.bincount(touching[:, 0], minlength=n_sets)
        of_set = np.full(n_sets + 1, -1, dtype=np.int64)
        single = reach[touching[:, 0]] == 1
        of_set[touching[single, 0]] = touching[single, 1]
        unmarked = self.voxel_component >= 0
        return np.where(unmarked, final[np.maximum(self.voxel_component, 0)],
                        of_set[self.band_label]).astype(np.int32)


# Finer grids for the sets where a neck is narrower than a voxel.
_REFINE = 4
_MAX_LOCAL_VOXELS = 2**21


def band_merges(space: JointSpace, marked):
    """Components joined by a constant-count path through the marked image.

    The conservative marking is thicker than the true image, so it can cut
    a narrow neck of one region, leaving two pieces that no straight ray
    joins.  On the finest voxel grid, a marked voxel whose FK count (at its
    centre) equals that of its 26 neighbours lies inside one region; two
    components whose rims meet one connected set of such voxels are
    candidates.  A candidate is accepted only when every FK solution at one
    end follows a voxel path through that set to a distinct solution at the
    other end, the same test as for the rays: a path that touched a fold
    would lose a solution there.  Regions that meet only along a curve stay
    apart, because the voxels near the curve see both counts.  Where no
    verified path is found, the search runs again on a grid ``_REFINE``
    times finer around that set, since a neck near a cusp can be narrower
    than a voxel.

    Parameters
    ----------
    space : JointSpace
        Labelled before any merging.
    marked : array of bool, shape (2**depth,) * 3
        The marked singular image.

    Returns
    -------
    SteadySets
        On the finest grid, with ``joins`` (the components to merge) and
        their ``paths`` found on that grid or on a finer one.
    """
    geometry, depth = space.geometry, space.depth
    grid = _VoxelGrid.of_joint_space(geometry, depth)
    voxel_component = _voxel_components(space.tree, space.component, depth)
    counts = np.where(voxel_component >= 0, space.solutions[np.maximum(voxel_component, 0)], -1)
    counts[marked] = _fk_counts(geometry, grid.centres(np.argwhere(marked)))
    found = _steady_joins(geometry, grid, counts, voxel_component, ndimage.binary_dilation(marked))
    joins, paths = found.joins, list(found.paths)
    for lower, upper in found.unresolved:
        lower, upper = np.maximum(lower, 0), np.minimum(upper + 1, marked.shape)
        local = _VoxelGrid(grid.centres(lower) - grid.spacing / 2, grid.spacing / _REFINE,
                           tuple((upper - lower) * _REFINE))
        if np.prod(local.shape) > _MAX_LOCAL_VOXELS:
            continue
        centres = local.all_centres()
        local_counts = _fk_counts(geometry, centres).reshape(local.shape)
        local_component = space.component_of(centres).reshape(local.shape)
        local_found = _steady_joins(geometry, local, local_counts, local_component, np.ones(local.shape, bool))
        joins = np.concatenate([joins, local_found.joins])
        paths.extend(local_found.paths)
    return replace(found, joins=joins, paths=tuple(paths))


def _steady_joins(geometry, grid, counts, voxel_component, searched):
    """Verified joins through the steady voxels of ``searched``.

    Parameters
    ----------
    geometry : Geometry
    grid : _VoxelGrid
    counts, voxel_component : array of int, shape grid.shape
        FK count of each voxel, and its component (-1 if none).
    searched : array of bool, shape grid.shape
        Where paths may run.

    Returns
    -------
    SteadySets
    """
    counts = counts.astype(np.int8)
    steady = (ndimage.minimum_filter(counts, size=3, mode="nearest")
              == ndimage.maximum_filter(counts, size=3, mode="nearest"))
    band = steady & searched
    band_label = np.full(counts.shape, -1, dtype=np.int64)
    offset = 0
    for count in np.unique(counts[band]):
        labels, n_labels = ndimage.label(band & (counts == count))
        band_label[labels > 0] = labels[labels > 0] - 1 + offset
        offset += n_labels
    rim = np.flatnonzero(band & (voxel_component >= 0))
    touching = np.unique(np.stack([band_label.ravel()[rim], voxel_component.ravel()[rim]], 1), axis=0)
    # Consecutive components along each connected set of steady voxels.
    chained = touching[:-1, 0] == touching[1:, 0]
    candidates = np.stack([touching[:-1, 1][chained], touching[1:, 1][chained]], 1).astype(np.int64)
    via = touching[:-1, 0][chained]
    clearance = _clearance(counts)
    accepted = np.zeros(len(candidates), bool)
    paths, unresolved = [], []
    for label in np.unique(via):
        rows = np.flatnonzero(via == label)
        member = band_label == label
        steady_set = _SteadySet(geometry, grid, member, voxel_component, clearance)
        accepted[rows] = steady_set.joins(candidates[rows])
        paths.extend(steady_set.paths)
        unresolved.extend(steady_set.lost_boxes)
    return SteadySets(candidates[accepted].reshape(-1, 2), tuple(paths), unresolved, band_label, touching,
                      voxel_component)


def _clearance(counts):
    """Distance, in voxels, from each voxel to the nearest voxel of another FK count."""
    clearance = np.zeros(counts.shape)
    for count in np.unique(counts):
        same = counts == count
        clearance[same] = ndimage.distance_transform_edt(same)[same]
    return clearance


class _SteadySet:
    """Shortest voxel paths inside one connected set of steady voxels.

    A step costs more the closer it runs to a voxel of another count, so a
    path keeps to the middle of a narrow neck.  A fold thinner than a voxel
    is invisible to the voxel counts; where FK continuation loses a
    solution, the voxels around that point are closed and the search runs
    again.
    """

    ATTEMPTS = 6
    CLOSED_RADIUS = 2.5  # voxels
    LOST_MARGIN = 8  # voxels

    def __init__(self, geometry, grid, member, voxel_component, clearance):
        self.geometry, self.grid, self.shape = geometry, grid, member.shape
        self.nodes = np.flatnonzero(member.ravel())
        node_of = np.full(member.size, -1, dtype=np.int64)
        node_of[self.nodes] = np.arange(len(self.nodes))
        self.index = np.stack(np.unravel_index(self.nodes, self.shape), 1)
        heads, tails = [], []
        for axis in range(3):
            inside = self.index[:, axis] + 1 < self.shape[axis]
            neighbour = self.index[inside].copy()
            neighbour[:, axis] += 1
            tail = node_of[np.ravel_multi_index(tuple(neighbour.T), self.shape)]
            heads.append(np.flatnonzero(inside)[tail >= 0])
            tails.append(tail[tail >= 0])
        self.heads, self.tails = np.concatenate(heads), np.concatenate(tails)
        flat_clearance = clearance.ravel()[self.nodes]
        self.cost = 1.0 + 4.0 / np.minimum(flat_clearance[self.heads], flat_clearance[self.tails]) ** 2
        self.component = voxel_component.ravel()[self.nodes]

    def _path(self, first, second, closed):
        open_edge = ~(closed[self.heads] | closed[self.tails])
        graph = sparse.coo_matrix((self.cost[open_edge], (self.heads[open_edge], self.tails[open_edge])),
                                  shape=(len(self.nodes),) * 2).tocsr()
        sources = np.flatnonzero((self.component == first) & ~closed)
        targets = np.flatnonzero((self.component == second) & ~closed)
        if not len(sources) or not len(targets):
            return None
        distance, predecessor = csgraph.dijkstra(graph, directed=False, indices=sources,
                                                 min_only=True, return_predecessors=True)[:2]
        node = targets[np.argmin(distance[targets])]
        if not np.isfinite(distance[node]):
            return None
        path = [node]
        while predecessor[path[-1]] >= 0:
            path.append(predecessor[path[-1]])
        return np.array(path[::-1])

    def joins(self, candidates):
        """Whether each pair of components, shape (k, 2), is joined by a verified path.

        ``paths`` then holds the joint path of each joined pair, in order,
        and ``lost_boxes``, for each pair left unjoined, the voxel bounds of
        where its paths lost a solution, widened by ``LOST_MARGIN`` voxels.
        """
        joined = np.zeros(len(candidates), bool)
        self.paths, self.lost_boxes = [], []
        for row, (first, second) in enumerate(candidates):
            closed = np.zeros(len(self.nodes), bool)
            lost = []
            for _ in range(self.ATTEMPTS):
                path = self._path(first, second, closed)
                if path is None:
                    break
                voxels = self.grid.centres(self.index[path])
                fraction = np.linspace(0.0, len(voxels) - 1, (len(voxels) - 1) * STEPS_PER_VOXEL + 1)
                joint_path = np.stack([np.interp(fraction, np.arange(len(voxels)), voxels[:, axis])
                                       for axis in range(3)], 1)
                follows, lost_at = _solutions_follow(self.geometry, joint_path[None])
                if follows[0]:
                    joined[row] = True
                    self.paths.append(joint_path)
                    break
                if lost_at[0] >= len(joint_path):
                    break  # two tracks met: no voxel to close
                lost.append(self.index[path[min(lost_at[0] // STEPS_PER_VOXEL, len(path) - 1)]])
                closed |= np.linalg.norm(self.index - lost[-1], axis=1) <= self.CLOSED_RADIUS
            if lost and not joined[row]:
                self.lost_boxes.append((np.min(lost, axis=0) - self.LOST_MARGIN,
                                        np.max(lost, axis=0) + self.LOST_MARGIN))
        return joined


def _count_solutions(geometry, tree, component, rng, per_component):
    """FK count of each component, from a sample of points in its leaves."""
    n_components = int(component.max()) + 1 if len(component) else 0
    leaves = np.nonzero(component >= 0)[0]
    # Leaves of each component in proportion to volume, then a uniform point
    # in the leaf: a uniform sample of the component.
    chosen = leaves[sample_per_group(component[leaves], tree.volumes()[leaves], per_component, rng)]
    points = points_in_leaves(tree, chosen, rng)
    counts = forward_kinematics(geometry, points).count
    comp = component[chosen]
    table = np.zeros((n_components, 7), dtype=np.int64)
    np.add.at(table, (comp, counts), 1)
    solutions = table.argmax(axis=1)
    agreement = table.max(axis=1) / np.maximum(table.sum(axis=1), 1)
    return solutions, agreement
