"""The analysis of one manipulator: workspace, aspects, basic regions, uniqueness domains.

The construction (docs/design.md section 3; in full, docs/analysis.md):

1. The workspace octree over ``(x, y, phi)`` (phi periodic) is refined
   where a cell may straddle the workspace boundary (a rigorous bound on
   the leg lengths over the cell) or the singular surface (``det A``
   changes sign over the cell's centre and corners).
   Where the band of undecided leaves at the depth limit cuts one sign
   region of ``det A`` into several aspects, it is refined further.
2. The image of the singular cells marks the singular image in the joint
   space; where the marking pinches a component it is refined locally, in
   the joint space and in the singular workspace cells alike; its
   complement splits into basic components (:mod:`octree_store.joint_space`).
3. The workspace is refined again until every cell maps, with the same
   rigorous bound, into one basic component, or reaches the maximum depth
   (a boundary leaf).  Boundary leaves belong to a surface and carry no
   region label.
4. Face adjacency and union-find give the workspace components, the
   aspects and the sheets: connected regions of one aspect over one basic
   component, grown through the bands by ``n(X)`` piece by piece and
   joined where the sheet property allows (:mod:`octree_store.sheets`).
   These are the basic regions; sheets over one component are associated.
5. Sheets are glued across the singular image by following FK solutions
   along short joint paths (:mod:`octree_store.domains`); uniqueness
   domains are the maximal connected transversals of the gluing graph.
6. The analysis is checked against the kinematics (:mod:`octree_store.verify`):
   its aspects against a dense labelling of the sign of det A, every domain's
   injectivity and covering, the share of the workspace in no domain and the
   pose–sibling pairs in a common domain.  ``summary.verified`` is true
   only when every check passes.
"""
from __future__ import annotations

import functools
import hashlib
import json
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy import sparse
from scipy.spatial import cKDTree

from kinematics import (Geometry, det_a, forward_kinematics, inverse_kinematics, normalized_det_a,
                        within_limits, wrap_angle)
from kinematics import _kernels as kernels
from kinematics.inverse import as_poses

from . import _kernels as octree_kernels
from .answers import (AspectSummary, DomainEnumeration, DomainSummary, Gluing, JointSpaceRegion, JointSpaceSummary,
                      OctreeSummary, PoseInfo, SafeRegionSummary, Summary, WorkspaceSummary)
from .domains import glue_sheets, uniqueness_domains
from .growth import aspect_counts_per_component, aspect_of_solutions, grow_labels, same_aspect_siblings
from .joint_space import PINCH_LEVELS, SPECK_SHARE, JointSpace, _drop_specks, build_joint_space
from .labels import label_components, row_mode, union_find_components
from .octree import LinearOctree
from .safe_regions import SafeRegions, safe_regions
from .sheets import adjacent_merges, fragment_merges
from .verify import verify_analysis

__all__ = ["ALGORITHM_VERSION", "DEFAULT_DEPTH", "MAX_DEPTH", "MIN_DEPTH", "Analysis",
           "analysis_key", "build_analysis"]

ALGORITHM_VERSION = "3"
DEFAULT_DEPTH = 7
MIN_DEPTH = 4
MAX_DEPTH = 8
_START_DEPTH = 3
# Nearest inside leaves searched for a point label on a boundary leaf, and
# for the few poses none of those fits.
_NEIGHBOURS = 64
_FAR_NEIGHBOURS = 2048
# Face steps through leaves of no aspect within which two aspects of one sign are taken as pinched apart.
_PINCH_HOPS = 8

OUTSIDE, INSIDE, STRADDLE = 0, 1, 2

Progress = Callable[[float, str], None]

_CORNER_SIGNS = np.array([[(c >> a) & 1 for a in range(3)] for c in range(8)], dtype=float) * 2 - 1


def analysis_key(geometry: Geometry, depth: int) -> str:
    """Content hash of (geometry, depth, algorithm version)."""
    text = json.dumps([geometry.fingerprint(), int(depth), ALGORITHM_VERSION])
    return hashlib.sha256(text.encode()).hexdigest()


def check_depth(depth) -> int:
    """Validate an octree depth."""
    if isinstance(depth, bool) or not isinstance(depth, (int, np.integer)):
        raise ValueError("depth must be an integer")
    if not MIN_DEPTH <= depth <= MAX_DEPTH:
        raise ValueError(f"depth must be between {MIN_DEPTH} and {MAX_DEPTH}")
    return int(depth)


def workspace_box(geometry: Geometry):
    """Root box of the workspace octree: positions from the geometry, phi in [-pi, pi)."""
    lower, upper = geometry.position_box()
    return np.array([lower[0], lower[1], -np.pi]), np.array([upper[0], upper[1], np.pi])


def _workspace_status(geometry, centres, half_sizes):
    """Leg-limit status of cells (OUTSIDE, INSIDE, STRADDLE), int8 (m,): IK at the centre +- the rigorous bound.

    A compiled kernel of ``inverse_kinematics`` and
    :func:`~octree_store.joint_space.leg_variation` fused, without their
    temporaries.
    """
    return kernels.workspace_status(*kernels.geometry_arrays(geometry), geometry.platform_radii,
                                    geometry.rho_min, geometry.rho_max, np.ascontiguousarray(centres, dtype=float),
                                    np.ascontiguousarray(half_sizes, dtype=float))


