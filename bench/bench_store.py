"""The label store under load, per backend, against a real `paws serve` on loopback: SQLite with
one process, PostgreSQL (a throwaway cluster, fsync on) with `--workers 2`, or any
`backend:processes` list.

- Closed loop (the default): simulated annotators each ask for their next pair, answer it at
  once, and retry one answer in ten with the same request id, as a client whose response got
  lost would. Prints the rate it reaches.
- Open loop (`--open-loop N`, default 500 annotators): each annotator answers on its own
  schedule, a pair every `--think` s on average (exponential think times), whatever the server's
  latency, so the offered rate is N / think answers a second; answers that start more than a
  second behind their schedule are counted (the server not keeping up). `--with-open-loop N`
  runs one after the closed loop, on a fresh copy of the store (`--with-open-loop 50 --think 2`:
  the 25 labels/s at which the latency goal is set).
- `--kill-one` (with a backend of 2 or more processes): halfway through, one server worker
  process (a child of the `paws serve` this bench started) is killed with SIGKILL; uvicorn's
  supervisor starts another, and clients resend a request whose connection failed, with the same
  request id.

- The bare reference (closed loop, unless `--no-bare`): the same number of clients posting to
  one FastAPI route that inserts one row into a SQLite file in WAL mode (`bench/bare_route.py`)
  on the same uvicorn. The last line is each configuration's requests/s over the bare route's.

Prints p50 / p99 latency per route, also over the warm requests (all but each annotator's first
answer, whose requests find the server cold for them), and labels/s, then checks what the store holds against what
the clients were told: no pair handed to two annotators, every answer acknowledged with 200/201
stored (its request id on its pair), no pair with two labels, no label that no client was told
of; every retry answered with the label it repeats. The batch's clips are marked rendered
without rendering (next-pair and label never read the files), so the numbers are the API's and
the store's own.

    .venv/bin/python -m bench.bench_store [--configs sqlite:1,postgresql:2] [--annotators 50]
        [--pairs 1000] [--seconds 20] [--open-loop [N] | --with-open-loop N] [--think 10] [--kill-one]
"""

from __future__ import annotations

import argparse
import asyncio
import json as _json
import os
import random
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path
from typing import Optional

import numpy as np

from bench.record import report

ROOT = Path(__file__).resolve().parent.parent

ADMIN = "bench"


def setup(data: Path, pairs: int, annotators: int) -> tuple[int, list[str]]:
    """A dataset, a human batch of `pairs` pairs with its clips marked rendered, and annotators."""
    os.environ["PAWS_DATA_DIR"] = str(data)
    os.environ.setdefault("MUJOCO_GL", "egl")
    from sqlalchemy import update

    from storage import db
    from storage.batchspec import BatchSpec
    from storage.clips import Clip
    from storage.labels import create_annotator
    from trainer.behaviour.datasets import create_dataset
    from trainer.labelling.batches import make_batch_here

    ds = create_dataset("door-open-v3", episodes_per_level=3, segments=2 * pairs, seed=0, workers=1)
    batch, _ = make_batch_here(BatchSpec(dataset_id=ds.id, n_pairs=pairs, min_viewing=False))
    with db.session() as s:
        s.execute(update(Clip).values(status="rendered", path="none.mp4", frames=64, bytes=1))
        tokens = [create_annotator(s, f"bench{i}")[1] for i in range(annotators)]
    return batch.id, tokens


class TransportError(Exception):
    """The connection failed under a request (refused, reset, closed mid-response)."""


class Response:
    def __init__(self, status_code: int, body: bytes):
        self.status_code, self.content = status_code, body

    @property
    def text(self) -> str:
        return self.content.decode("utf-8", "replace")

    def json(self):
        return _json.loads(self.content)


