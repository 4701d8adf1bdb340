"""Oracle teachers: score each segment, then decide a pair, optionally with B-Pref's noise.

Scores (higher is better):
- `expert`: the expert's summed log-likelihood of the segment's actions, the paper's oracle. A
  scripted MetaWorld expert is treated as N(a*(s), sigma^2 I); a SAC checkpoint (locomotion, or
  any task given `checkpoint`) uses its own log-probability.
- `advantage`: the expert's log-likelihood centred at each state, sum_t [log pi*(a_t|s_t) -
  E_{a ~ pi*(.|s_t)} log pi*(a|s_t)]: an advantage whose mean under the expert is 0 in every state,
  the regret model of preferences (a segment's summed advantage) that the paper follows. The plain
  log-likelihood adds the expert's negative entropy at each state, so segments from states where
  the expert is unsure (the reach at the start of an episode) score low whatever their actions.
  For a scripted expert (fixed sigma) the two differ by a constant and label alike.
- `return`: the summed true reward.

Decisions (B-Pref, Lee et al. 2021): pairs whose scores agree to within `tie_rtol` of their size
are exact ties and always `equal` (two segments of a deterministic expert's own actions score the
same, up to float round-off, and a coin must not decide them); with `equal_threshold` > 0 pairs
whose scores differ by less are `equal` too; with `beta` set the teacher is Boltzmann-rational, P[right] = sigmoid(beta (s2 - s1));
with `mistake_rate` > 0 a decided answer is flipped with that probability.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Optional

import numpy as np

from trainer.behaviour.policies import SACPolicy, ScriptedExpert
from trainer.sim.envs import METAWORLD_TASKS

TEACHERS = ("expert", "advantage", "return")


@dataclass(frozen=True)
class TeacherConfig:
    name: str = "expert"
    """Score: `expert` (summed expert log-likelihood), `advantage` (the same centred at each state)
    or `return` (summed true reward)."""
    sigma: float = 0.3
    """Std of the Gaussian around a scripted expert's action."""
    beta: Optional[float] = None
    """Boltzmann rationality; None answers deterministically."""
    mistake_rate: float = 0.0
    """Probability of flipping a decided answer."""
    equal_threshold: float = 0.0
    """Score differences at or below this are labelled `equal` (0: only exact ties)."""
    checkpoint: Optional[str] = None
    """A SAC checkpoint to use as the expert instead of the scripted one."""
    tie_rtol: float = 1e-6
    """Scores within this relative distance are an exact tie: `equal`, whatever beta or mistakes."""
    base: Optional[str] = None
    """The folder a relative `checkpoint` is read from (a dataset's, whose levels it holds); where
    the files lie, so not part of the labeller's name or record."""

    def __post_init__(self) -> None:
        if self.name not in TEACHERS:
            raise ValueError(f"unknown teacher {self.name!r}; known teachers: {', '.join(TEACHERS)}")
        if not (math.isfinite(self.sigma) and self.sigma > 0):
            raise ValueError(f"sigma must be a finite number > 0, got {self.sigma}")
        if self.beta is not None and not (math.isfinite(self.beta) and self.beta > 0):
            raise ValueError(f"beta must be a finite number > 0, got {self.beta}")
        if not 0.0 <= self.mistake_rate <= 1.0:
            raise ValueError(f"mistake rate must be in [0, 1], got {self.mistake_rate}")
        if not (math.isfinite(self.equal_threshold) and self.equal_threshold >= 0):
            raise ValueError(f"equal threshold must be a finite number >= 0, got {self.equal_threshold}")
        if not 0.0 <= self.tie_rtol < 1.0:
            raise ValueError(f"tie tolerance must be in [0, 1), got {self.tie_rtol}")

    def labeller_name(self) -> str:
        """A stable name: the same teacher always writes as the same labeller."""
        parts = [f"oracle:{self.name}"]
        if self.name in ("expert", "advantage"):
            parts.append(f"ckpt={self.checkpoint_name()}" if self.checkpoint else f"sigma={self.sigma:g}")
        if self.beta is not None:
            parts.append(f"beta={self.beta:g}")
        if self.mistake_rate:
            parts.append(f"mistake={self.mistake_rate:g}")
        if self.equal_threshold:
            parts.append(f"equal={self.equal_threshold:g}")
        if self.tie_rtol != 1e-6:
            parts.append(f"tie={self.tie_rtol:g}")
        return ":".join(parts)

    def checkpoint_name(self) -> Optional[str]:
        """The checkpoint as the labeller's name gives it, the same in any checkout: a relative path
        as it is (a dataset's `levels/...`), an absolute one as the sha256 of the file's content, so
        the same data labelled on another machine writes as the same labeller (its path alone
        where the file cannot be read)."""
        if not self.checkpoint or not Path(self.checkpoint).is_absolute():
            return self.checkpoint
        try:
            return "sha256:" + hashlib.sha256(Path(self.checkpoint).read_bytes()).hexdigest()[:16]
        except OSError:
            return self.checkpoint

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        del out["base"]
        return out

    def checkpoint_path(self) -> Optional[str]:
        """The checkpoint's file: a relative `checkpoint` is read from `base`."""
        if not self.checkpoint or self.base is None or Path(self.checkpoint).is_absolute():
            return self.checkpoint
        return str(Path(self.base) / self.checkpoint)