def det_sign_over_cells(geometry, centres, half_sizes):
    """Sign of ``det A`` over cells: +-1 where the centre and corners agree, else 0, int8 shape (m,)."""
    return kernels.cell_det_signs(*kernels.geometry_arrays(geometry), np.ascontiguousarray(centres, dtype=float),
                                  np.ascontiguousarray(half_sizes, dtype=float), _CORNER_SIGNS)


# The 3x3x3 lattice of a cell (corners, edge and face midpoints, centre) holds
# the corners of all eight children: index of child k's corner j in it.
_LATTICE = np.array([[i, j, k] for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)], dtype=float)
_CHILD_CORNERS = np.array([[int(np.nonzero((_LATTICE == (c + d) / 2).all(axis=1))[0][0]) for d in _CORNER_SIGNS]
                           for c in _CORNER_SIGNS])


def _straddling_children(geometry, centres, half):
    """The children of cells over which ``det A`` may change sign.

    Equivalent to :func:`det_sign_over_cells` on the eight children, with the
    corners the children share evaluated once (35 evaluations, not 72).
    """
    straddle = kernels.straddling_children(*kernels.geometry_arrays(geometry), np.ascontiguousarray(centres),
                                           np.ascontiguousarray(half), _LATTICE, _CHILD_CORNERS, _CORNER_SIGNS)
    # Only the kept children are built: at depth 8 all eight would take gigabytes.
    cell, child = np.nonzero(straddle)
    half = half[cell] / 2
    return centres[cell] + _CORNER_SIGNS[child] * half, half


class _Workspace:
    """Refinement of the workspace octree, carrying per-leaf labels across splits."""

    def __init__(self, geometry, depth):
        self.geometry = geometry
        self.depth = depth
        lower, upper = workspace_box(geometry)
        self.tree = LinearOctree.uniform(lower, upper, _START_DEPTH, periodic=(False, False, True),
                                         max_depth=depth + PINCH_LEVELS)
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
        workspace = _workspace_status(self.geometry, centres, half)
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
        tree = space.tree
        # Inverse kinematics and location fused: the nine joint vectors per cell are never stored.
        label, deepest = octree_kernels.cell_components(
            *kernels.geometry_arrays(self.geometry), np.ascontiguousarray(centres), np.ascontiguousarray(half),
            _CORNER_SIGNS, tree.lower, tree.upper, tree.keys, tree.levels, tree.max_depth, space.component)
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
        for _ in range(PINCH_LEVELS):
            split = self._aspect_pinches()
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
        return _drop_specks(aspect, self.tree.volumes(), SPECK_SHARE)

    def _aspect_pinches(self):
        """Leaves at the depth limit that may cut one sign region of det A into several aspects.

        A leaf over which det A changes sign, or that straddles the
        workspace boundary, belongs to no aspect; at the depth limit a band
        of such leaves can cut a thin neck of one sign region (where the
        singular surface runs close to the workspace boundary).  The leaves
        of that band within ``_PINCH_HOPS`` face steps of two aspects of one
        sign are split, up to ``PINCH_LEVELS`` more times: the pieces then
        join through the decided children, or stay apart because the sign
        really changes between them.
        """
        pairs = self.face_pairs()
        aspect = self.aspects(pairs)
        sign = _first_of(aspect, self.state["sign"].astype(np.int64))
        gap = (self.state["workspace"] != OUTSIDE) & (aspect < 0)
        pinched = np.zeros(self.tree.n_leaves, bool)
        # Steps into or within the gap only: reach spreads from an aspect through gap leaves.
        into_gap = gap[pairs[:, 0]] | gap[pairs[:, 1]]
        step = sparse.coo_matrix((np.ones(2 * into_gap.sum()), (np.concatenate([pairs[into_gap, 0], pairs[into_gap, 1]]),
                                                                  np.concatenate([pairs[into_gap, 1], pairs[into_gap, 0]]))),
                                 shape=(self.tree.n_leaves,) * 2).tocsr()
        for s in (-1, 1):
            pieces = np.flatnonzero(sign == s)
            if len(pieces) < 2:
                continue
            reach = (aspect[:, None] == pieces[None, :]).astype(float)
            for _ in range(_PINCH_HOPS):
                reach = np.maximum(reach, (step @ reach > 0) * gap[:, None])
            pinched |= gap & ((reach > 0).sum(axis=1) >= 2)
        # Splitting a sign-definite inside leaf (a speck of an aspect) changes nothing.
        undecided = (self.state["workspace"] == STRADDLE) | (self.state["sign"] == 0)
        return pinched & undecided & (self.tree.levels < self.tree.max_depth)

    def singular_cells(self, extra_levels=2):
        """Finest cells that may hold singular poses, split ``extra_levels`` more times.

        Splitting the straddling leaves further before mapping them to the
        joint space shrinks the rigorous bound, hence the thickness of the
        marked singular image; only the sub-cells that still straddle are kept.
        """
        s = self.state
        leaves = np.nonzero((s["sign"] == 0) & (s["workspace"] != OUTSIDE))[0]
        centres = self.tree.centers()[leaves]
        half = self.tree.half_sizes()[leaves]
        for _ in range(extra_levels):
            centres, half = _straddling_children(self.geometry, centres, half)
        return centres, half, len(leaves)

    def set_joint_space(self, joint_space):
        self.joint_space = joint_space
        # The leg-limit status and the sign of det A do not depend on the joint space.
        self.state.update(self._components(self.tree.centers(), self.tree.half_sizes(), self.state["workspace"],
                                           self.state["sign"]))