class Client:
    """A minimal HTTP/1.1 client on asyncio streams: kept-alive connections, JSON bodies. The
    clients of this benchmark run in one process on the server's machine, so what a request costs
    them is taken from the server: httpx took about 10 ms of CPU a request here (the bare route's
    server was 25 % busy with 50 httpx clients on a spare core), this takes a small part of that."""

    def __init__(self, base: str, timeout: float = 60.0):
        host, _, port = base.removeprefix("http://").partition(":")
        self.host, self.port, self.timeout = host, int(port), timeout
        self.idle: list[tuple[asyncio.StreamReader, asyncio.StreamWriter, float]] = []  # last used

    async def __aenter__(self) -> Client:
        return self

    async def __aexit__(self, *_exc) -> None:
        for _, writer, _ in self.idle:
            writer.close()
        self.idle.clear()

    async def request(self, method: str, url: str, json: Optional[dict] = None,
                      headers: Optional[dict] = None) -> Response:
        body = b"" if json is None else _json.dumps(json).encode()
        head = [f"{method} {url} HTTP/1.1", f"Host: {self.host}:{self.port}", f"Content-Length: {len(body)}"]
        if json is not None:
            head.append("Content-Type: application/json")
        head += [f"{k}: {v}" for k, v in (headers or {}).items()]
        raw = ("\r\n".join(head) + "\r\n\r\n").encode() + body
        # uvicorn closes a connection idle for 5 s: one idle for 4 s is not sent on again
        while self.idle and time.monotonic() - self.idle[-1][2] > 4.0:
            self.idle.pop()[1].close()
        try:
            reader, writer = (self.idle.pop()[:2] if self.idle
                              else await asyncio.open_connection(self.host, self.port))
        except OSError as e:
            raise TransportError(str(e)) from e
        try:
            writer.write(raw)
            status, length, close = await asyncio.wait_for(self._head(reader), self.timeout)
            content = await asyncio.wait_for(reader.readexactly(length), self.timeout)
        except (OSError, asyncio.IncompleteReadError, ValueError) as e:
            writer.close()
            raise TransportError(repr(e)) from e
        if close:
            writer.close()
        else:
            self.idle.append((reader, writer, time.monotonic()))
        return Response(status, content)

    async def post(self, url: str, json: Optional[dict] = None, headers: Optional[dict] = None) -> Response:
        return await self.request("POST", url, json=json, headers=headers)

    @staticmethod
    async def _head(reader: asyncio.StreamReader) -> tuple[int, int, bool]:
        lines = (await reader.readuntil(b"\r\n\r\n")).decode("latin-1").split("\r\n")
        status = int(lines[0].split()[1])
        fields = {k.strip().lower(): v.strip() for k, _, v in (x.partition(":") for x in lines[1:] if x)}
        return status, int(fields.get("content-length", 0)), fields.get("connection", "").lower() == "close"


async def send(client, rec: dict, method: str, url: str, **kw):
    """The request, sent again (as a client would, the same request id in the same body) when
    its connection fails under it (a kept-alive connection the server closes as a request goes
    out, a server process killed mid-request: counted in rec["resent"]) or the server answers
    with an error (counted in rec["errors"])."""
    attempts = rec.get("attempts", 3)
    for attempt in range(attempts):
        try:
            r = await client.request(method, url, **kw)
            if r.status_code < 500 or attempt == attempts - 1:
                return r
            # a server error (an overloaded server's pool timeout): counted, and sent again
            rec["errors"].append((url.split("?")[0], r.status_code, r.text[:200]))
        except TransportError:
            rec["resent"] += 1
            if attempt == attempts - 1:
                raise
            await asyncio.sleep(min(1.0, 0.05 * 2 ** attempt))
    raise AssertionError("unreachable")


def timed(rec: dict, route: str, seconds: float, first: bool) -> None:
    """A request's latency, also among the warm ones unless it was its annotator's first answer
    (whose requests find the server cold for them: a token looked up, a connection opened)."""
    rec["lat"][route].append(seconds)
    if not first:
        rec["warm"][route].append(seconds)


async def answer_one(client, batch: int, token: str, rec: dict, first: bool = False) -> bool:
    """Ask for the next pair and answer it (timed per route); False when the batch has none left."""
    h = {"Authorization": f"Bearer {token}"}
    t0 = time.perf_counter()
    r = await send(client, rec, "GET", f"/api/label/next?batch={batch}&n=1", headers=h)
    timed(rec, "next", time.perf_counter() - t0, first)
    assert r.status_code == 200, r.text
    comps = r.json()["comparisons"]
    if not comps:
        return False
    cid = comps[0]["id"]
    rec["handed"].setdefault(cid, set()).add(token)
    body = {"comparison_id": cid, "choice": random.choice(["left", "right", "equal"]),
            "request_id": uuid.uuid4().hex}
    t0 = time.perf_counter()
    r = await send(client, rec, "POST", "/api/label", json=body, headers=h)
    timed(rec, "label", time.perf_counter() - t0, first)
    assert r.status_code in (200, 201), r.text
    rec["answered"].append(cid)
    rec["acked"][body["request_id"]] = cid
    if random.random() < 0.1:  # the same request again: the stored label comes back, nothing is added
        t0 = time.perf_counter()
        again = await send(client, rec, "POST", "/api/label", json=body, headers=h)
        timed(rec, "label retry", time.perf_counter() - t0, first)
        assert again.status_code == 200 and again.json()["id"] == r.json()["id"], again.text
    return True


