"""Behaviour cloning: the shared Gaussian policy maximises sum_t log pi(a_t|s_t) over every segment
of D with uniform weights (Eq. 6 with w = 1). The PAWS paper's BC numbers come from CPL's BC phase,
so BC runs with CPL's settings: learning rate 1e-4 (Table 9), the same policy network.

Differences from the paper: none in the objective; the number of steps and the batch (16 segments
of 64 steps, CPL: 96 pairs = 192 segments) are CPU-sized; the `paper` preset has CPL's batch.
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
    policy: PolicyConfig = field(default_factory=lambda: PolicyConfig(lr=1e-4))
    """The shared policy network and its optimiser; CPL's BC phase uses lr 1e-4 (Table 9)."""
    eval: EvalConfig = field(default_factory=EvalConfig)
    """The shared evaluation schedule."""
    runtime: RuntimeConfig = field(default_factory=RuntimeConfig)
    """Device, threads, bf16."""
    seed: int = 0
    """Seed for batches, initialisation and evaluation layouts."""
    steps: int = 20000
    """Policy gradient steps."""


PRESETS: dict[str, dict] = {"cpu": {}, "paper": {"steps": 200000, "policy": {"batch_segments": 192},
                                                 "eval": {"every": 5000}, "runtime": {"bf16": False}}}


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