@dataclass
class Analysis:
    """A labelled analysis of one manipulator at one depth.

    Attributes
    ----------
    geometry : Geometry
    depth : int
    summary : Summary
        None only while :func:`build_analysis` builds it.
    tree : LinearOctree
        The workspace octree over ``(x, y, phi)``.
    labels : dict of arrays, shape (m,)
        Per workspace leaf: ``workspace`` status (0 out, 1 in, 2 straddle),
        ``sign`` of det A (0 if it changes), ``component`` (workspace
        component), ``aspect``, ``basic_component`` and ``basic_region``
        (-1 where unlabelled).
    joint_space : JointSpace
    regions : dict of arrays, shape (r,)
        Per basic region: ``aspect``, ``basic_component``, ``volume``.
    membership : array of bool, shape (d, r)
        ``membership[k, j]``: basic region j belongs to uniqueness domain k.
    glue : array of int, shape (e, 2)
        Glued pairs of basic regions.
    aspect_counts : array of int, shape (c, a)
        FK solutions of each basic component in each aspect.
    """

    geometry: Geometry
    depth: int
    summary: Summary | None
    tree: LinearOctree
    labels: dict
    joint_space: JointSpace
    regions: dict
    membership: np.ndarray
    glue: np.ndarray
    aspect_counts: np.ndarray

    @property
    def key(self) -> str:
        return analysis_key(self.geometry, self.depth)

    @functools.cached_property
    def aspect_signs(self):
        """Sign of det A on each aspect, shape (a,)."""
        return _first_of(self.labels["aspect"], self.labels["sign"].astype(np.int64))

    @functools.cached_property
    def safe_regions(self) -> SafeRegions:
        """The safe regions (:mod:`octree_store.safe_regions`), from the regions and the gluing.

        A pure function of stored arrays, so it is recomputed on load, not
        stored.  Computed on first use: the build classifies poses only once
        the regions and the gluing are final (in the verification).
        """
        js = self.joint_space
        component_volume = np.bincount(np.maximum(js.component, 0), weights=js.tree.volumes() * (js.component >= 0),
                                       minlength=js.n_components)
        sheet, partial = _sheets(self.regions, self.aspect_counts)
        return safe_regions(self.regions["aspect"], self.regions["basic_component"], self.glue,
                            self.regions["volume"], component_volume, eligible=sheet & ~partial)

    @functools.cached_property
    def _holds_several_sheets(self):
        """Whether each basic region stands for several sheets: fewer regions than FK solutions over its component."""
        aspect, component = self.regions["aspect"], self.regions["basic_component"]
        group = aspect * (len(self.aspect_counts) + 1) + component
        _, inverse, size = np.unique(group, return_inverse=True, return_counts=True)
        return size[inverse] < self.aspect_counts[component, aspect]

    def locate(self, poses):
        """Workspace leaf of each pose, shape (n,)."""
        return self.tree.locate(as_poses(poses))

    def classify_arrays(self, poses, *, fk=None):
        """Labels of each pose, as arrays of shape (n,) (region ids -1 where none).

        Parameters
        ----------
        poses : array, shape (n, 3)
        fk : ForwardSolutions, optional
            The forward kinematics of the poses' joint vectors, row i for
            pose i, when the caller already has it (it is solved otherwise).

        Returns
        -------
        dict with ``pose (n, 3)``, ``joints (n, 3)``, ``in_workspace``,
        ``det_a``, ``component``, ``aspect``, ``basic_region``,
        ``on_boundary``, ``domains (n, d)`` and ``safe_regions (n, s)`` bool.
        """
        poses = as_poses(poses).copy()
        poses[:, 2] = (poses[:, 2] + np.pi) % (2 * np.pi) - np.pi
        joints = inverse_kinematics(self.geometry, poses)
        inside = within_limits(self.geometry, joints)
        leaf = self.tree.locate(poses)
        found = inside & (leaf >= 0)
        safe = np.maximum(leaf, 0)
        labels = {name: np.where(found, self.labels[name][safe], -1)
                  for name in ("component", "aspect", "basic_region")}
        certified = found & (labels["basic_region"] >= 0)
        index = np.nonzero(inside)[0]
        if len(index):
            self._check_with_siblings(poses[index], joints[index], index, labels, certified,
                                      None if fk is None else fk.take(index))
        region = labels["basic_region"]
        domains = np.zeros((len(poses), len(self.membership)), bool)
        has_region = region >= 0
        domains[has_region] = self.membership[:, region[has_region]].T
        in_safe = np.zeros((len(poses), len(self.safe_regions.membership)), bool)
        in_safe[has_region] = self.safe_regions.membership[:, region[has_region]].T
        return {
            "pose": poses, "joints": joints, "in_workspace": inside,
            "det_a": det_a(self.geometry, poses), "component": labels["component"],
            "aspect": labels["aspect"], "basic_region": region,
            "on_boundary": inside & ~certified, "domains": domains, "safe_regions": in_safe,
        }

    def classify(self, poses) -> list[PoseInfo]:
        """The contract's PoseInfo of each pose."""
        arrays = self.classify_arrays(poses)
        return [PoseInfo.from_arrays(arrays, i) for i in range(len(arrays["pose"]))]


    def region_at(self, poses):
        """Basic region of each pose, shape (n,): its leaf's, or a point label on boundary leaves."""
        return self.classify_arrays(poses)["basic_region"]

    @functools.cached_property
    def _nearest_leaves(self):
        """KD-tree over the centres of the inside leaves, in the planning metric, phi periodic.

        (tree, inside leaf ids, metric scale, lower corner of the octree)
        """
        inside = np.nonzero(self.labels["workspace"] == INSIDE)[0]
        scale = np.array([1.0, 1.0, self.geometry.characteristic_length])
        lower, upper = self.tree.lower, self.tree.upper
        points = (self.tree.centers()[inside] - lower) * scale
        # x and y are not periodic: a box twice their extent never wraps a neighbour.
        box = (upper - lower) * scale * np.array([2.0, 2.0, 1.0])
        return cKDTree(points, boxsize=box), inside, scale, lower

    @functools.cached_property
    def planning_graph(self):
        """The planning graph (:class:`octree_store.planning.graph.PlanningGraph`), built on first use.

        It lives as long as the analysis, so whatever bounds the loaded
        analyses (the service's analysis cache, ``cache_size``) bounds the
        graphs.
        """
        from .planning.graph import PlanningGraph  # the planner reads analyses, not the reverse
        return PlanningGraph(self)

    def _check_with_siblings(self, poses, joints, index, labels, certified, fk=None):
        """Check leaf labels against the pose's FK siblings; label the rest point by point.

        All FK solutions of one joint vector lie over one basic component, so
        the component of the siblings' regions names the pose's component,
        even on the marked image where the joint octree cannot.  With the
        pose's own count ``n(X)`` of same-aspect solutions, this decides
        which side of a characteristic surface a pose in a straddling leaf
        is on.  A leaf label that disagrees is replaced by a point label:
        the nearest basic region of the pose's aspect, over its component,
        whose count is ``n(X)``.  ``labels`` and ``certified`` are updated
        in place at ``index``.  ``fk``, when given, is the forward kinematics
        of ``joints``, so that a caller that already solved it does not solve it
        again.  The nearest inside leaves are looked up only for the poses
        that need a point label.
        """
        near = _NearestLeaves(self, poses)
        sign = np.sign(normalized_det_a(self.geometry, poses)).astype(np.int64)
        aspect = labels["aspect"][index]
        rows = np.nonzero(aspect < 0)[0]
        aspect_of = self.labels["aspect"][near.of(rows)]
        aspect[rows] = _first_match(aspect_of, (aspect_of >= 0) & (self.labels["sign"][near.of(rows)]
                                                                   == sign[rows, None]))
        leaf_component = labels["component"][index]
        rows = np.nonzero(leaf_component < 0)[0]
        component_of = self.labels["component"][near.of(rows)]
        leaf_component[rows] = _first_match(component_of, component_of >= 0)
        labels["component"][index] = leaf_component
        labels["aspect"][index] = aspect

        if fk is None:
            fk = forward_kinematics(self.geometry, joints)
        delta = fk.poses - poses[:, None, :]
        delta[..., 2] = wrap_angle(delta[..., 2])
        distance = np.where(fk.valid, np.linalg.norm(np.nan_to_num(delta, nan=1e9), axis=2), np.inf)
        itself = np.argmin(distance, axis=1)
        others = fk.valid.copy()
        others[np.arange(len(poses)), itself] = False
        solution_leaf = np.full(fk.valid.shape, -1)
        solution_leaf[fk.valid] = self.tree.locate(fk.poses[fk.valid])
        safe = np.maximum(solution_leaf, 0)
        solution_aspect = np.full(fk.valid.shape, -1)
        signs = self.aspect_signs
        solution_aspect[fk.valid] = aspect_of_solutions(self.tree, self.labels["aspect"], signs,
                                                        fk.poses[fk.valid], fk.det_a[fk.valid])
        same_aspect = fk.valid & (solution_aspect == aspect[:, None])
        same_aspect[np.arange(len(poses)), itself] = fk.valid[np.arange(len(poses)), itself]
        n = same_aspect.sum(axis=1)
        sibling_region = np.where(others & (solution_leaf >= 0), self.labels["basic_region"][safe], -1)
        sibling_component = np.where(sibling_region >= 0,
                                     self.regions["basic_component"][np.maximum(sibling_region, 0)], -1)
        # Only a component whose count in the aspect is n(X) can hold the pose:
        # a sibling on the wrong side of a characteristic surface says otherwise.
        possible = (sibling_component >= 0) & (aspect[:, None] >= 0)
        possible[possible] = (self.aspect_counts[sibling_component[possible],
                                                 np.broadcast_to(aspect[:, None], possible.shape)[possible]]
                              == np.broadcast_to(n[:, None], possible.shape)[possible])
        component = row_mode(np.where(possible, sibling_component, -1))
        component = np.where(component >= 0, component, self.joint_space.component_near(joints, fk.count))

        region = labels["basic_region"][index]
        has = region >= 0
        safe_region = np.maximum(region, 0)
        region_aspect = self.regions["aspect"][safe_region]
        region_component = self.regions["basic_component"][safe_region]
        # A fragment left unjoined covers only part of its component and is
        # in no domain: its poses take the point label of the nearest sheet.
        sheet = self.regions.get("sheet", np.ones(len(self.regions["volume"]), bool))
        agree = (has & sheet[safe_region] & (region_aspect == aspect)
                 & (self.aspect_counts[region_component, region_aspect] == n)
                 & ((component < 0) | (region_component == component)))
        certified[index] &= agree

        # Same-aspect solutions of one joint vector lie in distinct sheets: a
        # point label is never the region of a labelled same-aspect sibling,
        # unless that region holds several sheets the octree did not resolve.
        exclusive = same_aspect & others & (sibling_region >= 0)
        exclusive[exclusive] = ~self._holds_several_sheets[sibling_region[exclusive]]
        excluded = np.where(exclusive, sibling_region, -1)
        fit = np.full(len(poses), -1, dtype=np.int64)
        rows = np.nonzero(~agree & (aspect >= 0))[0]
        fit[rows] = self._point_label(near.of(rows), aspect[rows], n[rows], component[rows], excluded[rows], sheet)
        # Near a thin sheet the nearest leaves can all belong to its neighbours:
        # where the pose's component is known, look further.
        again = np.flatnonzero((fit < 0) & (aspect >= 0) & (component >= 0) & ~agree)
        if len(again):
            fit[again] = self._point_label(self._nearest(poses[again], _FAR_NEIGHBOURS), aspect[again], n[again],
                                           component[again], excluded[again], sheet)
        labels["basic_region"][index] = np.where(agree, region, fit)

    def _point_label(self, near, aspect, n, component, excluded, sheet):
        """The first of the ``near`` leaves whose region fits the pose, -1 where none does.

        Parameters
        ----------
        near : array of int, shape (k, q)
            Leaves, nearest first.
        aspect, n, component : array of int, shape (k,)
            The pose's aspect, same-aspect FK count and basic component (-1 if unknown).
        excluded : array of int, shape (k, s)
            Regions the pose cannot be in (its siblings'), -1 for none.
        sheet : array of bool, shape (r,)

        Returns
        -------
        region : array of int, shape (k,)
        """
        candidate = self.labels["basic_region"][near]
        safe = np.maximum(candidate, 0)
        cand_aspect = self.regions["aspect"][safe]
        cand_component = self.regions["basic_component"][safe]
        cand_count = self.aspect_counts[cand_component, cand_aspect]
        fits = ((candidate >= 0) & sheet[safe] & (cand_aspect == aspect[:, None]) & (cand_count == n[:, None])
                & ((component[:, None] < 0) | (cand_component == component[:, None]))
                & ~(candidate[:, :, None] == excluded[:, None, :]).any(axis=2))
        return _first_match(candidate, fits)

    def _nearest(self, poses, count=_NEIGHBOURS):
        """The ``count`` nearest inside leaves of each pose, shape (n, count), nearest first."""
        tree, inside, scale, lower = self._nearest_leaves
        _, near = tree.query((poses - lower) * scale, k=min(count, len(inside)))
        return inside[near.reshape(len(poses), -1)]

    def to_arrays(self):
        arrays = {f"ws_{k}": v for k, v in self.tree.to_arrays().items()}
        arrays.update({f"label_{k}": v for k, v in self.labels.items()})
        arrays.update({f"js_{k}": v for k, v in self.joint_space.to_arrays().items()})
        arrays.update({f"region_{k}": v for k, v in self.regions.items()})
        arrays["membership"] = self.membership
        arrays["glue"] = self.glue
        arrays["aspect_counts"] = self.aspect_counts
        return arrays

    @classmethod
    def from_arrays(cls, geometry, depth, summary, arrays):
        def part(prefix):
            return {k[len(prefix):]: v for k, v in arrays.items() if k.startswith(prefix)}

        return cls(
            geometry=geometry, depth=depth, summary=summary,
            tree=LinearOctree.from_arrays(part("ws_")), labels=part("label_"),
            joint_space=JointSpace.from_arrays(geometry, depth, part("js_")),
            regions=part("region_"), membership=np.asarray(arrays["membership"], bool),
            glue=np.asarray(arrays["glue"]), aspect_counts=np.asarray(arrays["aspect_counts"]),
        )


