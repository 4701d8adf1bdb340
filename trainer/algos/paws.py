"""PAWS: Preference Learning with Advantage-weighted Segments (the paper, sections 3-4, Alg. 1).

1. Advantage model A_phi(s, a) (an MLP or an encoder-only transformer with a per-step head) trained
   with the Bradley-Terry loss over summed per-step advantages (Eq. 1-2), with early stopping on
   the preference accuracy (Eq. 3): stop at accuracy >= alpha = 0.995 or at a step cap. `stop_on`
   picks the pairs: the training preferences (Eq. 3 as written) or a held-out split (keeping the
   best checkpoint on it).
2. Every segment of the offline set D is scored, A(tau) = sum_t gamma^t A_phi(s_t, a_t), optionally
   standardised over D; weights w_i = exp(A_i / lambda) (Eq. 5-6), self-normalised, with lambda from
   the dual g(lambda) (Eq. 8) and epsilon adapted until n_eff (Eq. 9) is the target fraction of |D|
   (section 3.3), or by bisection on log lambda for the same target (they agree; see tests).
3. The shared Gaussian policy maximises sum_tau w(tau) sum_t log pi(a_t|s_t) (Eq. 6-7): every step
   of a segment shares its segment's weight.

`weighting="state"` is the paper's state-level ablation (section 4.1, Tables 3, 6, 7): each step is
weighted by exp(A_phi(s_t, a_t) / lambda), lambda set the same way over all steps of D.

Differences from the paper:
- CPU defaults are smaller (advantage MLP 3x256, transformer width 64 with 2 layers and 4 heads,
  a few thousand policy steps); the `paper` preset has Table 10's sizes. The paper does not give
  the number of advantage or policy steps or batch sizes; ours are in `Config` and `PRESETS`.
- Early stopping is Eq. 3 as written by default (`stop_on="train"`, on the training preferences,
  capped at 5000 advantage-model steps), which the reproduction's pre-registered comparison picked
  over the held-out rule (`stop_on="heldout"`: the best model on a held-out split, the default
  before; docs/results/reproduction.md). Under `stop_on="train"` the advantage model trains on every labelled pair, as
  the paper trains on all of D_pref (`pairs_for_rule`); only `stop_on="heldout"` splits off its
  held-out tenth (`data.val_fraction`), keeps it out of training and logs its accuracy. With fewer
  than 10 labelled pairs nothing is held out.
- The policy loss averages log pi over the steps of a batch of segments drawn from D with
  probability w_i (self-normalised); an unbiased estimate of Eq. 6 up to a constant factor, with
  the whole batch carrying weight (`PolicyFitter.weighted_mle_loss`).
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass, field
from typing import Literal, Optional

import numpy as np
import torch
import torch.nn as nn

from trainer import seeds
from trainer.learn import data as offline
from trainer.learn import maths
from trainer.learn.data import DataConfig, OfflineData
from trainer.learn.evaluation import EvalConfig
from trainer.learn.metrics import Tracker
from trainer.learn.policy import PolicyConfig, PolicyFitter, Result, RuntimeConfig, autocast, mlp, setup


@dataclass
class Config:
    data: DataConfig = field(default_factory=DataConfig)
    """Which dataset and labels."""
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    """The shared policy network and its optimiser."""
    eval: EvalConfig = field(default_factory=EvalConfig)
    """The shared evaluation schedule."""
    runtime: RuntimeConfig = field(default_factory=RuntimeConfig)
    """Device, threads, bf16."""
    seed: int = 0
    """Seed for splits, batches, initialisation and evaluation layouts."""
    advantage_model: Literal["mlp", "transformer"] = "mlp"
    """Parameterisation of A_phi(s, a)."""
    mlp_hidden: int = 256
    """MLP advantage model: width (Table 10: 512)."""
    mlp_layers: int = 3
    """MLP advantage model: hidden layers (Table 10: 3)."""
    transformer_width: int = 64
    """Transformer advantage model: model width (Table 10: 512)."""
    transformer_layers: int = 2
    """Transformer advantage model: encoder layers (Table 10: 4)."""
    transformer_heads: int = 4
    """Transformer advantage model: attention heads (Table 10: 8)."""
    transformer_dropout: float = 0.1
    """Transformer advantage model: dropout (Table 10: 0.1)."""
    max_len: int = 64
    """Transformer advantage model: longest segment (learned positions; Table 10: 64)."""
    adv_lr: float = 3e-4
    """Advantage model learning rate (Table 10: 3e-4)."""
    adv_batch: int = 64
    """Labelled pairs per advantage-model step."""
    adv_max_steps: int = 5000
    """Step cap of advantage-model training (Eq. 3 reached alpha by step 1125-3075 on the
    reproduction's 450 training pairs; the held-out rule ran there with a cap of 500)."""
    adv_min_steps: int = 100
    """Steps before early stopping may trigger."""
    adv_check_every: int = 25
    """Measure both splits' accuracy every this many advantage-model steps."""
    stop_accuracy: float = 0.995
    """Early stopping: preference accuracy (Eq. 3) at which to stop (Table 10: alpha = 0.995)."""
    stop_on: Literal["heldout", "train"] = "train"
    """Which pairs Eq. 3's accuracy is measured on. `train`: the training preferences D_pref, as
    the paper writes it, which are then every labelled pair, and the model at the stop is kept.
    `heldout`: a held-out split (`data.val_fraction`, not trained on), and the best model on it is
    kept; both splits' accuracy is logged."""
    gamma: float = 1.0
    """Discount inside a segment's summed advantage (Table 10: 1.0)."""
    standardise: bool = True
    """Standardise the scores over D before weighting (lambda adapts either way)."""
    target_neff: float = 0.1
    """Target n_eff as a fraction of |D| (Eq. 9; 0.1 MetaWorld, 0.3 locomotion)."""
    lambda_method: Literal["dual", "bisection"] = "dual"
    """`dual`: minimise Eq. 8 with epsilon adapted to the target; `bisection`: on log lambda."""
    weighting: Literal["segment", "state"] = "segment"
    """`segment`: PAWS (Eq. 6-7); `state`: the state-level ablation, per-step weights."""
    steps: int = 20000
    """Policy gradient steps."""


PRESETS: dict[str, dict] = {
    "cpu": {},
    # Table 10's sizes; steps and batch sizes (not in the paper) sized for a GPU.
    "paper": {"mlp_hidden": 512, "mlp_layers": 3, "transformer_width": 512,
              "transformer_layers": 4, "transformer_heads": 8, "adv_max_steps": 20000,
              "adv_check_every": 100, "steps": 50000, "policy": {"batch_segments": 64},
              "runtime": {"bf16": False}},
}


# --- advantage models ----------------------------------------------------------------------------

class MLPAdvantage(nn.Module):
    """A_phi(s, a) per step: (B, T, D_obs), (B, T, D_act) -> (B, T); no output activation."""

    def __init__(self, obs_dim: int, action_dim: int, hidden: int, layers: int):
        super().__init__()
        self.net = mlp(obs_dim + action_dim, hidden, layers, 1)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([obs, action], -1)).squeeze(-1)


