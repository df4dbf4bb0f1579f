"""The analysis of one manipulator at one depth: its labelled octrees, its key, and the queries it answers.

An :class:`Analysis` is a value: :func:`octree_store.build.build_analysis`
builds it (docs/design.md section 3; the stages in :mod:`octree_store.build`),
:meth:`Analysis.from_arrays` loads it, and nothing changes it afterwards.
Its per-leaf labels are a :class:`LeafLabels` and its per-region columns a
:class:`RegionTable`, one documented array per column.  Values derived from
the arrays (the aspects' signs, the safe regions, the classifier's
KD-trees) are computed on first use and kept with it.
"""
from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
from dataclasses import dataclass

import numpy as np

from kinematics import InputError, Manipulator, as_poses

from . import classify
from .answers import PoseInfo, Summary
from .domains import DomainCoverage, domain_coverage
from .growth import NearestAspectLeaves
from .joint_space import JointSpace
from .labels import first_of
from .octree import LinearOctree
from .safe_regions import SafeRegions, safe_regions

__all__ = ["ALGORITHM_VERSION", "DEFAULT_DEPTH", "MAX_DEPTH", "MIN_DEPTH", "Analysis", "LeafLabels", "RegionTable",
           "analysis_key", "check_depth"]

ALGORITHM_VERSION = "18"
DEFAULT_DEPTH = 7
MIN_DEPTH = 4
MAX_DEPTH = 8


SAMPLING_VERSION = "8"
"""The version whose random samples a build draws.  Bumped when the sampling itself changes, not with
every ``ALGORITHM_VERSION``: a fix that changes some geometries' analyses leaves the others' as they were."""


def _content_hash(geometry: Manipulator, depth: int, version: str) -> str:
    text = json.dumps([geometry.fingerprint(), int(depth), version])
    return hashlib.sha256(text.encode()).hexdigest()


def analysis_key(geometry: Manipulator, depth: int) -> str:
    """Content hash of (geometry, depth, algorithm version)."""
    return _content_hash(geometry, depth, ALGORITHM_VERSION)


def sampling_seed(geometry: Manipulator, depth: int) -> int:
    """The seed of a build's samples: from the geometry, the depth and ``SAMPLING_VERSION``."""
    return int(_content_hash(geometry, depth, SAMPLING_VERSION)[:12], 16)


def check_depth(depth) -> int:
    """Validate an octree depth."""
    if isinstance(depth, bool) or not isinstance(depth, (int, np.integer)):
        raise InputError("depth", "depth must be an integer")
    if not MIN_DEPTH <= depth <= MAX_DEPTH:
        raise InputError("depth", f"depth must be between {MIN_DEPTH} and {MAX_DEPTH}")
    return int(depth)


def _columns(table) -> dict[str, np.ndarray]:
    """The columns of a table of arrays, by field name, in field order."""
    return {field.name: getattr(table, field.name) for field in dataclasses.fields(table)}


@dataclass(frozen=True, eq=False)
class LeafLabels:
    """The labels of the workspace octree's leaves: one array per label, row i for leaf i.

    Attributes
    ----------
    workspace : array of int8, shape (m,)
        Leg-limit status over the leaf: 0 outside the workspace, 1 inside
        (:data:`~octree_store.workspace.INSIDE`), 2 straddling its boundary.
    sign : array of int8, shape (m,)
        Sign of ``det A`` over the leaf, 0 where it may change.
    component : array of int, shape (m,)
        Workspace component of the inside leaves, -1 elsewhere.
    aspect : array of int, shape (m,)
        Aspect (a sign-definite connected region), -1 off the aspects.
    basic_component : array of int, shape (m,)
        Basic component of the joint space the leaf maps into, -1 on
        boundary leaves.
    basic_region : array of int, shape (m,)
        Basic region (a row of :class:`RegionTable`), -1 on boundary leaves.
    """

    workspace: np.ndarray
    sign: np.ndarray
    component: np.ndarray
    aspect: np.ndarray
    basic_component: np.ndarray
    basic_region: np.ndarray


def several_sheets(aspect, basic_component, aspect_counts):
    """Whether each basic region stands for several sheets: fewer regions than FK solutions over its component.

    Parameters
    ----------
    aspect, basic_component : array of int, shape (r,)
        Of each region.
    aspect_counts : array of int, shape (c, a)
        FK solutions of each basic component in each aspect.

    Returns
    -------
    array of bool, shape (r,)
    """
    group = aspect * (len(aspect_counts) + 1) + basic_component
    _, inverse, size = np.unique(group, return_inverse=True, return_counts=True)
    return size[inverse] < aspect_counts[basic_component, aspect]


