"""SQLite specifics of the store."""

from __future__ import annotations

import sqlite3
import threading
from pathlib import Path

import pytest
from sqlalchemy import text

from storage import db


def test_a_store_opened_while_another_connection_writes_waits_for_wal_mode(tmp_path: Path):
    """Switching a new file to WAL fails at once, busy timeout or not, while another connection
    holds a write transaction (what processes opening one new store at once run into): the store
    waits for it instead of failing."""
    path = tmp_path / "paws.sqlite"
    other = sqlite3.connect(path, isolation_level=None, check_same_thread=False)
    other.execute("CREATE TABLE x (y)")
    other.execute("BEGIN IMMEDIATE")
    other.execute("INSERT INTO x VALUES (1)")
    plain = sqlite3.connect(path, timeout=30, isolation_level=None)
    with pytest.raises(sqlite3.OperationalError, match="locked"):
        plain.execute("PRAGMA journal_mode=WAL")
    plain.close()
    release = threading.Timer(0.5, lambda: other.execute("COMMIT"))
    release.start()
    try:
        with db.engine(path).connect() as conn:
            assert conn.execute(text("PRAGMA journal_mode")).scalar() == "wal"
            assert conn.execute(text("SELECT count(*) FROM x")).scalar() == 1
    finally:
        release.join()
        other.close()
        db.dispose(path)


def test_the_checkpointer_copies_the_log_into_the_file_while_writers_leave_it(tmp_path: Path):
    """Writers that never checkpoint leave their pages in the write-ahead log; the checkpointer's
    thread copies them into the store's file (read alone, `immutable`, it then holds them)."""
    path = tmp_path / "paws.sqlite"
    db.engine(path)  # a migrated store
    writer = sqlite3.connect(path, isolation_level=None)
    writer.execute("PRAGMA wal_autocheckpoint=0")
    writer.execute("PRAGMA wal_checkpoint(TRUNCATE)")  # the schema into the file, the log empty
    for i in range(50):
        writer.execute("INSERT INTO labeller (name, kind, created_at) VALUES (?, 'human', '2026-01-01')", (f"w{i}",))

    def in_file() -> int:
        alone = sqlite3.connect(f"file:{path}?immutable=1", uri=True)
        try:
            return alone.execute("SELECT count(*) FROM labeller").fetchone()[0]
        finally:
            alone.close()

    assert in_file() == 0
    checkpointer = db.Checkpointer(path, interval=0.05).start()
    try:
        for _ in range(100):
            if in_file() == 50:
                break
            threading.Event().wait(0.05)
        assert in_file() == 50
    finally:
        checkpointer.stop()
        writer.close()
