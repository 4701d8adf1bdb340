"""Each shipped level's actor run through the policies' own evaluation, beside its manifest.

    python -m experiments.level_eval --task HalfCheetah-v5 [--episodes 25] [--seed 0]

A trained policy is evaluated by `trainer.learn.evaluation.Evaluator`: `--episodes` episodes in
lockstep, with the deterministic action. This runs each level's SAC actor through the same
Evaluator (the same environments and episode seeds as a run of `--seed`), once with its
deterministic action (tanh of its mean), once acting as a behaviour policy does (sampled), and
once with the mean of its sampled actions at each state (`--draws` draws): the action that a
policy fit by least squares to the level's sampled actions tends to (the policies' fixed-std
Gaussian makes log pi(a|s) = -||a - mu(s)||^2 up to a constant, so its best mean is E[a|s]). It
prints the returns and success rates beside the manifest's: a policy's return far below the best
level's deterministic return is then the policy's, not the evaluation's, and the mean action's
return says how much of that a perfect fit to the sampled actions would keep.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from trainer.behaviour.datasets import shipped_manifest


@dataclass(frozen=True)
class LevelEval:
    level: int
    step: int
    deterministic: dict[str, float]  # eval/return, eval/success_rate
    sampled: dict[str, float]
    mean_action: dict[str, float]
    manifest_return: float
    manifest_success: float


def batched(policy: Any) -> Callable[[np.ndarray], np.ndarray]:
    """The Evaluator's act (E, D_obs) -> (E, D_act) from a behaviour policy that acts on one
    observation at a time."""
    return lambda obs: np.stack([policy.act(None, o) for o in obs])


def mean_action(policy: Any, draws: int, rng: np.random.Generator) -> Callable[[np.ndarray], np.ndarray]:
    """The Evaluator's act (E, D_obs) -> (E, D_act): the mean of `draws` sampled actions
    tanh(mean + std * eps) of a SAC actor at each observation, E[a|s] estimated."""

    def act(obs: np.ndarray) -> np.ndarray:
        mean, std = policy._dist_one(obs)
        eps = rng.standard_normal((draws, *mean.shape))
        return np.tanh(mean + std * eps).mean(axis=0)

    return act


def evaluate_levels(task: str, episodes: int = 25, seed: int = 0, horizon: int | None = None,
                    draws: int = 64) -> list[LevelEval]:
    from trainer.behaviour.policies import SACPolicy
    from trainer.learn.evaluation import EvalConfig, Evaluator

    path = shipped_manifest(task)
    if path is None:
        raise ValueError(f"no shipped levels for {task!r}")
    folder, manifest = path.parent, json.loads(path.read_text())
    cfg = EvalConfig(episodes=episodes) if horizon is None else EvalConfig(episodes=episodes, horizon=horizon)
    evaluator = Evaluator(task, cfg, seed)
    out = []
    try:
        for lv in manifest["levels"]:
            greedy = SACPolicy(str(folder / lv["path"]), deterministic=True)
            sampled = SACPolicy(str(folder / lv["path"]), rng=np.random.default_rng(seed))
            out.append(LevelEval(
                level=int(lv["level"]), step=int(lv["step"]),
                deterministic=evaluator(batched(greedy)), sampled=evaluator(batched(sampled)),
                mean_action=evaluator(mean_action(greedy, draws, np.random.default_rng(seed))),
                manifest_return=float(lv["mean_return"]), manifest_success=float(lv["success_rate"])))
    finally:
        evaluator.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--task", required=True)
    ap.add_argument("--episodes", type=int, default=25)
    ap.add_argument("--seed", type=int, default=0, help="the evaluation layout of a run of this seed")
    ap.add_argument("--draws", type=int, default=64, help="sampled actions averaged per state for the mean action")
    args = ap.parse_args()
    if args.draws < 1:
        ap.error(f"--draws must be at least 1, got {args.draws}")
    try:
        rows = evaluate_levels(args.task, args.episodes, args.seed, draws=args.draws)
    except ValueError as e:
        ap.error(str(e))
    print(f"{args.task}: {args.episodes} episodes (seed {args.seed}), return / success")
    for r in rows:
        print(f"L{r.level} step {r.step}: deterministic {r.deterministic['eval/return']:.1f} / "
              f"{r.deterministic['eval/success_rate']:.2f}, sampled {r.sampled['eval/return']:.1f} / "
              f"{r.sampled['eval/success_rate']:.2f}, mean of {args.draws} sampled actions "
              f"{r.mean_action['eval/return']:.1f} / {r.mean_action['eval/success_rate']:.2f}; "
              f"manifest {r.manifest_return:.1f} / {r.manifest_success:.2f}")


if __name__ == "__main__":
    main()