class TransformerAdvantage(nn.Module):
    """Encoder-only transformer over a segment's (s_t, a_t) tokens, learned positions, per-step head."""

    def __init__(self, obs_dim: int, action_dim: int, width: int, layers: int, heads: int,
                 dropout: float, max_len: int):
        super().__init__()
        self.embed = nn.Linear(obs_dim + action_dim, width)
        self.pos = nn.Parameter(torch.zeros(1, max_len, width))
        nn.init.normal_(self.pos, std=0.02)
        layer = nn.TransformerEncoderLayer(width, heads, 4 * width, dropout, batch_first=True,
                                           norm_first=True, activation="gelu")
        self.encoder = nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(width)
        self.head = nn.Linear(width, 1)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        t = obs.shape[1]
        if t > self.pos.shape[1]:
            raise ValueError(f"segment length {t} exceeds the model's max_len {self.pos.shape[1]}")
        x = self.embed(torch.cat([obs, action], -1)) + self.pos[:, :t]  # (B, T, W)
        return self.head(self.norm(self.encoder(x))).squeeze(-1)  # (B, T)


def build_advantage_model(cfg: Config, obs_dim: int, action_dim: int) -> nn.Module:
    if cfg.advantage_model == "mlp":
        return MLPAdvantage(obs_dim, action_dim, cfg.mlp_hidden, cfg.mlp_layers)
    return TransformerAdvantage(obs_dim, action_dim, cfg.transformer_width, cfg.transformer_layers,
                                cfg.transformer_heads, cfg.transformer_dropout, cfg.max_len)


# --- 1. advantage learning (Eq. 1-3) ----------------------------------------------------------

