"""The bare reference for `bench_store.py`: one FastAPI route that inserts one row into a SQLite
file in WAL mode (`POST /bare`), served by the same uvicorn as `paws serve`. What a request costs
when a route does one write and nothing else; the labelling API's rate is printed against it.

    BARE_DB=/tmp/x.sqlite .venv/bin/python -m uvicorn bench.bare_route:app --port 8000
"""

from __future__ import annotations

import os
import sqlite3
import threading
import time

from fastapi import FastAPI
from pydantic import BaseModel

app = FastAPI()
_local = threading.local()


def connection() -> sqlite3.Connection:
    """One connection per threadpool thread, as a pool would give."""
    conn = getattr(_local, "conn", None)
    if conn is None:
        conn = sqlite3.connect(os.environ["BARE_DB"], timeout=30, isolation_level=None)
        conn.execute("PRAGMA journal_mode=WAL")
        conn.execute("PRAGMA synchronous=NORMAL")
        conn.execute("CREATE TABLE IF NOT EXISTS answer (id INTEGER PRIMARY KEY, request_id TEXT, "
                     "choice TEXT, at REAL)")
        _local.conn = conn
    return conn


class Answer(BaseModel):
    request_id: str
    choice: str


@app.post("/bare")
def bare(body: Answer) -> dict:
    cur = connection().execute("INSERT INTO answer (request_id, choice, at) VALUES (?, ?, ?)",
                               (body.request_id, body.choice, time.time()))
    return {"id": cur.lastrowid}
