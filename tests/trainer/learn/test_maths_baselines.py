"""The losses of the preference baselines beside PAWS (CPL+KL, Preference Transformer, DPPO) on
small cases worked by hand."""

from __future__ import annotations

import math

import numpy as np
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


def test_preference_attention_by_hand():
    # d = 1, every query 1, keys 0 and ln 3: softmax = (1/4, 3/4) for each query, so
    # w = (1/4, 3/4) and A = 4/4 + 3 * 8/4 = 7
    q = torch.ones(1, 2, 1)
    k = torch.tensor([[[0.0], [math.log(3.0)]]])
    r = torch.tensor([[4.0, 8.0]])
    score, w = maths.preference_attention_scores(q, k, r)
    assert w.tolist() == [pytest.approx([0.25, 0.75])]
    assert score.item() == pytest.approx(7.0)
    # queries differ: q_1 = 0 attends uniformly (1/2, 1/2), q_2 = 1 as above; w is their mean
    q2 = torch.tensor([[[0.0], [1.0]]])
    score2, w2 = maths.preference_attention_scores(q2, k, r)
    assert w2.tolist() == [pytest.approx([0.375, 0.625])]
    assert score2.item() == pytest.approx(0.375 * 4 + 0.625 * 8)
    # width 4 is scaled by 1/sqrt 4: q . k_2 = 4 ln 3, / 2 = ln 9 -> softmax (1/10, 9/10)
    q4 = torch.ones(1, 2, 4)
    k4 = torch.stack([torch.zeros(4), torch.full((4,), math.log(3.0))]).unsqueeze(0)
    assert maths.preference_attention_scores(q4, k4, r)[1].tolist() == [pytest.approx([0.1, 0.9])]
    # the Bradley-Terry loss on the two scores is Eq. 2: A = 7 against A = 7 - ln 3 -> P = 3/4
    lab = torch.tensor([0.0])
    assert maths.bt_loss(score, score - math.log(3.0), lab).item() == pytest.approx(-math.log(0.75))


def test_scale_to_return_span_by_hand():
    r = np.array([[2.0, 2.0], [0.0, 0.0], [1.0, 0.0]])  # returns 4, 0, 1: span 4, T = 2 -> x 1/2
    np.testing.assert_allclose(maths.scale_to_return_span(r), [[1.0, 1.0], [0.0, 0.0], [0.5, 0.0]])
    same = np.array([[1.0, 0.0], [0.0, 1.0]])  # equal returns: unchanged
    np.testing.assert_allclose(maths.scale_to_return_span(same), same)


def test_dppo_distances_by_hand():
    # (pi - a) / 2 = (0.6, 0.8): norm 1, / temperature 0.1 = 10; a second step at distance 0
    pred = torch.tensor([[[0.2, 0.6], [0.5, 0.5]]])
    act = torch.tensor([[[-1.0, -1.0], [0.5, 0.5]]])
    assert maths.dppo_distances(pred, act, temperature=0.1).tolist() == pytest.approx([5.0])  # mean of 10, 0
    # the gradient at distance 0 is 0, not nan (DPPO's safe_norm)
    x = torch.zeros(1, 1, 2, requires_grad=True)
    maths.dppo_distances(x, torch.zeros(1, 1, 2), 0.1).sum().backward()
    assert x.grad.tolist() == [[[0.0, 0.0]]]


def test_dppo_loss_by_hand():
    d = torch.tensor([1.0, 2.0, 0.0])
    s = torch.tensor([3.0, 1.0, 2.0])  # order 0 > 2 > 1
    # pairs (0, 2): softplus(1 - 0); (0, 1): softplus(1 - 2); (2, 1): softplus(0 - 2)
    want = (math.log(1 + math.e) + math.log(1 + math.exp(-1)) + math.log(1 + math.exp(-2))) / 3
    assert maths.dppo_loss(d, s, lambd=1.0).item() == pytest.approx(want)
    # lambda 0.5 halves the push from the worse segment: (0, 1) is softplus(1 - 0.5 * 2) = ln 2
    assert maths.dppo_loss(d[:2], s[:2], lambd=0.5).item() == pytest.approx(math.log(2))
    # equal scores make no pair
    assert maths.dppo_loss(d, torch.ones(3), lambd=1.0).item() == 0.0
