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

from dataclasses import dataclass, replace

import numpy as np

from kinematics import Geometry, forward_kinematics, inverse_kinematics, track_assembly_mode, wrap_angle

from .labels import label_components, union_find_components
from .octree import LinearOctree

__all__ = ["JointSpace", "CrossingRays", "leg_variation", "mark_boxes", "build_joint_space",
           "crossing_rays"]

_RAYS = 6000
_RAYS_PER_PAIR = 24
_MARCH_VOXELS = 48
# Joint paths advance a quarter voxel per continuation step.
STEPS_PER_VOXEL = 4
# A component below this share of the joint space is below the octree's
# resolution (a pocket the marked image pinched off) and is left unlabelled.
SPECK_SHARE = 1e-3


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


def _voxel_range(geometry, depth, lower, upper):
    size = (geometry.rho_max - geometry.rho_min) / 2**depth
    first = np.floor((lower - geometry.rho_min) / size).astype(np.int64)
    last = np.floor((upper - geometry.rho_min) / size).astype(np.int64)
    top = 2**depth - 1
    return np.clip(first, 0, top), np.clip(last, 0, top), (last >= 0).all(1) & (first <= top).all(1)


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
    first, last, hit = _voxel_range(geometry, depth, lower, upper)
    first, last = first[hit], last[hit] + 1
    # A difference array: +-1 at the box corners, then a cumulative sum
    # along each axis gives the coverage count of every voxel.
    diff = np.zeros((n + 1,) * 3, dtype=np.int32)
    for corner in range(8):
        bits = [(corner >> axis) & 1 for axis in range(3)]
        index = tuple(np.where(bit, last[:, axis], first[:, axis]) for axis, bit in enumerate(bits))
        flat = np.ravel_multi_index(index, diff.shape)
        sign = -1 if sum(bits) % 2 else 1
        diff.ravel()[:] += sign * np.bincount(flat, minlength=diff.size).astype(np.int32)
    coverage = diff.cumsum(0).cumsum(1).cumsum(2)
    return coverage[:n, :n, :n] > 0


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
    """

    geometry: Geometry
    depth: int
    tree: LinearOctree
    component: np.ndarray
    solutions: np.ndarray
    agreement: np.ndarray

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
    flag[tree.locate(_centres(geometry, depth, index))] = True
    return tree, flag


def _centres(geometry, depth, voxels):
    size = (geometry.rho_max - geometry.rho_min) / 2**depth
    return geometry.rho_min + (voxels + 0.5) * size


def build_joint_space(geometry: Geometry, depth, singular_centres, singular_half_sizes, *,
                      rng, samples_per_component=48):
    """Mark the singular image and label the basic components.

    The marked image is thicker than the true one, so near a cusp, where
    two folds meet at a vanishing angle, it can pinch a thin wedge of one
    region into pieces.  Pieces that a joint path joins with a constant
    FK count are one component and are merged.

    Parameters
    ----------
    geometry : Geometry
    depth : int
    singular_centres, singular_half_sizes : array, shape (m, 3)
        Workspace cells that may hold singular poses.
    rng : numpy.random.Generator
        Picks the joint vectors that count each component's FK solutions.
    samples_per_component : int

    Returns
    -------
    JointSpace
    """
    joints = inverse_kinematics(geometry, singular_centres)
    delta = leg_variation(geometry, singular_half_sizes)
    marked = mark_boxes(geometry, depth, joints - delta, joints + delta)
    tree, boundary = _tree_from_marked(geometry, marked, depth)
    pairs, _, _ = tree.face_adjacency()
    component = label_components(tree.n_leaves, pairs, mask=~boundary)
    solutions, agreement = _count_solutions(geometry, tree, component, rng, samples_per_component)
    space = JointSpace(geometry, depth, tree, component, solutions, agreement)
    rays = crossing_rays(space, rng, pairs=pairs)
    same = rays.constant_count & (rays.start_component != rays.end_component)
    merged = union_find_components(
        space.n_components, np.stack([rays.start_component[same], rays.end_component[same]], 1))
    component = np.where(component >= 0, merged[np.maximum(component, 0)], -1)
    component = _drop_specks(component, tree.volumes(), SPECK_SHARE)
    solutions, agreement = _count_solutions(geometry, tree, component, rng, samples_per_component)
    return replace(space, component=component, solutions=solutions, agreement=agreement)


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
    constant &= _solutions_follow(space.geometry, start, end, space.depth)
    return CrossingRays(start, end, start_component, end_component, constant)


def _solutions_follow(geometry, start, end, depth):
    """Whether every FK solution at each start follows the path to a distinct end solution."""
    fk = forward_kinematics(geometry, start)
    ray, slot = np.nonzero(fk.valid)
    if not len(ray):
        return np.ones(len(start), bool)
    voxel = float(np.min((geometry.rho_max - geometry.rho_min) / 2**depth))
    length = np.linalg.norm(end - start, axis=1)
    steps = max(int(np.ceil(length.max() / voxel * STEPS_PER_VOXEL)), 2)
    fraction = np.linspace(0.0, 1.0, steps)
    paths = start[ray, None, :] + fraction[None, :, None] * (end - start)[ray, None, :]
    tracking = track_assembly_mode(geometry, fk.poses[ray, slot], paths)
    follows = np.ones(len(start), bool)
    np.logical_and.at(follows, ray, tracking.ok)
    # Two tracks ending on one pose means one of them jumped.
    final = tracking.final
    order = np.lexsort((final[:, 2], final[:, 1], final[:, 0], ray))
    a, b = order[:-1], order[1:]
    delta = final[a] - final[b]
    delta[:, 2] = wrap_angle(delta[:, 2])
    clash = (ray[a] == ray[b]) & (np.nan_to_num(np.abs(delta), nan=1.0).max(axis=1) < 1e-6)
    follows[ray[a][clash]] = False
    return follows


def _count_solutions(geometry, tree, component, rng, per_component):
    """FK count of each component, from a sample of points in its leaves."""
    n_components = int(component.max()) + 1 if len(component) else 0
    leaves = np.nonzero(component >= 0)[0]
    weights = tree.volumes()[leaves]
    # Sample leaves of each component in proportion to volume, then a
    # uniform point in the leaf: a uniform sample of the component.
    # Efraimidis-Spirakis keys: weighted sampling without replacement.
    key = np.log(rng.random(len(leaves))) / weights
    order = np.lexsort((-key, component[leaves]))
    chosen = leaves[order]
    comp = component[chosen]
    rank = np.arange(len(chosen)) - np.searchsorted(comp, comp)
    chosen = chosen[rank < per_component]
    centres, half = tree.centers()[chosen], tree.half_sizes()[chosen]
    points = centres + (rng.random(centres.shape) * 2 - 1) * half
    counts = forward_kinematics(geometry, points).count
    comp = component[chosen]
    table = np.zeros((n_components, 7), dtype=np.int64)
    np.add.at(table, (comp, counts), 1)
    solutions = table.argmax(axis=1)
    agreement = table.max(axis=1) / np.maximum(table.sum(axis=1), 1)
    return solutions, agreement
