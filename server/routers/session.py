"""The label page's session: it trades the annotator's token (from its link) for a cookie, so that
neither its clip URLs nor its later page loads carry the token where access logs record it."""

from __future__ import annotations

from fastapi import Request, Response, status

from server.deps import SESSION_COOKIE, AnnotatorDep, StoreRouter, request_token

router = StoreRouter(prefix="/api/session", tags=["session"])


@router.post("", status_code=status.HTTP_204_NO_CONTENT, response_class=Response)
def start(request: Request, who: AnnotatorDep) -> Response:
    """Set the annotator's session cookie: HttpOnly (scripts cannot read it), SameSite=Strict (no
    other site's page can send it), for this server's paths."""
    response = Response(status_code=status.HTTP_204_NO_CONTENT)
    token = request_token(request)
    response.set_cookie(SESSION_COOKIE, token or "", httponly=True, samesite="strict", path="/",
                        secure=request.url.scheme == "https")
    return response


@router.delete("", status_code=status.HTTP_204_NO_CONTENT, response_class=Response)
def end() -> Response:
    response = Response(status_code=status.HTTP_204_NO_CONTENT)
    response.delete_cookie(SESSION_COOKIE, path="/", httponly=True, samesite="strict")
    return response
