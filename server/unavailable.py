"""The store or the disk failing under a request, answered as what it is, in one place.

- The database cannot be reached, or dropped the connection (PostgreSQL crashed, restarting,
  refusing connections; a SQLite lock not freed within the busy timeout; no pool connection
  free in time): 503 with `Retry-After`, a retryable answer. The engine pings a pooled
  connection before handing it out (`storage.db`), so once the database is back the next request
  gets a fresh connection and the server needs no restart.
- No space left (ENOSPC on a file of the data folder, SQLite's `database or disk is full`,
  PostgreSQL's `disk_full`): 507. Whatever the request wrote is rolled back with its transaction.

`StoreFaults` is the outermost middleware of the app (inside Starlette's own error middleware),
so it sees these errors from a route, a dependency or `server.guard` alike; every other error
goes on as before (the exception handlers of `server.app`, or 500)."""

from __future__ import annotations

import logging
from typing import Optional

from starlette.responses import JSONResponse
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from storage.faults import FULL, FULL_TEXT, UNREACHABLE, store_fault

log = logging.getLogger(__name__)

RETRY_AFTER_S = 2  # what a 503 tells the client to wait before trying again
UNAVAILABLE = "the label store is unavailable; retrying will work once it is back"


def fault(exc: BaseException) -> Optional[tuple[int, str]]:
    """(status, detail) for an error that is the store's or the disk's fault
    (`storage.faults.store_fault`), else None."""
    kind = store_fault(exc)
    if kind == FULL:
        return 507, FULL_TEXT
    if kind == UNREACHABLE:
        return 503, UNAVAILABLE
    return None


def response(status: int, detail: str) -> JSONResponse:
    headers = {"Retry-After": str(RETRY_AFTER_S)} if status == 503 else {}
    return JSONResponse({"detail": detail, "errors": []}, status_code=status, headers=headers)  # ErrorPublic


class StoreFaults:
    """Answers a request that failed on the store or the disk with 503 or 507 (see `fault`), if
    nothing of its response was sent yet."""

    def __init__(self, app: ASGIApp):
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        started = False

        async def sending(message: Message) -> None:
            nonlocal started
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, receive, sending)
        except Exception as e:
            found = fault(e)
            if found is None or started:
                raise
            log.warning("%s %s: %s (%s: %s)", scope.get("method"), scope.get("path"), found[0],
                        type(e).__name__, str(e).splitlines()[0] if str(e) else "")
            await response(*found)(scope, receive, send)
