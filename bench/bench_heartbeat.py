"""A sweep's heartbeat of the runs it holds while they wait: the store's time for one beat over
`--jobs` held jobs, in one statement (`jobs.heartbeat_all`, what `sweep.holding` runs every 5 s)
against one commit a job (`jobs.heartbeat` in a loop), in a fresh SQLite store. Prints the wall
and CPU milliseconds a beat of each, the median over `--beats` beats.

    .venv/bin/python -m bench.bench_heartbeat [--jobs 137] [--beats 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from collections.abc import Callable


def timed(beat: Callable[[], object], beats: int) -> tuple[float, float]:
    """Median wall and CPU milliseconds of `beats` calls of `beat`."""
    wall, cpu = [], []
    for _ in range(beats):
        w, c = time.perf_counter(), time.process_time()
        beat()
        wall.append(1000 * (time.perf_counter() - w))
        cpu.append(1000 * (time.process_time() - c))
    return statistics.median(wall), statistics.median(cpu)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--jobs", type=int, default=137, help="held jobs (Table 1's waiting runs: 137)")
    ap.add_argument("--beats", type=int, default=5)
    args = ap.parse_args()
    if args.jobs < 1 or args.beats < 1:
        ap.error(f"--jobs and --beats must be at least 1, got {args.jobs} and {args.beats}")
    os.environ["PAWS_DATA_DIR"] = tempfile.mkdtemp(prefix="paws-bench-heartbeat-")
    from storage import db
    from storage import jobs as jobstore

    with db.session() as s:
        ids = [jobstore.hold(s, kind="train", payload={"i": i}, worker_id="bench").id for i in range(args.jobs)]

    def one_commit_a_job() -> None:
        with db.session() as s:
            for job_id in ids:
                jobstore.heartbeat(s, job_id=job_id)

    def one_statement() -> None:
        with db.session() as s:
            jobstore.heartbeat_all(s, ids)

    for name, beat in (("one commit a job", one_commit_a_job), ("one statement", one_statement)):
        wall, cpu = timed(beat, args.beats)
        print(f"{name:<17} {args.jobs} jobs: {wall:8.1f} ms wall, {cpu:7.1f} ms CPU a beat (median of {args.beats})")


if __name__ == "__main__":
    main()
