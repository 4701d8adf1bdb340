"""Clip rendering throughput at 256 px: the raw renderer (frames/s, one process, no encoding)
against whole clips (render + H.264 encode) on all cores. Prints one line per measure.

    .venv/bin/python bench/bench_render.py [--clips 24] [--size 256] [--first-pair]
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
from results import report


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--clips", type=int, default=24)
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--workers", type=int, default=os.cpu_count())
    ap.add_argument("--first-pair", action="store_true",
                    help="also time a new batch's first pair, with a worker already running")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="paws-bench-render-"))
    os.environ["PAWS_DATA_DIR"] = str(tmp / "data")
    try:
        from storage.datasets import segment_arrays
        from trainer.behaviour.datasets import create_dataset
        from trainer.sim.render import STATE_KEYS, ClipSpec, ClipTask, SegmentRenderer, configure_gl, render_clips

        configure_gl()
        ds = create_dataset("door-open-v3", episodes_per_level=2, segments=max(args.clips, 50), seed=0, workers=1)
        segs = segment_arrays(ds, STATE_KEYS)
        spec = ClipSpec(size=args.size)
        r = SegmentRenderer(ds.task, spec)
        r.frames(segs["layout"][0], {k: segs[k][0][:4] for k in STATE_KEYS})  # warm up
        n = min(4, args.clips)
        t0 = time.perf_counter()
        for i in range(n):
            r.frames(segs["layout"][i], {k: segs[k][i] for k in STATE_KEYS})
        raw = n * ds.segment_len / (time.perf_counter() - t0)
        r.close()
        print(f"raw renderer (1 process, restore + render, no encode): {raw:.1f} frames/s at {args.size} px")
        tasks = [ClipTask(i, tmp / "clips" / f"{i}.mp4", segs["layout"][i],
                          {k: segs[k][i] for k in STATE_KEYS}) for i in range(args.clips)]
        t0 = time.perf_counter()
        res = render_clips(ds.task, spec, tasks, workers=args.workers)
        dt = time.perf_counter() - t0
        ok = [x for x in res if x.ok]
        frames = sum(x.frames for x in ok)
        kib = np.mean([x.bytes for x in ok]) / 1024
        print(f"clips on {args.workers} processes (render + H.264, incl. process start): "
              f"{len(ok) / dt:.2f} clips/s, {frames / dt:.1f} frames/s, {dt:.1f} s for {len(ok)} clips, "
              f"{kib:.0f} KiB/clip")
        per_clip = np.median([x.seconds for x in ok])
        print(f"per clip in a warm process: median {per_clip:.2f} s "
              f"({ds.segment_len / per_clip:.1f} frames/s per process)")
        report(f"clip frames/s on {args.workers} processes, against the raw renderer x {args.workers}",
               frames / dt, raw * args.workers, "frames/s", "restore + render, no encode, x processes",
               goal=0.9, command=f"bench_render.py --clips {args.clips}")
        if args.first_pair:
            print(f"first pair's two clips rendered, one worker already running: "
                  f"{first_pair_seconds(ds.id, tmp):.2f} s after the batch was created (goal <= 2 s)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def first_pair_seconds(dataset_id: int, tmp: Path) -> float:
    """Seconds from creating a 20-pair human batch until its first pair has both clips rendered,
    with a `paws worker` already running (polling every 0.1 s) and warmed up by a batch before."""
    import subprocess
    import sys

    from storage import db
    from storage.clips import ready_comparisons
    from trainer.cli.studio import create_human_batch

    log = (tmp / "worker.log").open("w")
    worker = subprocess.Popen([sys.executable, "-m", "trainer.cli", "worker", "--kind", "render", "--poll", "0.1"],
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
        warm, _ = create_human_batch(dataset_id, 2, seed=1)
        wait_ready(warm.id)
        time.sleep(2.0)  # its job done, the worker idle again
        t0 = time.perf_counter()
        batch, _ = create_human_batch(dataset_id, 20, seed=2)
        wait_ready(batch.id)
        return time.perf_counter() - t0
    finally:
        worker.terminate()
        worker.wait(timeout=30)


if __name__ == "__main__":
    main()
