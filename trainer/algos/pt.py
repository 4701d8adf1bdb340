"""Preference Transformer (Kim et al., 2023): a transformer preference model whose rewards relabel D,
then Implicit Q-Learning on them (as P-IQL, `piql.py`).

1. The preference model. A causal transformer reads a segment's steps (s_t, a_t) with learned
   timestep embeddings; its output at step t sees only steps <= t and gives the non-Markovian
   reward r_t = r(s_<=t, a_<=t) and a query q_t and key k_t. The preference attention layer weighs
   the rewards with attention over the whole segment (bidirectional):
       z_i = sum_t softmax_t(q_i . k_t / sqrt(d)) r_t,    A(tau) = (1/T) sum_i z_i = sum_t w_t r_t,
   with w_t = (1/T) sum_i softmax_t(...) (`maths.preference_attention_scores`), and the pair's
   Bradley-Terry loss is taken on A(tau_1), A(tau_2) (PT's code: `use_weighted_sum`, `train_type`
   mean). It trains until its held-out loss has not fallen for `reward_patience` checks, keeping
   its best model (as P-IQL's reward model does).
2. Every step of D is relabelled with the model's r_t (PT's code: the reward output at the last
   step of the window ending at t, here the window is the segment up to t), scaled so that the
   segments' returns over D span T (PT's code scales episode returns to span the episode length).
3. IQL (the critic of `piql.py`) on the relabelled transitions, and the shared policy by
   advantage-weighted regression with weights exp((Q - V) / temperature), clipped at 100.

Table 9 (Pref. Transformer): learning rate 3e-4, gamma 0.99, expectile 0.7, temperature 3.0 (IQL's
convention, exp(3 A); here `temperature` is CPL's and P-IQL's, exp(A / 0.3333), the same weights), hidden (256, 256),
soft target 0.005. The transformer's sizes come from PT's code (its README: width 256, 1 layer,
4 heads; preference attention 256 wide; AdamW at 1e-4).

Differences from the paper/PT's code: one token per step (concatenated s_t, a_t) instead of two
(a_t then s_t; the output at step t sees the same steps), width 64 on CPU (the `paper` preset: 256),
a constant learning rate (PT's code warms up to 10 times it and decays by a cosine), the held-out
plateau instead of a fixed number of epochs, and CPU-sized critic and policy steps.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np
import torch
import torch.nn as nn

from trainer import seeds
from trainer.algos import piql
from trainer.algos.paws import TransformerAdvantage
from trainer.algos.piql import fit_preference_model
from trainer.learn import data as offline
from trainer.learn import maths
from trainer.learn.data import OfflineData
from trainer.learn.metrics import Tracker
from trainer.learn.policy import Result, autocast


@dataclass
class TransformerFields:
    """The preference transformer's sizes and optimiser, from PT's code (DPPO's code, built on it,
    has the same)."""

    width: int = 64
    """Transformer width (PT's code: 256)."""
    layers: int = 1
    """Transformer layers (PT's README: 1)."""
    heads: int = 4
    """Attention heads (PT's README: 4)."""
    dropout: float = 0.1
    """Transformer dropout (PT's code: 0.1)."""
    max_len: int = 64
    """Longest segment (learned timestep embeddings)."""
    reward_lr: float = 1e-4
    """The preference model's AdamW learning rate (PT's code: 1e-4)."""


@dataclass
class Config(piql.Config, TransformerFields):
    """P-IQL's fields (data, policy, eval, runtime, seed; reward_steps, reward_patience,
    reward_batch, reward_check_every for the preference model's held-out plateau; hidden, lr,
    critic_steps, critic_batch, gamma, expectile, temperature, max_weight, polyak for IQL; `lr` is
    the critics') with Table 9's Pref. Transformer column, and the transformer's from PT's code."""

    temperature: float = 1 / 3
    """AWR temperature: weights exp((Q - V) / temperature) (Table 9: 3.0 in IQL's convention, where
    weights are exp(3.0 (Q - V)); the same weights)."""
    attn_dim: int = 64
    """Width of the preference attention layer's queries and keys (PT's code: 256)."""


PRESETS: dict[str, dict] = {"cpu": {}, "paper": {"width": 256, "attn_dim": 256, "reward_batch": 256,
                                                 "critic_steps": 200000, "steps": 500000,
                                                 "eval": {"every": 5000}, "runtime": {"bf16": False}}}


class PreferenceTransformer(TransformerAdvantage):
    """Per-step rewards, queries and keys of a segment: (B, T, D_obs), (B, T, D_act) ->
    r (B, T), q (B, T, d), k (B, T, d); `score` gives A(tau) (B,) by preference attention. PAWS's
    transformer (embedding, learned positions, pre-norm encoder) run causally, with a wider head."""

    def __init__(self, obs_dim: int, action_dim: int, cfg: Config):
        super().__init__(obs_dim, action_dim, cfg.width, cfg.layers, cfg.heads, cfg.dropout, cfg.max_len)
        self.attn_dim = cfg.attn_dim
        self.head = nn.Linear(cfg.width, 2 * cfg.attn_dim + 1)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:  # type: ignore[override]
        t = obs.shape[1]
        if t > self.pos.shape[1]:
            raise ValueError(f"segment length {t} exceeds the model's max_len {self.pos.shape[1]}")
        x = self.embed(torch.cat([obs, action], -1)) + self.pos[:, :t]  # (B, T, W)
        causal = nn.Transformer.generate_square_subsequent_mask(t, device=obs.device, dtype=x.dtype)
        h = self.norm(self.encoder(x, mask=causal, is_causal=True))  # step t sees steps <= t
        q, k, r = self.head(h).split([self.attn_dim, self.attn_dim, 1], dim=-1)
        return r.squeeze(-1), q, k

    def score(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        r, q, k = self(obs, action)
        return maths.preference_attention_scores(q.float(), k.float(), r.float())[0]


def train_preference_model(cfg: Config, data: OfflineData, tracker: Tracker,
                           device: torch.device) -> tuple[PreferenceTransformer, dict[str, float]]:
    model = PreferenceTransformer(data.obs_dim, data.action_dim, cfg).to(device)

    def scores(b: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        with autocast(cfg.runtime, device):
            return model.score(b["obs_1"], b["action_1"]), model.score(b["obs_2"], b["action_2"])

    stats = fit_preference_model(model, scores, data, tracker, torch.optim.AdamW(model.parameters(), lr=cfg.reward_lr),
                                 seeds.rng(cfg.seed, seeds.PT_PREFERENCE_BATCHES), device, steps=cfg.reward_steps,
                                 patience=cfg.reward_patience, batch=cfg.reward_batch,
                                 check_every=cfg.reward_check_every)
    return model, stats


def relabel(cfg: Config, data: OfflineData, tracker: Tracker,
            device: torch.device) -> tuple[np.ndarray, dict[str, float]]:
    """The preference transformer, fitted; r_t for every step of D (K, T), scaled so that the
    segments' returns span T; the model's stats."""
    model, stats = train_preference_model(cfg, data, tracker, device)
    tracker.save_artifact("preference_transformer.pt", {"state_dict": model.state_dict(),
                                                        "obs_dim": data.obs_dim, "action_dim": data.action_dim})
    return step_rewards(model, data, device), stats


@torch.no_grad()
def step_rewards(model: PreferenceTransformer, data: OfflineData, device: torch.device) -> np.ndarray:
    """r_t for every step of D (K, T), scaled so that the segments' returns span T."""
    out = []
    for start in range(0, len(data.obs), 256):
        b = offline.segment_batch(data, np.arange(start, min(len(data.obs), start + 256)), device)
        out.append(model(b["obs"], b["action"])[0].float().cpu().numpy())
    return maths.scale_to_return_span(np.concatenate(out).astype(np.float64))


def train(cfg: Config, tracker: Optional[Tracker] = None) -> Result:
    return piql.train(cfg, tracker, relabel)
