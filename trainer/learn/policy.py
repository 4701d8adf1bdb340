"""What every algorithm shares so that comparisons are fair: the policy network, its optimiser and
the loop that fits it, evaluates it every E steps, logs, checkpoints and honours cancellation.

- `GaussianPolicy`: an MLP (2 hidden layers of 512, dropout 0.25, Table 10) with a tanh-bounded
  mean and, by default, a fixed standard deviation sigma = 1/sqrt(2), so that
  log pi(a|s) = -||a - mu(s)||^2 up to a constant: the likelihood of CPL's deterministic actor
  (`SquashedDeterministicActor`), whose code the paper's baselines and policy network come from.
  `fixed_std=None` learns a state-dependent log standard deviation instead. Where the weights
  concentrate on nearly deterministic actions (the scripted expert's own, which the advantage
  model picks out) that standard deviation falls to its floor, the gradient on the mean scales
  with 1/sigma^2 and the mean is fitted only where it already fits: on drawer-open the
  state-level ablation's learned policy sat at log std -5 in the gripper dimension and was
  further from the expert's action than BC's in y and z, with 0 % success.
  The deterministic action is the mean.
- `PolicyFitter.run(loss_fn, until)`: gradient steps with Adam (lr 3e-4, Table 10) on whatever loss
  an algorithm gives; every `eval.every` steps the shared evaluation, a metrics line and a
  checkpoint (`checkpoints/last.pt`) from which a crashed run resumes exactly.
- `weighted_mle_loss`: - sum_t w_{i,t} log pi(a_t|s_t) over D (Eq. 6-7 with segment weights
  broadcast over t; BC is w = 1; per-step weights give the state-level ablation and IQL's
  advantage-weighted regression), estimated on batches of segments drawn in proportion to weight.
"""

from __future__ import annotations

import contextlib
import math
import os
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Optional, Union

import numpy as np
import torch
import torch.nn as nn

from trainer import seeds
from trainer.learn.data import OfflineData
from trainer.learn.evaluation import EvalConfig, Evaluator, summarise
from trainer.learn.metrics import Tracker
from trainer.memory import keep_freed_memory


@dataclass
class PolicyConfig:
    hidden: int = 512
    """Width of each hidden layer (Table 10: 512)."""
    depth: int = 2
    """Number of hidden layers (Table 10: 2)."""
    dropout: float = 0.25
    """Dropout after each hidden layer (Table 10: 0.25)."""
    lr: float = 3e-4
    """Adam learning rate (Table 10: 3e-4)."""
    batch_segments: int = 16
    """Segments of D per gradient step for likelihood losses (x T steps each)."""
    fixed_std: Optional[float] = 0.5 ** 0.5
    """Standard deviation shared by every state and action dimension (1/sqrt 2: CPL's
    deterministic actor, log pi = -||a - mu||^2 up to a constant); None learns log std per state."""
    log_std_min: float = -5.0
    """Lower bound of the log standard deviation."""
    log_std_max: float = 2.0
    """Upper bound of the log standard deviation."""


@dataclass
class RuntimeConfig:
    device: str = "auto"
    """`auto` (cuda when present), `cpu` or `cuda`."""
    threads: int = 2
    """torch CPU threads (use 1 when running runs in parallel)."""
    bf16: Optional[bool] = None
    """bf16 autocast for network forwards on CPU (losses and log-probabilities stay fp32); None
    (auto) turns it on where the CPU multiplies bf16 natively (AVX512-BF16 or AMX), unless the
    environment says otherwise (`CPU_BF16_ENV`). Elsewhere it is emulated and slower than fp32
    (`python -m bench.bench_train_throughput --threads 1` on an AVX-512 Xeon without either: BC's
    policy step 2.4 times slower with it). A run's summary records what it used (`runtime/bf16`)."""


def setup(rt: RuntimeConfig, seed: int) -> torch.device:
    """Seeds, threads, denormal flushing and malloc's settings (`trainer.memory`); returns the device."""
    keep_freed_memory()
    torch.set_flush_denormal(True)
    torch.set_num_threads(max(1, min(rt.threads, os.cpu_count() or 1)))
    torch.manual_seed(seed)
    np.random.seed(seed % 2**32)
    if rt.device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if rt.device == "cuda" and not torch.cuda.is_available():
        raise ValueError("device cuda requested but no CUDA device is present")
    return torch.device(rt.device)


# What `runtime.bf16 = None` (auto) means on CPU, for every run of a machine or a worker: `auto` (or
# unset) follows the CPU's native support; `0` keeps fp32 (so that runs on machines with and without
# native bf16 compute alike), `1` turns bf16 on.
CPU_BF16_ENV = "PAWS_CPU_BF16"


def native_bf16() -> bool:
    """Whether this CPU multiplies bf16 in hardware (else torch emulates it, slower than fp32)."""
    return bool(torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported())


