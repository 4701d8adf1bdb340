"""CPL+KL: CPL with its advantage taken relative to a frozen reference policy (Hejna et al. 2024's
KL variant; the PAWS paper calls it closely related to PPL, Cho et al. 2025).

The same two phases as CPL (`cpl.py`): BC on every segment of D, then the biased Bradley-Terry loss
on the labelled pairs with a fresh Adam whose learning rate warms up. At the switch the policy is
copied and frozen as pi_ref, and a segment's advantage is
    A(tau) = alpha sum_t (log pi(a_t|s_t) - log pi_ref(a_t|s_t))    (`maths.kl_regularised_scores`),
the optimal advantage of the objective regularised by KL(pi || pi_ref): the preference loss pulls
the policy away from BC's only as far as the labels ask, where CPL's alpha log pi also rewards
raising the likelihood of both segments of a pair. Table 9 (CPL (KL)): learning rate 1e-4,
alpha 0.1, bias 0.5.

Differences from the paper/CPL's code: as for CPL (steps, warm-up and batch sizes are CPU defaults;
the `paper` preset has CPL's). CPL's code runs the KL variant's CPL phase at a tenth of the base
learning rate (its `cpl_kl` config: a linear warm-up to multiplier 0.1), which `cpl_lr_scale` keeps;
the paper's Table 9 gives only the base rate.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from trainer.algos import cpl
from trainer.learn.metrics import Tracker
from trainer.learn.policy import Result


@dataclass
class Config(cpl.Config):
    """CPL's fields (data, policy with lr 1e-4, eval, runtime, seed, bc_steps, steps, pair_batch,
    warmup_steps), with Table 9's CPL (KL) column: alpha 0.1, bias 0.5, lr 1e-4."""

    alpha: float = 0.1
    """Temperature: A = alpha (log pi - log pi_ref) (Table 9, CPL (KL): 0.1)."""
    bias: float = 0.5
    """Conservative bias on the rejected segment's score (Table 9, CPL (KL): 0.5)."""
    cpl_lr_scale: float = 0.1
    """The CPL phase's learning rate as a multiple of `policy.lr` (CPL's code, `cpl_kl` config:
    warm-up multiplier 0.1)."""


PRESETS: dict[str, dict] = cpl.PRESETS


def train(cfg: Config, tracker: Optional[Tracker] = None) -> Result:
    return cpl.train_contrastive(cfg, tracker, reference=True, lr_scale=cfg.cpl_lr_scale)
