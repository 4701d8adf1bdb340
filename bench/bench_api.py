"""API latency under 50 concurrent simulated annotators on loopback: each one asks for its next
pair and posts an answer, in a loop, against a real uvicorn server on a real SQLite file.

The batch's clips are marked rendered without rendering (next-pair and label never read the
files), so the numbers are the API's own.

    .venv/bin/python bench/bench_api.py [--annotators 50] [--pairs 1000]
"""

from __future__ import annotations

import argparse
import asyncio
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

import numpy as np


def setup(tmp: Path, pairs: int, annotators: int) -> tuple[int, list[str]]:
    os.environ["PAWS_DATA_DIR"] = str(tmp / "data")
    from sqlalchemy import update

    from storage import db
    from storage.clips import Clip
    from storage.labels import create_annotator
    from trainer.behaviour.datasets import create_dataset
    from trainer.cli.studio import create_human_batch

    ds = create_dataset("door-open-v3", episodes_per_level=3, segments=2 * pairs, seed=0, workers=1)
    batch, _ = create_human_batch(ds.id, pairs)
    with db.session() as s:
        s.execute(update(Clip).values(status="rendered", path="none.mp4", frames=64, bytes=1))
        tokens = [create_annotator(s, f"bench{i}")[1] for i in range(annotators)]
    return batch.id, tokens


async def annotator(client, batch: int, token: str, until: float, lat: dict) -> None:
    h = {"Authorization": f"Bearer {token}"}
    while time.perf_counter() < until:
        t0 = time.perf_counter()
        r = await client.get(f"/api/label/next?batch={batch}&n=1", headers=h)
        lat["next"].append(time.perf_counter() - t0)
        comps = r.json()["comparisons"]
        if not comps:
            return
        body = {"comparison_id": comps[0]["id"], "choice": "left", "request_id": uuid.uuid4().hex}
        t0 = time.perf_counter()
        r = await client.post("/api/label", json=body, headers=h)
        lat["label"].append(time.perf_counter() - t0)
        assert r.status_code == 200, r.text


async def run(base: str, batch: int, tokens: list[str], seconds: float) -> dict:
    import httpx

    lat: dict = {"next": [], "label": []}
    limits = httpx.Limits(max_connections=len(tokens))
    async with httpx.AsyncClient(base_url=base, limits=limits, timeout=60) as client:
        until = time.perf_counter() + seconds
        await asyncio.gather(*(annotator(client, batch, t, until, lat) for t in tokens))
    return lat


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--annotators", type=int, default=50)
    ap.add_argument("--pairs", type=int, default=1000)
    ap.add_argument("--seconds", type=float, default=20.0)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="paws-bench-api-"))
    server = None
    try:
        batch, tokens = setup(tmp, args.pairs, args.annotators)
        with socket.socket() as sock:
            sock.bind(("127.0.0.1", 0))
            port = sock.getsockname()[1]
        env = dict(os.environ, PAWS_ADMIN_TOKEN="bench")
        server = subprocess.Popen([sys.executable, "-m", "uvicorn", "server.app:create_app", "--factory",
                                   "--port", str(port), "--log-level", "warning"], env=env)
        import httpx

        for _ in range(100):
            try:
                if httpx.get(f"http://127.0.0.1:{port}/api/health").status_code == 200:
                    break
            except httpx.HTTPError:
                time.sleep(0.2)
        t0 = time.perf_counter()
        lat = asyncio.run(run(f"http://127.0.0.1:{port}", batch, tokens, args.seconds))
        dt = time.perf_counter() - t0
        for k in ("next", "label"):
            ms = np.array(lat[k]) * 1000
            print(f"{k:>5}: {len(ms)} requests, p50 {np.percentile(ms, 50):.1f} ms, "
                  f"p99 {np.percentile(ms, 99):.1f} ms  ({args.annotators} concurrent annotators)")
        print(f"labels stored: {len(lat['label'])} in {dt:.1f} s = {len(lat['label']) / dt:.0f} labels/s")
    finally:
        if server is not None:
            server.terminate()
            server.wait(timeout=10)
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
