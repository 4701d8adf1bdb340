"""P-IQL: a preference reward model, then Implicit Q-Learning (Kostrikov et al. 2022) on D.

1. Reward model r_psi(s, a) trained with the Bradley-Terry loss over summed per-step rewards
   (the form of Eq. 1-2 with r in place of A) until its held-out loss stops improving (no better
   value for `reward_patience` checks) or a step cap; the best model on the held-out pairs is kept.
2. Every step of D is relabelled with r_psi. IQL on the transitions (s_t, a_t, r_t, s_{t+1}) inside
   each segment: V by expectile regression on min(Q1, Q2)_target (expectile 0.7), Q1, Q2 by
   r + gamma V(s') (gamma 0.99), targets by Polyak averaging (0.005).
3. The shared Gaussian policy by advantage-weighted regression: per-step weights
   exp((Q - V) / temperature), temperature 1/3 (Table 9), clipped at 100 (IQL's choice).

Differences from the paper/CPL's P-IQL: the critic is trained first and the policy after (IQL's
critic does not depend on the policy, so the result is the same as training them together up to
the schedule); the reward net stops at its held-out plateau instead of a fixed 50k steps (Table 9),
which on a few hundred pairs comes far earlier; critic and policy steps and network widths are CPU
defaults.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Optional, Protocol

import numpy as np
import torch
import torch.nn as nn

from trainer import seeds
from trainer.learn import data as offline
from trainer.learn import maths
from trainer.learn.data import DataConfig, OfflineData
from trainer.learn.evaluation import EvalConfig
from trainer.learn.metrics import Tracker
from trainer.learn.policy import PolicyConfig, PolicyFitter, Result, RuntimeConfig, autocast, mlp, setup


@dataclass
class Config:
    data: DataConfig = field(default_factory=DataConfig)
    """Which dataset and labels."""
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    """The shared policy network and its optimiser (Table 9: lr 3e-4)."""
    eval: EvalConfig = field(default_factory=EvalConfig)
    """The shared evaluation schedule."""
    runtime: RuntimeConfig = field(default_factory=RuntimeConfig)
    """Device, threads, bf16."""
    seed: int = 0
    """Seed for splits, batches, initialisation and evaluation layouts."""
    hidden: int = 256
    """Width of the reward, Q and V networks (2 hidden layers; reward net 3)."""
    lr: float = 3e-4
    """Learning rate of reward model and critics (Table 9: 3e-4)."""
    reward_steps: int = 20000
    """Cap on reward-model steps (Table 9: 50000); the held-out plateau usually ends it first."""
    reward_patience: int = 10
    """Stop after this many checks without a lower held-out loss."""
    reward_batch: int = 64
    """Labelled pairs per reward-model step."""
    reward_check_every: int = 25
    """Measure held-out accuracy every this many reward steps; the best model is kept."""
    critic_steps: int = 10000
    """IQL critic steps."""
    critic_batch: int = 512
    """Transitions per critic step."""
    gamma: float = 0.99
    """Discount (Table 9: 0.99)."""
    expectile: float = 0.7
    """IQL expectile (Table 9: 0.7)."""
    temperature: float = 1 / 3
    """AWR temperature: weights exp((Q - V) / temperature) (Table 9: 0.3333)."""
    max_weight: float = 100.0
    """Clip of the AWR weights."""
    polyak: float = 0.005
    """Target network averaging rate."""
    steps: int = 20000
    """Policy gradient steps."""


PRESETS: dict[str, dict] = {"cpu": {}, "paper": {"reward_steps": 50000, "critic_steps": 200000,
                                                 "steps": 500000, "eval": {"every": 5000},
                                                 "runtime": {"bf16": False}}}


class StepNet(nn.Module):
    """f(x) per step for x = concat(inputs): (..., D) -> (...)."""

    def __init__(self, inp: int, hidden: int, depth: int):
        super().__init__()
        self.net = mlp(inp, hidden, depth, 1)

    def forward(self, *xs: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat(xs, -1)).squeeze(-1)


def train_reward(cfg: Config, data: OfflineData, tracker: Tracker,
                 device: torch.device) -> tuple[StepNet, dict[str, float]]:
    model = StepNet(data.obs_dim + data.action_dim, cfg.hidden, 3).to(device)

    def scores(b: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        with autocast(cfg.runtime, device):
            r1 = model(b["obs_1"], b["action_1"])  # (B, T)
            r2 = model(b["obs_2"], b["action_2"])
        return maths.segment_scores(r1.float()), maths.segment_scores(r2.float())

    stats = fit_preference_model(model, scores, data, tracker, torch.optim.Adam(model.parameters(), lr=cfg.lr),
                                 seeds.rng(cfg.seed, seeds.PIQL_REWARD_BATCHES), device, steps=cfg.reward_steps,
                                 patience=cfg.reward_patience, batch=cfg.reward_batch,
                                 check_every=cfg.reward_check_every)
    return model, stats


Scores = Callable[[dict[str, torch.Tensor]], tuple[torch.Tensor, torch.Tensor]]


def fit_preference_model(model: nn.Module, scores: Scores, data: OfflineData, tracker: Tracker,
                         opt: torch.optim.Optimizer, rng: np.random.Generator, device: torch.device, *,
                         steps: int, patience: int, batch: int, check_every: int) -> dict[str, float]:
    """Bradley-Terry on the training pairs (Eq. 2 over `scores`, the two segments' predicted
    returns) until the held-out loss has not fallen for `patience` checks or `steps`; the best model
    on the held-out pairs (the training pairs where none are held out) is loaded and left in eval mode."""
    if len(data.train["label"]) == 0:
        raise ValueError("no labelled pairs to learn the reward model from")
    monitor = data.val if len(data.val["label"]) else data.train
    best_loss, best_acc, best_step, stale = float("inf"), -1.0, 0, 0
    best_state = copy.deepcopy(model.state_dict())
    step = 0
    while step < steps and stale < patience:
        step += 1
        b = offline.pair_batch(data, data.train, offline.batch_indices(len(data.train["label"]), batch, rng), device)
        loss = maths.bt_loss(*scores(b), b["label"])  # Eq. 2 with r in place of A
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if step % check_every == 0 or step == steps:
            with torch.no_grad():
                model.eval()
                mb = offline.pair_batch(data, monitor, np.arange(len(monitor["label"])), device)
                s1, s2 = scores(mb)
                val_loss = maths.bt_loss(s1, s2, mb["label"]).item()
                acc = maths.preference_accuracy(s1, s2, mb["label"]).item()
                model.train()
            tracker.log(step, {"train/reward_loss": loss.item(), "train/reward_val_loss": val_loss,
                               "train/reward_val_accuracy": acc})
            if val_loss < best_loss:
                best_loss, best_acc, best_step, stale = val_loss, acc, step, 0
                best_state = copy.deepcopy(model.state_dict())
            else:
                stale += 1
            tracker.check_cancel()
    model.load_state_dict(best_state)
    model.eval()
    return {"train/reward_val_accuracy_best": best_acc, "train/reward_val_loss_best": best_loss,
            "train/reward_steps": step, "train/reward_best_step": best_step}


class CriticConfig(Protocol):
    """What the IQL critic reads of a config (P-IQL's, Preference Transformer's)."""

    seed: int
    hidden: int
    lr: float
    critic_steps: int
    critic_batch: int
    gamma: float
    expectile: float
    polyak: float


def train_critic(cfg: CriticConfig, data: OfflineData, rewards: np.ndarray, tracker: Tracker,
                 device: torch.device) -> np.ndarray:
    """IQL on the segments' transitions; returns advantages Q(s, a) - V(s) for D: (K, T)."""
    k, t = data.obs.shape[:2]
    obs = torch.as_tensor(data.obs, device=device)  # (K, T, D_obs)
    act = torch.as_tensor(data.action, device=device)  # (K, T, D_act)
    rew = torch.as_tensor(rewards, dtype=torch.float32, device=device)  # (K, T)
    d_in = data.obs_dim + data.action_dim
    q1, q2 = StepNet(d_in, cfg.hidden, 2).to(device), StepNet(d_in, cfg.hidden, 2).to(device)
    v = StepNet(data.obs_dim, cfg.hidden, 2).to(device)
    q1_t, q2_t = copy.deepcopy(q1), copy.deepcopy(q2)
    q_opt = torch.optim.Adam([*q1.parameters(), *q2.parameters()], lr=cfg.lr)
    v_opt = torch.optim.Adam(v.parameters(), lr=cfg.lr)
    rng = seeds.rng(cfg.seed, seeds.PIQL_CRITIC_BATCHES)
    n_trans = k * (t - 1)  # (i, j) with j < T - 1 has a successor inside its segment
    for step in range(1, cfg.critic_steps + 1):
        flat = rng.integers(0, n_trans, size=cfg.critic_batch)
        i, j = torch.as_tensor(flat // (t - 1)), torch.as_tensor(flat % (t - 1))
        s, a, r, s2 = obs[i, j], act[i, j], rew[i, j], obs[i, j + 1]  # (B, D), (B, D), (B,), (B, D)
        with torch.no_grad():
            q_target = torch.minimum(q1_t(s, a), q2_t(s, a))
            next_v = v(s2)
        v_loss = maths.expectile_loss(q_target - v(s), cfg.expectile)
        v_opt.zero_grad(set_to_none=True)
        v_loss.backward()
        v_opt.step()
        target = r + cfg.gamma * next_v  # no terminals: episodes end only at the horizon
        q_loss = (q1(s, a) - target).square().mean() + (q2(s, a) - target).square().mean()
        q_opt.zero_grad(set_to_none=True)
        q_loss.backward()
        q_opt.step()
        with torch.no_grad():
            for net, tgt in ((q1, q1_t), (q2, q2_t)):
                for p, pt in zip(net.parameters(), tgt.parameters()):
                    pt.lerp_(p, cfg.polyak)
        if step % 250 == 0 or step == cfg.critic_steps:
            tracker.log(step, {"train/critic_v_loss": v_loss.item(), "train/critic_q_loss": q_loss.item()})
            tracker.check_cancel()
    with torch.no_grad():
        adv = torch.minimum(q1_t(obs, act), q2_t(obs, act)) - v(obs)  # (K, T)
    return adv.cpu().numpy()


def reward_model_rewards(cfg: Config, data: OfflineData, tracker: Tracker,
                         device: torch.device) -> tuple[np.ndarray, dict[str, float]]:
    """P-IQL's relabelling: r_psi(s_t, a_t) for every step of D (K, T), and the reward model's stats."""
    reward_model, stats = train_reward(cfg, data, tracker, device)
    with torch.no_grad():
        rewards = reward_model(torch.as_tensor(data.obs, device=device),
                               torch.as_tensor(data.action, device=device)).cpu().numpy()  # (K, T)
    return rewards, stats


Relabel = Callable[[Any, OfflineData, Tracker, torch.device], tuple[np.ndarray, dict[str, float]]]


def train(cfg: Config, tracker: Optional[Tracker] = None, relabel: Relabel = reward_model_rewards) -> Result:
    """`relabel` learns the rewards of D's steps from the preferences (P-IQL's reward model by
    default); IQL and the advantage-weighted policy follow."""
    tracker = tracker or Tracker()
    device = setup(cfg.runtime, cfg.seed)
    data = offline.load(cfg.data, cfg.seed)
    fitter = PolicyFitter(data, cfg.policy, cfg.eval, cfg.runtime, tracker, device, cfg.seed, cfg.steps)
    ckpt = tracker.load_checkpoint(keep=("train/reward_", "train/critic_"))
    if ckpt is not None and "weights" in ckpt:
        fitter.restore(ckpt)
        weights, stats = ckpt["weights"], ckpt["stats"]
    else:
        rewards, stats = relabel(cfg, data, tracker, device)
        adv = train_critic(cfg, data, rewards.astype(np.float32), tracker, device)
        weights = np.minimum(np.exp(adv / cfg.temperature), cfg.max_weight).astype(np.float32)
        stats.update({"train/awr_weight_mean": float(weights.mean()),
                      "train/awr_weight_clipped": float((weights >= cfg.max_weight).mean()),
                      "labels/train_pairs": len(data.train["label"]), "labels/val_pairs": len(data.val["label"])})
        tracker.log(0, stats)
    fitter.extra = {"weights": weights, "stats": stats}
    fitter.checkpoint()
    fitter.run(fitter.weighted_mle_loss(weights), cfg.steps,
               cfg.policy.batch_segments * data.obs.shape[1])
    return fitter.finish(stats)
