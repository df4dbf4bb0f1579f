"""Building the analysis of one manipulator (docs/design.md section 3; in full, docs/analysis.md).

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

Each stage takes values and returns new ones (the leaf labels and the
region table are replaced, never edited); the only state is the workspace
refinement's, until its octree is final.
"""
from __future__ import annotations

import dataclasses
import functools
import time
from typing import NamedTuple
from collections.abc import Callable

import numpy as np

from kinematics import Manipulator, NotBuildable

from .analysis import DEFAULT_DEPTH, Analysis, LeafLabels, RegionTable, check_depth, sampling_seed, sheets
from .domains import glue_sheets, uniqueness_domains
from .growth import NearestAspectLeaves, aspect_counts_per_component, grow_labels, same_aspect_siblings
from .joint_space import SPECK_SHARE, build_joint_space
from .labels import drop_specks, first_of, label_components, sorted_unique, union_find_components
from .sheets import SiblingProbes, adjacent_merges, fragment_merges, single_sheets
from .summary import summarize
from .verify import verify_analysis
from .workspace import INSIDE, WorkspaceRefinement, straddling_children

__all__ = ["Progress", "build_analysis"]

# Band cells whose n(X) is solved at once while the basic regions grow.
_GROWTH_CHUNK = 2**17
_NO_PAIRS = np.zeros((0, 2), np.int64)
# Passes of the joint space: a build, then a new marking or a rebuild for the singular cells the workspace's
# refinement with it reveals, at most twice.
_JOINT_SPACE_PASSES = 3
# New singular cells whose image touches at most this share of the marked volume more are marked in the joint
# space as it is (JointSpace.marked_also), not by a rebuild (measured: 1.3e-5 to 7.2e-5 on six geometries).
REMARK_SHARE = 0.01
# The probes of the last sheet test draw from a stream of their own: the build's draws are the same with or without.
_SINGLE_SHEET_SEED = 20261226

Progress = Callable[[float, str], None]


def build_analysis(geometry: Manipulator, depth: int = DEFAULT_DEPTH, progress: Progress | None = None,
                   *, seed: int | None = None) -> Analysis:
    """Build and verify the analysis of a manipulator.

    Parameters
    ----------
    geometry : Manipulator
    depth : int
        Maximum octree depth, in ``[MIN_DEPTH, MAX_DEPTH]``.
    progress : callable(fraction, stage), optional
        Called as the build goes, with fraction in [0, 1].
    seed : int, optional
        Seed of the sampling; by default :func:`~octree_store.analysis.sampling_seed`
        (the geometry, the depth and ``SAMPLING_VERSION``), so a build is reproducible.

    Returns
    -------
    Analysis
    """
    depth = check_depth(depth)
    report = progress or (lambda fraction, stage: None)
    started = time.perf_counter()
    if seed is None:
        seed = sampling_seed(geometry, depth)
    rng = np.random.default_rng(seed)

    workspace, joint_space = _refined_workspace(geometry, depth, rng, report)
    tree = workspace.tree
    report(0.53, "labels")
    pairs = workspace.face_pairs()
    cells = _cell_labels(workspace, pairs)
    report(0.55, "growing basic regions")
    # One lookup of the nearest aspect leaf of a sign for the counts and the growth (its KD-trees built once).
    nearest = NearestAspectLeaves(tree, cells.aspect, cells.aspect_sign, geometry.characteristic_length)
    counts = aspect_counts_per_component(geometry, joint_space, tree, cells.aspect, cells.aspect_sign, nearest, rng)
    labels, regions, sibling_of = _grown_regions(geometry, workspace, pairs, cells, counts, nearest)
    report(0.75, "merging sheets")
    labels, regions, fragment_report = _joined_sheets(geometry, depth, tree, joint_space, pairs, labels, regions,
                                                      counts, sibling_of, rng)

    report(0.81, "gluing basic regions")
    glue, same, glue_report = glue_sheets(geometry, joint_space, tree, labels.basic_region, regions, rng=rng)
    glue_report.update(fragment_report)
    if len(same):
        labels, regions, glue = _merge_regions(tree, labels, regions, counts, same, glue)
    regions = _resolved_sheets(geometry, tree, joint_space, labels, regions)
    domains = uniqueness_domains(regions.aspect, regions.basic_component, glue, sheet=regions.sheet,
                                 partial=regions.several_sheets)
    unverified = Analysis(geometry=geometry, depth=depth, summary=None, tree=tree, labels=labels,
                          joint_space=joint_space, regions=regions, membership=domains.membership, glue=glue,
                          aspect_counts=counts)
    report(0.85, "verification")
    verification = verify_analysis(unverified, rng=rng, speck_share=SPECK_SHARE)
    summary = summarize(unverified, cells.component_volume, cells.aspect_volume, cells.aspect_sign, domains,
                        verification, glue_report, time.perf_counter() - started)
    report(1.0, "ready")
    return dataclasses.replace(unverified, summary=summary)


