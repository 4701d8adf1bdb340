"""`paws train` (a run in this process) and `paws run oracle-pipeline | active-pipeline` (headless
pipelines from a task to a trained, evaluated policy)."""

from __future__ import annotations

import json
import sys
from typing import Annotated, Optional

import typer
from tqdm import tqdm

from cli import options as opt
from cli.common import CliError, check_run
from storage import db
from storage.datasets import check_arrays, get_dataset
from storage.runspec import ALGO_NAMES, DEVICE, RunSpec

run_app = typer.Typer(help="Headless pipelines.", no_args_is_help=True)


def train_options(steps: Optional[int], device: Optional[str], threads: Optional[int],
                  option: Optional[list[str]]) -> dict:
    """A run's config overrides from `--option KEY=VALUE` (dots for nesting, values read as JSON
    where they are JSON) and the shortcuts --steps, --device and --threads."""
    opts: dict = {}
    for item in option or []:
        key, sep, raw = item.partition("=")
        if not sep:
            raise CliError(f"--option takes KEY=VALUE (dots for nesting), got {item!r}")
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        node = opts
        *parents, leaf = key.split(".")
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = value
    if steps is not None:
        opts["steps"] = steps
    if device is not None and not DEVICE.fullmatch(device):
        raise CliError(f"--device takes auto, cpu, cuda or cuda:N, got {device!r}")
    if device is not None or threads is not None:
        rt = opts.setdefault("runtime", {})
        if device is not None:
            rt["device"] = device
        if threads is not None:
            rt["threads"] = threads
    return opts


def train_cmd(
    dataset: Annotated[int, opt.dataset()],
    algo: Annotated[str, typer.Option(help=", ".join(ALGO_NAMES[:-1]) + f" or {ALGO_NAMES[-1]}.")] = "paws",
    batch: Annotated[Optional[list[int]], opt.id_option("Only this batch's labels (repeat for several).")] = None,
    labeller: Annotated[Optional[str], typer.Option(help="Only this labeller's labels.")] = None,
    human: Annotated[bool, typer.Option("--human", help="Only human labels.")] = False,
    min_gold_accuracy: Annotated[Optional[float], opt.share(
        "Drop the labels of labellers whose accuracy on the gold pairs of the selected labels is "
        "below this (0 to 1; labellers without gold answers are dropped too); the run folder's "
        "labellers.json records who was kept and dropped.")] = None,
    seed: Annotated[int, opt.seed()] = 0,
    preset: Annotated[str, opt.preset()] = "cpu",
    steps: Annotated[Optional[int], opt.steps()] = None,
    device: Annotated[Optional[str], opt.device()] = None,
    threads: Annotated[Optional[int], opt.threads()] = None,
    option: Annotated[Optional[list[str]], typer.Option(help="Config override KEY=VALUE, e.g. eval.every=500 (repeat).")] = None,
) -> None:
    """Train a policy in this process (a run in the store, with metrics and checkpoints)."""
    from trainer.service.pipeline import results_table, run_summary
    from trainer.service.train_job import JobLost, create_local_run, run_local

    several = batch is not None and len(set(batch)) > 1
    spec = RunSpec.make(dataset_id=dataset, algo=algo, seed=seed, preset=preset,
                        batch_id=None if several or not batch else batch[0],
                        batch_ids=list(dict.fromkeys(batch or [])) if several else None,
                        labeller=labeller, human=human, min_gold_accuracy=min_gold_accuracy,
                        options=train_options(steps, device, threads, option)).to_json()
    with db.session() as s:
        check_arrays(get_dataset(s, dataset))  # a missing or corrupt dataset gets no run
    if device is not None and device.startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            raise CliError(f"--device {device}: no CUDA device is present")
    run_id = create_local_run(spec)  # checks the label selection before anything is trained

    bar = tqdm(total=None, desc=f"train {algo}", unit="step", file=sys.stderr, dynamic_ncols=True)

    def tick(step: int, total: int) -> None:
        bar.total = total
        bar.n = step
        bar.refresh()

    try:
        with bar:
            run_local(run_id, progress=tick, echo=True)
    except JobLost as e:  # another process trains the run now: it ends the run, not this one
        raise CliError(str(e)) from None
    row = run_summary(run_id)
    typer.echo(results_table([row]))
    check_run(row)
    typer.echo(str(run_id))


