"""The label store's engine, and every statement whose form depends on the backend.

Two backends, one schema:

- SQLite (the default): one file in the data folder (`paths.db_path()`), WAL mode, foreign keys
  on; embedded, nothing to run. SQLite has a single writer, and the writers of one process queue
  on a lock of their own (`write_transaction`).
- PostgreSQL (`PAWS_DATABASE_URL=postgresql+psycopg://user:password@host:port/name`): one store
  shared by several server processes (`paws serve --workers N`), trainer workers and hosts.
  Correctness comes from the database alone: row locks taken with `FOR ... SKIP LOCKED` (leases,
  job claims), unique constraints with `ON CONFLICT DO NOTHING` (labels, clips, retracted ids).

The schema is kept by Alembic (`storage/migrations`): opening an engine brings the store to the
newest revision, under a lock the database holds (so several processes opening one store at once
migrate it once). A SQLite file made before the migrations existed is adopted in place, rows kept.
"""

from __future__ import annotations

import logging
import re
import sqlite3
import threading
import time
import typing
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from datetime import UTC, datetime
from functools import lru_cache
from pathlib import Path
from typing import Any, Optional, Union, cast

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import event, func, inspect, select, text
from sqlalchemy.dialects.postgresql import insert as pg_insert
from sqlalchemy.dialects.sqlite import insert as sqlite_insert
from sqlalchemy.engine import URL, Connection, Engine, make_url
from sqlalchemy.engine.interfaces import DBAPIConnection
from sqlalchemy.pool import ConnectionPoolEntry
from sqlmodel import Session, SQLModel, create_engine

from storage import models, paths

log = logging.getLogger(__name__)

# The largest value a store's integers hold (SQLite's INTEGER, PostgreSQL's BIGINT): every id and
# seed a caller gives is at most this.
MAX_INTEGER = 2**63 - 1

BUSY_TIMEOUT_MS = 30_000  # how long a SQLite connection waits for a lock another holds
# FULL: a SQLite commit syncs the write-ahead log before it returns, so an acknowledged label is
# on the disk when the machine loses power right after. NORMAL (SQLite's usual choice with WAL)
# syncs only at checkpoints: every commit survives a crash of the process, but the last ones may
# be lost with the power. What FULL costs: docs/deployment.md, Faults (`bench/faults_durability.py`).
SQLITE_SYNCHRONOUS = "FULL"

MIGRATIONS = Path(__file__).resolve().parent / "migrations"
BACKENDS = ("sqlite", "postgresql")
_MIGRATION_LOCK_KEY = 0x5A75_0001  # pg_advisory_xact_lock's key: "one process migrates at a time"
_MAX_ENGINES = 8  # engines kept open per process (a test session opens one per data folder)

_engines: dict[str, Engine] = {}
_engines_lock = threading.Lock()


def database_url(target: Union[Path, str, None] = None) -> str:
    """The store's URL: `target` as a URL, or a SQLite file path, or (None) the configured store
    (`paths.database_url()`). `postgresql://` means psycopg 3, the driver this project ships."""
    if target is None:
        return _normalised(paths.database_url())
    if "://" in str(target):
        return _normalised(str(target))
    return f"sqlite:///{Path(target).resolve()}"


@lru_cache(maxsize=64)
def _normalised(text: str) -> str:
    url = make_url(text)
    if url.drivername == "postgresql":
        url = url.set(drivername="postgresql+psycopg")
    if url.get_backend_name() not in BACKENDS:
        raise ValueError(f"unsupported label store {url.render_as_string(hide_password=True)!r}: "
                         "PAWS_DATABASE_URL is sqlite:///FILE or postgresql+psycopg://USER:PASSWORD@HOST:PORT/NAME")
    if url.get_backend_name() == "sqlite" and url.database and url.database != ":memory:":
        url = url.set(database=str(Path(url.database).resolve()))
    return url.render_as_string(hide_password=False)


@lru_cache(maxsize=64)
def backend_of_url(url: str) -> str:
    """`sqlite` or `postgresql`: the backend of the store at `url` (a `database_url`)."""
    return make_url(url).get_backend_name()


