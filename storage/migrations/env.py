"""Alembic's environment for the label store: run by `storage.db.migrate` on the connection it
passes (config.attributes["connection"]), or by the `alembic` command (alembic.ini here) on the
store `PAWS_DATABASE_URL` names (default: the SQLite file in PAWS_DATA_DIR)."""

from __future__ import annotations

from alembic import context
from sqlalchemy import Connection, create_engine

from storage import models, paths

config = context.config
target_metadata = models.metadata


def run(connection: Connection) -> None:
    # Batch mode: SQLite alters a table by copying it, which is how Alembic changes a column there.
    context.configure(connection=connection, target_metadata=target_metadata, render_as_batch=True,
                      compare_type=True)
    with context.begin_transaction():
        context.run_migrations()


given = config.attributes.get("connection")
if given is not None:
    run(given)
else:
    with create_engine(paths.database_url()).connect() as conn:
        run(conn)
        conn.commit()
