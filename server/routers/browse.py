"""The dataset browser: a dataset's levels and segments with their labels and clips
(GET /api/datasets/{id}/browse), a segment's rendered clip for the admin, and the page
`/datasets/{id}`. The queries are `storage.browse`."""

from __future__ import annotations

from typing import Annotated, Optional

from fastapi import HTTPException, Path, Query, Request, status
from fastapi.responses import FileResponse
from pydantic import BaseModel, Field

from server import schemas
from server.deps import AdminDep, SessionDep, StoreRouter
from storage import browse as browsestore
from storage import clips as clipstore
from storage import runs as runstore
from storage.db import MAX_INTEGER

router = StoreRouter(prefix="/api", tags=["datasets"])
pages = StoreRouter(include_in_schema=False)


class LevelPublic(BaseModel):
    level: int
    episodes: int
    success_rate: Optional[float]
    mean_return: Optional[float]
    behaviour: Optional[str]
    segments: int


class LabelTally(BaseModel):
    won: int
    lost: int
    equal: int
    skip: int


class SegmentPublic(BaseModel):
    segment: int
    level: int
    episode: int
    start: int
    labels: LabelTally
    clip_id: Optional[int]
    clip_url: Optional[str]
    weight: Optional[float] = Field(description="With run_id: the PAWS run's weight of the segment (mean 1 over D).")


class BrowsePublic(BaseModel):
    dataset_id: int
    task: str
    segment_len: int
    segments_total: int
    matching: int
    levels: list[LevelPublic]
    segments: list[SegmentPublic]


@router.get("/datasets/{dataset_id}/browse", response_model=BrowsePublic, responses=schemas.errors(404))
def browse(dataset_id: schemas.IdPath, s: SessionDep, _: AdminDep,
           level: Annotated[Optional[int], Query(ge=0, le=MAX_INTEGER)] = None,
           labelled: Optional[bool] = None,
           limit: Annotated[int, Query(ge=1, le=browsestore.MAX_LIMIT)] = 50,
           offset: Annotated[int, Query(ge=0, le=MAX_INTEGER)] = 0,
           run_id: Optional[schemas.IdQuery] = None) -> BrowsePublic:
    """The dataset's levels (measured when it was made) and a page of its segments, filtered by
    level and by labelled (true: with an answer other than a skip) or not; with `run_id`, a finished
    PAWS run's weight of each segment (422 for a run without them, 404 for no such run)."""
    try:
        out = browsestore.browse(s, dataset_id, level=level, labelled=labelled, limit=limit, offset=offset,
                                 run_id=run_id)
    except runstore.RunNotFound as e:
        raise HTTPException(status.HTTP_404_NOT_FOUND, str(e)) from e
    for seg in out["segments"]:
        seg["clip_url"] = None if seg["clip_id"] is None else f"/api/datasets/{dataset_id}/segments/{seg['segment']}/clip"
    return BrowsePublic.model_validate(out)


@router.get("/datasets/{dataset_id}/segments/{segment}/clip", response_class=FileResponse,
            responses={200: {"content": {"video/mp4": {}, "video/webm": {}}}, **schemas.errors(404)})
def segment_clip(dataset_id: schemas.IdPath, segment: Annotated[int, Path(ge=0, le=MAX_INTEGER)],
                 s: SessionDep, _: AdminDep) -> FileResponse:
    """A rendered clip of the segment (any look), for the admin."""
    clip_id = browsestore.rendered_clips(s, dataset_id).get(segment)
    if clip_id is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"segment {segment} of dataset {dataset_id} has no rendered clip")
    clip = clipstore.get_clip(s, clip_id=clip_id)
    return FileResponse(clipstore.clip_file(clip), media_type=clipstore.CONTENT_TYPES[clip.fmt],
                        headers={"Cache-Control": "private, max-age=86400"})


@pages.get("/datasets/{dataset_id}")
def dataset_page(request: Request, dataset_id: int) -> FileResponse:
    return FileResponse(request.app.state.web_dir / "dataset.html", media_type="text/html",
                        headers={"Cache-Control": "no-cache"})
