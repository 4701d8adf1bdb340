"""Our own SAC, written for one CPU process: the behaviour policies of the paper (appendix E, Table 8).

The paper's behaviour data for a task are four checkpoints of ONE SAC training run, chosen so that
their success rates are poor to good (suboptimality from inexperience, not injected noise). This
module trains that run: `train_sac` saves the actor every `checkpoint_every` env steps, evaluates it
(stochastically, as a behaviour policy acts) and appends the result to `checkpoints.json`;
`trainer.behaviour.levels` then picks the four checkpoints and writes their manifest.

The algorithm (Haarnoja et al. 2018, with automatic temperature):
- actor: MLP (2x256, ReLU) -> mean and log std of a Gaussian, squashed by tanh into [-1, 1];
- twin Q critics (one batched ensemble) with polyak-averaged target networks (tau 0.005);
- temperature alpha tuned to a target entropy of -|A|; Adam, lr 3e-4, batch 256, UTD 1, gamma 0.99;
- no terminal states: episodes end only at the horizon (a truncation), so every target bootstraps.

Differences from the paper's setup (which used a stock SAC and up to ~1M steps a task):
- Demonstrations (MetaWorld only): `demo_episodes` episodes of the scripted expert (deterministic
  actions, fresh seeds) are kept in their OWN buffer and every batch is drawn half from them, half
  from online data (RLPD's symmetric sampling, Ball et al. 2023). Measured on door-open-v3: 90-100 %
  success at 47.5k-50k env steps (~21 min on a shared 2-core CPU), against the paper's best
  checkpoint at 830k. The policy that acts and is saved is still the one stochastic SAC actor, so
  the checkpoints' quality comes from training progress alone. Locomotion: no expert, online only.
- LayerNorm (no affine) after every hidden layer of the critics (RLPD's guard against Q values
  extrapolating on actions far from the data).
- Raw MetaWorld rewards (up to 10 a step; `reward_scale` 1), 2.5k uniform random steps first.
- A shorter run with finer checkpoints (default every 2.5k steps, 50 evaluation episodes each):
  with demos success rises fast, and coarser checkpoints skip bands.
- Speed (one torch thread, batch 256, UTD 1): ~13 ms an update, ~50-70 env steps/s with updates on
  this shared 2-core machine, i.e. no faster per step than stable-baselines3 (57-100); the gain is in
  steps needed. bf16 autocast was ~15 % faster and torch.compile no faster: both left out.
- Evaluation: `eval_episodes` episodes with fixed seeds (distinct from training and demo seeds), run
  in lockstep with one batched actor forward pass per step; success = info["success"] at any step.

Resumable and cut-off safe: every file is written atomically (temporary file + rename). The full
training state (networks, targets, optimisers, alpha, both buffers, RNG states, step) is saved at
the first episode end after each checkpoint (and at the end of the run) to `state/`; re-running the
same command resumes from it, bit-for-bit equal to an uninterrupted run on one torch thread.
A run folder can also travel without its buffers (`trainer.behaviour.levels.snapshot`: networks,
alpha, RNG states, step, and the actors its levels may still take; a few MB where the buffers are
hundreds): resumed from such a folder, the run refills its online buffer with `learning_starts` steps
of its current policy before updating again (fresh optimisers where none travelled; the demos are
collected again, as they are seeded), and `progress.json` lists the steps it was refilled at.
Checkpoints are the actor's weights only: `actor_<step>.pt` (a state_dict) + `actor_<step>.json`.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Optional

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from storage import paths
from trainer.behaviour.actor import Actor, atomic_write, sample_action, save_actor, write_json
from trainer.behaviour.policies import ScriptedExpert
from trainer.memory import keep_freed_memory
from trainer.sim.envs import DEFAULT_HORIZON, METAWORLD_TASKS, make_env

EVAL_SEED_BASE = 1_000_000_000  # eval episode i uses seed EVAL_SEED_BASE + i
CONFIRM_SEED_BASE = 1_200_000_000  # a level's confirmation episodes (trainer.behaviour.levels), fresh seeds
DEMO_SEED_BASE = 1_500_000_000  # demo episode i of a run with seed s: DEMO_SEED_BASE + 1000 s + i
TRAIN_SEED_MAX = 900_000_000  # training episodes draw their seeds below this
STATE_FORMAT = 1


@dataclass
class SACConfig:
    task: str
    seed: int = 0
    steps: int = 300_000
    checkpoint_every: int = 2_500
    eval_episodes: int = 50
    horizon: int = DEFAULT_HORIZON
    hidden: tuple[int, ...] = (256, 256)
    batch_size: int = 256
    utd: int = 1
    gamma: float = 0.99
    tau: float = 0.005
    lr: float = 3e-4
    init_alpha: float = 1.0
    learning_starts: int = 2_500
    """Uniform random actions (and no updates) for this many env steps."""
    demo_episodes: int = 25
    """Scripted-expert episodes in the demo buffer (MetaWorld tasks; 0 disables demos)."""
    demo_share: float = 0.5
    critic_layernorm: bool = True
    reward_scale: float = 1.0
    buffer_size: int = 1_000_000
    threads: int = 1

    def uses_demos(self) -> bool:
        return self.task in METAWORLD_TASKS and self.demo_episodes > 0 and self.demo_share > 0

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["hidden"] = list(self.hidden)
        return d


# --- networks ------------------------------------------------------------------------------------

class Critics(nn.Module):
    """`n` Q networks evaluated at once: weights (n, in, out), one batched matmul per layer."""

    def __init__(self, in_dim: int, hidden: tuple[int, ...] = (256, 256), n: int = 2, layernorm: bool = True):
        super().__init__()
        dims = [in_dim, *hidden, 1]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for i, o in zip(dims[:-1], dims[1:]):
            bound = 1.0 / math.sqrt(i)  # nn.Linear's default initialisation
            self.weights.append(nn.Parameter(torch.empty(n, i, o).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(n, 1, o).uniform_(-bound, bound)))
        self.layernorm = layernorm

    def forward(self, obs: torch.Tensor, act: torch.Tensor, detach: bool = False) -> torch.Tensor:
        """(B, D), (B, A) -> Q values (n, B). `detach`: no gradient into the critics' parameters."""
        x = torch.cat([obs, act], dim=-1)
        last = len(self.weights) - 1
        for k, (w, b) in enumerate(zip(self.weights, self.biases)):
            if detach:
                w, b = w.detach(), b.detach()
            x = torch.baddbmm(b, x, w) if x.dim() == 3 else torch.matmul(x, w) + b
            if k < last:
                if self.layernorm:
                    x = F.layer_norm(x, x.shape[-1:])
                x = F.relu(x)
        return x.squeeze(-1)