def _refined_workspace(geometry, depth, rng, report):
    """Steps 1 to 3: the refined workspace octree and the joint space its singular cells mark.

    Returns
    -------
    workspace : WorkspaceRefinement
        Final: its tree and per-leaf state are those of the analysis.
    joint_space : JointSpace
    """
    report(0.0, "workspace and singular surface")
    workspace = WorkspaceRefinement(geometry, depth)
    workspace.refine()
    # The fractions follow each stage's share of a default-depth build's time
    # (measured on the seed), so that elapsed / fraction estimates the whole.
    report(0.07, "singular image in joint space")
    # Cells split once the joint space is known may reveal singular cells
    # the first pass missed.  Their image must be marked too, unless the
    # marked image already holds it (as it usually does): then the joint
    # space stands as built.
    refine_singular = functools.partial(straddling_children, geometry)
    leaves = workspace.singular_leaves()
    joint_space = None
    for attempt in range(_JOINT_SPACE_PASSES):
        known = workspace.leaf_ids(leaves)
        if joint_space is None:
            joint_space = build_joint_space(geometry, depth, *workspace.singular_cells(leaves), refine_singular,
                                            rng=rng)
        workspace.set_joint_space(joint_space)
        report(0.3, "basic regions")
        workspace.refine()
        leaves = workspace.singular_leaves()
        new = leaves[~np.isin(workspace.leaf_ids(leaves), known)]
        if not len(new) or attempt == _JOINT_SPACE_PASSES - 1:
            break
        touched = joint_space.image_touches(*workspace.singular_cells(new), refine_singular)
        if not touched.any():
            break
        # Without certified counts a few leaves more are marked where they are: a rebuild is most of the build
        # (the 3-RRR example's at depth 6: 13 s for one sub-voxel). With them it stays, since it can differ: the
        # second geometry's first pass at depth 7 has a 4-solution piece of volume 0.5 that its rebuild has not,
        # which doubled its domains (6 to 12) when marked in place.
        volumes = joint_space.tree.volumes()
        in_place = (joint_space.free is None
                    and volumes[touched].sum() <= REMARK_SHARE * volumes[joint_space.on_image].sum())
        joint_space = joint_space.marked_also(touched, rng) if in_place else None
    return workspace, joint_space


class CellLabels(NamedTuple):
    """The workspace components and the aspects of the final octree's leaves (step 4's first part)."""

    component: np.ndarray
    """shape (m,): workspace component of each inside leaf, -1 elsewhere (specks dropped)."""
    component_volume: np.ndarray
    """shape (c,)."""
    aspect: np.ndarray
    """shape (m,): aspect of each leaf, -1 off the aspects."""
    aspect_volume: np.ndarray
    """shape (a,)."""
    aspect_sign: np.ndarray
    """shape (a,): the sign of det A on each aspect."""


def _cell_labels(workspace, pairs) -> CellLabels:
    tree, state = workspace.tree, workspace.state
    volumes = tree.volumes()
    inside = state["workspace"] == INSIDE
    component = drop_specks(label_components(tree.n_leaves, pairs, mask=inside), volumes, SPECK_SHARE)
    component, component_volume = _renumber(component, volumes)
    aspect, aspect_volume = _renumber(workspace.aspects(pairs), volumes)
    return CellLabels(component=component, component_volume=component_volume, aspect=aspect,
                      aspect_volume=aspect_volume, aspect_sign=first_of(aspect, state["sign"].astype(np.int64)))


def _grown_regions(geometry, workspace, pairs, cells, counts, nearest):
    """The leaf labels with the grown pieces as basic regions, their table, and the growth's siblings.

    Raises
    ------
    NotBuildable
        When no cell lies inside one basic region: the depth is too coarse.
    """
    tree, state = workspace.tree, workspace.state
    region, basic_component, sibling_of = _grow_pieces(geometry, tree, pairs, state, cells, counts, nearest)
    if not (basic_component >= 0).any():
        depth = workspace.depth
        raise NotBuildable("depth", f"depth {depth} is too coarse for this manipulator: no cell lies inside "
                           f"one basic region; use depth {depth + 1} or more")
    aspect = cells.aspect
    groups = first_of(region, aspect) * 10**6 + first_of(region, basic_component)
    region, region_volume = _renumber(region, tree.volumes(), groups=groups)
    labels = LeafLabels(workspace=state["workspace"], sign=state["sign"], component=cells.component, aspect=aspect,
                        basic_component=basic_component, basic_region=region)
    regions = RegionTable.of(first_of(region, aspect), first_of(region, basic_component), region_volume, counts)
    return labels, regions, sibling_of


