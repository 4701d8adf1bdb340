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
from experiments.repro.paper import PAPER_TABLE8
from trainer.behaviour.levels import MANIFEST, SHIPPED_DIR
from trainer.sim.envs import LOCOMOTION_TASKS, METAWORLD_TASKS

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
