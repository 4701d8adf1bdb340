"""Dependencies shared by the routers: a store session, the settings, and the two kinds of caller.

A token comes in the `Authorization: Bearer` header (or `X-Paws-Token`); an annotator's may also
come in the session cookie the label page sets (`POST /api/session`), which is what lets a
`<video>` element fetch clips without a token in its URL."""

from __future__ import annotations

import functools
import hmac
import inspect
import time
import typing
from collections.abc import Callable, Iterator
from typing import Annotated, Any, Optional, Union

from fastapi import APIRouter, Depends, HTTPException, Request, status
from fastapi.openapi.models import HTTPBearer as HTTPBearerModel
from fastapi.security.base import SecurityBase
from sqlmodel import Session
from starlette.concurrency import run_in_threadpool

from server.settings import Settings
from storage import db
from storage.annotation import TOKEN_CACHE_S, annotator_labeller
from storage.models import Labeller


async def get_settings(request: Request) -> Settings:  # async: no thread for a lookup
    return request.app.state.settings


def get_session() -> Iterator[Session]:
    with db.session(keep_rows=True) as s:  # a request's session: its rows are looked up once
        yield s


SessionDep = Annotated[Session, Depends(get_session)]
SettingsDep = Annotated[Settings, Depends(get_settings)]


SESSION_COOKIE = "paws_annotator"


def header_token(authorization: Optional[str], x_paws_token: Optional[str]) -> Optional[str]:
    if authorization and authorization.lower().startswith("bearer "):
        return authorization[7:].strip()
    return x_paws_token


def is_admin(settings: Settings, given: Optional[str]) -> bool:
    return bool(given) and hmac.compare_digest(given or "", settings.admin_token or "")


ADMIN = "admin"


# Annotators by token, per store, as found in it, each with when it was found (monotonic time).
# A lookup and the thread it needs were a tenth of a next-pair request, so each process looks a
# token up once and trusts what it found for TOKEN_CACHE_S (`storage.annotation`), not on every
# request, and no longer: every process refuses a revoked token within TOKEN_CACHE_S (the process
# that revokes it at once, `forget_annotator`). Tokens that were not found are not remembered (an
# annotator created meanwhile is known at once).
_ANNOTATORS: dict[tuple[str, str], tuple[Labeller, float]] = {}
_ANNOTATORS_MAX = 100_000


def known_annotator(given: str) -> Optional[Labeller]:
    """The annotator whose token `given` is, if this process found it in the last TOKEN_CACHE_S."""
    hit = _ANNOTATORS.get((db.database_url(), given))
    if hit is None or time.monotonic() - hit[1] >= TOKEN_CACHE_S:
        return None
    return hit[0]


def find_annotator(p: db.Plain, given: str) -> Optional[Labeller]:
    """The annotator whose token `given` is, looked up in the store (or found in the last
    TOKEN_CACHE_S)."""
    who = known_annotator(given)
    if who is not None:
        return who
    key = (db.database_url(), given)
    who = annotator_labeller(p, token=given)
    if who is None:
        _ANNOTATORS.pop(key, None)
    else:
        if len(_ANNOTATORS) >= _ANNOTATORS_MAX:
            _ANNOTATORS.clear()
        _ANNOTATORS[key] = (who, time.monotonic())
    return who


def forget_annotator(labeller_id: int) -> None:
    """Drop what this process found for the annotator's tokens (it has just revoked them)."""
    for key in [k for k, (who, _) in list(_ANNOTATORS.items()) if who.id == labeller_id]:
        _ANNOTATORS.pop(key, None)


async def known_caller(settings: Settings, given: Optional[str]) -> Union[Labeller, str, None]:
    """`ADMIN` for the admin token, the annotator whose token `given` is, or None (which of the
    two a route wants, the route's own dependency checks). A store lookup, if one is needed,
    runs as the label routes' store work does (`in_plain`): 50 annotators arriving at once each
    looked their token up in a thread, in an ORM session, and the last waited about 100 ms."""
    if not given:
        return None
    if is_admin(settings, given):
        return ADMIN
    return known_annotator(given) or await in_plain(functools.partial(find_annotator, given=given))


# The request-scope key under which `server.guard.BodyGuard` leaves (token, annotator) once it
# has looked the token up, so the route's dependency does not look it up again.
CALLER_KEY = "paws_caller"


# The methods on which a token may come in the URL (`?token=`): a first link to the label page,
# and a `<video>` element of a client that cannot keep the session cookie, only ever GET. A request
# that changes something carries its token in a header or the session cookie, so no proxy or
# access log sees it in a URL; one that puts it in the URL anyway is told so (401).
URL_TOKEN_METHODS = frozenset({"GET", "HEAD"})


def request_token(request: Request) -> Optional[str]:
    """The token a request carries: in `Authorization: Bearer`, in `X-Paws-Token`, in the label
    page's session cookie, or, on a GET, in `?token=` (by any spelling of its name that decodes
    to it: `?tok%65n=` too, which `server.accesslog` masks the same)."""
    h = request.headers
    found = header_token(h.get("authorization"), h.get("x-paws-token")) or request.cookies.get(SESSION_COOKIE)
    if found or request.method not in URL_TOKEN_METHODS:
        return found
    return request.query_params.get("token")


URL_TOKEN_REFUSED = ("a token in the URL (?token=) is taken on GET requests only: send it in "
                     "`Authorization: Bearer TOKEN` or `X-Paws-Token: TOKEN`")


