"""The locomotion tables (the paper's Table 2): each task's return per algorithm, PAWS-MLP's paired
leads per task and whether it is ahead of every other."""

from __future__ import annotations

import argparse
import math

from experiments.report import mean_2se, signed
from experiments.repro.pairing import RETURN, complete_seeds, paired_runs, standing, variant_of
from experiments.repro.paper import PAPER_TABLE2
from experiments.repro.tables import NAMES, groups, left_out_line, paws_said, seed_table


def ret(m: float, se: float) -> str:
    """A return cell: mean, and ± 2 SE where there is one."""
    if m is None or math.isnan(m):
        return "-"
    return f"{m:.0f}" + ("" if math.isnan(se) else f" ± {se:.0f}")


def lead(m: float, se: float) -> str:
    """A lead cell: the signed mean, and ± 2 SE where there is one."""
    return signed(m, 0) + ("" if math.isnan(se) else f" ± {se:.0f}")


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
                    left_out.append(f"{task} {NAMES.get(other, other)} seed {s}")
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
            out.append(f"| {task} | {NAMES.get(other, other)} | {lead(m, se)} | {sum(d > 0 for d in diffs)} of {n} "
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
        behind = [f"{NAMES.get(a, a)} ({lead(m, se)})" for a, (m, se, _) in stats.items() if m < 0]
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
        out.append(f"| {task} | {NAMES.get(algo, algo)} | {pairs} | {variant} | {ret(m, se)} | {ret(lm, lse)} | {n} "
                   f"| {ref} |")
    if by_seed := seed_table(rows, args.tasks, args.algos, args.pairs, stand, RETURN):
        out += ["", f"Every seed's run at {args.pairs} preferences{paws_said(stand)} (return, max of the 8-point "
                "moving average):", "", *by_seed]
    return out
