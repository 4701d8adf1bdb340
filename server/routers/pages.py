"""The web pages. The label page reads its token and batch from the URL and talks to /api."""

from __future__ import annotations

from fastapi import Request
from fastapi.responses import FileResponse, RedirectResponse

from server.deps import StoreRouter

router = StoreRouter(include_in_schema=False)


@router.get("/")
def root(request: Request) -> RedirectResponse:
    return RedirectResponse(f"/label?{request.url.query}" if request.url.query else "/label")


@router.get("/favicon.ico")
def favicon(request: Request) -> FileResponse:
    return FileResponse(request.app.state.web_dir / "favicon.svg", media_type="image/svg+xml")


@router.get("/label")
def label_page(request: Request) -> FileResponse:
    return FileResponse(request.app.state.web_dir / "label.html", media_type="text/html",
                        headers={"Cache-Control": "no-cache"})