def sheets(aspect, basic_component, volume, aspect_counts):
    """Whether each basic region is one of the sheets of its component in its aspect.

    Over a component with ``k`` FK solutions in an aspect the ``k`` largest
    regions are its sheets; any further region is a fragment left unjoined.

    Parameters
    ----------
    aspect, basic_component : array of int, shape (r,)
    volume : array of float, shape (r,)
    aspect_counts : array of int, shape (c, a)

    Returns
    -------
    array of bool, shape (r,)
    """
    order = np.lexsort((-volume, basic_component, aspect))
    group = aspect[order] * (len(aspect_counts) + 1) + basic_component[order]
    rank = np.arange(len(order)) - np.searchsorted(group, group)
    sheet = np.zeros(len(volume), bool)
    sheet[order] = rank < aspect_counts[basic_component[order], aspect[order]]
    return sheet


@dataclass(frozen=True, eq=False)
class RegionTable:
    """The basic regions of an analysis: one array per column, row j for region j.

    Regions are numbered by aspect, then basic component, then decreasing
    volume.  Build one with :meth:`of`, which derives the last two columns.

    Attributes
    ----------
    aspect : array of int, shape (r,)
        The aspect the region lies in.
    basic_component : array of int, shape (r,)
        The basic component of the joint space it lies over.
    volume : array of float, shape (r,)
        Its volume in ``(x, y, phi)``.
    sheet : array of bool, shape (r,)
        Whether it is a sheet: one of the ``k`` largest regions of its aspect
        over a component with ``k`` FK solutions there.  The others are
        fragments left unjoined, in no uniqueness domain.
    several_sheets : array of bool, shape (r,)
        Whether it may stand for several sheets the octree did not resolve:
        its aspect has fewer than ``k`` regions over its component, and the
        build did not find it to be one sheet whose siblings lie on boundary
        leaves (:func:`octree_store.sheets.single_sheets`).
    """

    aspect: np.ndarray
    basic_component: np.ndarray
    volume: np.ndarray
    sheet: np.ndarray
    several_sheets: np.ndarray

    # The columns an analysis stores.
    STORED = ("aspect", "basic_component", "volume", "sheet", "several_sheets")

    @classmethod
    def of(cls, aspect, basic_component, volume, aspect_counts) -> RegionTable:
        """The table of regions with these columns, over components with these FK counts per aspect (c, a)."""
        return cls(aspect=aspect, basic_component=basic_component, volume=volume,
                   sheet=sheets(aspect, basic_component, volume, aspect_counts),
                   several_sheets=several_sheets(aspect, basic_component, aspect_counts))

    def __len__(self) -> int:
        return len(self.volume)


