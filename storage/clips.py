"""Clips: one rendered video per (dataset segment, camera, size, fps, format), with explicit state.

A clip is `pending` until a worker renders it, then `rendered` (with its file, relative to the
clips folder) or `failed` (with the error). A batch records which clip look it is shown with
(`BatchView`), so a comparison is ready exactly when both of its segments' clips are rendered.
Clips are shared by every batch of a dataset that uses the same look.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

from sqlalchemy import update
from sqlmodel import Session, col, select

from storage import db, jobs, paths
from storage.labels import BatchState, NotFound, batch_state
from storage.models import Batch, BatchView, Clip, Comparison, Job, utcnow

log = logging.getLogger(__name__)

CLIP_STATUSES = ("pending", "rendered", "failed")
CONTENT_TYPES = {"mp4": "video/mp4", "webm": "video/webm"}


class ClipNotFound(LookupError):
    pass


def clip_relpath(dataset_id: int, segment: int, camera: str, size: int, fps: float, fmt: str) -> str:
    return f"{dataset_id}/{camera}-{size}px-{fps:g}fps/seg{segment:06d}.{fmt}"


def set_batch_view(s: Session, *, batch_id: int, camera: str, size: int, fps: float,
                   fmt: str) -> BatchView:
    view = BatchView(batch_id=batch_id, camera=camera, size=size, fps=fps, fmt=fmt)
    s.merge(view)
    s.flush()
    return view


def batch_view(s: Session, *, batch_id: int) -> Optional[BatchView]:
    return s.get(BatchView, batch_id)


def ensure_batch_clips(s: Session, *, batch_id: int) -> int:
    """Create the pending clip rows a batch needs (in comparison order); returns how many are new."""
    batch = s.get(Batch, batch_id)
    view = batch_view(s, batch_id=batch_id)
    if batch is None or view is None:
        raise ClipNotFound(f"batch {batch_id} has no clip view")
    segs: list[int] = []
    seen: set[int] = set()
    for c in s.exec(select(Comparison).where(Comparison.batch_id == batch_id)
                    .order_by(col(Comparison.position))):
        for seg in (c.seg_1, c.seg_2):
            if seg not in seen:
                seen.add(seg)
                segs.append(seg)
    rows = [{"dataset_id": batch.dataset_id, "segment": seg, "camera": view.camera,
             "size": view.size, "fps": view.fps, "fmt": view.fmt, "status": "pending",
             "created_at": utcnow()} for seg in segs]
    new = db.insert_new(s, Clip, rows)
    db.analyze(s, "comparison", "clip")  # the next-pair query plans over them
    s.flush()
    return new


def batch_clips(s: Session, *, batch_id: int, status: Optional[str] = None) -> list[Clip]:
    """The clips a batch shows, in the order its comparisons first need them."""
    view = batch_view(s, batch_id=batch_id)
    batch = s.get(Batch, batch_id)
    if view is None or batch is None:
        return []
    order: dict[int, int] = {}
    for c in s.exec(select(Comparison).where(Comparison.batch_id == batch_id)
                    .order_by(col(Comparison.position))):
        order.setdefault(c.seg_1, len(order))
        order.setdefault(c.seg_2, len(order))
    q = select(Clip).where(Clip.dataset_id == batch.dataset_id, Clip.camera == view.camera,
                           Clip.size == view.size, Clip.fps == view.fps, Clip.fmt == view.fmt,
                           col(Clip.segment).in_(list(order)))
    if status is not None:
        q = q.where(Clip.status == status)
    return sorted(s.exec(q), key=lambda c: order[c.segment])


# A batch's clips by status: the clips of its view showing a segment one of its pairs shows.
_CLIP_COUNTS = """
SELECT k.status, count(*) FROM clip k JOIN batch b ON b.id = :b JOIN batchview v ON v.batch_id = :b
WHERE k.dataset_id = b.dataset_id AND k.camera = v.camera AND k.size = v.size AND k.fps = v.fps
  AND k.fmt = v.fmt
  AND k.segment IN (SELECT seg_1 FROM comparison WHERE batch_id = :b
                    UNION SELECT seg_2 FROM comparison WHERE batch_id = :b)
