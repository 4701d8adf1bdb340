"""The pure maths of trainer/algos/maths.py on small cases worked by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from trainer.learn import maths


def test_segment_scores_sum_and_discount():
    per_step = torch.tensor([[1.0, 2.0, 3.0]])
    assert maths.segment_scores(per_step).item() == pytest.approx(6.0)
    # 1 + 0.5 * 2 + 0.25 * 3 = 2.75
    assert maths.segment_scores(per_step, gamma=0.5).item() == pytest.approx(2.75)


def test_bt_loss_by_hand():
    # A(tau_1) = 0, A(tau_2) = ln 3: P[2 > 1] = 3 / (1 + 3) = 0.75 (Eq. 1).
    s1, s2 = torch.tensor([0.0]), torch.tensor([math.log(3.0)])
    assert maths.bt_loss(s1, s2, torch.tensor([1.0])).item() == pytest.approx(-math.log(0.75))
    assert maths.bt_loss(s1, s2, torch.tensor([0.0])).item() == pytest.approx(-math.log(0.25))
    # equal: -(0.5 ln 0.75 + 0.5 ln 0.25)
    eq = -(0.5 * math.log(0.75) + 0.5 * math.log(0.25))
    assert maths.bt_loss(s1, s2, torch.tensor([0.5])).item() == pytest.approx(eq)
    # the mean over the batch
    both = maths.bt_loss(torch.tensor([0.0, 0.0]), torch.tensor([math.log(3.0)] * 2),
                         torch.tensor([1.0, 0.0]))
    assert both.item() == pytest.approx((-math.log(0.75) - math.log(0.25)) / 2)


def test_preference_accuracy_by_hand():
    s1 = torch.tensor([0.0, 1.0, 2.0, 0.0, 5.0])
    s2 = torch.tensor([1.0, 0.0, 2.0, 3.0, 1.0])
    label = torch.tensor([1.0, 1.0, 1.0, 0.5, 0.0])
    # decided pairs: 0 right (1 > 0), 1 wrong, 2 a tie (wrong), 4 right (5 > 1): 2 of 4
    assert maths.preference_accuracy(s1, s2, label).item() == pytest.approx(0.5)
    assert math.isnan(maths.preference_accuracy(s1[:1], s2[:1], torch.tensor([0.5])).item())


def test_normalised_weights_and_n_eff_by_hand():
    w = maths.normalised_weights(np.array([0.0, math.log(3.0)]), lam=1.0)
    np.testing.assert_allclose(w, [0.25, 0.75])
    # lambda = 2 halves the exponent: exp(ln 3 / 2) = sqrt 3
    w2 = maths.normalised_weights(np.array([0.0, math.log(3.0)]), lam=2.0)
    np.testing.assert_allclose(w2, [1 / (1 + math.sqrt(3)), math.sqrt(3) / (1 + math.sqrt(3))])
    # (1 + 1 + 2)^2 / (1 + 1 + 4) = 16 / 6
    assert maths.n_eff(np.array([1.0, 1.0, 2.0])) == pytest.approx(16 / 6)
    assert maths.n_eff(np.array([0.25, 0.75])) == pytest.approx(1 / (0.0625 + 0.5625))
    assert maths.n_eff(np.ones(7)) == pytest.approx(7.0)
    # huge advantages do not overflow
    w3 = maths.normalised_weights(np.array([1000.0, 1000.0]), lam=1.0)
    np.testing.assert_allclose(w3, [0.5, 0.5])


def test_dual_by_hand_and_stable():
    adv = np.array([0.0, math.log(3.0)])
    # lambda = 1: eps + log((1 + 3) / 2) = eps + ln 2
    assert maths.dual(1.0, adv, eps=0.1) == pytest.approx(0.1 + math.log(2.0))
    # lambda = 2: 2 eps + 2 log((1 + sqrt 3) / 2)
    assert maths.dual(2.0, adv, eps=0.1) == pytest.approx(0.2 + 2 * math.log((1 + math.sqrt(3)) / 2))
    # log-sum-exp: finite where exp(A) overflows
    assert maths.dual(1.0, np.array([1000.0, 1000.0]), eps=0.5) == pytest.approx(1000.5)


def test_kl_to_uniform_by_hand():
    assert maths.kl_to_uniform(np.array([0.5, 0.5])) == pytest.approx(0.0)
    # 0.25 ln 0.25 + 0.75 ln 0.75 + ln 2
    assert maths.kl_to_uniform(np.array([0.25, 0.75])) == pytest.approx(
        0.25 * math.log(0.25) + 0.75 * math.log(0.75) + math.log(2))


def test_dual_minimiser_satisfies_kl_constraint():
    # At the minimum of g, dg/dlambda = eps - KL(w~ || u) = 0.
    rng = np.random.default_rng(0)
    adv = rng.normal(size=200)
    for eps in (0.05, 0.3, 1.0):
        lam = maths.lambda_by_dual(adv, eps)
        assert maths.kl_to_uniform(maths.normalised_weights(adv, lam)) == pytest.approx(eps, rel=1e-5)
        g = maths.dual(lam, adv, eps)
        assert g <= maths.dual(lam * 1.01, adv, eps) and g <= maths.dual(lam / 1.01, adv, eps)


def test_two_point_lambda_by_hand():
    # A = (0, 1), target n_eff = 1.6 of 2 (fraction 0.8): with w = (1, x), x = e^(1/lambda),
    # (1 + x)^2 / (1 + x^2) = 1.6  ->  0.6 x^2 - 2 x + 0.6 = 0  ->  x = (2 + sqrt(4 - 1.44)) / 1.2
    x = (2 + math.sqrt(4 - 1.44)) / 1.2
    lam = 1 / math.log(x)
    sol = maths.lambda_by_bisection(np.array([0.0, 1.0]), 0.8, tol=1e-9)
    assert sol.lam == pytest.approx(lam, rel=1e-6)
    assert sol.n_eff == pytest.approx(1.6, rel=1e-6)


def test_bisection_and_dual_route_agree():
    rng = np.random.default_rng(1)
    adv = np.concatenate([rng.normal(size=900), rng.normal(2.0, 0.5, size=100)])
    for frac in (0.1, 0.3):
        b = maths.lambda_by_bisection(adv, frac, tol=1e-6)
        d = maths.lambda_for_target_neff(adv, frac, tol=1e-6)
        assert b.n_eff_fraction == pytest.approx(frac, abs=1e-4)
        assert d.n_eff_fraction == pytest.approx(frac, abs=1e-4)
        assert d.lam == pytest.approx(b.lam, rel=1e-3)
        # the adapted eps is the KL the bisection's weights have
        assert d.eps == pytest.approx(b.eps, rel=1e-3)
    # smaller target -> smaller lambda -> greedier weights
    assert maths.lambda_by_bisection(adv, 0.05).lam < maths.lambda_by_bisection(adv, 0.5).lam


def test_lambda_rejects_bad_targets():
    with pytest.raises(ValueError):
        maths.lambda_by_bisection(np.zeros(10), 1.5)
    with pytest.raises(ValueError):
        maths.lambda_for_target_neff(np.zeros(1), 0.1)
    with pytest.raises(ValueError):
        maths.lambda_by_dual(np.zeros(3), 0.0)


def test_standardise():
    np.testing.assert_allclose(maths.standardise(np.array([1.0, 3.0])), [-1.0, 1.0])
    np.testing.assert_allclose(maths.standardise(np.array([2.0, 2.0])), [0.0, 0.0])


def test_biased_bce_by_hand():
    a1, a2 = torch.tensor([1.0]), torch.tensor([2.0])
    # bias 0.5, prefer 2: softplus(-(2 - 0.5)) = log(1 + e^-1.5)
    got = maths.biased_bce_with_logits(a1, a2, torch.tensor([1.0]), bias=0.5).item()
    assert got == pytest.approx(math.log(1 + math.exp(-1.5)))
    # prefer 1: softplus(-(1 - 1)) = ln 2
    got = maths.biased_bce_with_logits(a1, a2, torch.tensor([0.0]), bias=0.5).item()
    assert got == pytest.approx(math.log(2))
    # bias 1 is Eq. 2
    lab = torch.tensor([1.0])
    assert maths.biased_bce_with_logits(a1, a2, lab, 1.0).item() == pytest.approx(
        maths.bt_loss(a1, a2, lab).item())


def test_expectile_loss_by_hand():
    diff = torch.tensor([2.0, -2.0])
    # 0.7 * 4 and 0.3 * 4, mean = 2.0
    assert maths.expectile_loss(diff, 0.7).item() == pytest.approx(2.0)
    assert maths.expectile_loss(torch.tensor([1.0]), 0.9).item() == pytest.approx(0.9)