# --- replay buffers -------------------------------------------------------------------------------

class ReplayBuffer:
    """Preallocated float32 arrays; a ring once full."""

    FIELDS = ("obs", "act", "rew", "next_obs")

    def __init__(self, capacity: int, obs_dim: int, act_dim: int):
        self.capacity = int(capacity)
        self.obs = np.zeros((capacity, obs_dim), np.float32)
        self.act = np.zeros((capacity, act_dim), np.float32)
        self.rew = np.zeros((capacity,), np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), np.float32)
        self.size = 0
        self.ptr = 0

    def add(self, obs: np.ndarray, act: np.ndarray, rew: float, next_obs: np.ndarray) -> None:
        i = self.ptr
        self.obs[i], self.act[i], self.rew[i], self.next_obs[i] = obs, act, rew, next_obs
        self.ptr = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def get(self, idx: np.ndarray) -> tuple[np.ndarray, ...]:
        return self.obs[idx], self.act[idx], self.rew[idx], self.next_obs[idx]

    def state(self) -> dict[str, np.ndarray]:
        n = self.size
        return {"obs": self.obs[:n], "act": self.act[:n], "rew": self.rew[:n], "next_obs": self.next_obs[:n],
                "ptr": np.array(self.ptr), "size": np.array(n)}

    def load(self, state: dict[str, np.ndarray]) -> None:
        n = int(state["size"])
        if n > self.capacity:
            raise ValueError(f"saved buffer holds {n} transitions, capacity is {self.capacity}")
        for f in self.FIELDS:
            getattr(self, f)[:n] = state[f]
        self.size, self.ptr = n, int(state["ptr"])


# --- evaluation ----------------------------------------------------------------------------------

