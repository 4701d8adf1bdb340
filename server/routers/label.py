"""Annotator routes: the next pairs (leased), posting a label, undo. All need an annotator token.

The three a label page calls on every answer are async and do their store work in one trip to
the threadpool: the next pairs and an answer on a plain store connection (`server.deps.in_plain`),
an undo in an ORM session (`server.deps.in_store`)."""

from __future__ import annotations

from typing import Annotated

from fastapi import Query, Request
from sqlmodel import Session

from server import schemas, views
from server.deps import AnnotatorDep, SessionDep, SettingsDep, StoreRouter, in_plain, in_store
from storage import annotation, db
from storage import clips as clipstore
from storage import labels as store
from storage.models import row_id

router = StoreRouter(prefix="/api/label", tags=["label"])


@router.get("/batches", response_model=list[schemas.BatchPublic])
def open_batches(s: SessionDep, who: AnnotatorDep) -> list[schemas.BatchPublic]:
    """Batches shown with clips (human batches), newest first."""
    rows = [b for b in store.list_batches(s) if clipstore.batch_view(s, batch_id=row_id(b))]
    return [views.batch_public(s, b) for b in reversed(rows)]


@router.get("/next", response_model=schemas.NextPublic, responses=schemas.errors(404))
async def next_pairs(request: Request, who: AnnotatorDep, batch: schemas.IdQuery,
                     n: Annotated[int, Query(ge=1, le=5, description="How many (current + preloads).")] = 2,
                     ) -> schemas.NextPublic:
    """The pairs this annotator holds, then new leases, up to n; both clips of each are rendered."""
    lease_s = request.app.state.settings.lease_s  # not a dependency: one less to solve per request
    def work(s: db.Plain) -> schemas.NextPublic:
        leased = annotation.next_comparisons(s, batch_id=batch, labeller_id=row_id(who), n=n,
                                             lease_s=lease_s)
        progress = views.progress_public(s, batch, who.id)
        # The clip counts only matter for saying why nothing came back.
        clips = clipstore.clip_counts(s, batch_id=batch) if not leased else {}
        state = views.next_state(progress, clips, len(leased))
        return schemas.NextPublic(state=state, comparisons=views.comparisons_public(s, leased),
                                  progress=progress)

    return await in_plain(work)


@router.post("", response_model=schemas.LabelPublic, responses=schemas.errors(404, 409))
async def post_label(who: AnnotatorDep, body: schemas.LabelCreate) -> schemas.LabelPublic:
    """Record an answer. Idempotent on request_id: a retry returns the stored label."""
    def work(s: db.Plain) -> schemas.LabelPublic:
        r = annotation.post_label(s, labeller_id=row_id(who), comparison_id=body.comparison_id,
                                  choice=body.choice, request_id=body.request_id,
                                  shown_at=body.shown_at, response_ms=body.response_ms)
        return schemas.LabelPublic(id=r.label.id, comparison_id=r.label.comparison_id,
                                   choice=r.label.choice, answered_at=r.label.answered_at,
                                   created=r.created, progress=views.progress_public(s, r.batch_id, who.id))

    return await in_plain(work)


@router.post("/undo", response_model=schemas.UndoPublic, responses=schemas.errors(404, 409))
async def undo(who: AnnotatorDep, settings: SettingsDep, body: schemas.UndoCreate) -> schemas.UndoPublic:
    """Delete your last label in the batch; its pair comes back to you."""
    def work(s: Session) -> schemas.UndoPublic:
        store.get_batch(s, body.batch_id)
        leased = annotation.undo_last(s, batch_id=body.batch_id, labeller_id=row_id(who),
                                      lease_s=settings.lease_s)
        undone = views.comparisons_public(s, [leased])[0] if leased else None
        return schemas.UndoPublic(undone=undone, progress=views.progress_public(s, body.batch_id, who.id))

    return await in_store(work)
