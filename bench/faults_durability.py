"""What a durable SQLite commit costs the label API: `synchronous=FULL` (the store's setting,
`storage.db.SQLITE_SYNCHRONOUS`: the log synced at every commit, an acknowledged label survives a
power cut) against `NORMAL` (synced at checkpoints only: it survives a crash of the process, not
of the machine), in one run on one machine.

`paws serve` (one process) on a fresh copy of one SQLite store per round, the setting given to
the server's process before it starts; N annotators (threads with httpx, `bench/faults_pg.py`)
ask for a pair and answer it at once for `--seconds`. Rounds alternate NORMAL, FULL, NORMAL,
FULL so that what the machine's other work does to the figures falls on both. Prints the labels/s
of each round, every round's acknowledged and stored labels, and FULL's rate over NORMAL's.

    .venv/bin/python -m bench.faults_durability [--annotators 8] [--seconds 15] [--rounds 2]
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from bench.faults_pg import Annotators, serve, setup, stored
from storage import db


def labels_per_s(template: Path, folder: Path, batch: int, tokens: list[str], mode: str, seconds: float) -> dict:
    folder.mkdir(parents=True)
    shutil.copy(template, folder / "paws.sqlite")
    url = db.database_url(folder / "paws.sqlite")
    proc, base = serve(url, folder, folder / "serve.log", workers=1,
                       prelude=f"import storage.db\nstorage.db.SQLITE_SYNCHRONOUS = {mode!r}")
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
    return {"mode": mode, "labels_per_s": round((n1 - n0) / (t1 - t0), 1), "acknowledged": len(clients.acks),
            "stored": len(rows), "unexpected": len(clients.unexpected)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--annotators", type=int, default=8)
    ap.add_argument("--pairs", type=int, default=20000)
    ap.add_argument("--seconds", type=float, default=15.0)
    ap.add_argument("--rounds", type=int, default=2)
    a = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="paws-durability-"))
    try:
        template = work / "template" / "paws.sqlite"
        batch, tokens = setup(db.database_url(template), a.pairs, a.annotators)
        db.dispose(template)
        runs = []
        for i in range(a.rounds):
            for mode in ("NORMAL", "FULL"):
                runs.append(labels_per_s(template, work / f"{mode}{i}", batch, tokens, mode, a.seconds))
                print(json.dumps(runs[-1]), flush=True)
        rate = {m: statistics.mean(r["labels_per_s"] for r in runs if r["mode"] == m) for m in ("NORMAL", "FULL")}
        print(json.dumps({"annotators": a.annotators, "seconds": a.seconds, "normal_labels_per_s": round(rate["NORMAL"], 1),
                          "full_labels_per_s": round(rate["FULL"], 1),
                          "full_over_normal": round(rate["FULL"] / rate["NORMAL"], 2)}))
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
