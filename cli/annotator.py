"""`paws annotator create | list | revoke`: human annotators, each with a token for the label page."""

from __future__ import annotations

from typing import Annotated

import typer
from sqlmodel import col, select

from storage import db
from storage.annotation import TOKEN_CACHE_S, has_token, revoke_annotator
from storage.labels import create_annotator
from storage.models import Labeller

app = typer.Typer(help="Human annotators (each has a token for the label page).", no_args_is_help=True)


@app.command("create")
def annotator_create(name: Annotated[str, typer.Argument(help="A unique name (not beginning with oracle:, "
                                                              "the oracle teachers' names).")]) -> None:
    """Create an annotator; prints its token last (shown once)."""
    with db.session() as s:
        row, token = create_annotator(s, name)
        typer.echo(f"annotator {row.name} (id {row.id}); label page: /label?token=<token>")
    typer.echo(token)


@app.command("list")
def annotator_list() -> None:
    """List human annotators (those that cannot sign in marked `no token`: revoked, or imported)."""
    with db.session() as s:
        rows = list(s.exec(select(Labeller).where(Labeller.kind == "human").order_by(col(Labeller.id))))
    typer.echo("\n".join(f"{r.id:>4}  {r.name}" + ("" if has_token(r) else "  (no token)") for r in rows)
               or "no annotators")


@app.command("revoke")
def revoke_cmd(name: Annotated[str, typer.Argument(help="The annotator's name.")]) -> None:
    """Revoke an annotator's token: every server process refuses it within a few seconds; the
    pairs it holds go back to the queue, its labels stay."""
    with db.session() as s:
        row = revoke_annotator(s, name=name)
        typer.echo(f"annotator {row.name} (id {row.id}): token revoked; every server process refuses it "
                   f"within {TOKEN_CACHE_S:g} s")


def register(root: typer.Typer) -> None:
    root.add_typer(app, name="annotator")
