"""Joining the fragments of one basic region, by the defining property of a sheet.

Over a basic component ``C`` with ``k`` FK solutions in an aspect, the aspect
holds exactly ``k`` basic regions (sheets), and every joint vector of ``C`` has
exactly one solution in each.  The labelling can cut a sheet into fragments
(a band of boundary leaves across a narrow part).  Two fragments that hold
solutions of one joint vector are different sheets; so when the ``k`` largest
fragments are the sheets, a smaller fragment that shares joint vectors with
all of them but one is a piece of that one.
"""
from __future__ import annotations

import numpy as np

from kinematics import forward_kinematics, inverse_kinematics

from .sampling import points_in_leaves, sample_per_group

__all__ = ["SINGLE_SHEET_JOINTS", "SiblingProbes", "adjacent_merges", "fragment_merges", "single_sheets"]

_SAMPLES_PER_COMPONENT = 400
_SAMPLES_PER_REGION = 64
SINGLE_SHEET_JOINTS = 100
"""Joint vectors of its component that must meet a region, each once, for :func:`single_sheets` to call it one sheet."""


def _probe_joints(geometry, tree, space, basic_region, rng):
    """Joint vectors that meet every sheet and fragment.

    Uniform points of each basic component, and the joint values of points
    drawn in each basic region: a small fragment may lie over a sliver of
    its component that the first kind misses.

    Returns
    -------
    joints : array, shape (m, 3)
    """
    in_component = np.nonzero(space.component >= 0)[0]
    in_component = in_component[sample_per_group(space.component[in_component], space.tree.volumes()[in_component],
                                                 _SAMPLES_PER_COMPONENT, rng)]
    in_region = np.nonzero(basic_region >= 0)[0]
    in_region = in_region[sample_per_group(basic_region[in_region], tree.volumes()[in_region],
                                           _SAMPLES_PER_REGION, rng)]
    return np.concatenate([points_in_leaves(space.tree, in_component, rng),
                           inverse_kinematics(geometry, points_in_leaves(tree, in_region, rng))])


class SiblingProbes:
    """FK solutions of joint vectors that meet every sheet and fragment, located in the workspace octree.

    Merging pieces changes only the region each leaf carries, so one set of
    probes, solved and located once, serves every merge step.

    Parameters
    ----------
    geometry : Manipulator
    tree : LinearOctree
        The workspace octree.
    space : JointSpace
    basic_region : array of int, shape (m,)
        The labelled piece of each workspace leaf, -1 where none.
    rng : numpy.random.Generator
    """

    def __init__(self, geometry, tree, space, basic_region, rng):
        joints = _probe_joints(geometry, tree, space, basic_region, rng)
        fk = forward_kinematics(geometry, joints)
        self.sample, slot = np.nonzero(fk.valid)
        self.joint_component = space.component_of(joints)[self.sample]
        self.leaf = tree.locate(fk.poses[self.sample, slot])

    def over_own_components(self, basic_region, regions):
        """The solutions whose leaf's region lies over their joint vector's component: (sample, region).

        Only a joint vector inside a component tells its sheets apart: on the
        marked image it may have the solutions of a neighbouring component,
        whose sheets continue into this one's across the fold.
        """
        leaf = self.leaf
        region = np.where(leaf >= 0, basic_region[np.maximum(leaf, 0)], -1)
        keep = (region >= 0) & (self.joint_component >= 0)
        keep[keep] &= regions.basic_component[region[keep]] == self.joint_component[keep]
        return self.sample[keep], region[keep]

    def together(self, basic_region, regions):
        """Which pairs of labelled pieces hold FK solutions of one joint vector (so are distinct sheets).

        Parameters
        ----------
        basic_region : array of int, shape (m,)
            The labelled piece of each workspace leaf, -1 where none.
        regions : RegionTable
            The pieces.

        Returns
        -------
        together : array of bool, shape (r, r)
            Symmetric, over the rows of ``regions``.
        """
        sample, region = self.over_own_components(basic_region, regions)
        # Regions met by one joint vector: every pair of them is a pair of distinct sheets.
        order = np.argsort(sample, kind="stable")
        sample, region = sample[order], region[order]
        first = np.searchsorted(sample, sample)
        together = np.zeros((len(regions), len(regions)), bool)
        width = np.bincount(sample).max() if len(sample) else 0
        for offset in range(1, width):
            partner = first + offset
            valid = (partner < len(sample))
            valid[valid] &= sample[partner[valid]] == sample[valid]
            together[region[valid], region[partner[valid]]] = True
        return together | together.T


