"""Where a finished run's policy acts like each behaviour level: on the data's states, and on its own.

    PAWS_DATA_DIR=paws-table2 python -m experiments.policy_fit --dataset 3 \
        --run paws-table2/runs/<a run> [--episodes 5] [--seed 0]

A run's policy (its final `checkpoints/policy.pt`, deterministic) is compared with each shipped
level's SAC actor (deterministic, tanh of its mean) by the squared distance between their actions,
||a_policy(s) - a_level(s)||^2, summed over action dimensions and averaged over states:

- **On the data.** Over every state of the best level's segments in D, split by the step's place in
  its episode (`STEP_BINS`), beside how many of D's states fall in each bin: how well the policy
  step fit the best level where the data has many states, and where it has few (a segment of T
  steps covers an episode's first steps only if it starts there, so D holds few of them); and
  the same distance for the data's own actions, the level's sampled ones, which a fit to them
  cannot beat on average.
- **On its own states.** The actions the policy took at the states it reached in `--episodes`
  episodes of the policies' `Evaluator` (the layout of a run of `--seed`), split by step the same
  way, against every level's action at those states: which level the policy acts like where it
  goes, and from which step it leaves the best level's behaviour. Its return over these episodes is printed beside.

A policy close to the best level on the data's states but far from it on its own has drifted to
states where the data teach something else.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

STEP_BINS = (0, 8, 16, 32, 64, 128, 10**9)
"""Edges of the episode-step bins, in steps from the episode's start."""


def bin_labels(edges: tuple[int, ...] = STEP_BINS) -> list[str]:
    return [f"{lo}-{hi - 1}" if hi < edges[-1] else f"{lo}+" for lo, hi in zip(edges[:-1], edges[1:])]


def distance_by_step(a: np.ndarray, b: np.ndarray, step: np.ndarray,
                     edges: tuple[int, ...] = STEP_BINS) -> list[tuple[int, float]]:
    """(N, D_act) actions a and b at states whose episode steps are `step` (N,): per step bin, the
    number of states and the mean of ||a - b||^2 over them (nan for an empty bin)."""
    d = np.sum((np.asarray(a, np.float64) - np.asarray(b, np.float64)) ** 2, axis=-1)
    out = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        inside = (step >= lo) & (step < hi)
        out.append((int(inside.sum()), round(float(d[inside].mean()), 3) if inside.any() else float("nan")))
    return out


Recorded = list[tuple[np.ndarray, np.ndarray]]


def recording(act: Callable[[np.ndarray], np.ndarray]) -> tuple[Callable[[np.ndarray], np.ndarray], Recorded]:
    """An Evaluator's act that also keeps every batch of observations it is asked about and the
    actions it gave for them, in order (the i-th pair holds the episodes' step i)."""
    seen: Recorded = []

    def wrapped(obs: np.ndarray) -> np.ndarray:
        kept = np.array(obs, copy=True)
        action = act(obs)
        seen.append((kept, np.array(action, copy=True)))
        return action

    return wrapped, seen


def level_actors(task: str) -> dict[int, Any]:
    """Each shipped level's SAC actor, acting deterministically, by level (0 the worst)."""
    from trainer.behaviour.datasets import shipped_manifest
    from trainer.behaviour.levels import level_checkpoints
    from trainer.behaviour.policies import SACPolicy

    manifest = shipped_manifest(task)
    if manifest is None:
        raise ValueError(f"no shipped levels for {task!r}")
    return {lv: SACPolicy(actor, deterministic=True) for lv, actor in enumerate(level_checkpoints(manifest))}


def greedy(actor: Any, obs: np.ndarray) -> np.ndarray:
    """A SAC actor's deterministic actions for a stack of observations (N, D_obs)."""
    return np.tanh(actor._dist_one(obs)[0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataset", type=int, required=True)
    ap.add_argument("--run", type=Path, required=True, help="a finished run's folder (checkpoints/policy.pt)")
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0, help="the evaluation layout of a run of this seed")
    args = ap.parse_args()
    if not (args.run / "checkpoints" / "policy.pt").is_file():
        ap.error(f"--run needs a finished run's folder with checkpoints/policy.pt (got {args.run})")
    if args.episodes < 1:
        ap.error(f"--episodes must be at least 1, got {args.episodes}")

    import torch

    from storage import db
    from storage.datasets import DatasetNotFound, get_dataset, segment_arrays
    from trainer.learn.evaluation import EvalConfig, Evaluator
    from trainer.learn.policy import load_policy

    torch.set_num_threads(1)
    try:
        with db.session() as s:
            ds = get_dataset(s, args.dataset)
            task = ds.task
            meta = segment_arrays(ds, ("obs", "action"))
    except DatasetNotFound as e:
        ap.error(str(e))
    try:
        actors = level_actors(task)
    except ValueError as e:
        ap.error(str(e))
    policy = load_policy(args.run)

    def act(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return policy.act(torch.as_tensor(np.asarray(obs, dtype=np.float32))).numpy()

    best = max(actors)
    rows = meta["level"] == best
    obs = meta["obs"][rows]
    step = (meta["start"][rows][:, None] + np.arange(obs.shape[1])).reshape(-1)
    flat = obs.reshape(-1, obs.shape[-1])
    print(f"{task}, run {args.run.name}; episode step bins {bin_labels()}")
    best_action = greedy(actors[best], flat)
    print(f"{len(obs)} of D's {len(meta['level'])} segments are L{best}'s")
    print(f"on L{best}'s states in D (states, |policy - L{best}|^2):", distance_by_step(act(flat), best_action, step))
    print(f"on L{best}'s states in D (states, |data's action - L{best}|^2, its sampling's spread):",
          distance_by_step(meta["action"][rows].reshape(len(flat), -1), best_action, step))

    evaluator = Evaluator(task, EvalConfig(episodes=args.episodes), args.seed)
    try:
        wrapped, seen = recording(act)
        result = evaluator(wrapped)
    finally:
        evaluator.close()
    own = np.concatenate([obs for obs, _ in seen])
    own_act = np.concatenate([action for _, action in seen])
    own_step = np.concatenate([np.full(len(obs), i) for i, (obs, _) in enumerate(seen)])
    print(f"its own {args.episodes} episodes: return {result['eval/return']:.1f}, success {result['eval/success_rate']:.2f}")
    for lv, actor in sorted(actors.items()):
        print(f"on its own states (states, |policy - L{lv}|^2):",
              distance_by_step(own_act, greedy(actor, own), own_step))


if __name__ == "__main__":
    main()
