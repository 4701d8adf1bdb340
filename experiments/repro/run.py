"""The reproduction, in one command that survives being cut off and resumes.

    PAWS_DATA_DIR=paws-repro python -m experiments.repro --out experiments/repro

What it runs (the defaults; Table 1, Table 3 and Fig. 3 of the paper at CPU size):
- main: every task x {paws, paws-state, bc, cpl, piql} x 5 seeds at 500 preferences;
- another oracle: the first seed's pairs answered by the `advantage` oracle too, for every
  algorithm that reads labels (`--teachers`, `--teacher-seeds`);
- few labels: {paws, bc} at 50 preferences (BC reads no labels: its row at 50 is its run at 500,
  the same run to the bit, so it is not trained twice);
- early stopping: paws with Eq. 3 on the training preferences (`stop_on=train`, up to 5000
  advantage-model steps) beside the held-out rule (the runs named `default`, PAWS's default when the
  matrix was planned), after each seed's main runs;
- n_eff ablation: paws with target n_eff 0.02, 0.05, 0.1, 0.3, 0.5 on `--ablation-task`, under the
  stopping rule that the pre-registered rule picks (it waits for it); if that is Eq. 3 on the
  training preferences, paws-state runs under it too at the main size.
One dataset per task (`--behaviour checkpoints`: the shipped SAC checkpoints, the paper's kind of
data), oracle labels from the best level's log-probability, one sparse batch per seed and size.

What it reports, by the tasks' domain: MetaWorld tasks their success (Table 1, the means over the
tasks and PAWS's paired leads against the issue's goals); locomotion tasks (HalfCheetah-v5,
Hopper-v5, Walker2d-v5) their return (Table 2: each task on its own, PAWS-MLP's lead over each
other algorithm paired by seed, and whether it is ahead of every other on each task). Per
algorithm overrides (`--algo-option paws='{"target_neff": 0.3}'`, the paper's on locomotion) go
over `--option` and are recorded in the plan.

Resuming: `plan.json` in `--out` records the dataset, batch and run id of every run as soon as
they exist, and `results.json` gets a row after every finished run. Started again with the same
arguments, the script skips finished runs, continues unfinished ones from their last checkpoint
(the store's run resumes) and starts the rest. `results.md` and the plots are rewritten after
every run, so a cut-off reproduction still has its table.

Views: a command's tasks and algorithms are one view of its `--out`. Another command on the same
`--out` with other tasks or algorithms (`--view NAME`) shares its plan, data and finished runs (a
run whose key is finished already is found, not run again) and writes its own table
(results-NAME.md) and page blocks (NAME-results, NAME-returns). One start at a time holds `--out`
(its `.lock`): two would each rewrite results.json from their own rows.

Where the runs go: a pool of `--workers` local processes by default; with `--ray`, one Ray task a
run on a local Ray (`--workers` CPUs) or the cluster at `--address` (`trainer.service.sweep`, which
`paws sweep` uses too; nodes must mount the data folder at the same path).
"""

from __future__ import annotations

import argparse
import fcntl
import json
import math
import os
import re
import statistics
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from experiments.report import data_digest, mean_2se, run_command, write_block

# The sweep's shared pieces: run keys, the plan, making datasets, batches and runs, and running them
# (process pool or Ray).
from trainer.service.sweep import (
    Plan,
    RunKey,
    Settings,
    key_row,
    prepare,
    run_in_processes,
    run_on_ray,
)
from trainer.sim.envs import LOCOMOTION_TASKS

MAIN_ALGOS = ("paws", "paws-state", "bc", "cpl", "piql")
NEFF_GRID = (0.02, 0.05, 0.1, 0.3, 0.5)
DEFAULT_VIEW = "repro"
"""The view whose table is results.md, whose page blocks are repro-results / repro-returns and which draws the plots."""
VIEW_NAME = re.compile(r"[a-z0-9]+(-[a-z0-9]+)*")
# Algorithms that read no labels: trained on every segment of D, their run on the few pairs' batch
# is their run on the main batch (tests/trainer/algos/test_baselines.py), so it is reported from it.
LABEL_FREE = ("bc",)
# Eq. 3 on the training preferences with a cap it does not hit: on drawer-open's seed-0 pairs the
# 3x256 MLP reaches alpha = 0.995 at step 1200 (a cap of 500, the default then, stops it at 0.93).
STOP_ON_TRAIN = {"stop_on": "train", "adv_max_steps": 5000}
# The held-out rule as the reproduction runs it, named in every other run of the PAWS family (PAWS
# and PAWS-state), so that its runs do not depend on which rule PAWS's defaults hold.
HELD_OUT = {"stop_on": "heldout", "adv_max_steps": 500}
PAWS_FAMILY = ("paws", "paws-state")
STOP_RULE_TEXT = ("PAWS's early stopping: Eq. 3 on the training preferences (`stop=train`) against the "
                  "held-out rule (the runs named `default`: PAWS's default when the matrix was planned, until the "
                  "pre-registered rule below picked Eq. 3), paired by task and seed; success %, the means over the pairs:")
# The paper's Table 1 (success %, mean over 10 seeds), every task and method at 50 and 500 preferences:
# (50, 500) of each of PAPER_METHODS in turn (PAWS-MLP is `paws`, PAWS (Trans.) `paws-transformer`).
PAPER_METHODS = ("bc", "piql", "cpl", "cpl-kl", "pt", "dppo", "paws-transformer", "paws")
PAPER_ROWS = {
    "button-press-v3": (69, 67, 72, 77, 70, 87, 67, 86, 71, 77, 15, 15, 80, 84, 82, 82),
    "door-open-v3": (48, 52, 52, 83, 36, 71, 44, 77, 62, 87, 15, 15, 70, 96, 65, 98),
    "drawer-open-v3": (54, 60, 58, 71, 53, 79, 56, 78, 45, 71,  9, 13, 44, 74, 40, 75),
    "faucet-close-v3": (51, 66, 59, 80, 53, 64, 48, 63, 59, 85, 22, 32, 67, 87, 68, 87),
    "lever-pull-v3": (36, 44, 31, 38, 28, 46, 29, 47, 34, 47,  6,  4, 28, 58, 30, 55),
    "peg-insert-side-v3": (33, 48, 31, 78, 32, 68, 27, 67, 33, 80,  1,  1, 24, 81, 23, 82),
    "plate-slide-v3": (47, 50, 50, 74, 42, 65, 42, 65, 55, 78, 17, 10, 48, 74, 49, 78),
    "push-back-v3": (25, 37, 23, 43, 25, 45, 18, 43, 25, 48,  4,  3, 26, 56, 24, 53),
    "sweep-into-v3": (30, 58, 35, 66, 26, 66, 31, 64, 31, 66,  9,  9, 35, 74, 36, 74),
    "window-close-v3": (69, 91, 78, 97, 64, 85, 59, 83, 86, 96, 29, 35, 94, 98, 91, 99),
}
PAPER = {task: {algo: (row[2 * i], row[2 * i + 1]) for i, algo in enumerate(PAPER_METHODS)}
         for task, row in PAPER_ROWS.items()}


# The paper's Table 5 (mean episode return, MetaWorld): (50, 500) of each of PAPER_RETURN_METHODS in turn.
PAPER_RETURN_METHODS = ("piql", "cpl", "cpl-kl", "paws-transformer", "paws")
PAPER_RETURN_ROWS = {
    "button-press-v3": (1423, 1593, 1443, 1598, 1416, 1581, 1356, 1568, 1583, 1722),
    "door-open-v3": (870, 1593, 970, 1598, 762, 1581, 822, 1568, 1294, 1819),
    "drawer-open-v3": (1508, 1562, 1463, 1626, 1472, 1646, 1481, 1617, 1104, 1634),
    "faucet-close-v3": (1516, 1692, 1599, 1900, 1516, 1662, 1449, 1661, 1696, 1997),
    "lever-pull-v3": (366, 426, 343, 406, 347, 450, 338, 467, 350, 462),
    "peg-insert-side-v3": (882, 1281, 670, 1511, 836, 1426, 814, 1463, 505, 1545),
    "plate-slide-v3": (1049, 1156, 1095, 1582, 950, 1395, 955, 1344, 1070, 1548),
    "push-back-v3": (312, 484, 270, 607, 261, 629, 203, 584, 363, 872),
    "sweep-into-v3": (410, 1001, 475, 1117, 325, 1142, 439, 1128, 463, 1326),
    "window-close-v3": (1095, 1371, 1198, 1530, 1015, 1371, 982, 1358, 1373, 1572),
}
PAPER_RETURNS = {task: {algo: (row[2 * i], row[2 * i + 1]) for i, algo in enumerate(PAPER_RETURN_METHODS)}
                 for task, row in PAPER_RETURN_ROWS.items()}

# The paper's Table 2 (average episode return, locomotion): (50, 500) of each of PAPER_METHODS in turn.
PAPER_TABLE2_ROWS = {
    "HalfCheetah-v5": (1019, 1085, 1029, 1031, 998, 950, 998, 948, 945, 968, -90, -97, 1063, 1483, 810, 1630),
    "Hopper-v5": (456, 401, 397, 571, 391, 398, 451, 405, 500, 552, 40, 74, 484, 563, 512, 637),
    "Walker2d-v5": (167, 266, 116, 947, 119, 446, 123, 476, 150, 726, 35, 32, 208, 997, 235, 1023),
}
PAPER_TABLE2 = {task: {algo: (row[2 * i], row[2 * i + 1]) for i, algo in enumerate(PAPER_METHODS)}
                for task, row in PAPER_TABLE2_ROWS.items()}