def _grow_pieces(geometry, tree, pairs, state, cells, counts, nearest):
    """Labelled piece and basic component of every aspect cell: regular cells, then grown through the bands.

    The seeds are the connected pieces of regular cells of one aspect over
    one component, and each grown cell keeps its seed's piece: two sheets
    over one component that meet in a band stay apart here, and
    :func:`octree_store.sheets.adjacent_merges` joins the pieces of one sheet.

    Returns
    -------
    piece, basic_component : array of int, shape (m,)
        -1 where no piece reached.
    sibling_of : array of int, shape (s,) and array, shape (s, 3)
        The same-aspect FK siblings of the centres of the band cells growth
        offered a label to, and the cell of each.
    """
    aspect, aspect_sign = cells.aspect, cells.aspect_sign
    in_aspect = aspect >= 0
    regular = in_aspect & (state["component"] >= 0)
    seeds = label_components(tree.n_leaves, pairs, mask=regular, values=np.stack([aspect, state["component"]], 1))
    seed_aspect, seed_component = first_of(seeds, aspect), first_of(seeds, state["component"])
    same_aspect = np.full(tree.n_leaves, -1)
    solved = np.zeros(tree.n_leaves, bool)
    grown, siblings = [], []

    def accepts(nodes, labels):
        ok = (aspect[nodes] == seed_aspect[labels]) & in_aspect[nodes]
        # n(X) costs an FK solve, so only the band cells growth reaches pay it.
        fresh = sorted_unique(nodes[ok & ~solved[nodes]])
        # In chunks: the FK tables of a first round's million cells would set a depth-8 build's peak.
        for begin in range(0, len(fresh), _GROWTH_CHUNK):
            chunk = fresh[begin:begin + _GROWTH_CHUNK]
            same_aspect[chunk], row, chunk_siblings = same_aspect_siblings(
                geometry, tree, aspect, aspect_sign, tree.centers(chunk), aspect[chunk], nearest)
            grown.append(chunk[row])
            siblings.append(chunk_siblings)
        solved[fresh] = True
        return ok & (same_aspect[nodes] == counts[seed_component[labels], seed_aspect[labels]])

    piece = grow_labels(pairs, seeds, accepts)
    sibling_of = (np.concatenate(grown), np.concatenate(siblings)) if grown else (np.zeros(0, np.int64),
                                                                                   np.zeros((0, 3)))
    return piece, np.where(piece >= 0, seed_component[np.maximum(piece, 0)], -1), sibling_of


def _joined_sheets(geometry, depth, tree, joint_space, pairs, labels, regions, counts, sibling_of, rng):
    """The grown pieces joined into sheets, the contested and sub-resolution cells unlabelled.

    Returns
    -------
    labels : LeafLabels
    regions : RegionTable
    report : dict
        The fragment figures of :class:`~octree_store.answers.Gluing`.
    """
    probes = SiblingProbes(geometry, tree, joint_space, labels.basic_region, rng)
    pieces = adjacent_merges(labels.basic_region, regions, pairs, probes)
    if len(pieces):
        labels, regions, _ = _merge_regions(tree, labels, regions, counts, pieces, _NO_PAIRS)
    fragments, report = fragment_merges(labels.basic_region, regions, counts, probes)
    if len(fragments):
        labels, regions, _ = _merge_regions(tree, labels, regions, counts, fragments, _NO_PAIRS)
    labels, report["contested_cells"] = _unlabel_contested(tree, labels, sibling_of)
    labels, report["fragments_below_resolution"] = _unlabel_below_resolution(tree, depth, labels, regions, counts)
    # Renumbered without the regions the unlabelling emptied, with their volumes now.
    labels, regions, _ = _merge_regions(tree, labels, regions, counts, _NO_PAIRS, _NO_PAIRS)
    return labels, regions, report


def _resolved_sheets(geometry, tree, joint_space, labels, regions):
    """The final regions, those proved one sheet (:func:`~octree_store.sheets.single_sheets`) no longer partial.

    A region alone over a component of two FK solutions in its aspect,
    whose other sheet lies on boundary leaves only, covers its component
    once: it may be in a uniqueness domain, and a joint vector's second
    solution, point-labelled, must avoid it.
    """
    if not regions.several_sheets.any():
        return regions
    probes = SiblingProbes(geometry, tree, joint_space, labels.basic_region, np.random.default_rng(_SINGLE_SHEET_SEED))
    single = single_sheets(labels.basic_region, regions, probes)
    return dataclasses.replace(regions, several_sheets=regions.several_sheets & ~single)