def pairs_for_rule(cfg: Config, data: OfflineData) -> OfflineData:
    """The pairs the advantage model trains on: all of them under Eq. 3 on D_pref (`stop_on=train`),
    the loader's split (training part, held-out part) under `stop_on=heldout`."""
    if cfg.stop_on == "heldout":
        return data
    every = {k: np.concatenate([data.train[k], data.val[k]]) for k in data.train}
    return dataclasses.replace(data, train=every, val={k: v[:0] for k, v in data.val.items()})


def pair_scores(model: nn.Module, batch: dict[str, torch.Tensor], cfg: Config,
                device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """A(tau_1), A(tau_2): (B,), (B,) in fp32."""
    with autocast(cfg.runtime, device):
        a1 = model(batch["obs_1"], batch["action_1"])  # (B, T)
        a2 = model(batch["obs_2"], batch["action_2"])  # (B, T)
    return maths.segment_scores(a1.float(), cfg.gamma), maths.segment_scores(a2.float(), cfg.gamma)


@torch.no_grad()
def split_metrics(model: nn.Module, data: OfflineData, pairs: dict[str, np.ndarray], cfg: Config,
                  device: torch.device) -> tuple[float, float]:
    """(BT loss, preference accuracy) over a whole split; nan for an empty split."""
    n = len(pairs["label"])
    if n == 0:
        return float("nan"), float("nan")
    model.eval()
    parts_1: list[torch.Tensor] = []
    parts_2: list[torch.Tensor] = []
    parts_lab: list[torch.Tensor] = []
    for start in range(0, n, 256):
        b = offline.pair_batch(data, pairs, np.arange(start, min(n, start + 256)), device)
        x1, x2 = pair_scores(model, b, cfg, device)
        parts_1.append(x1)
        parts_2.append(x2)
        parts_lab.append(b["label"])
    model.train()
    s1, s2, lab = torch.cat(parts_1), torch.cat(parts_2), torch.cat(parts_lab)
    return maths.bt_loss(s1, s2, lab).item(), maths.preference_accuracy(s1, s2, lab).item()


def train_advantage(cfg: Config, data: OfflineData, tracker: Tracker,
                    device: torch.device) -> tuple[nn.Module, dict[str, float]]:
    if len(data.train["label"]) == 0:
        raise ValueError("no labelled pairs to learn the advantage model from")
    model = build_advantage_model(cfg, data.obs_dim, data.action_dim).to(device)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.adv_lr)
    rng = seeds.rng(cfg.seed, seeds.ADVANTAGE_BATCHES)
    held_out = cfg.stop_on == "heldout" and len(data.val["label"]) > 0
    best: tuple[float, float] = (-1.0, math.inf)  # (accuracy, loss) on the monitored split
    best_state, best_step, step = copy.deepcopy(model.state_dict()), 0, 0
    train_loss = train_acc = val_loss = val_acc = float("nan")
    while step < cfg.adv_max_steps:
        idx = offline.batch_indices(len(data.train["label"]), cfg.adv_batch, rng)
        batch = offline.pair_batch(data, data.train, idx, device)  # (B, T, D) each, label (B,)
        s1, s2 = pair_scores(model, batch, cfg, device)
        loss = maths.bt_loss(s1, s2, batch["label"])  # Eq. 2
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        step += 1
        if step % cfg.adv_check_every and step != cfg.adv_max_steps:
            continue
        train_loss, train_acc = split_metrics(model, data, data.train, cfg, device)
        val_loss, val_acc = split_metrics(model, data, data.val, cfg, device)
        tracker.log(step, {"train/adv_loss": train_loss, "train/adv_accuracy": train_acc,
                           "train/adv_val_loss": val_loss, "train/adv_val_accuracy": val_acc})
        acc, mon_loss = (val_acc, val_loss) if held_out else (train_acc, train_loss)
        if not held_out or (acc, -mon_loss) > (best[0], -best[1]):  # Eq. 3 on D_pref keeps the last
            best, best_state, best_step = (acc, mon_loss), copy.deepcopy(model.state_dict()), step
        if step >= cfg.adv_min_steps and acc >= cfg.stop_accuracy:  # Eq. 3 early stopping
            break
        tracker.check_cancel()
    model.load_state_dict(best_state)
    final_train = split_metrics(model, data, data.train, cfg, device)
    final_val = split_metrics(model, data, data.val, cfg, device)
    return model, {"train/adv_steps": step, "train/adv_best_step": best_step,
                   "train/adv_accuracy_best": final_train[1],
                   "train/adv_val_accuracy_best": final_val[1],
                   "train/adv_val_loss_best": final_val[0]}