class _NearestLeaves:
    """The nearest inside leaves of each of some poses (:meth:`Analysis._nearest`), looked up on demand once."""

    def __init__(self, analysis, poses):
        self.analysis, self.poses = analysis, poses
        k = min(_NEIGHBOURS, len(analysis._nearest_leaves[1]))
        self.near = np.empty((len(poses), k), dtype=np.int64)
        self.known = np.zeros(len(poses), bool)

    def of(self, rows):
        """The nearest leaves of the poses ``rows``, shape (len(rows), k), nearest first."""
        missing = rows[~self.known[rows]]
        if len(missing):
            self.near[missing] = self.analysis._nearest(self.poses[missing])
            self.known[missing] = True
        return self.near[rows]


def _first_match(values, mask):
    """First value along axis 1 where mask holds, -1 where it never does."""
    index = np.argmax(mask, axis=1)
    return np.where(mask.any(axis=1), values[np.arange(len(values)), index], -1)


def _renumber(labels, weights, groups=None):
    """Renumber labels >= 0 by (group, decreasing weight); -1 stays."""
    valid = labels >= 0
    count = int(labels.max()) + 1 if valid.any() else 0
    total = np.bincount(labels[valid], weights=weights[valid], minlength=count)
    group = np.zeros(count) if groups is None else groups
    order = np.lexsort((-total, group))
    new = np.empty(count, dtype=np.int64)
    new[order] = np.arange(count)
    out = np.full(labels.shape, -1, dtype=np.int64)
    out[valid] = new[labels[valid]]
    return out, total[order]


