"""Plain statements (`storage.db.Plain`): SQL text straight to the driver, on both backends. What
they read and write is what the ORM reads and writes; inside a session they run in its
transaction; on their own connection they commit or roll back as a whole."""

from __future__ import annotations

import sqlite3
from datetime import UTC, datetime, timedelta, timezone

import pytest
from sqlmodel import select

from storage import db
from storage.models import Labeller

pytestmark = pytest.mark.backends  # each test runs on SQLite and on PostgreSQL


def test_parameters_take_each_drivers_style_and_lists_expand():
    sql = "SELECT a FROM t WHERE a IN (:ids) AND b = :b AND c::text = '12:30' AND d LIKE 'x%'"
    assert db.driver_sql(sql, "sqlite", (("ids", 2),)) == (
        "SELECT a FROM t WHERE a IN (:ids_0, :ids_1) AND b = :b AND c::text = '12:30' AND d LIKE 'x%'")
    assert db.driver_sql(sql, "postgresql", (("ids", 1),)) == (
        "SELECT a FROM t WHERE a IN (%(ids_0)s) AND b = %(b)s AND c::text = '12:30' AND d LIKE 'x%%'")


_AT = datetime(2026, 1, 2, 3, 4, 5, 6, tzinfo=UTC)
_INSERT = "INSERT INTO labeller (name, kind, created_at) VALUES (:name, :kind, :at)"


def test_what_plain_statements_write_the_orm_reads_and_back(data_dir):
    with db.plain() as p:
        p.run(_INSERT, {"name": "plain", "kind": "oracle", "at": _AT})
    with db.session() as s:
        row = s.exec(select(Labeller).where(Labeller.name == "plain")).one()
        assert (row.kind, row.created_at) == ("oracle", _AT)
        # Another time zone is the same time: the store keeps UTC.
        s.add(Labeller(name="orm", created_at=datetime(2026, 1, 2, 5, 4, 5, tzinfo=timezone(timedelta(hours=2)))))
    with db.plain() as p:
        got = p.rows("SELECT name, created_at FROM labeller WHERE name IN (:names) ORDER BY created_at",
                     {"names": ["plain", "orm"]})
        assert [(n, p.timestamp(t)) for n, t in got] == [("orm", datetime(2026, 1, 2, 3, 4, 5, tzinfo=UTC)), ("plain", _AT)]
        assert p.scalar("SELECT count(*) FROM labeller WHERE name = :n", {"n": "nobody"}) == 0
        assert p.first("SELECT id FROM labeller WHERE name = :n", {"n": "nobody"}) is None


def test_inside_a_session_they_see_its_pending_rows_and_share_its_transaction(data_dir):
    with pytest.raises(RuntimeError), db.session() as s:
        s.add(Labeller(name="pending"))
        p = db.plain_of(s)
        assert p.scalar("SELECT count(*) FROM labeller WHERE name = :n", {"n": "pending"}) == 1
        p.run(_INSERT, {"name": "plain", "kind": "human", "at": _AT})
        raise RuntimeError("the session rolls back")
    with db.plain() as p:
        assert p.scalar("SELECT count(*) FROM labeller") == 0


def test_their_own_connection_commits_as_a_whole_or_not_at_all(data_dir):
    with pytest.raises(ValueError, match="empty"), db.plain() as p:
        p.run(_INSERT, {"name": "lost", "kind": "human", "at": _AT})
        p.rows("SELECT id FROM labeller WHERE id IN (:ids)", {"ids": []})
    with db.plain() as p:
        assert p.scalar("SELECT count(*) FROM labeller") == 0
        with db.write_transaction(p):
            assert p.run(_INSERT, {"name": "kept", "kind": "human", "at": _AT}) == 1
    with db.session() as s:
        assert [w.name for w in s.exec(select(Labeller))] == ["kept"]


def test_one_that_must_not_wait_is_busy_while_another_writer_holds_the_store_and_leaves_nothing(data_dir, backend):
    if backend != "sqlite":
        with pytest.raises(ValueError, match="SQLite"), db.plain(waits=False):
            pass
        return
    other = sqlite3.connect(db.engine().url.database, isolation_level=None)
    other.execute("BEGIN IMMEDIATE")  # another process's write transaction
    try:
        with pytest.raises(db.Busy), db.plain(waits=False) as p:
            assert p.scalar("SELECT count(*) FROM labeller") == 0  # reads do not wait
            p.run(_INSERT, {"name": "blocked", "kind": "human", "at": _AT})
    finally:
        other.execute("ROLLBACK")
        other.close()
    with db.plain(waits=False) as p, db.write_transaction(p):
        p.run(_INSERT, {"name": "free", "kind": "human", "at": _AT})
        # a writer of this process holds the store: another that must not wait does not queue
        with pytest.raises(db.Busy), db.plain(waits=False) as q, db.write_transaction(q):
            pass
    with db.plain() as p:
        assert [r[0] for r in p.rows("SELECT name FROM labeller")] == ["free"]
        assert p.scalar("PRAGMA busy_timeout") == db.BUSY_TIMEOUT_MS  # the connection waits again
