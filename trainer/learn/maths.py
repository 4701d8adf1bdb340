"""The maths of PAWS and its baselines as pure functions (tensors or arrays in, tensors or arrays out).

Equations are numbered as in the PAWS paper (Preference Learning with Advantage-weighted Segments):
- Eq. 1-2  Bradley-Terry preference probability and loss over summed per-step scores:
           `segment_scores`, `bt_loss`.
- Eq. 3    preference accuracy: `preference_accuracy`.
- Eq. 8    the dual g(lambda) = lambda eps + lambda log mean_i exp(A_i / lambda), computed with
           log-sum-exp: `dual`, minimised over log lambda by `lambda_by_dual`.
- Eq. 9    effective sample size n_eff = (sum w)^2 / sum w^2: `n_eff`.
- Eq. 5-6  self-normalised weights w_i proportional to exp(A_i / lambda): `normalised_weights`.
- Section 3.3 epsilon adapted to a target n_eff: `lambda_for_target_neff` (dual route) and
           `lambda_by_bisection` (direct bisection on log lambda); both must agree because
           n_eff is monotone in lambda and, at the dual's optimum, eps = KL(w~ || uniform).
- CPL's biased BCE (Hejna et al. 2024): `biased_bce_with_logits`; CPL+KL's advantage relative to a
  reference policy: `kl_regularised_scores`.
- Preference Transformer's preference attention (Kim et al. 2023): `preference_attention_scores`,
  and its reward scaling before IQL: `scale_to_return_span`.
- DPPO's policy loss (An et al. 2023): `dppo_distances`, `dppo_loss`.
- IQL's expectile loss (Kostrikov et al. 2022): `expectile_loss`.

Labels follow the pair vocabulary (docs/concepts.md): `label` = P[segment 2 preferred].
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

# --- Eq. 1-3: preferences ----------------------------------------------------------------------


def segment_scores(per_step: torch.Tensor, gamma: float = 1.0) -> torch.Tensor:
    """A(tau) = sum_t gamma^t A(s_t, a_t): (..., T) -> (...)."""
    if gamma == 1.0:
        return per_step.sum(-1)
    t = torch.arange(per_step.shape[-1], device=per_step.device, dtype=per_step.dtype)
    return (per_step * gamma ** t).sum(-1)


def bt_loss(score_1: torch.Tensor, score_2: torch.Tensor, label: torch.Tensor) -> torch.Tensor:
    """Eq. 2: BCE of sigma(A(tau_2) - A(tau_1)) against label = P[2 preferred]; mean over (B,).

    With hard labels this is -log sigma(A(tau+) - A(tau-)); 0.5 labels (equal) pull the scores
    together.
    """
    return F.binary_cross_entropy_with_logits(score_2 - score_1, label)


def preference_accuracy(score_1: torch.Tensor, score_2: torch.Tensor,
                        label: torch.Tensor) -> torch.Tensor:
    """Eq. 3: fraction of decided pairs (label != 0.5) where the preferred segment scores higher.

    Ties in score count as wrong, as 1[A(tau+) > A(tau-)] does. Returns nan without decided pairs.
    """
    decided = label != 0.5
    if not bool(decided.any()):
        return torch.tensor(float("nan"))
    right = torch.where(label > 0.5, score_2 > score_1, score_1 > score_2)
    return right[decided].float().mean()


# --- Eq. 5-9: weights, n_eff and lambda ----------------------------------------------------------


def normalised_weights(adv: np.ndarray, lam: float) -> np.ndarray:
    """w~_i = exp(A_i / lambda) / sum_j exp(A_j / lambda), computed stably; sums to 1."""
    z = np.asarray(adv, dtype=np.float64) / lam
    z = z - z.max()
    w = np.exp(z)
    return w / w.sum()


def n_eff(w: np.ndarray) -> float:
    """Eq. 9: (sum w)^2 / sum w^2, invariant to the scale of w; in [1, len(w)]."""
    w = np.asarray(w, dtype=np.float64)
    return float(w.sum() ** 2 / np.square(w).sum())


def _logmeanexp(z: np.ndarray) -> float:
    m = float(z.max())
    return m + math.log(float(np.exp(z - m).mean()))


def dual(lam: float, adv: np.ndarray, eps: float) -> float:
    """Eq. 8 with the Monte-Carlo estimate over D: lambda eps + lambda log mean_i exp(A_i/lambda)."""
    z = np.asarray(adv, dtype=np.float64) / lam
    return float(lam * eps + lam * _logmeanexp(z))


def kl_to_uniform(w: np.ndarray) -> float:
    """KL(w~ || uniform) = sum w~ log w~ + log K for normalised weights w~."""
    w = np.asarray(w, dtype=np.float64)
    w = w / w.sum()
    nz = w[w > 0]
    return float((nz * np.log(nz)).sum() + math.log(len(w)))


def _golden_min(f: Callable[[float], float], lo: float, hi: float, tol: float = 1e-10, max_iter: int = 200) -> float:
    """Minimiser of a unimodal f on [lo, hi] by golden-section search."""
    r = (math.sqrt(5.0) - 1.0) / 2.0
    a, b = lo, hi
    c, d = b - r * (b - a), a + r * (b - a)
    fc, fd = f(c), f(d)
    for _ in range(max_iter):
        if abs(b - a) < tol:
            break
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - r * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + r * (b - a)
            fd = f(d)
    return (a + b) / 2.0


def _log_lambda_range(adv: np.ndarray) -> tuple[float, float]:
    """A bracket for log lambda wide enough for any target: from near-greedy to near-uniform."""
    spread = float(np.ptp(adv)) or 1.0
    return math.log(spread * 1e-4), math.log(spread * 1e4)


def lambda_by_dual(adv: np.ndarray, eps: float) -> float:
    """lambda* = argmin_lambda g(lambda) (Eq. 8); g is convex in lambda, searched over log lambda."""
    if eps <= 0:
        raise ValueError(f"epsilon must be > 0, got {eps}")
    adv = np.asarray(adv, dtype=np.float64)
    lo, hi = _log_lambda_range(adv)
    return math.exp(_golden_min(lambda u: dual(math.exp(u), adv, eps), lo, hi))


@dataclass(frozen=True)
class LambdaSolution:
    lam: float
    eps: float
    n_eff: float
    n_eff_fraction: float


def lambda_for_target_neff(adv: np.ndarray, target_fraction: float, tol: float = 1e-4,
                           max_iter: int = 100) -> LambdaSolution:
    """Section 3.3: adapt eps until the dual's lambda* gives n_eff = target_fraction * |D|.

    n_eff(lambda*(eps)) falls as eps grows (a looser trust region allows greedier weights), so a
    bisection on log eps finds it: raise eps while n_eff is above the target, lower it below.
    """
    adv = np.asarray(adv, dtype=np.float64)
    k = len(adv)
    _check_target(target_fraction, k)
    target = target_fraction * k
    # eps = KL(w~ || u) lies in (0, log K]; search its logarithm.
    lo, hi = math.log(1e-12), math.log(math.log(k))
    for _ in range(max_iter):
        mid = (lo + hi) / 2.0
        lam = lambda_by_dual(adv, math.exp(mid))
        ne = n_eff(normalised_weights(adv, lam))
        if abs(ne - target) <= tol * k:
            break
        if ne > target:
            lo = mid
        else:
            hi = mid
    eps = math.exp(mid)
    ne = n_eff(normalised_weights(adv, lam))
    return LambdaSolution(lam, eps, ne, ne / k)


def lambda_by_bisection(adv: np.ndarray, target_fraction: float, tol: float = 1e-4,
                        max_iter: int = 200) -> LambdaSolution:
    """lambda with n_eff(lambda) = target_fraction * |D| by bisection on log lambda.

    n_eff grows with lambda (lambda -> inf gives uniform weights, n_eff = K). The eps reported is
    the one the dual would need: KL(w~ || uniform) at this lambda.
    """
    adv = np.asarray(adv, dtype=np.float64)
    k = len(adv)
    _check_target(target_fraction, k)
    target = target_fraction * k
    lo, hi = _log_lambda_range(adv)
    for _ in range(max_iter):
        mid = (lo + hi) / 2.0
        ne = n_eff(normalised_weights(adv, math.exp(mid)))
        if abs(ne - target) <= tol * k:
            break
        if ne > target:
            hi = mid
        else:
            lo = mid
    lam = math.exp(mid)
    w = normalised_weights(adv, lam)
    return LambdaSolution(lam, kl_to_uniform(w), n_eff(w), n_eff(w) / k)


def _check_target(target_fraction: float, k: int) -> None:
    if not 0.0 < target_fraction < 1.0:
        raise ValueError(f"target n_eff fraction must be in (0, 1), got {target_fraction}")
    if k < 2:
        raise ValueError(f"need at least 2 segments to weight, got {k}")


def standardise(x: np.ndarray) -> np.ndarray:
    """(x - mean) / std over D; a constant x maps to zeros."""
    x = np.asarray(x, dtype=np.float64)
    sd = float(x.std())
    return (x - x.mean()) / (sd if sd > 0 else 1.0)


# --- baselines ------------------------------------------------------------------------------------


def biased_bce_with_logits(adv_1: torch.Tensor, adv_2: torch.Tensor, label: torch.Tensor,
                           bias: float = 1.0) -> torch.Tensor:
    """CPL's conservative preference loss; label = P[2 preferred]; mean over (B,).

    -log P[2 > 1] = softplus(-(adv_2 - bias adv_1)), and symmetrically for 1 > 2. With bias = 1 it
    is the Bradley-Terry loss of Eq. 2.
    """
    logit_21 = adv_2 - bias * adv_1
    logit_12 = adv_1 - bias * adv_2
    return (label * F.softplus(-logit_21) + (1 - label) * F.softplus(-logit_12)).mean()


def kl_regularised_scores(log_prob: torch.Tensor, ref_log_prob: torch.Tensor, alpha: float) -> torch.Tensor:
    """CPL+KL's segment advantage: alpha sum_t (log pi(a_t|s_t) - log pi_ref(a_t|s_t)): (..., T) -> (...).

    The log-ratio to a frozen reference policy in place of CPL's log pi: a policy equal to the
    reference scores 0 on every segment, and the preference loss moves it away only as far as the
    labels ask (the KL-regularised objective whose optimal advantage this is).
    """
    return alpha * (log_prob - ref_log_prob).sum(-1)


def preference_attention_scores(query: torch.Tensor, key: torch.Tensor,
                                reward: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Preference Transformer's segment score and step weights: (B, T, d), (B, T, d), (B, T) ->
    A(tau) (B,), w (B, T).

    z_i = sum_t softmax_t(q_i . k_t / sqrt d) r_t over every step t of the segment (bidirectional),
    A(tau) = mean_i z_i = sum_t w_t r_t with w_t = mean_i softmax_t(...), so the weights sum to 1.
    """
    attn = torch.softmax(query @ key.transpose(-1, -2) / math.sqrt(query.shape[-1]), dim=-1)  # (B, T_i, T_t)
    w = attn.mean(-2)  # (B, T)
    return (w * reward).sum(-1), w