@run_app.command("oracle-pipeline")
def oracle_pipeline_cmd(
    task: Annotated[str, typer.Option(help="Task name.")],
    pairs: Annotated[int, opt.pairs("Oracle preferences.")] = 500,
    algo: Annotated[str, typer.Option(help="Algorithm.")] = "paws",
    seed: Annotated[int, opt.seed()] = 0,
    episodes_per_level: Annotated[int, opt.episodes_per_level()] = 25,
    segments: Annotated[Optional[int], opt.segments("Segments (default max(4 x pairs, 200)).")] = None,
    preset: Annotated[str, opt.preset("cpu or paper.")] = "cpu",
    steps: Annotated[Optional[int], opt.steps()] = None,
    device: Annotated[Optional[str], opt.device("auto, cpu or cuda.")] = None,
) -> None:
    """Dataset -> oracle labels -> training -> evaluation, headless; prints the results table."""
    from trainer.service.pipeline import oracle_pipeline, results_table
    from trainer.sim.envs import check_task

    check_task(task)
    row = oracle_pipeline(task, pairs, algo=algo, seed=seed, episodes_per_level=episodes_per_level,
                          segments=segments, preset=preset,
                          options=train_options(steps, device, None, None))
    typer.echo(results_table([row]))
    check_run(row)
    typer.echo(str(row["id"]))


@run_app.command("active-pipeline")
def active_pipeline_cmd(
    task: Annotated[str, typer.Option(help="Task name.")],
    rounds: Annotated[int, typer.Option(help="Labelling rounds (the first drawn sparsely).", min=1, max=1000)] = 4,
    per_round: Annotated[int, opt.pairs("Oracle preferences per round.")] = 50,
    select: Annotated[str, typer.Option(help="How later rounds choose their pairs: uniform, "
                                             "disagreement or entropy.")] = "disagreement",
    members: Annotated[int, typer.Option(help="Ensemble members.")] = 5,
    diversity: Annotated[bool, typer.Option(help="k-center diversity step over segment features.")] = False,
    algo: Annotated[str, typer.Option(help="Algorithm trained on all the rounds' labels.")] = "paws",
    seed: Annotated[int, opt.seed()] = 0,
    dataset: Annotated[Optional[int], opt.dataset("Use this dataset instead of making one.")] = None,
    episodes_per_level: Annotated[int, opt.episodes_per_level()] = 25,
    segments: Annotated[Optional[int], opt.segments("Segments (default max(4 x all pairs, 200)).")] = None,
    preset: Annotated[str, opt.preset("cpu or paper.")] = "cpu",
    steps: Annotated[Optional[int], opt.steps()] = None,
    device: Annotated[Optional[str], opt.device("auto, cpu or cuda.")] = None,
    threads: Annotated[Optional[int], opt.threads()] = None,
) -> None:
    """Rounds of oracle labels, each later round's pairs chosen from the labels before it, then a
    run on all of them; prints the rounds and the results table."""
    from trainer.service.pipeline import active_pipeline, results_table, rounds_table
    from trainer.sim.envs import check_task

    check_task(task)
    out = active_pipeline(task, rounds, per_round, select, algo=algo, seed=seed, members=members,
                          diversity=diversity, episodes_per_level=episodes_per_level, segments=segments,
                          dataset_id=dataset, preset=preset,
                          options=train_options(steps, device, threads, None))
    typer.echo(rounds_table(out["rounds"]))
    row = out["run"]
    typer.echo(results_table([row]))
    check_run(row)
    typer.echo(str(row["id"]))


def register(root: typer.Typer) -> None:
    root.command("train")(train_cmd)
    root.add_typer(run_app, name="run")