class Evaluator:
    """`episodes` envs stepped in lockstep with a stochastic actor (one batched forward per step);
    episode i uses seed `seed_base + i`."""

    def __init__(self, task: str, episodes: int, horizon: int, seed_base: int = EVAL_SEED_BASE):
        self.task, self.episodes, self.horizon, self.seed_base = task, episodes, horizon, seed_base
        self.envs = [make_env(task, seed=seed_base + i, horizon=horizon) for i in range(episodes)]

    @torch.no_grad()
    def __call__(self, actor: Actor, rng: np.random.Generator) -> dict[str, float]:
        obs = np.stack([env.reset(seed=self.seed_base + i) for i, env in enumerate(self.envs)]).astype(np.float32)
        returns = np.zeros(self.episodes)
        success = np.zeros(self.episodes, bool)
        for _ in range(self.horizon):
            mean, log_std = actor(torch.from_numpy(obs))
            noise = torch.from_numpy(rng.standard_normal(mean.shape).astype(np.float32))
            act = sample_action(mean, log_std, noise)[0].numpy()
            for i, env in enumerate(self.envs):
                o, r, _, info = env.step(act[i])
                obs[i] = o
                returns[i] += r
                success[i] |= info["success"]
        return {"success_rate": float(success.mean()), "mean_return": float(returns.mean()),
                "episodes": self.episodes}

    def close(self) -> None:
        for env in self.envs:
            env.close()


def collect_demos(task: str, seed: int, episodes: int, horizon: int, buffer: ReplayBuffer) -> dict[str, float]:
    """Scripted-expert episodes (deterministic actions, fresh seeds) into `buffer`."""

    expert = ScriptedExpert(task)
    env = make_env(task, seed=DEMO_SEED_BASE + 1000 * seed, horizon=horizon)
    successes, returns = [], []
    for i in range(episodes):
        obs, done, ret, succ = env.reset(seed=DEMO_SEED_BASE + 1000 * seed + i), False, 0.0, False
        while not done:
            if env.full_obs is None:
                raise RuntimeError(f"{task}: the environment has no full observation after reset")
            a = expert.action(env.full_obs)
            nxt, r, done, info = env.step(a)
            buffer.add(obs, a, r, nxt)
            obs, ret, succ = nxt, ret + r, succ or info["success"]
        successes.append(succ)
        returns.append(ret)
    env.close()
    return {"episodes": episodes, "success_rate": float(np.mean(successes)), "mean_return": float(np.mean(returns))}


# --- the learner ---------------------------------------------------------------------------------

@dataclass
class _Stats:
    """Running sums of training diagnostics between two checkpoints."""

    sums: dict[str, float] = field(default_factory=dict)
    n: int = 0

    def add(self, **values: float) -> None:
        for k, v in values.items():
            self.sums[k] = self.sums.get(k, 0.0) + v
        self.n += 1

    def means(self) -> dict[str, float]:
        return {k: v / self.n for k, v in self.sums.items()} if self.n else {}