def auto_bf16() -> bool:
    """`runtime.bf16 = None` on CPU: `CPU_BF16_ENV` where it is set, else `native_bf16()`."""
    value = os.environ.get(CPU_BF16_ENV, "auto").strip().lower()
    if value not in ("auto", "", "0", "1"):
        raise ValueError(f"{CPU_BF16_ENV} takes auto, 0 or 1, got {value!r}")
    return native_bf16() if value in ("auto", "") else value == "1"


def uses_bf16(rt: RuntimeConfig, device: torch.device) -> bool:
    """Whether network forwards run under bf16 autocast on `device` (always on a GPU)."""
    if device.type == "cuda":
        return True
    return device.type == "cpu" and (auto_bf16() if rt.bf16 is None else rt.bf16)


def autocast(rt: RuntimeConfig, device: torch.device) -> contextlib.AbstractContextManager[Any]:
    if device.type == "cpu" and uses_bf16(rt, device):
        return torch.autocast("cpu", dtype=torch.bfloat16)
    if device.type == "cuda":
        return torch.autocast("cuda", dtype=torch.bfloat16)
    return contextlib.nullcontext()


class Dropout(nn.Module):
    """Inverted dropout whose masks come from numpy's PCG64, seeded from torch's generator.

    The same as `nn.Dropout` (each unit zeroed with probability p, p quantised to 1/65536, the rest
    scaled by 1/(1-p)); torch's CPU Bernoulli draw took a third of a policy step (10 ms for a
    1024 x 512 mask on one thread), PCG64's bits take a fifth of that. The seed is drawn from
    torch's global generator, so `torch.manual_seed` fixes the masks as it fixes everything else.
    On a GPU it is torch's own.
    """

    def __init__(self, p: float):
        super().__init__()
        if not 0 <= p < 1:
            raise ValueError(f"dropout must be in [0, 1), got {p}")
        self.p = p
        self.keep_below = round((1 - p) * 65536)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or self.p == 0:
            return x
        if x.device.type != "cpu":
            return nn.functional.dropout(x, self.p, training=True)
        seed = int(torch.randint(0, 2**62, (1,)).item())
        keep = pcg64_uint16(seed, x.numel()) < self.keep_below
        mask = np.multiply(keep, np.float32(1 / (1 - self.p)), dtype=np.float32)  # 1/(1-p) or 0
        return x * torch.from_numpy(mask.reshape(x.shape)).to(device=x.device, dtype=x.dtype)


