"""Gluing basic regions across the singular image, and the uniqueness domains.

Two basic regions (sheets) of one aspect are glued when an FK solution in
one continues into the other along a short joint path that crosses one
patch of the singular image.  The paths run along a joint axis from a
joint leaf next to the marked image, across it, to the first unmarked
voxel beyond.  Only pairs of basic components whose FK counts differ by
exactly two are used: a generic crossing of one fold changes the count by
two, while components that touch only along a curve (where two folds
cross) have equal counts or differ by four and are not adjacent.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kinematics import forward_kinematics, solution_counts, straight_joint_paths, track_assembly_mode

from .joint_space import crossing_rays, length_groups, voxel_edge

__all__ = ["glue_sheets", "uniqueness_domains", "Domains", "DomainCoverage", "domain_coverage"]

_MAX_TRANSVERSALS = 200_000


def _accepted_votes(votes, n_regions, target_component, one_fold):
    """Edges carried by a fair share of the votes from their region towards their component.

    A stray vote (a path that clipped a second fold) must not glue.  Votes
    whose path crosses exactly one fold (``one_fold``: its FK count changes
    once along it) are no strays: two of them for one pair of regions, from
    either side, glue it whatever their share.  A region can continue into
    both sheets of a component across two fold patches, and the smaller patch
    draws a small share of the rays (on the wide base, 4 of 22), which the
    share rule alone rejected; a small component's patch may draw one ray
    from each side.
    """
    if not len(votes):
        return np.zeros((0, 2), np.int64), 0
    edges, counts = np.unique(votes, axis=0, return_counts=True)
    pairs, pair_of_vote = np.unique(np.sort(votes, axis=1), axis=0, return_inverse=True)
    clean_per_pair = np.bincount(pair_of_vote.ravel(), weights=one_fold, minlength=len(pairs))
    clean = clean_per_pair[_rows_in(np.sort(edges, axis=1), pairs)]
    group = edges[:, 0] * (n_regions + 1) + target_component[edges[:, 1]]
    _, inverse = np.unique(group, return_inverse=True)
    totals = np.bincount(inverse, weights=counts)[inverse]
    accepted = ((counts >= 2) & (counts >= 0.2 * totals)) | (clean >= 2)
    return edges[accepted], int(counts[~accepted].sum())


def _rows_in(rows, table):
    """The index in ``table`` (sorted unique rows of int, shape (t, 2)) of each of ``rows`` (shape (n, 2))."""
    width = int(table[:, 1].max(initial=0)) + 1
    return np.searchsorted(table[:, 0] * width + table[:, 1], rows[:, 0] * width + rows[:, 1])


def glue_sheets(geometry, space, tree, basic_region, regions, *, rng):
    """Glued pairs of basic regions, by FK continuation across the singular image.

    Parameters
    ----------
    geometry : Manipulator
    space : JointSpace
    tree : LinearOctree
        The workspace octree.
    basic_region : array of int, shape (m,)
        The basic region of each of its leaves, -1 where none.
    regions : RegionTable
    rng : numpy.random.Generator

    Returns
    -------
    glue : array of int, shape (e, 2)
        Pairs ``(i, j)``, ``i < j``, of basic regions glued across a fold.
    same : array of int, shape (f, 2)
        Pairs of labelled pieces of one basic region, joined by a path that
        crosses no fold (the marked image had cut them apart).
    report : dict
        Counts of rays, tracks, votes and rejected votes.
    """
    rays = crossing_rays(space, rng)
    solutions = space.solutions
    fold = np.abs(solutions[rays.start_component] - solutions[rays.end_component]) == 2
    usable_ray = (fold | rays.constant_count) & (solutions[rays.start_component] > 0)
    start, end = rays.start[usable_ray], rays.end[usable_ray]
    end_component = rays.end_component[usable_ray]
    fk = forward_kinematics(geometry, start)
    ray, slot = np.nonzero(fk.valid)
    poses = fk.poses[ray, slot]
    region = _region_of(tree, basic_region, poses)
    # A start pose in a leaf labelled over another component (a leaf that
    # straddles the singular surface near the start) says nothing of this
    # fold: once rays are cast all along every boundary, such votes add up.
    usable = region >= 0
    usable[usable] &= regions.basic_component[region[usable]] == rays.start_component[usable_ray][ray[usable]]
    ray, poses, region = ray[usable], poses[usable], region[usable]
    # Most rays cross the thin image in a voxel or two: paths grouped by length, each in its own steps.
    group, steps = length_groups(start, end, voxel_edge(geometry, space.depth))
    one_fold = np.zeros(len(start), bool)
    arrived = np.zeros(len(ray), bool)
    final = np.zeros((len(ray), 3))
    for index, points in enumerate(steps.tolist()):
        mine = np.flatnonzero(group == index)
        ray_counts = solution_counts(geometry, straight_joint_paths(start[mine], end[mine], points).reshape(-1, 3))
        one_fold[mine] = np.count_nonzero(np.diff(ray_counts.reshape(len(mine), points), axis=1), axis=1) == 1
        tracks = np.flatnonzero(group[ray] == index)
        tracking = track_assembly_mode(geometry, poses[tracks],
                                       straight_joint_paths(start[ray[tracks]], end[ray[tracks]], points))
        arrived[tracks], final[tracks] = tracking.ok, tracking.final
    final_region = np.full(len(ray), -1)
    final_region[arrived] = _region_of(tree, basic_region, final[arrived])
    target = np.maximum(final_region, 0)
    consistent = ((final_region >= 0) & (regions.aspect[region] == regions.aspect[target])
                  & (regions.basic_component[target] == end_component[ray]))
    votes = np.stack([region[consistent], final_region[consistent]], axis=1)
    edges, rejected = _accepted_votes(votes, len(regions), regions.basic_component,
                                      one_fold[ray[consistent]] & fold[usable_ray][ray[consistent]])
    edges = edges[edges[:, 0] != edges[:, 1]]
    same_component = regions.basic_component[edges[:, 0]] == regions.basic_component[edges[:, 1]]
    glue = np.unique(np.sort(edges[~same_component], axis=1), axis=0).reshape(-1, 2)
    same = np.unique(np.sort(edges[same_component], axis=1), axis=0).reshape(-1, 2)
    report = {
        "rays": int(len(start)), "tracks": int(len(ray)), "arrived": int(arrived.sum()),
        "lost_at_singularity": int((~arrived).sum()),
        "inconsistent": int((arrived & ~consistent).sum()),
        "edges": int(len(glue)), "merged_pieces": int(len(same)), "rejected_votes": rejected,
    }
    return glue.astype(np.int64), same.astype(np.int64), report


def _region_of(tree, basic_region, poses):
    leaf = tree.locate(poses)
    return np.where(leaf >= 0, basic_region[np.maximum(leaf, 0)], -1)


@dataclass(frozen=True)
class Domains:
    """Uniqueness domains.

    Attributes
    ----------
    membership : array of bool, shape (d, r)
    aspect : array of int, shape (d,)
    report : dict
    """

    membership: np.ndarray
    aspect: np.ndarray
    report: dict


class _Capped(Exception):
    """The enumeration of an aspect's connected transversals reached ``_MAX_TRANSVERSALS``."""


