"""Measured quality of the calibrated behaviour levels on every MetaWorld task.

    .venv/bin/python -m experiments.levels [--episodes 30] [--tasks door-open-v3 ...]

Rolls out each task's four shipped levels (trainer/behaviour/calibration.json) on fresh seeds and prints
success rate (at any step) and mean return per level, beside the paper's target bands.
"""

from __future__ import annotations

import argparse
import time


def main() -> None:
    from trainer.behaviour.calibrate import BANDS, in_band, levels_for
    from trainer.behaviour.rollouts import collect, episode_summary
    from trainer.sim.envs import METAWORLD_TASKS

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=30)
    ap.add_argument("--tasks", nargs="*", default=list(METAWORLD_TASKS))
    ap.add_argument("--seed", type=int, default=2024)
    ap.add_argument("--workers", type=int, default=None)
    args = ap.parse_args()
    bands = "  ".join(f"L{i} {lo:.0%}-{hi:.0%}" for i, (lo, hi) in enumerate(BANDS))
    print(f"target bands: {bands}; {args.episodes} episodes per level, horizon 250")
    print(f"{'task':<20} " + " ".join(f"{f'L{i} p / success / return':>28}" for i in range(4)))
    t0, outside = time.perf_counter(), 0
    for task in args.tasks:
        levels = levels_for(task, 250)
        r = collect(task, 250, levels, args.episodes, args.seed, workers=args.workers)
        s = episode_summary(r)
        cells = []
        for i, spec in enumerate(levels):
            m = r["level"] == i
            succ, ret = s["success"][m].mean(), s["return"][m].mean()
            flag = "" if in_band(i, succ) else "*"
            outside += bool(flag)
            cells.append(f"{spec.p_random:>5.2f} / {succ:>4.0%}{flag:1} / {ret:>6.0f}")
        print(f"{task:<20} " + " ".join(f"{c:>28}" for c in cells), flush=True)
    print(f"* outside the target band: {outside} of {4 * len(args.tasks)} levels; "
          f"{time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
