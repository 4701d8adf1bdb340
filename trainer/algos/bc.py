"""Behaviour cloning: the shared Gaussian policy maximises sum_t log pi(a_t|s_t) over every segment
of D with uniform weights (Eq. 6 with w = 1). The PAWS paper's BC numbers come from CPL's BC phase.

Differences from the paper: none in the objective; steps and batch sizes are ours (CPU defaults).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from trainer.learn import data as offline
from trainer.learn.data import DataConfig
from trainer.learn.evaluation import EvalConfig
from trainer.learn.metrics import Tracker
from trainer.learn.policy import PolicyConfig, PolicyFitter, Result, RuntimeConfig, setup


@dataclass
class Config:
    data: DataConfig = field(default_factory=DataConfig)
    """Which dataset (labels are not used, only the segments of D)."""
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    """The shared policy network and its optimiser."""
    eval: EvalConfig = field(default_factory=EvalConfig)
    """The shared evaluation schedule."""
    runtime: RuntimeConfig = field(default_factory=RuntimeConfig)
    """Device, threads, bf16."""
    seed: int = 0
    """Seed for batches, initialisation and evaluation layouts."""
    steps: int = 3500
    """Policy gradient steps."""


PRESETS: dict[str, dict] = {"cpu": {}, "paper": {"steps": 50000, "policy": {"batch_segments": 64},
                                                 "runtime": {"bf16": False}}}


def train(cfg: Config, tracker: Optional[Tracker] = None) -> Result:
    tracker = tracker or Tracker()
    device = setup(cfg.runtime, cfg.seed)
    data = offline.load(cfg.data, cfg.seed)
    fitter = PolicyFitter(data, cfg.policy, cfg.eval, cfg.runtime, tracker, device, cfg.seed, cfg.steps)
    fitter.restore(tracker.load_checkpoint())
    weights = np.ones(data.obs.shape[:2], dtype=np.float32)  # (K, T): uniform
    fitter.run(fitter.weighted_mle_loss(weights), cfg.steps,
               cfg.policy.batch_segments * data.obs.shape[1])
    return fitter.finish({"labels/segments": len(data.obs)})
