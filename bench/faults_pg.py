"""PostgreSQL crashed and restarted while annotators label through two server processes.

A throwaway cluster with fsync and synchronous commits on (`devtools.pgcluster`, `durable`),
`paws serve --workers 2` on it, and N simulated annotators (threads with httpx), each asking for
its next pair and answering it at once. Once they have some labels in, PostgreSQL is stopped with
`pg_ctl stop -m immediate` (its crash: every backend killed, no checkpoint, recovery from the WAL
on the next start) and started again `--down` seconds later; the servers are not touched.

A client resends a request that got 503 (with the same request id, after 0.5 s) until it gets
its answer, as the label page does; any other error, a 503 without `Retry-After`, a transport
error or a request that takes longer than its timeout is counted. At the end the store is read
and compared with what the clients were told: every acknowledged label stored exactly once (its
request id on its pair), no label that no client was told of.

Prints one line of counts. `tests/faults/test_pg_crash.py` runs it and checks them.

    .venv/bin/python -m bench.faults_pg [--annotators 16] [--down 5] [--after 8]
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import threading
import time
import uuid
from collections import Counter
from pathlib import Path
from typing import Any

import httpx

from devtools.pgcluster import Cluster
from devtools.scratch import scratch

ROOT = Path(__file__).resolve().parent.parent
ADMIN = "faults-admin"


def setup(url: str, pairs: int, annotators: int) -> tuple[int, list[str]]:
    """A dataset row (no arrays: next-pair and label never read them), a human batch of `pairs`
    pairs whose clips are rows marked rendered, and the annotators' tokens."""
    from storage import db
    from storage import labels as store
    from storage.clips import set_batch_view
    from storage.models import Clip, Dataset, row_id

    with db.session(url) as s:
        ds = Dataset(name="faults", task="door-open-v3", path="datasets/faults", segment_len=16, horizon=100,
                     n_episodes=1, n_segments=2 * pairs, seed=0)
        s.add(ds)
        s.flush()
        b = store.create_batch(s, dataset_id=row_id(ds), pairs=[(i, pairs + i) for i in range(pairs)],
                               scheme="sparse", seed=0, name="faults")
        b.min_viewing = False
        set_batch_view(s, batch_id=row_id(b), camera="default", size=32, fps=20.0, fmt="mp4")
        db.insert_new(s, Clip, [{"dataset_id": ds.id, "segment": i, "camera": "default", "size": 32, "fps": 20.0,
                                 "fmt": "mp4", "status": "rendered", "path": "x.mp4"} for i in range(2 * pairs)])
        tokens = [store.create_annotator(s, f"a{i}")[1] for i in range(annotators)]
        batch_id = row_id(b)
        db.analyze(s, "comparison", "clip", "labeller")  # the next-pair query plans over them
    db.dispose(url)
    return batch_id, tokens