def _create(url: URL) -> Engine:
    if url.get_backend_name() == "postgresql":
        # The server runs sync routes on a threadpool of 40, and a request waits for a connection
        # when the pool has none (30 s, then it fails): up to 50 per process, 10 kept open. Several
        # server processes on one store want PostgreSQL's max_connections above 50 each (plus
        # the workers'); its default is 100 (docker-compose.yml sets 200).
        # Timestamps are stored as UTC wall time, as on SQLite, whatever the server's time zone.
        # A pooled connection is pinged as it is handed out: after the database restarted, the
        # first ping fails, every older connection is dropped, and the request gets a new one.
        return create_engine(url, pool_size=10, max_overflow=40, pool_pre_ping=True,
                             connect_args={"options": "-c timezone=UTC", "connect_timeout": 10})
    if url.database and url.database != ":memory:":
        Path(url.database).parent.mkdir(parents=True, exist_ok=True)
    # The server runs sync routes on a threadpool of 40; a pool smaller than that makes requests
    # queue for a connection while SQLite (WAL: readers never block) could serve them, or, with
    # overflow, opens and closes a connection (and sets its pragmas) per request under load.
    # LIFO: the connection used last is used next, its page cache still warm.
    engine = create_engine(url, connect_args={"check_same_thread": False, "timeout": BUSY_TIMEOUT_MS / 1000},
                           pool_size=40, max_overflow=24, pool_use_lifo=True)

    @event.listens_for(engine, "connect")
    def _pragmas(dbapi_conn: DBAPIConnection, _record: ConnectionPoolEntry) -> None:
        cur = dbapi_conn.cursor()
        _wal(cur)
        cur.execute("PRAGMA foreign_keys=ON")
        cur.execute(f"PRAGMA synchronous={SQLITE_SYNCHRONOUS}")
        cur.execute(f"PRAGMA busy_timeout={BUSY_TIMEOUT_MS}")
        cur.close()

    return engine


def _wal(cur: Any, tries: int = 300) -> None:
    """Put a new SQLite file in WAL mode. Switching needs the file to itself, and SQLite answers
    `database is locked` at once, without waiting, while another connection is switching it or
    holds a write transaction on it (several processes opening one new store, one migrating it),
    so this waits and tries again (up to about 30 s, as the busy timeout does)."""
    for attempt in range(tries):
        try:
            cur.execute("PRAGMA journal_mode=WAL")
            return
        except sqlite3.OperationalError as e:
            if "locked" not in str(e) or attempt == tries - 1:
                raise
            time.sleep(0.1)


def engine(target: Union[Path, str, None] = None) -> Engine:
    """The engine for the store at `target` (a URL or a SQLite file; default: the configured
    store, see `paths.database_url`), migrated to the newest schema when first opened."""
    url = database_url(target)
    found = _engines.get(url)
    if found is not None:
        return found
    with _engines_lock:
        found = _engines.get(url)
        if found is None:
            found = _create(make_url(url))
            try:
                migrate(found)
            except BaseException:
                found.dispose()
                raise
            while len(_engines) >= _MAX_ENGINES:  # the oldest: disposing only closes idle connections
                _engines.pop(next(iter(_engines))).dispose()
            _engines[url] = found
            log.debug("opened store %s", found.url.render_as_string(hide_password=True))
    return found


def dispose(target: Union[Path, str, None] = None) -> None:
    """Close this process's connections to the store at `target` (e.g. before dropping it)."""
    with _engines_lock:
        found = _engines.pop(database_url(target), None)
    if found is not None:
        found.dispose()


# --- migrations --------------------------------------------------------------------------------

@lru_cache(maxsize=1)
def _scripts() -> ScriptDirectory:
    return ScriptDirectory(str(MIGRATIONS))


def head() -> str:
    """The newest schema revision."""
    found = _scripts().get_current_head()
    if found is None:
        raise RuntimeError(f"no migrations under {MIGRATIONS}")
    return found


def revision(conn: Connection) -> Optional[str]:
    """The store's schema revision (None: no Alembic version table)."""
    return MigrationContext.configure(conn).get_current_revision()