class SAC:
    """Networks, optimisers and the update; `Trainer` runs the env loop around it."""

    def __init__(self, cfg: SACConfig, obs_dim: int, act_dim: int):
        self.cfg = cfg
        self.actor = Actor(obs_dim, act_dim, cfg.hidden)
        self.critic = Critics(obs_dim + act_dim, cfg.hidden, n=2, layernorm=cfg.critic_layernorm)
        self.target = Critics(obs_dim + act_dim, cfg.hidden, n=2, layernorm=cfg.critic_layernorm)
        self.target.load_state_dict(self.critic.state_dict())
        self.target.requires_grad_(False)
        self.log_alpha = torch.tensor(math.log(cfg.init_alpha), requires_grad=True)
        self.target_entropy = -float(act_dim)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr, foreach=True)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.lr, foreach=True)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=cfg.lr, foreach=True)
        self._critic_params: list[torch.Tensor] = list(self.critic.parameters())
        self._target_params: list[torch.Tensor] = list(self.target.parameters())

    @torch.no_grad()
    def act(self, obs: np.ndarray, noise: np.ndarray) -> np.ndarray:
        mean, log_std = self.actor(torch.from_numpy(obs.astype(np.float32))[None])
        return sample_action(mean, log_std, torch.from_numpy(noise.astype(np.float32))[None])[0][0].numpy()

    def update(self, obs: torch.Tensor, act: torch.Tensor, rew: torch.Tensor, next_obs: torch.Tensor) -> dict[str, float]:
        cfg = self.cfg
        alpha = self.log_alpha.exp().detach()
        # critics: soft Bellman targets from the target networks (no terminals: always bootstrap)
        with torch.no_grad():
            mean2, log_std2 = self.actor(next_obs)
            a2, logp2 = sample_action(mean2, log_std2)
            q_next = self.target(next_obs, a2).min(0).values
            y = cfg.reward_scale * rew + cfg.gamma * (q_next - alpha * logp2)
        q = self.critic(obs, act)
        critic_loss = 0.5 * (q - y).pow(2).mean(1).sum()
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()
        # actor: maximise min Q - alpha log pi (no gradient into the critics' parameters)
        mean, log_std = self.actor(obs)
        a_pi, logp = sample_action(mean, log_std)
        q_pi = self.critic(obs, a_pi, detach=True).min(0).values
        actor_loss = (alpha * logp - q_pi).mean()
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_opt.step()
        # temperature
        alpha_loss = -(self.log_alpha * (logp.detach().mean() + self.target_entropy))
        self.alpha_opt.zero_grad(set_to_none=True)
        alpha_loss.backward()
        self.alpha_opt.step()
        with torch.no_grad():
            torch._foreach_lerp_(self._target_params, self._critic_params, cfg.tau)
        return {"critic_loss": critic_loss.item(), "q": q.mean().item(), "alpha": alpha.item(),
                "entropy": -logp.mean().item()}

    def state_dict(self) -> dict[str, Any]:
        return {"actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
                "target": self.target.state_dict(), "log_alpha": self.log_alpha.detach().clone(),
                "actor_opt": self.actor_opt.state_dict(), "critic_opt": self.critic_opt.state_dict(),
                "alpha_opt": self.alpha_opt.state_dict()}

    def load_state_dict(self, s: dict[str, Any]) -> None:
        self.actor.load_state_dict(s["actor"])
        self.critic.load_state_dict(s["critic"])
        self.target.load_state_dict(s["target"])
        with torch.no_grad():
            self.log_alpha.copy_(s["log_alpha"])
        if "actor_opt" in s:  # a snapshot carries no optimiser state: the optimisers start afresh
            self.actor_opt.load_state_dict(s["actor_opt"])
            self.critic_opt.load_state_dict(s["critic_opt"])
            self.alpha_opt.load_state_dict(s["alpha_opt"])


# Config fields a resumed run must share with the saved one (steps, eval and checkpoint cadence may change).
_RESUME_KEYS = ("task", "seed", "horizon", "hidden", "batch_size", "utd", "gamma", "tau", "lr", "init_alpha",
                "learning_starts", "demo_episodes", "demo_share", "critic_layernorm", "reward_scale", "buffer_size")


