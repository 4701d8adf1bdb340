"""The losses of the preference baselines beside PAWS (CPL+KL, Preference Transformer, DPPO) on
small cases worked by hand."""

from __future__ import annotations

import math

import pytest
import torch

from trainer.learn import maths
from trainer.learn.policy import GaussianPolicy, PolicyConfig


def test_cpl_kl_scores_and_loss_by_hand():
    lp = torch.tensor([[-1.0, -2.0], [-0.5, -1.0]])  # log pi over T = 2 steps, two segments
    ref = torch.tensor([[-1.5, -1.5], [-2.0, -2.5]])  # log pi_ref
    # 0.1 * ((-1 + 1.5) + (-2 + 1.5)) = 0 and 0.1 * (1.5 + 1.5) = 0.3
    adv = maths.kl_regularised_scores(lp, ref, alpha=0.1)
    assert adv.tolist() == pytest.approx([0.0, 0.3])
    a1, a2 = adv[:1], adv[1:]
    # segment 2 preferred, bias 0.5: softplus(-(0.3 - 0.5 * 0)) = log(1 + e^-0.3)
    got = maths.biased_bce_with_logits(a1, a2, torch.tensor([1.0]), bias=0.5).item()
    assert got == pytest.approx(math.log(1 + math.exp(-0.3)))
    # segment 1 preferred: softplus(-(0 - 0.5 * 0.3)) = log(1 + e^0.15)
    got = maths.biased_bce_with_logits(a1, a2, torch.tensor([0.0]), bias=0.5).item()
    assert got == pytest.approx(math.log(1 + math.exp(0.15)))


def test_cpl_kl_policy_equal_to_its_reference_scores_zero():
    """At the switch pi = pi_ref: every segment's advantage is 0, the loss ln 2 whatever the label
    (CPL's own alpha log pi would not be 0 there)."""
    torch.manual_seed(0)
    pol = GaussianPolicy(3, 2, PolicyConfig(hidden=8, dropout=0.0)).eval()
    obs, act = torch.randn(4, 5, 3), torch.rand(4, 5, 2) * 2 - 1
    lp = pol.log_prob(obs, act)
    adv = maths.kl_regularised_scores(lp, lp.detach().clone(), alpha=0.1)
    assert adv.abs().max().item() == 0.0
    assert maths.segment_scores(0.1 * lp).abs().min().item() > 0
    loss = maths.biased_bce_with_logits(adv[:2], adv[2:], torch.tensor([1.0, 0.0]), bias=0.5)
    assert loss.item() == pytest.approx(math.log(2))