def _unlabelled(labels, leaves):
    """The labels with ``leaves`` made boundary leaves: no basic region, no basic component."""
    region, component = labels.basic_region.copy(), labels.basic_component.copy()
    region[leaves] = -1
    component[leaves] = -1
    return dataclasses.replace(labels, basic_region=region, basic_component=component)


def _unlabel_contested(tree, labels, sibling_of):
    """Unlabel the grown cells whose centre has a same-aspect FK sibling in its own basic region.

    A sheet holds one solution of each joint vector, so such a cell was
    reached by growth from the wrong sheet (two sheets of one count meet in
    a band near a fold).  It becomes a boundary leaf; classification then
    gives its poses a point label that avoids their siblings' regions.

    Returns
    -------
    labels : LeafLabels
    contested : int
        How many cells were unlabelled.
    """
    cell, sibling = sibling_of
    region = labels.basic_region
    own = region[cell]
    labelled = own >= 0
    cell, sibling, own = cell[labelled], sibling[labelled], own[labelled]
    leaf = tree.locate(sibling)
    clash = (leaf >= 0) & (region[np.maximum(leaf, 0)] == own)
    contested = sorted_unique(cell[clash])
    return _unlabelled(labels, contested), len(contested)


def _unlabel_below_resolution(tree, depth, labels, regions, counts):
    """Unlabel the fragments smaller than one workspace cell at the analysis depth.

    Cells below the depth exist only over the sub-voxels a joint pinch
    cleared, so that the neck has cells of its own.  A piece of them that no
    sheet joined (sealed off by band cells of another count) holds less than
    one cell of the depth's resolution: like any unjoined fragment it stands
    for no component, and its poses take point labels, but it is not
    reported as a fragment the depth failed to join.

    Returns
    -------
    labels : LeafLabels
    fragments : int
        How many fragments were unlabelled.
    """
    region = labels.basic_region
    labelled = region >= 0
    volume = np.bincount(region[labelled], weights=tree.volumes()[labelled], minlength=len(regions))
    sheet = sheets(regions.aspect, regions.basic_component, volume, counts)
    cell = float(np.prod(tree.upper - tree.lower)) / 8**depth
    speck = ~sheet & (volume < cell)
    return _unlabelled(labels, labelled & speck[np.maximum(region, 0)]), int(speck.sum())


def _merge_regions(tree, labels, regions, counts, same, glue):
    """Merge labelled pieces of one basic region; renumber the regions and the glued pairs.

    Parameters
    ----------
    tree : LinearOctree
    labels : LeafLabels
    regions : RegionTable
    counts : array of int, shape (c, a)
        FK solutions of each basic component in each aspect.
    same : array of int, shape (f, 2)
        Pairs of regions that are pieces of one.
    glue : array of int, shape (e, 2)
        Glued pairs of regions.

    Returns
    -------
    labels : LeafLabels
    regions : RegionTable
    glue : array of int, shape (e', 2)
        The glued pairs in the new numbering, distinct, none within one region.
    """
    old = labels.basic_region
    merged = union_find_components(len(regions), same)
    valid = old >= 0
    joined = np.where(valid, merged[np.maximum(old, 0)], -1)
    groups = first_of(merged, regions.aspect) * 10**6 + first_of(merged, regions.basic_component)
    region, volume = _renumber(joined, tree.volumes(), groups=groups)
    old_to_new = np.full(len(regions), -1, dtype=np.int64)
    old_to_new[old[valid]] = region[valid]
    labels = dataclasses.replace(labels, basic_region=region)
    regions = RegionTable.of(first_of(region, labels.aspect), first_of(region, labels.basic_component), volume, counts)
    glue = np.unique(np.sort(old_to_new[glue], axis=1), axis=0).reshape(-1, 2)
    return labels, regions, glue[(glue[:, 0] != glue[:, 1]) & (glue[:, 0] >= 0)]


def _renumber(labels, weights, groups=None):
    """Renumber labels >= 0 by (group, decreasing weight); -1 stays.

    A label without members (every leaf of it unlabelled) gets no number, so
    no empty region is left standing for a component.

    Returns
    -------
    labels : array of int64, shape (m,)
    totals : array of float, shape (k,)
        The weight of each new label.
    """
    valid = labels >= 0
    labelled = labels[valid]
    count = max(int(labelled.max()) + 1 if len(labelled) else 0, 0 if groups is None else len(groups))
    total = np.bincount(labelled, weights=weights[valid], minlength=count)
    members = np.bincount(labelled, minlength=count) > 0
    group = np.zeros(count) if groups is None else groups
    order = np.lexsort((-total, group))
    order = order[members[order]]
    new = np.full(count, -1, dtype=np.int64)
    new[order] = np.arange(len(order))
    out = np.full(labels.shape, -1, dtype=np.int64)
    out[valid] = new[labelled]
    return out, total[order]
