import numpy as np
import pytest

from storage.pairs import sample_pairs, sparse_pairs, uniform_pairs


def test_sparse_uses_each_segment_once_first_half_vs_second():
    rng = np.random.default_rng(0)
    pairs = sparse_pairs(100, 30, rng)
    assert pairs.shape == (30, 2)
    flat = pairs.ravel()
    assert len(set(flat.tolist())) == 60  # 2n distinct segments, each used once
    # the same draw split in halves: column 0 is the first half, column 1 the second
    again = np.random.default_rng(0).choice(100, size=60, replace=False)
    np.testing.assert_array_equal(pairs[:, 0], again[:30])
    np.testing.assert_array_equal(pairs[:, 1], again[30:])


def test_sparse_needs_enough_segments():
    with pytest.raises(ValueError, match="needs 2 x 51 = 102 segments; the dataset has 100"):
        sparse_pairs(100, 51, np.random.default_rng(0))


def test_uniform_pairs_differ_and_reuse():
    pairs = uniform_pairs(5, 200, np.random.default_rng(1))
    assert pairs.shape == (200, 2)
    assert np.all(pairs[:, 0] != pairs[:, 1])
    assert pairs.min() >= 0 and pairs.max() <= 4
    assert len(np.unique(pairs)) == 5


def test_seeded_and_validated():
    np.testing.assert_array_equal(sample_pairs("sparse", 50, 10, 3), sample_pairs("sparse", 50, 10, 3))
    assert not np.array_equal(sample_pairs("uniform", 50, 10, 3), sample_pairs("uniform", 50, 10, 4))
    with pytest.raises(ValueError, match="unknown pairing scheme 'dense'"):
        sample_pairs("dense", 50, 10, 0)
    with pytest.raises(ValueError, match=">= 1"):
        sample_pairs("uniform", 50, 0, 0)
