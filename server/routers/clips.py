"""Clip files: served by clip id (never by path), with HTTP range requests for seeking."""

from __future__ import annotations

from fastapi.responses import FileResponse

from server import schemas
from server.deps import AnnotatorDep, SessionDep, StoreRouter
from storage import clips as clipstore

router = StoreRouter(prefix="/api/clips", tags=["clips"])


@router.get("/{clip_id}", response_class=FileResponse,
            responses={200: {"content": {"video/mp4": {}, "video/webm": {}}},
                       206: {"description": "Partial content (a Range request)"}, **schemas.errors(404)})
def clip_file(clip_id: schemas.IdPath, s: SessionDep, who: AnnotatorDep) -> FileResponse:
    """The clip's video, if a batch shown to annotators holds it. The path comes from the store and
    must resolve inside the clips folder."""
    clip = clipstore.get_clip(s, clip_id=clip_id)
    if not clipstore.shown_to_annotators(s, clip):
        raise clipstore.ClipNotFound(f"clip {clip_id} is in no batch shown to annotators")
    path = clipstore.clip_file(clip)
    # Clips never change once rendered (a re-render writes a new row), so browsers may cache them.
    return FileResponse(path, media_type=clipstore.CONTENT_TYPES[clip.fmt],
                        headers={"Cache-Control": "private, max-age=86400"})
