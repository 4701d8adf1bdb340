"""Which segments to compare.

- sparse (the paper's and CPL's scheme): draw 2n distinct segments and compare the first half
  against the second, so each segment is used exactly once;
- uniform: n independent pairs of two different segments, drawn with replacement across pairs.
"""

from __future__ import annotations

import numpy as np

SCHEMES = ("sparse", "uniform")


def sparse_pairs(n_segments: int, n_pairs: int, rng: np.random.Generator) -> np.ndarray:
    """(n_pairs, 2) segment indices, every index at most once."""
    if n_pairs < 1:
        raise ValueError(f"number of pairs must be >= 1, got {n_pairs}")
    if 2 * n_pairs > n_segments:
        raise ValueError(
            f"sparse pairing needs 2 x {n_pairs} = {2 * n_pairs} segments; the dataset has {n_segments}"
        )
    chosen = rng.choice(n_segments, size=2 * n_pairs, replace=False)
    return np.stack([chosen[:n_pairs], chosen[n_pairs:]], axis=1).astype(np.int64)


def uniform_pairs(n_segments: int, n_pairs: int, rng: np.random.Generator) -> np.ndarray:
    """(n_pairs, 2) segment indices, the two of a pair always different."""
    if n_pairs < 1:
        raise ValueError(f"number of pairs must be >= 1, got {n_pairs}")
    if n_segments < 2:
        raise ValueError(f"uniform pairing needs at least 2 segments; the dataset has {n_segments}")
    a = rng.integers(0, n_segments, size=n_pairs)
    b = (a + rng.integers(1, n_segments, size=n_pairs)) % n_segments  # never equal to a
    return np.stack([a, b], axis=1).astype(np.int64)


def sample_pairs(scheme: str, n_segments: int, n_pairs: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    if scheme == "sparse":
        return sparse_pairs(n_segments, n_pairs, rng)
    if scheme == "uniform":
        return uniform_pairs(n_segments, n_pairs, rng)
    raise ValueError(f"unknown pairing scheme {scheme!r}; expected one of {', '.join(SCHEMES)}")