def alembic_config(conn: Optional[Connection] = None) -> Config:
    """Alembic's configuration for our migrations, on `conn` (else on `paths.database_url()`)."""
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS))
    cfg.attributes["connection"] = conn
    return cfg


@contextmanager
def _migration_lock(conn: Connection) -> Iterator[None]:
    """A transaction that no other process migrating this store runs beside: SQLite's write lock
    taken at once (BEGIN IMMEDIATE), PostgreSQL's advisory lock held to the commit."""
    if conn.dialect.name == "sqlite":
        conn.exec_driver_sql("BEGIN IMMEDIATE")
    else:
        conn.exec_driver_sql(f"SELECT pg_advisory_xact_lock({_MIGRATION_LOCK_KEY})")
    yield


def migrate(eng: Engine, to: Optional[str] = None) -> None:
    """Bring the store to revision `to` (default: the newest). A store already there costs one
    query. A store with tables but no version table was made before the migrations: the first
    revision adopts it (adds what it lacks, keeps every row) and records itself."""
    to = to or head()
    with eng.connect() as conn:
        if revision(conn) == to:
            return
        conn.rollback()
        with _migration_lock(conn):
            now = revision(conn)  # another process may have migrated it meanwhile
            if now != to:
                if now is None and inspect(conn).has_table("comparison"):
                    log.info("store %s was made before migrations: adopting it",
                             eng.url.render_as_string(hide_password=True))
                command.upgrade(alembic_config(conn), to)
                log.info("store %s: schema %s -> %s", eng.url.render_as_string(hide_password=True), now, to)
        conn.commit()


# --- sessions and writes -----------------------------------------------------------------------

S = typing.TypeVar("S", Session, "Plain")  # what commits: an ORM session or a plain connection


@contextmanager
def _committed(s: S) -> Iterator[S]:
    try:
        yield s
        s.commit()
    except BaseException:
        s.rollback()
        raise


class KeepingSession(Session):
    """A session that holds on to every row it loads until it closes.

    A session's identity map refers to its rows weakly, so a row looked up, checked and dropped
    is looked up again by the next `get` of the same key: a next-pair request read its batch three
    times. For short sessions (one request) keeping the rows costs nothing and saves the repeats;
    a long-lived session (a worker's loop) should not keep them."""


@event.listens_for(KeepingSession, "loaded_as_persistent")
def _keep(s: Session, instance: Any) -> None:
    s.info.setdefault("kept", []).append(instance)


@contextmanager
def session(target: Union[Path, str, None] = None, *, keep_rows: bool = False) -> Iterator[Session]:
    """A session that commits on success and rolls back on error; `keep_rows` holds on to the
    rows it loads (`KeepingSession`: for short sessions that look rows up repeatedly)."""
    kind = KeepingSession if keep_rows else Session
    with kind(engine(target), expire_on_commit=False) as s, _committed(s):
        yield s


def backend(s: Union[Session, Plain]) -> str:
    """`sqlite` or `postgresql`: the backend of the store `s` is bound to."""
    return s.dialect if isinstance(s, Plain) else s.get_bind().dialect.name


def locks_rows(s: Union[Session, Plain]) -> bool:
    """Whether concurrent writers of this store are kept apart by row locks (PostgreSQL) rather
    than by a single write lock on the whole store (SQLite)."""
    return backend(s) == "postgresql"


_WRITE_LOCK = threading.Lock()


@contextmanager
def write_transaction(s: S) -> Iterator[S]:
    """A short write transaction that reads the latest state; commits on success.

    SQLite has a single write lock. A connection that finds it taken waits in SQLite's busy
    handler, which polls in sleeps growing to 100 ms and lets late arrivals overtake, so with many
    concurrent annotators a writer could sleep long after the lock was free. Writers of one
    process queue on this lock instead and run as soon as it is free; the busy timeout still
    covers writers in other processes (the trainer service, other server processes).

    PostgreSQL runs writers side by side (READ COMMITTED: each statement sees every commit made
    before it started); the statements inside take the row locks they need, so nothing queues here.
    """
    s.commit()  # end any open transaction: the write must read the latest state
    if locks_rows(s):
        with _committed(s):
            yield s
        return
    if isinstance(s, Plain) and not s.waits:
        if not _WRITE_LOCK.acquire(blocking=False):
            raise Busy("another writer of this process holds the store")
    else:
        _WRITE_LOCK.acquire()
    try:
        with _committed(s):
            yield s
    finally:
        _WRITE_LOCK.release()


