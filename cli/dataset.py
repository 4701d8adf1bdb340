"""`paws dataset create | list | show`: behaviour datasets."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Optional

import typer

from cli import options as opt
from cli.common import CliError, emit, progress
from storage import db
from storage import labels as store
from storage.datasets import content_digest, describe, get_dataset, list_datasets, load_metadata
from storage.models import row_id

app = typer.Typer(help="Create and inspect behaviour datasets.", no_args_is_help=True)


@app.command("create")
def dataset_create(
    task: Annotated[str, typer.Option(help="Task name, e.g. door-open-v3 or Hopper-v5.")],
    episodes_per_level: Annotated[int, opt.episodes_per_level()] = 50,
    segments: Annotated[int, opt.segments()] = 1000,
    seed: Annotated[int, opt.seed("Seed for rollouts and segment sampling.")] = 0,
    segment_len: Annotated[int, opt.count("Segment length T in steps.")] = 64,
    horizon: Annotated[int, opt.count("Episode length in steps.")] = 250,
    behaviour: Annotated[str, typer.Option(
        help="Behaviour levels: checkpoints (four checkpoints of one SAC run shipped for the task, the "
             "paper's kind of data), scripted (the calibrated degraded scripted expert, a quick stand-in) "
             "or auto (checkpoints where the task has them).")] = "auto",
    checkpoint: Annotated[Optional[list[str]], typer.Option(
        help="SAC actor checkpoint to use as a behaviour level instead (repeat, worst first).")] = None,
    workers: Annotated[Optional[int], opt.processes("Processes (default: all cores).")] = None,
) -> None:
    """Roll out the behaviour levels, sample segments, write and register a dataset."""
    from trainer.behaviour.datasets import BEHAVIOURS, create_dataset
    from trainer.sim.envs import check_task

    check_task(task)
    if behaviour not in BEHAVIOURS:
        raise CliError(f"unknown behaviour {behaviour!r}; known: {', '.join(BEHAVIOURS)}")
    for c in checkpoint or []:
        if not Path(c).is_file():
            raise CliError(f"checkpoint {c!r} does not exist")
    n_levels = len(checkpoint) if checkpoint else 4
    bar, tick = progress(n_levels * episodes_per_level, f"rollouts {task}")
    with bar:
        row = create_dataset(task, episodes_per_level, segments, seed, segment_len=segment_len,
                             horizon=horizon, checkpoints=checkpoint, workers=workers, progress=tick,
                             behaviour=behaviour)

    for lvl in load_metadata(row)["levels"]:
        typer.echo(f"level {lvl['level']}: success {lvl['success_rate']:.0%}  "
                   f"return {lvl['mean_return']:.0f}  ({lvl['episodes']} episodes)")
    typer.echo(f"dataset {row.name}: {row.n_episodes} episodes, {row.n_segments} segments of {row.segment_len}")
    typer.echo(str(row.id))


@app.command("list")
def dataset_list(as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False) -> None:
    """List registered datasets."""
    with db.session() as s:
        rows = [describe(r) for r in list_datasets(s)]
    text = "\n".join(f"{r['id']:>4}  {r['task']:<20} {r['episodes']:>6} ep {r['segments']:>6} seg  "
                     f"{r['source']:<9} {r['name']}" for r in rows) or "no datasets"
    emit(rows, as_json, text)


@app.command("show")
def dataset_show(
    dataset_id: Annotated[int, opt.id_argument("Dataset id.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """Show a dataset's metadata, behaviour levels and batches."""
    with db.session() as s:
        row = get_dataset(s, dataset_id)
        d = describe(row, with_metadata=True)
        d["content_digest"] = content_digest(row)
        d["batches"] = [{"id": b.id, "name": b.name, "scheme": b.scheme, "pairs": b.n_pairs,
                         "labels": store.count_labels(s, row_id(b))}
                        for b in store.list_batches(s, dataset_id)]
    m = d["metadata"]
    lines = [f"dataset {d['id']}: {d['name']}", f"  task {d['task']}, horizon {d['horizon']}, "
             f"{d['episodes']} episodes, {d['segments']} segments of {d['segment_len']} steps",
             f"  levels ({m.get('levels_source', m.get('generator'))}):"]
    for lvl in m.get("levels", []):
        lines.append(f"    {lvl['level']}: {json.dumps(lvl['behaviour'])} success "
                     f"{lvl['success_rate']:.0%} return {lvl['mean_return']:.0f}")
    for b in d["batches"]:
        lines.append(f"  batch {b['id']} {b['name']}: {b['pairs']} pairs, labels {b['labels']}")
    lines.append(f"  git {m.get('git_revision', 'unknown')}, created {d['created_at']}")
    lines.append(f"  content digest {d['content_digest']} (equal exactly when two datasets' arrays are)")
    emit(d, as_json, "\n".join(lines))


def register(root: typer.Typer) -> None:
    root.add_typer(app, name="dataset")
