"""The `paws` command line. Every command that creates something prints its id last.

The trainer's own modules are imported inside the commands that use them: they pull in torch and
MuJoCo, which `paws serve` must not load (the server process stays free of them) and which
`main()` must configure (MUJOCO_GL) before their first import."""

from __future__ import annotations

import json
import logging
import os
import shlex
import signal
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Optional

import click
import typer
from pydantic import ValidationError
from tqdm import tqdm

from cli import studio
from cli.inspect import inspect_app
from storage import db
from storage import labels as store
from storage.arrays import CorruptDataError
from storage.datasets import DatasetNotFound, content_digest, describe, get_dataset, list_datasets, load_metadata
from storage.db import MAX_INTEGER
from storage.export import FORMATS, export, import_export
from storage.labels import NotFound
from storage.runspec import RunSpec

app = typer.Typer(help="PAWS Studio: preference data, labels and PAWS training.",
                  no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False)
dataset_app = typer.Typer(help="Create and inspect behaviour datasets.", no_args_is_help=True)
label_app = typer.Typer(help="Create comparisons and labels.", no_args_is_help=True)
sac_app = typer.Typer(help="Train SAC behaviour policies (checkpoints become behaviour levels).",
                      no_args_is_help=True)
app.add_typer(dataset_app, name="dataset")
app.add_typer(label_app, name="label")
app.add_typer(sac_app, name="behaviour")
app.add_typer(sac_app, name="sac", hidden=True)  # the old name, an alias
app.add_typer(inspect_app, name="inspect")


class CliError(Exception):
    """A user error: printed as one line, exit status 2."""


class _Progress:
    """A progress bar that appears with the first unit of work, so input rejected before any work
    starts prints its one error line and nothing else."""

    def __init__(self, total: int, desc: str):
        self.total, self.desc, self.bar = total, desc, None

    def update(self, n: int) -> None:
        if self.bar is None:
            self.bar = tqdm(total=self.total, desc=self.desc, unit="ep", file=sys.stderr, dynamic_ncols=True)
        self.bar.update(n)

    def __enter__(self) -> _Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.bar is not None:
            self.bar.close()


def _progress(total: int, desc: str) -> tuple[_Progress, Callable[[int], None]]:
    bar = _Progress(total, desc)
    return bar, bar.update


def _emit(obj, as_json: bool, text: str) -> None:
    typer.echo(json.dumps(obj, indent=2, default=str) if as_json else text)


# --- datasets ----------------------------------------------------------------------------------

@dataset_app.command("create")
def dataset_create(
    task: Annotated[str, typer.Option(help="Task name, e.g. door-open-v3 or Hopper-v5.")],
    episodes_per_level: Annotated[int, typer.Option(help="Rollouts per behaviour level.")] = 50,
    segments: Annotated[int, typer.Option(help="Number of segments K to sample.")] = 1000,
    seed: Annotated[int, typer.Option(help="Seed for rollouts and segment sampling.")] = 0,
    segment_len: Annotated[int, typer.Option(help="Segment length T in steps.")] = 64,
    horizon: Annotated[int, typer.Option(help="Episode length in steps.")] = 250,
    behaviour: Annotated[str, typer.Option(
        help="Behaviour levels: checkpoints (four checkpoints of one SAC run shipped for the task, the "
             "paper's kind of data), scripted (the calibrated degraded scripted expert, a quick stand-in) "
             "or auto (checkpoints where the task has them).")] = "auto",
    checkpoint: Annotated[Optional[list[str]], typer.Option(
        help="SAC actor checkpoint to use as a behaviour level instead (repeat, worst first).")] = None,
    workers: Annotated[Optional[int], typer.Option(help="Processes (default: all cores).")] = None,
) -> None:
    """Roll out the behaviour levels, sample segments, write and register a dataset."""
    from trainer.behaviour.datasets import BEHAVIOURS, create_dataset
    from trainer.sim.envs import check_task

    check_task(task)
    if behaviour not in BEHAVIOURS:
        raise CliError(f"unknown behaviour {behaviour!r}; known: {', '.join(BEHAVIOURS)}")
    if checkpoint:
        for c in checkpoint:
            if not Path(c).is_file():
                raise CliError(f"checkpoint {c!r} does not exist")
    n_levels = len(checkpoint) if checkpoint else 4
    bar, tick = _progress(n_levels * episodes_per_level, f"rollouts {task}")
    with bar:
        row = create_dataset(task, episodes_per_level, segments, seed, segment_len=segment_len,
                             horizon=horizon, checkpoints=checkpoint, workers=workers, progress=tick,
                             behaviour=behaviour)

    for lvl in load_metadata(row)["levels"]:
        typer.echo(f"level {lvl['level']}: success {lvl['success_rate']:.0%}  "
                   f"return {lvl['mean_return']:.0f}  ({lvl['episodes']} episodes)")
    typer.echo(f"dataset {row.name}: {row.n_episodes} episodes, {row.n_segments} segments of {row.segment_len}")
    typer.echo(str(row.id))


