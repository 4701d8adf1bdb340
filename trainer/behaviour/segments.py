"""Segments: T consecutive steps of a rollout, stored as (episode, start) references."""

from __future__ import annotations

import numpy as np

DEFAULT_SEGMENT_LEN = 64


def sample_segments(n_episodes: int, horizon: int, length: int, count: int,
                    rng: np.random.Generator) -> dict[str, np.ndarray]:
    """`count` segments, episode and start uniform (every start in [0, horizon - length])."""
    if length < 1 or length > horizon:
        raise ValueError(f"segment length must be in [1, horizon={horizon}], got {length}")
    if count < 1:
        raise ValueError(f"number of segments must be >= 1, got {count}")
    if n_episodes < 1:
        raise ValueError(f"need at least one episode, got {n_episodes}")
    return {
        "episode": rng.integers(0, n_episodes, size=count).astype(np.int64),
        "start": rng.integers(0, horizon - length + 1, size=count).astype(np.int64),
    }