def _first_of(labels, values):
    """Value at the first node of each label (the value is constant on a label)."""
    count = int(labels.max()) + 1 if (labels >= 0).any() else 0
    out = np.zeros(count, dtype=values.dtype)
    valid = labels >= 0
    out[labels[valid]] = values[valid]
    return out


def build_analysis(geometry: Geometry, depth: int = DEFAULT_DEPTH, progress: Progress | None = None,
                   *, seed: int | None = None) -> Analysis:
    """Build and verify the analysis of a manipulator.

    Parameters
    ----------
    geometry : Geometry
    depth : int
        Maximum octree depth, in ``[MIN_DEPTH, MAX_DEPTH]``.
    progress : callable(fraction, stage), optional
        Called as the build goes, with fraction in [0, 1].
    seed : int, optional
        Seed of the sampling; by default derived from the analysis key, so
        a build is reproducible.

    Returns
    -------
    Analysis
    """
    depth = check_depth(depth)
    report = progress or (lambda fraction, stage: None)
    started = time.perf_counter()
    if seed is None:
        seed = int(analysis_key(geometry, depth)[:12], 16)
    rng = np.random.default_rng(seed)

    report(0.0, "workspace and singular surface")
    workspace = _Workspace(geometry, depth)
    workspace.refine()
    report(0.25, "singular image in joint space")
    known_singular = -1
    # Cells split in the second pass may reveal singular cells the first
    # pass missed; their image must be marked too, so repeat until stable.
    for _ in range(3):
        centres, half, n_singular = workspace.singular_cells()
        if n_singular == known_singular:
            break
        known_singular = n_singular
        joint_space = build_joint_space(geometry, depth, centres, half,
                                        functools.partial(_straddling_children, geometry), rng=rng)
        workspace.set_joint_space(joint_space)
        report(0.4, "basic regions")
        workspace.refine()
    tree, state = workspace.tree, workspace.state

    report(0.55, "labels")
    pairs = workspace.face_pairs()
    volumes = tree.volumes()
    inside = state["workspace"] == INSIDE
    component = _drop_specks(label_components(tree.n_leaves, pairs, mask=inside), volumes, SPECK_SHARE)
    component, component_volume = _renumber(component, volumes)
    aspect, aspect_volume = _renumber(workspace.aspects(pairs), volumes)
    in_aspect = aspect >= 0
    aspect_sign = _first_of(aspect, state["sign"].astype(np.int64))
    regular = in_aspect & (state["component"] >= 0)
    report(0.6, "growing basic regions")
    counts = aspect_counts_per_component(geometry, joint_space, tree, aspect, aspect_sign, rng)
    region, basic_component, grown, siblings = _grow_pieces(geometry, tree, pairs, state, aspect, aspect_sign,
                                                            counts, regular, in_aspect)
    labelled = basic_component >= 0
    if not labelled.any():
        raise ValueError(f"depth {depth} is too coarse for this manipulator: no cell lies inside one "
                         f"basic region; use depth {depth + 1} or more")
    region_aspect = _first_of(region, aspect)
    region_component = _first_of(region, basic_component)
    region, region_volume = _renumber(region, volumes, groups=region_aspect * 10**6 + region_component)
    region_aspect = _first_of(region, aspect)
    region_component = _first_of(region, basic_component)
    labels = {"workspace": state["workspace"], "sign": state["sign"], "component": component,
              "aspect": aspect, "basic_component": basic_component,
              "basic_region": region}
    regions = {"aspect": region_aspect, "basic_component": region_component, "volume": region_volume}

    analysis = Analysis(geometry=geometry, depth=depth, summary=None, tree=tree, labels=labels,
                        joint_space=joint_space, regions=regions,
                        membership=np.zeros((0, len(region_volume)), bool), glue=np.zeros((0, 2), np.int64),
                        aspect_counts=counts)

    pieces = adjacent_merges(analysis, pairs, rng)
    if len(pieces):
        _merge_regions(analysis, pieces, np.zeros((0, 2), np.int64))
    fragments, fragment_report = fragment_merges(analysis, counts, rng)
    if len(fragments):
        _merge_regions(analysis, fragments, np.zeros((0, 2), np.int64))
    fragment_report["contested_cells"] = _unlabel_contested(analysis, grown, siblings)
    _merge_regions(analysis, np.zeros((0, 2), np.int64), np.zeros((0, 2), np.int64))  # refresh the volumes

    report(0.65, "gluing basic regions")
    glue, same, glue_report = glue_sheets(analysis, rng=rng)
    glue_report.update(fragment_report)
    if len(same):
        glue = _merge_regions(analysis, same, glue)
    analysis.glue = glue
    analysis.regions["sheet"], partial = _sheets(analysis.regions, counts)
    domains = uniqueness_domains(analysis.regions["aspect"], analysis.regions["basic_component"], glue,
                                 sheet=analysis.regions["sheet"], partial=partial)
    analysis.membership = domains.membership
    report(0.8, "verification")
    verification = verify_analysis(analysis, rng=rng, speck_share=SPECK_SHARE)

    analysis.summary = _summary(analysis, component_volume, aspect_volume, aspect_sign, domains,
                                verification, glue_report, time.perf_counter() - started)
    report(1.0, "ready")
    return analysis


