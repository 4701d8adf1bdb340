"""The label store under load, per backend: simulated annotators in a closed loop (each asks for
its next pair, answers it, and retries one answer in ten with the same request id, as a client
whose response got lost would) against a real `paws serve` on loopback: SQLite with one process,
PostgreSQL (a throwaway cluster, fsync on) with `--workers 2`, or any `backend:processes` list.

Prints the closed-loop rate and p50 / p99 latency per route, then checks what the store holds:
no pair handed to two annotators, one label per answered pair, every retry answered with the
label it repeats. The batch's clips are marked rendered without rendering (next-pair and label
never read the files), so the numbers are the API's and the store's own.

    .venv/bin/python bench/bench_store.py [--configs sqlite:1,postgresql:2] [--annotators 50]
        [--pairs 1000] [--seconds 20]
"""

from __future__ import annotations

import argparse
import asyncio
import os
import random
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # this tree's code (and tests.pgcluster, for PostgreSQL)

ADMIN = "bench"


def setup(data: Path, pairs: int, annotators: int) -> tuple[int, list[str]]:
    """A dataset, a human batch of `pairs` pairs with its clips marked rendered, and annotators."""
    os.environ["PAWS_DATA_DIR"] = str(data)
    os.environ.setdefault("MUJOCO_GL", "egl")
    from sqlalchemy import update

    from storage import db
    from storage.clips import Clip
    from storage.labels import create_annotator
    from trainer.behaviour.datasets import create_dataset
    from trainer.cli.studio import create_human_batch

    ds = create_dataset("door-open-v3", episodes_per_level=3, segments=2 * pairs, seed=0, workers=1)
    batch, _ = create_human_batch(ds.id, pairs, min_viewing=False)
    with db.session() as s:
        s.execute(update(Clip).values(status="rendered", path="none.mp4", frames=64, bytes=1))
        tokens = [create_annotator(s, f"bench{i}")[1] for i in range(annotators)]
    return batch.id, tokens


async def send(client, rec: dict, method: str, url: str, **kw):
    """The request, sent again (as a client would) when the connection drops under it: a kept-alive
    connection the server closes as a request goes out. Counted in rec["resent"]."""
    import httpx

    for attempt in range(3):
        try:
            return await client.request(method, url, **kw)
        except httpx.TransportError:
            rec["resent"] += 1
            if attempt == 2:
                raise
    raise AssertionError("unreachable")


async def annotator(client, batch: int, token: str, until: float, rec: dict) -> None:
    h = {"Authorization": f"Bearer {token}"}
    while time.perf_counter() < until:
        t0 = time.perf_counter()
        r = await send(client, rec, "GET", f"/api/label/next?batch={batch}&n=1", headers=h)
        rec["lat"]["next"].append(time.perf_counter() - t0)
        assert r.status_code == 200, r.text
        comps = r.json()["comparisons"]
        if not comps:
            return
        cid = comps[0]["id"]
        rec["handed"].setdefault(cid, set()).add(token)
        body = {"comparison_id": cid, "choice": random.choice(["left", "right", "equal"]),
                "request_id": uuid.uuid4().hex}
        t0 = time.perf_counter()
        r = await send(client, rec, "POST", "/api/label", json=body, headers=h)
        rec["lat"]["label"].append(time.perf_counter() - t0)
        assert r.status_code in (200, 201), r.text
        rec["answered"].append(cid)
        if random.random() < 0.1:  # the same request again: the stored label comes back, nothing is added
            t0 = time.perf_counter()
            again = await send(client, rec, "POST", "/api/label", json=body, headers=h)
            rec["lat"]["label retry"].append(time.perf_counter() - t0)
            assert again.status_code == 200 and again.json()["id"] == r.json()["id"], again.text


async def load(base: str, batch: int, tokens: list[str], seconds: float) -> dict:
    import httpx

    rec: dict = {"lat": {"next": [], "label": [], "label retry": []}, "handed": {}, "answered": [], "resent": 0}
    limits = httpx.Limits(max_connections=len(tokens))
    async with httpx.AsyncClient(base_url=base, limits=limits, timeout=60) as client:
        until = time.perf_counter() + seconds
        await asyncio.gather(*(annotator(client, batch, t, until, rec) for t in tokens))
    return rec