async def annotator(client, batch: int, token: str, until: float, rec: dict) -> None:
    """Closed loop: the next answer as soon as the last one is acknowledged."""
    first = True
    while time.perf_counter() < until:
        if not await answer_one(client, batch, token, rec, first):
            return
        first = False


async def open_annotator(client, batch: int, token: str, until: float, rec: dict, think: float) -> None:
    """Open loop: answers at scheduled times, think times exponential with mean `think` s."""
    due = time.perf_counter() + random.expovariate(1 / think)
    first = True
    while due < until and time.perf_counter() < until:  # a server behind schedule is not caught up on afterwards
        wait = due - time.perf_counter()
        if wait > 0:
            await asyncio.sleep(wait)
        elif wait < -1.0:
            rec["late"] += 1
        if not await answer_one(client, batch, token, rec, first):
            return
        first = False
        due += random.expovariate(1 / think)


async def load(base: str, batch: int, tokens: list[str], args: argparse.Namespace,
               kill=None) -> dict:
    rec: dict = {"lat": {"next": [], "label": [], "label retry": []},
                 "warm": {"next": [], "label": [], "label retry": []}, "handed": {}, "answered": [], "acked": {},
                 "resent": 0, "late": 0, "errors": [], "attempts": 10, "killed": None}
    async with Client(base) as client:
        until = time.perf_counter() + args.seconds
        if args.open_loop:
            clients = [open_annotator(client, batch, t, until, rec, args.think) for t in tokens]
        else:
            clients = [annotator(client, batch, t, until, rec) for t in tokens]
        if kill is not None:
            clients.append(kill(rec))
        await asyncio.gather(*clients)
    return rec


