"""`paws annotator revoke NAME`: the annotator's token stops working (registered in the
`annotator` group)."""

from __future__ import annotations

from typing import Annotated

import typer

from server.deps import TOKEN_CACHE_S
from storage import db
from storage.annotation import revoke_annotator


def revoke_cmd(name: Annotated[str, typer.Argument(help="The annotator's name.")]) -> None:
    """Revoke an annotator's token: every server process refuses it within a few seconds; the
    pairs it holds go back to the queue, its labels stay."""
    with db.session() as s:
        row = revoke_annotator(s, name=name)
        typer.echo(f"annotator {row.name} (id {row.id}): token revoked; every server process refuses it "
                   f"within {TOKEN_CACHE_S:g} s")
