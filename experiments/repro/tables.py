"""The MetaWorld tables of results.md and the page: success per task and algorithm (Table 1), PAWS's
paired leads against the goals, the stopping rules, the n_eff ablation, every seed, the returns
(Table 5), segment against state weights with either advantage model (Tables 3, 6 and 7) and the
datasets' own Table 8."""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from pathlib import Path

from experiments.report import data_digest, mean_2se, signed
from experiments.repro.matrix import MAIN_ALGOS, neff_variant
from experiments.repro.pairing import SUCCESS, complete_seeds, paired_runs, standing, variant_of, variant_pairs
from experiments.repro.paper import (
    PAPER,
    PAPER_RETURN_METHODS,
    PAPER_RETURNS,
    PAPER_TABLE3,
    PAPER_TABLE8,
    PAPER_TABLE67,
    TABLE3_CELLS,
)
from trainer.service.sweep import Plan

STOP_RULE_TEXT = ("PAWS's early stopping: Eq. 3 on the training preferences (`stop=train`) against the "
                  "held-out rule (the runs named `default`: PAWS's default when the matrix was planned, until the "
                  "pre-registered rule below picked Eq. 3), paired by task and seed; success %, the means over the pairs:")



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


def dataset_levels(plan: Plan, tasks: Sequence[str]) -> dict[str, list[dict]]:
    """Each of the plan's `tasks` (sorted) and its dataset's levels, as the dataset's metadata
    measured them on its own episodes (behaviour, episodes, success_rate, mean_return)."""
    from storage import db
    from storage.datasets import get_dataset, load_metadata

    out = {}
    for task, ds_id in sorted(plan.data["datasets"].items()):
        if task in tasks:
            with db.session() as s:
                out[task] = load_metadata(get_dataset(s, ds_id))["levels"]
    return out


def data_table(plan: Plan, rows: list[dict], levels: dict[str, list[dict]]) -> list[str]:
    """The datasets' own Table 8 (each task's levels of `dataset_levels`: their measured success and
    return), and which data each task's runs were trained on: a data folder made again on another
    machine can differ."""
    out = ["| task | level | behaviour | success (%) | mean return |", "| --- | --- | --- | ---: | ---: |"]
    used = []
    for task, task_levels in levels.items():
        ds_id = plan.data["datasets"][task]
        for i, lvl in enumerate(task_levels):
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


def bc_data_lines(rows: list[dict], levels: dict[str, list[dict]], pairs: int) -> list[str]:
    """BC against the data it imitates, per task with BC runs at `pairs`: D's success (its levels'
    measured success, weighted by their episodes), its best level's, and BC's (mean ± 2 SE over the
    seeds that ran) minus D's; beside them the paper's (its Table 8's four levels, which its D holds in
    equal shares, and its BC in Table 1). Last, the means over the tasks of the differences."""
    g = groups(rows)
    out = ["| task | D's success | its best level | BC | seeds | BC minus D's | paper: D's / BC / BC minus D's |",
           "| --- | ---: | ---: | ---: | ---: | ---: | --- |"]
    ours, theirs = [], []
    for task, lv in levels.items():
        if not (runs := g.get((task, "bc", pairs, "default"))):
            continue
        d = sum(x["episodes"] * x["success_rate"] for x in lv) / sum(x["episodes"] for x in lv)
        m, se, n = mean_2se(runs)
        ours.append(100 * (m - d))
        ref = "-"
        if task in PAPER_TABLE8 and pairs in (50, 500):
            pd, pbc = sum(x[2] for x in PAPER_TABLE8[task]) / len(PAPER_TABLE8[task]), PAPER[task]["bc"][pairs == 500]
            theirs.append(pbc - pd)
            ref = f"{pd:.0f} / {pbc} / {signed(pbc - pd, 0)}"
        out.append(f"| {task} | {100 * d:.0f} | {100 * max(x['success_rate'] for x in lv):.0f} | {pct(m, se)} | {n} "
                   f"| {signed(100 * (m - d), 0)} | {ref} |")
    if not ours:
        return []
    ref = f"{signed(sum(theirs) / len(theirs), 0)} ({len(theirs)} task{'s' * (len(theirs) != 1)})" if theirs else "-"
    return [*out, f"| mean over the tasks | | | | | {signed(sum(ours) / len(ours), 0)} | {ref} |"]


def missing_datasets(plan: Plan) -> list[str]:
    """The plan's datasets (`task (id)`) that the current store does not hold: the report reads
    each one's levels and content digest (`data_table`)."""
    from storage import db
    from storage.datasets import list_datasets

    with db.session() as s:
        have = {d.id for d in list_datasets(s)}
    return [f"{task} ({ds_id})" for task, ds_id in sorted(plan.data["datasets"].items()) if ds_id not in have]


