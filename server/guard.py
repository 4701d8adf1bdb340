"""Requests that carry a body are checked before any of it is read: the caller must present a
known token (401), and the body must fit `Settings.max_body_bytes` (413), by its Content-Length,
or, for a chunked body, as it arrives (at most the limit is ever held). Every route that takes a
body wants a token, so an unauthenticated client can make the server read nothing."""

from __future__ import annotations

from starlette.requests import Request
from starlette.responses import JSONResponse
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from server.deps import CALLER_KEY, SESSION_COOKIE, URL_TOKEN_REFUSED, header_token, known_caller
from server.settings import Settings


class BodyGuard:
    def __init__(self, app: ASGIApp, settings: Settings):
        self.app = app
        self.settings = settings

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        request = Request(scope)
        length = request.headers.get("content-length")
        chunked = "transfer-encoding" in request.headers
        if not chunked and length in (None, "0"):
            return await self.app(scope, receive, send)
        given = (header_token(request.headers.get("authorization"), request.headers.get("x-paws-token"))
                 or request.cookies.get(SESSION_COOKIE))
        caller = await known_caller(self.settings, given)
        if caller is None:
            url_only = not given and "token" in request.query_params
            return await _refuse(401, URL_TOKEN_REFUSED if url_only else "a valid admin or annotator token is required",
                                 scope, receive, send)
        scope[CALLER_KEY] = (given, caller)  # the route's dependency takes it from here
        limit = self.settings.max_body_bytes
        if length is not None and not chunked:
            if not length.isdigit() or int(length) > limit:
                return await _refuse(413, f"the request body is over the limit of {limit} bytes",
                                     scope, receive, send)
            return await self.app(scope, receive, send)
        body = bytearray()
        more = True
        while more:
            message = await receive()
            if message["type"] != "http.request":
                return
            body += message.get("body", b"")
            more = message.get("more_body", False)
            if len(body) > limit:
                return await _refuse(413, f"the request body is over the limit of {limit} bytes",
                                     scope, receive, send)
        await self.app(scope, _replay(bytes(body), receive), send)


async def _refuse(code: int, detail: str, scope: Scope, receive: Receive, send: Send) -> None:
    headers = {"WWW-Authenticate": "Bearer"} if code == 401 else {"Connection": "close"}
    body = {"detail": detail, "errors": []}  # server.schemas.ErrorPublic
    await JSONResponse(body, status_code=code, headers=headers)(scope, receive, send)


def _replay(body: bytes, receive: Receive) -> Receive:
    sent = False

    async def again() -> Message:
        nonlocal sent
        if sent:
            return await receive()
        sent = True
        return {"type": "http.request", "body": body, "more_body": False}

    return again
