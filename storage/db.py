"""The SQLite engine: one file in the data folder, WAL mode, foreign keys on."""

from __future__ import annotations

import logging
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path
from typing import Iterator

from sqlalchemy import event
from sqlalchemy.engine import Engine
from sqlmodel import Session, SQLModel, create_engine

from storage import paths

log = logging.getLogger(__name__)


@lru_cache(maxsize=8)
def _engine_for(path: str) -> Engine:
    engine = create_engine(
        f"sqlite:///{path}", connect_args={"check_same_thread": False, "timeout": 30}
    )

    @event.listens_for(engine, "connect")
    def _pragmas(dbapi_conn, _record) -> None:  # noqa: ANN001
        cur = dbapi_conn.cursor()
        cur.execute("PRAGMA journal_mode=WAL")
        cur.execute("PRAGMA foreign_keys=ON")
        cur.execute("PRAGMA synchronous=NORMAL")
        cur.execute("PRAGMA busy_timeout=30000")
        cur.close()

    # Importing the table modules registers them on SQLModel.metadata.
    from storage import models  # noqa: F401
    from storage import annotation, clips, jobs  # noqa: F401
    from storage import runs  # noqa: F401

    SQLModel.metadata.create_all(engine)
    log.debug("opened store %s", path)
    return engine


def engine(path: Path | None = None) -> Engine:
    """The engine for the store at `path` (default: the current data folder's)."""
    return _engine_for(str(Path(path or paths.db_path()).resolve()))


@contextmanager
def session(path: Path | None = None) -> Iterator[Session]:
    """A session that commits on success and rolls back on error."""
    with Session(engine(path), expire_on_commit=False) as s:
        try:
            yield s
            s.commit()
        except BaseException:
            s.rollback()
            raise