# What a task's tables report: MetaWorld's success, locomotion's return (it has no success).
SUCCESS = "eval/success_rate/max_smoothed"
RETURN = "eval/return/max_smoothed"
LOCOMOTION = frozenset(LOCOMOTION_TASKS)


def metric_of(task: str) -> str:
    """The summary key a task's tables report: return on locomotion, success on MetaWorld."""
    return RETURN if task in LOCOMOTION else SUCCESS


def by_domain(args: argparse.Namespace) -> tuple[argparse.Namespace | None, argparse.Namespace | None]:
    """`args` for the MetaWorld tasks and for the locomotion tasks (None where it has none): each
    domain's tables are over its own tasks. Without locomotion tasks the first is `args` itself."""
    loco = [t for t in args.tasks if t in LOCOMOTION]
    if not loco:
        return args, None
    mw = [t for t in args.tasks if t not in LOCOMOTION]
    return (argparse.Namespace(**{**vars(args), "tasks": mw}) if mw else None,
            argparse.Namespace(**{**vars(args), "tasks": loco}))


def of_tasks(rows: list[dict], tasks: list[str]) -> list[dict]:
    return [r for r in rows if r["task"] in tasks]


def parse_algo_options(values: list[str], known: Sequence[str]) -> dict[str, dict]:
    """`--algo-option ALGO=JSON` values as `Settings.algo_options`: each JSON object is that
    algorithm's config overrides (over `--option`), checked against its options
    (`storage.runspec.check_options`); one algorithm named twice merges the two, the later winning."""
    from storage.runspec import check_options
    from trainer.learn.config import merge

    out: dict[str, dict] = {}
    for value in values:
        algo, sep, text = value.partition("=")
        algo = algo.strip()
        if not sep or not algo:
            raise ValueError(f"--algo-option {value!r}: give ALGO=JSON, e.g. paws='{{\"target_neff\": 0.3}}'")
        if algo not in known:
            raise ValueError(f"--algo-option {value!r}: unknown algorithm {algo!r}; known: {', '.join(known)}")
        try:
            opts = json.loads(text)
        except json.JSONDecodeError as e:
            raise ValueError(f"--algo-option {value!r}: not JSON ({e})") from None
        if not isinstance(opts, dict):
            raise ValueError(f"--algo-option {value!r}: the options must be a JSON object")
        merged = merge(out.get(algo, {}), opts)
        try:
            check_options(algo, merged)
        except ValueError as e:
            raise ValueError(f"--algo-option {value!r}: {e}") from None
        out[algo] = merged
    return out


def matrix(args: argparse.Namespace, rows: list[dict] = ()) -> list[RunKey]:
    """Every run, in the order they start: the main comparison seed by seed across tasks first, so
    a reproduction cut off early still has whole seeds of it; then the variants. The n_eff
    ablation runs PAWS as it stands: with the stopping rule that the pre-registered rule picks from
    `rows` (the held-out rule's names and options while it is undecided; those runs wait). If it
    picks Eq. 3 on the training preferences, PAWS-state runs under it too (the same advantage
    model, weighted per step), before the ablation."""
    keys: list[RunKey] = []
    for seed in args.seeds:
        for task in args.tasks:
            keys += [RunKey(task, algo, args.pairs, seed, "default", base_options(algo, args)) for algo in args.algos]
        if "paws" in args.algos and args.stop_on_train:  # Eq. 3 as written: to alpha on D_pref
            keys += [RunKey(task, "paws", args.pairs, seed, "stop=train", STOP_ON_TRAIN)
                     for task in args.tasks]
        for teacher in args.teachers if seed in args.teacher_seeds else ():  # the same pairs answered
            for task in args.tasks:  # by another oracle, a diagnosis (BC reads no labels)
                keys += [RunKey(task, algo, args.pairs, seed, f"oracle={teacher}", base_options(algo, args))
                         for algo in args.algos if algo != "bc"]
    for seed in args.seeds:
        for task in args.tasks:
            keys += [RunKey(task, algo, args.few_pairs, seed, "default", base_options(algo, args))
                     for algo in args.few_label_algos
                     if not label_free_twin(algo, args)]
        if "paws" in args.few_label_algos and args.stop_on_train:  # where the held-out split is 5 pairs
            keys += [RunKey(task, "paws", args.few_pairs, seed, "stop=train", STOP_ON_TRAIN)
                     for task in args.tasks]
    rule = paws_rule(rows, args) or "default"
    if rule == "stop=train" and "paws-state" in args.algos:  # the state-level ablation under PAWS's rule
        keys += [RunKey(task, "paws-state", args.pairs, seed, rule, STOP_ON_TRAIN)
                 for seed in args.seeds for task in args.tasks]
    if args.ablation_task:
        pairs = ablation_pairs(args)
        for seed in args.seeds:
            for neff in args.neff:
                if neff != 0.1 or not main_run_at(args, args.ablation_task, pairs):  # 0.1 is the main run
                    keys.append(RunKey(args.ablation_task, "paws", pairs, seed, neff_variant(neff, rule),
                                       {"target_neff": neff,
                                        **(STOP_ON_TRAIN if rule == "stop=train" else base_options("paws", args))}))
    return keys


def ablation_pairs(args: argparse.Namespace) -> int:
    """The preferences of the n_eff ablation's runs: --ablation-pairs, else --pairs."""
    return getattr(args, "ablation_pairs", None) or args.pairs


def main_run_at(args: argparse.Namespace, task: str, pairs: int) -> bool:
    """Whether the matrix runs PAWS at its defaults on `task` with `pairs` preferences (n_eff 0.1's point)."""
    return task in args.tasks and (pairs == args.pairs and "paws" in args.algos
                                   or pairs == args.few_pairs and "paws" in args.few_label_algos)


def held_out(algo: str) -> dict:
    """A run's options for the held-out stopping rule: named for the PAWS family, nothing otherwise."""
    return dict(HELD_OUT) if algo in PAWS_FAMILY else {}


def base_options(algo: str, args: argparse.Namespace) -> dict:
    """The options of `algo`'s default runs: with `--package-defaults` none (every algorithm as the
    package has it, PAWS stopped by Eq. 3 on every preference); else the held-out rule named for the
    PAWS family (`held_out`), so the first reproduction's runs do not depend on PAWS's defaults."""
    return {} if getattr(args, "package_defaults", False) else held_out(algo)


def neff_variant(neff: float, rule: str) -> str:
    """The n_eff ablation's variant name under the stopping rule `rule` ("default": the held-out rule)."""
    return ("" if rule == "default" else f"{rule},") + f"neff={neff:g}"


def waiting(keys: list[RunKey], rows: list[dict], args: argparse.Namespace) -> set[str]:
    """The ids of the runs that wait for the pre-registered stopping rule: the n_eff ablation's,
    while the rule is undecided."""
    return set() if paws_rule(rows, args) is not None else {k.id for k in keys if "neff=" in k.variant}


def label_free_twin(algo: str, args: argparse.Namespace) -> bool:
    """Whether `algo`'s few-label rows are its main runs (it reads no labels and runs there too)."""
    return algo in LABEL_FREE and algo in args.algos and args.few_pairs != args.pairs


def drop_label_free_twins(args: argparse.Namespace, plan: Plan) -> None:
    """Cancel the store's unfinished runs of few-label keys of label-free algorithms that an earlier
    start planned (before they were reported from the main runs), so no worker trains them."""
    from storage import db
    from storage import runs as runstore

    ids = [(algo, plan.data["runs"][k.id]) for seed in args.seeds for task in args.tasks
           for algo in args.few_label_algos if label_free_twin(algo, args)
           if (k := RunKey(task, algo, args.few_pairs, seed)).id in plan.data["runs"]]
    with db.session() as s:
        have = {r.id: r.status for r in runstore.list_runs(s, limit=10**9)}
        for algo, run_id in ids:
            if have.get(run_id) not in (None, *runstore.FINAL):
                runstore.finish_run(s, run_id, "cancelled", error=f"{algo} reads no labels: its row at "
                                    f"{args.few_pairs} preferences is its run at {args.pairs}")
                print(f"run {run_id}: cancelled, reported from the main run (reads no labels)", flush=True)


def with_label_free_twins(rows: list[dict], args: argparse.Namespace) -> list[dict]:
    """The rows, and for each main run of a label-free algorithm its row at the few pairs (the same
    run, `twin_of` naming it)."""
    twins = [{**r, "pairs": args.few_pairs, "twin_of": r["key"]} for r in rows
             if r["algo"] in args.few_label_algos and label_free_twin(r["algo"], args)
             and r["pairs"] == args.pairs and r["variant"] == "default"]
    return [*rows, *twins]


# --- results ------------------------------------------------------------------------------------

def groups(rows: list[dict], metric: str = "eval/success_rate/max_smoothed") -> dict[tuple, list[float]]:
    out: dict[tuple, list[float]] = {}
    for r in rows:
        if r["status"] == "succeeded":
            out.setdefault((r["task"], r["algo"], r["pairs"], r["variant"]), []).append(
                (r.get("summary") or {}).get(metric))
    return out


def pct(m: float, se: float) -> str:
    if math.isnan(m):
        return "-"
    return f"{100 * m:.0f}" + ("" if math.isnan(se) else f" ± {100 * se:.0f}")


