"""Admin routes for annotators: create one (its token is shown once) and list them."""

from __future__ import annotations

from fastapi import HTTPException, status
from sqlmodel import col, select

from server import schemas
from server.deps import AdminDep, SessionDep, StoreRouter
from storage import labels as store
from storage.models import Labeller

router = StoreRouter(prefix="/api/annotators", tags=["annotators"])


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


@router.get("", response_model=list[schemas.AnnotatorPublic])
def list_all(s: SessionDep, _: AdminDep) -> list[Labeller]:
    return list(s.exec(select(Labeller).where(Labeller.kind == "human").order_by(col(Labeller.id))))