def _connected_transversals(nodes, component, adjacency):
    """Every connected set of ``nodes`` with at most one node per component, each once.

    Wernicke's ESU enumeration of the connected induced subgraphs (each set
    grown from its first node in ``nodes``, through neighbours not yet next
    to it), cut where a component would repeat: every set in that branch
    would hold it twice.  Its cost follows the connected sets, not the
    product of the components' region counts, which an aspect of 16
    components with two regions over three of them (the crank-limited
    3-RRR's det A < 0 one) puts above 200 000.

    Raises
    ------
    _Capped
        After ``_MAX_TRANSVERSALS`` sets.
    """
    order = {node: rank for rank, node in enumerate(nodes)}
    found: list[frozenset] = []

    def after(candidates, root):
        """The candidates among ``nodes`` that come after ``root``: the sets grown from it hold no earlier one."""
        return [n for n in candidates if order.get(n, -1) > order[root]]

    def extend(subset, used, extension, closed, root):
        found.append(subset)
        if len(found) >= _MAX_TRANSVERSALS:
            raise _Capped
        extension = list(extension)
        while extension:
            node = extension.pop()
            if component[node] in used:
                continue
            neighbours = adjacency.get(node, set())
            extend(subset | {node}, used | {component[node]}, extension + after(neighbours - closed, root),
                   closed | neighbours | {node}, root)

    for root in nodes:
        neighbours = adjacency.get(root, set())
        extend(frozenset({root}), {component[root]}, after(neighbours, root), neighbours | {root}, root)
    return found