def _grow_pieces(geometry, tree, pairs, state, aspect, aspect_sign, counts, regular, in_aspect):
    """Labelled piece and basic component of every aspect cell: regular cells, then grown through the bands.

    The seeds are the connected pieces of regular cells of one aspect over
    one component, and each grown cell keeps its seed's piece: two sheets
    over one component that meet in a band stay apart here, and
    :func:`octree_store.sheets.adjacent_merges` joins the pieces of one sheet.

    Returns
    -------
    piece, basic_component : array of int, shape (m,)
        -1 where no piece reached.
    grown : array of int, shape (g,)
        The band cells growth may have labelled.
    siblings : array, shape (g, 6, 3) and array of bool, shape (g, 6)
        The FK solutions at their centres, and which are same-aspect siblings.
    """
    seeds = label_components(tree.n_leaves, pairs, mask=regular, values=np.stack([aspect, state["component"]], 1))
    seed_aspect, seed_component = _first_of(seeds, aspect), _first_of(seeds, state["component"])
    candidates = np.nonzero(in_aspect & ~regular)[0]
    same_aspect = np.full(tree.n_leaves, -1)
    same_aspect[candidates], solutions, sibling = same_aspect_siblings(
        geometry, tree, aspect, aspect_sign, tree.centers()[candidates], aspect[candidates])

    def accepts(nodes, labels):
        return ((aspect[nodes] == seed_aspect[labels]) & in_aspect[nodes]
                & (same_aspect[nodes] == counts[seed_component[labels], seed_aspect[labels]]))

    piece = grow_labels(pairs, seeds, accepts)
    return piece, np.where(piece >= 0, seed_component[np.maximum(piece, 0)], -1), candidates, (solutions, sibling)


