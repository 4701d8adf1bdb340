"""The SAC actor as behaviour levels use it: a tanh-squashed Gaussian policy, its log-probability
and its checkpoint files (`actor_<step>.pt`, the state_dict, beside `actor_<step>.json`, what
rebuilds it). Training lives in `trainer.behaviour.sac`; acting and scoring in
`trainer.behaviour.policies.SACPolicy`, which needs only this module."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any, Optional

import torch
import torch.nn.functional as F
from torch import nn

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


class Actor(nn.Module):
    """obs -> (mean, log_std) of the pre-tanh Gaussian."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...] = (256, 256)):
        super().__init__()
        layers: list[nn.Module] = []
        d = obs_dim
        for h in hidden:
            layers += [nn.Linear(d, h), nn.ReLU()]
            d = h
        self.trunk = nn.Sequential(*layers)
        self.head = nn.Linear(d, 2 * act_dim)
        self.obs_dim, self.act_dim, self.hidden = obs_dim, act_dim, tuple(hidden)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, log_std = self.head(self.trunk(obs)).chunk(2, dim=-1)
        return mean, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)


def _tanh_log_det(u: torch.Tensor) -> torch.Tensor:
    """log |d tanh(u) / du| = log(1 - tanh(u)^2), computed stably, summed over the last dim."""
    return (2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))).sum(-1)


def _gaussian_log_prob(u: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    z = (u - mean) * torch.exp(-log_std)
    return (-0.5 * z.pow(2) - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)


def sample_action(mean: torch.Tensor, log_std: torch.Tensor,
                  noise: Optional[torch.Tensor] = None) -> tuple[torch.Tensor, torch.Tensor]:
    """a = tanh(mean + std * eps) and log pi(a|s) (reparameterised)."""
    eps = torch.randn_like(mean) if noise is None else noise
    u = mean + torch.exp(log_std) * eps
    return torch.tanh(u), _gaussian_log_prob(u, mean, log_std) - _tanh_log_det(u)


def squashed_log_prob(mean: torch.Tensor, log_std: torch.Tensor, action: torch.Tensor,
                      eps: float = 1e-6) -> torch.Tensor:
    """log pi(a|s) of a given action in (-1, 1) (clipped to +-(1 - eps): tanh never reaches +-1)."""
    a = action.clamp(-1.0 + eps, 1.0 - eps)
    u = torch.atanh(a)
    return _gaussian_log_prob(u, mean, log_std) - _tanh_log_det(u)


def atomic_write(path: Path, write: Callable[[Path], object]) -> None:
    """Write through a temporary file and one rename, so a reader never sees half a file."""
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    write(tmp)
    os.replace(tmp, path)


def write_json(path: Path, obj: Any) -> None:
    atomic_write(path, lambda p: p.write_text(json.dumps(obj, indent=1)))


def save_actor(actor: Actor, path: Path, meta: dict[str, Any]) -> None:
    """An actor checkpoint: `path` (.pt state_dict) and `path.with_suffix('.json')` (its description)."""
    atomic_write(path, lambda p: torch.save(actor.state_dict(), p))
    write_json(path.with_suffix(".json"), {"format": "paws-sac-actor-1", "obs_dim": actor.obs_dim,
                                           "act_dim": actor.act_dim, "hidden": list(actor.hidden), **meta})


def load_actor(path: str | Path) -> tuple[Actor, dict[str, Any]]:
    """Load an actor checkpoint from its .pt (or .json) path."""
    path = Path(path)
    meta = json.loads(path.with_suffix(".json").read_text())
    actor = Actor(meta["obs_dim"], meta["act_dim"], tuple(meta["hidden"]))
    actor.load_state_dict(torch.load(path.with_suffix(".pt"), map_location="cpu", weights_only=True))
    actor.eval()
    return actor, meta
