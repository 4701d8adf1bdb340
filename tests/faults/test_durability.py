"""A power cut and a killed writer on SQLite.

A power cut cannot be made here; what keeps an acknowledged label across one is SQLite's
`synchronous=FULL` in WAL mode (the log synced before a commit returns), so the first test checks
that every connection a server hands out has it. The second kills a real `paws serve` with
SIGKILL while 8 annotators label through it (a crash of the process, as a power cut is to the
machine) and reads the store afterwards: every acknowledged label is there once, and the only
others are answers that were in flight when it died."""

from __future__ import annotations

import os
import signal
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import event

from bench.faults_pg import Annotators, serve, setup, stored
from server.app import create_app
from server.settings import Settings
from storage import db, paths

SQLITE_FULL = 2  # what `PRAGMA synchronous` reads for FULL


@pytest.mark.faults
def test_every_connection_the_server_hands_out_syncs_each_commit(data_dir: Path):
    paths.configure(data_dir)
    url = db.database_url()
    batch, tokens = setup(url, pairs=60, annotators=6)
    seen: list[int] = []

    def checked_out(dbapi_conn, _record, _proxy) -> None:
        seen.append(dbapi_conn.execute("PRAGMA synchronous").fetchone()[0])

    event.listen(db.engine(), "checkout", checked_out)
    try:
        with TestClient(create_app(Settings(admin_token="a", data_dir=data_dir))) as c:
            def label(token: str) -> int:
                h = {"Authorization": f"Bearer {token}"}
                for _ in range(5):
                    nxt = c.get(f"/api/label/next?batch={batch}&n=2", headers=h).json()["comparisons"]
                    r = c.post("/api/label", headers=h, json={"comparison_id": nxt[0]["id"], "choice": "left",
                                                              "request_id": uuid.uuid4().hex})
                    assert r.status_code == 200, r.text
                assert c.get("/api/label/batches", headers=h).status_code == 200
                return 5

            with ThreadPoolExecutor(6) as pool:
                assert sum(pool.map(label, tokens)) == 30
            time.sleep(0.6)  # the log's checkpointer (every 0.25 s) has taken its connections too
    finally:
        event.remove(db.engine(), "checkout", checked_out)
    assert len(seen) >= 30 and set(seen) == {SQLITE_FULL}, seen


@pytest.mark.faults
@pytest.mark.slow
def test_a_killed_server_keeps_every_acknowledged_label(tmp_path: Path):
    data = tmp_path / "paws-data"
    url = db.database_url(data / "paws.sqlite")
    batch, tokens = setup(url, pairs=3000, annotators=8)
    db.dispose(url)
    proc, base = serve(url, data, tmp_path / "serve.log", workers=1)
    try:
        clients = Annotators(base, batch, tokens).start()
        deadline = time.monotonic() + 120
        while clients.acked() < 100:
            assert time.monotonic() < deadline and proc.poll() is None, clients.acked()
            time.sleep(0.1)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
        clients.abandon.set()
        clients.join()
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
    rows = stored(url, batch)
    acked = {(a["id"], a["request_id"]) for a in clients.acks}
    kept = {(r[0], r[2]) for r in rows}
    extra = {r[2] for r in rows} - {a["request_id"] for a in clients.acks}
    print(f"acknowledged {len(acked)}, stored {len(rows)}, in flight and stored {len(extra)}")
    assert acked <= kept and len(kept) == len(rows) == len({r[1] for r in rows}), (len(acked), len(rows))
    assert extra <= clients.sent and len(extra) <= len(tokens), extra
