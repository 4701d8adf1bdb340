"""The SQLite engine: one file in the data folder, WAL mode, foreign keys on."""

from __future__ import annotations

import logging
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path

from sqlalchemy import Column, event
from sqlalchemy.engine import Engine
from sqlalchemy.engine.interfaces import DBAPIConnection
from sqlalchemy.exc import OperationalError
from sqlalchemy.pool import ConnectionPoolEntry
from sqlalchemy.schema import CreateColumn
from sqlalchemy.sql.schema import ScalarElementColumnDefault
from sqlmodel import Session, create_engine

from storage import models, paths

log = logging.getLogger(__name__)

# The largest value an SQLite INTEGER holds: every id and seed a caller gives is at most this.
MAX_INTEGER = 2**63 - 1


@lru_cache(maxsize=8)
def _engine_for(path: str) -> Engine:
    # The server runs sync routes on a threadpool of 40; a pool smaller than that makes requests
    # queue for a connection while SQLite (WAL: readers never block) could serve them.
    engine = create_engine(
        f"sqlite:///{path}", connect_args={"check_same_thread": False, "timeout": 30},
        pool_size=16, max_overflow=48,
    )

    @event.listens_for(engine, "connect")
    def _pragmas(dbapi_conn: DBAPIConnection, _record: ConnectionPoolEntry) -> None:
        cur = dbapi_conn.cursor()
        cur.execute("PRAGMA journal_mode=WAL")
        cur.execute("PRAGMA foreign_keys=ON")
        cur.execute("PRAGMA synchronous=NORMAL")
        cur.execute("PRAGMA busy_timeout=30000")
        cur.close()

    models.metadata.create_all(engine)
    _add_new_columns(engine)
    # create_all makes the indexes of new tables only: add indexes introduced since a store was made.
    for table in models.metadata.sorted_tables:
        for index in table.indexes:
            index.create(engine, checkfirst=True)
    log.debug("opened store %s", path)
    return engine


def _sql_literal(value: object) -> str:
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return "'" + value.replace("'", "''") + "'"
    raise TypeError(f"no SQL literal for {value!r}")


def _column_ddl(engine: Engine, column: Column) -> str:
    """`name TYPE [NOT NULL] [DEFAULT x]` for ALTER TABLE ... ADD COLUMN: existing rows get the
    column's scalar default (SQLite needs one for a NOT NULL column)."""
    ddl = str(CreateColumn(column).compile(dialect=engine.dialect))
    default = column.default
    if isinstance(default, ScalarElementColumnDefault):
        return f"{ddl} DEFAULT {_sql_literal(default.arg)}"
    if not column.nullable:
        raise RuntimeError(f"column {column.table.name}.{column.name} is NOT NULL without a scalar "
                           "default: a store made before it cannot be upgraded in place")
    return ddl


def _add_new_columns(engine: Engine) -> None:
    """create_all makes new tables only: add the columns introduced since a store was made, so an
    existing SQLite file keeps every row and gains the new fields (with their defaults)."""
    with engine.begin() as conn:
        for table in models.metadata.sorted_tables:
            have = {row[1] for row in conn.exec_driver_sql(f'PRAGMA table_info("{table.name}")')}
            for column in table.columns:
                if column.name in have:
                    continue
                try:
                    conn.exec_driver_sql(f'ALTER TABLE "{table.name}" ADD COLUMN {_column_ddl(engine, column)}')
                except OperationalError as e:  # another process added it first
                    if "duplicate column" not in str(e):
                        raise
                log.info("store %s: added column %s.%s", engine.url.database, table.name, column.name)


def engine(path: Path | None = None) -> Engine:
    """The engine for the store at `path` (default: the current data folder's)."""
    return _engine_for(str(Path(path or paths.db_path()).resolve()))


@contextmanager
def _committed(s: Session) -> Iterator[Session]:
    try:
        yield s
        s.commit()
    except BaseException:
        s.rollback()
        raise


@contextmanager
def session(path: Path | None = None) -> Iterator[Session]:
    """A session that commits on success and rolls back on error."""
    with Session(engine(path), expire_on_commit=False) as s, _committed(s):
        yield s


_WRITE_LOCK = threading.Lock()


@contextmanager
def write_transaction(s: Session) -> Iterator[Session]:
    """A short write transaction, one at a time in this process; commits on success.

    SQLite has a single write lock. A connection that finds it taken waits in SQLite's busy
    handler, which polls in sleeps growing to 100 ms and lets late arrivals overtake, so with many
    concurrent annotators a writer could sleep long after the lock was free. Writers of one
    process queue on this lock instead and run as soon as it is free; the busy timeout still
    covers writers in other processes (the trainer service).
    """
    s.commit()  # end any open transaction: the write must read the latest state
    with _WRITE_LOCK, _committed(s):
        yield s
