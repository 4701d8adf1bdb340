"""What kind of failure an error of the store or the disk is, in one place for the server, the CLI
and the trainer's worker: each acts on it in its own way (a 503 or a 507, one `error:` line, a
wait and a retry).

- `UNREACHABLE`: the database cannot be reached now, or dropped the connection (PostgreSQL
  crashed, restarting, refusing connections, in recovery; a SQLite lock not freed within the busy
  timeout; no pool connection free in time). Trying again works once it is back.
- `FULL`: no space left (ENOSPC or EDQUOT on a file of the data folder, SQLite's `database or
  disk is full`, PostgreSQL's `disk_full`).
"""

from __future__ import annotations

import errno
import sqlite3
from typing import Literal, Optional

import psycopg
import psycopg.errors
from sqlalchemy import exc as sa_exc

from storage import db

Fault = Literal["unreachable", "full"]
UNREACHABLE: Fault = "unreachable"
FULL: Fault = "full"
# what the server's 507 and the CLI's error line say of a full disk
FULL_TEXT = "no space left for the store or the data folder; free some and try again"


def causes(exc: BaseException) -> list[BaseException]:
    """`exc`, the driver's error a SQLAlchemy error wraps, and the errors it was raised from (at
    most nine)."""
    seen: list[BaseException] = []
    todo: list[Optional[BaseException]] = [exc]
    while todo:
        e = todo.pop()
        if e is None or any(e is x for x in seen) or len(seen) > 8:
            continue
        seen.append(e)
        todo += [getattr(e, "orig", None), e.__cause__, e.__context__]
    return seen


def store_fault(exc: BaseException) -> Optional[Fault]:
    """`FULL` or `UNREACHABLE` for an error that is the disk's or the store's fault, else None."""
    for e in causes(exc):
        if isinstance(e, OSError) and e.errno in (errno.ENOSPC, errno.EDQUOT):
            return FULL
        if isinstance(e, sqlite3.OperationalError):
            code = getattr(e, "sqlite_errorcode", None)
            if code == sqlite3.SQLITE_FULL:
                return FULL
            if code in (sqlite3.SQLITE_BUSY, sqlite3.SQLITE_LOCKED):
                return UNREACHABLE
        if isinstance(e, psycopg.errors.DiskFull):
            return FULL
        if isinstance(e, psycopg.OperationalError):  # connection refused or lost, shutdown, recovery
            return UNREACHABLE
        if isinstance(e, (db.Busy, sa_exc.TimeoutError, sa_exc.DisconnectionError)):
            return UNREACHABLE
        if isinstance(e, sa_exc.DBAPIError) and e.connection_invalidated:
            return UNREACHABLE
    return None