def uniqueness_domains(region_aspect, region_component, glue, sheet=None, partial=None):
    """Maximal connected transversals of the gluing graph (docs/design.md section 3, docs/analysis.md).

    A uniqueness domain takes at most one basic region over each basic
    component of its aspect, such that the chosen regions are connected
    through glued pairs, and is maximal: no region over a further component
    can join it and stay connected.  Where every sheet continues across
    every fold this is one region per reachable component; where a sheet
    dies at every fold around it (the other sheet over its component
    continues instead), the domains through it leave out the components it
    cannot reach, and IK maps them one-to-one onto the rest.

    Parameters
    ----------
    region_aspect, region_component : array of int, shape (r,)
    glue : array of int, shape (e, 2)
    sheet : array of bool, shape (r,), optional
        The regions that may stand for their component; by default all.  A
        fragment of a sheet that the labelling could not join to it covers
        only part of its component, so it must not.
    partial : array of bool, shape (r,), optional
        Regions over a component whose sheets the labelling did not tell
        apart in their aspect (fewer regions than FK solutions there).  They
        are not chosen; each joins the domains it is glued to.

    Returns
    -------
    Domains
    """
    extra = np.zeros(len(region_aspect), bool) if partial is None else np.asarray(partial, bool)
    keep = np.ones(len(region_aspect), bool) if sheet is None else np.asarray(sheet, bool)
    extra_aspect = np.where(keep & extra, region_aspect, -1)
    region_aspect = np.where(keep & ~extra, region_aspect, -1)
    adjacency: dict[int, set[int]] = {}
    for i, j in glue.tolist():
        adjacency.setdefault(i, set()).add(j)
        adjacency.setdefault(j, set()).add(i)
    rows, aspects = [], []
    report = {"transversals": 0, "domains": 0, "capped": False}
    component_of = np.asarray(region_component).tolist()
    for aspect in np.unique(region_aspect[region_aspect >= 0]).tolist():
        mine = np.nonzero(region_aspect == aspect)[0].tolist()
        try:
            transversals = _connected_transversals(mine, component_of, adjacency)
        except _Capped:
            report["capped"] = True
            continue
        report["transversals"] += len(transversals)
        eligible = set(mine)
        over = {c: [r for r in mine if component_of[r] == c] for c in sorted({component_of[r] for r in mine})}
        # A domain's place in itertools.product over each component's regions (none first, then by id):
        # the order, hence the ids, that domains had when they were found that way.
        place = {r: (k, regions.index(r) + 1) for k, regions in enumerate(over.values()) for r in regions}
        found = []
        for chosen in transversals:
            used = {component_of[r] for r in chosen}
            # Maximal: no region over a component left out is glued to the choice.
            if any(n in eligible and component_of[n] not in used for r in chosen for n in adjacency.get(r, ())):
                continue
            key = [0] * len(over)
            for r in chosen:
                key[place[r][0]] = place[r][1]
            found.append((key, chosen))
        # Distinct transversals make distinct keys.
        for _, chosen in sorted(found, key=lambda item: item[0]):
            row = np.zeros(len(region_aspect), bool)
            row[list(chosen)] = True
            attached = [r for r in np.nonzero(extra_aspect == aspect)[0].tolist() if adjacency.get(r, set()) & chosen]
            row[attached] = True
            rows.append(row)
            aspects.append(int(aspect))
    report["domains"] = len(rows)
    membership = np.array(rows, dtype=bool).reshape(len(rows), len(region_aspect))
    return Domains(membership=membership, aspect=np.array(aspects, dtype=np.int64), report=report)


@dataclass(frozen=True)
class DomainCoverage:
    """How much of its aspect's reachable joint image each uniqueness domain covers.

    Attributes
    ----------
    joint_coverage : array of float, shape (d,)
        The share, 0..1, of the aspect's reachable joint image (the basic
        components with FK solutions in the aspect, by volume; the marked
        singular image left out) over which the domain holds a basic region.
    complete : array of bool, shape (d,)
        The domain holds a region over every such component: IK maps it onto
        the whole joint image of its aspect, up to the marked set (the
        paper's uniqueness domain).  A partial domain maps onto part of it.
    """

    joint_coverage: np.ndarray
    complete: np.ndarray


def domain_coverage(membership, region_aspect, region_component, component_volume, aspect_counts):
    """The joint coverage and completeness of each uniqueness domain.

    Parameters
    ----------
    membership : array of bool, shape (d, r)
        ``membership[k, j]``: basic region j belongs to domain k.
    region_aspect, region_component : array of int, shape (r,)
    component_volume : array of float, shape (c,)
        Joint-space volume of each basic component.
    aspect_counts : array of int, shape (c, a)
        FK solutions of each basic component in each aspect: a component is
        reachable from an aspect where its count there is positive.

    Returns
    -------
    DomainCoverage
    """
    membership = np.asarray(membership, bool)
    n_domains, n_components = len(membership), len(component_volume)
    held = np.zeros((n_domains, n_components), bool)
    domain, region = np.nonzero(membership)
    held[domain, region_component[region]] = True
    # A domain's aspect is its regions' (one aspect per domain); an empty domain reaches nothing.
    has_members = membership.any(axis=1)
    aspect = np.zeros(n_domains, np.int64)
    aspect[domain] = region_aspect[region]
    reachable = (np.asarray(aspect_counts)[:, aspect].T > 0) & has_members[:, None]
    volume = np.asarray(component_volume, float)
    reachable_volume = reachable @ volume
    covered_volume = (held & reachable) @ volume
    coverage = np.divide(covered_volume, reachable_volume, out=np.zeros(n_domains), where=reachable_volume > 0)
    complete = has_members & ~(reachable & ~held).any(axis=1)
    return DomainCoverage(joint_coverage=np.clip(coverage, 0.0, 1.0), complete=complete)
