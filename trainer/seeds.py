"""Every random stream of the trainer, named in one place.

A run or dataset has one seed; each consumer draws from its own stream `rng(seed, STREAM)` so that
changing how much one consumer draws never shifts another's numbers. The values are part of the
reproducibility contract: changing one changes every result that depends on it.
"""

from __future__ import annotations

import numpy as np

# Streams: np.random.default_rng([seed, STREAM]).
SEGMENT_SAMPLING = 1  # which (episode, start) windows a dataset keeps
ADVANTAGE_BATCHES = 3  # PAWS's advantage-model minibatches
PIQL_REWARD_BATCHES = 5
PIQL_CRITIC_BATCHES = 6  # also Preference Transformer's IQL critic
PT_PREFERENCE_BATCHES = 7  # Preference Transformer's preference-model minibatches
DPPO_PREDICTOR_BATCHES = 8  # DPPO's preference-predictor minibatches
PREFERENCE_SPLIT = 17  # training / held-out split of the labelled pairs
EVAL_EPISODES = 99  # the evaluation episodes' reset seeds
SELECTION_CANDIDATES = 23  # an active selection's candidate pairs (and uniform's choice among them)
ENSEMBLE_MEMBERS = 29  # an ensemble member's bootstrap resample and its model seed
GOLD_PAIRS = 31  # a batch's gold pairs: the scored segments, the candidate pairs, their places in the batch


def rng(seed: int, stream: int) -> np.random.Generator:
    return np.random.default_rng([seed, stream])


def member_rng(seed: int, member: int) -> np.random.Generator:
    """Ensemble member `member` of a selection: its bootstrap resample and its model's seed."""
    return np.random.default_rng([seed, ENSEMBLE_MEMBERS, member])


def oracle_rng(seed: int, batch_id: int) -> np.random.Generator:
    """A noisy oracle's answers on one batch (Boltzmann draws, mistakes)."""
    return np.random.default_rng([seed, batch_id])


def policy_step_rng(seed: int, step: int) -> tuple[np.random.Generator, int]:
    """The policy fitter's batches and its torch seed (dropout) from `step` on: seeded by position,
    so a resumed run repeats itself."""
    return np.random.default_rng([seed, step]), seed * 1_000_003 + step


def eval_env_seed(seed: int, episode: int) -> int:
    """The construction seed of evaluation env `episode` (its hand-start randomness)."""
    return seed * 1000 + episode
