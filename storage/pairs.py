"""Which segments to compare.

- sparse (the paper's and CPL's scheme): draw 2n distinct segments and compare the first half
  against the second, so each segment is used exactly once;
- uniform: n independent pairs of two different segments, drawn with replacement across pairs.

Selection schemes choose a batch's pairs from the labels collected so far (the ensemble that
scores them lives in the trainer, `trainer.labelling.active`); every one draws its candidates
with `fresh_pairs`, so a pair already in a batch of the dataset (labelled, or waiting in an open
batch) is never proposed again:
- uniform: today's uniform sampling among the fresh pairs;
- disagreement: the pairs whose preference probabilities the ensemble's members disagree on most
  (their variance);
- entropy: the pairs whose mean preference probability is closest to 1/2 (its entropy).
"""

from __future__ import annotations

import numpy as np

from storage.errors import InputError

SCHEMES = ("sparse", "uniform")
SELECTIONS = ("uniform", "disagreement", "entropy")


def sparse_pairs(n_segments: int, n_pairs: int, rng: np.random.Generator) -> np.ndarray:
    """(n_pairs, 2) segment indices, every index at most once."""
    if n_pairs < 1:
        raise InputError(f"number of pairs must be >= 1, got {n_pairs}")
    if 2 * n_pairs > n_segments:
        raise InputError(
            f"sparse pairing needs 2 x {n_pairs} = {2 * n_pairs} segments; the dataset has {n_segments}"
        )
    chosen = rng.choice(n_segments, size=2 * n_pairs, replace=False)
    return np.stack([chosen[:n_pairs], chosen[n_pairs:]], axis=1).astype(np.int64)


def uniform_pairs(n_segments: int, n_pairs: int, rng: np.random.Generator) -> np.ndarray:
    """(n_pairs, 2) segment indices, the two of a pair always different."""
    if n_pairs < 1:
        raise InputError(f"number of pairs must be >= 1, got {n_pairs}")
    if n_segments < 2:
        raise InputError(f"uniform pairing needs at least 2 segments; the dataset has {n_segments}")
    a = rng.integers(0, n_segments, size=n_pairs)
    b = (a + rng.integers(1, n_segments, size=n_pairs)) % n_segments  # never equal to a
    return np.stack([a, b], axis=1).astype(np.int64)


def sample_pairs(scheme: str, n_segments: int, n_pairs: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    if scheme == "sparse":
        return sparse_pairs(n_segments, n_pairs, rng)
    if scheme == "uniform":
        return uniform_pairs(n_segments, n_pairs, rng)
    raise InputError(f"unknown pairing scheme {scheme!r}; expected one of {', '.join(SCHEMES)}")


def pair_key(a: int, b: int) -> tuple[int, int]:
    """A comparison of two segments whichever is shown on the left."""
    return (a, b) if a <= b else (b, a)


def fresh_pairs(n_segments: int, n_pairs: int, exclude: set[tuple[int, int]],
                rng: np.random.Generator) -> np.ndarray:
    """Up to `n_pairs` distinct pairs of two different segments, none of them in `exclude` (keys
    by `pair_key`), in random order and random left/right orientation: (M, 2), M <= n_pairs.

    Where the dataset has few possible pairs (at most 4 x n_pairs plus the excluded ones) every
    pair is enumerated, so none is missed; otherwise pairs are drawn uniformly."""
    if n_pairs < 1:
        raise InputError(f"number of pairs must be >= 1, got {n_pairs}")
    if n_segments < 2:
        raise InputError(f"pairing needs at least 2 segments; the dataset has {n_segments}")
    total = n_segments * (n_segments - 1) // 2
    if total <= 4 * n_pairs + len(exclude):
        a, b = np.triu_indices(n_segments, 1)
        drawn = np.stack([a, b], axis=1)[rng.permutation(total)]
        flip = rng.random(total) < 0.5
        drawn[flip] = drawn[flip][:, ::-1]
    else:
        drawn = uniform_pairs(n_segments, 2 * n_pairs + len(exclude), rng)
    out: list[tuple[int, int]] = []
    seen = set(exclude)
    for a, b in drawn.tolist():
        key = pair_key(a, b)
        if key in seen:
            continue
        seen.add(key)
        out.append((a, b))
        if len(out) == n_pairs:
            break
    return np.array(out, dtype=np.int64).reshape(-1, 2)
