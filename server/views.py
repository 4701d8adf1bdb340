"""Table rows -> API models. Kept here so that routes stay thin and tables never leave."""

from __future__ import annotations

from typing import Optional

from sqlmodel import Session

from server import schemas
from storage import annotation, db
from storage import clips as clipstore
from storage import labels as labelstore
from storage.models import Batch, row_id


def clip_public(clip: clipstore.ClipRef) -> schemas.ClipPublic:
    return schemas.ClipPublic(id=clip.id, url=f"/api/clips/{clip.id}", frames=clip.frames, fps=clip.fps,
                              size=clip.size, content_type=clipstore.CONTENT_TYPES[clip.fmt])


def comparisons_public(s: db.Store, leased: list[annotation.Leased]) -> list[schemas.ComparisonPublic]:
    pairs = clipstore.comparison_clips(s, comparison_ids=[x.comparison_id for x in leased])
    out = []
    for x in leased:
        pair = pairs[x.comparison_id]
        out.append(schemas.ComparisonPublic(
            id=pair.comparison_id, batch_id=pair.batch_id, position=pair.position,
            left=clip_public(pair.left), right=clip_public(pair.right), lease_expires_at=x.expires_at))
    return out


def progress_public(s: db.Store, batch_id: int, labeller_id: Optional[int]) -> schemas.ProgressPublic:
    return schemas.ProgressPublic.model_validate(
        annotation.progress(s, batch_id=batch_id, labeller_id=labeller_id))


def batch_public(s: Session, batch: Batch) -> schemas.BatchPublic:
    batch_id = row_id(batch)
    view = clipstore.batch_view(s, batch_id=batch_id)
    extra = {}
    if view is not None:
        extra = dict(camera=view.camera, size=view.size, fps=view.fps, fmt=view.fmt,
                     clips=schemas.ClipCounts(**clipstore.clip_counts(s, batch_id=batch_id)),
                     ready_pairs=clipstore.ready_comparisons(s, batch_id=batch_id),
                     render_job_id=view.render_job_id)
    return schemas.BatchPublic(**batch.model_dump(exclude={"selection_json"}), selection=batch.selection,
                               task_statement=labelstore.task_statement(s, batch), **extra)


def next_state(progress: schemas.ProgressPublic, clips: dict[str, int], got: int) -> str:
    if got:
        return "ok"
    if progress.open_for_me == 0:
        return "finished"
    if clips["pending"]:
        return "rendering"
    # What is open for this annotator is held by others, or shows a clip that failed to render.
    return "unavailable" if clips["failed"] else "waiting"