def gaussian_log_likelihood(actions: np.ndarray, expert_actions: np.ndarray, sigma: float) -> np.ndarray:
    """sum_t log N(a_t; a*(s_t), sigma^2 I) over the last two axes: (K, T, D) -> (K,)."""
    d = actions.shape[-1]
    sq = ((actions - expert_actions) ** 2).sum(axis=-1)  # (K, T)
    per_step = -0.5 * sq / sigma**2 - d * np.log(sigma) - 0.5 * d * np.log(2 * np.pi)
    return per_step.sum(axis=-1)


def summed_reward(rewards: np.ndarray) -> np.ndarray:
    """(K, T) -> (K,)."""
    return rewards.sum(axis=-1)


def exact_ties(score_1: np.ndarray, score_2: np.ndarray, rtol: float) -> np.ndarray:
    """Pairs whose scores agree up to round-off: |s2 - s1| <= rtol * max(|s1|, |s2|, 1) -> (N,) bool."""
    s1, s2 = np.asarray(score_1, dtype=np.float64), np.asarray(score_2, dtype=np.float64)
    return np.abs(s2 - s1) <= rtol * np.maximum(np.maximum(np.abs(s1), np.abs(s2)), 1.0)


def decide(score_1: np.ndarray, score_2: np.ndarray, cfg: TeacherConfig,
           rng: np.random.Generator) -> list[str]:
    """left / right / equal for each pair from the two segments' scores."""
    diff = np.asarray(score_2, dtype=np.float64) - np.asarray(score_1, dtype=np.float64)
    if cfg.beta is None:
        right = diff > 0
    else:
        p_right = 1.0 / (1.0 + np.exp(-np.clip(cfg.beta * diff, -500, 500)))
        right = rng.random(len(diff)) < p_right
    flip = rng.random(len(diff)) < cfg.mistake_rate
    right = np.where(flip, ~right, right)
    equal = (np.abs(diff) <= cfg.equal_threshold) | exact_ties(score_1, score_2, cfg.tie_rtol)
    return ["equal" if e else ("right" if r else "left") for e, r in zip(equal, right)]


def segment_scores(cfg: TeacherConfig, task: str, segments: dict[str, np.ndarray]) -> np.ndarray:
    """Scores for segments given as (K, T, ...) arrays with obs, obs_full, action, reward."""
    if cfg.name == "return":
        return summed_reward(segments["reward"])
    checkpoint = cfg.checkpoint_path()  # set exactly when cfg.checkpoint is
    if checkpoint:
        policy = SACPolicy(checkpoint)
        per_step = policy.log_prob(segments["obs"], segments["action"])  # (K, T)
        if cfg.name == "advantage":
            per_step = per_step - policy.expected_log_prob(segments["obs"])
        return per_step.sum(axis=-1)
    if task not in METAWORLD_TASKS:
        raise ValueError(f"{task} has no scripted expert: give the {cfg.name} teacher a SAC checkpoint")
    expert = ScriptedExpert(task).actions(segments["obs_full"].astype(np.float64))
    ll = gaussian_log_likelihood(segments["action"].astype(np.float64), expert, cfg.sigma)
    if cfg.name == "advantage":  # E log N(a; a*, sigma^2 I) under the expert, per step
        d, t = segments["action"].shape[-1], segments["action"].shape[-2]
        ll = ll - t * (-0.5 * d - d * np.log(cfg.sigma) - 0.5 * d * np.log(2 * np.pi))
    return ll
