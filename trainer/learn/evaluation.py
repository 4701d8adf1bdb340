"""Shared evaluation (CPL's protocol, used by every algorithm so comparisons are fair).

Every E steps the policy acts deterministically in `episodes` environments stepped in lockstep
(one process, one batched policy forward per step). An episode succeeds if `info["success"]` is
true at any step. Reported per point: `eval/success_rate` and `eval/return` (mean undiscounted
return). A run's summary is the maximum of the moving average over `window` neighbouring points
and the last point (`summarise`).

Differences from CPL/PAWS: the 25 evaluation layouts (episode seeds) are fixed for a run (drawn
from the run's seed), so points along a curve differ only because the policy changed.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from trainer import seeds
from trainer.sim.envs import DEFAULT_HORIZON, make_env


@dataclass
class EvalConfig:
    every: int = 1000
    """Evaluate every this many policy gradient steps (Table 10: 250; 1000 keeps evaluation to about
    a tenth of a CPU run of 20000 steps, 20 points)."""
    episodes: int = 25
    """Deterministic episodes per evaluation point, run in lockstep."""
    horizon: int = DEFAULT_HORIZON
    """Steps per evaluation episode."""
    window: int = 8
    """Moving-average window (points) for the reported maximum."""


class Evaluator:
    """`episodes` environments of one task that evaluate a batched deterministic policy."""

    def __init__(self, task: str, cfg: EvalConfig, seed: int):
        if cfg.episodes < 1 or cfg.horizon < 1:
            raise ValueError("evaluation needs at least one episode of at least one step")
        self.cfg = cfg
        self.envs = [make_env(task, seed=seeds.eval_env_seed(seed, i), horizon=cfg.horizon)
                     for i in range(cfg.episodes)]
        self.episode_seeds = [int(x) for x in
                              seeds.rng(seed, seeds.EVAL_EPISODES).integers(0, 2**31 - 1, cfg.episodes)]

    def __call__(self, act: Callable[[np.ndarray], np.ndarray]) -> dict[str, float]:
        """act: obs (E, D_obs) -> action (E, D_act)."""
        success, returns = self.episodes(act)
        return {"eval/success_rate": float(success.mean()), "eval/return": float(returns.mean())}

    def episodes(self, act: Callable[[np.ndarray], np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Every episode once, all environments stepped in lockstep with one `act` call per step
        for all of them: per-episode success (E,) bool and undiscounted return (E,)."""
        obs = np.stack([env.reset(seed=s) for env, s in zip(self.envs, self.episode_seeds)])
        returns = np.zeros(len(self.envs))
        success = np.zeros(len(self.envs), dtype=bool)
        for _ in range(self.cfg.horizon):
            actions = act(obs.astype(np.float32))  # (E, D_act)
            out = [env.step(a) for env, a in zip(self.envs, actions)]
            obs = np.stack([o for o, _, _, _ in out])
            returns += [r for _, r, _, _ in out]
            success |= [info["success"] for _, _, _, info in out]
        return success, returns

    def close(self) -> None:
        for env in self.envs:
            env.close()


def moving_average(curve: list[float], window: int) -> np.ndarray:
    """Means over every run of `window` consecutive points (all points if there are fewer)."""
    x = np.asarray(curve, dtype=np.float64)
    if len(x) == 0:
        return x
    w = min(window, len(x))
    return np.convolve(x, np.ones(w) / w, mode="valid")


def summarise(curve: list[float], window: int = 8) -> dict[str, float]:
    """The paper's numbers for one curve: max of the moving average, and the last value."""
    if not curve:
        return {"max_smoothed": float("nan"), "last": float("nan")}
    return {"max_smoothed": float(moving_average(curve, window).max()), "last": float(curve[-1])}


def summarise_by_budget(points: list[tuple[int, float]], budget: int, window: int = 8) -> dict[int, dict[str, float]]:
    """`summarise` of a curve of (step, value) points over the points up to each multiple of
    `budget` steps, and up to its last point: what the run would have reported had it stopped
    there. For a policy step at a constant learning rate (BC, PAWS) the first N steps of a longer
    run are those of a run of N steps; for a schedule that depends on the steps (CPL's BC phase and
    warm-up), a cut is not a shorter run."""
    if budget < 1:
        raise ValueError(f"budget must be at least 1 step, not {budget}")
    if not points:
        return {}
    cuts = sorted({*range(budget, points[-1][0] + 1, budget), points[-1][0]})
    return {upto: summarise([v for s, v in points if s <= upto], window)
            for upto in cuts if points[0][0] <= upto}