def serve(env: dict, port: int, workers: int, log: Path) -> subprocess.Popen:
    import httpx

    cmd = [sys.executable, "-m", "trainer.cli", "serve", "--port", str(port)]
    if workers > 1:
        cmd += ["--workers", str(workers)]
    proc = subprocess.Popen(cmd, env=env, stdout=log.open("w"), stderr=subprocess.STDOUT, cwd=ROOT)
    for _ in range(300):
        if proc.poll() is not None:
            raise RuntimeError(f"the server exited: {log.read_text()[-2000:]}")
        try:
            if httpx.get(f"http://127.0.0.1:{port}/api/health").status_code == 200:
                return proc
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    raise RuntimeError("the server did not start")


def check(rec: dict, url: str, batch: int) -> str:
    """What the store holds after the run, against what the clients saw."""
    from sqlalchemy import create_engine, text

    twice = sum(len(who) > 1 for who in rec["handed"].values())
    with create_engine(url).connect() as c:
        labels = c.execute(text("SELECT count(*), count(DISTINCT comparison_id), count(DISTINCT request_id) FROM label "
                                "JOIN comparison ON comparison.id = label.comparison_id WHERE batch_id = :b"),
                           {"b": batch}).one()
    ok = twice == 0 and labels[0] == labels[1] == labels[2] == len(rec["answered"]) == len(set(rec["answered"]))
    return (f"pairs handed to two annotators: {twice}; labels stored {labels[0]} for {labels[1]} pairs "
            f"({len(rec['answered'])} answers posted) -> {'OK' if ok else 'WRONG'}")


def one(config: str, pristine: Path, batch: int, tokens: list[str], args: argparse.Namespace, work: Path) -> None:
    backend, _, n = config.partition(":")
    workers = int(n or 1)
    data = work / f"data-{config.replace(':', '-')}"
    shutil.copytree(pristine, data)
    env = dict(os.environ, PAWS_ADMIN_TOKEN=ADMIN, PAWS_DATA_DIR=str(data))
    env.pop("PAWS_DATABASE_URL", None)
    cluster = None
    url = f"sqlite:///{data / 'paws.sqlite'}"
    try:
        if backend == "postgresql":
            from storage import db
            from tests.pgcluster import Cluster

            cluster = Cluster(durable=True).start()
            url = cluster.url(cluster.create_database("paws"))
            db.copy_store(data / "paws.sqlite", url)
            db.dispose(url)
            env["PAWS_DATABASE_URL"] = url
        elif backend != "sqlite":
            raise SystemExit(f"unknown backend {backend!r}")
        with socket.socket() as sock:
            sock.bind(("127.0.0.1", 0))
            port = sock.getsockname()[1]
        log = work / f"server-{config.replace(':', '-')}.log"
        server = serve(env, port, workers, log)
        try:
            t0 = time.perf_counter()
            rec = asyncio.run(load(f"http://127.0.0.1:{port}", batch, tokens, args.seconds))
            dt = time.perf_counter() - t0
        except BaseException:
            print(f"{config} failed; the server's log ends:\n{log.read_text()[-3000:]}", flush=True)
            raise
        finally:
            server.terminate()
            server.wait(timeout=30)
        print(f"{backend}, {workers} process{'es' if workers > 1 else ''}, {args.annotators} annotators:")
        for route, lat in rec["lat"].items():
            ms = np.array(lat) * 1000
            if len(ms):
                print(f"  {route:>11}: {len(ms):6d} requests {len(ms) / dt:7.1f}/s  p50 {np.percentile(ms, 50):6.1f} ms  "
                      f"p99 {np.percentile(ms, 99):6.1f} ms")
        print(f"  labels: {len(rec['answered'])} in {dt:.1f} s = {len(rec['answered']) / dt:.0f} labels/s (closed loop); "
              f"requests resent after a dropped connection: {rec['resent']}")
        print("  " + check(rec, url, batch), flush=True)
        text = log.read_text()
        print(f"  server log: {text.count('Traceback')} tracebacks, {text.count(' died')} processes replaced")
    finally:
        if cluster is not None:
            cluster.stop()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--configs", default="sqlite:1,postgresql:2", help="backend:processes, comma-separated")
    ap.add_argument("--annotators", type=int, default=50)
    ap.add_argument("--pairs", type=int, default=1000)
    ap.add_argument("--seconds", type=float, default=20.0)
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="paws-bench-store-"))
    try:
        pristine = work / "pristine"
        batch, tokens = setup(pristine, args.pairs, args.annotators)
        for config in args.configs.split(","):
            one(config.strip(), pristine, batch, tokens, args, work)
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
