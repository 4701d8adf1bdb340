"""Which runs a table compares: a task's metric, the runs paired by task and seed on one dataset,
the seeds done for every algorithm, and the pre-registered choice of PAWS's stopping rule that
decides which runs stand for PAWS."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from experiments.report import signed
from trainer.sim.envs import LOCOMOTION_TASKS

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


def run_data(row: dict) -> str | None:
    """What a run must share with another to be paired: its data digest, with `+bf16` where it computed
    in bf16 (`runtime/bf16`; a run without the field is one from before it was kept, in fp32)."""
    digest = row.get("data_digest")
    bf16 = (row.get("summary") or {}).get("runtime/bf16")
    return f"{digest}+bf16" if bf16 and digest is not None else digest


def paired_runs(rows: list[dict], pairs: int, metric: str = SUCCESS) -> dict[tuple, tuple[float, str | None]]:
    """(task, algo, variant, seed) -> (`metric`, `run_data`) of the succeeded runs at `pairs`."""
    return {(r["task"], r["algo"], r["variant"], r["seed"]): ((r.get("summary") or {}).get(metric), run_data(r))
            for r in rows if r["status"] == "succeeded" and r["pairs"] == pairs}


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
    said = ", ".join(f"{signed(d)} at {size}" for size, d in leads.items())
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
    have succeeded for every task and algorithm: the main comparison's whole seeds (none without
    an algorithm)."""
    if not algos:
        return []
    done = {(t, a, s) for (t, a, v, s) in paired_runs(rows, pairs) if v == variant_of(a, stand)}
    return sorted(s for s in {s for *_, s in done} if all((t, a, s) in done for t in tasks for a in algos))