@dataclass(frozen=True, eq=False)
class Analysis:
    """A labelled analysis of one manipulator at one depth.

    Attributes
    ----------
    geometry : Manipulator
    depth : int
    summary : Summary
        None only on the analysis that :func:`~octree_store.build.build_analysis`
        verifies before it returns the summarised one.
    tree : LinearOctree
        The workspace octree over ``(x, y, phi)``.
    labels : LeafLabels
        The labels of its leaves.
    joint_space : JointSpace
    regions : RegionTable
        The basic regions.
    membership : array of bool, shape (d, r)
        ``membership[k, j]``: basic region j belongs to uniqueness domain k.
    glue : array of int, shape (e, 2)
        Glued pairs of basic regions.
    aspect_counts : array of int, shape (c, a)
        FK solutions of each basic component in each aspect.
    """

    geometry: Manipulator
    depth: int
    summary: Summary | None
    tree: LinearOctree
    labels: LeafLabels
    joint_space: JointSpace
    regions: RegionTable
    membership: np.ndarray
    glue: np.ndarray
    aspect_counts: np.ndarray

    @property
    def key(self) -> str:
        return analysis_key(self.geometry, self.depth)

    @property
    def built_summary(self) -> Summary:
        """:attr:`summary` of an analysis that :func:`~octree_store.build.build_analysis` returned or a store loaded."""
        if self.summary is None:
            raise RuntimeError("this analysis is still being verified: it has no summary yet")
        return self.summary

    @functools.cached_property
    def aspect_signs(self):
        """Sign of det A on each aspect, shape (a,)."""
        return first_of(self.labels.aspect, self.labels.sign.astype(np.int64))

    @functools.cached_property
    def safe_regions(self) -> SafeRegions:
        """The safe regions (:mod:`octree_store.safe_regions`), from the regions and the gluing.

        A pure function of stored arrays, so it is recomputed on load, not
        stored.  Computed on first use: the build classifies poses only once
        the regions and the gluing are final (in the verification).
        """
        regions = self.regions
        return safe_regions(regions.aspect, regions.basic_component, self.glue, regions.volume,
                            self.joint_space.component_volumes(), eligible=regions.sheet & ~regions.several_sheets)

    @functools.cached_property
    def domain_coverage(self) -> DomainCoverage:
        """Each uniqueness domain's share of its aspect's reachable joint image, and whether it is complete.

        A pure function of stored arrays (:func:`octree_store.domains.domain_coverage`), recomputed on load.
        """
        return domain_coverage(self.membership, self.regions.aspect, self.regions.basic_component,
                               self.joint_space.component_volumes(), self.aspect_counts)

    @functools.cached_property
    def aspect_leaves(self) -> NearestAspectLeaves:
        """The nearest aspect leaf of each sign (:class:`octree_store.growth.NearestAspectLeaves`), built on first
        use."""
        return NearestAspectLeaves(self.tree, self.labels.aspect, self.aspect_signs,
                                   self.geometry.characteristic_length)

    @functools.cached_property
    def leaf_index(self) -> classify.LeafIndex:
        """The classifier's nearest-leaf lookups (:class:`octree_store.classify.LeafIndex`), built on first use."""
        return classify.LeafIndex(self.tree, self.labels, self.geometry.characteristic_length)

    def locate(self, poses):
        """Workspace leaf of each pose, shape (n,)."""
        return self.tree.locate(as_poses(poses))

    def classify_arrays(self, poses, *, fk=None):
        """Labels of each pose, as arrays of shape (n,) (region ids -1 where none).

        Each pose is labelled together with the FK solutions of its joint
        vector (:func:`octree_store.classify.classify_arrays`).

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
        ``on_boundary``, ``domains (n, d)``, ``partial_domains (n, d)`` (those of
        the pose's domains that are not complete) and ``safe_regions (n, s)`` bool.
        """
        return classify.classify_arrays(self, poses, fk=fk)

    def classify(self, poses) -> list[PoseInfo]:
        """The contract's PoseInfo of each pose."""
        arrays = self.classify_arrays(poses)
        return [PoseInfo.from_arrays(arrays, i) for i in range(len(arrays["pose"]))]

    def region_at(self, poses):
        """Basic region of each pose, shape (n,): its leaf's, or a point label on boundary leaves."""
        return self.classify_arrays(poses)["basic_region"]

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The arrays an analysis is stored as (:mod:`octree_store.store`), by name."""
        arrays = {f"ws_{k}": v for k, v in self.tree.to_arrays().items()}
        arrays.update({f"label_{k}": v for k, v in _columns(self.labels).items()})
        arrays.update({f"js_{k}": v for k, v in self.joint_space.to_arrays().items()})
        arrays.update({f"region_{k}": getattr(self.regions, k) for k in RegionTable.STORED})
        arrays["membership"] = self.membership
        arrays["glue"] = self.glue
        arrays["aspect_counts"] = self.aspect_counts
        return arrays

    @classmethod
    def from_arrays(cls, geometry, depth, summary, arrays) -> Analysis:
        """The analysis of :meth:`to_arrays`' arrays (a KeyError names a missing one)."""
        def part(prefix):
            return {k[len(prefix):]: v for k, v in arrays.items() if k.startswith(prefix)}

        counts = np.asarray(arrays["aspect_counts"])
        return cls(
            geometry=geometry, depth=depth, summary=summary,
            tree=LinearOctree.from_arrays(part("ws_")),
            labels=LeafLabels(**{field.name: arrays[f"label_{field.name}"]
                                 for field in dataclasses.fields(LeafLabels)}),
            joint_space=JointSpace.from_arrays(geometry, depth, part("js_")),
            regions=RegionTable(**{name: np.asarray(arrays[f"region_{name}"]) for name in RegionTable.STORED}),
            membership=np.asarray(arrays["membership"], bool),
            glue=np.asarray(arrays["glue"]), aspect_counts=counts,
        )
