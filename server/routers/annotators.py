"""Admin routes for annotators: create one (its token is shown once), list them, revoke a token."""

from __future__ import annotations

from fastapi import HTTPException, status
from pydantic import Field
from sqlmodel import col, select

from server import schemas
from server.deps import AdminDep, SessionDep, StoreRouter, forget_annotator
from storage import annotation
from storage import labels as store
from storage.models import Labeller, row_id

router = StoreRouter(prefix="/api/annotators", tags=["annotators"])


class AnnotatorAccess(schemas.AnnotatorPublic):
    has_token: bool = Field(description="Whether the annotator can sign in: false once its token is revoked "
                                        "(and for an annotator brought in by an import, which never had one).")


def _access(row: Labeller) -> AnnotatorAccess:
    return AnnotatorAccess(id=row_id(row), name=row.name, created_at=row.created_at,
                           has_token=annotation.has_token(row))


@router.post("", response_model=schemas.AnnotatorCreated, status_code=status.HTTP_201_CREATED,
             responses=schemas.errors(409))
def create(s: SessionDep, _: AdminDep, body: schemas.AnnotatorCreate) -> schemas.AnnotatorCreated:
    if s.exec(select(Labeller).where(Labeller.name == body.name)).first() is not None:
        raise HTTPException(status.HTTP_409_CONFLICT, f"a labeller named {body.name!r} already exists")
    try:  # another request may create the same name meanwhile
        row, token = store.create_annotator(s, body.name)
    except store.NameTaken as e:
        raise HTTPException(status.HTTP_409_CONFLICT, str(e)) from None
    s.commit()
    return schemas.AnnotatorCreated(id=row.id, name=row.name, created_at=row.created_at, token=token)


@router.get("", response_model=list[AnnotatorAccess])
def list_all(s: SessionDep, _: AdminDep) -> list[AnnotatorAccess]:
    rows = s.exec(select(Labeller).where(Labeller.kind == "human").order_by(col(Labeller.id)))
    return [_access(r) for r in rows]


@router.delete("/{annotator_id}/token", response_model=AnnotatorAccess, responses=schemas.errors(404, 409),
               description=f"Revoke the annotator's token: this server process refuses it at once, every "
                           f"other within {annotation.TOKEN_CACHE_S:g} s. The pairs it holds unanswered go back to the "
                           "queue; its labels stay. Revoking again changes nothing.")
def revoke(annotator_id: schemas.IdPath, s: SessionDep, _: AdminDep) -> AnnotatorAccess:
    try:
        row = annotation.revoke_annotator(s, labeller_id=annotator_id)
    except annotation.NotAnAnnotator as e:
        raise HTTPException(status.HTTP_409_CONFLICT, str(e)) from None
    forget_annotator(row_id(row))
    return _access(row)
