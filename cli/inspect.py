"""`paws inspect`: what a run did, read from its folder (`trainer.learn.inspect`)."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import typer

from cli.common import CliError

inspect_app = typer.Typer(help="Look into a run: where PAWS put its weight, what its curve gives over its first steps.",
                          no_args_is_help=True)


def _each(runs: list[str], read: Callable[[Path], Any], as_json: bool) -> list[Any]:
    """`read` of each run's folder (a run id of the store, or a folder), printed as JSON with
    `--json` (then nothing is returned to print). A folder `read` cannot use is a ValueError
    (`NoWeights`, `NoCurve`), which PawsGroup reports."""
    from storage.runs import RunNotFound
    from trainer.learn.inspect import run_folder

    try:
        found = [read(run_folder(r)) for r in runs]
    except RunNotFound as e:
        raise CliError(str(e)) from None
    if as_json:
        typer.echo(json.dumps([dataclasses.asdict(x) for x in found], indent=2))
        return []
    return found


def _row(name: str, values: list[float]) -> str:
    return f"  {name:<8}" + "".join(f"{100 * v:>8.1f}" for v in values)


@inspect_app.command("weights")
def weights(
    runs: Annotated[list[str], typer.Argument(help="Run ids of the store, or run folders.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """Where each PAWS run put its weight over D.

    The share of the weight (%) by segment start and by behaviour level, beside the data's own
    share, with the run's n_eff and success."""
    from trainer.learn.inspect import weight_shares

    for w in _each(runs, weight_shares, as_json):
        success = "-" if w.success is None else f"{100 * w.success:.1f} %"
        typer.echo(f"{w.run}: {w.algo} on dataset {w.dataset_id}, n_eff {w.n_eff:.0f} of {w.segments} segments "
                   f"({100 * w.n_eff_fraction:.0f} %), stop_on {w.stop_on or '-'}, labels {w.labeller or 'all'}, "
                   f"success {success}")
        for title, split in (("start", w.by_start), ("level", w.by_level)):
            typer.echo(f"  {'by ' + title:<8}" + "".join(f"{g:>8}" for g in split.groups))
            typer.echo(_row("data %", split.data))
            typer.echo(_row("weight %", split.weight))


@inspect_app.command("curve")
def curve(
    runs: Annotated[list[str], typer.Argument(help="Run ids of the store, or run folders.")],
    every: Annotated[int, typer.Option(min=1, help="Summarise up to each multiple of this many steps (default: the "
                                       "CPU preset's policy steps).")] = 20000,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """What each run's evaluation curve gives over its first steps.

    Success (%) and return, each the max of the moving average and the last point, over the
    evaluation points up to each multiple of --every steps and up to the last one: what a run
    stopped there would have reported. For BC and PAWS (a constant learning rate) the first N steps
    of a long run are a run of N steps; for CPL, whose BC phase and warm-up follow the steps, not."""
    from trainer.learn.inspect import curve_cuts

    for c in _each(runs, lambda folder: curve_cuts(folder, every), as_json):
        typer.echo(f"{c.run}: {c.algo} on dataset {c.dataset_id}, evaluated every {c.every} steps to {c.steps} "
                   f"(moving average over {c.window} points)")
        typer.echo(f"  {'first steps':>11} {'success max smoothed':>21} {'last':>6} {'return max smoothed':>20} {'last':>8}")
        for k in c.cuts:
            typer.echo(f"  {k.steps:>11} {100 * k.success_max_smoothed:>21.1f} {100 * k.success_last:>6.0f} "
                       f"{k.return_max_smoothed:>20.1f} {k.return_last:>8.1f}")