# the goals at the main size: PAWS-MLP's lead over each, averaged over the tasks
# Each algorithm's name in the tables (the paper's, where the command line's is an abbreviation)
NAMES = {"paws": "PAWS-MLP", "paws-transformer": "PAWS-Transformer", "paws-state": "PAWS-state",
         "paws-state-transformer": "PAWS-state-Transformer", "bc": "BC", "cpl": "CPL", "cpl-kl": "CPL+KL",
         "piql": "P-IQL", "pt": "PT", "dppo": "DPPO"}


GOALS = (("bc", 20.0), ("paws-state", 10.0), ("cpl", 0.0))
"""PAWS-MLP's lead the issue asks for over these; over every other algorithm of a table it is 0."""


def goals_for(algos: Sequence[str]) -> list[tuple[str, float]]:
    """The goals of a table of `algos`: GOALS' own where the table has them, then +0 over every
    other algorithm but PAWS-MLP (PAWS at least as good as each)."""
    named = dict(GOALS)
    return [(a, g) for a, g in GOALS if a in algos] + [(a, 0.0) for a in algos if a != "paws" and a not in named]


def left_out_line(left_out: list[str]) -> list[str]:
    return ["", "Left out of the pairing, their two runs trained on different data (a data folder made again "
            "on another machine) or one computed in bf16 and the other in fp32: " + ", ".join(left_out) + "."] \
        if left_out else []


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
                left_out.append(f"{NAMES.get(other, other)} seed {s}")
                continue
            leads.append(100 * sum(a[0] - b[0] for a, b in runs) / len(tasks))
        m, se, n = mean_2se(leads)
        if n == 0:
            out.append(f"| {NAMES.get(other, other)} | +{goal:g} | - | 0 | - |")
            continue
        met, spread = "yes" if m >= goal else "no", ""
        if not math.isnan(se):
            side = "above" if m - se >= goal else "below" if m + se < goal else "spans"
            met, spread = f"{met} (interval {side} the goal)", f" ± {se:.1f}"
        out.append(f"| {NAMES.get(other, other)} | +{goal:g} | {signed(m)}{spread} | {n} | {met} |")
    return out + left_out_line(left_out)


def pair_lines(rows: list[dict], tasks: list[str], pairs: int, stand: dict[str, str] | None = None,
               algos: Sequence[str] = MAIN_ALGOS) -> list[str]:
    """While seeds are still being filled in: PAWS minus each goal's algorithm per finished task and
    seed (both runs on one dataset), mean ± 2 SE over those pairs, the tasks they cover and how often
    PAWS is ahead. Nothing once every finished pair is in a seed that `goal_lines` counts (the lead
    over whole seeds then says it all). Not the goal's lead: it weighs the tasks done so far."""
    by = paired_runs(rows, pairs)
    paws_variant = variant_of("paws", stand)
    out = ["| PAWS-MLP minus | task-seed pairs | tasks | mean difference (points, ± 2 SE over the pairs) | "
           "PAWS ahead |", "| --- | ---: | ---: | ---: | ---: |"]
    partial = False
    for other, _ in goals_for(algos):
        diffs, per_seed = [], {}
        for (t, a, v, s), (x, digest) in sorted(by.items()):
            y = by.get((t, other, variant_of(other, stand), s))
            if a != "paws" or v != paws_variant or t not in tasks or y is None or x is None or y[0] is None \
                    or y[1] != digest:
                continue
            diffs.append(100 * (x - y[0]))
            per_seed.setdefault(s, set()).add(t)
        partial = partial or any(len(done) < len(tasks) for done in per_seed.values())
        covered = set().union(*per_seed.values())
        m, se, n = mean_2se(diffs)
        if n:
            spread = "" if math.isnan(se) else f" ± {se:.1f}"
            out.append(f"| {NAMES.get(other, other)} | {n} | {len(covered)} of {len(tasks)} | {signed(m)}{spread} | "
                       f"{sum(d > 0 for d in diffs)} of {n} |")
    return out if partial and len(out) > 2 else []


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
                       f"| {signed(m)}" + ("" if math.isnan(se) else f" ± {se:.1f}") + f" | {ahead} of {n} |")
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
                lead = signed(dm) + ("" if math.isnan(dse) else f" ± {dse:.1f}")
                ahead = f"{sum(d > 0 for d in diffs)} of {dn}"
        out.append(f"| {neff:g} | {pct(m, se)} | {n} | {lead} | {ahead} |")
    return out + left_out_line(left_out) if by_neff else []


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


