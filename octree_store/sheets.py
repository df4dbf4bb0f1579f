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

from kinematics import forward_kinematics

__all__ = ["fragment_merges"]

_SAMPLES_PER_COMPONENT = 400


def _sample_components(space, rng, per_component):
    leaves = np.nonzero(space.component >= 0)[0]
    volumes = space.tree.volumes()[leaves]
    comp = space.component[leaves]
    pick = []
    for c in range(space.n_components):
        mine = leaves[comp == c]
        if len(mine):
            weights = volumes[comp == c]
            pick.append(rng.choice(mine, per_component, p=weights / weights.sum()))
    if not pick:
        return np.zeros((0, 3)), np.zeros(0, np.int64)
    pick = np.concatenate(pick)
    points = space.tree.centers()[pick] + (rng.random((len(pick), 3)) * 2 - 1) * space.tree.half_sizes()[pick]
    return points, space.component[pick]


def fragment_merges(analysis, counts, rng):
    """Pairs of region ids that are fragments of one sheet.

    Parameters
    ----------
    analysis : Analysis
        With ``labels["basic_region"]`` and ``regions``.
    counts : array of int, shape (c, a)
        FK solutions of each basic component in each aspect.
    rng : numpy.random.Generator

    Returns
    -------
    merges : array of int, shape (f, 2)
    report : dict
        How many fragments were joined and how many stayed ambiguous.
    """
    regions = analysis.regions
    points, component = _sample_components(analysis.joint_space, rng, _SAMPLES_PER_COMPONENT)
    fk = forward_kinematics(analysis.geometry, points)
    sample, slot = np.nonzero(fk.valid)
    leaf = analysis.tree.locate(fk.poses[sample, slot])
    region = np.where(leaf >= 0, analysis.labels["basic_region"][np.maximum(leaf, 0)], -1)
    keep = region >= 0
    sample, region = sample[keep], region[keep]
    # Regions met by one joint vector: every pair of them is a pair of distinct sheets.
    order = np.argsort(sample, kind="stable")
    sample, region = sample[order], region[order]
    first = np.searchsorted(sample, sample)
    n_regions = len(regions["volume"])
    together = np.zeros((n_regions, n_regions), bool)
    width = np.bincount(sample).max() if len(sample) else 0
    for offset in range(1, width):
        partner = first + offset
        valid = (partner < len(sample))
        valid[valid] &= sample[partner[valid]] == sample[valid]
        together[region[valid], region[partner[valid]]] = True
    together |= together.T

    merges, joined, ambiguous = [], 0, 0
    for aspect in np.unique(regions["aspect"]):
        for comp in np.unique(regions["basic_component"][regions["aspect"] == aspect]):
            mine = np.nonzero((regions["aspect"] == aspect) & (regions["basic_component"] == comp))[0]
            k = int(counts[comp, aspect]) if comp < len(counts) and aspect < counts.shape[1] else 0
            if k < 1 or len(mine) <= k:
                continue
            mine = mine[np.argsort(-regions["volume"][mine])]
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
