"""`paws.segment_weights` on small cases worked by hand: the state-level ablation (one weight per step,
exp(A(s_t, a_t) / lambda)) against PAWS's segment weights (every step shares its segment's weight).

Both solve for lambda so that n_eff (Eq. 9) is the target fraction of the weighted items, so with
two distinct advantage values the weights follow from n_eff and mean 1 alone, without lambda:
n items at weight x and m at y with n x + m y = n + m and (n + m)^2 / (n x^2 + m y^2) = n_eff.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from trainer.algos.paws import Config, segment_weights

METHODS = ["dual", "bisection"]


@pytest.mark.parametrize("method", METHODS)
def test_state_weights_by_hand(method):
    # One step of eight stands out: A = 1 at (0, 0), 0 elsewhere; K = 2 segments of T = 4 steps.
    per_step = np.array([[1.0, 0.0, 0.0, 0.0],
                         [0.0, 0.0, 0.0, 0.0]])
    # Target n_eff = 4/11 of 8 steps = 32/11. With x + 7 y = 8 and 64 / (x^2 + 7 y^2) = 32/11:
    # x^2 + 7 y^2 = 22, so x = 4.5, y = 0.5 (4.5 + 3.5 = 8; 20.25 + 1.75 = 22).
    cfg = Config(weighting="state", target_neff=4 / 11, lambda_method=method)
    w, stats = segment_weights(per_step, cfg)
    assert w.shape == (2, 4)
    expected = np.array([[4.5, 0.5, 0.5, 0.5],
                         [0.5, 0.5, 0.5, 0.5]])
    assert w == pytest.approx(expected, abs=2e-3)
    # x / y = 9 = exp(dA / lambda) with dA the standardised gap: values 1 and 0 (1 of 8), std
    # sqrt(1/8 * 7/8) = sqrt 7 / 8, so dA = 8 / sqrt 7 and lambda = 8 / (sqrt 7 ln 9) = 1.3762.
    assert stats["train/lambda"] == pytest.approx(8 / (math.sqrt(7) * math.log(9)), rel=1e-3)
    assert stats["train/n_eff"] == pytest.approx(32 / 11, abs=2e-3)
    assert stats["train/n_eff_fraction"] == pytest.approx(4 / 11, abs=2e-4)
    # eps = KL(w~ || uniform) with w~ = (9/16, 1/16 x 7): 9/16 ln 4.5 - 7/16 ln 2 = 0.5428
    assert stats["train/epsilon"] == pytest.approx(9 / 16 * math.log(4.5) - 7 / 16 * math.log(2), rel=1e-2)
    assert stats["train/weight_max"] == pytest.approx(4.5, abs=2e-3)
    assert stats["train/weight_min"] == pytest.approx(0.5, abs=2e-3)
    # the mean-1 guarantee, over all K x T steps
    assert w.mean() == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("method", METHODS)
def test_segment_weights_by_hand_share_the_segment_weight(method):
    # Segment 0's steps differ (0.5, -0.5, 1, 0; A(tau_0) = 1), segment 1 is flat (A(tau_1) = 0).
    per_step = np.array([[0.5, -0.5, 1.0, 0.0],
                         [0.0, 0.0, 0.0, 0.0]])
    # Two segments, target n_eff = 0.8 * 2 = 1.6: x + y = 2, 4 / (x^2 + y^2) = 1.6 -> x^2 + y^2 = 2.5,
    # so x = 1.5, y = 0.5, broadcast over each segment's 4 steps.
    cfg = Config(weighting="segment", target_neff=0.8, lambda_method=method)
    w, stats = segment_weights(per_step, cfg)
    expected = np.array([[1.5] * 4, [0.5] * 4])
    assert w == pytest.approx(expected, abs=2e-3)
    assert np.all(w == w[:, :1])  # exactly shared, although segment 0's steps differ
    # x / y = 3 = exp(dA / lambda); standardised scores are (1, -1): lambda = 2 / ln 3 = 1.8205
    assert stats["train/lambda"] == pytest.approx(2 / math.log(3), rel=1e-3)
    # eps = KL((3/4, 1/4) || uniform) = 3/4 ln 1.5 + 1/4 ln 0.5 = 0.1308
    assert stats["train/epsilon"] == pytest.approx(0.75 * math.log(1.5) + 0.25 * math.log(0.5), rel=1e-2)
    assert stats["train/n_eff"] == pytest.approx(1.6, abs=1e-3)
    assert w.mean() == pytest.approx(1.0, abs=1e-12)

    # Without standardising the raw gap is 1, so lambda halves to 1 / ln 3; the weights are the same.
    w_raw, stats_raw = segment_weights(per_step, Config(weighting="segment", target_neff=0.8, lambda_method=method,
                                                        standardise=False))
    assert w_raw == pytest.approx(expected, abs=2e-3)
    assert stats_raw["train/lambda"] == pytest.approx(1 / math.log(3), rel=1e-3)


def test_segment_branch_discounts_inside_the_segment():
    # gamma = 0.5: A(tau_0) = 0 + 0.5 * 0 + 0.25 * 4 = 1 and A(tau_1) = 1 + 0 + 0 = 1 tie -> equal weights,
    # whereas gamma = 1 gives A = (4, 1) and segment 0 the larger weight.
    per_step = np.array([[0.0, 0.0, 4.0],
                         [1.0, 0.0, 0.0]])
    w, _ = segment_weights(per_step, Config(weighting="segment", target_neff=0.8, gamma=0.5))
    assert w == pytest.approx(np.ones((2, 3)), abs=1e-9)
    w1, _ = segment_weights(per_step, Config(weighting="segment", target_neff=0.8, gamma=1.0))
    assert w1[0, 0] == pytest.approx(1.5, abs=2e-3) and w1[1, 0] == pytest.approx(0.5, abs=2e-3)


def test_state_and_segment_branches_differ_on_the_same_scores():
    # The state hand case above: in the state branch the weight sits on step (0, 0) only,
    # in the segment branch all of segment 0 is up-weighted alike.
    per_step = np.array([[1.0, 0.0, 0.0, 0.0],
                         [0.0, 0.0, 0.0, 0.0]])
    w_state, _ = segment_weights(per_step, Config(weighting="state", target_neff=4 / 11))
    w_seg, _ = segment_weights(per_step, Config(weighting="segment", target_neff=0.8))
    assert w_state[0, 0] > 4 * w_state[0, 1]  # 4.5 vs 0.5
    assert w_state[0, 1] == pytest.approx(w_state[1, 0])  # a zero-advantage step weighs the same in either segment
    assert w_seg[0, 1] == pytest.approx(w_seg[0, 0]) and w_seg[0, 1] > w_seg[1, 0]  # 1.5, 1.5, 0.5


@pytest.mark.parametrize("weighting", ["state", "segment"])
@pytest.mark.parametrize("method", METHODS)
def test_weights_follow_exp_of_advantage_over_lambda_with_mean_one(weighting, method):
    rng = np.random.default_rng(0)
    k, t = 30, 5
    per_step = rng.normal(size=(k, t))
    w, stats = segment_weights(per_step, Config(weighting=weighting, target_neff=0.1, lambda_method=method))
    assert w.shape == (k, t)
    assert np.all(w > 0)
    assert w.mean() == pytest.approx(1.0, abs=1e-12)  # documented: mean 1 over D
    lam = stats["train/lambda"]
    if weighting == "state":
        a = per_step.reshape(-1)
        a = (a - a.mean()) / a.std()  # standardised over all K x T steps
        got = w.reshape(-1)
        n = k * t
    else:
        a = per_step.sum(-1)
        a = (a - a.mean()) / a.std()  # standardised over the K segments
        got = w[:, 0]
        assert np.all(w == w[:, :1])
        n = k
    # w_i = n exp(A_i / lambda) / sum_j exp(A_j / lambda)
    e = np.exp((a - a.max()) / lam)
    assert got == pytest.approx(n * e / e.sum(), rel=1e-9)
    # n_eff (Eq. 9) hits the target over the items that are weighted: 0.1 x 150 steps or 0.1 x 30 segments
    assert got.sum() ** 2 / np.square(got).sum() == pytest.approx(0.1 * n, abs=1e-3 * n)
    assert stats["train/n_eff_fraction"] == pytest.approx(0.1, abs=1e-3)
    assert stats["train/weight_max"] == pytest.approx(got.max())
    assert stats["train/weight_min"] == pytest.approx(got.min())
    assert stats["train/weight_std"] == pytest.approx(got.std())
