"""Weighted sampling per group against a per-group brute force."""
import numpy as np
import pytest

from octree_store.sampling import sample_per_group


@pytest.mark.parametrize("n_groups", [1, 7, 40000], ids=["one", "few", "wide"])
def test_sample_per_group_is_the_largest_keys_of_each_group(n_groups):
    # The oracle draws the same keys (the same generator state) and takes
    # the largest ones of each group, one group at a time.
    rng = np.random.default_rng(5)
    group = rng.integers(0, n_groups, 20000) - n_groups // 3
    weights = rng.random(20000) + 0.01
    chosen = sample_per_group(group, weights, 6, np.random.default_rng(9))
    key = np.log(np.random.default_rng(9).random(len(group))) / weights
    expected = [np.flatnonzero(group == g)[np.argsort(-key[group == g])[:6]] for g in np.unique(group)]
    assert np.array_equal(chosen, np.concatenate(expected))
    assert np.all(np.diff(group[chosen]) >= 0)


def test_sample_per_group_of_no_items_is_empty():
    chosen = sample_per_group(np.zeros(0, np.int64), np.zeros(0), 6, np.random.default_rng(9))
    assert chosen.shape == (0,) and chosen.dtype == np.intp
