"""The paper's Fig. 3a: how segment length bears on state against segment weighting, with the same
number of states at every length.

    PAWS_DATA_DIR=paws-fig3a python -m experiments.fig3a --out experiments/fig3a          # make fig3a
    PAWS_DATA_DIR=paws-fig3a python -m experiments.fig3a --out experiments/fig3a --report-only \
        --page docs/results/ten-tasks.md

For each segment length L of `--lengths` (64, 32, 16, 8), one reproduction of its own
(`experiments.repro`, resumable as that is, in `--out`/L<L>):
- a dataset of `--states` / L segments of L steps (the paper: 1000 segments of 64), from the same
  episodes at every length (`--episodes-per-level` a level of the task's levels, seed 0);
- `--pairs` x 64 / L oracle preferences (the paper: 10 000 at 64, 20 000 at 32), drawn uniformly:
  there are more pairs than half the segments, so sparse pairing cannot give them;
- PAWS (segment weights) and PAWS-state (step weights) at the package's defaults, `--seeds`, with a
  policy batch of 16 x 64 / L segments, so that each policy step sees 1024 states at every length.
The report: success per length and algorithm, PAWS minus PAWS-state paired by seed, and a plot.
The paper reports that PAWS-state falls as segments grow longer and PAWS holds.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any, Optional

from experiments.report import mean_2se, signed, write_block
from trainer.learn.config import merge

LENGTHS = (64, 32, 16, 8)
SUCCESS = "eval/success_rate/max_smoothed"
ALGOS = ("paws", "paws-state")


def length_args(args: argparse.Namespace, length: int) -> list[str]:
    """`experiments.repro`'s arguments for one segment length."""
    if args.states % length or (args.pairs * 64) % length:
        raise ValueError(f"--lengths {length}: --states {args.states} and --pairs {args.pairs} x 64 must divide by it")
    option = merge({"policy": {"batch_segments": 16 * 64 // length}}, json.loads(args.option))
    return ["--package-defaults", "--tasks", args.task, "--algos", *ALGOS, "--seeds", *map(str, args.seeds),
            "--teachers", "--few-label-algos", "--ablation-task", "", "--behaviour", args.behaviour,
            "--episodes-per-level", str(args.episodes_per_level), "--segments", str(args.states // length),
            "--segment-len", str(length), "--pairs", str(args.pairs * 64 // length), "--scheme", "uniform",
            "--option", json.dumps(option), "--workers", str(args.workers), "--out", str(args.out / f"L{length}")]


def rows_of(out: Path, lengths: list[int]) -> dict[int, list[dict[str, Any]]]:
    """Each length's finished rows (none where it has not started)."""
    found = {}
    for length in lengths:
        f = out / f"L{length}" / "results.json"
        found[length] = [r for r in json.loads(f.read_text()) if r["status"] == "succeeded"] if f.is_file() else []
    return found


def table(by_length: dict[int, list[dict[str, Any]]], task: str, states: int) -> str:
    """Success (%) per length and algorithm, mean ± 2 SE over seeds, and PAWS's lead paired by seed."""
    lines = [f"{task}, {states} states at every length; success (max of the 8-point moving average, %), mean ± 2 SE "
             "over seeds; PAWS minus PAWS-state paired by seed:", "",
             "| segment length | segments | preferences | PAWS (segments) | PAWS-state (steps) | PAWS minus PAWS-state |",
             "|---:|---:|---:|---|---|---|"]
    for length, rows in sorted(by_length.items(), reverse=True):
        by = {(r["algo"], r["seed"]): r["summary"][SUCCESS] for r in rows}
        cells = []
        for algo in ALGOS:
            m, se, n = mean_2se([v for (a, _), v in by.items() if a == algo])
            cells.append("-" if n == 0 else f"{100 * m:.0f}" + ("" if math.isnan(se) else f" ± {100 * se:.0f}") + f" ({n})")
        diffs = [100 * (v - by[("paws-state", s)]) for (a, s), v in by.items() if a == "paws" and ("paws-state", s) in by]
        m, se, n = mean_2se(diffs)
        lead = "-" if n == 0 else signed(m) + ("" if math.isnan(se) else f" ± {se:.1f}") + f" ({n})"
        pairs = rows[0]["pairs"] if rows else "-"
        lines.append(f"| {length} | {states // length} | {pairs} | {cells[0]} | {cells[1]} | {lead} |")
    return "\n".join(lines)


def plot(by_length: dict[int, list[dict[str, Any]]], path: Path, task: str) -> bool:
    """Success against segment length, one line an algorithm; False where nothing has finished."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not any(by_length.values()):
        return False
    fig, ax = plt.subplots(figsize=(4.5, 3.4))
    for algo, name in zip(ALGOS, ("PAWS (segments)", "PAWS-state (steps)")):
        pts = [(length, *mean_2se([r["summary"][SUCCESS] for r in rows if r["algo"] == algo])[:2])
               for length, rows in sorted(by_length.items()) if any(r["algo"] == algo for r in rows)]
        if pts:
            ax.errorbar([p[0] for p in pts], [100 * p[1] for p in pts], marker="o", capsize=3, label=name,
                        yerr=[0 if math.isnan(p[2]) else 100 * p[2] for p in pts])
    ax.set_xscale("log", base=2)
    ax.set_xticks(sorted(by_length), [str(x) for x in sorted(by_length)])
    ax.set_xlabel("segment length")
    ax.set_ylabel("success % (± 2 SE)")
    ax.set_ylim(0, 100)
    ax.set_title(f"Fig. 3a, {task}", fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def main(argv: Optional[list[str]] = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m experiments.fig3a", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--task", default="door-open-v3")
    ap.add_argument("--lengths", nargs="+", type=int, default=list(LENGTHS))
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--states", type=int, default=64000, help="states of D at every length (the paper: 1000 x 64)")
    ap.add_argument("--pairs", type=int, default=10000, help="preferences at length 64 (x 64 / L at length L)")
    ap.add_argument("--episodes-per-level", type=int, default=250)
    ap.add_argument("--behaviour", default="checkpoints", choices=["checkpoints", "scripted"])
    ap.add_argument("--option", default="{}", help="JSON config overrides for every run")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--out", type=Path, default=Path("experiments/fig3a"))
    ap.add_argument("--report-only", action="store_true")
    ap.add_argument("--page", type=Path, help="with --report-only: a page whose fig3a block is rewritten")
    args = ap.parse_args(argv)
    for length in args.lengths:
        if not 1 <= length <= 64:
            ap.error(f"--lengths {length}: a segment length in 1-64")
        try:
            length_args(args, length)
        except ValueError as e:
            ap.error(str(e))
    if args.page and not args.page.is_file():
        ap.error(f"--page {args.page}: no such page")
    if not args.report_only:
        for length in args.lengths:  # the longest first: the paper's own setting
            cmd = [sys.executable, "-m", "experiments.repro", *length_args(args, length)]
            print(f"segment length {length}: {' '.join(cmd[1:])}", flush=True)
            if (code := subprocess.call(cmd)) != 0:
                sys.exit(f"error: segment length {length}: experiments.repro exited with {code}")
    by_length = rows_of(args.out, args.lengths)
    text = table(by_length, args.task, args.states)
    args.out.mkdir(parents=True, exist_ok=True)
    if plot(by_length, args.out / "fig3a.png", args.task) and not args.out.is_absolute():  # docs/hooks.py's pictures
        text += f"\n\n![Fig. 3a from these runs](../{args.out.as_posix()}/fig3a.png){{ width=\"420\" }}"
    if args.page:
        write_block(args.page, "fig3a", text)
    print(text)


if __name__ == "__main__":
    main()