@torch.no_grad()
def score_all(model: nn.Module, data: OfflineData, cfg: Config, device: torch.device) -> np.ndarray:
    """Per-step advantages A_phi(s_t, a_t) for every segment of D: (K, T)."""
    model.eval()
    out = []
    for start in range(0, len(data.obs), 256):
        b = offline.segment_batch(data, np.arange(start, min(len(data.obs), start + 256)), device)
        with autocast(cfg.runtime, device):
            out.append(model(b["obs"], b["action"]).float().cpu().numpy())  # (B, T)
    return np.concatenate(out).astype(np.float64)


# --- 2. weights (Eq. 5-9) ----------------------------------------------------------------------

def segment_weights(per_step: np.ndarray, cfg: Config) -> tuple[np.ndarray, dict[str, float]]:
    """Weights over D shaped (K, T), mean 1, and the lambda / epsilon / n_eff that produced them."""
    k, t = per_step.shape
    if cfg.weighting == "segment":
        gam = cfg.gamma ** np.arange(t)
        adv = (per_step * gam).sum(-1)  # A(tau) (K,)
    else:
        adv = per_step.reshape(-1)  # A(s_t, a_t) (K*T,)
    if cfg.standardise:
        adv = maths.standardise(adv)
    if cfg.lambda_method == "dual":
        sol = maths.lambda_for_target_neff(adv, cfg.target_neff)
    else:
        sol = maths.lambda_by_bisection(adv, cfg.target_neff)
    w = maths.normalised_weights(adv, sol.lam) * len(adv)  # mean 1 over D
    weights = np.repeat(w[:, None], t, axis=1) if cfg.weighting == "segment" else w.reshape(k, t)
    stats = {"train/lambda": sol.lam, "train/epsilon": sol.eps, "train/n_eff": sol.n_eff,
             "train/n_eff_fraction": sol.n_eff_fraction, "train/weight_max": float(w.max()),
             "train/weight_min": float(w.min()), "train/weight_std": float(w.std())}
    return weights, stats


def preferred_weight_ratio(weights: np.ndarray, pairs: dict[str, np.ndarray]) -> float:
    """Mean segment weight of preferred over rejected segments in decided pairs (> 1 is right)."""
    seg_w = weights.mean(-1)
    decided = pairs["label"] != 0.5
    if not decided.any():
        return float("nan")
    two = pairs["label"][decided] > 0.5
    s1, s2 = pairs["seg_1"][decided], pairs["seg_2"][decided]
    win, lose = np.where(two, s2, s1), np.where(two, s1, s2)
    return float(seg_w[win].mean() / seg_w[lose].mean())


# --- 3. the policy (Eq. 6-7) and the whole run ----------------------------------------------------

def train(cfg: Config, tracker: Optional[Tracker] = None) -> Result:
    tracker = tracker or Tracker()
    device = setup(cfg.runtime, cfg.seed)
    data = pairs_for_rule(cfg, offline.load(cfg.data, cfg.seed))
    fitter = PolicyFitter(data, cfg.policy, cfg.eval, cfg.runtime, tracker, device, cfg.seed,
                          cfg.steps)
    ckpt = tracker.load_checkpoint(keep=("train/adv_", "labels/"))
    if ckpt is not None and "weights" in ckpt:
        fitter.restore(ckpt)
        weights, stats = ckpt["weights"], ckpt["stats"]
    else:
        tracker.log(0, {"labels/train_pairs": len(data.train["label"]),
                        "labels/val_pairs": len(data.val["label"]), "labels/pairs": data.n_labels,
                        "labels/segments": len(data.obs)})
        model, stats = train_advantage(cfg, data, tracker, device)
        tracker.save_artifact("advantage.pt", {"state_dict": model.state_dict(),
                                               "obs_dim": data.obs_dim, "action_dim": data.action_dim})
        weights, weight_stats = segment_weights(score_all(model, data, cfg, device), cfg)
        stats.update(weight_stats)
        stats["train/weight_preferred_ratio"] = preferred_weight_ratio(weights, data.train)
        tracker.log(0, stats)
        tracker.line(0, cfg.steps, {k: stats[k] for k in ("train/adv_accuracy_best", "train/adv_val_accuracy_best",
                                                          "train/lambda", "train/n_eff")})
    fitter.extra = {"weights": weights, "stats": stats}
    fitter.checkpoint()
    fitter.run(fitter.weighted_mle_loss(weights), cfg.steps,
               cfg.policy.batch_segments * data.obs.shape[1])
    return fitter.finish(stats)
