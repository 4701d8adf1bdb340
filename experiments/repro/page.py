"""The reproduction's documents: results.md (or results-VIEW.md) in --out, the plots, and the
results page's blocks (`--page`), each domain's tables in turn."""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
from pathlib import Path

from experiments.report import has_block, mean_2se, run_command, write_block
from experiments.repro.locomotion import ret, return_sections, return_summary
from experiments.repro.matrix import ablation_pairs, matrix, with_label_free_twins
from experiments.repro.pairing import (
    LOCOMOTION,
    by_domain,
    complete_seeds,
    metric_of,
    of_tasks,
    record_verdict,
    standing,
    variant_of,
    verdict,
)
from experiments.repro.paper import PAPER, TABLE3_CELLS
from experiments.repro.plots import plots
from experiments.repro.tables import (
    NAMES,
    STOP_RULE_TEXT,
    bc_data_lines,
    data_table,
    dataset_levels,
    goal_lines,
    goals_for,
    groups,
    main_table,
    neff_lines,
    pair_lines,
    paws_said,
    pct,
    returns_section,
    seed_table,
    seeds_text,
    stops_table,
    table3_lines,
    variant_lines,
)
from trainer.service.sweep import Plan

DEFAULT_VIEW = "repro"
"""The view whose table is results.md, whose page blocks are repro-results / repro-returns and which draws the plots."""
VIEW_NAME = re.compile(r"[a-z0-9]+(-[a-z0-9]+)*")
BC_DATA_TEXT = ("BC against the data it imitates: D's success (its levels' own, measured on D's episodes and "
                "weighted by them), its best level's, and BC's success (max of the 8-point moving average, %, "
                "mean ± 2 SE over the seeds that ran) minus D's; the paper's beside (its Table 8's four levels, in "
                "equal shares in its D, and its BC in Table 1). A BC that matches its data's mixture scores about "
                "D's success, and the max over the moving average reads above a policy's mean:")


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
    elif so_far := seed_table(rows, [t for t in args.tasks if any(r["task"] == t for r in rows)], args.algos,
                              args.pairs, stand):
        out += ["", f"No seed is done for every task and algorithm yet. The runs at {args.pairs} preferences so far"
                f"{paws_said(stand)} (success %, max of the 8-point moving average):", "", *so_far]
    return [*out, *paired_sections(rows, args), *table3_section(rows, args)]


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
        if so_far := pair_lines(rows, args.tasks, args.pairs, stand, args.algos):
            out += ["", "Until every seed is whole, the same differences per finished task and seed (not the goal's "
                    "lead: it weighs only the tasks done so far, and moves as the others join):", "", *so_far]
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


def table3_section(rows: list[dict], args: argparse.Namespace) -> list[str]:
    """The paper's Tables 6/7 and 3 (`table3_lines`) at each size that has runs of its cells, where
    the command runs all four of them."""
    if not all(a in args.algos for a in TABLE3_CELLS):
        return []
    out = []
    for size in sorted({args.pairs, args.few_pairs}, reverse=True):
        if lines := table3_lines(rows, args.tasks, size):
            paper = {500: "Table 7", 50: "Table 6"}.get(size)
            out += ["", f"Segment against state weights, each with the MLP and the transformer advantage model, at "
                    f"{size} preferences (the paper's Table 3 over the tasks{f', {paper} per task' if paper else ''}; "
                    "success %, max of the 8-point moving average, mean ± 2 SE over the seeds that ran, their count "
                    "in brackets; the mean over the tasks on the seeds whole for all four cells), and each contrast "
                    "paired by task and seed:", "", *lines]
    return out


def markdown(rows: list[dict], args: argparse.Namespace, plan: Plan, levels: dict[str, list[dict]]) -> str:
    """results.md: the command, each domain's tables (MetaWorld: success, `success_sections`;
    locomotion: return, `return_sections`), the datasets (their `levels`, of `dataset_levels`) and the
    runs that did not succeed."""
    mw, loco = by_domain(args)
    out = [f"Command: `{run_command('experiments.repro', sys.argv[1:])}`; {sum('twin_of' not in r for r in rows)} runs finished.", ""]
    if mw is not None:
        out += success_sections(of_tasks(rows, mw.tasks) if loco else rows, mw)
    if loco is not None:
        out += ([""] if mw is not None else []) + return_sections(of_tasks(rows, loco.tasks), loco)
    out += ["", "Datasets (Table 8 of our data):", "", *data_table(plan, rows, levels)]
    if mw is not None and (bc := bc_section(rows, mw, levels)):
        out += ["", *bc]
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


