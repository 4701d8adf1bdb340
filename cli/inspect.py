"""`paws inspect`: what a run did, read from its folder (`trainer.learn.inspect`)."""

from __future__ import annotations

import dataclasses
import json
from typing import Annotated

import typer

from cli.common import CliError

inspect_app = typer.Typer(help="Look into a run: where PAWS put its weight.", no_args_is_help=True)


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
    from storage.runs import RunNotFound
    from trainer.learn.inspect import run_folder, weight_shares

    try:  # a folder without PAWS weights is a ValueError (NoWeights), which PawsGroup reports
        found = [weight_shares(run_folder(r)) for r in runs]
    except RunNotFound as e:
        raise CliError(str(e)) from None
    if as_json:
        typer.echo(json.dumps([dataclasses.asdict(w) for w in found], indent=2))
        return
    for w in found:
        success = "-" if w.success is None else f"{100 * w.success:.1f} %"
        typer.echo(f"{w.run}: {w.algo} on dataset {w.dataset_id}, n_eff {w.n_eff:.0f} of {w.segments} segments "
                   f"({100 * w.n_eff_fraction:.0f} %), stop_on {w.stop_on or '-'}, labels {w.labeller or 'all'}, "
                   f"success {success}")
        for title, split in (("start", w.by_start), ("level", w.by_level)):
            typer.echo(f"  {'by ' + title:<8}" + "".join(f"{g:>8}" for g in split.groups))
            typer.echo(_row("data %", split.data))
            typer.echo(_row("weight %", split.weight))