def data_table(plan: Plan, rows: list[dict]) -> list[str]:
    """The datasets' own Table 8 (each level's measured success and return), and which data each
    task's runs were trained on: a data folder made again on another machine can differ."""
    from storage import db
    from storage.datasets import get_dataset, load_metadata

    out = ["| task | level | behaviour | success (%) | mean return |", "| --- | --- | --- | ---: | ---: |"]
    used = []
    for task, ds_id in sorted(plan.data["datasets"].items()):
        with db.session() as s:
            meta = load_metadata(get_dataset(s, ds_id))
        for i, lvl in enumerate(meta["levels"]):
            b = lvl["behaviour"]
            src = lvl.get("checkpoint_source") or b.get("checkpoint") or ""  # a dataset holds a copy
            what = f"SAC {Path(src).stem}" if b["kind"] == "sac" else f"scripted p={b['p_random']:g}"
            out.append(f"| {task} | L{i} | {what} | {100 * lvl['success_rate']:.0f} | {lvl['mean_return']:.0f} |")
        now = data_digest(ds_id)
        counts: dict[str, int] = {}
        for r in rows:
            if r["task"] == task:
                d = r.get("data_digest")
                counts[d or "not recorded"] = counts.get(d or "not recorded", 0) + 1
        used.append(f"- {task}: the dataset now has content digest `{now[:12]}`; runs by the digest of their "
                    "data: " + ", ".join(f"`{d[:12]}`{' (this one)' if d == now else ''}: {n}"
                                         for d, n in sorted(counts.items())))
    return [*out, "", "Data of the runs (the dataset's arrays' sha256, `storage.datasets.content_digest`; "
            "'not recorded': runs finished before the digest was kept, on an earlier machine's data folder):",
            "", *used]


def missing_datasets(plan: Plan) -> list[str]:
    """The plan's datasets (`task (id)`) that the current store does not hold: the report reads
    each one's levels and content digest (`data_table`)."""
    from storage import db
    from storage.datasets import list_datasets

    with db.session() as s:
        have = {d.id for d in list_datasets(s)}
    return [f"{task} ({ds_id})" for task, ds_id in sorted(plan.data["datasets"].items()) if ds_id not in have]


# the goals at the main size: PAWS-MLP's lead over each, averaged over the tasks
GOALS = (("bc", 20.0), ("paws-state", 10.0), ("cpl", 0.0))
"""PAWS-MLP's lead the issue asks for over these; over every other algorithm of a table it is 0."""


def goals_for(algos: Sequence[str]) -> list[tuple[str, float]]:
    """The goals of a table of `algos`: GOALS' own where the table has them, then +0 over every
    other algorithm but PAWS-MLP (PAWS at least as good as each)."""
    named = dict(GOALS)
    return [(a, g) for a, g in GOALS if a in algos] + [(a, 0.0) for a in algos if a != "paws" and a not in named]


def paired_runs(rows: list[dict], pairs: int, metric: str = SUCCESS) -> dict[tuple, tuple[float, str | None]]:
    """(task, algo, variant, seed) -> (`metric`, data digest) of the succeeded runs at `pairs`."""
    return {(r["task"], r["algo"], r["variant"], r["seed"]):
            ((r.get("summary") or {}).get(metric), r.get("data_digest"))
            for r in rows if r["status"] == "succeeded" and r["pairs"] == pairs}


def left_out_line(left_out: list[str]) -> list[str]:
    return ["", "Left out of the pairing, their two runs trained on different data (a data folder made again "
            "on another machine): " + ", ".join(left_out) + "."] if left_out else []


def goal_lines(rows: list[dict], tasks: list[str], pairs: int, stand: dict[str, str] | None = None,
               name: str | None = None, algos: Sequence[str] = MAIN_ALGOS) -> list[str]:
    """PAWS's lead over each goal's algorithm, paired by seed: for every seed with the runs that
    `stand` names (else the default ones) of PAWS and the other on all `tasks`, each pair trained on
    one dataset, the mean over the tasks of PAWS minus the other; then mean ± 2 SE over those seeds.
    Pairing removes what a seed's data and labels do to both."""
    by = paired_runs(rows, pairs)
    paws_variant = variant_of("paws", stand)
    name = name or ("PAWS-MLP" if paws_variant == "default" else f"PAWS-MLP {paws_variant}")
    out = [f"| {name} minus | goal | lead (points, mean ± 2 SE over seeds) | seeds | met |",
           "| --- | ---: | ---: | ---: | --- |"]
    left_out = []
    for other, goal in goals_for(algos):
        leads = []
        for s in sorted({k[3] for k in by}):
            runs = [(by.get((t, "paws", paws_variant, s)), by.get((t, other, variant_of(other, stand), s)))
                    for t in tasks]
            if any(a is None or b is None or a[0] is None or b[0] is None for a, b in runs):
                continue
            if any(a[1] != b[1] for a, b in runs):
                left_out.append(f"{other} seed {s}")
                continue
            leads.append(100 * sum(a[0] - b[0] for a, b in runs) / len(tasks))
        m, se, n = mean_2se(leads)
        if n == 0:
            out.append(f"| {other} | +{goal:g} | - | 0 | - |")
            continue
        met, spread = "yes" if m >= goal else "no", ""
        if not math.isnan(se):
            side = "above" if m - se >= goal else "below" if m + se < goal else "spans"
            met, spread = f"{met} (interval {side} the goal)", f" ± {se:.1f}"
        out.append(f"| {other} | +{goal:g} | {m:+.1f}{spread} | {n} | {met} |")
    return out + left_out_line(left_out)


def variant_pairs(rows: list[dict], tasks: list[str], algo: str, variant: str, size: int
                  ) -> tuple[list[tuple[str, int, float, float]], list[str]]:
    """`algo`'s `variant` runs at `size` beside its default run of the same task and seed:
    (task, seed, variant %, default %) for the pairs trained on one dataset, and the names of those
    left out because their two runs trained on different data."""
    by = paired_runs(rows, size)
    both, left_out = [], []
    for (t, a, v, s), (x, digest) in sorted(by.items()):
        base = by.get((t, a, "default", s))
        if a != algo or v != variant or t not in tasks or x is None or base is None or base[0] is None:
            continue
        if base[1] != digest:
            left_out.append(f"{t} seed {s} at {size}")
            continue
        both.append((t, s, 100 * x, 100 * base[0]))
    return both, left_out


def variant_lines(rows: list[dict], tasks: list[str], algo: str, variant: str, sizes: list[int]) -> list[str]:
    """`algo`'s `variant` against its default runs, paired by task and seed (the same data and
    labels): per size, each task's and all tasks' pairs, mean ± 2 SE of the difference over the
    pairs and on how many the variant is ahead."""
    out = [f"| preferences | task | {variant} | default | {variant} minus default (points) | pairs ahead |",
           "| ---: | --- | ---: | ---: | ---: | ---: |"]
    left_out = []
    for size in sizes:
        both, dropped = variant_pairs(rows, tasks, algo, variant, size)
        left_out += dropped
        for name, sel in [*((t, [x for x in both if x[0] == t]) for t in tasks), ("all tasks", both)]:
            if not sel or (name == "all tasks" and len({x[0] for x in sel}) < 2):
                continue
            m, se, n = mean_2se([x - b for *_, x, b in sel])
            ahead = sum(x > b for *_, x, b in sel)
            out.append(f"| {size} | {name} | {sum(x for *_, x, _ in sel) / n:.1f} | {sum(b for *_, b in sel) / n:.1f} "
                       f"| {m:+.1f}" + ("" if math.isnan(se) else f" ± {se:.1f}") + f" | {ahead} of {n} |")
    return out + left_out_line(left_out)


def neff_runs(rows: list[dict], task: str, pairs: int, rule: str) -> dict[float, dict[int, tuple[float, str | None]]]:
    """The n_eff ablation's runs of PAWS on `task` under the stopping rule `rule`, by target n_eff
    and seed: (success, data digest). 0.1, PAWS's default, is its main run where that is on `task`."""
    prefix = neff_variant(0, rule).removesuffix("0")
    out: dict[float, dict[int, tuple[float, str | None]]] = {}
    for (t, a, v, s), (x, digest) in paired_runs(rows, pairs).items():
        if t == task and a == "paws" and x is not None and (v == rule or v.startswith(prefix)):
            out.setdefault(0.1 if v == rule else float(v.removeprefix(prefix)), {})[s] = (x, digest)
    return dict(sorted(out.items()))


def neff_lines(rows: list[dict], task: str, pairs: int, rule: str) -> list[str]:
    """The n_eff ablation (the paper's Fig. 3b) on `task` (`neff_runs`): PAWS's success at each
    target n_eff, mean ± 2 SE over the seeds; and each other target against 0.1 paired by seed (the
    same data and labels): mean ± 2 SE of the difference over the seeds and on how many it is ahead."""
    by_neff = neff_runs(rows, task, pairs, rule)
    base = by_neff.get(0.1, {})
    out = ["| target n_eff | success (%) | seeds | minus 0.1 (points, paired by seed) | seeds ahead |",
           "| ---: | ---: | ---: | ---: | ---: |"]
    left_out = []
    for neff, now in by_neff.items():
        m, se, n = mean_2se([x for x, _ in now.values()])
        lead, ahead = "-", "-"
        if neff != 0.1:
            diffs = []
            for s, (x, digest) in sorted(now.items()):
                if s not in base:
                    continue
                if base[s][1] != digest:
                    left_out.append(f"n_eff {neff:g} seed {s}")
                    continue
                diffs.append(100 * (x - base[s][0]))
            dm, dse, dn = mean_2se(diffs)
            if dn:
                lead = f"{dm:+.1f}" + ("" if math.isnan(dse) else f" ± {dse:.1f}")
                ahead = f"{sum(d > 0 for d in diffs)} of {dn}"
        out.append(f"| {neff:g} | {pct(m, se)} | {n} | {lead} | {ahead} |")
    return out + left_out_line(left_out) if by_neff else []


