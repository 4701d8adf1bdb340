"""CPL: Contrastive Preference Learning (Hejna et al. 2024), the PAWS paper's main baseline.

The policy's scaled log-likelihood plays the advantage: A(s, a) = alpha log pi(a|s), summed over a
segment (gamma = 1), in CPL's conservative "biased" Bradley-Terry loss (the form of Eq. 1-2 with
the rejected segment's score scaled by the bias lambda = 0.5; `maths.biased_bce_with_logits`).
A BC phase over every segment of D comes first (CPL's `bc_steps`), then the CPL phase on the
labelled pairs. At the switch the optimiser starts afresh and its learning rate warms up linearly
(CPL's code: a new Adam and a 10k-step linear warm-up after 200k BC steps). Table 9: alpha = 0.1,
bias 0.5, learning rate 1e-4.

Differences from the paper/CPL's code: steps, warm-up and batch sizes are CPU defaults (CPL: 200k
BC steps, 10k warm-up, 96 pairs a batch; the `paper` preset has them); the CPL phase uses only the
labelled pairs (no extra BC term, CPL's default for MetaWorld).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
import torch

from trainer.learn import data as offline
from trainer.learn import maths
from trainer.learn.data import DataConfig
from trainer.learn.evaluation import EvalConfig
from trainer.learn.metrics import Tracker
from trainer.learn.policy import GaussianPolicy, PolicyConfig, PolicyFitter, Result, RuntimeConfig, autocast, setup


@dataclass
class Config:
    data: DataConfig = field(default_factory=DataConfig)
    """Which dataset and labels (held-out pairs are not needed and are trained on)."""
    policy: PolicyConfig = field(default_factory=lambda: PolicyConfig(lr=1e-4))
    """The shared policy network; CPL's learning rate is 1e-4 (Table 9)."""
    eval: EvalConfig = field(default_factory=EvalConfig)
    """The shared evaluation schedule."""
    runtime: RuntimeConfig = field(default_factory=RuntimeConfig)
    """Device, threads, bf16."""
    seed: int = 0
    """Seed for batches, initialisation and evaluation layouts."""
    alpha: float = 0.1
    """Temperature: A(s, a) = alpha log pi(a|s) (Table 9: 0.1)."""
    bias: float = 0.5
    """Conservative bias on the rejected segment's score (Table 9: 0.5)."""
    bc_steps: Optional[int] = None
    """BC phase steps on all segments of D before the CPL phase (default: half of `steps`)."""
    steps: int = 20000
    """Total policy gradient steps, BC phase included."""
    pair_batch: int = 16
    """Labelled pairs per CPL step (CPL's code: 96)."""
    warmup_steps: Optional[int] = None
    """Linear learning-rate warm-up after the switch to the CPL loss, with a fresh optimiser
    (default: 1/30 of the CPL phase, CPL's 10k of 300k steps)."""


PRESETS: dict[str, dict] = {"cpu": {}, "paper": {"bc_steps": 200000, "steps": 500000, "warmup_steps": 10000,
                                                 "pair_batch": 96, "policy": {"batch_segments": 192},
                                                 "eval": {"every": 5000}, "runtime": {"bf16": False}}}


def train(cfg: Config, tracker: Optional[Tracker] = None) -> Result:
    return train_contrastive(cfg, tracker)