class Trainer:
    def __init__(self, cfg: SACConfig, out: Path, report: Callable[[str], None],
                 stop: Optional[Callable[[list[dict[str, Any]]], bool]] = None):
        self.cfg, self.out, self.report, self.stop = cfg, out, report, stop
        self.env = make_env(cfg.task, seed=cfg.seed, horizon=cfg.horizon)
        obs_dim, act_dim = self.env.observation_dim, self.env.action_dim
        torch.manual_seed(cfg.seed)
        self.sac = SAC(cfg, obs_dim, act_dim)
        # the capacity must not depend on `steps` (a resumed run may extend them); untouched pages of
        # np.zeros are never allocated, so a large capacity costs nothing until it fills
        self.online = ReplayBuffer(cfg.buffer_size, obs_dim, act_dim)
        self.demos = ReplayBuffer(cfg.demo_episodes * cfg.horizon if cfg.uses_demos() else 1, obs_dim, act_dim)
        self.rng = np.random.default_rng(cfg.seed)
        self.step = 0
        self.episodes = 0
        self.index: list[dict[str, Any]] = []
        self.demo_summary: dict[str, float] = {}
        self.evaluator: Optional[Evaluator] = None
        self.stats = _Stats()
        self.refills: list[int] = []  # the steps it resumed at without its buffers

    # --- state ---
    @property
    def state_dir(self) -> Path:
        return self.out / "state"

    def save_state(self) -> None:
        d = self.state_dir
        d.mkdir(parents=True, exist_ok=True)
        torch_state = {"format": STATE_FORMAT, "sac": self.sac.state_dict(), "torch_rng": torch.get_rng_state()}
        atomic_write(d / "learner.pt", lambda p: torch.save(torch_state, p))

        def buffers(p: Path) -> None:
            # Any values: mypy would otherwise match the arrays against savez's allow_pickle
            arrays: dict[str, Any] = {**{f"online_{k}": v for k, v in self.online.state().items()},
                                      **{f"demo_{k}": v for k, v in self.demos.state().items()}}
            with open(p, "wb") as f:
                np.savez(f, **arrays)

        atomic_write(d / "buffers.npz", buffers)
        # written last: it names the step the other two files belong to
        write_json(d / "progress.json", {"format": STATE_FORMAT, "step": self.step, "episodes": self.episodes,
                                         "config": self.cfg.to_dict(), "demos": self.demo_summary,
                                         "numpy_rng": self.rng.bit_generator.state,
                                         **({"refills": self.refills} if self.refills else {})})

    def try_resume(self) -> bool:
        d = self.state_dir
        if not (d / "progress.json").is_file():
            return False
        progress = json.loads((d / "progress.json").read_text())
        saved = progress["config"]
        mine = self.cfg.to_dict()
        diff = [k for k in _RESUME_KEYS if saved.get(k) != mine[k]]
        if diff:
            raise ValueError(f"{self.out} holds a run with other settings ({', '.join(f'{k}={saved.get(k)!r}' for k in diff)}); "
                             "use another --out or the same settings")
        torch_state = torch.load(d / "learner.pt", map_location="cpu", weights_only=False)
        self.sac.load_state_dict(torch_state["sac"])
        torch.set_rng_state(torch_state["torch_rng"])
        self.rng.bit_generator.state = progress["numpy_rng"]
        self.step, self.episodes, self.demo_summary = progress["step"], progress["episodes"], progress["demos"]
        self.refills = list(progress.get("refills", []))
        if (d / "buffers.npz").is_file():
            with np.load(d / "buffers.npz") as z:
                self.online.load({k[len("online_"):]: z[k] for k in z.files if k.startswith("online_")})
                self.demos.load({k[len("demo_"):]: z[k] for k in z.files if k.startswith("demo_")})
        else:  # a snapshot: the online buffer refills before updates resume (`run`)
            self.refills.append(self.step)
            if self.cfg.uses_demos():
                collect_demos(self.cfg.task, self.cfg.seed, self.cfg.demo_episodes, self.cfg.horizon, self.demos)
        index_path = self.out / "checkpoints.json"
        if index_path.is_file():  # later entries are recomputed (identically) from the saved state
            self.index = [e for e in json.loads(index_path.read_text()) if e["step"] <= self.step]
        return True

    # --- checkpoints ---
    def checkpoint(self, elapsed: float) -> None:
        cfg = self.cfg
        path = self.out / f"actor_{self.step:09d}.pt"
        save_actor(self.sac.actor, path, {"task": cfg.task, "step": self.step, "seed": cfg.seed,
                                          "horizon": cfg.horizon})
        entry: dict[str, Any] = {"step": self.step, "path": path.name}
        if cfg.eval_episodes > 0:
            if self.evaluator is None:
                self.evaluator = Evaluator(cfg.task, cfg.eval_episodes, cfg.horizon)
            t0 = time.perf_counter()
            entry.update(self.evaluator(self.sac.actor, np.random.default_rng([cfg.seed, self.step])))
            entry["eval_s"] = round(time.perf_counter() - t0, 2)
        entry["train"] = {k: round(v, 5) for k, v in self.stats.means().items()}
        entry["wall_s"] = round(elapsed, 1)
        self.stats = _Stats()
        self.index.append(entry)
        write_json(self.out / "checkpoints.json", self.index)
        t = entry["train"]
        self.report(f"{cfg.task} step {self.step}: success {entry.get('success_rate', float('nan')):.2f} "
                    f"return {entry.get('mean_return', float('nan')):.1f} | q {t.get('q', 0):.1f} "
                    f"alpha {t.get('alpha', 0):.3f} entropy {t.get('entropy', 0):.2f} "
                    f"critic loss {t.get('critic_loss', 0):.2f} | {elapsed:.0f} s")

    # --- the loop ---
    def _batch(self) -> tuple[torch.Tensor, ...]:
        cfg = self.cfg
        n_demo = int(round(cfg.batch_size * cfg.demo_share)) if cfg.uses_demos() else 0
        on = self.online.get(self.rng.integers(0, self.online.size, cfg.batch_size - n_demo))
        if n_demo:
            de = self.demos.get(self.rng.integers(0, self.demos.size, n_demo))
            on = tuple(np.concatenate([a, b]) for a, b in zip(on, de))
        return tuple(torch.from_numpy(x) for x in on)

    def run(self) -> Path:
        cfg = self.cfg
        self.out.mkdir(parents=True, exist_ok=True)
        write_json(self.out / "config.json", cfg.to_dict())
        resumed = self.try_resume()
        if resumed:
            refill = (f" without its replay buffers: {cfg.learning_starts} steps of the current policy refill it "
                      "before updates resume") if self.online.size == 0 else ""
            self.report(f"resuming {self.out} at step {self.step}{refill}")
        elif cfg.uses_demos():
            self.demo_summary = collect_demos(cfg.task, cfg.seed, cfg.demo_episodes, cfg.horizon, self.demos)
            self.report(f"demos: {self.demo_summary}")
        t0 = time.perf_counter() - (self.index[-1]["wall_s"] if self.index else 0.0)
        state_due = False
        stopping = self.stop is not None and bool(self.index) and self.stop(self.index)
        obs = None
        while self.step < cfg.steps and not (stopping and obs is None):
            if obs is None:  # a new episode (a resumed mid-episode state also starts one)
                obs = self.env.reset(seed=int(self.rng.integers(0, TRAIN_SEED_MAX)))
            if self.step < cfg.learning_starts:
                a = self.rng.uniform(-1.0, 1.0, self.env.action_dim)
            else:
                a = self.sac.act(obs, self.rng.standard_normal(self.env.action_dim))
            nxt, r, done, _ = self.env.step(a)
            self.online.add(obs, a, r, nxt)
            obs = nxt
            self.step += 1
            if self.online.size >= cfg.learning_starts:  # in a run never refilled: step >= learning_starts
                for _ in range(cfg.utd):
                    self.stats.add(**self.sac.update(*self._batch()))
            if self.step % cfg.checkpoint_every == 0:
                self.checkpoint(time.perf_counter() - t0)
                state_due = True
                stopping = self.stop is not None and self.stop(self.index)
            if done:
                obs = None
                self.episodes += 1
                if state_due:
                    self.save_state()
                    state_due = False
        if not resumed or self.step > int(json.loads((self.state_dir / "progress.json").read_text())["step"]):
            self.save_state()
        if self.evaluator is not None:
            self.evaluator.close()
        return self.out