def stop_rule_verdict(rows: list[dict], tasks: list[str], seeds: list[int], sizes: list[int]
                      ) -> tuple[str | None, str]:
    """The pre-registered choice of PAWS's default stopping rule (README): once every task and seed
    has its pair at every size (pairs on two datasets excepted), Eq. 3 on the training preferences
    becomes the default unless the held-out rule's mean over the pairs is ahead at every size.
    Returns the variant of the runs that stand for PAWS ("default", the held-out rule, or
    "stop=train"; None while undecided) and the verdict's sentence."""
    leads, pending = {}, []
    for size in sizes:
        both, left_out = variant_pairs(rows, tasks, "paws", "stop=train", size)
        wanted = len(tasks) * len(seeds) - len(left_out)
        have = [x - b for t, s, x, b in both if s in seeds]
        if len(have) < wanted:
            pending.append(f"{len(have)} of {wanted} pairs at {size}")
        elif have:
            leads[size] = sum(have) / len(have)
    if pending or len(leads) < len(sizes):
        return None, ("The pre-registered stopping rule: not decided yet (" + (", ".join(pending) or "no pairs")
                      + " are in).")
    said = ", ".join(f"{d:+.1f} at {size}" for size, d in leads.items())
    if all(d < 0 for d in leads.values()):
        return "default", (f"The pre-registered stopping rule: the held-out rule is ahead at every size ({said}), "
                           "so it stays the default.")
    how = "ahead or level at every size" if all(d >= 0 for d in leads.values()) else \
        "ahead at some sizes and behind at others, so the paper's rule is taken"
    return "stop=train", (f"The pre-registered stopping rule: Eq. 3 on the training preferences is {how} ({said} "
                          "points, stop=train minus default), so `stop_on=train` becomes the default.")


VERDICT_FILE = "stop_rule.json"


def verdict(rows: list[dict], args: argparse.Namespace) -> tuple[str | None, str]:
    """The pre-registered rule's verdict (`stop_rule_verdict`), made once: from `--out`'s
    stop_rule.json once a report has recorded it there (`record_verdict`), so that runs added or
    run again later do not reopen it; from the rows until then."""
    f = Path(args.out) / VERDICT_FILE if getattr(args, "out", None) else None
    if f is not None and f.is_file():
        d = json.loads(f.read_text())
        return d["variant"], d["text"]
    return stop_rule_verdict(rows, args.tasks, args.seeds, [args.pairs, args.few_pairs])


def record_verdict(rows: list[dict], args: argparse.Namespace) -> None:
    """Write stop_rule.json the first time the rows decide the pre-registered rule."""
    f = Path(args.out) / VERDICT_FILE
    if f.is_file() or not ("paws" in args.algos and args.stop_on_train):
        return
    variant, text = stop_rule_verdict(rows, args.tasks, args.seeds, [args.pairs, args.few_pairs])
    if variant is not None:
        pairs = {n: len(variant_pairs(rows, args.tasks, "paws", "stop=train", n)[0]) for n in (args.pairs, args.few_pairs)}
        when = time.strftime("%Y-%m-%d", time.gmtime())
        f.write_text(json.dumps({"variant": variant, "decided": when, "pairs": pairs, "text": (
            f"{text} Decided on {when} over the pairs then in ({pairs[args.pairs]} at {args.pairs}, "
            f"{pairs[args.few_pairs]} at {args.few_pairs}); runs added or run again since do not reopen it.")},
            indent=1) + "\n")


def paws_rule(rows: list[dict], args: argparse.Namespace) -> str | None:
    """The variant of the reproduction's runs that stand for PAWS, as the pre-registered rule picks it
    (None while it is undecided; "default" without the Eq. 3 arm, which has nothing to decide)."""
    if not ("paws" in args.algos and args.stop_on_train):
        return "default"
    return verdict(rows, args)[0]


NAMES = {"paws": "PAWS-MLP", "paws-state": "PAWS-state", "bc": "BC", "cpl": "CPL", "piql": "P-IQL"}


def variant_of(algo: str, stand: dict[str, str] | None) -> str:
    """The variant of `algo`'s runs that stand for it in the tables (`stand`: algorithm -> variant,
    where it is not "default")."""
    return (stand or {}).get(algo, "default")


def standing(rows: list[dict], args: argparse.Namespace) -> dict[str, str]:
    """Which runs stand for each algorithm in the tables: PAWS's are those of the stopping rule the
    pre-registered rule picks; PAWS-state's are under the same rule once its Eq. 3 arm has run on
    every seed of the main table (its held-out runs until then)."""
    rule = paws_rule(rows, args) or "default"
    stand = {"paws": rule}
    if rule != "default" and "paws-state" in args.algos:
        have = {(t, s) for (t, a, v, s) in paired_runs(rows, args.pairs) if a == "paws-state" and v == rule}
        seeds = complete_seeds(rows, args.tasks, args.algos, args.pairs, stand)
        if seeds and all((t, s) in have for t in args.tasks for s in seeds):
            stand["paws-state"] = rule
    return stand


def complete_seeds(rows: list[dict], tasks: list[str], algos: list[str], pairs: int,
                   stand: dict[str, str] | None = None) -> list[int]:
    """The seeds whose runs at `pairs` preferences (those that `stand` names, else the default ones)
    have succeeded for every task and algorithm: the main comparison's whole seeds."""
    done = {(t, a, s) for (t, a, v, s) in paired_runs(rows, pairs) if v == variant_of(a, stand)}
    return sorted(s for s in {s for *_, s in done} if all((t, a, s) in done for t in tasks for a in algos))


def main_table(rows: list[dict], tasks: list[str], algos: list[str], pairs: int,
               stand: dict[str, str] | None = None) -> list[str]:
    """Success per task and algorithm over the whole seeds only (every cell on the same seeds), the
    mean over the tasks, and the paper's Table 1 beside them; each algorithm's cells are of the runs
    that `stand` names (else its default ones)."""
    seeds = complete_seeds(rows, tasks, algos, pairs, stand)
    if not seeds:
        return []
    by = paired_runs(rows, pairs)
    ref_algos = [a for a in ("paws", "bc", "cpl", "piql") if a in algos]
    paper = {t: [PAPER[t][a][pairs == 500] for a in ref_algos] for t in tasks
             if pairs in (50, 500) and all(a in PAPER.get(t, {}) for a in ref_algos)}
    out = ["| task | " + " | ".join(NAMES.get(a, a) for a in algos)
           + (f" | paper {' / '.join(NAMES[a] for a in ref_algos)} |" if paper else " |"),
           "|---|" + "---:|" * len(algos) + ("---|" if paper else "")]
    means: dict[str, list[float]] = {a: [] for a in algos}
    for task in tasks:
        cells = []
        for a in algos:
            m, se, _ = mean_2se([by[(task, a, variant_of(a, stand), s)][0] for s in seeds])
            means[a].append(m)
            cells.append(pct(m, se))
        ref = [" / ".join(str(v) for v in paper[task]) if task in paper else "-"] if paper else []
        out.append(f"| {task} | " + " | ".join([*cells, *ref]) + " |")
    ref = [" / ".join(f"{sum(paper[t][i] for t in tasks) / len(tasks):.0f}" for i in range(len(ref_algos)))] \
        if len(paper) == len(tasks) else ([""] if paper else [])
    out.append("| mean of the tasks | " + " | ".join([*(f"{100 * sum(v) / len(v):.0f}" for v in means.values()),
                                                      *ref]) + " |")
    return out


def returns_table(rows: list[dict], tasks: list[str], algos: list[str], sizes: list[int],
                  stand: dict[str, str] | None = None) -> list[str]:
    """The paper's Table 5: each task's mean episode return (max of the 8-point moving average) per
    algorithm and preference count, mean ± 2 SE over the seeds that ran (the runs that `stand`
    names, else the default ones), with the seeds' count and the paper's returns beside."""
    by: dict[tuple, list[float]] = {}
    for r in rows:
        x = (r.get("summary") or {}).get("eval/return/max_smoothed")
        if r["status"] == "succeeded" and x is not None and r["variant"] == variant_of(r["algo"], stand):
            by.setdefault((r["task"], r["algo"], r["pairs"]), []).append(x)
    ref = [a for a in PAPER_RETURN_METHODS if a in algos]
    out = ["| task | preferences | " + " | ".join(NAMES.get(a, a) for a in algos)
           + (f" | paper {' / '.join(NAMES.get(a, a) for a in ref)} |" if ref else " |"),
           "| --- | ---: |" + " ---: |" * len(algos) + (" --- |" if ref else "")]
    for task in tasks:
        for size in sizes:
            if not any((task, a, size) in by for a in algos):
                continue
            cells = []
            for a in algos:
                m, se, n = mean_2se(by.get((task, a, size), []))
                cells.append("-" if n == 0 else f"{m:.0f}" + ("" if math.isnan(se) else f" ± {se:.0f}") + f" ({n})")
            paper = PAPER_RETURNS.get(task) if size in (50, 500) else None
            tail = [" / ".join(str(paper[a][size == 500]) for a in ref) if paper else "-"] if ref else []
            out.append(f"| {task} | {size} | " + " | ".join([*cells, *tail]) + " |")
    return out if len(out) > 2 else []


def returns_section(rows: list[dict], args: argparse.Namespace) -> list[str]:
    """The returns table (`returns_table`) at both sizes with its sentence, or nothing."""
    table = returns_table(rows, args.tasks, args.algos, sorted({args.pairs, args.few_pairs}, reverse=True),
                          standing(rows, args))
    return ["", "Mean episode return (the paper's Table 5; max of the 8-point moving average, mean ± 2 SE over "
            "the seeds that ran, their count in brackets; the paper has no BC or PAWS-state column):", "",
            *table] if table else []