def lock_row(s: Session, model: type[SQLModel], key: int) -> None:
    """Make the rest of this transaction run alone among the transactions that lock the same row
    of `model` (by id), so that what it reads next is the latest state and nothing that it checks
    can change before its commit.

    PostgreSQL: the row is locked `FOR NO KEY UPDATE` until the commit (a second locker waits;
    inserts whose foreign keys point at the row do not). SQLite: its single write lock on the
    whole store, taken now by a write that changes nothing, so the reads that follow see every
    commit (a connection that waits for it first invokes the busy handler, then reads afresh)."""
    table = cast(Any, model).__table__
    if locks_rows(s):
        s.execute(select(table.c.id).where(table.c.id == key).with_for_update(key_share=True))
    else:
        s.execute(table.update().where(table.c.id == key).values(id=table.c.id))


def inserted(s: Session, model: type[SQLModel], rows: Sequence[dict[str, Any]], column: str) -> list[Any]:
    """INSERT the `rows` of `model`'s table, skipping any that a unique constraint says exist
    already (`ON CONFLICT DO NOTHING`, in the store's own dialect); returns `column` of each new
    row (of two rows with one key in `rows`, the first is the one inserted)."""
    if not rows:
        return []
    insert = pg_insert if backend(s) == "postgresql" else sqlite_insert
    table = cast(Any, model).__table__
    # One statement compiled once (and cached): the driver gets the rows in batches of
    # multi-row VALUES, each with its RETURNING.
    stmt = insert(table).on_conflict_do_nothing().returning(table.c[column])
    s.flush()  # rows the session holds go first (the connection's execute does not flush them)
    return list(s.connection().execute(stmt, list(rows)).scalars().all())


def insert_new(s: Session, model: type[SQLModel], rows: Sequence[dict[str, Any]]) -> int:
    """`inserted`, counted: how many of `rows` were new."""
    key = next(iter(cast(Any, model).__table__.primary_key.columns)).name
    return len(inserted(s, model, rows, key))


# --- plain statements ----------------------------------------------------------------------------

# A `:name` parameter (not the second colon of a PostgreSQL cast `::`, nor a time in a literal).
_PARAM = re.compile(r"(?<![:\w]):(\w+)")


@lru_cache(maxsize=1024)
def driver_sql(sql: str, dialect: str, lists: tuple[tuple[str, int], ...] = ()) -> str:
    """`sql`, written with `:name` parameters, in the driver's own style: sqlite3 reads `:name`
    as written, psycopg wants `%(name)s` (and a literal `%` doubled). A list parameter (`lists`:
    its name and length) becomes one parameter per item, `IN (:ids)` -> `IN (:ids_0, :ids_1)`."""
    n = dict(lists)

    def one(m: re.Match) -> str:
        name = m.group(1)
        names = [f"{name}_{i}" for i in range(n[name])] if name in n else [name]
        return ", ".join(f":{x}" if dialect == "sqlite" else f"%({x})s" for x in names)

    return _PARAM.sub(one, sql if dialect == "sqlite" else sql.replace("%", "%%"))


def sqlite_timestamp(value: datetime) -> str:
    """A timestamp as the store keeps it in SQLite (what SQLAlchemy's DateTime writes there): UTC
    wall time with microseconds, so that its text sorts as its time does."""
    if value.tzinfo is not None:
        value = value.astimezone(UTC)
    return value.strftime("%Y-%m-%d %H:%M:%S.%f")


class Busy(Exception):
    """A plain connection that must not wait (`plain(waits=False)`) found the store's write lock,
    or another lock it needs, taken; what it did is rolled back."""


