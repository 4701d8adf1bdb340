"""`paws sweep`: every task x algorithm x seed x preferences run, on Ray or local processes."""

from __future__ import annotations

from typing import Annotated, Optional

import typer

from cli import options as opt
from cli.common import CliError, integers, names
from cli.options import SEED_MAX
from cli.train import train_options
from storage.batchspec import MAX_PAIRS


def sweep_cmd(
    tasks: Annotated[list[str], typer.Option(help="Tasks (repeat or comma-separate).")],
    algos: Annotated[list[str], typer.Option(help="Algorithms (repeat or comma-separate).")] = ["paws"],  # noqa: B006
    seeds: Annotated[list[str], typer.Option(help="Seeds (repeat or comma-separate).")] = ["0"],  # noqa: B006
    pairs: Annotated[list[str], typer.Option(help="Oracle preferences per run (repeat or comma-separate).")] = ["500"],  # noqa: B006
    name: Annotated[str, typer.Option(help="The sweep's name: its plan is sweeps/<name>/plan.json in the data "
                                           "folder; the same name resumes it.")] = "sweep",
    episodes_per_level: Annotated[int, opt.episodes_per_level("Rollouts per behaviour level of each task's dataset.")] = 25,
    segments: Annotated[int, opt.segments("Segments of each task's dataset.")] = 1000,
    behaviour: Annotated[str, typer.Option(help="Behaviour levels: checkpoints, scripted or auto.")] = "auto",
    horizon: Annotated[Optional[int], opt.count("Episode length of the datasets.")] = None,
    segment_len: Annotated[Optional[int], opt.count("Segment length T of the datasets.")] = None,
    preset: Annotated[str, opt.preset("cpu or paper.")] = "cpu",
    steps: Annotated[Optional[int], opt.steps()] = None,
    threads: Annotated[int, opt.threads("torch threads a run (the CPUs its Ray task reserves).")] = 1,
    option: Annotated[Optional[list[str]], typer.Option(help="Config override KEY=VALUE for every run (repeat).")] = None,
    algo_option: Annotated[Optional[list[str]], typer.Option(
        help="Config override ALGO:KEY=VALUE for one algorithm's runs (repeat).")] = None,
    backend: Annotated[str, typer.Option(help="ray, processes or auto (ray when installed).")] = "auto",
    address: Annotated[Optional[str], typer.Option(help="A running Ray cluster (ray://host:10001 or auto); "
                                                        "default: a local Ray started for the sweep.")] = None,
    cpus: Annotated[Optional[int], opt.processes("CPUs of the local Ray (default all).")] = None,
    workers: Annotated[Optional[int], opt.processes("Processes without Ray (default all cores).")] = None,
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

    task_names = names(tasks)
    for t in task_names:
        check_task(t)
    seed_list = integers(seeds, "--seeds", 0, SEED_MAX)
    pair_list = integers(pairs, "--pairs", 1, MAX_PAIRS)
    # (not `option`: that is the --option list, read again below)
    for flag, given in (("--tasks", task_names), ("--algos", names(algos)), ("--seeds", seed_list),
                        ("--pairs", pair_list)):
        if not given:
            raise CliError(f"{flag} names none; give at least one")
    per_algo: dict[str, list[str]] = {}
    for item in algo_option or []:
        algo, sep, rest = item.partition(":")
        if not sep or not rest:
            raise CliError(f"--algo-option takes ALGO:KEY=VALUE, got {item!r}")
        per_algo.setdefault(algo, []).append(rest)
    settings = sweep.Settings(
        episodes_per_level=episodes_per_level, segments=segments, behaviour=behaviour, horizon=horizon,
        segment_len=segment_len, preset=preset, options=train_options(steps, None, None, option),
        algo_options={a: train_options(None, None, None, o) for a, o in per_algo.items()}, threads=threads)
    keys = sweep.grid(task_names, names(algos), seed_list, pair_list)
    if max(pair_list) * 2 > segments:
        raise CliError(f"{max(pair_list)} sparse pairs need at least {2 * max(pair_list)} segments, got {segments}")
    out = sweep.sweep(keys, settings, sweep.Plan(sweep.plan_path(name)), backend=backend, address=address,
                      num_cpus=cpus, workers=workers, max_retries=max_retries, data=data,
                      node_data_dir=node_data_dir, node_database_url=node_database_url,
                      echo=lambda line: typer.echo(line, err=True))
    typer.echo(results_table(out["rows"]))
    failed = [r for r in out["rows"] if r["status"] != "succeeded"]
    if failed:
        raise CliError(f"{len(failed)} of {len(out['rows'])} runs did not succeed: "
                       + ", ".join(f"{r['key']} (run {r['id']} {r['status']})" for r in failed))


def register(root: typer.Typer) -> None:
    root.command("sweep")(sweep_cmd)