GROUP BY k.status
"""


def clip_counts(s: db.Store, *, batch_id: int) -> dict[str, int]:
    """How many of a batch's clips are pending, rendered, failed (one aggregate query)."""
    counts = {k: 0 for k in CLIP_STATUSES}
    counts.update({str(k): int(n) for k, n in db.plain_of(s).rows(_CLIP_COUNTS, {"b": batch_id})})
    return counts


@dataclass(frozen=True)
class ClipRef:
    """What a client needs to fetch and play a clip."""

    id: int
    frames: int
    fps: float
    size: int
    fmt: str


@dataclass(frozen=True)
class PairClips:
    """A comparison with its two clips in its batch's view, whatever their state."""

    comparison_id: int
    batch_id: int
    position: int
    left: ClipRef
    right: ClipRef


_COMPARISON_CLIPS = """
SELECT c.id, c.batch_id, c.position, k1.id, k1.frames, k1.fps, k1.size, k1.fmt,
       k2.id, k2.frames, k2.fps, k2.size, k2.fmt
FROM comparison c
JOIN batch b ON b.id = c.batch_id
JOIN batchview v ON v.batch_id = c.batch_id
JOIN clip k1 ON k1.dataset_id = b.dataset_id AND k1.segment = c.seg_1 AND k1.camera = v.camera
    AND k1.size = v.size AND k1.fps = v.fps AND k1.fmt = v.fmt
JOIN clip k2 ON k2.dataset_id = b.dataset_id AND k2.segment = c.seg_2 AND k2.camera = v.camera
    AND k2.size = v.size AND k2.fps = v.fps AND k2.fmt = v.fmt
WHERE c.id IN (:ids)
"""


def comparison_clips(s: db.Store, *, comparison_ids: Sequence[int]) -> dict[int, PairClips]:
    """For each comparison (that has both clip rows), its batch, position and two clips, by one
    plain SQL statement (no ORM rows: loading them cost more than the query on every next-pair
    request)."""
    ids = [int(i) for i in comparison_ids]
    if not ids:
        return {}
    out = {}
    for cid, batch_id, position, *k in db.plain_of(s).rows(_COMPARISON_CLIPS, {"ids": ids}):
        left = ClipRef(int(k[0]), int(k[1] or 0), float(k[2]), int(k[3]), str(k[4]))
        right = ClipRef(int(k[5]), int(k[6] or 0), float(k[7]), int(k[8]), str(k[9]))
        out[int(cid)] = PairClips(int(cid), int(batch_id), int(position), left, right)
    return out


# The batch's rendered segments are collected once (from ix_clip_look_status alone), then each
# comparison is checked against that set: no per-comparison lookups into the clip table.
_READY = """
WITH r AS (SELECT k.segment FROM batch b JOIN batchview v ON v.batch_id = b.id
           JOIN clip k ON k.dataset_id = b.dataset_id AND k.camera = v.camera AND k.size = v.size
               AND k.fps = v.fps AND k.fmt = v.fmt AND k.status = 'rendered'
           WHERE b.id = :b)
SELECT count(*) FROM comparison c
WHERE c.batch_id = :b AND c.seg_1 IN (SELECT segment FROM r) AND c.seg_2 IN (SELECT segment FROM r)
"""


# A batch all of whose pairs are ready stays so: clips are never deleted, a rendered clip stays
# rendered (`mark_failed` leaves it), and a batch's view and pairs are fixed once it is filled. So
# a batch counted complete is remembered (per store, batch id and creation time) and not counted
# again: the count scans the batch's pairs, 3-6 ms at 1000 of them, a third of the server's time
# for a next pair and its answer.
_COMPLETE: set[tuple[str, int, object]] = set()


