"""`paws export` and `paws import`: labelled datasets to and from other tools' formats."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import Annotated, Optional

import typer

from cli import options as opt
from cli.common import CliError
from storage import db
from storage.export import FORMATS, export, import_digests, import_export


def export_cmd(
    dataset: Annotated[int, opt.dataset()],
    out: Annotated[Path, typer.Option(help="Path to create (must not exist).")],
    format: Annotated[str, typer.Option(help="paws (folder), cpl (.npz) or minari (a Minari datasets folder: "
                                             "the rollouts as episodes, the labels as side files).")] = "paws",
    batch: Annotated[Optional[int], opt.id_option("Only this batch's labels.")] = None,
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


def import_cmd(path: Annotated[Path, typer.Argument(help="A `paws` export folder or a `minari` export.")]) -> None:
    """Import a `paws` export (this format version or an older one) or a `minari` export into this
    data folder as a new dataset; the whole export is checked first, and nothing is registered if
    any of it is wrong."""
    from storage.export_minari import find_minari_dataset, import_minari

    with db.session() as s:
        minari = find_minari_dataset(path) is not None
        row = import_minari(s, path) if minari else import_export(s, path)
        typer.echo(f"imported {path} as dataset {row.name}")
        if not minari:
            typer.echo(import_digests(row))
        typer.echo(str(row.id))


def register(root: typer.Typer) -> None:
    root.command("export")(export_cmd)
    root.command("import")(import_cmd)
