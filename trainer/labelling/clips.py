"""Render a labelling batch's pending clips on all cores and record each clip's outcome."""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any, Optional

import numpy as np

from storage import clips as clipstore
from storage import db, paths
from storage.datasets import get_dataset, segment_arrays
from storage.labels import get_batch
from storage.models import row_id
from trainer.sim.render import STATE_KEYS, ClipResult, ClipSpec, ClipTask, render_clips

log = logging.getLogger(__name__)


def render_batch(batch_id: int, workers: Optional[int] = None, retry_failed: bool = False,
                 progress: Optional[Callable[[int, int], None]] = None,
                 should_stop: Optional[Callable[[], bool]] = None) -> dict[str, Any]:
    """Render every pending clip of a batch, first pairs first. A failed clip is marked failed
    with its error and the others go on. Returns counts and the first error."""
    with db.session() as s:
        batch = get_batch(s, batch_id)
        ds = get_dataset(s, batch.dataset_id)
        view = clipstore.batch_view(s, batch_id=batch_id)
        if view is None:
            raise ValueError(f"batch {batch_id} has no clip view (it was made for oracle labels)")
        clipstore.ensure_batch_clips(s, batch_id=batch_id)
        if retry_failed:
            clipstore.reset_failed(s, batch_id=batch_id)
        todo = clipstore.batch_clips(s, batch_id=batch_id, status="pending")
    spec = ClipSpec(camera=view.camera, size=view.size, fps=view.fps, fmt=view.fmt)
    summary: dict[str, Any] = {"total": len(todo), "rendered": 0, "failed": 0, "first_error": None}
    if not todo:
        return summary
    segs = segment_arrays(ds, STATE_KEYS, indices=np.array([c.segment for c in todo]))
    root = paths.clips_dir()
    dataset_id = row_id(ds)
    tasks = [ClipTask(row_id(c), root / clipstore.clip_relpath(dataset_id, c.segment, view.camera, view.size,
                                                               view.fps, view.fmt),
                      segs["layout"][i], {k: segs[k][i] for k in STATE_KEYS})
             for i, c in enumerate(todo)]
    rel = {t.clip_id: str(t.path.relative_to(root)) for t in tasks}

    def record(r: ClipResult) -> None:
        with db.session() as s:
            if r.ok:
                clipstore.mark_rendered(s, clip_id=r.clip_id, path=rel[r.clip_id], frames=r.frames,
                                        nbytes=r.bytes)
                summary["rendered"] += 1
            else:
                clipstore.mark_failed(s, clip_id=r.clip_id, error=r.error or "unknown error")
                summary["failed"] += 1
                summary["first_error"] = summary["first_error"] or r.error
        if progress is not None:
            progress(summary["rendered"] + summary["failed"], len(tasks))

    render_clips(ds.task, spec, tasks, workers=workers, on_result=record, should_stop=should_stop)
    log.info("batch %s: %s clips rendered, %s failed", batch_id, summary["rendered"], summary["failed"])
    return summary