def ready_comparisons(s: db.Store, *, batch_id: int, batch: Optional[BatchState] = None) -> int:
    """How many comparisons of a batch have both clips rendered (`batch`: its state, if at hand)."""
    p = db.plain_of(s)
    try:
        batch = batch if batch is not None else batch_state(p, batch_id)
    except NotFound:
        return 0
    key = (p.store, batch_id, batch.created_at)
    if key in _COMPLETE:
        return batch.n_pairs
    ready = int(p.scalar(_READY, {"b": batch_id}))
    if batch.status == "ready" and ready == batch.n_pairs:
        _COMPLETE.add(key)
    return ready


def get_clip(s: Session, *, clip_id: int) -> Clip:
    clip = s.get(Clip, clip_id)
    if clip is None:
        raise ClipNotFound(f"no clip with id {clip_id}")
    return clip


def shown_to_annotators(s: Session, clip: Clip) -> bool:
    """Whether the clip is one annotators are shown: a pair of a batch with clips in its look (a
    human batch) holds its segment. Every annotator may open every such batch, so its clips are
    theirs to see; any other clip (another look, a segment of no such batch) is not served."""
    q = (select(Comparison.id).join(Batch, col(Batch.id) == Comparison.batch_id)
         .join(BatchView, col(BatchView.batch_id) == Batch.id)
         .where(Batch.dataset_id == clip.dataset_id, BatchView.camera == clip.camera,
                BatchView.size == clip.size, BatchView.fps == clip.fps, BatchView.fmt == clip.fmt,
                (col(Comparison.seg_1) == clip.segment) | (col(Comparison.seg_2) == clip.segment))
         .limit(1))
    return s.exec(q).first() is not None


def mark_rendered(s: Session, *, clip_id: int, path: str, frames: int, nbytes: int) -> None:
    s.execute(update(Clip).where(col(Clip.id) == clip_id).values(
        status="rendered", path=path, frames=frames, bytes=nbytes, error=None,
        rendered_at=utcnow()))


def mark_failed(s: Session, *, clip_id: int, error: str) -> None:
    log.warning("clip %s failed: %s", clip_id, error)
    # A clip rendered meanwhile (by another worker) stays rendered.
    s.execute(update(Clip).where(col(Clip.id) == clip_id, col(Clip.status) != "rendered")
              .values(status="failed", error=error[:4000]))


def reset_failed(s: Session, *, batch_id: int) -> int:
    """Send a batch's failed clips back to pending (to retry a render)."""
    ids = [c.id for c in batch_clips(s, batch_id=batch_id, status="failed")]
    if ids:
        s.execute(update(Clip).where(col(Clip.id).in_(ids)).values(status="pending", error=None))
    return len(ids)


def clip_file(clip: Clip) -> Path:
    """The clip's file, refusing any stored path that would leave the clips folder."""
    if clip.status != "rendered" or not clip.path:
        raise ClipNotFound(f"clip {clip.id} is {clip.status}, not rendered")
    root = paths.clips_dir().resolve()
    path = (root / clip.path).resolve()
    if not path.is_relative_to(root):
        raise ClipNotFound(f"clip {clip.id} path is outside the clips folder")
    if not path.is_file():
        raise ClipNotFound(f"clip {clip.id} file is missing")
    return path


def queue_render(s: Session, *, batch_id: int, workers: Optional[int] = None) -> Job:
    """The pending clip rows a batch with a clip view needs, and a queued job that renders them."""
    ensure_batch_clips(s, batch_id=batch_id)
    s.commit()
    job = jobs.enqueue(s, kind="render", payload={"batch_id": batch_id, "workers": workers})
    view = batch_view(s, batch_id=batch_id)
    if view is None:  # ensure_batch_clips found it
        raise ClipNotFound(f"batch {batch_id} has no clip view")
    view.render_job_id = job.id
    s.add(view)
    s.commit()
    return job