def train_contrastive(cfg: Config, tracker: Optional[Tracker] = None, *, reference: bool = False,
                      lr_scale: float = 1.0) -> Result:
    """The BC phase, then the CPL phase. `reference`: score alpha (log pi - log pi_ref) with pi_ref
    the policy at the end of the BC phase, frozen (CPL+KL); `lr_scale`: the CPL phase's learning
    rate as a multiple of the policy's (CPL's schedule `multiplier`)."""
    bc_steps = cfg.steps // 2 if cfg.bc_steps is None else cfg.bc_steps
    if not 0 <= bc_steps <= cfg.steps:
        raise ValueError(f"bc_steps must be in [0, steps={cfg.steps}], got {bc_steps}")
    if not lr_scale > 0:
        raise ValueError(f"the CPL phase's learning-rate scale must be > 0, got {lr_scale}")
    tracker = tracker or Tracker()
    device = setup(cfg.runtime, cfg.seed)
    data = offline.load(cfg.data, cfg.seed)
    # CPL needs no held-out split: train on every labelled pair.
    pairs = {k: np.concatenate([data.train[k], data.val[k]]) for k in data.train}
    if len(pairs["label"]) == 0:
        raise ValueError("CPL needs labelled pairs")
    fitter = PolicyFitter(data, cfg.policy, cfg.eval, cfg.runtime, tracker, device, cfg.seed, cfg.steps)
    ckpt = tracker.load_checkpoint()
    fitter.restore(ckpt)
    seg_len = data.obs.shape[1]

    # Phase 1: BC on all of D.
    fitter.run(fitter.weighted_mle_loss(np.ones(data.obs.shape[:2], dtype=np.float32)),
               bc_steps, cfg.policy.batch_segments * seg_len)

    # Phase 2: CPL on the labelled pairs, with a fresh optimiser whose learning rate warms up.
    warmup = max(1, (cfg.steps - bc_steps) // 30) if cfg.warmup_steps is None else cfg.warmup_steps
    if warmup < 1:
        raise ValueError(f"warmup_steps must be >= 1, got {warmup}")
    ref: Optional[GaussianPolicy] = None
    if reference:  # the policy at the switch, frozen; a run resumed past it restores it
        ref = copy.deepcopy(fitter.policy).eval().requires_grad_(False)
        if fitter.step > bc_steps and ckpt is not None:
            ref.load_state_dict(ckpt["reference"])
        fitter.extra = {"reference": ref.state_dict()}
    if fitter.step <= bc_steps:  # a run resumed inside the CPL phase restored its optimiser already
        fitter.reset_optimizer()
    fitter.schedule = lambda step: lr_scale * min(1.0, (step - bc_steps + 1) / warmup)

    def scores(b: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The two segments' advantages (B,), (B,) and the log-likelihoods (2, B, T)."""
        with autocast(cfg.runtime, device):
            lp = torch.stack([fitter.policy.log_prob(b["obs_1"], b["action_1"]),
                              fitter.policy.log_prob(b["obs_2"], b["action_2"])])  # (2, B, T)
            if ref is None:
                adv = maths.segment_scores(cfg.alpha * lp)  # (2, B)
            else:
                with torch.no_grad():
                    ref_lp = torch.stack([ref.log_prob(b["obs_1"], b["action_1"]),
                                          ref.log_prob(b["obs_2"], b["action_2"])])
                adv = maths.kl_regularised_scores(lp, ref_lp, cfg.alpha)
        return adv[0], adv[1], lp

    def cpl_loss(rng: np.random.Generator) -> tuple[torch.Tensor, dict[str, float]]:
        idx = offline.batch_indices(len(pairs["label"]), cfg.pair_batch, rng)
        b = offline.pair_batch(data, pairs, idx, device)  # (B, T, D) each, label (B,)
        adv_1, adv_2, lp = scores(b)
        loss = maths.biased_bce_with_logits(adv_1, adv_2, b["label"], cfg.bias)
        acc = maths.preference_accuracy(adv_1, adv_2, b["label"]).item()
        return loss, {"train/policy_loss": loss.item(), "train/cpl_accuracy": acc,
                      "train/log_prob": lp.mean().item()}

    fitter.run(cpl_loss, cfg.steps, 2 * cfg.pair_batch * seg_len)
    fitter.policy.eval()
    with torch.no_grad():
        b = offline.pair_batch(data, pairs, np.arange(len(pairs["label"])), device)
        adv_1, adv_2, _ = scores(b)
    fitter.policy.train()
    return fitter.finish({"labels/pairs": len(pairs["label"]),
                          "train/cpl_pair_accuracy": maths.preference_accuracy(adv_1, adv_2, b["label"]).item()})