@dataset_app.command("list")
def dataset_list(as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False) -> None:
    """List registered datasets."""

    with db.session() as s:
        rows = [describe(r) for r in list_datasets(s)]
    text = "\n".join(f"{r['id']:>4}  {r['task']:<20} {r['episodes']:>6} ep {r['segments']:>6} seg  "
                     f"{r['source']:<9} {r['name']}" for r in rows) or "no datasets"
    _emit(rows, as_json, text)


@dataset_app.command("show")
def dataset_show(
    dataset_id: Annotated[int, typer.Argument(help="Dataset id.", min=1, max=MAX_INTEGER)],
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """Show a dataset's metadata, behaviour levels and batches."""

    with db.session() as s:
        row = get_dataset(s, dataset_id)
        d = describe(row, with_metadata=True)
        d["content_digest"] = content_digest(row)
        d["batches"] = [{"id": b.id, "name": b.name, "scheme": b.scheme, "pairs": b.n_pairs,
                         "labels": store.count_labels(s, b.id)}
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
    _emit(d, as_json, "\n".join(lines))


@app.command("calibrate")
def calibrate_cmd(
    task: Annotated[Optional[list[str]], typer.Option(help="Task to calibrate (repeat); default all ten MetaWorld tasks.")] = None,
    episodes: Annotated[int, typer.Option(help="Episodes per grid point of p.")] = 48,
    horizon: Annotated[int, typer.Option(help="Episode length.")] = 250,
    write: Annotated[bool, typer.Option(help="Store the result in trainer/behaviour/calibration.json.")] = False,
) -> None:
    """Measure the degraded expert's success over p and choose p for each quality level."""
    from trainer.behaviour import calibrate as cal
    from trainer.sim.envs import METAWORLD_TASKS, check_task

    tasks = task or list(METAWORLD_TASKS)
    for t in tasks:
        check_task(t)
    table = cal.load_table()
    for t in tasks:
        bar, tick = _progress(len(cal.P_GRID) * episodes, f"calibrate {t}")
        with bar:
            entry = cal.calibrate(t, horizon=horizon, episodes=episodes, progress=tick)
        table[t] = entry
        typer.echo(f"{t}: p_random {entry['p_random']}  success over p {entry['success']}")
    if write:
        cal.CALIBRATION_FILE.write_text(json.dumps(table, indent=1, sort_keys=True) + "\n")
        typer.echo(f"wrote {cal.CALIBRATION_FILE}")


# --- labels ------------------------------------------------------------------------------------

@label_app.command("oracle")
def label_oracle_cmd(
    dataset: Annotated[int, typer.Option(help="Dataset id.", min=1, max=MAX_INTEGER)],
    pairs: Annotated[Optional[int], typer.Option(help="Number of comparisons to create.")] = None,
    teacher: Annotated[str, typer.Option(help="expert (summed expert log-likelihood), advantage (the same centred at each state) "
                                             "or return (summed reward).")] = "expert",
    seed: Annotated[int, typer.Option(help="Seed for pair sampling and noisy answers.", min=0, max=MAX_INTEGER)] = 0,
    scheme: Annotated[str, typer.Option(help="Pairing: sparse (each segment once) or uniform.")] = "sparse",
    batch: Annotated[Optional[int], typer.Option(help="Label an existing batch instead of drawing pairs.",
                                                 min=1, max=MAX_INTEGER)] = None,
    sigma: Annotated[float, typer.Option(help="Std of the Gaussian around the scripted expert.")] = 0.3,
    beta: Annotated[Optional[float], typer.Option(help="Boltzmann rationality (default: deterministic).")] = None,
    mistake_rate: Annotated[float, typer.Option(help="Probability of flipping an answer.")] = 0.0,
    equal_threshold: Annotated[float, typer.Option(help="Score gap at or below which the answer is equal.")] = 0.0,
    checkpoint: Annotated[Optional[str], typer.Option(help="SAC checkpoint to use as the expert.")] = None,
) -> None:
    """Have an oracle teacher label comparisons; re-running adds nothing twice."""
    from trainer.labelling.oracle import label_oracle
    from trainer.labelling.teachers import TeacherConfig

    if (pairs is None) == (batch is None):
        raise CliError("give exactly one of --pairs N (draw new comparisons) or --batch ID")
    if checkpoint and not Path(checkpoint).is_file():
        raise CliError(f"checkpoint {checkpoint!r} does not exist")
    if batch is not None:
        with db.session() as s:
            if store.get_batch(s, batch).dataset_id != dataset:
                raise CliError(f"batch {batch} is not a batch of dataset {dataset}")
    cfg = TeacherConfig(name=teacher, sigma=sigma, beta=beta, mistake_rate=mistake_rate,
                        equal_threshold=equal_threshold, checkpoint=checkpoint)
    r = label_oracle(dataset, pairs or 0, cfg, seed=seed, scheme=scheme, batch_id=batch)
    typer.echo(f"batch {r.batch_id}: {r.comparisons} comparisons, {r.new_labels} new labels by "
               f"{r.labeller}; exact ties {r.ties} ({100 * r.tie_share:.1f} %); batch label counts {r.counts}")
    typer.echo(str(r.batch_id))


# --- export / import ---------------------------------------------------------------------------

@app.command("export")
def export_cmd(
    dataset: Annotated[int, typer.Option(help="Dataset id.")],
    out: Annotated[Path, typer.Option(help="Path to create (must not exist).")],
    format: Annotated[str, typer.Option(help="paws (folder), cpl (.npz) or minari (a Minari datasets folder: "
                                             "the rollouts as episodes, the labels as side files).")] = "paws",
    batch: Annotated[Optional[int], typer.Option(help="Only this batch's labels.")] = None,
) -> None:
    """Export a labelled dataset for other tools."""

    command = shlex.join(["paws", *sys.argv[1:]])
    with db.session() as s:
        if format == "minari":
            # Minari imports gymnasium: only this command loads it (never the server)
            from storage.export_minari import export_minari

            path = export_minari(s, dataset_id=dataset, out=out, batch_id=batch, command=command)
        else:
            if format not in FORMATS:
                raise CliError(f"unknown export format {format!r}; expected one of {', '.join((*FORMATS, 'minari'))}")
            path = export(s, dataset_id=dataset, out=out, fmt=format, batch_id=batch, command=command)
    typer.echo(str(path))


@app.command("import")
def import_cmd(path: Annotated[Path, typer.Argument(help="A `paws` export folder or a `minari` export.")]) -> None:
    """Import a `paws` export (this format version or an older one) or a `minari` export into this
    data folder as a new dataset; the whole export is checked first, and nothing is registered if
    any of it is wrong."""
    from storage.export_minari import find_minari_dataset, import_minari

    with db.session() as s:
        row = import_minari(s, path) if find_minari_dataset(path) is not None else import_export(s, path)
        typer.echo(f"imported {path} as dataset {row.name}")
        typer.echo(str(row.id))


# --- SAC -----------------------------------------------------------------------------------------

@sac_app.command("train")
def sac_train_cmd(
    task: Annotated[str, typer.Option(help="Task name.")],
    steps: Annotated[int, typer.Option(help="Environment steps.")] = 150_000,
    checkpoint_every: Annotated[int, typer.Option(help="Save and evaluate the actor every this many steps.")] = 2_500,
    out: Annotated[Optional[Path], typer.Option(help="Run folder (default: data folder sac/<task>-s<seed>); "
                                                     "a folder with saved state is resumed.")] = None,
    seed: Annotated[int, typer.Option(help="Seed.")] = 0,
    eval_episodes: Annotated[int, typer.Option(help="Stochastic evaluation episodes per checkpoint.")] = 50,
    learning_starts: Annotated[int, typer.Option(help="Random steps before learning.")] = 2_500,
    demo_episodes: Annotated[int, typer.Option(help="Scripted-expert episodes in the demo buffer (MetaWorld).")] = 25,
    confirm_episodes: Annotated[int, typer.Option(
        help="Measure each selected level again over this many fresh episodes and select again until the four "
             "are confirmed in their bands (0: select on the checkpoint evaluations alone).")] = 200,
    ship: Annotated[bool, typer.Option(help="Copy the selected levels to trainer/behaviour/checkpoints/<task>/.")] = False,
    until_levels: Annotated[bool, typer.Option(
        help="Stop before --steps once four levels are found and confirmed (and, on locomotion, the best return "
             "reaches --return-target); a candidate that fails its confirmation lets training go on.")] = True,
    return_target: Annotated[Optional[float], typer.Option(
        help="Locomotion: the best return the run must reach before it stops early (default: the best method's "
             "return in the paper's Table 2: HalfCheetah 1630, Hopper 637, Walker2d 1023).")] = None,
) -> None:
    """Train (or resume) SAC on a task, evaluating checkpoints; then pick four levels, confirm them and
    write manifest.json."""
    from trainer.behaviour.levels import RETURN_TARGETS, LevelsNotFound, levels_found, load_confirmations, write_manifest
    from trainer.behaviour.levels import ship as ship_levels
    from trainer.behaviour.sac import default_folder, train_sac
    from trainer.sim.envs import METAWORLD_TASKS, check_task

    check_task(task)
    if steps < 1 or checkpoint_every < 1:
        raise CliError("--steps and --checkpoint-every must be >= 1")
    if confirm_episodes < 0:
        raise CliError(f"--confirm-episodes must be >= 0, got {confirm_episodes}")
    if return_target is not None and task in METAWORLD_TASKS:
        raise CliError(f"--return-target is for locomotion tasks, not {task}")
    folder = out or default_folder(task, seed)
    target = return_target if return_target is not None else RETURN_TARGETS.get(task)
    stop = levels_found(task, min_episodes=min(eval_episodes, 50), min_step=learning_starts,
                        confirmed=lambda: load_confirmations(folder), return_target=target) if until_levels else None
    command = " ".join(["paws", *sys.argv[1:]])
    while True:
        folder = train_sac(task, steps=steps, checkpoint_every=checkpoint_every, out=folder, seed=seed,
                           learning_starts=learning_starts, eval_episodes=eval_episodes, demo_episodes=demo_episodes,
                           stop=stop)
        try:
            manifest = write_manifest(folder, command, min_episodes=min(eval_episodes, 50),
                                      confirm_episodes=confirm_episodes, report=lambda m: typer.echo(m, err=True))
        except LevelsNotFound as e:
            step = json.loads((folder / "state" / "progress.json").read_text())["step"]
            if stop is not None and step < steps:  # stopped on candidates that failed confirmation
                typer.echo(f"training on from step {step}: {e}", err=True)
                continue
            typer.echo(f"no behaviour levels yet: {e}", err=True)
        else:
            for lvl in manifest["levels"]:
                typer.echo(f"L{lvl['level']}: step {lvl['step']} success {lvl['success_rate']:.2f} "
                           f"return {lvl['mean_return']:.1f} over {lvl['eval_episodes']} episodes ({lvl['path']})")
            if ship:
                typer.echo(f"shipped to {ship_levels(folder)}")
        break
    typer.echo(str(folder))


@app.command("demo")
def demo_cmd(
    task: Annotated[str, typer.Option(help="Task for the demo dataset.")] = "door-open-v3",
    episodes_per_level: Annotated[int, typer.Option(help="Rollouts per behaviour level.")] = 10,
    segments: Annotated[int, typer.Option(help="Segments to sample.")] = 200,
    pairs: Annotated[int, typer.Option(help="Oracle-labelled comparisons.")] = 50,
    human_pairs: Annotated[int, typer.Option(help="Comparisons for you to label in the browser.")] = 20,
    serve: Annotated[bool, typer.Option(help="Start the label page (server and clip worker).")] = True,
    host: Annotated[str, typer.Option(help="Bind address for the label page.")] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="Port (a free one is taken if it is busy).")] = 8000,
) -> None:
    """The main job: a small dataset, an oracle batch and a batch for you to label in the browser.

    The URL of the label page is printed; Ctrl-C stops the server and the worker."""
    from trainer.behaviour.datasets import create_dataset
    from trainer.labelling.oracle import label_oracle
    from trainer.labelling.teachers import TeacherConfig

    with db.session() as s:
        existing = [d for d in list_datasets(s) if d.task == task and d.source == "generated"]
    if existing:
        row = existing[0]
        typer.echo(f"using dataset {row.id} ({row.name})")
    else:
        bar, tick = _progress(4 * episodes_per_level, f"rollouts {task}")
        with bar:
            row = create_dataset(task, episodes_per_level, segments, seed=0, progress=tick)
        typer.echo(f"created dataset {row.id} ({row.name})")
    r = label_oracle(row.id, min(pairs, row.n_segments // 2), TeacherConfig("expert"), seed=0)
    typer.echo(f"batch {r.batch_id}: {r.comparisons} comparisons labelled by {r.labeller}: {r.counts}")
    if not serve:
        typer.echo(str(r.batch_id))
        return
    studio.run_demo(row.id, human_pairs, host, port)


studio.register(app, label_app)  # label batch, annotator, serve, worker


# --- training ----------------------------------------------------------------------------------

run_app = typer.Typer(help="Headless pipelines.", no_args_is_help=True)
app.add_typer(run_app, name="run")


def _train_options(steps: Optional[int], device: Optional[str], threads: Optional[int],
                   option: Optional[list[str]]) -> dict:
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
    if device is not None or threads is not None:
        rt = opts.setdefault("runtime", {})
        if device is not None:
            rt["device"] = device
        if threads is not None:
            rt["threads"] = threads
    return opts


@app.command("train")
def train_cmd(
    dataset: Annotated[int, typer.Option(help="Dataset id.", min=1, max=MAX_INTEGER)],
    algo: Annotated[str, typer.Option(help="paws, paws-transformer, paws-state, bc, cpl, cpl-kl or piql.")] = "paws",
    batch: Annotated[Optional[list[int]], typer.Option(help="Only this batch's labels (repeat for several).",
                                                       min=1, max=MAX_INTEGER)] = None,
    labeller: Annotated[Optional[str], typer.Option(help="Only this labeller's labels.")] = None,
    human: Annotated[bool, typer.Option("--human", help="Only human labels.")] = False,
    min_gold_accuracy: Annotated[Optional[float], typer.Option(
        help="Drop the labels of labellers whose accuracy on the gold pairs of the selected labels is "
             "below this (0 to 1; labellers without gold answers are dropped too); the run folder's "
             "labellers.json records who was kept and dropped.", min=0.0, max=1.0)] = None,
    seed: Annotated[int, typer.Option(help="Seed.", min=0, max=2**31 - 1)] = 0,
    preset: Annotated[str, typer.Option(help="cpu (minutes here) or paper (Table 10 sizes).")] = "cpu",
    steps: Annotated[Optional[int], typer.Option(help="Policy gradient steps.", min=1, max=MAX_INTEGER)] = None,
    device: Annotated[Optional[str], typer.Option(help="auto (cuda when present), cpu or cuda.")] = None,
    threads: Annotated[Optional[int], typer.Option(help="torch CPU threads.")] = None,
    option: Annotated[Optional[list[str]], typer.Option(help="Config override KEY=VALUE, e.g. eval.every=500 (repeat).")] = None,
) -> None:
    """Train a policy in this process (a run in the store, with metrics and checkpoints)."""
    from trainer.service.pipeline import results_table, run_summary
    from trainer.service.train_job import JobLost, create_local_run, run_local

    try:
        several = batch is not None and len(set(batch)) > 1
        spec = RunSpec.make(dataset_id=dataset, algo=algo, seed=seed, preset=preset,
                            batch_id=None if several or not batch else batch[0],
                            batch_ids=list(dict.fromkeys(batch or [])) if several else None,
                            labeller=labeller, human=human, min_gold_accuracy=min_gold_accuracy,
                            options=_train_options(steps, device, threads, option)).to_json()
    except ValidationError as e:
        raise CliError("; ".join(str(err["msg"]).removeprefix("Value error, ") for err in e.errors())) from None
    run_id = create_local_run(spec)  # checks the label selection before anything is trained

    bar = tqdm(total=None, desc=f"train {algo}", unit="step", file=sys.stderr, dynamic_ncols=True)

    def tick(step: int, total: int) -> None:
        bar.total = total
        bar.n = step
        bar.refresh()

    try:
        with bar:
            status = run_local(run_id, progress=tick, echo=True)
    except JobLost as e:  # another process trains the run now: it ends the run, not this one
        raise CliError(str(e)) from None
    typer.echo(results_table([run_summary(run_id)]))
    if status != "succeeded":
        raise CliError(f"run {run_id} {status}: {run_summary(run_id)['error'] or ''}")
    typer.echo(str(run_id))


@run_app.command("oracle-pipeline")
def oracle_pipeline_cmd(
    task: Annotated[str, typer.Option(help="Task name.")],
    pairs: Annotated[int, typer.Option(help="Oracle preferences.")] = 500,
    algo: Annotated[str, typer.Option(help="Algorithm.")] = "paws",
    seed: Annotated[int, typer.Option(help="Seed.")] = 0,
    episodes_per_level: Annotated[int, typer.Option(help="Rollouts per behaviour level.")] = 25,
    segments: Annotated[Optional[int], typer.Option(help="Segments (default max(4 x pairs, 200)).")] = None,
    preset: Annotated[str, typer.Option(help="cpu or paper.")] = "cpu",
    steps: Annotated[Optional[int], typer.Option(help="Policy gradient steps.")] = None,
    device: Annotated[Optional[str], typer.Option(help="auto, cpu or cuda.")] = None,
) -> None:
    """Dataset -> oracle labels -> training -> evaluation, headless; prints the results table."""
    from trainer.service.pipeline import oracle_pipeline, results_table
    from trainer.sim.envs import check_task

    check_task(task)
    row = oracle_pipeline(task, pairs, algo=algo, seed=seed, episodes_per_level=episodes_per_level,
                          segments=segments, preset=preset,
                          options=_train_options(steps, device, None, None))
    typer.echo(results_table([row]))
    if row["status"] != "succeeded":
        raise CliError(f"run {row['id']} {row['status']}: {row['error'] or ''}")
    typer.echo(str(row["id"]))


@run_app.command("active-pipeline")
def active_pipeline_cmd(
    task: Annotated[str, typer.Option(help="Task name.")],
    rounds: Annotated[int, typer.Option(help="Labelling rounds (the first drawn sparsely).", min=1, max=1000)] = 4,
    per_round: Annotated[int, typer.Option(help="Oracle preferences per round.", min=1, max=100_000)] = 50,
    select: Annotated[str, typer.Option(help="How later rounds choose their pairs: uniform, "
                                             "disagreement or entropy.")] = "disagreement",
    members: Annotated[int, typer.Option(help="Ensemble members.")] = 5,
    diversity: Annotated[bool, typer.Option(help="k-center diversity step over segment features.")] = False,
    algo: Annotated[str, typer.Option(help="Algorithm trained on all the rounds' labels.")] = "paws",
    seed: Annotated[int, typer.Option(help="Seed.", min=0, max=2**31 - 1)] = 0,
    dataset: Annotated[Optional[int], typer.Option(help="Use this dataset instead of making one.",
                                                   min=1, max=MAX_INTEGER)] = None,
    episodes_per_level: Annotated[int, typer.Option(help="Rollouts per behaviour level.")] = 25,
    segments: Annotated[Optional[int], typer.Option(help="Segments (default max(4 x all pairs, 200)).")] = None,
    preset: Annotated[str, typer.Option(help="cpu or paper.")] = "cpu",
    steps: Annotated[Optional[int], typer.Option(help="Policy gradient steps.", min=1, max=MAX_INTEGER)] = None,
    device: Annotated[Optional[str], typer.Option(help="auto, cpu or cuda.")] = None,
    threads: Annotated[Optional[int], typer.Option(help="torch CPU threads.")] = None,
) -> None:
    """Rounds of oracle labels, each later round's pairs chosen from the labels before it, then a
    run on all of them; prints the rounds and the results table."""
    from trainer.service.pipeline import active_pipeline, results_table, rounds_table
    from trainer.sim.envs import check_task

    check_task(task)
    try:
        out = active_pipeline(task, rounds, per_round, select, algo=algo, seed=seed, members=members,
                              diversity=diversity, episodes_per_level=episodes_per_level, segments=segments,
                              dataset_id=dataset, preset=preset,
                              options=_train_options(steps, device, threads, None))
    except ValidationError as e:
        raise CliError("; ".join(str(err["msg"]).removeprefix("Value error, ") for err in e.errors())) from None
    typer.echo(rounds_table(out["rounds"]))
    row = out["run"]
    typer.echo(results_table([row]))
    if row["status"] != "succeeded":
        raise CliError(f"run {row['id']} {row['status']}: {row['error'] or ''}")
    typer.echo(str(row["id"]))


def _names(values: Optional[list[str]]) -> list[str]:
    """Repeated or comma-separated option values: `--tasks a,b --tasks c` is a, b, c."""
    return [v for item in values or [] for v in item.split(",") if v]


@app.command("sweep")
def sweep_cmd(
    tasks: Annotated[list[str], typer.Option(help="Tasks (repeat or comma-separate).")],
    algos: Annotated[list[str], typer.Option(help="Algorithms (repeat or comma-separate).")] = ["paws"],  # noqa: B006
    seeds: Annotated[list[str], typer.Option(help="Seeds (repeat or comma-separate).")] = ["0"],  # noqa: B006
    pairs: Annotated[list[str], typer.Option(help="Oracle preferences per run (repeat or comma-separate).")] = ["500"],  # noqa: B006
    name: Annotated[str, typer.Option(help="The sweep's name: its plan is sweeps/<name>/plan.json in the data "
                                           "folder; the same name resumes it.")] = "sweep",
    episodes_per_level: Annotated[int, typer.Option(help="Rollouts per behaviour level of each task's dataset.",
                                                    min=1)] = 25,
    segments: Annotated[int, typer.Option(help="Segments of each task's dataset.", min=1)] = 1000,
    behaviour: Annotated[str, typer.Option(help="Behaviour levels: checkpoints, scripted or auto.")] = "auto",
    horizon: Annotated[Optional[int], typer.Option(help="Episode length of the datasets.", min=1)] = None,
    segment_len: Annotated[Optional[int], typer.Option(help="Segment length T of the datasets.", min=1)] = None,
    preset: Annotated[str, typer.Option(help="cpu or paper.")] = "cpu",
    steps: Annotated[Optional[int], typer.Option(help="Policy gradient steps.", min=1, max=MAX_INTEGER)] = None,
    threads: Annotated[int, typer.Option(help="torch threads a run (the CPUs its Ray task reserves).",
                                         min=1, max=1024)] = 1,
    option: Annotated[Optional[list[str]], typer.Option(help="Config override KEY=VALUE for every run (repeat).")] = None,
    algo_option: Annotated[Optional[list[str]], typer.Option(
        help="Config override ALGO:KEY=VALUE for one algorithm's runs (repeat).")] = None,
    backend: Annotated[str, typer.Option(help="ray, processes or auto (ray when installed).")] = "auto",
    address: Annotated[Optional[str], typer.Option(help="A running Ray cluster (ray://host:10001 or auto); "
                                                        "default: a local Ray started for the sweep.")] = None,
    cpus: Annotated[Optional[int], typer.Option(help="CPUs of the local Ray (default all).", min=1)] = None,
    workers: Annotated[Optional[int], typer.Option(help="Processes without Ray (default all cores).", min=1)] = None,
    max_retries: Annotated[int, typer.Option(help="Ray retries of a run whose worker or node died.",
                                             min=0, max=100)] = 3,
    data: Annotated[str, typer.Option(help="How a run's data reaches a node: shared (every node mounts the data "
                                           "folder at this path) or ship (datasets and run folders travel "
                                           "through Ray's object store).")] = "shared",
    node_data_dir: Annotated[Optional[str], typer.Option(help="With --data ship: the data folder on the nodes "
                                                              "(default their PAWS_DATA_DIR).")] = None,
    node_database_url: Annotated[Optional[str], typer.Option(
        help="The label store's URL as the nodes reach it (default this process's store).")] = None,
) -> None:
    """Train every task x algorithm x seed x preferences run: datasets and oracle labels made (or
    found again), runs as Ray tasks (or local processes); started again, it skips what succeeded
    and resumes the rest. Prints a line per finished run, then the results table."""
    from trainer.service import sweep
    from trainer.service.pipeline import results_table
    from trainer.sim.envs import check_task

    task_names = _names(tasks)
    for t in task_names:
        check_task(t)
    try:
        seed_list = [int(v) for v in _names(seeds)]
        pair_list = [int(v) for v in _names(pairs)]
    except ValueError as e:
        raise CliError(f"--seeds and --pairs take integers: {e}") from None
    if any(v < 0 for v in seed_list) or any(v < 1 for v in pair_list):
        raise CliError("--seeds must be >= 0 and --pairs >= 1")
    per_algo: dict[str, list[str]] = {}
    for item in algo_option or []:
        algo, sep, rest = item.partition(":")
        if not sep or not rest:
            raise CliError(f"--algo-option takes ALGO:KEY=VALUE, got {item!r}")
        per_algo.setdefault(algo, []).append(rest)
    settings = sweep.Settings(
        episodes_per_level=episodes_per_level, segments=segments, behaviour=behaviour, horizon=horizon,
        segment_len=segment_len, preset=preset, options=_train_options(steps, None, None, option),
        algo_options={a: _train_options(None, None, None, o) for a, o in per_algo.items()}, threads=threads)
    keys = sweep.grid(task_names, _names(algos), seed_list, pair_list)
    if max(pair_list) * 2 > segments:
        raise CliError(f"{max(pair_list)} sparse pairs need at least {2 * max(pair_list)} segments, got {segments}")
    try:
        out = sweep.sweep(keys, settings, sweep.Plan(sweep.plan_path(name)), backend=backend, address=address,
                          num_cpus=cpus, workers=workers, max_retries=max_retries, data=data,
                          node_data_dir=node_data_dir, node_database_url=node_database_url,
                          echo=lambda line: typer.echo(line, err=True))
    except ValidationError as e:
        raise CliError("; ".join(str(err["msg"]).removeprefix("Value error, ") for err in e.errors())) from None
    typer.echo(results_table(out["rows"]))
    failed = [r for r in out["rows"] if r["status"] != "succeeded"]
    if failed:
        raise CliError(f"{len(failed)} of {len(out['rows'])} runs did not succeed: "
                       + ", ".join(f"{r['key']} (run {r['id']} {r['status']})" for r in failed))


def _interrupt(_signum: int, _frame: object) -> None:
    raise KeyboardInterrupt


def main() -> None:
    # Off-screen rendering: the backend must be chosen before anything imports mujoco.
    os.environ.setdefault("MUJOCO_GL", "egl")

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    # SIGTERM (docker stop, a service manager) stops as Ctrl-C does: jobs are released, not lost.
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        code = app(standalone_mode=False)  # Ctrl-C comes back as 130 here, not as an exception
    except (CliError, ValueError, FileExistsError, CorruptDataError, DatasetNotFound, NotFound) as e:
        typer.echo(f"error: {e}", err=True)
        sys.exit(2)
    except typer.Exit as e:
        sys.exit(e.exit_code)
    except typer.Abort:
        typer.echo("aborted", err=True)
        sys.exit(130)
    except (click.ClickException, typer.TyperException) as e:  # usage: unknown command, bad value
        message = e.format_message() if hasattr(e, "format_message") else str(e)
        typer.echo(f"error: {message}", err=True)
        sys.exit(2)
    if isinstance(code, int) and code:
        if code == 130:
            typer.echo("interrupted", err=True)
        sys.exit(code)


if __name__ == "__main__":
    main()
