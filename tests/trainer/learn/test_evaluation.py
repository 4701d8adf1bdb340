"""Evaluation: the lockstep batch of episodes gives each episode what it gives when run alone."""

from __future__ import annotations

import numpy as np
import torch

from trainer import seeds
from trainer.learn.evaluation import EvalConfig, Evaluator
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