def bc_section(rows: list[dict], args: argparse.Namespace, levels: dict[str, list[dict]]) -> list[str]:
    """BC against its data on the MetaWorld tasks of `args` (`bc_data_lines`; `levels` of
    `dataset_levels`), where BC ran; else nothing."""
    if "bc" not in args.algos:
        return []
    lines = bc_data_lines(of_tasks(rows, args.tasks), {t: v for t, v in levels.items() if t in args.tasks}, args.pairs)
    return [BC_DATA_TEXT, "", *lines] if lines else []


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
    out = [*([f"{', '.join(NAMES.get(a, a) for a in twins)} at {args.few_pairs} preferences: the runs at {args.pairs} (they read no "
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
        out.append(f"| {task} | {NAMES.get(algo, algo)} | {pairs} | {variant} | {pct(m, se)} | {pct(lm, lse)} | {n} "
                   f"| {ref} |")
    # averages over tasks at 500 preferences (each task's seed mean, then the mean over tasks)
    out += ["", f"Average over tasks at {args.pairs} preferences (the expert oracle's labels, and each other "
            "oracle's; BC reads no labels):", "",
            "| algorithm | oracle | tasks | success | paper (same tasks) |",
            "| --- | --- | ---: | ---: | ---: |"] if args.algos else []
    for variant in ["default", *(f"oracle={t}" for t in args.teachers)]:
        for algo in args.algos:
            per_task = {t: mean_2se(v)[0] for (t, a, p, var), v in g.items()
                        if a == algo and p == args.pairs and var == variant}
            if per_task:
                paper = [PAPER[t][algo][1] for t in per_task if algo in PAPER.get(t, {})]
                ref = ("-" if len(paper) != len(per_task) or args.pairs != 500 or variant != "default"
                       else f"{sum(paper) / len(paper):.0f}")
                oracle = variant.removeprefix("oracle=") if variant != "default" else "expert"
                out.append(f"| {NAMES.get(algo, algo)} | {oracle} | {len(per_task)} | "
                           f"{100 * sum(per_task.values()) / len(per_task):.0f} | {ref} |")
    out += paired_sections(rows, args) + table3_section(rows, args)
    if by_seed := seed_table(rows, args.tasks, args.algos, args.pairs, stand):
        out += ["", f"Every seed's run at {args.pairs} preferences{paws_said(stand)} (success %, max of the 8-point "
                "moving average):", "", *by_seed]
    if stops := stops_table(rows, args.tasks, getattr(args, "package_defaults", False)):
        out += ["", "PAWS-MLP run by run under each stopping rule: the advantage model it kept (its training step, "
                "its accuracy on the training and the held-out preferences) and the policy's success:", "", *stops]
    return out + returns_section(rows, args)


def write(rows: list[dict], args: argparse.Namespace, plan: Plan, save_rows: bool = True) -> str:
    """results.json (unless only reporting: a running reproduction may be adding a row), and of the
    view's own runs (those of its matrix) results.md, the plots and, with `--page`, the results
    page's block."""
    if save_rows:
        tmp = args.out / "results.json.tmp"
        tmp.write_text(json.dumps(rows, indent=1, default=str))
        os.replace(tmp, args.out / "results.json")
    mine = {k.id for k in matrix(args, rows)}  # a view's documents are of its own runs
    shown = with_label_free_twins([r for r in rows if r["key"] in mine], args)
    record_verdict(shown, args)
    levels = dataset_levels(plan, args.tasks)  # read once: the datasets' metadata files
    md = markdown(shown, args, plan, levels)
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
            if has_block(args.page, f"{view}-bc-data"):
                write_block(args.page, f"{view}-bc-data", "\n".join(bc_section(shown, mw, levels)) or "No BC run has finished yet.")
    return md
