"""Evaluation: the lockstep batch of episodes gives each episode what it gives when run alone; a
curve summarised up to each budget of steps."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from trainer import seeds
from trainer.learn.evaluation import EvalConfig, Evaluator, summarise_by_budget
from trainer.learn.policy import GaussianPolicy, PolicyConfig
from trainer.sim.envs import make_env

TASK, SEED = "door-open-v3", 3
CFG = EvalConfig(episodes=4, horizon=40)


def deterministic_act(policy: GaussianPolicy):
    def act(obs: np.ndarray) -> np.ndarray:
        return policy.act(torch.as_tensor(obs)).numpy()

    return act


def sequential_episodes(act, cfg: EvalConfig, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The reference: each episode in its own environment (the evaluator's env and episode seeds),
    one after another, the policy asked about one observation at a time."""
    episode_seeds = seeds.rng(seed, seeds.EVAL_EPISODES).integers(0, 2**31 - 1, cfg.episodes)
    success, returns = np.zeros(cfg.episodes, dtype=bool), np.zeros(cfg.episodes)
    for i in range(cfg.episodes):
        env = make_env(TASK, seed=seeds.eval_env_seed(seed, i), horizon=cfg.horizon)
        obs = env.reset(seed=int(episode_seeds[i]))
        for _ in range(cfg.horizon):
            obs, r, _, info = env.step(act(obs[None].astype(np.float32))[0])
            returns[i] += r
            success[i] |= info["success"]
        env.close()
    return success, returns


def test_batched_episodes_equal_the_same_episodes_run_one_at_a_time():
    torch.manual_seed(0)
    policy = GaussianPolicy(35, 4, PolicyConfig(hidden=64)).eval()
    act = deterministic_act(policy)
    ev = Evaluator(TASK, CFG, SEED)
    success, returns = ev.episodes(act)
    ev.close()
    ref_success, ref_returns = sequential_episodes(act, CFG, SEED)
    assert np.array_equal(success, ref_success)
    # The policy's rows differ by at most float32 rounding between a batch of 4 and a batch of 1;
    # through 40 simulator steps that stays far below 1e-6 of a return.
    np.testing.assert_allclose(returns, ref_returns, rtol=1e-6, atol=1e-9)
    assert len(set(returns.round(6))) == CFG.episodes  # four different layouts, not one repeated


def test_the_summary_is_the_mean_over_episodes():
    torch.manual_seed(1)
    act = deterministic_act(GaussianPolicy(35, 4, PolicyConfig(hidden=16)).eval())
    ev = Evaluator(TASK, EvalConfig(episodes=2, horizon=5), SEED)
    success, returns = ev.episodes(act)
    out = ev(act)  # the same episodes again: the seeds are reset every point
    ev.close()
    assert out == {"eval/success_rate": float(success.mean()), "eval/return": float(returns.mean())}


def test_a_curve_is_summarised_up_to_each_budget_of_steps():
    every, budget = 1000, 20000
    steps = 2 * budget + 5 * every  # a last cut past the budgets
    points = [(every * (i + 1), float(i)) for i in range(steps // every)]  # rising by 1 a point
    out = summarise_by_budget(points, budget)
    assert sorted(out) == [budget, 2 * budget, steps]
    first = budget // every  # points in the first budget
    assert out[budget]["last"] == first - 1
    assert out[budget]["max_smoothed"] == np.mean([v for _, v in points[first - 8: first]])  # the last 8 points' mean
    assert out[steps]["last"] == points[-1][1]
    assert summarise_by_budget(points[:3], budget) == {3 * every: {"max_smoothed": 1.0, "last": 2.0}}
    assert summarise_by_budget(points, budget, window=2)[budget]["max_smoothed"] == first - 1.5
    assert summarise_by_budget([], budget) == {}
    with pytest.raises(ValueError, match="at least 1 step, not 0"):
        summarise_by_budget(points, 0)