def default_folder(task: str, seed: int) -> Path:
    return paths.data_dir() / "sac" / f"{task}-s{seed}"


def _stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def train_sac(task: str, steps: int, checkpoint_every: int, out: Optional[Path] = None, seed: int = 0,
              learning_starts: int = 2_500, horizon: int = DEFAULT_HORIZON, hidden: tuple[int, ...] = (256, 256),
              eval_episodes: int = 50, report: Callable[[str], None] = _stderr,
              stop: Optional[Callable[[list[dict[str, Any]]], bool]] = None, **options: Any) -> Path:
    """Train (or resume) one SAC run; returns its folder (actor checkpoints, checkpoints.json, state/).

    `stop(index)`, asked after every checkpoint with the run's checkpoint index, ends the run early
    (at the end of that episode, state saved) once it returns True, e.g. when four levels are found.
    `options` are further `SACConfig` fields (demo_episodes, batch_size, reward_scale, ...)."""
    if steps < 1 or checkpoint_every < 1:
        raise ValueError("steps and checkpoint_every must be >= 1")
    cfg = SACConfig(task=task, seed=seed, steps=steps, checkpoint_every=checkpoint_every, eval_episodes=eval_episodes,
                    horizon=horizon, hidden=tuple(hidden), learning_starts=learning_starts, **options)
    out = Path(out) if out else default_folder(task, seed)
    threads = torch.get_num_threads()
    torch.set_num_threads(cfg.threads)
    keep_freed_memory()
    try:
        return Trainer(cfg, out, report, stop).run()
    finally:
        torch.set_num_threads(threads)