# --- locomotion: returns (the paper's Table 2) ----------------------------------------------------

def ret(m: float, se: float) -> str:
    """A return cell: mean, and ± 2 SE where there is one."""
    if m is None or math.isnan(m):
        return "-"
    return f"{m:.0f}" + ("" if math.isnan(se) else f" ± {se:.0f}")


def signed(m: float, se: float) -> str:
    return f"{m:+.0f}" + ("" if math.isnan(se) else f" ± {se:.0f}")


REF_ALGOS = ("paws", "bc", "cpl", "piql")


def return_table(rows: list[dict], tasks: list[str], algos: list[str], pairs: int,
                 stand: dict[str, str] | None = None) -> list[str]:
    """Table 2: each task's return (max of the 8-point moving average) per algorithm, mean ± 2 SE
    over that task's whole seeds (the seeds done for every algorithm on it; tasks of different
    scales are not averaged, so each row stands on its own seeds), the paper's Table 2 beside.
    Each algorithm's cells are of the runs that `stand` names (else its default ones)."""
    by = paired_runs(rows, pairs, RETURN)
    ref_algos = [a for a in REF_ALGOS if a in algos] if pairs in (50, 500) else []
    out = ["| task | seeds | " + " | ".join(NAMES.get(a, a) for a in algos)
           + (f" | paper {' / '.join(NAMES[a] for a in ref_algos)} |" if ref_algos else " |"),
           "|---|---|" + "---:|" * len(algos) + ("---|" if ref_algos else "")]
    for task in tasks:
        seeds = complete_seeds(rows, [task], algos, pairs, stand)
        if not seeds:
            continue
        cells = []
        for a in algos:
            xs = [x for s in seeds if (x := by[(task, a, variant_of(a, stand), s)][0]) is not None]
            m, se, _ = mean_2se(xs)
            cells.append(ret(m, se))
        paper = PAPER_TABLE2.get(task)
        ref = [" / ".join(str(paper[a][pairs == 500]) for a in ref_algos) if paper else "-"] if ref_algos else []
        out.append(f"| {task} | {', '.join(map(str, seeds))} | " + " | ".join([*cells, *ref]) + " |")
    return out if len(out) > 2 else []


def return_leads(rows: list[dict], tasks: list[str], algos: list[str], pairs: int,
                 stand: dict[str, str] | None = None) -> tuple[dict[str, dict[str, list[float]]], list[str]]:
    """PAWS-MLP's return minus each other algorithm's, per task, paired by seed: task -> other ->
    the differences over the seeds where both ran on one dataset (digest), and the names of the
    pairs left out because their two runs trained on different data."""
    by = paired_runs(rows, pairs, RETURN)
    pv = variant_of("paws", stand)
    leads: dict[str, dict[str, list[float]]] = {}
    left_out = []
    for task in tasks:
        for other in (a for a in algos if a != "paws"):
            diffs = []
            for s in sorted({k[3] for k in by if k[0] == task}):
                a, b = by.get((task, "paws", pv, s)), by.get((task, other, variant_of(other, stand), s))
                if a is None or b is None or a[0] is None or b[0] is None:
                    continue
                if a[1] != b[1]:
                    left_out.append(f"{task} {other} seed {s}")
                    continue
                diffs.append(a[0] - b[0])
            if diffs:
                leads.setdefault(task, {})[other] = diffs
    return leads, left_out


def return_lead_lines(rows: list[dict], tasks: list[str], algos: list[str], pairs: int,
                      stand: dict[str, str] | None = None) -> list[str]:
    """PAWS-MLP's lead in return over each other algorithm per task (`return_leads`): mean ± 2 SE
    of the paired differences over the seeds, on how many seeds PAWS is ahead, and the paper's
    lead (Table 2) beside."""
    if "paws" not in algos:
        return []
    leads, left_out = return_leads(rows, tasks, algos, pairs, stand)
    out = ["| task | PAWS-MLP minus | lead (return, mean ± 2 SE over seeds) | seeds ahead | paper |",
           "| --- | --- | ---: | ---: | ---: |"]
    for task in tasks:
        paper = PAPER_TABLE2.get(task, {}) if pairs in (50, 500) else {}
        for other, diffs in leads.get(task, {}).items():
            m, se, n = mean_2se(diffs)
            ref = f"{paper['paws'][pairs == 500] - paper[other][pairs == 500]:+d}" if other in paper else "-"
            out.append(f"| {task} | {NAMES.get(other, other)} | {signed(m, se)} | {sum(d > 0 for d in diffs)} of {n} "
                       f"| {ref} |")
    return out + left_out_line(left_out) if len(out) > 2 else []


def return_goal_lines(rows: list[dict], tasks: list[str], algos: list[str], pairs: int,
                      stand: dict[str, str] | None = None) -> list[str]:
    """The goal on locomotion, per task: whether PAWS-MLP's return is ≥ every other algorithm's
    (every paired lead's mean ≥ 0; `-` while one has no paired seed), which it is behind, and where
    each lead's ± 2 SE interval lies against 0."""
    if "paws" not in algos:
        return []
    leads, _ = return_leads(rows, tasks, algos, pairs, stand)
    others = [a for a in algos if a != "paws"]
    out = ["| task | PAWS-MLP ≥ every other | behind | leads' intervals |", "| --- | --- | --- | --- |"]
    for task in tasks:
        if task not in leads:
            continue
        stats = {a: mean_2se(d) for a, d in leads[task].items()}
        missing = [NAMES.get(a, a) for a in others if a not in stats]
        behind = [f"{NAMES.get(a, a)} ({signed(m, se)})" for a, (m, se, _) in stats.items() if m < 0]
        met = (f"- ({', '.join(missing)}: no paired seed yet)" if missing else "no" if behind else "yes")
        sides: dict[str, int] = {}
        for m, se, _ in stats.values():
            side = ("on one seed" if math.isnan(se) else "above 0" if m - se >= 0 else "below 0" if m + se < 0
                    else "across 0")
            sides[side] = sides.get(side, 0) + 1
        where = ", ".join(f"{n} {side}" for side, n in sorted(sides.items()))
        out.append(f"| {task} | {met} | {', '.join(behind) or '-'} | {where} |")
    return out if len(out) > 2 else []


def return_summary(rows: list[dict], args: argparse.Namespace) -> list[str]:
    """The locomotion tasks' part of the page's block: Table 2, PAWS's paired leads and the goal."""
    stand = standing(rows, args)
    out = []
    if table := return_table(rows, args.tasks, args.algos, args.pairs, stand):
        out += ["", f"Table 2 at {args.pairs} preferences{paws_said(stand)}: mean episode return (max of the 8-point "
                "moving average), mean ± 2 SE over each task's seeds done for every algorithm, the paper's "
                "Table 2 beside:", "", *table]
    if leads := return_lead_lines(rows, args.tasks, args.algos, args.pairs, stand):
        out += ["", f"PAWS-MLP's lead in return at {args.pairs} preferences, per task and paired by seed (PAWS minus "
                "the other on one seed's data and labels, then mean ± 2 SE over the seeds; the tasks' returns are "
                "of different scales, so there is no mean over tasks), the paper's lead beside:", "", *leads]
    if goal := return_goal_lines(rows, args.tasks, args.algos, args.pairs, stand):
        out += ["", "The goal on locomotion, as in the paper's Table 2: PAWS-MLP's return ≥ every other method's on "
                "each task (by the paired leads' means):", "", *goal]
    return out


def return_sections(rows: list[dict], args: argparse.Namespace) -> list[str]:
    """results.md's locomotion part: Table 2 and the goal (`return_summary`), every run's return
    and every seed's."""
    stand = standing(rows, args)
    g, last = groups(rows, RETURN), groups(rows, "eval/return/last")
    summary = return_summary(rows, args)
    out = [*summary[1:], *([""] if summary else []),
           "Every locomotion run, return (max of the 8-point moving average of the mean episode return; last: the "
           "last evaluation; mean ± 2 SE over seeds; paper = Table 2):", "",
           "| task | algorithm | preferences | variant | return | last | seeds | paper |",
           "| --- | --- | ---: | --- | ---: | ---: | ---: | ---: |"]
    for (task, algo, pairs, variant), v in sorted(g.items()):
        xs = [x for x in v if x is not None]
        m, se, n = mean_2se(xs)
        lm, lse, _ = mean_2se([x for x in last.get((task, algo, pairs, variant), []) if x is not None])
        paper = PAPER_TABLE2.get(task, {}).get(algo)
        ref = ("-" if paper is None or variant != variant_of(algo, stand) or pairs not in (50, 500)
               else str(paper[pairs == 500]))
        out.append(f"| {task} | {algo} | {pairs} | {variant} | {ret(m, se)} | {ret(lm, lse)} | {n} | {ref} |")
    if by_seed := seed_table(rows, args.tasks, args.algos, args.pairs, stand, RETURN):
        out += ["", f"Every seed's run at {args.pairs} preferences{paws_said(stand)} (return, max of the 8-point "
                "moving average):", "", *by_seed]
    return out


def one_decimal(x: float | None) -> str:
    return "-" if x is None or math.isnan(x) else f"{round(x, 1):g}"


