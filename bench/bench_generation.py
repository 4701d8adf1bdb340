"""Behaviour-data generation throughput for one task: env steps/s, rollouts/s, MB per 1000 episodes.

    .venv/bin/python -m bench.bench_generation [--task door-open-v3] [--episodes-per-level 50]

Runs `create_dataset` (all fields, all cores) in a temporary data folder and measures the whole
call, including process start and writing the compressed arrays. The raw reference is the env
wrapper stepping the dataset's own episodes again (their seeds and stored actions) in one process,
times the processes: the simulator's share of the work. Uniform random actions are printed too:
they make cheaper steps than a behaviour policy's (fewer contacts).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

from bench.record import report


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="door-open-v3")
    ap.add_argument("--episodes-per-level", type=int, default=50)
    ap.add_argument("--segments", type=int, default=2000)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--raw-steps", type=int, default=5000, help="steps of each raw reference")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        os.environ["PAWS_DATA_DIR"] = d
        import numpy as np

        from storage.datasets import dataset_folder
        from trainer.behaviour.datasets import create_dataset

        t0 = time.perf_counter()
        row = create_dataset(args.task, args.episodes_per_level, args.segments, seed=0,
                             workers=args.workers)
        dt = time.perf_counter() - t0
        folder = dataset_folder(row)
        size = sum(f.stat().st_size for f in folder.iterdir())
        with np.load(folder / "rollouts.npz") as z:
            actions, episode_seeds = z["action"], z["episode_seed"]
    steps = row.n_episodes * row.horizon
    workers = args.workers or os.cpu_count() or 1
    print(f"task {args.task}: {row.n_episodes} episodes x {row.horizon} steps on "
          f"{workers} processes in {dt:.1f} s (process start and writing included)")
    print(f"env steps/s      {steps / dt:,.0f}")
    print(f"rollouts/s       {row.n_episodes / dt:.2f}")
    print(f"MB/1000 episodes {size / 1e6 / row.n_episodes * 1000:.1f}  (dataset folder {size / 1e6:.1f} MB)")
    replay = replay_steps_per_s(args.task, row.horizon, actions, episode_seeds, args.raw_steps)
    print(f"raw env steps/s  {replay:,.0f}  (one process, the dataset's own episodes: their seeds "
          f"and actions, no policy, nothing stored)")
    raw = raw_steps_per_s(args.task, row.horizon, args.raw_steps)
    print(f"raw env steps/s  {raw:,.0f}  (one process, uniform random actions: a cheaper step, "
          f"the arm rarely touches anything), ratio {steps / dt / (raw * workers):.2f}")
    report(f"generation env steps/s on {workers} processes, against the raw env x {workers}",
           steps / dt, replay * workers, "env steps/s", "the env wrapper replaying the episodes' actions, x processes",
           goal=0.8, command=f"bench_generation.py --episodes-per-level {args.episodes_per_level} "
                             f"--segments {args.segments}")


def replay_steps_per_s(task: str, horizon: int, actions, episode_seeds, n: int) -> float:
    """The env wrapper alone in one process, stepping episodes of the dataset again: the same
    seed, then the stored actions, about `n` steps taken evenly across the levels."""
    import numpy as np

    from trainer.sim.envs import make_env

    env = make_env(task, seed=0, horizon=horizon)
    picked = np.linspace(0, len(actions) - 1, max(1, min(len(actions), n // horizon))).round().astype(int)
    t0 = time.perf_counter()
    for e in picked:
        env.reset(seed=int(episode_seeds[e]))
        for a in actions[e].astype(np.float64):
            env.step(a)
    dt = time.perf_counter() - t0
    env.close()
    return len(picked) * horizon / dt


def raw_steps_per_s(task: str, horizon: int, n: int) -> float:
    """The env wrapper alone in one process: `n` steps of uniform random actions, resets included
    (the environment is made before the clock starts)."""
    import numpy as np

    from trainer.sim.envs import make_env

    env = make_env(task, seed=0, horizon=horizon)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (n, env.action_dim)).astype(np.float32)
    env.reset(seed=0)
    t0 = time.perf_counter()
    for a in actions:
        if env.step(a)[2]:  # done: at the horizon
            env.reset(seed=int(rng.integers(2**31)))
    dt = time.perf_counter() - t0
    env.close()
    return n / dt


if __name__ == "__main__":
    main()