def scale_to_return_span(rewards: np.ndarray) -> np.ndarray:
    """Rewards (K, T) times T / (max - min of the segments' returns), so the returns over D span T;
    unchanged where every segment's return is the same."""
    r = np.asarray(rewards, dtype=np.float64)
    span = float(np.ptp(r.sum(-1)))
    return r * (r.shape[-1] / span) if span > 0 else r


def dppo_distances(policy_action: torch.Tensor, action: torch.Tensor, temperature: float,
                   action_range: float = 2.0) -> torch.Tensor:
    """DPPO's policy-segment distance: mean_t ||(pi(s_t) - a_t) / action_range||_2 / temperature,
    (B, T, D_act) twice -> (B,); actions in [-1, 1] have range 2."""
    return torch.linalg.vector_norm((policy_action - action) / action_range, dim=-1).mean(-1) / temperature


def dppo_loss(distances: torch.Tensor, scores: torch.Tensor, lambd: float) -> torch.Tensor:
    """DPPO's contrastive policy loss over every pair (i, j) of a batch with score_i > score_j:
    -log [exp(-d_i) / (exp(-d_i) + exp(-lambda d_j))] = softplus(d_i - lambda d_j), mean over pairs:
    the policy is drawn to the better-scored segment of each pair and pushed from the worse one.
    (B,), (B,) -> scalar; a batch without such a pair gives 0."""
    better = scores[:, None] > scores[None, :]  # (B, B): i scored above j
    if not bool(better.any()):
        return distances.sum() * 0.0
    logits = distances[:, None] - lambd * distances[None, :]  # (B, B): d_i - lambda d_j
    return F.softplus(logits[better]).mean()


def expectile_loss(diff: torch.Tensor, expectile: float) -> torch.Tensor:
    """IQL's asymmetric L2: |tau - 1[diff < 0]| diff^2 with diff = target - prediction; mean."""
    weight = torch.where(diff > 0, expectile, 1.0 - expectile)
    return (weight * diff.square()).mean()
