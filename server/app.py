"""`create_app()`: the FastAPI app. Routers live in server/routers/, one per resource; add one with
one `include_router` line below. Never imports torch, MuJoCo or MetaWorld (tests check)."""

from __future__ import annotations

import logging
import math
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any, Optional

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles

from server import accesslog
from server.guard import BodyGuard
from server.routers import annotators, batches, clips, label, pages, runs, session
from server.settings import Settings
from storage import paths
from storage.annotation import Conflict
from storage.arrays import CorruptDataError
from storage.clips import ClipNotFound
from storage.datasets import DatasetNotFound
from storage.jobs import JobNotFound
from storage.labels import NotFound, new_token

log = logging.getLogger(__name__)
WEB_DIR = Path(__file__).resolve().parent.parent / "web"


def _json_safe(value: Any) -> Any:
    """A validation error echoes the input, which may hold NaN or Infinity (not JSON): as text."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


async def _invalid_request(_request: Request, exc: Exception) -> JSONResponse:
    errors = exc.errors() if isinstance(exc, RequestValidationError) else [str(exc)]
    return JSONResponse({"detail": _json_safe(jsonable_encoder(errors))}, status_code=422)


def _error_handlers(app: FastAPI) -> None:
    def handler(code: int) -> Callable[[Request, Exception], Awaitable[JSONResponse]]:
        async def h(_request: Request, exc: Exception) -> JSONResponse:
            return JSONResponse({"detail": str(exc)}, status_code=code)
        return h

    for exc in (NotFound, DatasetNotFound, ClipNotFound, JobNotFound):
        app.add_exception_handler(exc, handler(404))
    app.add_exception_handler(Conflict, handler(409))
    app.add_exception_handler(CorruptDataError, handler(500))
    app.add_exception_handler(FileExistsError, handler(409))
    app.add_exception_handler(ValueError, handler(422))
    app.add_exception_handler(RequestValidationError, _invalid_request)


def create_app(settings: Optional[Settings] = None) -> FastAPI:
    settings = settings or Settings()
    if not settings.admin_token:
        settings.admin_token = new_token()
        log.warning("PAWS_ADMIN_TOKEN is not set; this run's admin token is %s", settings.admin_token)
    paths.configure(settings.data_dir)

    app = FastAPI(title="PAWS Studio", version="0.1.0",
                  description="Pairwise preferences over robot behaviour: labelling API and pages.")
    app.state.settings = settings
    app.state.web_dir = Path(settings.web_dir or WEB_DIR)
    _error_handlers(app)
    app.include_router(batches.router)
    app.include_router(annotators.router)
    app.include_router(label.router)
    app.include_router(clips.router)
    app.include_router(pages.router)
    app.include_router(runs.router)
    app.include_router(runs.pages)
    app.include_router(session.router)
    app.add_middleware(BodyGuard, settings=settings)
    accesslog.install()
    app.mount("/static", StaticFiles(directory=app.state.web_dir), name="static")

    @app.get("/api/health", tags=["health"])
    def health() -> dict[str, str]:
        return {"status": "ok"}

    return app


def serve(settings: Optional[Settings] = None) -> None:
    """Run the app with uvicorn on the configured host and port (loopback by default)."""
    import uvicorn

    settings = settings or Settings()
    uvicorn.run(create_app(settings), host=settings.host, port=settings.port, log_level="info")
