"""Behaviour policies: the scripted MetaWorld expert, its degraded versions, SAC checkpoints.

A policy is described by a JSON-able `BehaviourSpec` (so it travels into worker processes and
into dataset metadata) and built with `build_policy`. Every policy maps the env's current
observation to an action in [-1, 1]; scripted experts read MetaWorld's 39-dim observation.
"""

from __future__ import annotations

import copy
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any, Protocol

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from trainer.behaviour.actor import LOG_STD_MAX, LOG_STD_MIN, load_actor, squashed_log_prob


@dataclass(frozen=True)
class BehaviourSpec:
    """One behaviour level."""

    kind: str  # "scripted" | "sac"
    p_random: float = 0.0
    """Scripted: probability of replacing the expert's action with a uniform random one."""
    noise: float = 0.0
    """Scripted: std of Gaussian noise added to the expert's action (before clipping)."""
    checkpoint: str | None = None
    """SAC: path of an actor checkpoint (actor_<step>.pt, with its .json) of trainer/behaviour/sac.py."""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict[str, Any]) -> BehaviourSpec:
        return BehaviourSpec(**{k: d[k] for k in ("kind", "p_random", "noise", "checkpoint") if k in d})


class Policy(Protocol):
    def act(self, env: Any, obs: np.ndarray) -> np.ndarray: ...


class ScriptedExpert:
    """MetaWorld's hand-written policy for a task: a deterministic a*(s)."""

    def __init__(self, task: str):
        import metaworld.policies as mwp
        from metaworld.policies.policy import Policy as MetaWorldPolicy

        # every value of the map is a concrete subclass; mypy joins them into their abstract base
        policy_cls: Callable[[], MetaWorldPolicy] = mwp.ENV_POLICY_MAP[task]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self.policy = policy_cls()

    def action(self, full_obs: np.ndarray) -> np.ndarray:
        # A copy: some of MetaWorld's policies (door-open's among them) edit the observation in place.
        obs = np.array(full_obs, dtype=np.float64)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return np.clip(np.asarray(self.policy.get_action(obs), dtype=np.float64), -1, 1)

    def actions(self, full_obs: np.ndarray) -> np.ndarray:
        """a*(s) for a stack of observations (..., 39) -> (..., 4)."""
        flat = full_obs.reshape(-1, full_obs.shape[-1])
        out = np.stack([self.action(o) for o in flat])
        return out.reshape(*full_obs.shape[:-1], out.shape[-1])

    def act(self, env: Any, obs: np.ndarray) -> np.ndarray:
        return self.action(env.full_obs)


class DegradedExpert:
    """The scripted expert with actions replaced by random ones (prob. p) and/or Gaussian noise."""

    def __init__(self, task: str, p_random: float, noise: float, rng: np.random.Generator):
        if not 0.0 <= p_random <= 1.0:
            raise ValueError(f"p_random must be in [0, 1], got {p_random}")
        if noise < 0:
            raise ValueError(f"noise must be >= 0, got {noise}")
        self.expert = ScriptedExpert(task)
        self.p_random, self.noise, self.rng = p_random, noise, rng

    def act(self, env: Any, obs: np.ndarray) -> np.ndarray:
        a = self.expert.action(env.full_obs)
        if self.noise > 0:
            a = a + self.rng.normal(0.0, self.noise, size=a.shape)
        if self.rng.random() < self.p_random:
            a = self.rng.uniform(-1.0, 1.0, size=a.shape)
        return np.clip(a, -1.0, 1.0)