def seed_table(rows: list[dict], tasks: list[str], algos: list[str], pairs: int,
               stand: dict[str, str] | None = None, metric: str = SUCCESS) -> list[str]:
    """Every seed's run at `pairs` preferences (those that `stand` names, else the default ones), one row
    per task and algorithm: the runs the main table's means are over, and those of seeds not yet
    whole ('-' where a run is missing); success in %, return as it is."""
    by = paired_runs(rows, pairs, metric)
    scale = 100 if metric == SUCCESS else 1
    seeds = sorted({s for (t, a, v, s) in by if v == variant_of(a, stand) and t in tasks and a in algos})
    if not seeds:
        return []
    out = ["| task | algorithm | " + " | ".join(f"seed {s}" for s in seeds) + " |",
           "| --- | --- |" + " ---: |" * len(seeds)]
    for task in tasks:
        for a in algos:
            cells = [one_decimal(scale * x[0] if (x := by.get((task, a, variant_of(a, stand), s))) and x[0] is not None
                                 else None) for s in seeds]
            out.append(f"| {task} | {NAMES.get(a, a)} | " + " | ".join(cells) + " |")
    return out


STOPS = {"default": "the held-out pairs", "stop=train": "Eq. 3 on the training pairs"}


def number(summary: dict, key: str) -> float:
    """A summary's value, NaN where it has none: missing, or null (a NaN in JSON, e.g. the held-out
    accuracy of a run that held nothing out)."""
    x = summary.get(key)
    return math.nan if x is None else float(x)


def stops_table(rows: list[dict], tasks: list[str], package_defaults: bool = False) -> list[str]:
    """PAWS's runs under each stopping rule, run by run: success, and the advantage model the rule
    kept (its step, and its accuracy on the training pairs and on the held-out pairs). At the
    package's defaults the default runs are stopped by Eq. 3 on every preference."""
    stops = {**STOPS, "default": "Eq. 3 on every preference"} if package_defaults else STOPS
    sel = sorted((r for r in rows if r["status"] == "succeeded" and r["algo"] == "paws"
                  and r["variant"] in STOPS and r["task"] in tasks),
                 key=lambda r: (-r["pairs"], r["task"], r["seed"], r["variant"]))
    out = ["| preferences | task | seed | stopped by | success (%) | kept step | training accuracy (%) "
           "| held-out accuracy (%) |", "| ---: | --- | ---: | --- | ---: | ---: | ---: | ---: |"]
    for r in sel:
        s = r.get("summary") or {}
        step = s.get("train/adv_best_step")
        out.append(f"| {r['pairs']} | {r['task']} | {r['seed']} | {stops[r['variant']]} | "
                   + " | ".join([one_decimal(100 * number(s, "eval/success_rate/max_smoothed")),
                                 "-" if step is None else str(int(step)),
                                 one_decimal(100 * number(s, "train/adv_accuracy_best")),
                                 one_decimal(100 * number(s, "train/adv_val_accuracy_best"))]) + " |")
    return out if sel else []


def hours_left(rows: list[dict], left: list[RunKey], workers: int) -> float | None:
    """Compute still to go, in hours: each unfinished run costs the median wall time of the finished
    runs of its algorithm and variant (else of its algorithm, else of all), shared over `workers`.
    The median, because a run taken over from an earlier start records only its own last part."""
    walls = [(r["algo"], r["variant"], r["wall_s"]) for r in rows
             if math.isfinite(r.get("wall_s") or math.nan) and "twin_of" not in r]
    if not walls:
        return None

    def median(sel: list[float]) -> float | None:
        return statistics.median(sel) if sel else None

    overall = median([w for *_, w in walls])
    cost = sum(median([w for a, v, w in walls if (a, v) == (k.algo, k.variant)])
               or median([w for a, _, w in walls if a == k.algo]) or overall for k in left)
    return cost / max(workers, 1) / 3600


def to_go_text(rows: list[dict], left: list[RunKey], workers: int) -> str:
    """'N runs to go: about H h on W workers', or '' when nothing is left or nothing can price it."""
    eta = hours_left(rows, left, workers) if left else None
    return f"{len(left)} runs to go: about {eta:.1f} h on {workers} workers at the finished runs' pace" if eta else ""


def seeds_text(seeds: list[int]) -> str:
    return f"seeds {seeds[0]}-{seeds[-1]}" if seeds == list(range(seeds[0], seeds[-1] + 1)) and len(seeds) > 1 \
        else ("seed " if len(seeds) == 1 else "seeds ") + ", ".join(map(str, seeds))


def results_name(args: argparse.Namespace) -> str:
    """The file name of a view's whole table in --out: results.md, or results-VIEW.md for another view."""
    view = view_of(args)
    return "results.md" if view == DEFAULT_VIEW else f"results-{view}.md"


def view_of(args: argparse.Namespace) -> str:
    """The command's view (`--view`; the default where the arguments name none)."""
    return getattr(args, "view", DEFAULT_VIEW)


def results_md(args: argparse.Namespace) -> str:
    """Where the run's results.md is, as a page names it (its --out where that is relative)."""
    out, name = getattr(args, "out", None), results_name(args)
    return f"experiments/repro/{name}" if out is None else (
        f"{Path(out).as_posix()}/{name}" if not Path(out).is_absolute() else name)


def page_summary(rows: list[dict], args: argparse.Namespace) -> str:
    """The results page's block: how far the matrix is, and each domain's main table and goals
    (MetaWorld: success, `success_summary`; locomotion: return, `return_summary`)."""
    keys = {k.id for k in matrix(args, rows)}
    finished = sum("twin_of" not in r and r["key"] in keys for r in rows)
    mw, loco = by_domain(args)
    out = [f"{finished} of the {len(keys)} runs have finished (`{results_md(args)}`, which also has "
           "every variant and partial seed)."]
    if mw is not None:
        out += success_summary(of_tasks(rows, mw.tasks) if loco else rows, mw)
    if loco is not None:
        out += return_summary(of_tasks(rows, loco.tasks), loco)
    return "\n".join(out) + "\n"


def success_summary(rows: list[dict], args: argparse.Namespace) -> list[str]:
    """The MetaWorld tasks' part of the page's block: the main table over whole seeds and the goals."""
    stand = standing(rows, args)
    seeds = complete_seeds(rows, args.tasks, args.algos, args.pairs, stand)
    out = []
    if seeds:
        out += ["", f"{args.pairs} preferences, success (max of the 8-point moving average, %), mean ± 2 SE over "
                f"{seeds_text(seeds)}, the seeds done for every task and algorithm{paws_said(stand)}:", "",
                *main_table(rows, args.tasks, args.algos, args.pairs, stand)]
    return [*out, *paired_sections(rows, args)]


def paws_said(stand: dict[str, str]) -> str:
    """What the tables' PAWS-MLP and PAWS-state are, where the pre-registered rule picked Eq. 3 on
    the training pairs."""
    if variant_of("paws", stand) == "default":
        return ""
    state = ("PAWS-state too" if variant_of("paws-state", stand) != "default" else
             "PAWS-state by the held-out rule until its Eq. 3 runs are in for these seeds")
    return (" (PAWS-MLP stopped by Eq. 3 on the training preferences, the stopping rule that the pre-registered "
            f"rule picked; {state})")


def paired_sections(rows: list[dict], args: argparse.Namespace) -> list[str]:
    """The paired comparisons: PAWS's lead over each goal's algorithm (PAWS stopped as the
    pre-registered rule picks, and by the other rule too), the two stopping rules and the n_eff
    ablation."""
    out = []
    stand = standing(rows, args)
    rule = variant_of("paws", stand)
    if "paws" in args.algos and goals_for(args.algos):
        out += ["", f"PAWS-MLP's lead at {args.pairs} preferences{paws_said(stand)}, paired by seed (each seed's mean "
                "over the tasks of PAWS minus the other, then mean ± 2 SE over the seeds; pairing leaves out what "
                "a seed's labels do to both):", "", *goal_lines(rows, args.tasks, args.pairs, stand, algos=args.algos)]
    if "paws" in args.algos and args.stop_on_train:
        other = ("The same goals with PAWS-MLP stopped by Eq. 3 on the training preferences (the default if the "
                 "pre-registered rule picks it), against the others' default runs:") if rule == "default" else (
                 "The same goals with PAWS-MLP stopped by the held-out rule (the default before the pre-registered "
                 "rule picked Eq. 3), against the others' default runs:")
        out += ["", STOP_RULE_TEXT, "", *variant_lines(rows, args.tasks, "paws", "stop=train",
                                                      [args.pairs, args.few_pairs]),
                "", verdict(rows, args)[1],
                "", other, "",
                *(goal_lines(rows, args.tasks, args.pairs, {"paws": "stop=train"}, algos=args.algos) if rule == "default"
                  else goal_lines(rows, args.tasks, args.pairs, None, name="PAWS-MLP held-out", algos=args.algos))]
    if args.ablation_task and (lines := neff_lines(rows, args.ablation_task, ablation_pairs(args), rule)):
        how = " stopped by Eq. 3 on the training preferences" if rule == "stop=train" else ""
        out += ["", f"The n_eff ablation (the paper's Fig. 3b: at 500 preferences over three tasks, success peaks at a "
                "target of 0.1; Fig. 3c: at 50 on lever-pull, the higher targets do better) on "
                f"{args.ablation_task} at {ablation_pairs(args)} preferences, PAWS-MLP{how}, 0.1 its main "
                "runs; success (max of the 8-point moving average), mean ± 2 SE over the seeds, and each target "
                "minus 0.1 paired by seed:", "", *lines]
    return out