def serve(url: str, data: Path, log: Path, workers: int = 2, prelude: str = "") -> tuple[subprocess.Popen, str]:
    """`paws serve --workers N` on the store at `url`, started; `prelude`: Python run in the
    server's process before the command (a benchmark's setting)."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    env = dict(os.environ, PAWS_ADMIN_TOKEN=ADMIN, PAWS_DATA_DIR=str(data), PAWS_DATABASE_URL=url)
    command = ["-c", f"{prelude}\nfrom cli.main import main\nmain()"] if prelude else ["-m", "cli"]
    proc = subprocess.Popen([sys.executable, *command, "serve", "--port", str(port), "--workers", str(workers)],
                            env=env, cwd=ROOT, stdout=log.open("w"), stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 120
    while log.read_text().count("Application startup complete") < workers:
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            raise RuntimeError(f"paws serve did not start:\n{log.read_text()[-3000:]}")
        time.sleep(0.2)
    return proc, f"http://127.0.0.1:{port}"


class Abandoned(Exception):
    """A request given up unanswered (`Annotators.abandon`)."""


class Annotators:
    """Threads that label until told to stop; what they were told, and every answer they got."""

    def __init__(self, base: str, batch: int, tokens: list[str], timeout: float = 30.0):
        self.base, self.batch, self.tokens, self.timeout = base, batch, tokens, timeout
        self.stop = threading.Event()
        self.abandon = threading.Event()  # set: a request not answered yet is given up (its server was killed)
        self.sent: set[str] = set()  # the request ids of every answer sent
        self.lock = threading.Lock()
        self.acks: list[dict[str, Any]] = []  # one per acknowledged label: comparison, request id, label id, when
        self.statuses: Counter = Counter()  # every answer's status (and "transport" for none)
        self.no_retry_after = 0  # 503s without Retry-After
        self.unexpected: list[str] = []
        self.threads = [threading.Thread(target=self._run, args=(t,), daemon=True) for t in tokens]

    def start(self) -> Annotators:
        for t in self.threads:
            t.start()
        return self

    def join(self) -> None:
        self.stop.set()
        for t in self.threads:
            t.join(timeout=self.timeout + 60)

    def _call(self, c: httpx.Client, method: str, path: str, body: Any = None) -> httpx.Response:
        """The request, sent again after a 503 or a transport error until it is answered (for
        at most two minutes)."""
        deadline = time.monotonic() + 120
        while True:
            if self.abandon.is_set():
                raise Abandoned(f"{method} {path}")
            try:
                r = c.request(method, path, json=body)
            except httpx.TimeoutException as e:  # a hang: counted, and sent again
                with self.lock:
                    self.statuses["timeout"] += 1
                    self.unexpected.append(f"{method} {path}: timed out ({e})")
                r = None
            except httpx.TransportError as e:
                with self.lock:
                    self.statuses["transport"] += 1
                    self.unexpected.append(f"{method} {path}: {type(e).__name__} {e}")
                r = None
            if r is not None:
                with self.lock:
                    self.statuses[r.status_code] += 1
                if r.status_code == 200:
                    return r
                with self.lock:
                    if r.status_code == 503:
                        self.no_retry_after += "retry-after" not in r.headers
                    else:
                        self.unexpected.append(f"{method} {path}: {r.status_code} {r.text[:300]}")
            if time.monotonic() > deadline:
                raise RuntimeError(f"{method} {path}: no answer in 120 s")
            time.sleep(0.5)

    def _run(self, token: str) -> None:
        try:
            self._label(token)
        except Abandoned:
            pass

    def _label(self, token: str) -> None:
        with httpx.Client(base_url=self.base, timeout=self.timeout,
                          headers={"Authorization": f"Bearer {token}"}) as c:
            while not self.stop.is_set():
                nxt = self._call(c, "GET", f"/api/label/next?batch={self.batch}&n=1").json()
                if not nxt["comparisons"]:
                    return
                cid = nxt["comparisons"][0]["id"]
                rid = uuid.uuid4().hex
                with self.lock:
                    self.sent.add(rid)
                got = self._call(c, "POST", "/api/label", {"comparison_id": cid, "choice": "left", "request_id": rid})
                with self.lock:
                    self.acks.append({"comparison": cid, "request_id": rid, "id": got.json()["id"],
                                      "at": time.monotonic()})

    def acked(self) -> int:
        with self.lock:
            return len(self.acks)


def stored(url: str, batch: int) -> list[tuple]:
    from storage import db

    with db.plain(url) as p:
        rows = p.rows("SELECT l.id, l.comparison_id, l.request_id FROM label l JOIN comparison c "
                      "ON c.id = l.comparison_id WHERE c.batch_id = :b", {"b": batch})
    db.dispose(url)
    return rows


def crash_while_labelling(annotators: int = 16, pairs: int = 3000, warm: int = 40, down: float = 5.0,
                          after: float = 8.0) -> dict[str, Any]:
    """The scenario; returns its counts (see the module's docstring)."""
    with scratch("paws-faults-") as work:
        return _crash(work, annotators, pairs, warm, down, after)


def _crash(work: Path, annotators: int, pairs: int, warm: int, down: float, after: float) -> dict[str, Any]:
    with Cluster(durable=True) as cluster:
        url = cluster.url(cluster.create_database())
        batch, tokens = setup(url, pairs, annotators)
        proc, base = serve(url, work / "paws-data", work / "serve.log")
        try:
            clients = Annotators(base, batch, tokens).start()
            deadline = time.monotonic() + 120
            while clients.acked() < warm:
                if time.monotonic() > deadline:
                    raise RuntimeError(f"only {clients.acked()} labels in 120 s before the crash")
                time.sleep(0.1)
            before = clients.acked()
            t_crash = time.monotonic()
            cluster.crash()
            time.sleep(down)
            with clients.lock:
                down_503 = clients.statuses[503]
                acked_down = sum(a["at"] > t_crash for a in clients.acks)
            cluster.start_again()
            t_up = time.monotonic()
            time.sleep(after)
            clients.join()
            servers_alive = proc.poll() is None
        finally:
            proc.terminate()
            proc.wait(timeout=60)
        rows = stored(url, batch)
    acks = clients.acks
    after_up = sorted(a["at"] for a in acks if a["at"] > t_up)
    by_request = Counter(r[2] for r in rows)
    by_pair = Counter(r[1] for r in rows)
    acked_ids = {(a["id"], a["comparison"], a["request_id"]) for a in acks}
    stored_ids = {(r[0], r[1], r[2]) for r in rows}
    counts = {
        "annotators": annotators,
        "acknowledged": len(acks),
        "acknowledged_before_crash": before,
        "acknowledged_while_down": acked_down,
        "acknowledged_after_restart": len(after_up),
        "stored": len(rows),
        "lost": len(acked_ids - stored_ids),
        "not_acknowledged": len(stored_ids - acked_ids),
        "duplicated": sum(n - 1 for n in by_request.values() if n > 1) + sum(n - 1 for n in by_pair.values() if n > 1),
        "answers_503_while_down": down_503,
        "answers_503": clients.statuses[503],
        "answers_503_without_retry_after": clients.no_retry_after,
        "statuses": {str(k): v for k, v in sorted(clients.statuses.items(), key=str)},
        "unexpected": clients.unexpected[:10],
        "first_label_after_restart_s": round(after_up[0] - t_up, 2) if after_up else None,
        "down_s": round(t_up - t_crash, 2),
        "servers_alive": servers_alive,
    }
    return counts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--annotators", type=int, default=16)
    ap.add_argument("--pairs", type=int, default=3000)
    ap.add_argument("--down", type=float, default=5.0, help="seconds between the crash and the start")
    ap.add_argument("--after", type=float, default=8.0, help="seconds of labelling after the start")
    a = ap.parse_args()
    print(json.dumps(crash_while_labelling(a.annotators, a.pairs, down=a.down, after=a.after)))


if __name__ == "__main__":
    main()
