"""`paws compare`: every chosen algorithm trained on the same labels over several seeds, through
the worker queue as `POST /api/comparisons` does, and the table that compares them
(`storage.comparisons`)."""

from __future__ import annotations

import json
import math
import time
from typing import Annotated, Any, Optional

import typer

from cli.train import train_options
from storage import comparisons as cmp
from storage import db
from storage.db import MAX_INTEGER
from storage.models import row_id
from storage.runspec import ALGO_NAMES


def _pm(mean: Optional[float], se: Optional[float], scale: float, digits: int) -> str:
    if mean is None:
        return "-"
    return f"{scale * mean:.{digits}f}" + ("" if se is None else f" ± {scale * se:.{digits}f}")


def table_text(d: dict[str, Any]) -> str:
    """The comparison as text: status and runs, then success (%) and return per algorithm, mean ±
    2 SE over the seeds in, then PAWS's lead over each, paired by seed."""
    r = d["runs"]
    lines = [f"comparison {d['id']} on dataset {d['dataset_id']} ({d['task']}): {d['status']}; runs done "
             f"{r['done']}, running {r['running']}, queued {r['queued']}, failed {r['failed']}, "
             f"cancelled {r['cancelled']}",
             "success: max of the 8-point moving average of the evaluation curve (%); mean ± 2 SE over seeds",
             "",
             f"{'algo':<17} {'seeds':>5}  {'success %':>15}  {'return':>17}"]
    for row in d["table"]:
        lines.append(f"{row['algo']:<17} {row['seeds']:>5}  {_pm(row['success_mean'], row['success_2se'], 100, 1):>15}"
                     f"  {_pm(row['return_mean'], row['return_2se'], 1, 1):>17}")
    if d["leads"]:
        lines += ["", f"{'paws minus':<17} {'seeds':>5}  {'success points':>15}  {'return':>17}  ahead"]
        for row in d["leads"]:
            lines.append(f"{row['algo']:<17} {row['seeds']:>5}  "
                         f"{_pm(row['success_lead_mean'], row['success_lead_2se'], 100, 1):>15}  "
                         f"{_pm(row['return_lead_mean'], row['return_lead_2se'], 1, 1):>17}  "
                         f"{row['ahead']}/{row['seeds']}")
    return "\n".join(lines)


def _describe(comparison_id: int) -> dict[str, Any]:
    with db.session() as s:
        try:
            row = cmp.get_comparison(s, comparison_id)
        except cmp.ComparisonNotFound as e:
            raise ValueError(str(e)) from None
        return cmp.describe(s, row)


def _wait(comparison_id: int, poll_s: float) -> dict[str, Any]:
    """Poll until every run of the comparison has ended, with a line on stderr as the counts change."""
    seen = None
    while True:
        d = _describe(comparison_id)
        counts = d["runs"]
        if counts != seen:
            typer.echo(f"comparison {comparison_id}: " + ", ".join(f"{k} {v}" for k, v in counts.items()), err=True)
            seen = counts
        if d["status"] in ("done", "cancelled"):
            return d
        time.sleep(poll_s)


