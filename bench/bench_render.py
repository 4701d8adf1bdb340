"""Clip rendering throughput at 256 px: whole clips (restore, render, H.264) on all cores against
the raw renderer (restore and render, nothing encoded) in the same processes at once. Both run in
a worker's kept render processes, started and warmed by a first batch. The raw renderer alone in
one process is printed too: Mesa's llvmpipe gives it part of a second core, so that rate times the
number of cores is more than the cores can render together. Prints one line per measure.

    .venv/bin/python -m bench.bench_render [--clips 24] [--rounds 4] [--size 256] [--first-pair]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from bench.record import report


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--clips", type=int, default=24)
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--workers", type=int, default=os.cpu_count())
    ap.add_argument("--rounds", type=int, default=4, help="rounds of raw frames, then clips, alternating")
    ap.add_argument("--first-pair", action="store_true",
                    help="also time a new batch's first pair, with a worker already running")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="paws-bench-render-"))
    os.environ["PAWS_DATA_DIR"] = str(tmp / "data")
    try:
        from storage.datasets import segment_arrays
        from trainer.behaviour.datasets import create_dataset
        from trainer.sim import render
        from trainer.sim.render import STATE_KEYS, ClipSpec, ClipTask, configure_gl, render_clips

        configure_gl()
        ds = create_dataset("door-open-v3", episodes_per_level=2, segments=max(args.clips, 50), seed=0, workers=1)
        segs = segment_arrays(ds, STATE_KEYS)
        spec = ClipSpec(size=args.size)

        def tasks(name: str, count: int) -> list[ClipTask]:
            return [ClipTask(i, tmp / name / f"{i}.mp4", segs["layout"][i], {k: segs[k][i] for k in STATE_KEYS})
                    for i in range(count)]

        # One process alone, warm: its clips (in-process, `workers=1`) against its raw renderer.
        r = render._renderer_for(ds.task, spec)
        r.frames(segs["layout"][0], {k: segs[k][0][:4] for k in STATE_KEYS})
        lone_raw, lone_clip = Rate(), Rate()
        for job in tasks("lone", min(4, args.clips)):
            with lone_raw.timing():
                lone_raw.frames += len(r.frames(job.layout, job.states))
            with lone_clip.timing():
                lone_clip.frames += sum(x.frames for x in render_clips(ds.task, spec, [job], workers=1))
        print(f"1 process alone: raw renderer {lone_raw.per_s:.1f} frames/s at {args.size} px (restore + render, "
              f"no encode), clips {lone_clip.per_s:.1f} frames/s ({lone_clip.per_s / lone_raw.per_s:.2f})")

        # A running worker's processes: started, renderer and GL context made, by a first batch.
        t0 = time.perf_counter()
        render_clips(ds.task, spec, tasks("warm", args.workers), workers=args.workers)
        print(f"{args.workers} render processes started and warm in {time.perf_counter() - t0:.1f} s")
        # The reference, in rounds alternating with the clips (this machine's speed drifts): the
        # same processes rendering the same segments at once, nothing encoded.
        pool = render._pool(configure_gl(), args.workers)
        raw, clips = Rate(), Rate()
        per_round = max(args.workers, args.clips // args.rounds)
        results = []
        for k in range(args.rounds):
            batch = tasks(f"round{k}", per_round)
            with raw.timing():
                raw.frames += sum(pool.map(raw_frames, [ds.task] * len(batch), [spec] * len(batch), batch))
            with clips.timing():
                res = render_clips(ds.task, spec, batch, workers=args.workers)
            assert all(x.ok for x in res), [x.error for x in res if not x.ok]
            clips.frames += sum(x.frames for x in res)
            results += res
        print(f"raw renderer on {args.workers} processes at once: {raw.per_s:.1f} frames/s "
              f"({raw.per_s / args.workers / lone_raw.per_s:.2f} x the lone process's rate each: "
              f"Mesa's threads give a lone renderer part of another core)")
        kib = np.mean([x.bytes for x in results]) / 1024
        print(f"clips on {args.workers} warm processes (restore + render + H.264): {clips.per_s:.1f} frames/s, "
              f"{len(results) / clips.seconds:.2f} clips/s, {len(results)} clips in {args.rounds} rounds, "
              f"{kib:.0f} KiB/clip, median {np.median([x.seconds for x in results]):.2f} s a clip")
        print(f"clips against the lone raw renderer x {args.workers}: "
              f"{clips.per_s / (lone_raw.per_s * args.workers):.2f}")
        report(f"clip frames/s on {args.workers} processes, against the raw renderer on {args.workers} processes",
               clips.per_s, raw.per_s, "frames/s", "restore + render, no encode, the same processes at once",
               goal=0.9, command=f"bench_render.py --clips {args.clips} --rounds {args.rounds}")
        if args.first_pair:
            print(f"first pair's two clips rendered, one worker already running: "
                  f"{first_pair_seconds(ds.id, tmp):.2f} s after the batch was created (goal <= 2 s)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


class Rate:
    """Frames over the seconds spent in `timing()` blocks."""

    def __init__(self) -> None:
        self.frames, self.seconds = 0, 0.0

    @contextlib.contextmanager
    def timing(self) -> Iterator[None]:
        t0 = time.perf_counter()
        yield
        self.seconds += time.perf_counter() - t0

    @property
    def per_s(self) -> float:
        return self.frames / self.seconds


def raw_frames(task: str, spec, job) -> int:
    """In a render process: one segment's frames from that process's kept renderer, not encoded."""
    from trainer.sim import render

    return len(render._renderer_for(task, spec).frames(job.layout, job.states))


def first_pair_seconds(dataset_id: int, tmp: Path) -> float:
    """Seconds from creating a 20-pair human batch until its first pair has both clips rendered,
    with a `paws worker` already running (polling every 0.1 s) and warmed up by a batch before."""
    import subprocess
    import sys

    from storage import db
    from storage.batchspec import BatchSpec
    from storage.clips import ready_comparisons
    from trainer.labelling.batches import make_batch_here

    log = (tmp / "worker.log").open("w")
    worker = subprocess.Popen([sys.executable, "-m", "cli", "worker", "--kind", "render", "--poll", "0.1"],
                              env=dict(os.environ), stdout=log, stderr=subprocess.STDOUT)

    def wait_ready(batch_id: int, limit: float = 300.0) -> float:
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < limit:
            with db.session() as s:
                if ready_comparisons(s, batch_id=batch_id) >= 1:
                    return time.perf_counter() - t0
            if worker.poll() is not None:
                raise RuntimeError(f"the worker exited: {(tmp / 'worker.log').read_text()[-2000:]}")
            time.sleep(0.02)
        raise RuntimeError(f"no pair of batch {batch_id} was ready within {limit:g} s")

    try:
        warm, _ = make_batch_here(BatchSpec(dataset_id=dataset_id, n_pairs=2, seed=1))
        wait_ready(warm.id)
        time.sleep(2.0)  # its job done, the worker idle again
        t0 = time.perf_counter()
        batch, _ = make_batch_here(BatchSpec(dataset_id=dataset_id, n_pairs=20, seed=2))
        wait_ready(batch.id)
        return time.perf_counter() - t0
    finally:
        worker.terminate()
        worker.wait(timeout=30)


if __name__ == "__main__":
    main()