def pcg64_uint16(seed: int, n: int) -> np.ndarray:
    """The first `n` little-endian uint16s of `Generator(PCG64(seed)).bytes(2 n)`, read straight
    from the generator's 64-bit outputs: `bytes` draws the same bits as 32-bit halves (low half
    first) and copies them three times on the way, which took a third of the mask's time."""
    words = np.random.PCG64(seed).random_raw((n + 3) // 4)  # 4 uint16s per 64-bit output
    return words.astype("<u8", copy=False).view("<u2")[:n]


class MLP(nn.Sequential):
    """Linear layers and ReLUs over the last dimension, the leading ones flattened into rows first:
    each Linear is then one matrix product with an output of its own (the same `addmm` that
    `nn.Linear` runs on a flattened view), so the ReLUs can work in place without autograd copying
    views back in the backward pass."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        lead = x.shape[:-1]
        return super().forward(x.reshape(-1, x.shape[-1])).reshape(*lead, -1)


def mlp(inp: int, hidden: int, depth: int, out: int, dropout: float = 0.0) -> MLP:
    layers: list[nn.Module] = []
    d = inp
    for _ in range(depth):
        layers += [nn.Linear(d, hidden), nn.ReLU(inplace=True)]
        if dropout > 0:
            layers.append(Dropout(dropout))
        d = hidden
    layers.append(nn.Linear(d, out))
    return MLP(*layers)


class GaussianPolicy(nn.Module):
    def __init__(self, obs_dim: int, action_dim: int, cfg: PolicyConfig):
        super().__init__()
        self.cfg = cfg
        if cfg.fixed_std is not None and not cfg.fixed_std > 0:
            raise ValueError(f"fixed_std must be positive or None, got {cfg.fixed_std}")
        outputs = action_dim if cfg.fixed_std is not None else 2 * action_dim
        self.net = mlp(obs_dim, cfg.hidden, cfg.depth, outputs, cfg.dropout)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """obs (..., D_obs) -> mean (..., D_act) in [-1, 1], log_std (..., D_act)."""
        out = self.net(obs).float()
        if self.cfg.fixed_std is not None:
            return torch.tanh(out), torch.full_like(out, math.log(self.cfg.fixed_std))
        mu, log_std = out.chunk(2, dim=-1)
        return torch.tanh(mu), log_std.clamp(self.cfg.log_std_min, self.cfg.log_std_max)

    def log_prob(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """log pi(a|s) summed over action dims: (..., D_obs), (..., D_act) -> (...).

        With a fixed standard deviation the normalising constant (the same for every policy) is
        left out, as in CPL: -0.5 ||(a - mu) / sigma||^2, which is -||a - mu||^2 at 1/sqrt 2.
        """
        mean, log_std = self(obs)
        z = (action.float() - mean) / log_std.exp()
        if self.cfg.fixed_std is not None:
            return (-0.5 * z.square()).sum(-1)
        return (-0.5 * z.square() - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)

    @torch.no_grad()
    def act(self, obs: torch.Tensor) -> torch.Tensor:
        return self(obs)[0]


def load_policy(folder: Union[str, os.PathLike[str]]) -> GaussianPolicy:
    """The final policy a run saved in its folder (`checkpoints/policy.pt`, written by
    `PolicyFitter.finish`), on the CPU, in evaluation mode."""
    path = os.path.join(folder, "checkpoints", "policy.pt")
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path}: the run saved no policy")
    saved = torch.load(path, map_location="cpu", weights_only=True)
    policy = GaussianPolicy(int(saved["obs_dim"]), int(saved["action_dim"]), PolicyConfig(**saved["policy_config"]))
    policy.load_state_dict(saved["state_dict"])
    return policy.eval()


@dataclass
class Result:
    """What `train(cfg)` returns: the summary numbers and the trained policy."""

    summary: dict[str, float]
    policy: GaussianPolicy
    history: dict[str, list[tuple[int, float]]]


Stats = Mapping[str, Union[float, torch.Tensor]]
"""A step's logged numbers: floats, or 0-d tensors read once per evaluation block (no sync a step)."""
LossFn = Callable[[np.random.Generator], tuple[torch.Tensor, Stats]]


def add_stats(sums: dict[str, Any], stats: Stats) -> None:
    """Adds a step's stats to the block's sums, in float64 as Python's floats would: a tensor is
    read when the block ends, not at every step."""
    for key, v in stats.items():
        value = v.detach().double() if isinstance(v, torch.Tensor) else float(v)
        sums[key] = sums.get(key, 0.0) + value


class PolicyFitter:
    """The shared policy, its optimiser and the fit/evaluate/checkpoint loop."""

    def __init__(self, data: OfflineData, cfg: PolicyConfig, eval_cfg: EvalConfig,
                 rt: RuntimeConfig, tracker: Tracker, device: torch.device, seed: int,
                 total_steps: int, lr: Optional[float] = None):
        self.data, self.cfg, self.eval_cfg, self.rt = data, cfg, eval_cfg, rt
        self.tracker, self.device, self.seed, self.total_steps = tracker, device, seed, total_steps
        self.policy = GaussianPolicy(data.obs_dim, data.action_dim, cfg).to(device)
        self.lr = lr if lr is not None else cfg.lr
        self.opt = self.new_optimizer()
        self.schedule: Callable[[int], float] = lambda step: 1.0
        """Learning-rate multiplier for the update at `step` (0-based)."""
        self.step = 0
        self.extra: dict[str, Any] = {}
        self._evaluator: Optional[Evaluator] = None
        self._data_tensors: Optional[tuple[torch.Tensor, torch.Tensor]] = None

    # --- checkpoints ---------------------------------------------------------------------
    def restore(self, ckpt: Optional[dict[str, Any]]) -> bool:
        if not ckpt or "policy" not in ckpt:
            return False
        self.policy.load_state_dict(ckpt["policy"])
        self.opt.load_state_dict(ckpt["opt"])
        self.step = int(ckpt["step"])
        return True

    def new_optimizer(self) -> torch.optim.Adam:
        """Adam over the policy's parameters. `foreach` updates all of them in one multi-tensor
        call per operation, bit for bit the per-tensor loop's numbers (`fused`, faster still, is
        not: it rounds differently)."""
        return torch.optim.Adam(self.policy.parameters(), lr=self.lr, foreach=True)

    def reset_optimizer(self) -> None:
        """A fresh Adam (no moments), as CPL does when it switches from BC to its own loss."""
        self.opt = self.new_optimizer()

    def checkpoint(self) -> None:
        self.tracker.save_checkpoint({"step": self.step, "policy": self.policy.state_dict(),
                                      "opt": self.opt.state_dict(), **self.extra})

    # --- the loop ------------------------------------------------------------------------
    def run(self, loss_fn: LossFn, until: int, samples_per_step: int) -> None:
        """Gradient steps on `loss_fn` until step `until`, evaluating every `eval.every` steps."""
        every = self.eval_cfg.every
        while self.step < until:
            end = min(until, (self.step // every + 1) * every)
            rng, torch_seed = seeds.policy_step_rng(self.seed, self.step)
            torch.manual_seed(torch_seed)
            sums: dict[str, Any] = {}
            n = end - self.step
            self.policy.train()
            t0 = time.perf_counter()
            for i in range(n):
                for group in self.opt.param_groups:
                    group["lr"] = self.lr * self.schedule(self.step + i)
                loss, stats = loss_fn(rng)
                self.opt.zero_grad(set_to_none=True)
                loss.backward()
                self.opt.step()
                add_stats(sums, stats)
            dt = max(time.perf_counter() - t0, 1e-9)
            self.step = end
            values = {k: float(v) / n for k, v in sums.items()}
            values["perf/steps_per_s"] = n / dt
            values["perf/samples_per_s"] = n * samples_per_step / dt
            if self.step % every == 0 or self.step == self.total_steps:
                values.update(self.evaluate())
            self.tracker.log(self.step, values)
            self.tracker.line(self.step, self.total_steps, {
                k: values[k] for k in ("train/policy_loss", "eval/success_rate", "eval/return")
                if k in values})
            self.checkpoint()
            self.tracker.check_cancel()

    def evaluate(self) -> dict[str, float]:
        if self._evaluator is None:
            self._evaluator = Evaluator(self.data.task, self.eval_cfg, self.seed)
        self.policy.eval()

        def act(obs: np.ndarray) -> np.ndarray:
            with autocast(self.rt, self.device):
                return self.policy.act(torch.as_tensor(obs, device=self.device)).float().cpu().numpy()

        out = self._evaluator(act)
        self.policy.train()
        return out

    def data_tensors(self) -> tuple[torch.Tensor, torch.Tensor]:
        """D's observations and actions as tensors on the device, made once (on the CPU they share
        the arrays' memory): a batch is an `index_select` of them."""
        if self._data_tensors is None:
            self._data_tensors = (torch.as_tensor(self.data.obs, device=self.device),
                                  torch.as_tensor(self.data.action, device=self.device))
        return self._data_tensors

    def weighted_mle_loss(self, weights: np.ndarray) -> LossFn:
        """Eq. 6-7: - sum_{i,t} w_{i,t} log pi(a_t|s_t) over D, weights (K, T), estimated per batch.

        Segments are drawn with probability proportional to their mean weight (with replacement)
        and each step keeps its weight relative to its segment's mean (1 for segment weights), so
        the batch loss is an unbiased estimate of the weighted objective up to a constant factor.
        Drawing uniformly and multiplying by w instead gives the same expectation, but with
        n_eff = 10 % of D about nine in ten drawn segments carry almost no weight: the batch is
        effectively a tenth of its size. With uniform weights (BC) this is uniform sampling.
        """
        w = np.asarray(weights, dtype=np.float64)  # (K, T)
        seg_mean = w.mean(-1)  # (K,)
        if not np.isfinite(w).all() or (w < 0).any() or seg_mean.sum() <= 0:
            raise ValueError("policy weights must be finite, non-negative and not all zero")
        p = seg_mean / seg_mean.sum()
        rel = torch.as_tensor(w / np.maximum(seg_mean, 1e-300)[:, None], dtype=torch.float32,
                              device=self.device)  # (K, T): step weight / its segment's mean
        k = len(self.data.obs)
        obs, action = self.data_tensors()  # (K, T, D_obs), (K, T, D_act)

        def loss_fn(rng: np.random.Generator) -> tuple[torch.Tensor, Stats]:
            idx = torch.as_tensor(rng.choice(k, size=self.cfg.batch_segments, replace=True, p=p), device=self.device)
            with autocast(self.rt, self.device):
                logp = self.policy.log_prob(obs.index_select(0, idx), action.index_select(0, idx))  # (B, T)
            loss = -(rel.index_select(0, idx) * logp).mean()
            return loss, {"train/policy_loss": loss.detach(), "train/log_prob": logp.detach().mean()}

        return loss_fn

    # --- the end -------------------------------------------------------------------------
    def finish(self, stats: dict[str, float]) -> Result:
        if self._evaluator is not None:
            self._evaluator.close()
        self.tracker.save_artifact("policy.pt", {
            "state_dict": self.policy.state_dict(), "obs_dim": self.data.obs_dim,
            "action_dim": self.data.action_dim, "policy_config": vars(self.cfg)})
        w = self.eval_cfg.window
        summary = dict(stats)
        for key in ("eval/success_rate", "eval/return"):
            s = summarise(self.tracker.curve(key), w)
            summary[f"{key}/max_smoothed"] = s["max_smoothed"]
            summary[f"{key}/last"] = s["last"]
        summary["steps"] = self.step
        summary["runtime/bf16"] = float(uses_bf16(self.rt, self.device))
        return Result(summary=summary, policy=self.policy, history=self.tracker.history)