def compare_cmd(
    dataset: Annotated[Optional[int], typer.Option(help="Dataset id.", min=1, max=MAX_INTEGER)] = None,
    batch: Annotated[Optional[list[int]], typer.Option(help="Only this batch's labels (repeat for several).",
                                                       min=1, max=MAX_INTEGER)] = None,
    labeller: Annotated[Optional[str], typer.Option(help="Only this labeller's labels.")] = None,
    human: Annotated[bool, typer.Option("--human", help="Only human labels.")] = False,
    min_gold_accuracy: Annotated[Optional[float], typer.Option(
        help="Only labels of labellers whose gold accuracy on the selected labels is at least this (0 to 1).",
        min=0.0, max=1.0)] = None,
    algos: Annotated[Optional[list[str]], typer.Option(
        help="Algorithms, comma-separated or repeated (of " + ", ".join(ALGO_NAMES) + "); default: every "
             "registered one but PAWS's variants.")] = None,
    seeds: Annotated[int, typer.Option(help="Seeds 0 .. N-1.", min=1, max=100)] = cmp.DEFAULT_SEEDS,
    preset: Annotated[str, typer.Option(help="cpu (minutes here) or paper (Table 10 sizes).")] = "cpu",
    steps: Annotated[Optional[int], typer.Option(help="Policy gradient steps of every run.", min=1,
                                                 max=MAX_INTEGER)] = None,
    option: Annotated[Optional[list[str]], typer.Option(
        help="Config override KEY=VALUE for every run, e.g. eval.every=500 (repeat).")] = None,
    algo_option: Annotated[Optional[list[str]], typer.Option(
        help="Config override ALGO:KEY=VALUE for one algorithm's runs, e.g. paws:adv_max_steps=500 (repeat).")] = None,
    videos: Annotated[int, typer.Option(help="Evaluation episodes of each succeeded run's policy a worker films "
                                              "(GET /api/runs/{id}/videos); 0: none.", min=0, max=10)] = 2,
    wait: Annotated[bool, typer.Option(help="Wait for the runs and print the table (--no-wait: print the id "
                                            "and return).")] = True,
    work: Annotated[bool, typer.Option(help="While waiting, this process also runs the queue's train and video "
                                            "jobs (as `paws worker --kind train --kind video`) until it is empty.")] = False,
    show: Annotated[Optional[int], typer.Option(help="Show (and with --wait, wait for) this comparison instead "
                                                     "of making one.", min=1, max=MAX_INTEGER)] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the comparison as JSON.")] = False,
    poll: Annotated[float, typer.Option(help="Seconds between looks at the runs.", min=0.05, max=3600.0)] = 2.0,
) -> None:
    """Train every chosen algorithm on the same labels over several seeds (one queued run per
    algorithm and seed, trained by `paws worker`) and print the table: success and return (max of
    the 8-point moving average) as mean ± 2 SE over seeds, and PAWS's lead over each, paired by seed.
    Prints the comparison's id last."""
    if show is None:
        if dataset is None:
            raise ValueError("--dataset is needed to make a comparison (or --show ID to see one)")
        comparison_id = _create(dataset, batch, labeller, human, min_gold_accuracy, algos, seeds, preset,
                                train_options(steps, None, None, option), algo_option, videos)
        typer.echo(f"comparison {comparison_id} queued", err=True)
    else:
        comparison_id = show
        _describe(show)  # an unknown id is an error at once
    if wait and work:
        from trainer.service.worker import run_worker

        run_worker(kinds=["train", "video"], once=True, poll_s=poll)
    d = _wait(comparison_id, poll) if wait else _describe(comparison_id)
    typer.echo(json.dumps(d, indent=2) if as_json else table_text(d))
    typer.echo(str(comparison_id))


def _create(dataset: int, batch: Optional[list[int]], labeller: Optional[str], human: bool,
            min_gold_accuracy: Optional[float], algos: Optional[list[str]], seeds: int, preset: str,
            options: dict[str, Any], algo_option: Optional[list[str]], videos: int) -> int:
    names = [a for item in algos or [] for a in item.split(",") if a] or cmp.default_algos()
    per_algo: dict[str, dict[str, Any]] = {}
    for item in algo_option or []:
        algo, sep, rest = item.partition(":")
        if not sep:
            raise ValueError(f"--algo-option takes ALGO:KEY=VALUE, got {item!r}")
        per_algo[algo] = cmp.merged(per_algo.get(algo, {}), train_options(None, None, None, [rest]))
    batches = list(dict.fromkeys(batch or []))
    labels: dict[str, Any] = {}
    if len(batches) == 1:
        labels["batch_id"] = batches[0]
    elif batches:
        labels["batch_ids"] = batches
    if labeller is not None:
        labels["labeller"] = labeller
    if human:
        labels["human"] = True
    if min_gold_accuracy is not None and math.isfinite(min_gold_accuracy):
        labels["min_gold_accuracy"] = min_gold_accuracy
    seed_list = list(range(seeds))
    specs = cmp.run_specs(dataset_id=dataset, labels=labels, algos=names, seeds=seed_list, preset=preset,
                          options=options, algo_options=per_algo)
    request = {"labels": labels, "algos": names, "seeds": seed_list, "preset": preset, "options": options,
               "algo_options": per_algo, "videos": videos}
    with db.session() as s:
        row, _ = cmp.queue_comparison(s, specs, request=request, videos=videos)
        return row_id(row)


def register(root: typer.Typer) -> None:
    root.command("compare")(compare_cmd)