def markdown(rows: list[dict], args: argparse.Namespace, plan: Plan) -> str:
    """results.md: the command, each domain's tables (MetaWorld: success, `success_sections`;
    locomotion: return, `return_sections`), the datasets and the runs that did not succeed."""
    mw, loco = by_domain(args)
    out = [f"Command: `{run_command('experiments.repro', sys.argv[1:])}`; {sum('twin_of' not in r for r in rows)} runs finished.", ""]
    if mw is not None:
        out += success_sections(of_tasks(rows, mw.tasks) if loco else rows, mw)
    if loco is not None:
        out += ([""] if mw is not None else []) + return_sections(of_tasks(rows, loco.tasks), loco)
    out += ["", "Datasets (Table 8 of our data):", "", *data_table(plan, rows)]
    superseded = args.out / "superseded.json"  # runs taken out of results.json and run again
    if superseded.is_file():
        old = json.loads(superseded.read_text())
        out += ["", f"Run again ({superseded.name} keeps the earlier rows): " + "; ".join(
            f"{r['key']} (was {was(r)}: {r['superseded']})" for r in old)]
    failed = [r for r in rows if r["status"] != "succeeded"]
    if failed:
        out += ["", f"{len(failed)} run(s) did not succeed: " +
                ", ".join(f"{r['key']} ({r['status']}: {r['error']})" for r in failed)]
    return "\n".join(out) + "\n"


def was(row: dict) -> str:
    """A superseded run's result: its success (%) on MetaWorld, its return on locomotion."""
    x = (row.get("summary") or {}).get(metric_of(row.get("task", "")), math.nan)
    if row.get("task") in LOCOMOTION:
        return f"return {ret(x, math.nan)}"
    return f"{pct(x, math.nan)} %"


def success_sections(rows: list[dict], args: argparse.Namespace) -> list[str]:
    """results.md's MetaWorld part: the main comparison, every run's success, the averages over the
    tasks, the paired sections, every seed, the stopping rules' runs and the returns (Table 5)."""
    g = groups(rows)
    last = groups(rows, "eval/success_rate/last")
    twins = sorted({r["algo"] for r in rows if "twin_of" in r})
    stand = standing(rows, args)
    whole = complete_seeds(rows, args.tasks, args.algos, args.pairs, stand)
    out = [*([f"{', '.join(twins)} at {args.few_pairs} preferences: the runs at {args.pairs} (they read no "
              "labels, so the run on either batch is the same run).", ""] if twins else []),
           *([f"The main comparison over {seeds_text(whole)}, the seeds done for every task and algorithm "
              f"at {args.pairs} preferences{paws_said(stand)} (paper = Table 1):", "",
              *main_table(rows, args.tasks, args.algos, args.pairs, stand), ""] if whole else []),
           "Every run, success (%, max of the 8-point moving average; mean ± 2 SE over seeds; paper = Table 1):", "",
           "| task | algorithm | preferences | variant | success | last | seeds | paper |",
           "| --- | --- | ---: | --- | ---: | ---: | ---: | ---: |"]
    for (task, algo, pairs, variant), v in sorted(g.items()):
        m, se, n = mean_2se(v)
        lm, lse, _ = mean_2se(last[(task, algo, pairs, variant)])
        paper = PAPER.get(task, {}).get(algo)
        ref = ("-" if paper is None or variant != variant_of(algo, stand) or pairs not in (50, 500)
               else str(paper[pairs == 500]))
        out.append(f"| {task} | {algo} | {pairs} | {variant} | {pct(m, se)} | {pct(lm, lse)} | {n} | {ref} |")
    # averages over tasks at 500 preferences (each task's seed mean, then the mean over tasks)
    out += ["", f"Average over tasks at {args.pairs} preferences (the expert oracle's labels, and each other "
            "oracle's; BC reads no labels):", "",
            "| algorithm | oracle | tasks | success | paper (same tasks) |", "| --- | --- | ---: | ---: | ---: |"]
    for variant in ["default", *(f"oracle={t}" for t in args.teachers)]:
        for algo in args.algos:
            per_task = {t: mean_2se(v)[0] for (t, a, p, var), v in g.items()
                        if a == algo and p == args.pairs and var == variant}
            if per_task:
                paper = [PAPER[t][algo][1] for t in per_task if algo in PAPER.get(t, {})]
                ref = ("-" if len(paper) != len(per_task) or args.pairs != 500 or variant != "default"
                       else f"{sum(paper) / len(paper):.0f}")
                oracle = variant.removeprefix("oracle=") if variant != "default" else "expert"
                out.append(f"| {algo} | {oracle} | {len(per_task)} | "
                           f"{100 * sum(per_task.values()) / len(per_task):.0f} | {ref} |")
    out += paired_sections(rows, args)
    if by_seed := seed_table(rows, args.tasks, args.algos, args.pairs, stand):
        out += ["", f"Every seed's run at {args.pairs} preferences{paws_said(stand)} (success %, max of the 8-point "
                "moving average):", "", *by_seed]
    if stops := stops_table(rows, args.tasks, getattr(args, "package_defaults", False)):
        out += ["", "PAWS-MLP run by run under each stopping rule: the advantage model it kept (its training step, "
                "its accuracy on the training and the held-out preferences) and the policy's success:", "", *stops]
    return out + returns_section(rows, args)


def plots(rows: list[dict], out: Path, ablation_task: str | None, pairs: int,
          stand: dict[str, str] | None = None, metaworld: bool = True) -> None:
    """Success against preferences per MetaWorld task (the runs that `stand` names, else the
    default ones), return against preferences per locomotion task (return_vs_preferences.png), and
    PAWS's success against target n_eff on `ablation_task` at `pairs` preferences (the ablation's,
    under PAWS's stopping rule there).
    `metaworld`: whether the command has MetaWorld tasks (without, no success plot)."""
    paws_variant = variant_of("paws", stand)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g = groups(rows)
    tasks = sorted({t for t, _, _, _ in g})
    loco = [t for t in tasks if t in LOCOMOTION]
    if len(loco) < len(tasks) or (metaworld and not loco):
        preferences_plot(plt, g, [t for t in tasks if t not in LOCOMOTION], stand, out / "success_vs_preferences.png")
    if loco:
        preferences_plot(plt, groups(rows, RETURN), loco, stand, out / "return_vs_preferences.png", success=False)
    if ablation_task:
        pts = [(neff, *mean_2se([x for x, _ in runs.values()])[:2])
               for neff, runs in neff_runs(rows, ablation_task, pairs, paws_variant).items()]
        if pts:
            fig, ax = plt.subplots(figsize=(4.5, 3.6))
            ax.errorbar([x for x, _, _ in pts], [100 * m for _, m, _ in pts],
                        yerr=[0 if math.isnan(se) else 100 * se for _, _, se in pts], marker="o", capsize=3)
            ax.set_xscale("log")
            ax.minorticks_off()
            ax.set_xticks([x for x, _, _ in pts], [f"{x:g}" for x, _, _ in pts])
            ax.set_xlabel("target n_eff (fraction of D)")
            ax.set_ylabel("success % (max smoothed, ± 2 SE)")
            ax.set_title(f"PAWS{'' if paws_variant == 'default' else ' (Eq. 3)'}, {ablation_task}, {pairs} preferences")
            ax.set_ylim(0, 100)
            fig.tight_layout()
            fig.savefig(out / "success_vs_neff.png", dpi=110)
            plt.close(fig)


