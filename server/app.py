"""`create_app()`: the FastAPI app. Routers live in server/routers/, one per resource; add one with
one `include_router` line below. Never imports torch, MuJoCo or MetaWorld (tests check)."""

from __future__ import annotations

import gc
import importlib.util
import logging
from collections.abc import AsyncIterator, Awaitable, Callable, Sequence
from contextlib import asynccontextmanager
from functools import partial
from pathlib import Path
from typing import Any, Optional

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException

from server import accesslog, schemas
from server.guard import BodyGuard
from server.routers import annotators, batches, browse, clips, comparisons, label, pages, runs, session, videos
from server.settings import Settings
from server.unavailable import StoreFaults
from storage import db, paths
from storage.annotation import Conflict
from storage.arrays import CorruptDataError
from storage.clips import ClipNotFound
from storage.datasets import DatasetNotFound
from storage.errors import InputError
from storage.jobs import JobNotFound
from storage.labels import NotFound, new_token

log = logging.getLogger(__name__)


def web_dir() -> Path:
    """The label page's and the dashboard's files: the `web` package's folder, found by the import
    system (the project's `web/` in a checkout or an editable install, `site-packages/web` from
    the wheel). `web/` holds no Python, so it is a namespace package: its first folder is taken."""
    spec = importlib.util.find_spec("web")
    folders = list(spec.submodule_search_locations or []) if spec else []
    found = [Path(f) for f in folders if (Path(f) / "label.html").is_file()]
    if not found:
        raise RuntimeError("the web pages (package `web`, label.html) are not installed: reinstall paws-studio")
    return found[0]


def error_body(detail: str, errors: Sequence[Any] = ()) -> dict[str, Any]:
    """An `ErrorPublic` as JSON: the one shape of every error answer."""
    return schemas.ErrorPublic(detail=detail, errors=list(errors)).model_dump()


async def _invalid_request(_request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, RequestValidationError)
    items = [schemas.ErrorItem(loc=[x if isinstance(x, int) else str(x) for x in e["loc"]],
                               msg=str(e["msg"]).removeprefix("Value error, "), type=str(e["type"]))
             for e in exc.errors()]
    detail = "; ".join(".".join(str(x) for x in i.loc) + ": " + i.msg for i in items) or "invalid request"
    return JSONResponse(error_body(detail, items), status_code=422)


async def _http_error(_request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, StarletteHTTPException)
    return JSONResponse(error_body(str(exc.detail)), status_code=exc.status_code, headers=exc.headers)


def _error_handlers(app: FastAPI) -> None:
    def handler(code: int) -> Callable[[Request, Exception], Awaitable[JSONResponse]]:
        async def h(_request: Request, exc: Exception) -> JSONResponse:
            return JSONResponse(error_body(str(exc)), status_code=code)
        return h

    for exc in (NotFound, DatasetNotFound, ClipNotFound, JobNotFound):
        app.add_exception_handler(exc, handler(404))
    app.add_exception_handler(Conflict, handler(409))
    app.add_exception_handler(CorruptDataError, handler(500))
    app.add_exception_handler(FileExistsError, handler(409))
    app.add_exception_handler(InputError, handler(422))  # any other ValueError is a bug: 500
    app.add_exception_handler(RequestValidationError, _invalid_request)
    app.add_exception_handler(StarletteHTTPException, _http_error)


_frozen = False


@asynccontextmanager
async def _lifespan(_app: FastAPI) -> AsyncIterator[None]:
    """As the server starts: everything made so far (modules, the app, its routes and schemas) is
    kept out of the garbage collector's full passes (`gc.freeze`): those passes visited every one
    of those objects, and a request that met one waited for it. A SQLite store's log is copied
    into its file from a thread (`storage.db.Checkpointer`), not by the commit of a request. The
    store is opened here: the first requests found its engine made and its schema checked."""
    global _frozen
    db.engine()  # the store opened (and its schema checked) before the first request, not by it
    if not _frozen:  # once a process: what a later app leaves behind stays collectable
        gc.collect()
        gc.freeze()
        _frozen = True
    checkpointer = db.Checkpointer().start() if db.backend_of_url(db.database_url()) == "sqlite" else None
    try:
        yield
    finally:
        if checkpointer is not None:
            checkpointer.stop()


def create_app(settings: Optional[Settings] = None) -> FastAPI:
    settings = settings or Settings()
    if not settings.admin_token:
        settings.admin_token = new_token()
        log.warning("PAWS_ADMIN_TOKEN is not set; this run's admin token is %s", settings.admin_token)
    paths.configure(settings.data_dir, settings.database_url)

    app = FastAPI(title="PAWS Studio", version="0.1.0", lifespan=_lifespan,
                  description="Pairwise preferences over robot behaviour: labelling API and pages.")
    app.state.settings = settings
    app.state.web_dir = Path(settings.web_dir or web_dir())
    _error_handlers(app)
    # Every API route wants a token (401) and may get a body (413 over the limit, before it is
    # read; 400 when it is not JSON) or invalid input (422); a route declares its own 404 and 409.
    api_errors = schemas.errors(400, 401, 413, 422)
    # Routes are matched in order: the label page's, on every answer, first.
    app.include_router(label.router, responses=api_errors)
    app.include_router(batches.router, responses=api_errors)
    app.include_router(annotators.router, responses=api_errors)
    app.include_router(clips.router, responses=api_errors)
    app.include_router(pages.router)
    app.include_router(runs.router, responses=api_errors)
    app.include_router(runs.pages)
    app.include_router(comparisons.router, responses=api_errors)
    app.include_router(comparisons.pages)
    app.include_router(videos.router, responses=api_errors)
    app.include_router(browse.router, responses=api_errors)
    app.include_router(browse.pages)
    app.include_router(session.router, responses=api_errors)
    app.add_middleware(BodyGuard, settings=settings)
    app.add_middleware(StoreFaults)  # outside the guard: a store down is 503, a full disk 507
    accesslog.install()
    app.mount("/static", StaticFiles(directory=app.state.web_dir), name="static")

    @app.get("/api/health", tags=["health"])
    def health() -> dict[str, str]:
        return {"status": "ok"}

    return app


def serve(settings: Optional[Settings] = None, workers: int = 1) -> None:
    """Run the app with uvicorn on the configured host and port (loopback by default), in
    `workers` processes sharing one listening socket.

    Every process is a whole server on the same store: leases, labels and retries stay right
    across them because the store keeps them so (PostgreSQL's row locks and unique constraints,
    SQLite's single writer). The store is opened (and migrated) once here, before they start."""
    import uvicorn
    from uvicorn.supervisors import Multiprocess

    settings = settings or Settings()
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    paths.configure(settings.data_dir, settings.database_url)
    db.engine()
    db.dispose()
    if workers == 1:
        uvicorn.run(create_app(settings), host=settings.host, port=settings.port, log_level="info")
        return
    if not settings.admin_token:  # one token for every process, not one each
        settings.admin_token = new_token()
        log.warning("PAWS_ADMIN_TOKEN is not set; this run's admin token is %s", settings.admin_token)
    # The app is made in each process from these settings (pickled to it), not from the environment.
    # A process that does not answer the supervisor's ping in time is killed and replaced; one
    # still importing the app on a busy machine needs longer than uvicorn's default 5 s.
    config = uvicorn.Config(partial(create_app, settings), factory=True, host=settings.host, port=settings.port,
                            workers=workers, log_level="info", timeout_worker_healthcheck=60)
    Multiprocess(config, sockets=[config.bind_socket()]).run()