class SACPolicy:
    """An actor checkpoint of our SAC (trainer/behaviour/sac.py), acting stochastically (as a behaviour
    policy does): a = tanh(u), u ~ N(mean(s), std(s)^2). `checkpoint` is the actor's .pt (or .json) path."""

    def __init__(self, checkpoint: str, deterministic: bool = False, rng: np.random.Generator | None = None):
        self.actor, self.meta = load_actor(checkpoint)
        self.deterministic = deterministic
        self.rng = rng if rng is not None else np.random.default_rng()
        self.layers = [(m.weight.detach(), m.bias.detach()) for m in self.actor.trunk if isinstance(m, nn.Linear)]
        self.head = (self.actor.head.weight.detach(), self.actor.head.bias.detach())
        # Scoring runs a float64 copy: a float32 matrix product's rounding can depend on how many
        # rows it is given (seen on one CPU: 4e-7 relative between 2 and 6 rows), and a score must
        # be a function of the state and action alone, whatever else is scored beside them.
        self.scorer = copy.deepcopy(self.actor).double()

    def _dist(self, obs: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """(mean, log_std) in float64 for a stack of observations (..., D_obs), as scoring uses them."""
        with torch.no_grad():
            return self.scorer(torch.as_tensor(np.asarray(obs, dtype=np.float32).astype(np.float64)))

    def _dist_one(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """`actor.forward` for one observation, the same torch operations on the same weights
        (so the same numbers) without the modules' call overhead: 0.24 against 0.40 ms an action
        (one thread, 2-core machine)."""
        with torch.inference_mode():
            x = torch.from_numpy(np.asarray(obs, dtype=np.float32))
            for w, b in self.layers:
                x = torch.relu(F.linear(x, w, b))
            mean, log_std = F.linear(x, *self.head).chunk(2, dim=-1)
            std = torch.exp(log_std.clamp(LOG_STD_MIN, LOG_STD_MAX))
            return mean.numpy().astype(np.float64), std.numpy().astype(np.float64)

    def act(self, env: Any, obs: np.ndarray) -> np.ndarray:
        mean, std = self._dist_one(obs)
        if self.deterministic:
            return np.tanh(mean)
        eps = self.rng.standard_normal(mean.shape)
        return np.tanh(mean + std * eps)

    def log_prob(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """log pi(a|s) through the squashed Gaussian, for stacks (..., D_obs), (..., D_act) -> (...).
        Actions are clipped to +-(1 - 1e-6): the tanh squash never reaches +-1."""
        flat_o = np.asarray(obs, dtype=np.float32).reshape(-1, obs.shape[-1])
        flat_a = torch.as_tensor(np.asarray(actions, dtype=np.float64).reshape(-1, actions.shape[-1]))
        mean, log_std = self._dist(flat_o)
        with torch.no_grad():
            lp = squashed_log_prob(mean, log_std, flat_a)
        return lp.numpy().reshape(obs.shape[:-1])

    def expected_log_prob(self, obs: np.ndarray, samples: int = 16) -> np.ndarray:
        """E_{a ~ pi(.|s)} log pi(a|s) (minus the policy's entropy at s) for a stack (..., D_obs) -> (...),
        estimated with the same `samples` noise draws at every state, so that the estimate is a
        function of the state alone (two equal states get equal values, whatever else is scored)."""
        flat_o = np.asarray(obs, dtype=np.float32).reshape(-1, obs.shape[-1])
        mean, log_std = self._dist(flat_o)
        noise = torch.as_tensor(np.random.default_rng(0).standard_normal((samples, mean.shape[-1])))
        total = torch.zeros(len(flat_o), dtype=torch.float64)
        with torch.no_grad():
            for eps in noise:
                total += squashed_log_prob(mean, log_std, torch.tanh(mean + torch.exp(log_std) * eps))
        return (total / samples).numpy().reshape(obs.shape[:-1])


def build_policy(spec: BehaviourSpec, task: str, rng: np.random.Generator) -> Policy:
    if spec.kind == "scripted":
        return DegradedExpert(task, spec.p_random, spec.noise, rng)
    if spec.kind == "sac":
        if not spec.checkpoint:
            raise ValueError("a SAC behaviour level needs a checkpoint path")
        return SACPolicy(spec.checkpoint, rng=rng)
    raise ValueError(f"unknown behaviour kind {spec.kind!r}; known: scripted, sac")