class TokenAuth(SecurityBase):
    """A kind of caller as a security scheme of the OpenAPI schema (an HTTP bearer token), and
    the dependency that checks it, reading the request itself. Four declared header, cookie and
    query parameters, parsed and validated by FastAPI on every request, made authentication the
    costliest part of a label request."""

    def __init__(self, name: str, description: str):
        self.model = HTTPBearerModel(description=description)
        self.scheme_name = name


def _unauthorized(detail: str) -> HTTPException:
    return HTTPException(status.HTTP_401_UNAUTHORIZED, detail, headers={"WWW-Authenticate": "Bearer"})


class AdminAuth(TokenAuth):
    async def __call__(self, request: Request) -> None:
        h = request.headers
        if not is_admin(request.app.state.settings, header_token(h.get("authorization"), h.get("x-paws-token"))):
            raise _unauthorized("admin token required")


class AnnotatorAuth(TokenAuth):
    async def __call__(self, request: Request) -> Labeller:
        given = request_token(request)
        checked = request.scope.get(CALLER_KEY)
        if given and checked is not None and checked[0] == given:
            who = checked[1] if isinstance(checked[1], Labeller) else None
        else:
            found = await known_caller(request.app.state.settings, given)
            who = found if isinstance(found, Labeller) else None
        if who is None:
            url_only = not given and "token" in request.query_params
            raise _unauthorized(URL_TOKEN_REFUSED if url_only else "a valid annotator token is required")
        return who


require_admin = AdminAuth("admin", "The admin token (PAWS_ADMIN_TOKEN) in `Authorization: Bearer TOKEN` "
                                   "or `X-Paws-Token: TOKEN`.")
require_annotator = AnnotatorAuth(
    "annotator", "An annotator's token in `Authorization: Bearer TOKEN` or `X-Paws-Token: TOKEN`, or the "
                 "label page's session cookie (`POST /api/session`), or, on GET requests only, `?token=TOKEN` "
                 "for clients that cannot keep the cookie (a `<video>` element's URL).")
AdminDep = Annotated[None, Depends(require_admin)]
AnnotatorDep = Annotated[Labeller, Depends(require_annotator)]


T = typing.TypeVar("T")


async def in_store(work: Callable[[Session], T]) -> T:
    """`work(session)` in the threadpool, with a store session that commits (or rolls back on an
    error) and closes before the thread is given back.

    The annotators' routes are async and do all their store work in this one call: a sync route
    took six trips between the event loop and the threadpool (its session's start and end, each
    sync dependency, the route, the check of its response), each costing as much as a query."""
    def run() -> T:
        with db.session(keep_rows=True) as s:
            return work(s)

    return await run_in_threadpool(run)


async def in_plain(work: Callable[[db.Plain], T]) -> T:
    """`work(p)` on a plain store connection (`db.plain`) that commits (or rolls back on an
    error) and goes back to the pool: for the routes a label page calls on every answer, whose
    store work is all plain SQL (an ORM session cost more than all their statements).

    On SQLite it runs first in the event loop itself, on a connection that never waits: with
    nothing else writing, it takes well under a millisecond, and the trip to a thread and back
    (waking it, the event loop and the GIL between them) cost more. Should it meet a lock taken
    (another writer of this process or of another), it is rolled back and runs again in the
    threadpool, which waits for the store as long as it must. A PostgreSQL store always answers
    over the network, so there the work always runs in the threadpool."""
    if db.backend_of_url(db.database_url()) == "sqlite":
        try:
            with db.plain(waits=False) as p:
                return work(p)
        except db.Busy:
            pass

    def run() -> T:
        with db.plain() as p:
            return work(p)

    return await run_in_threadpool(run)


def ends_its_session(endpoint: Callable[..., Any]) -> Callable[..., Any]:
    """A sync route that commits (or, on an error, rolls back) its store session as it returns, in
    its own thread, so the connection goes back to the pool with the route.

    FastAPI ends a `yield` dependency only after the response is sent, and serialises a sync
    route's response on the same threadpool the routes run on. Under more concurrent requests
    than threads, finished routes then held their connections while their responses waited for a
    thread, and the threads were taken by new routes waiting for a connection: 500 open-loop
    annotators stopped one server process (every thread waiting for the pool, every connection
    held by a finished route). The dependency's own end then has nothing left to commit."""
    hints = typing.get_type_hints(endpoint, include_extras=True)
    names = [n for n, t in hints.items() if t == SessionDep and n != "return"]
    if not names or inspect.iscoroutinefunction(endpoint):
        return endpoint
    name = names[0]

    @functools.wraps(endpoint)
    def route(*args: Any, **kwargs: Any) -> Any:
        s: Session = kwargs[name]
        try:
            out = endpoint(*args, **kwargs)
        except BaseException:
            s.rollback()
            raise
        s.commit()
        return out

    sig = inspect.signature(endpoint)  # resolved here: FastAPI reads the wrapper's module otherwise
    route.__signature__ = sig.replace(  # type: ignore[attr-defined]
        parameters=[p.replace(annotation=hints.get(p.name, p.annotation)) for p in sig.parameters.values()],
        return_annotation=hints.get("return", sig.return_annotation))
    return route


class StoreRouter(APIRouter):
    """The routers of this server: every sync route that takes a `SessionDep` ends its session
    as it returns (`ends_its_session`)."""

    def add_api_route(self, path: str, endpoint: Callable[..., Any], **kwargs: Any) -> None:
        super().add_api_route(path, ends_its_session(endpoint), **kwargs)
