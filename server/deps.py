"""Dependencies shared by the routers: a store session, the settings, and the two kinds of caller."""

from __future__ import annotations

import hmac
from collections.abc import Iterator
from typing import Annotated, Optional

from fastapi import Depends, Header, HTTPException, Query, Request, status
from sqlmodel import Session

from server.settings import Settings
from storage import db
from storage.annotation import annotator_labeller
from storage.models import Labeller


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


def get_session() -> Iterator[Session]:
    with db.session() as s:
        yield s


SessionDep = Annotated[Session, Depends(get_session)]
SettingsDep = Annotated[Settings, Depends(get_settings)]


def _token(authorization: Optional[str], x_paws_token: Optional[str], token: Optional[str]) -> Optional[str]:
    if authorization and authorization.lower().startswith("bearer "):
        return authorization[7:].strip()
    return x_paws_token or token


def require_admin(
    settings: SettingsDep,
    authorization: Annotated[Optional[str], Header()] = None,
    x_paws_token: Annotated[Optional[str], Header()] = None,
) -> None:
    given = _token(authorization, x_paws_token, None)
    if not given or not hmac.compare_digest(given, settings.admin_token or ""):
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "admin token required",
                            headers={"WWW-Authenticate": "Bearer"})


def require_annotator(
    s: SessionDep,
    authorization: Annotated[Optional[str], Header()] = None,
    x_paws_token: Annotated[Optional[str], Header()] = None,
    token: Annotated[Optional[str], Query(description="Annotator token (for <video> URLs).")] = None,
) -> Labeller:
    given = _token(authorization, x_paws_token, token)
    who = annotator_labeller(s, token=given) if given else None
    if who is None:
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "a valid annotator token is required",
                            headers={"WWW-Authenticate": "Bearer"})
    return who


AdminDep = Annotated[None, Depends(require_admin)]
AnnotatorDep = Annotated[Labeller, Depends(require_annotator)]
