"""Policy videos of a run: list them (GET /api/runs/{id}/videos), fetch one by episode (never by
path), queue their rendering for a succeeded run (POST). A trainer worker renders them
(`storage.videos`, `trainer.service.videos`)."""

from __future__ import annotations

from typing import Annotated, Optional

from fastapi import HTTPException, Path, status
from fastapi.responses import FileResponse
from pydantic import BaseModel, Field
from sqlmodel import Session

from server import schemas
from server.deps import AdminDep, SessionDep, StoreRouter
from storage import runs as runstore
from storage import videos as videostore
from storage.models import Run, row_id

router = StoreRouter(prefix="/api", tags=["runs"])

EpisodePath = Annotated[int, Path(ge=0, le=videostore.MAX_EPISODES - 1)]


class VideoPublic(BaseModel):
    url: str
    episode: int
    success: bool = Field(description="info[\"success\"] at some step of the episode.")
    # `return` is a Python keyword: the field is named so on the wire only.
    return_: float = Field(alias="return", description="The episode's undiscounted return.")
    frames: int


class VideosCreate(schemas.Strict):
    episodes: int = Field(videostore.DEFAULT_EPISODES, ge=1, le=videostore.MAX_EPISODES,
                          description="Evaluation episodes to film.")


class VideosQueued(BaseModel):
    job_id: int


def _run(s: Session, run_id: int) -> Run:
    try:
        return runstore.get_run(s, run_id)
    except runstore.RunNotFound as e:
        raise HTTPException(status.HTTP_404_NOT_FOUND, str(e)) from e


@router.get("/runs/{run_id}/videos", response_model=list[VideoPublic], responses=schemas.errors(404))
def list_videos(run_id: schemas.IdPath, s: SessionDep, _: AdminDep) -> list[VideoPublic]:
    """The run's filmed evaluation episodes (empty until its video job has run)."""
    run = _run(s, run_id)
    return [VideoPublic.model_validate({**v, "url": f"/api/runs/{run_id}/videos/{v['episode']}"})
            for v in videostore.list_videos(run)]


@router.get("/runs/{run_id}/videos/{episode}", response_class=FileResponse,
            responses={200: {"content": {"video/mp4": {}}}, 206: {"description": "Partial content (a Range request)"},
                       **schemas.errors(404)})
def video_file(run_id: schemas.IdPath, episode: EpisodePath, s: SessionDep, _: AdminDep) -> FileResponse:
    run = _run(s, run_id)
    try:
        path = videostore.video_path(run, episode)
    except videostore.VideoNotFound as e:
        raise HTTPException(status.HTTP_404_NOT_FOUND, str(e)) from e
    return FileResponse(path, media_type="video/mp4", headers={"Cache-Control": "private, max-age=3600"})


@router.post("/runs/{run_id}/videos", response_model=VideosQueued, status_code=status.HTTP_202_ACCEPTED,
             responses=schemas.errors(404, 409))
def queue_videos(run_id: schemas.IdPath, s: SessionDep, _: AdminDep,
                 body: Optional[VideosCreate] = None) -> VideosQueued:
    """Queue a video job for a succeeded run (409 for a run that has not succeeded)."""
    run = _run(s, run_id)
    try:
        job = videostore.queue_videos(s, run, (body or VideosCreate()).episodes)
    except videostore.NotFinished as e:
        raise HTTPException(status.HTTP_409_CONFLICT, str(e)) from e
    return VideosQueued(job_id=row_id(job))
