"""Per-task calibration of the four behaviour levels derived from the scripted expert.

The paper mixes four SAC checkpoints whose success rates spread from poor to expert (Table 8).
We degrade MetaWorld's scripted expert instead: with probability p each action is replaced by a
uniform random one (Gaussian noise barely hurts these experts). Success
falls with p in task-specific steps, so p is chosen per task: measure success on a grid of p,
fit a non-increasing curve to it (isotonic regression: measured success is noisy and need not be
monotone, and a running minimum would let one unlucky point pull a level onto the expert), read
off the p that hits each level's target, and keep the four p apart by at least MIN_GAP. Where the
expert itself barely reaches a level's target (door-open's expert succeeds about 72 % of the time
under the randomised hand start, against level 2's 70 %), that level aims EXPERT_MARGIN below the
expert instead, so it is not the expert again with a few random actions.

These levels are a quick stand-in (the demo's data): the paper's levels are checkpoints of one
SAC run (`--behaviour checkpoints`), whose suboptimality comes from inexperience.

The shipped table (calibration.json beside this file) is what `paws dataset create` uses; the
success each level actually reaches is measured again on the generated data and stored there.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from trainer.behaviour.policies import BehaviourSpec
from trainer.behaviour.rollouts import collect, episode_summary
from trainer.sim.envs import METAWORLD_TASKS, check_task

# Target success per level and the band it should land in (paper Table 8). The best level is the
# expert itself (target 1.0 reads off p = 0): the paper's best checkpoints are near-expert, with
# far higher returns than the others, not the most degraded policy that still succeeds.
TARGETS = (0.05, 0.40, 0.70, 1.0)
BANDS = ((0.0, 0.15), (0.30, 0.50), (0.60, 0.80), (0.90, 1.0))
P_GRID = (0.0, 0.2, 0.4, 0.5, 0.6, 0.7, 0.75, 0.8, 0.85, 0.9, 0.95, 1.0)
NOISE = 0.0
MIN_GAP = 0.05  # smallest difference in p between neighbouring levels
EXPERT_MARGIN = 0.10  # a degraded level aims at least this far below the expert's own success
CALIBRATION_FILE = Path(__file__).with_name("calibration.json")


def measure_curve(task: str, horizon: int, episodes: int, seed: int, workers: int | None = None,
                  p_grid: tuple[float, ...] = P_GRID, noise: float = NOISE,
                  progress: Callable[[int], None] | None = None) -> np.ndarray:
    """Success rate (at any step) of the degraded expert at each p of the grid."""
    specs = [BehaviourSpec("scripted", p, noise) for p in p_grid]
    r = collect(task, horizon, specs, episodes, seed, workers=workers, progress=progress)
    succ = episode_summary(r)["success"].reshape(len(p_grid), episodes)
    return succ.mean(axis=1)


def isotonic_decreasing(y: np.ndarray) -> np.ndarray:
    """The non-increasing sequence closest to y in least squares (pool adjacent violators)."""
    blocks: list[list[float]] = []  # [mean, count]
    for v in np.asarray(y, dtype=float):
        blocks.append([v, 1.0])
        while len(blocks) > 1 and blocks[-2][0] < blocks[-1][0]:
            (m2, n2), (m1, n1) = blocks.pop(), blocks.pop()
            blocks.append([(m1 * n1 + m2 * n2) / (n1 + n2), n1 + n2])
    return np.concatenate([np.full(int(n), m) for m, n in blocks])


def choose_p(p_grid: tuple[float, ...], success: np.ndarray,
             targets: tuple[float, ...] = TARGETS, min_gap: float = MIN_GAP,
             expert_margin: float = EXPERT_MARGIN) -> list[float]:
    """The p for each target success rate (ascending: worst level first) on the isotonic fit of
    the measured curve; targets below 1 at most `expert_margin` under the expert's fitted success;
    neighbouring levels at least `min_gap` apart (the best level, target 1, is p = 0)."""
    if list(targets) != sorted(targets):
        raise ValueError(f"targets must be ascending (worst level first), got {targets}")
    p = np.asarray(p_grid, dtype=float)
    curve = isotonic_decreasing(success)
    chosen = []
    for target in targets:
        if target < 1.0:
            target = min(target, curve[0] - expert_margin)
        if curve[0] <= target:  # even the expert is at or below the target
            chosen.append(float(p[0]))
        elif curve[-1] >= target:  # even pure random reaches it
            chosen.append(float(p[-1]))
        else:
            # the last grid point still at or above the target, then linear to the next one
            i = int(np.nonzero(curve >= target)[0][-1])
            frac = (curve[i] - target) / (curve[i] - curve[i + 1])
            chosen.append(float(p[i] + frac * (p[i + 1] - p[i])))
    for i in range(len(chosen) - 2, -1, -1):  # from the best level down: keep them apart
        chosen[i] = min(float(p[-1]), max(chosen[i], chosen[i + 1] + min_gap))
    for i in range(1, len(chosen) - 1):  # and from the worst up, where p = 1 capped them
        chosen[i] = min(chosen[i], chosen[i - 1] - min_gap)
    return [round(c, 3) for c in chosen]


def calibrate(task: str, horizon: int = 250, episodes: int = 48, seed: int = 12345,
              workers: int | None = None, progress: Callable[[int], None] | None = None) -> dict:
    check_task(task)
    if task not in METAWORLD_TASKS:
        raise ValueError(f"{task} has no scripted expert; use SAC checkpoints as behaviour levels")
    success = measure_curve(task, horizon, episodes, seed, workers, progress=progress)
    return {
        "task": task, "horizon": horizon, "episodes_per_p": episodes, "noise": NOISE,
        "p_grid": list(P_GRID), "success": [round(float(s), 4) for s in success],
        "p_random": choose_p(P_GRID, success),
    }


def load_table(path: Path = CALIBRATION_FILE) -> dict[str, dict]:
    return json.loads(path.read_text()) if path.is_file() else {}


def levels_for(task: str, horizon: int) -> list[BehaviourSpec] | None:
    """The shipped calibration for a task at this horizon, or None if there is none."""
    entry = load_table().get(task)
    if entry is None or entry["horizon"] != horizon:
        return None
    return [BehaviourSpec("scripted", p, entry["noise"]) for p in entry["p_random"]]


def in_band(level: int, success: float) -> bool:
    lo, hi = BANDS[level]
    return lo <= success <= hi
