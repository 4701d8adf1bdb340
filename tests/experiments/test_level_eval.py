"""`experiments.level_eval`: each shipped level's actor through the policies' Evaluator, greedy and
sampled and with the mean of its sampled actions, beside its manifest; the same numbers on a second
call; a task without levels refused; the mean action shrinks towards zero as the actor's spread grows."""

import json

import numpy as np
import pytest

from experiments.level_eval import evaluate_levels, mean_action
from trainer.behaviour.levels import MANIFEST, SHIPPED_DIR


class FixedActor:
    """A SAC actor's (mean, std) for every observation, the same."""

    def __init__(self, mean: float, std: float):
        self.mean, self.std = mean, std

    def _dist_one(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        shape = (*obs.shape[:-1], 2)
        return np.full(shape, self.mean), np.full(shape, self.std)


def test_the_mean_action_is_the_mean_of_the_squashed_samples():
    obs = np.zeros((3, 5))
    sharp = mean_action(FixedActor(1.0, 1e-6), 64, np.random.default_rng(0))(obs)
    assert sharp.shape == (3, 2)
    np.testing.assert_allclose(sharp, np.tanh(1.0), rtol=1e-5)  # no spread: the deterministic action
    wide = mean_action(FixedActor(1.0, 2.0), 4000, np.random.default_rng(0))(obs)
    assert (wide > 0).all() and (wide < np.tanh(1.0) - 0.2).all()  # spread pulls E[tanh(u)] towards 0
    again = mean_action(FixedActor(1.0, 2.0), 4000, np.random.default_rng(0))(obs)
    assert np.array_equal(wide, again)  # the generator decides the draws


@pytest.mark.sim
def test_every_level_is_evaluated_greedy_and_sampled_beside_its_manifest():
    rows = evaluate_levels("Hopper-v5", episodes=2, seed=0, horizon=20)

    manifest = json.loads((SHIPPED_DIR / "Hopper-v5" / MANIFEST).read_text())
    assert [(r.level, r.step) for r in rows] == [(lv["level"], lv["step"]) for lv in manifest["levels"]]
    assert [r.manifest_return for r in rows] == [lv["mean_return"] for lv in manifest["levels"]]
    for r in rows:
        assert set(r.deterministic) == set(r.sampled) == set(r.mean_action) == {"eval/return", "eval/success_rate"}
    greedy = [r.deterministic["eval/return"] for r in rows]
    assert len(set(greedy)) == len(greedy)  # four different actors act differently
    again = evaluate_levels("Hopper-v5", episodes=2, seed=0, horizon=20)
    assert [r.deterministic for r in again] == [r.deterministic for r in rows]  # the same episodes
    assert [r.sampled for r in again] == [r.sampled for r in rows]  # the seed decides the samples
    assert [r.mean_action for r in again] == [r.mean_action for r in rows]


@pytest.mark.sim
def test_a_task_without_shipped_levels_is_refused():
    with pytest.raises(ValueError, match="no shipped levels for 'reach-v3'"):
        evaluate_levels("reach-v3", episodes=1)