# Table 3's comparisons, each paired by task and seed: (name, the cell that should lead, the other)
TABLE3_CONTRASTS = (("segment minus state, MLP", "paws", "paws-state"),
                    ("segment minus state, transformer", "paws-transformer", "paws-state-transformer"),
                    ("MLP minus transformer, segment", "paws", "paws-transformer"),
                    ("MLP minus transformer, state", "paws-state", "paws-state-transformer"))


def table3_lines(rows: list[dict], tasks: list[str], pairs: int) -> list[str]:
    """The paper's Tables 6/7 and 3 from the runs of its four cells (segment or state weights, the
    MLP or the transformer advantage model) at `pairs` preferences: each task's success per cell,
    mean ± 2 SE over the seeds that ran (their count in brackets), the paper's per-task cells beside;
    the mean over the tasks on the seeds whole for all four (the paper's Table 3 is over its ten
    tasks); then each contrast paired by task and seed (both runs on one dataset), beside the paper's
    over the same tasks. Nothing without a run of a cell."""
    by = paired_runs(rows, pairs)
    runs = {(t, a, s): x for (t, a, v, s), x in by.items() if v == "default" and a in TABLE3_CELLS and x[0] is not None}
    if not any(t in tasks for t, _, _ in runs):
        return []
    col = 1 if pairs == 500 else 0 if pairs == 50 else None
    head = " | ".join(NAMES[a] for a in TABLE3_CELLS)
    out = [f"| task | {head} | paper {' / '.join(NAMES[a] for a in TABLE3_CELLS)} |",
           "|---|" + "---:|" * len(TABLE3_CELLS) + "---|"]
    for task in tasks:
        cells = []
        for a in TABLE3_CELLS:
            m, se, n = mean_2se([x[0] for (t, b, _), x in runs.items() if t == task and b == a])
            cells.append("-" if n == 0 else f"{pct(m, se)} ({n})")
        paper = PAPER_TABLE67.get(task)
        ref = " / ".join(str(paper[a][col]) for a in TABLE3_CELLS) if paper and col is not None else "-"
        out.append(f"| {task} | " + " | ".join(cells) + f" | {ref} |")
    seeds = sorted(s for s in {s for *_, s in runs} if all((t, a, s) in runs for t in tasks for a in TABLE3_CELLS))
    if seeds:
        means = [100 * sum(mean_2se([runs[(t, a, s)][0] for s in seeds])[0] for t in tasks) / len(tasks)
                 for a in TABLE3_CELLS]
        ref = " / ".join(str(PAPER_TABLE3[a][col]) for a in TABLE3_CELLS) + " (ten tasks)" if col is not None else "-"
        out.append(f"| mean of the tasks, {seeds_text(seeds)} | " + " | ".join(f"{m:.0f}" for m in means)
                   + f" | {ref} |")
    out += ["", "| contrast | task-seed pairs | mean difference (points, ± 2 SE over the pairs) | ahead | "
            "paper (the same tasks) |",
            "| --- | ---: | ---: | ---: | ---: |"]
    for name, a, b in TABLE3_CONTRASTS:
        diffs = [100 * (x[0] - y[0]) for (t, c, s), x in sorted(runs.items())
                 if c == a and t in tasks and (y := runs.get((t, b, s))) is not None and y[1] == x[1]]
        m, se, n = mean_2se(diffs)
        paper = [PAPER_TABLE67[t][a][col] - PAPER_TABLE67[t][b][col] for t in tasks if t in PAPER_TABLE67]
        ref = signed(sum(paper) / len(paper)) if col is not None and len(paper) == len(tasks) else "-"
        out.append(f"| {name} | {n} | " + ("-" if n == 0 else signed(m) + ("" if math.isnan(se) else f" ± {se:.1f}"))
                   + f" | {sum(d > 0 for d in diffs)} of {n} | {ref} |")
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


def seeds_text(seeds: list[int]) -> str:
    return f"seeds {seeds[0]}-{seeds[-1]}" if seeds == list(range(seeds[0], seeds[-1] + 1)) and len(seeds) > 1 \
        else ("seed " if len(seeds) == 1 else "seeds ") + ", ".join(map(str, seeds))


def paws_said(stand: dict[str, str]) -> str:
    """What the tables' PAWS-MLP and PAWS-state are, where the pre-registered rule picked Eq. 3 on
    the training pairs."""
    if variant_of("paws", stand) == "default":
        return ""
    state = ("PAWS-state too" if variant_of("paws-state", stand) != "default" else
             "PAWS-state by the held-out rule until its Eq. 3 runs are in for these seeds")
    return (" (PAWS-MLP stopped by Eq. 3 on the training preferences, the stopping rule that the pre-registered "
            f"rule picked; {state})")
