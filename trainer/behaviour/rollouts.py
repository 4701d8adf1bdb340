"""Rollouts of behaviour policies, stored with the simulator state of every step.

Per step t: the observation the policy saw (35-dim, and MetaWorld's full 39-dim), the action, the
reward and success that followed it, and the simulator state (qpos, qvel, mocap) in which the
observation was taken, so the step can be re-rendered exactly. Per episode: the layout vector,
the seed and the behaviour level. Episodes all have the env's fixed horizon, so arrays are dense
(E, H, ...). Generation fans out over processes, one environment per process.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from trainer.behaviour.policies import BehaviourSpec, build_policy
from trainer.sim.envs import make_env

FLOAT_KEYS = ("obs", "obs_full", "action", "reward")


def episode_seeds(seed: int, n_levels: int, episodes_per_level: int) -> np.ndarray:
    """Independent, reproducible seeds for every (level, episode): shape (levels, episodes)."""
    ss = np.random.SeedSequence(seed)
    return np.array(
        [c.generate_state(episodes_per_level, dtype=np.uint32) for c in ss.spawn(n_levels)],
        dtype=np.int64,
    )


def run_episodes(task: str, horizon: int, spec: dict[str, Any], level: int,
                 seeds: list[int]) -> dict[str, np.ndarray]:
    """Roll out one behaviour level for the given episode seeds in this process."""
    if spec["kind"] == "sac":
        import torch  # only SAC levels need it

        # One observation at a time: a second thread only adds synchronisation, and beside other
        # busy processes it made each action 35 ms instead of 0.4 ms (measured on 2 cores).
        torch.set_num_threads(1)
    env = process_env(task, horizon)
    policy_rng = np.random.default_rng(int(seeds[0]) + 1)
    policy = build_policy(BehaviourSpec.from_dict(spec), task, policy_rng)
    eps = [_one_episode(env, policy, int(s), horizon, policy_rng) for s in seeds]
    out = {k: np.stack([e[k] for e in eps]) for k in eps[0]}
    out["episode_seed"] = np.asarray(seeds, dtype=np.int64)
    out["level"] = np.full(len(seeds), level, dtype=np.int64)
    return out


_ENVS: dict[tuple[str, int], Any] = {}


def process_env(task: str, horizon: int) -> Any:
    """This process's environment for `task`, made once and reused by every chunk of episodes it
    runs (making a MetaWorld env took 1.6 s, more than rolling out a chunk of 4 episodes). Every
    episode starts with `reset(seed=...)`, which re-seeds the env and the layout, and the policy's
    generator is re-seeded per episode too, so an episode does not depend on what ran before it."""
    env = _ENVS.get((task, horizon))
    if env is None:
        env = _ENVS[(task, horizon)] = make_env(task, seed=0, horizon=horizon)
    return env


def _one_episode(env: Any, policy: Any, seed: int, horizon: int,
                 rng: np.random.Generator) -> dict[str, np.ndarray]:
    obs = env.reset(seed=seed)
    if hasattr(policy, "rng"):
        policy.rng = np.random.default_rng(seed + 1)  # episode-level reproducibility
    steps: dict[str, list] = {k: [] for k in
                              ("obs", "obs_full", "action", "reward", "success",
                               "qpos", "qvel", "mocap_pos", "mocap_quat")}
    layout = env.layout
    for _ in range(horizon):
        st = env.sim_state()
        steps["obs"].append(obs)
        steps["obs_full"].append(np.array(env.full_obs, dtype=np.float64))
        steps["qpos"].append(st.qpos)
        steps["qvel"].append(st.qvel)
        steps["mocap_pos"].append(st.mocap_pos)
        steps["mocap_quat"].append(st.mocap_quat)
        action = policy.act(env, obs)
        obs, reward, done, info = env.step(action)
        steps["action"].append(action)
        steps["reward"].append(reward)
        steps["success"].append(info["success"])
        if done:
            break
    out = {k: np.asarray(v) for k, v in steps.items()}
    for k in FLOAT_KEYS:
        out[k] = out[k].astype(np.float32)
    out["success"] = out["success"].astype(bool)
    out["layout"] = layout
    return out


def _run_chunk(args: tuple) -> dict[str, np.ndarray]:
    return run_episodes(*args)


def collect(task: str, horizon: int, specs: list[BehaviourSpec], episodes_per_level: int,
            seed: int, workers: int | None = None, chunk: int = 4,
            progress: Callable[[int], None] | None = None) -> dict[str, np.ndarray]:
    """Roll out every level for `episodes_per_level` episodes; arrays ordered by level, then seed."""
    seeds = episode_seeds(seed, len(specs), episodes_per_level)
    jobs = [
        (task, horizon, spec.to_dict(), level, seeds[level, i:i + chunk].tolist())
        for level, spec in enumerate(specs)
        for i in range(0, episodes_per_level, chunk)
    ]
    results = list(_map(_run_chunk, jobs, workers, progress))
    return {k: np.concatenate([r[k] for r in results]) for k in results[0]}


def _map(fn: Callable, jobs: list, workers: int | None,
         progress: Callable[[int], None] | None) -> Iterable:
    """Ordered parallel map over processes (one env each), reporting episodes done."""
    workers = workers or min(len(jobs), os.cpu_count() or 1)
    if workers <= 1:
        for j in jobs:
            r = fn(j)
            if progress:
                progress(len(r["level"]))
            yield r
        return
    with mp.get_context("spawn").Pool(workers) as pool:
        for r in pool.imap(fn, jobs):
            if progress:
                progress(len(r["level"]))
            yield r


def episode_summary(rollouts: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Per-episode success (at any step) and return."""
    return {
        "success": rollouts["success"].any(axis=1),
        "return": rollouts["reward"].sum(axis=1),
    }
