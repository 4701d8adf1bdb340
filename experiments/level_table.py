"""The data's own Table 8: every shipped behaviour level beside the paper's, from the manifests.

    python -m experiments.level_table [--page docs/results/behaviour-levels.md]

prints the table, and with `--page` writes it between the page's `<!-- table8:begin -->` and
`<!-- table8:end -->` lines. Each cell is step / success / mean return of a level as its manifest
measured it (over 200 confirmation episodes where it was confirmed); locomotion cells give the
return's share of the run's best instead of success. A level outside its band is marked `*` and
its manifest's `exceptions` say why.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from experiments.report import write_block
from trainer.behaviour.levels import MANIFEST, SHIPPED_DIR
from trainer.sim.envs import LOCOMOTION_TASKS, METAWORLD_TASKS

# The paper's Table 8 (step, return, success) for its four policies of each MetaWorld task.
PAPER_TABLE8: dict[str, list[tuple[str, int, float]]] = {
    "button-press-v3": [("40k", 509, 15.9), ("70k", 1335, 72.7), ("150k", 1320, 73.8), ("240k", 1709, 95.9)],
    "door-open-v3": [("30k", 462, 2.0), ("50k", 708, 41.0), ("70k", 1314, 83.0), ("830k", 1994, 100.0)],
    "drawer-open-v3": [("210k", 1279, 8.08), ("270k", 1535, 61.0), ("290k", 1640, 76.3), ("350k", 1786, 91.3)],
    "faucet-close-v3": [("30k", 849, 0.93), ("60k", 1346, 36.1), ("90k", 1451, 50.8), ("140k", 2124, 98.1)],
    "lever-pull-v3": [("30k", 204, 0.0), ("190k", 265, 23.3), ("300k", 382, 51.5), ("640k", 720, 80.0)],
    "peg-insert-side-v3": [("340k", 735, 3.59), ("390k", 1201, 32.5), ("410k", 1507, 85.8), ("480k", 1760, 96.7)],
    "plate-slide-v3": [("50k", 487, 9.21), ("60k", 448, 8.11), ("120k", 1543, 78.1), ("250k", 2006, 99.0)],
    "push-back-v3": [("280k", 47, 11.5), ("290k", 102, 20.1), ("410k", 573, 57.4), ("600k", 1622, 97.1)],
    "sweep-into-v3": [("50k", 142, 0.11), ("150k", 490, 52.0), ("300k", 1176, 81.0), ("910k", 1958, 97.0)],
    "window-close-v3": [("30k", 240, 4.52), ("70k", 669, 47.9), ("80k", 906, 13.8), ("120k", 1524, 98.8)],
}
# The paper's Table 2 at 500 preferences: BC's return and the best method's, the range the levels must span.
PAPER_TABLE2: dict[str, tuple[int, int]] = {"HalfCheetah-v5": (1085, 1630), "Hopper-v5": (401, 637),
                                            "Walker2d-v5": (266, 1023)}
TASKS = (*METAWORLD_TASKS, *LOCOMOTION_TASKS)


def _steps(n: int) -> str:
    return f"{n / 1000:g}k"


def level_cell(level: dict[str, Any], locomotion: bool, outside: bool) -> str:
    score = (f"{100 * level['return_share']:.0f} % of best" if locomotion
             else f"{100 * level['success_rate']:.1f} %")
    return f"{_steps(level['step'])} / {score}{'*' if outside else ''} / {level['mean_return']:.0f}"


def rows(shipped: Path = SHIPPED_DIR) -> list[str]:
    """One row per task of the paper (ours, then the paper's where it has one); a task without
    shipped levels says so."""
    out = []
    for task in TASKS:
        path = shipped / task / MANIFEST
        locomotion = task in LOCOMOTION_TASKS
        if path.is_file():
            m = json.loads(path.read_text())
            outside = {e["level"] for e in m.get("exceptions", [])}
            cells = [level_cell(lvl, locomotion, lvl["level"] in outside) for lvl in m["levels"]]
            trained = m.get("trained")
            wall = f"{trained['wall_s'] / 60:.0f} min, {_steps(trained['steps'])} steps" if trained else "not recorded"
            out.append(f"| {task} | {' | '.join(cells)} | {wall} |")
        else:
            out.append(f"| {task} | no shipped levels yet | | | | |")
        if task in PAPER_TABLE8:
            paper = [f"{s} / {succ:g} % / {ret}" for s, ret, succ in PAPER_TABLE8[task]]
            out.append(f"| paper | {' | '.join(paper)} | |")
        if task in PAPER_TABLE2:
            bc, best = PAPER_TABLE2[task]
            out.append(f"| paper (Table 2) | BC's return {bc} | | | the best method's {best} | |")
    return out


def table(shipped: Path = SHIPPED_DIR) -> str:
    head = ["| task | L0 | L1 | L2 | L3 | SAC run (wall time, steps) |", "|---|---|---|---|---|---|"]
    return "\n".join([*head, *rows(shipped)]) + "\n\nCommand: `python -m experiments.level_table`"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--page", type=Path, help="write the table into this page's table8 block")
    args = ap.parse_args(argv)
    text = table()
    if args.page:
        write_block(args.page, "table8", text)
    print(text)


if __name__ == "__main__":
    main()
