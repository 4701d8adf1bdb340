"""The reproduction's runs: every key in the order they start (`matrix`), each algorithm's options,
the label-free algorithms' runs at the few pairs (their runs at the main size), and per-algorithm
overrides (`--algo-option`)."""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence

from experiments.repro.pairing import paws_rule
from trainer.service.sweep import Plan, RunKey

MAIN_ALGOS = ("paws", "paws-state", "bc", "cpl", "piql")
NEFF_GRID = (0.02, 0.05, 0.1, 0.3, 0.5)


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