class Plain:
    """SQL text straight to the store's driver, with nothing between: for the statements every
    annotator request runs. One statement costs about 12 us on the driver's cursor against 105 us
    through SQLAlchemy's Connection, and a session with one ORM lookup about 1.1 ms, where all
    the SQL of a next-pair request and its answer takes under 1 ms in SQLite itself.

    Either a pool connection of its own (`plain()`, which commits it) or the connection of an ORM
    session (`plain_of(session)`: its statements run in the session's transaction, and its commit
    is the session's). Statements are written with `:name` parameters (`driver_sql`); a list
    value expands; a datetime is written as the store keeps timestamps. Rows come back as the
    driver gives them: on SQLite a timestamp is text (`timestamp()` reads it).

    One that does not wait (`waits` False, SQLite only) raises `Busy` where it would wait for a
    lock: SQLite's busy timeout is 0 on it, and `write_transaction` does not queue for the
    process's write lock."""

    def __init__(self, dialect: str, store: str, connection: Any = None, session: Optional[Session] = None,
                 waits: bool = True):
        self.dialect, self.store = dialect, store  # store: its URL (`database_url`), as a key
        self._connection, self._session = connection, session
        self.waits = waits

    def _driver(self) -> Any:
        if self._session is None:
            return self._connection
        # Asked again on every statement: a session hands its connection back when it commits.
        return cast(Any, self._session.connection().connection).driver_connection

    def _value(self, v: Any) -> Any:
        return sqlite_timestamp(v) if isinstance(v, datetime) and self.dialect == "sqlite" else v

    def execute(self, sql: str, params: Optional[Mapping[str, Any]] = None) -> Any:
        """Run one statement; returns the driver's cursor (the caller fetches and closes it)."""
        flat: dict[str, Any] = {}
        lists = []
        for k, v in (params or {}).items():
            if isinstance(v, (list, tuple)):
                if not v:
                    raise ValueError(f"list parameter {k!r} is empty")
                lists.append((k, len(v)))
                flat.update({f"{k}_{i}": self._value(x) for i, x in enumerate(v)})
            else:
                flat[k] = self._value(v)
        cur = self._driver().cursor()
        try:
            cur.execute(driver_sql(sql, self.dialect, tuple(lists)), flat)
        except sqlite3.OperationalError as e:
            cur.close()
            if not self.waits and e.sqlite_errorcode in (sqlite3.SQLITE_BUSY, sqlite3.SQLITE_LOCKED):
                raise Busy(str(e)) from e
            raise
        return cur

    def rows(self, sql: str, params: Optional[Mapping[str, Any]] = None) -> list[tuple]:
        cur = self.execute(sql, params)
        try:
            return list(cur.fetchall())
        finally:
            cur.close()

    def first(self, sql: str, params: Optional[Mapping[str, Any]] = None) -> Optional[tuple]:
        cur = self.execute(sql, params)
        try:
            return cur.fetchone()
        finally:
            cur.close()

    def scalar(self, sql: str, params: Optional[Mapping[str, Any]] = None) -> Any:
        row = self.first(sql, params)
        return None if row is None else row[0]

    def run(self, sql: str, params: Optional[Mapping[str, Any]] = None) -> int:
        """A write; returns how many rows it changed."""
        cur = self.execute(sql, params)
        try:
            return int(cur.rowcount)
        finally:
            cur.close()

    def timestamp(self, value: Any) -> Optional[datetime]:
        """A timestamp column's value as the ORM reads it: a datetime in UTC (the store keeps UTC
        wall time; SQLite gives it as text)."""
        if value is None:
            return None
        value = datetime.fromisoformat(value) if isinstance(value, str) else value
        return value if value.tzinfo is not None else value.replace(tzinfo=UTC)

    def commit(self) -> None:
        (self._session or self._connection).commit()

    def rollback(self) -> None:
        (self._session or self._connection).rollback()


Store = Union[Session, Plain]


def plain_of(s: Store) -> Plain:
    """Plain statements in the transaction of `s` (a session's pending rows are flushed first)."""
    if isinstance(s, Plain):
        return s
    s.flush()
    return Plain(backend(s), s.get_bind().engine.url.render_as_string(hide_password=False), session=s)