def _unlabel_contested(analysis, grown, siblings):
    """Unlabel the grown cells whose centre has a same-aspect FK sibling in its own basic region.

    A sheet holds one solution of each joint vector, so such a cell was
    reached by growth from the wrong sheet (two sheets of one count meet in
    a band near a fold).  It becomes a boundary leaf; classification then
    gives its poses a point label that avoids their siblings' regions.
    """
    solutions, sibling = siblings
    region = analysis.labels["basic_region"]
    own = region[grown]
    row, slot = np.nonzero(sibling & (own[:, None] >= 0))
    leaf = analysis.tree.locate(solutions[row, slot])
    clash = (leaf >= 0) & (region[np.maximum(leaf, 0)] == own[row])
    contested = grown[np.unique(row[clash])]
    region[contested] = -1
    analysis.labels["basic_component"][contested] = -1
    return len(contested)


def _sheets(regions, counts):
    """Whether each basic region is one of the sheets of its component in its aspect.

    Over a component with ``k`` FK solutions in an aspect the ``k`` largest
    regions are its sheets; any further region is a fragment left unjoined.
    With fewer than ``k`` regions, some region holds several sheets: the
    octree did not resolve them.

    Parameters
    ----------
    regions : dict of arrays, shape (r,)
        ``aspect``, ``basic_component`` and ``volume`` of each region.
    counts : array of int, shape (c, a)
        FK solutions of each basic component in each aspect.

    Returns
    -------
    sheet : array of bool, shape (r,)
    partial : array of bool, shape (r,)
        The regions over a component with fewer than ``k`` regions in their aspect.
    """
    aspect, component, volume = regions["aspect"], regions["basic_component"], regions["volume"]
    order = np.lexsort((-volume, component, aspect))
    group = aspect[order] * (len(counts) + 1) + component[order]
    rank = np.arange(len(order)) - np.searchsorted(group, group)
    expected = counts[component[order], aspect[order]]
    sheet = np.zeros(len(volume), bool)
    sheet[order] = rank < expected
    _, inverse, size = np.unique(group, return_inverse=True, return_counts=True)
    partial = np.zeros(len(volume), bool)
    partial[order] = size[inverse] < expected
    return sheet, partial


def _merge_regions(analysis, same, glue):
    """Merge labelled pieces of one basic region; renumber the regions and the glued pairs."""
    labels, regions = analysis.labels, analysis.regions
    old = labels["basic_region"]
    merged = union_find_components(len(regions["volume"]), same)
    valid = old >= 0
    joined = np.where(valid, merged[np.maximum(old, 0)], -1)
    groups = _first_of(merged, regions["aspect"]) * 10**6 + _first_of(merged, regions["basic_component"])
    region, volume = _renumber(joined, analysis.tree.volumes(), groups=groups)
    old_to_new = np.zeros(len(regions["volume"]), np.int64)
    old_to_new[old[valid]] = region[valid]
    labels["basic_region"] = region
    analysis.regions = {"aspect": _first_of(region, labels["aspect"]),
                        "basic_component": _first_of(region, labels["basic_component"]),
                        "volume": volume}
    glue = np.unique(np.sort(old_to_new[glue], axis=1), axis=0).reshape(-1, 2)
    return glue[glue[:, 0] != glue[:, 1]]