def fragment_merges(basic_region, regions, counts, probes):
    """Pairs of region ids that are fragments of one sheet.

    Parameters
    ----------
    basic_region : array of int, shape (m,)
        The labelled piece of each workspace leaf, -1 where none.
    regions : RegionTable
        The pieces.
    counts : array of int, shape (c, a)
        FK solutions of each basic component in each aspect.
    probes : SiblingProbes

    Returns
    -------
    merges : array of int, shape (f, 2)
    report : dict
        How many fragments were joined and how many stayed ambiguous.
    """
    together = probes.together(basic_region, regions)
    merges, joined, ambiguous = [], 0, 0
    for aspect in np.unique(regions.aspect):
        for comp in np.unique(regions.basic_component[regions.aspect == aspect]):
            mine = np.nonzero((regions.aspect == aspect) & (regions.basic_component == comp))[0]
            k = int(counts[comp, aspect]) if comp < len(counts) and aspect < counts.shape[1] else 0
            if k < 1 or len(mine) <= k:
                continue
            mine = mine[np.argsort(-regions.volume[mine])]
            sheets, fragments = mine[:k], mine[k:]
            for fragment in fragments:
                apart = together[fragment, sheets]
                if apart.sum() == k - 1:
                    merges.append((int(sheets[~apart][0]), int(fragment)))
                    joined += 1
                else:
                    ambiguous += 1
    return (np.array(merges, dtype=np.int64).reshape(-1, 2),
            {"fragments_joined": joined, "fragments_ambiguous": ambiguous})


def adjacent_merges(basic_region, regions, pairs, probes):
    """Pairs of adjacent labelled pieces of one sheet.

    Growth keeps the piece each labelled cell grew from, so two sheets over
    one component that come close (near a cusp of the singular surface) are
    not merged by meeting in a band.  Two face-adjacent pieces of one aspect
    over one component are pieces of one sheet unless they hold solutions
    of one joint vector; groups are joined greedily, largest contact first,
    and never when any two of their pieces are distinct sheets.

    Parameters
    ----------
    basic_region : array of int, shape (m,)
        The grown piece of each workspace leaf, -1 where none.
    regions : RegionTable
        The pieces.
    pairs : array of int, shape (e, 2)
        Face adjacency of the workspace leaves.
    probes : SiblingProbes

    Returns
    -------
    merges : array of int, shape (f, 2)
    """
    first, second = basic_region[pairs[:, 0]], basic_region[pairs[:, 1]]
    touching = (first >= 0) & (second >= 0) & (first != second)
    first, second = first[touching], second[touching]
    same = ((regions.aspect[first] == regions.aspect[second])
            & (regions.basic_component[first] == regions.basic_component[second]))
    if not same.any():
        return np.zeros((0, 2), np.int64)
    # Each contact's (smaller, larger) piece as one int64 key: a sort of integers, not numpy's unique of rows.
    n_pieces = len(regions)
    key = np.sort(np.minimum(first[same], second[same]) * n_pieces + np.maximum(first[same], second[same]))
    distinct = np.concatenate(([True], key[1:] != key[:-1]))
    count = np.diff(np.append(np.flatnonzero(distinct), len(key)))
    contact = np.stack([key[distinct] // n_pieces, key[distinct] % n_pieces], 1)
    together = probes.together(basic_region, regions)
    group = {r: {r} for r in np.unique(contact).tolist()}
    merges = []
    for a, b in contact[np.argsort(-count, kind="stable")].tolist():
        if group[a] is group[b]:
            continue
        members_a, members_b = sorted(group[a]), sorted(group[b])
        if together[np.ix_(members_a, members_b)].any():
            continue
        merges.append((a, b))
        joined = group[a] | group[b]
        for r in joined:
            group[r] = joined
    return np.array(merges, dtype=np.int64).reshape(-1, 2)


def single_sheets(basic_region, regions, probes):
    """Which regions standing for fewer sheets than their count (``regions.several_sheets``) are one sheet.

    Over a component with ``k`` FK solutions in an aspect that has fewer
    than ``k`` regions over it, a region may hold several sheets the
    labelling did not tell apart, or be one sheet whose siblings lie on
    boundary leaves only (hidden in a band).  It is one sheet when at least
    :data:`SINGLE_SHEET_JOINTS` probe joint vectors of its component have a
    solution in it and none has two.

    Parameters
    ----------
    basic_region : array of int, shape (m,)
        The region of each workspace leaf, -1 where none.
    regions : RegionTable
    probes : SiblingProbes
        Solved on these labels.

    Returns
    -------
    single : array of bool, shape (r,)
        False but on such regions proved one sheet.
    """
    sample, region = probes.over_own_components(basic_region, regions)
    candidate = regions.several_sheets[region]
    sample, region = sample[candidate], region[candidate]
    # Each (joint vector, region) meeting once: one solution of the joint vector in the region.
    n_samples = int(sample.max()) + 1 if len(sample) else 1
    meeting, times = np.unique(region * n_samples + sample, return_counts=True)
    met_region = meeting // n_samples
    joints = np.bincount(met_region, minlength=len(regions))
    twice = np.bincount(met_region[times > 1], minlength=len(regions)) > 0
    return regions.several_sheets & (joints >= SINGLE_SHEET_JOINTS) & ~twice