@contextmanager
def plain(target: Union[Path, str, None] = None, *, waits: bool = True) -> Iterator[Plain]:
    """A pool connection of the store at `target` for plain statements; commits on success,
    rolls back on an error, and goes back to the pool. `waits=False` (SQLite): `Busy` instead
    of waiting for a lock (see `Plain`)."""
    url = database_url(target)
    eng = engine(url)
    if not waits and eng.dialect.name != "sqlite":
        raise ValueError("only a SQLite store answers a statement without waiting on a network")
    raw = eng.raw_connection()
    try:
        conn = cast(Any, raw.driver_connection)
        p = Plain(eng.dialect.name, url, connection=conn, waits=waits)
        if not waits:
            conn.execute("PRAGMA busy_timeout=0")
        try:
            with _committed(p):
                yield p
        finally:
            if not waits:
                conn.execute(f"PRAGMA busy_timeout={BUSY_TIMEOUT_MS}")
    finally:
        if getattr(conn, "broken", False):  # PostgreSQL dropped it (a crash, a restart): not back to the pool
            raw.invalidate()
        raw.close()


class Checkpointer:
    """Copies a SQLite store's write-ahead log into its file from a thread of its own, every
    `interval` seconds (a PASSIVE checkpoint: it waits for no reader or writer), so the log
    stays short and the commit that would have found it over SQLite's 1000 pages, and copied
    them all before answering, does not come. A server runs one (`server.app`)."""

    def __init__(self, target: Union[Path, str, None] = None, interval: float = 0.25):
        self.url, self.interval = database_url(target), interval
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="wal-checkpoint", daemon=True)

    def start(self) -> Checkpointer:
        self._thread.start()
        return self

    def _run(self) -> None:
        eng = engine(self.url)
        while not self._stop.wait(self.interval):
            raw = eng.raw_connection()
            try:
                cast(Any, raw.driver_connection).execute("PRAGMA wal_checkpoint(PASSIVE)").fetchall()
            except sqlite3.Error as e:  # the next interval tries again
                log.debug("checkpoint of %s: %s", self.url, e)
            finally:
                raw.close()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)


def analyze(s: Session, *tables: str) -> None:
    """Refresh PostgreSQL's planner statistics of `tables` after a bulk insert (SQLite: nothing).
    Until autovacuum gets to a table its statistics are stale or missing, and the lease query's
    plan over a thousand fresh pairs took 1.8 s instead of 2 ms."""
    if backend(s) == "postgresql":
        for table in tables:
            s.execute(text(f"ANALYZE {models.metadata.tables[table].name}"))


def copy_store(source: Union[Path, str], target: Union[Path, str], chunk: int = 5000) -> dict[str, int]:
    """Copy every row of the store at `source` into the store at `target`, which must have no
    rows yet (e.g. a new PostgreSQL database, from a SQLite file: the move to a shared store).
    Ids are kept; PostgreSQL's id sequences then continue after the largest. Returns the rows
    copied per table."""
    src, dst = engine(source), engine(target)
    counts: dict[str, int] = {}
    with src.connect() as a, dst.begin() as b:
        for table in models.metadata.sorted_tables:
            if b.execute(select(func.count()).select_from(table)).scalar_one():
                raise ValueError(f"table {table.name} of {dst.url.render_as_string(hide_password=True)} has rows already")
            counts[table.name] = 0
            result = a.execute(table.select().order_by(*table.primary_key.columns))
            while rows := result.mappings().fetchmany(chunk):
                b.execute(table.insert(), [dict(r) for r in rows])
                counts[table.name] += len(rows)
        if b.dialect.name == "postgresql":
            for table in models.metadata.sorted_tables:
                if "id" in table.c and table.c.id.autoincrement is not False and table.c.id.primary_key \
                        and not table.c.id.foreign_keys:
                    b.execute(text(f"SELECT setval(pg_get_serial_sequence('{table.name}', 'id'), "
                                   f"coalesce(max(id), 0) + 1, false) FROM {table.name}"))
            for table in models.metadata.sorted_tables:
                b.execute(text(f"ANALYZE {table.name}"))
    return counts