def preferences_plot(plt: Any, g: dict[tuple, list[float]], tasks: list[str], stand: dict[str, str] | None,
                     path: Path, success: bool = True) -> None:
    """One panel a task: each algorithm's metric (success %, or return) against preferences, ± 2 SE."""
    scale = 100 if success else 1
    fig, axes = plt.subplots(1, max(1, len(tasks)), figsize=(4.2 * max(1, len(tasks)), 3.6), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        for algo in MAIN_ALGOS:
            pts = sorted((p, *mean_2se(v)[:2]) for (t, a, p, var), v in g.items()
                         if t == task and a == algo and var == variant_of(algo, stand))
            if pts:
                ax.errorbar([p for p, _, _ in pts], [scale * m for _, m, _ in pts],
                            yerr=[0 if math.isnan(se) else scale * se for _, _, se in pts],
                            marker="o", capsize=3, label=algo)
        ax.set_xscale("log")
        ax.minorticks_off()
        ticks = sorted({p for (t, _, p, _) in g if t == task})
        ax.set_xticks(ticks, [str(p) for p in ticks])
        ax.set_title(task)
        ax.set_xlabel("preferences")
        if success:
            ax.set_ylim(0, 100)
    axes[0][0].set_ylabel("success % (max smoothed, ± 2 SE)" if success else "return (max smoothed, ± 2 SE)")
    axes[0][-1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write(rows: list[dict], args: argparse.Namespace, plan: Plan, save_rows: bool = True) -> str:
    """results.json (unless only reporting: a running reproduction may be adding a row), results.md,
    the plots and, with `--page`, the results page's block."""
    if save_rows:
        tmp = args.out / "results.json.tmp"
        tmp.write_text(json.dumps(rows, indent=1, default=str))
        os.replace(tmp, args.out / "results.json")
    shown = with_label_free_twins(rows, args)
    record_verdict(shown, args)
    md = markdown(shown, args, plan)
    (args.out / results_name(args)).write_text(md)
    if view_of(args) == DEFAULT_VIEW:  # the plots are the default view's
        plots(shown, args.out, args.ablation_task, ablation_pairs(args), standing(shown, args),
              by_domain(args)[0] is not None)
    if args.page:
        view = view_of(args)
        write_block(args.page, f"{view}-results", page_summary(shown, args))
        mw, loco = by_domain(args)
        if mw is not None and view == DEFAULT_VIEW:  # Table 5 is MetaWorld's; locomotion's returns are its main table
            write_block(args.page, f"{view}-returns", "\n".join(returns_section(of_tasks(shown, mw.tasks) if loco else shown, mw))
                        or "No run has finished yet.")
    return md


def run_keys(todo: list[RunKey], left: list[RunKey], rows: list[dict], args: argparse.Namespace, plan: Plan,
             settings: Settings) -> None:
    """Make and run `todo`'s runs, taking over those an earlier start left unfinished; each finished
    run's row goes into `rows` (and the results are rewritten) and its key out of `left`, the runs
    still to go."""
    from trainer.service.train_job import take_over

    run_ids = prepare(todo, settings, plan)
    # runs an earlier start left running are held (and heartbeaten) by this one
    taken = sum(take_over(run_ids[k.id]) for k in todo)
    if taken:
        print(f"holding {taken} unfinished runs of earlier starts (their old jobs ended)", flush=True)
    key_of = {run_ids[k.id]: k for k in todo}
    if to_go := to_go_text(rows, left, args.workers):
        print(to_go, flush=True)
    total = len(matrix(args, rows))

    def finished(run_id: int, result: dict) -> None:
        key = key_of[run_id]
        row = {**key_row(key, result), "data_digest": data_digest(result["dataset_id"])}
        rows.append(row)
        sm = (row.get("summary") or {}).get(metric_of(key.task))
        said = "return" if key.task in LOCOMOTION else "success"
        left.remove(key)
        to_go = to_go_text(rows, left, args.workers)
        took = f"in {row['wall_s']:.0f}s" if math.isfinite(row["wall_s"]) else "(ended before this start)"
        print(f"[{len(rows)}/{total}] {key.id} {row['status']} {said}(max smoothed)={sm} {took}"
              + (f"; {to_go}" if to_go else ""), flush=True)
        write(rows, args, plan)

    ids = [run_ids[k.id] for k in todo]
    if args.ray:
        run_on_ray(ids, finished, address=args.address, num_cpus=None if args.address else args.workers)
    else:
        run_in_processes(ids, args.workers, finished)


def settings_of(args: argparse.Namespace, algo_options: dict[str, dict]) -> Settings:
    """How the command's datasets and runs are made (`--algo-option`'s overrides as `algo_options`)."""
    return Settings(behaviour=args.behaviour, episodes_per_level=args.episodes_per_level,
                    segments=args.segments, segment_len=getattr(args, "segment_len", None),
                    scheme=getattr(args, "scheme", "sparse"), preset=args.preset,
                    options=json.loads(args.option), algo_options=algo_options)


def main() -> None:
    from storage.runspec import PRESET_NAMES

    ap = argparse.ArgumentParser(prog="python -m experiments.repro", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tasks", nargs="+", default=["door-open-v3", "drawer-open-v3", "sweep-into-v3"])
    ap.add_argument("--algos", nargs="+", default=list(MAIN_ALGOS), help="at 500 preferences")
    ap.add_argument("--teachers", nargs="*", default=["advantage"],
                    help="oracles that also answer the main runs' pairs, beside the expert's log-probability")
    ap.add_argument("--teacher-seeds", nargs="*", type=int, default=[0],
                    help="the seeds whose pairs the --teachers also answer (a diagnosis: one seed by default)")
    ap.add_argument("--few-label-algos", nargs="*", default=["paws", "bc"], help="also at 50 preferences")
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    ap.add_argument("--pairs", type=int, default=500, help="preferences of the main runs")
    ap.add_argument("--few-pairs", type=int, default=50, help="preferences of the few-label runs")
    ap.add_argument("--ablation-task", default="drawer-open-v3", help="n_eff ablation task ('' for none)")
    ap.add_argument("--neff", nargs="+", type=float, default=list(NEFF_GRID))
    ap.add_argument("--ablation-pairs", type=int,
                    help="preferences of the n_eff ablation's runs (default: --pairs; the paper's Fig. 3c: 50)")
    ap.add_argument("--no-stop-on-train", dest="stop_on_train", action="store_false",
                    help="leave out the PAWS arm with Eq. 3 on the training preferences")
    ap.add_argument("--package-defaults", action="store_true",
                    help="every algorithm at the package's defaults (PAWS: Eq. 3 on every preference), no "
                         "stopping-rule arm (implies --no-stop-on-train); for a new --out")
    ap.add_argument("--behaviour", default="checkpoints", choices=["checkpoints", "scripted"])
    ap.add_argument("--episodes-per-level", type=int, default=250)
    ap.add_argument("--segments", type=int, default=10000)
    ap.add_argument("--segment-len", type=int, help="steps a segment (default: the datasets' 64)")
    ap.add_argument("--scheme", default="sparse", choices=["sparse", "uniform"],
                    help="how the pairs are drawn: sparse (2n distinct segments, the paper's) or uniform")
    ap.add_argument("--preset", default="cpu", choices=PRESET_NAMES)
    ap.add_argument("--option", default="{}", help="JSON config overrides for every run")
    ap.add_argument("--algo-option", action="append", default=[], metavar="ALGO=JSON",
                    help="JSON config overrides for one algorithm's runs, over --option (repeatable; e.g. "
                         "paws='{\"target_neff\": 0.3}', the paper's on locomotion); recorded in the plan")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                    help="runs side by side (with --ray and no --address: the local Ray's CPUs)")
    ap.add_argument("--ray", action="store_true", help="run every run as a Ray task (pip install -e .[cluster])")
    ap.add_argument("--address", help="with --ray: a running Ray cluster (default: a local Ray started here)")
    ap.add_argument("--out", type=Path, default=Path("experiments/repro"))
    ap.add_argument("--report-only", action="store_true", help="rewrite the table and plots from results.json")
    ap.add_argument("--page", type=Path, help="with --report-only, also write the summary between the page's "
                    "<!-- VIEW-results:begin/end --> lines, added at its end if it has none (make report)")
    ap.add_argument("--view", default=DEFAULT_VIEW,
                    help="the name of this command's tasks and algorithms as a table of --out's results: its page "
                         "blocks are VIEW-results and VIEW-returns and its table results-VIEW.md (the default view's: "
                         "results.md and the plots). Commands with other tasks or algorithms share one --out's plan, "
                         "data and finished runs, one at a time")
    args = ap.parse_args()
    if not VIEW_NAME.fullmatch(args.view):
        ap.error(f"--view {args.view!r}: lower-case letters, digits and dashes")
    from trainer.algos import ALGOS
    from trainer.service.sweep import ray_available

    if args.package_defaults:
        args.stop_on_train = False
    if args.page and not args.report_only:
        ap.error("--page goes with --report-only")
    if args.page and not args.page.is_file():
        ap.error(f"--page {args.page}: no such page")
    if args.address and not args.ray:
        ap.error("--address needs --ray")
    if args.ray and not ray_available():
        ap.error("--ray needs Ray: pip install -e .[cluster]")

    for algo in [*args.algos, *args.few_label_algos]:
        if algo not in ALGOS:
            ap.error(f"unknown algorithm {algo!r}; known: {', '.join(ALGOS)}")
    try:
        algo_options = parse_algo_options(args.algo_option, list(ALGOS))
    except ValueError as e:
        ap.error(str(e))
    args.out.mkdir(parents=True, exist_ok=True)
    if not args.report_only:  # held to the end: a second writer of results.json would lose rows
        lock = open(args.out / ".lock", "w")
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            ap.error(f"{args.out} is in use by another start of this command (it holds {args.out / '.lock'}); "
                     "wait for it to end, or give another --out")
    plan = Plan(args.out / "plan.json")
    results_file = args.out / "results.json"
    rows: list[dict] = json.loads(results_file.read_text()) if results_file.is_file() else []
    if args.report_only:
        if missing := missing_datasets(plan):
            ap.error(f"the store of PAWS_DATA_DIR does not hold {args.out / 'plan.json'}'s datasets "
                     f"{', '.join(missing)}, whose levels and digest the report shows: name the reproduction's "
                     "data folder (make report REPRO_DIR=...)")
        print(write(rows, args, plan, save_rows=False))
        done = {r["key"] for r in rows}
        print(to_go_text(rows, [k for k in matrix(args, rows) if k.id not in done], args.workers), file=sys.stderr)
        return

    settings = settings_of(args, algo_options)
    try:  # a plan of runs at the package's defaults is only resumed as one
        plan.check_settings({**settings.record(), **({"package_defaults": True} if args.package_defaults else {})})
    except ValueError as e:
        ap.error(f"{e} (another --out)")
    drop_label_free_twins(args, plan)
    keys = matrix(args, rows)
    done = {r["key"] for r in rows}
    where = (f"Ray at {args.address}" if args.address else "a local Ray") if args.ray else f"{args.workers} workers"
    print(f"{len(keys)} runs: {len(done & {k.id for k in keys})} finished before, "
          f"{sum(k.id not in done for k in keys)} to go on {where}", flush=True)
    t0 = time.monotonic()
    # Runs that wait for the stopping rule start once the rows finished here decide it.
    while left := [k for k in matrix(args, rows) if k.id not in {r["key"] for r in rows}]:
        if wait := waiting(left, rows, args):
            print(f"{len(wait)} runs of the n_eff ablation wait for the pre-registered stopping rule (they run "
                  "PAWS with the rule it picks)", flush=True)
        before = len(rows)
        if not (now := [k for k in left if k.id not in wait]):
            break
        run_keys(now, left, rows, args, plan, settings)
        if len(rows) == before:  # nothing finished (the pool stopped): do not start the same runs again
            break
    print(write(rows, args, plan))
    print(f"total {time.monotonic() - t0:.0f}s; wrote {args.out}/results.{{json,md}} and plots")


if __name__ == "__main__":
    main()