def _summary(analysis, component_volume, aspect_volume, aspect_sign, domains, verification, glue_report,
             seconds) -> Summary:
    """The Summary of a built analysis.

    Parameters
    ----------
    analysis : Analysis
        With its labels, regions, membership and gluing final.
    component_volume, aspect_volume : array of float, shape (c,) and (a,)
        Volume of each workspace component and aspect.
    aspect_sign : array of int, shape (a,)
    domains : Domains
    verification : Verification
    glue_report : dict
        The figures of the gluing and of the fragment merges (:class:`Gluing`'s fields).
    seconds : float
        Build time.
    """
    tree, labels, js = analysis.tree, analysis.labels, analysis.joint_space
    volumes = tree.volumes()
    inside = labels["workspace"] == INSIDE
    straddle = labels["workspace"] == STRADDLE
    # Straddling leaves count by whether their centre is in the workspace.
    centre_in = within_limits(analysis.geometry, inverse_kinematics(analysis.geometry, tree.centers()[straddle]))
    volume = float(volumes[inside].sum() + volumes[straddle][centre_in].sum())
    js_volume = np.bincount(np.maximum(js.component, 0), weights=js.tree.volumes() * (js.component >= 0),
                            minlength=js.n_components)
    solutions, by_count = np.unique(js.solutions, return_inverse=True)
    js_regions = [JointSpaceRegion(solutions=int(k), count=int(count), volume=float(v))
                  for k, count, v in zip(solutions, np.bincount(by_count, minlength=len(solutions)),
                                         np.bincount(by_count, weights=js_volume, minlength=len(solutions)))]
    region_aspect = analysis.regions["aspect"]
    region_component = analysis.regions["basic_component"]
    aspects = []
    for a, (vol, sign) in enumerate(zip(aspect_volume.tolist(), aspect_sign.tolist())):
        mine = region_aspect == a
        sheets = mine & analysis.regions["sheet"]
        sizes = np.bincount(region_component[sheets], minlength=js.n_components)
        aspects.append(AspectSummary(
            id=a, det_sign=int(sign), volume=vol, basic_regions=int(mine.sum()),
            associated_sets=tuple(sorted((int(s) for s in sizes if s > 0), reverse=True)),
            fragments=int((mine & ~sheets).sum()),
            max_solutions=int(sizes.max()) if mine.any() else 0,
            uniqueness_domains=tuple(int(d) for d in np.nonzero(domains.aspect == a)[0])))
    domain_entries = []
    for d in range(len(domains.aspect)):
        members = np.nonzero(analysis.membership[d])[0]
        domain_entries.append(DomainSummary(
            id=d, aspect=int(domains.aspect[d]), volume=float(analysis.regions["volume"][members].sum()),
            basic_regions=tuple(members.tolist()), verification=verification.domains[d]))
    return Summary(
        verified=verification.passed,
        checks=verification.checks,
        workspace=WorkspaceSummary(volume=volume, components=int(len(component_volume)),
                                   dextrous=_dextrous(tree, inside),
                                   component_volumes=tuple(component_volume.tolist())),
        fk_max_solutions=int(js.solutions.max()) if js.n_components else 0,
        joint_space=JointSpaceSummary(regions=tuple(reversed(js_regions)), leaves=int(js.tree.n_leaves),
                                      count_agreement=float(js.agreement.min()) if js.n_components else 1.0),
        aspects=tuple(aspects),
        uniqueness_domains=tuple(domain_entries),
        safe_regions=_safe_region_entries(analysis.safe_regions),
        gluing=Gluing(**glue_report),
        domain_enumeration=DomainEnumeration(**domains.report),
        octree=OctreeSummary(
            depth=analysis.depth, leaves=int(tree.n_leaves),
            boundary_leaves=int((labels["basic_region"] < 0).sum() - (labels["workspace"] == OUTSIDE).sum()),
            build_seconds=round(seconds, 3)),
    )


def _safe_region_entries(safe) -> tuple[SafeRegionSummary, ...]:
    """The summary's ``safe_regions``: one entry per safe region."""
    return tuple(SafeRegionSummary(id=k, aspect=int(safe.aspect[k]), basic_regions=tuple(np.nonzero(row)[0].tolist()),
                                   workspace_volume=float(safe.workspace_volume[k]),
                                   joint_volume=float(safe.joint_volume[k]))
                 for k, row in enumerate(safe.membership))


def _dextrous(tree, inside):
    """Whether every orientation is reached: the inside leaves cover every phi slab."""
    depth = tree.max_depth
    levels = tree.levels[inside].astype(np.int64)
    first = tree.coords[inside, 2] << (depth - levels)
    last = (tree.coords[inside, 2] + 1) << (depth - levels)
    cover = np.zeros(2**depth + 1, dtype=np.int64)
    np.add.at(cover, first, 1)
    np.add.at(cover, last, -1)
    return bool(np.all(np.cumsum(cover)[:-1] > 0))
