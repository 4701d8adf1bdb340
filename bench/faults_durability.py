"""What a durable SQLite commit costs the label API: `synchronous=FULL` (the store's setting,
`storage.db.SQLITE_SYNCHRONOUS`: the log synced at every commit, an acknowledged label survives a
power cut) against `NORMAL` (synced at checkpoints only: it survives a crash of the process, not
of the machine), in one run on one machine.

`paws serve` (one process) on a fresh copy of one SQLite store per round, the setting given to
the server's process before it starts; N annotators (threads with httpx, `bench/faults_pg.py`)
ask for a pair and answer it at once for `--seconds`. Rounds alternate NORMAL, FULL, NORMAL,
FULL so that what the machine's other work does to the figures falls on both. Prints the labels/s
of each round, every round's acknowledged and stored labels, and FULL's rate over NORMAL's.

`--store postgresql`: what the pool's ping before each checkout (`pool_pre_ping`, which lets a
server go on after PostgreSQL restarted) costs instead: `paws serve` (one process) on a throwaway
cluster with fsync on, rounds alternating the ping off and on, each on a fresh copy of one
database.

    .venv/bin/python -m bench.faults_durability [--store sqlite|postgresql] [--annotators 8]
        [--seconds 15] [--rounds 2]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from bench.faults_pg import Annotators, serve, setup, stored
from devtools.pgcluster import Cluster
from storage import db

# The settings compared, per store: (name, Python run in the server's process before it starts).
SQLITE_MODES = [(m, f"import storage.db\nstorage.db.SQLITE_SYNCHRONOUS = {m!r}") for m in ("NORMAL", "FULL")]
PING_MODES = [("no_ping", "import storage.db\nmake = storage.db.create_engine\n"
                          "storage.db.create_engine = lambda *a, **k: make(*a, **dict(k, pool_pre_ping=False))"),
              ("ping", "")]


def labels_per_s(url: str, folder: Path, batch: int, tokens: list[str], mode: tuple[str, str], seconds: float) -> dict:
    # One process: the setting is made in it (the processes of --workers N would import afresh).
    proc, base = serve(url, folder, folder / "serve.log", workers=1, prelude=mode[1])
    try:
        clients = Annotators(base, batch, tokens).start()
        time.sleep(3)  # the first requests (tokens looked up, connections opened) are not counted
        n0, t0 = clients.acked(), time.monotonic()
        time.sleep(seconds)
        n1, t1 = clients.acked(), time.monotonic()
        clients.join()
    finally:
        proc.terminate()
        proc.wait(timeout=60)
    rows = stored(url, batch)
    return {"mode": mode[0], "labels_per_s": round((n1 - n0) / (t1 - t0), 1), "acknowledged": len(clients.acks),
            "stored": len(rows), "unexpected": len(clients.unexpected)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--store", choices=("sqlite", "postgresql"), default="sqlite")
    ap.add_argument("--annotators", type=int, default=8)
    ap.add_argument("--pairs", type=int, default=4000)
    ap.add_argument("--seconds", type=float, default=15.0)
    ap.add_argument("--rounds", type=int, default=2)
    a = ap.parse_args()
    modes = SQLITE_MODES if a.store == "sqlite" else PING_MODES
    work = Path(tempfile.mkdtemp(prefix="paws-durability-"))
    try:
        with contextlib.ExitStack() as stack:
            if a.store == "sqlite":
                template = work / "template" / "paws.sqlite"
                batch, tokens = setup(db.database_url(template), a.pairs, a.annotators)
                db.dispose(template)
            else:
                cluster = stack.enter_context(Cluster(durable=True))
                name = cluster.create_database()
                batch, tokens = setup(cluster.url(name), a.pairs, a.annotators)
            runs = []
            for i in range(a.rounds):
                for mode in modes:
                    folder = work / f"{mode[0]}{i}"
                    folder.mkdir(parents=True)
                    if a.store == "sqlite":
                        shutil.copy(template, folder / "paws.sqlite")
                        url = db.database_url(folder / "paws.sqlite")
                    else:
                        url = cluster.url(cluster.create_database(template=name))
                    runs.append(labels_per_s(url, folder, batch, tokens, mode, a.seconds))
                    print(json.dumps(runs[-1]), flush=True)
        rate = {m: statistics.mean(r["labels_per_s"] for r in runs if r["mode"] == m) for m, _ in modes}
        (m0, _), (m1, _) = modes
        print(json.dumps({"store": a.store, "annotators": a.annotators, "seconds": a.seconds,
                          f"{m0}_labels_per_s": round(rate[m0], 1), f"{m1}_labels_per_s": round(rate[m1], 1),
                          f"{m1}_over_{m0}": round(rate[m1] / rate[m0], 2)}))
    finally:
        shutil.rmtree(work, ignore_errors=True)

if __name__ == "__main__":
    main()
