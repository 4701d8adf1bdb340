"""SAC behaviour policies (the paper's way of getting graded data, appendix E).

`train_sac` trains stable-baselines3's SAC on one of our tasks and saves a checkpoint every
`checkpoint_every` steps together with its evaluation (success rate and mean return over a few
stochastic episodes) in `checkpoints.json`, so that four checkpoints of graded quality can be
picked as behaviour levels: `paws dataset create --checkpoint a.zip --checkpoint b.zip ...`.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any, Optional

import numpy as np

from storage import paths
from trainer.sim.envs import DEFAULT_HORIZON, make_env

log = logging.getLogger(__name__)


def gym_adapter(task: str, seed: int, horizon: int):
    """Our env as a gymnasium.Env (time limit reported as truncation, never termination)."""
    import gymnasium as gym

    class TaskGymEnv(gym.Env):
        metadata: dict[str, Any] = {"render_modes": []}

        def __init__(self) -> None:
            self.env = make_env(task, seed=seed, horizon=horizon)
            self.observation_space = gym.spaces.Box(-np.inf, np.inf, (self.env.observation_dim,),
                                                    dtype=np.float32)
            self.action_space = gym.spaces.Box(-1.0, 1.0, (self.env.action_dim,), dtype=np.float32)

        def reset(self, *, seed: Optional[int] = None, options: Any = None):
            super().reset(seed=seed)
            if seed is None:
                seed = int(self.np_random.integers(0, 2**31 - 1))
            return self.env.reset(seed=seed).astype(np.float32), {}

        def step(self, action):
            obs, reward, done, info = self.env.step(action)
            return obs.astype(np.float32), reward, False, done, info

    return TaskGymEnv()


def evaluate_checkpoint(model: Any, task: str, horizon: int, episodes: int, seed: int) -> dict[str, float]:
    env = make_env(task, seed=seed, horizon=horizon)
    successes, returns = [], []
    for i in range(episodes):
        obs, done, ret, succ = env.reset(seed=seed + i), False, 0.0, False
        while not done:
            a, _ = model.predict(obs.astype(np.float32), deterministic=False)
            obs, r, done, info = env.step(a)
            ret += r
            succ |= info["success"]
        successes.append(succ)
        returns.append(ret)
    env.close()
    return {"success_rate": float(np.mean(successes)), "mean_return": float(np.mean(returns))}


def train_sac(task: str, steps: int, checkpoint_every: int, out: Optional[Path] = None, seed: int = 0,
              learning_starts: int = 5000, horizon: int = DEFAULT_HORIZON,
              hidden: tuple[int, ...] = (256, 256), eval_episodes: int = 5) -> Path:
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback

    out = Path(out) if out else paths.data_dir() / "sac" / f"{task}-s{seed}"
    out.mkdir(parents=True, exist_ok=True)
    index: list[dict[str, Any]] = []

    class Checkpoints(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps % checkpoint_every == 0:
                path = out / f"sac_{self.num_timesteps}.zip"
                self.model.save(path)
                entry = {"step": self.num_timesteps, "path": str(path),
                         **evaluate_checkpoint(self.model, task, horizon, eval_episodes, seed + 10_000)}
                index.append(entry)
                (out / "checkpoints.json").write_text(json.dumps(index, indent=1))
                log.warning("SAC %s step %d: success %.2f return %.1f", task, entry["step"],
                            entry["success_rate"], entry["mean_return"])
            return True

    model = SAC("MlpPolicy", gym_adapter(task, seed, horizon), seed=seed, device="cpu",
                learning_starts=min(learning_starts, steps), verbose=0,
                policy_kwargs={"net_arch": list(hidden)})
    model.learn(total_timesteps=steps, callback=Checkpoints())
    return out
