"""`paws serve --workers 2`: two server processes on one port and one store keep every guarantee
of one. 16 annotators race over HTTP for 24 pairs, posting every answer twice: each pair is
handed to exactly one of them and labelled exactly once, every retry gets the stored label."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import pytest
from sqlmodel import select

from storage import db
from storage import labels as store
from storage.clips import set_batch_view
from storage.models import Clip, Comparison, Label

ROOT = Path(__file__).resolve().parents[2]
ADMIN = "workers-admin"
N_PAIRS = 24


def _batch(dataset_id: int) -> int:
    """A batch of 24 pairs whose clips (in a look of their own) are rows marked rendered."""
    with db.session() as s:
        b = store.create_batch(s, dataset_id=dataset_id, pairs=[(i, 59 - i) for i in range(N_PAIRS)],
                               scheme="sparse", seed=11, name="workers")
        b.min_viewing = False
        set_batch_view(s, batch_id=b.id, camera="default", size=32, fps=20.0, fmt="mp4")
        db.insert_new(s, Clip, [{"dataset_id": dataset_id, "segment": i, "camera": "default", "size": 32, "fps": 20.0,
                                 "fmt": "mp4", "status": "rendered", "path": "x.mp4"} for i in range(60)])
        return b.id


@pytest.fixture
def two_workers(rendered: dict, tmp_path: Path):
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    env = dict(os.environ, PAWS_ADMIN_TOKEN=ADMIN, PAWS_DATA_DIR=str(rendered["dir"]))
    log = tmp_path / "serve.log"
    proc = subprocess.Popen([sys.executable, "-m", "cli", "serve", "--port", str(port), "--workers", "2"],
                            env=env, cwd=ROOT, stdout=log.open("w"), stderr=subprocess.STDOUT)
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while log.read_text().count("Application startup complete") < 2:
            assert proc.poll() is None and time.monotonic() < deadline, log.read_text()
            time.sleep(0.2)
        yield base
    finally:
        proc.terminate()
        proc.wait(timeout=30)


@pytest.mark.slow
@pytest.mark.backends
def test_two_server_processes_lease_each_pair_once_and_keep_every_label(rendered, two_workers):
    b = _batch(rendered["dataset_id"])
    admin = {"Authorization": f"Bearer {ADMIN}"}
    heads = []
    with httpx.Client(base_url=two_workers, timeout=60) as c:
        for i in range(16):
            r = c.post("/api/annotators", json={"name": f"w{i}"}, headers=admin)
            assert r.status_code == 201, r.text
            heads.append({"Authorization": f"Bearer {r.json()['token']}"})

    def work(h: dict) -> list[int]:
        got = []
        with httpx.Client(base_url=two_workers, timeout=60) as c:
            while True:
                nxt = c.get(f"/api/label/next?batch={b}&n=1", headers=h)
                assert nxt.status_code == 200, nxt.text
                if not nxt.json()["comparisons"]:
                    return got
                cid = nxt.json()["comparisons"][0]["id"]
                body = {"comparison_id": cid, "choice": "left", "request_id": uuid.uuid4().hex}
                first = c.post("/api/label", json=body, headers=h)
                again = c.post("/api/label", json=body, headers=h)
                assert first.status_code == again.status_code == 200, (first.text, again.text)
                assert again.json()["id"] == first.json()["id"]
                got.append(cid)

    with ThreadPoolExecutor(len(heads)) as pool:
        handed = [cid for got in pool.map(work, heads) for cid in got]
    assert len(handed) == len(set(handed)) == N_PAIRS
    with db.session() as s:
        rows = list(s.exec(select(Label.comparison_id).join(Comparison).where(Comparison.batch_id == b)))
    assert sorted(rows) == sorted(handed)
