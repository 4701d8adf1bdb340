"""Per-task calibration of the four behaviour levels derived from the scripted expert.

The paper mixes four SAC checkpoints whose success rates spread from poor to expert (Table 8).
We degrade MetaWorld's scripted expert instead: with probability p each action is replaced by a
uniform random one (Gaussian noise barely hurts these experts, DESIGN.md section 5). Success
falls with p in task-specific steps, so p is chosen per task: measure success on a grid of p,
make the curve non-increasing, and read off the p that hits each level's target.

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
CALIBRATION_FILE = Path(__file__).with_name("calibration.json")


def measure_curve(task: str, horizon: int, episodes: int, seed: int, workers: int | None = None,
                  p_grid: tuple[float, ...] = P_GRID, noise: float = NOISE,
                  progress: Callable[[int], None] | None = None) -> np.ndarray:
    """Success rate (at any step) of the degraded expert at each p of the grid."""
    specs = [BehaviourSpec("scripted", p, noise) for p in p_grid]
    r = collect(task, horizon, specs, episodes, seed, workers=workers, progress=progress)
    succ = episode_summary(r)["success"].reshape(len(p_grid), episodes)
    return succ.mean(axis=1)


def choose_p(p_grid: tuple[float, ...], success: np.ndarray,
             targets: tuple[float, ...] = TARGETS) -> list[float]:
    """The p for each target success rate, on the non-increasing envelope of the measured curve."""
    p = np.asarray(p_grid, dtype=float)
    curve = np.minimum.accumulate(np.asarray(success, dtype=float))  # success never rises with p
    chosen = []
    for target in targets:
        if curve[0] <= target:  # even the expert is at or below the target
            chosen.append(float(p[0]))
        elif curve[-1] >= target:  # even pure random reaches it
            chosen.append(float(p[-1]))
        else:
            # np.interp needs increasing x: interpolate p as a function of reversed success.
            chosen.append(float(np.interp(target, curve[::-1], p[::-1])))
    return [round(c, 3) for c in chosen]


def calibrate(task: str, horizon: int = 250, episodes: int = 24, seed: int = 12345,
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