def children(pid: int) -> list[int]:
    """The processes whose parent is `pid` (from /proc)."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat[stat.rindex(")") + 2:].split()[1]) == pid:
                found.append(int(entry.name))
    return sorted(found)


def cpu_seconds(pid: int) -> float:
    """CPU time (user + system) of process `pid` and of its live descendants."""
    total, todo = 0.0, [pid]
    while todo:
        p = todo.pop()
        todo += children(p)
        try:
            fields = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    return total


def server_workers(pid: int) -> list[int]:
    """The uvicorn worker processes of the `paws serve` whose process is `pid` (its children,
    multiprocessing's resource tracker apart)."""
    out = []
    for child in children(pid):
        try:
            cmd = Path(f"/proc/{child}/cmdline").read_bytes()
        except OSError:
            continue
        if b"resource_tracker" not in cmd:
            out.append(child)
    return out


def killer(server: subprocess.Popen, after: float):
    """A client of the load that kills one server worker process `after` s in, then waits until
    the supervisor has started its replacement."""
    async def kill(rec: dict) -> None:
        await asyncio.sleep(after)
        before = server_workers(server.pid)
        if len(before) < 2:
            raise RuntimeError(f"--kill-one wants a server of 2 or more worker processes, found {before}")
        victim = before[0]
        os.kill(victim, signal.SIGKILL)
        t0 = time.perf_counter()
        while True:
            now = server_workers(server.pid)
            if victim not in now and len(now) == len(before):
                break
            if time.perf_counter() - t0 > 60:
                raise RuntimeError(f"the killed worker {victim} was not replaced: {now}")
            await asyncio.sleep(0.1)
        rec["killed"] = (victim, [p for p in now if p not in before], time.perf_counter() - t0)
    return kill


def serve(env: dict, port: int, workers: int, log: Path) -> subprocess.Popen:
    import httpx

    cmd = [sys.executable, "-m", "cli", "serve", "--port", str(port)]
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


async def bare_client(client, until: float, lat: list) -> None:
    while time.perf_counter() < until:
        t0 = time.perf_counter()
        r = await client.post("/bare", json={"request_id": uuid.uuid4().hex, "choice": "left"})
        lat.append(time.perf_counter() - t0)
        assert r.status_code == 200, r.text


def bare_reference(clients: int, seconds: float, work: Path) -> float:
    """Requests/s of the bare route (`bench/bare_route.py`) under `clients` closed-loop clients."""
    import httpx

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    log = work / "server-bare.log"
    env = dict(os.environ, BARE_DB=str(work / "bare.sqlite"))
    proc = subprocess.Popen([sys.executable, "-m", "uvicorn", "bench.bare_route:app",
                             "--port", str(port), "--log-level", "info"],
                            env=env, stdout=log.open("w"), stderr=subprocess.STDOUT, cwd=ROOT)
    try:
        for _ in range(300):
            if proc.poll() is not None:
                raise RuntimeError(f"the bare server exited: {log.read_text()[-2000:]}")
            try:
                httpx.post(f"http://127.0.0.1:{port}/bare", json={"request_id": "up", "choice": "left"})
                break
            except httpx.HTTPError:
                time.sleep(0.2)

        async def run() -> list:
            lat: list = []
            async with Client(f"http://127.0.0.1:{port}") as client:
                until = time.perf_counter() + seconds
                await asyncio.gather(*[bare_client(client, until, lat) for _ in range(clients)])
            return lat

        t0, cpu0 = time.perf_counter(), cpu_seconds(proc.pid)
        lat = asyncio.run(run())
        dt, cpu = time.perf_counter() - t0, cpu_seconds(proc.pid) - cpu0
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    ms = np.array(lat) * 1000
    print(f"bare route (one SQLite insert, WAL), 1 process, closed loop, {clients} clients, {seconds:g} s:\n"
          f"  {'bare':>11}: {len(ms):6d} requests {len(ms) / dt:7.1f}/s  p50 {np.percentile(ms, 50):6.1f} ms  "
          f"p99 {np.percentile(ms, 99):6.1f} ms\n"
          f"  server CPU: {cpu / dt:.0%} of a core, {1000 * cpu / len(ms):.1f} ms a request", flush=True)
    return len(ms) / dt


def check(rec: dict, url: str, batch: int) -> tuple[str, bool]:
    """What the store holds after the run, against what the clients were told."""
    from sqlalchemy import create_engine, text

    twice = sum(len(who) > 1 for who in rec["handed"].values())
    eng = create_engine(url)
    with eng.connect() as c:
        stored = c.execute(text("SELECT request_id, comparison_id FROM label JOIN comparison "
                                "ON comparison.id = label.comparison_id WHERE batch_id = :b"), {"b": batch}).all()
    eng.dispose()
    held = {rid: cid for rid, cid in stored}
    lost = sum(held.get(rid) != cid for rid, cid in rec["acked"].items())
    duplicated = len(stored) - len({cid for _, cid in stored})
    unacked = sum(rid not in rec["acked"] for rid in held)
    ok = twice == lost == duplicated == unacked == 0 and len(rec["answered"]) == len(set(rec["answered"]))
    return (f"pairs handed to two annotators: {twice}; answers acknowledged {len(rec['acked'])}, "
            f"labels stored {len(stored)}: lost {lost}, duplicated {duplicated}, never acknowledged {unacked} "
            f"-> {'OK' if ok else 'WRONG'}"), ok


def one(config: str, pristine: Path, batch: int, tokens: list[str], args: argparse.Namespace, work: Path,
        failures: list[str]) -> float:
    """Runs the load on one configuration; returns its requests/s (all routes)."""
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
            from devtools.pgcluster import Cluster
            from storage import db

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
        kill = None
        if args.kill_one:
            if workers < 2:
                raise SystemExit(f"--kill-one needs a backend of 2 or more processes, got {config}")
            kill = killer(server, args.seconds / 2)
        try:
            t0, cpu0 = time.perf_counter(), cpu_seconds(server.pid)
            rec = asyncio.run(load(f"http://127.0.0.1:{port}", batch, tokens, args, kill))
            dt, cpu = time.perf_counter() - t0, cpu_seconds(server.pid) - cpu0
        except BaseException:
            print(f"{config} failed; the server's log ends:\n{log.read_text()[-3000:]}", flush=True)
            raise
        finally:
            server.terminate()
            server.wait(timeout=30)
        mode = (f"open loop, {len(tokens)} annotators answering every {args.think:g} s on average"
                if args.open_loop else f"closed loop, {len(tokens)} annotators")
        print(f"{backend}, {workers} process{'es' if workers > 1 else ''}, {mode}, {args.seconds:g} s:")
        for route, lat in rec["lat"].items():
            ms, warm = np.array(lat) * 1000, np.array(rec["warm"][route]) * 1000
            if len(ms):
                print(f"  {route:>11}: {len(ms):6d} requests {len(ms) / dt:7.1f}/s  p50 {np.percentile(ms, 50):6.1f} ms  "
                      f"p99 {np.percentile(ms, 99):6.1f} ms"
                      + (f"  (warm: p50 {np.percentile(warm, 50):6.1f} ms  p99 {np.percentile(warm, 99):6.1f} ms)"
                         if len(warm) else ""))
        print(f"  labels: {len(rec['answered'])} in {dt:.1f} s = {len(rec['answered']) / dt:.1f} labels/s; "
              f"requests resent after a failed connection: {rec['resent']}"
              + (f"; answers started over 1 s late: {rec['late']}" if args.open_loop else ""))
        requests = sum(len(lat) for lat in rec["lat"].values())
        print(f"  server CPU{' (the server processes, not PostgreSQL)' if backend == 'postgresql' else ''}: "
              f"{cpu / dt:.0%} of a core, {1000 * cpu / max(requests, 1):.1f} ms a request"
              + (" (a killed process's share is missing)" if args.kill_one else ""))
        if rec["killed"] is not None:
            victim, new, took = rec["killed"]
            print(f"  killed server worker {victim} with SIGKILL at {args.seconds / 2:g} s; "
                  f"replaced by {new} within {took:.1f} s")
        if rec["errors"]:
            kinds: dict = {}
            for route, code, _ in rec["errors"]:
                kinds[f"{route} {code}"] = kinds.get(f"{route} {code}", 0) + 1
            print(f"  server errors (each request sent again): "
                  f"{', '.join(f'{k}: {v}' for k, v in sorted(kinds.items()))}; the first: {rec['errors'][0][2]!r}")
        line, ok = check(rec, url, batch)
        print("  " + line, flush=True)
        text = log.read_text()
        print(f"  server log: {text.count('Traceback')} tracebacks, {text.count(' died')} processes replaced")
        if not ok:
            failures.append(config)
        return sum(len(lat) for lat in rec["lat"].values()) / dt
    finally:
        if cluster is not None:
            cluster.stop()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--configs", default="sqlite:1,postgresql:2", help="backend:processes, comma-separated")
    ap.add_argument("--annotators", type=int, default=50, help="closed loop: how many annotators")
    ap.add_argument("--pairs", type=int, default=1000)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--open-loop", type=int, nargs="?", const=500, default=None, metavar="N",
                    help="open loop with N annotators (default 500), each answering every --think s on average")
    ap.add_argument("--with-open-loop", type=int, default=None, metavar="N",
                    help="after the closed loop, an open loop with N annotators on a fresh copy of the store")
    ap.add_argument("--think", type=float, default=10.0, help="open loop: mean think time (s), exponential")
    ap.add_argument("--kill-one", action="store_true",
                    help="kill -9 one server worker process halfway (backends of 2 or more processes)")
    ap.add_argument("--no-bare", action="store_true", help="skip the bare reference route")
    args = ap.parse_args()
    if args.open_loop and args.with_open_loop:
        raise SystemExit("--with-open-loop follows a closed loop; --open-loop replaces it")
    n = args.open_loop if args.open_loop else max(args.annotators, args.with_open_loop or 0)
    work = Path(tempfile.mkdtemp(prefix="paws-bench-store-"))
    failures: list[str] = []
    try:
        pristine = work / "pristine"
        batch, tokens = setup(pristine, args.pairs, n)
        configs = [config.strip() for config in args.configs.split(",")]
        rates = {config: one(config, pristine, batch, tokens[:n if args.open_loop else args.annotators], args, work,
                             failures) for config in configs}
        if args.with_open_loop:
            (work / "open").mkdir()
            opened = argparse.Namespace(**{**vars(args), "open_loop": args.with_open_loop})
            for config in configs:
                one(config, pristine, batch, tokens[:args.with_open_loop], opened, work / "open", failures)
        if not args.no_bare:
            bare = bare_reference(args.annotators, args.seconds, work)
            mode = "open loop" if args.open_loop else f"closed loop, {args.annotators} clients"
            for config, rate in rates.items():
                report(f"labelling API requests/s, {config}, {mode}, against a bare route", rate, bare,
                       "requests/s", "FastAPI + one SQLite insert, 1 process", goal=0.5,
                       command=f"bench_store.py --configs {config} --annotators {args.annotators} "
                               f"--pairs {args.pairs} --seconds {args.seconds:g}")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    if failures:
        raise SystemExit(f"the store's checks failed for {', '.join(failures)}")


if __name__ == "__main__":
    main()
