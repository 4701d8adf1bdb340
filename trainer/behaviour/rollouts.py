"""Rollouts of behaviour policies, stored with the simulator state of every step.

Per step t: the observation the policy saw (35-dim, and MetaWorld's full 39-dim), the action, the
reward and success that followed it, and the simulator state (qpos, qvel, mocap) in which the
observation was taken, so the step can be re-rendered exactly. Per episode: the layout vector,
the seed and the behaviour level. Episodes all have the env's fixed horizon, so arrays are dense
(E, H, ...). Generation fans out over this process and spawned ones, one environment each.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
import sys
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from contextlib import ExitStack, contextmanager
from typing import Any

import numpy as np

from trainer.behaviour.policies import BehaviourSpec, build_policy
from trainer.sim.envs import make_env

STATE_FIELDS = ("qpos", "qvel", "mocap_pos", "mocap_quat")  # SimState, in its order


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
    """One episode's arrays, each step written in place into arrays made at its start."""
    obs = env.reset(seed=seed)
    if hasattr(policy, "rng"):
        policy.rng = np.random.default_rng(seed + 1)  # episode-level reproducibility
    st = env.sim_state()
    out = {"obs": np.empty((horizon, len(obs)), np.float32),
           "obs_full": np.empty((horizon, len(env.full_obs)), np.float32),
           "action": np.empty((horizon, env.action_dim), np.float32),
           "reward": np.empty(horizon, np.float32), "success": np.empty(horizon, bool),
           **{k: np.empty((horizon, *np.shape(getattr(st, k)))) for k in STATE_FIELDS}}
    layout = env.layout
    t = 0
    while t < horizon:
        for k in STATE_FIELDS:
            out[k][t] = getattr(st, k)
        out["obs"][t] = obs
        out["obs_full"][t] = env.full_obs
        action = policy.act(env, obs)
        obs, reward, done, info = env.step(action)
        out["action"][t], out["reward"][t], out["success"][t] = action, reward, info["success"]
        t += 1
        if done:
            break
        st = env.sim_state()
    out = {k: v[:t] for k, v in out.items()}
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
    results = _map(_run_chunk, jobs, workers, progress)
    return {k: np.concatenate([r[k] for r in results]) for k in results[0]}


def _map(fn: Callable, jobs: list, workers: int | None,
         progress: Callable[[int], None] | None) -> list:
    """Map `fn` over `jobs` on `workers` processes, results in job order: this process and
    `workers - 1` spawned ones (one env each) each take the next job when they finish one, so no
    process start is spent on a process that only waits. `progress` hears episodes done, always in
    this thread."""
    workers = workers or min(len(jobs), os.cpu_count() or 1)
    results: list = [None] * len(jobs)
    pending = iter(range(len(jobs)))
    finished: queue.SimpleQueue[tuple[int, Any, BaseException | None]] = queue.SimpleQueue()
    lock, stop = threading.Lock(), threading.Event()

    def take() -> int | None:
        with lock:
            return None if stop.is_set() else next(pending, None)

    def absorb(item: tuple[int, Any, BaseException | None]) -> None:
        """Take in a job another process finished (or raise its error)."""
        i, r, error = item
        if error is not None:
            stop.set()
            raise error
        results[i] = r
        if progress:
            progress(len(r["level"]))

    def elsewhere(pool: ProcessPoolExecutor) -> None:
        while (i := take()) is not None:
            try:
                finished.put((i, pool.submit(fn, jobs[i]).result(), None))
            except BaseException as e:  # noqa: BLE001 - raised in this process's thread by absorb()
                finished.put((i, None, e))
                return

    with ExitStack() as stack:
        threads = []
        if workers > 1:
            pool = stack.enter_context(ProcessPoolExecutor(workers - 1, mp_context=mp.get_context("spawn")))
            threads = [threading.Thread(target=elsewhere, args=(pool,), daemon=True) for _ in range(workers - 1)]

            def join_threads() -> None:
                for t in threads:
                    t.join()

            stack.callback(join_threads)
            stack.callback(stop.set)  # first (callbacks run last in, first out): no new jobs
            for t in threads:
                t.start()
        done = 0
        with torch_threads_restored():
            while (i := take()) is not None:
                results[i] = fn(jobs[i])
                if progress:
                    progress(len(results[i]["level"]))
                done += 1
                while not finished.empty():
                    absorb(finished.get())
                    done += 1
        while done < len(jobs):
            absorb(finished.get())
            done += 1
    return results


@contextmanager
def torch_threads_restored() -> Iterator[None]:
    """Put back torch's thread count, which SAC levels set to 1 (`run_episodes`), for whatever
    this process runs next."""
    torch = sys.modules.get("torch")
    before = torch.get_num_threads() if torch is not None else None
    try:
        yield
    finally:
        torch = sys.modules.get("torch")
        if torch is not None and before is not None:
            torch.set_num_threads(before)


def episode_summary(rollouts: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Per-episode success (at any step) and return."""
    return {
        "success": rollouts["success"].any(axis=1),
        "return": rollouts["reward"].sum(axis=1),
    }
