"""DPPO: Direct Preference-based Policy Optimization without reward modelling (An et al., 2023).

1. A preference predictor: a transformer over a segment's steps (PAWS's encoder, bidirectional)
   whose per-step outputs, averaged over the segment, are its score (DPPO's code: the Preference
   Transformer's encoder with `train_type` mean, no preference attention); Bradley-Terry on the
   labelled pairs until its held-out loss has not fallen for `reward_patience` checks (as P-IQL).
   Every segment of D is scored with it.
2. The policy, without a reward or a critic: in a batch of segments of D, every pair (i, j) that
   the predictor orders (score_i > score_j) contributes
       -log [exp(-d_i) / (exp(-d_i) + exp(-lambda d_j))],
       d = mean_t ||(pi(s_t) - a_t) / 2||_2 / dist_temperature       (`maths.dppo_loss`),
   pulling the policy's actions towards the better segment's and, weighted by lambda, away from
   the worse one's. pi(s) is the shared policy's deterministic action (its tanh mean).

Settings: Table 9 lists none for DPPO. From DPPO's public code (`train.py`, the preference model's
defaults): lambda 1.0, dist_temperature 0.1, policy dropout 0 by default (its README sweeps it),
policy lr 3e-4 (Adam), 256 segments a batch; the preference model's smoothness term off
(`smooth_w` 0 by default), transformer width 256, 1 layer, 4 heads, AdamW at 1e-4. The policy
network is the shared one (the PAWS paper runs every method with the same MLP policy), so its
dropout is the shared 0.25.

Differences from DPPO's code: the smoothness regulariser (neighbouring segments of a trajectory
scored alike, with weight nu) is not implemented, its code's default; the transformer is 64 wide on
CPU (the `paper` preset: 256), one token per step; the predictor stops at its held-out plateau
instead of after a fixed number of epochs; batches are 16 segments on CPU (`policy.batch_segments`,
the `paper` preset: 256), segments are D's (64 steps; DPPO's code: 100).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np
import torch

from trainer import seeds
from trainer.algos.paws import TransformerAdvantage
from trainer.algos.piql import fit_preference_model
from trainer.algos.pt import TransformerFields
from trainer.learn import data as offline
from trainer.learn import maths
from trainer.learn.data import DataConfig, OfflineData
from trainer.learn.evaluation import EvalConfig
from trainer.learn.metrics import Tracker
from trainer.learn.policy import PolicyConfig, PolicyFitter, Result, RuntimeConfig, autocast, setup


@dataclass
class Config(TransformerFields):
    """The preference predictor's width, layers, heads, dropout, max_len and reward_lr as PT's
    (`pt.TransformerFields`: DPPO's code is built on PT's, with the same defaults), and:"""

    data: DataConfig = field(default_factory=DataConfig)
    """Which dataset and labels (a tenth of the pairs is held out for the predictor's plateau)."""
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    """The shared policy network and its optimiser (DPPO's code: Adam at 3e-4); `batch_segments`
    segments of D per step (DPPO's code: 256)."""
    eval: EvalConfig = field(default_factory=EvalConfig)
    """The shared evaluation schedule."""
    runtime: RuntimeConfig = field(default_factory=RuntimeConfig)
    """Device, threads, bf16."""
    seed: int = 0
    """Seed for splits, batches, initialisation and evaluation layouts."""
    lambd: float = 1.0
    """Weight of the push away from the worse segment of a pair (DPPO's code: `lambd` 1.0)."""
    dist_temperature: float = 0.1
    """Divides the policy-segment distance (DPPO's code: `dist_temperature` 0.1)."""
    reward_steps: int = 20000
    """Cap on predictor steps; the held-out plateau usually ends it first."""
    reward_patience: int = 10
    """Stop after this many checks without a lower held-out loss."""
    reward_batch: int = 64
    """Labelled pairs per predictor step (DPPO's code: 256)."""
    reward_check_every: int = 25
    """Measure held-out loss and accuracy every this many predictor steps; the best model is kept."""
    steps: int = 20000
    """Policy gradient steps."""


PRESETS: dict[str, dict] = {"cpu": {}, "paper": {"width": 256, "reward_batch": 256, "steps": 500000,
                                                 "policy": {"batch_segments": 256}, "eval": {"every": 5000},
                                                 "runtime": {"bf16": False}}}


def build_predictor(cfg: Config, obs_dim: int, action_dim: int) -> TransformerAdvantage:
    return TransformerAdvantage(obs_dim, action_dim, cfg.width, cfg.layers, cfg.heads, cfg.dropout, cfg.max_len)


def train_predictor(cfg: Config, data: OfflineData, tracker: Tracker,
                    device: torch.device) -> tuple[TransformerAdvantage, dict[str, float]]:
    model = build_predictor(cfg, data.obs_dim, data.action_dim).to(device)

    def scores(b: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        with autocast(cfg.runtime, device):
            s1, s2 = model(b["obs_1"], b["action_1"]), model(b["obs_2"], b["action_2"])  # (B, T)
        return s1.float().mean(-1), s2.float().mean(-1)

    stats = fit_preference_model(model, scores, data, tracker, torch.optim.AdamW(model.parameters(), lr=cfg.reward_lr),
                                 seeds.rng(cfg.seed, seeds.DPPO_PREDICTOR_BATCHES), device, steps=cfg.reward_steps,
                                 patience=cfg.reward_patience, batch=cfg.reward_batch,
                                 check_every=cfg.reward_check_every)
    return model, stats


@torch.no_grad()
def score_segments(model: TransformerAdvantage, data: OfflineData, device: torch.device) -> np.ndarray:
    """The predictor's score of every segment of D: (K,)."""
    out = []
    for start in range(0, len(data.obs), 256):
        b = offline.segment_batch(data, np.arange(start, min(len(data.obs), start + 256)), device)
        out.append(model(b["obs"], b["action"]).float().mean(-1).cpu().numpy())
    return np.concatenate(out)


def closer_to_preferred(fitter: PolicyFitter, data: OfflineData, pairs: dict[str, np.ndarray],
                        device: torch.device) -> float:
    """Share of the decided labelled pairs whose preferred segment the policy's actions are closer to."""
    fitter.policy.eval()
    with torch.no_grad():
        b = offline.pair_batch(data, pairs, np.arange(len(pairs["label"])), device)
        d1 = maths.dppo_distances(fitter.policy.act(b["obs_1"]), b["action_1"], 1.0)
        d2 = maths.dppo_distances(fitter.policy.act(b["obs_2"]), b["action_2"], 1.0)
    fitter.policy.train()
    return maths.preference_accuracy(-d1, -d2, b["label"]).item()


def train(cfg: Config, tracker: Optional[Tracker] = None) -> Result:
    tracker = tracker or Tracker()
    device = setup(cfg.runtime, cfg.seed)
    data = offline.load(cfg.data, cfg.seed)
    fitter = PolicyFitter(data, cfg.policy, cfg.eval, cfg.runtime, tracker, device, cfg.seed, cfg.steps)
    ckpt = tracker.load_checkpoint(keep=("train/reward_", "labels/"))
    if ckpt is not None and "scores" in ckpt:
        fitter.restore(ckpt)
        seg_scores, stats = ckpt["scores"], ckpt["stats"]
    else:
        tracker.log(0, {"labels/train_pairs": len(data.train["label"]), "labels/val_pairs": len(data.val["label"])})
        model, stats = train_predictor(cfg, data, tracker, device)
        tracker.save_artifact("preference_predictor.pt", {"state_dict": model.state_dict(),
                                                          "obs_dim": data.obs_dim, "action_dim": data.action_dim})
        seg_scores = score_segments(model, data, device)
        tracker.log(0, stats)
    fitter.extra = {"scores": seg_scores, "stats": stats}
    fitter.checkpoint()
    scores_t = torch.as_tensor(seg_scores, dtype=torch.float32, device=device)
    pairs = {k: np.concatenate([data.train[k], data.val[k]]) for k in data.train}

    def dppo_loss(rng: np.random.Generator) -> tuple[torch.Tensor, dict[str, float]]:
        idx = offline.batch_indices(len(data.obs), cfg.policy.batch_segments, rng)
        b = offline.segment_batch(data, idx, device)  # obs (B, T, D_obs), action (B, T, D_act)
        with autocast(cfg.runtime, device):
            pred = fitter.policy(b["obs"])[0]  # (B, T, D_act): the deterministic action
        dist = maths.dppo_distances(pred.float(), b["action"], cfg.dist_temperature)  # (B,)
        loss = maths.dppo_loss(dist, scores_t[torch.as_tensor(idx, device=device)], cfg.lambd)
        return loss, {"train/policy_loss": loss.item(), "train/dppo_distance": dist.mean().item()}

    fitter.run(dppo_loss, cfg.steps, cfg.policy.batch_segments * data.obs.shape[1])
    stats = {**stats, "train/dppo_closer_to_preferred": closer_to_preferred(fitter, data, pairs, device)}
    return fitter.finish(stats)
