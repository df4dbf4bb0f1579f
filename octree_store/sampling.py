"""Random points in octree leaves, uniform over a union of leaves or over each group of leaves."""
from __future__ import annotations

import numpy as np

__all__ = ["points_in_leaves", "sample_leaves", "sample_per_group"]


def points_in_leaves(tree, leaves, rng):
    """One uniform random point in each given leaf.

    Parameters
    ----------
    tree : LinearOctree
    leaves : array of int, shape (k,)
    rng : numpy.random.Generator

    Returns
    -------
    points : array, shape (k, 3)
    """
    leaves = np.asarray(leaves, dtype=np.int64)
    return tree.centers(leaves) + (rng.random((len(leaves), 3)) * 2 - 1) * tree.half_sizes(leaves)


def sample_leaves(tree, leaves, count, rng):
    """Uniform random points in the union of some leaves (leaves drawn with replacement).

    Parameters
    ----------
    tree : LinearOctree
    leaves : array of int, shape (k,)
    count : int
    rng : numpy.random.Generator

    Returns
    -------
    points : array, shape (count, 3)
    """
    volumes = tree.volumes()[leaves]
    return points_in_leaves(tree, rng.choice(leaves, size=count, p=volumes / volumes.sum()), rng)


def sample_per_group(group, weights, per_group, rng):
    """Up to ``per_group`` items of each group, drawn by weight without replacement.

    Efraimidis-Spirakis keys ``log(u) / w``: the largest keys of a group are
    a weighted sample of it without replacement, so one sort serves every
    group.

    Parameters
    ----------
    group : array of int, shape (n,)
        Group of each item.
    weights : array, shape (n,)
        Positive weights.
    per_group : int
    rng : numpy.random.Generator

    Returns
    -------
    chosen : array of int, shape (m,)
        Item indices, sorted by group.
    """
    group = np.asarray(group)
    key = np.log(rng.random(len(group))) / np.asarray(weights, dtype=float)
    order = np.argsort(-key)
    sorted_group = group[order]
    # A stable sort of 16-bit integers is a radix sort, several times faster
    # than the merge sorts of a lexsort; groups are components or regions, few.
    narrow = sorted_group.astype(np.int16) if len(group) and -2**15 <= group.min() and group.max() < 2**15 \
        else sorted_group
    by_group = np.argsort(narrow, kind="stable")
    order, sorted_group = order[by_group], sorted_group[by_group]
    # Each item's rank in its group's run: the runs' starts repeated, not a binary search per item.
    starts = np.flatnonzero(np.concatenate(([True], sorted_group[1:] != sorted_group[:-1])))
    rank = np.arange(len(order)) - np.repeat(starts, np.diff(np.append(starts, len(order))))
    return order[rank < per_group]
