"""Request bodies: a caller without a token, or a body over the configured limit, is answered
before the server reads the body; tokens stay out of the access log."""

from __future__ import annotations

import socket
import uuid
from urllib.parse import urlsplit

import httpx
import pytest

from tests.server.conftest import ADMIN

FIFTY_MB = 50 * 1024 * 1024


def _post_head_only(base: str, path: str, length: int, headers: dict | None = None) -> bytes:
    """Send a request's head and 1 KB of a body declared `length` long; return what the server
    answers within 10 s (a server waiting for the rest of the body answers nothing)."""
    url = urlsplit(base)
    lines = [f"POST {path} HTTP/1.1", f"Host: {url.netloc}", "Content-Type: application/json",
             f"Content-Length: {length}"] + [f"{k}: {v}" for k, v in (headers or {}).items()]
    with socket.create_connection((url.hostname, url.port), timeout=10) as sock:
        sock.sendall(("\r\n".join(lines) + "\r\n\r\n").encode() + b"[" + b" " * 1023)
        answer = b""
        while True:  # the head and the body may come in separate segments; the server then closes
            try:
                part = sock.recv(65536)
            except (TimeoutError, ConnectionResetError):
                return answer
            if not part:
                return answer
            answer += part


@pytest.mark.slow
def test_unauthenticated_or_oversized_bodies_are_refused_unread(serve_app, annotator):
    base = serve_app()
    answer = _post_head_only(base, "/api/batches", FIFTY_MB)
    assert answer.startswith(b"HTTP/1.1 401"), answer[:200]
    answer = _post_head_only(base, "/api/label", FIFTY_MB, {"Authorization": "Bearer not-a-token"})
    assert answer.startswith(b"HTTP/1.1 401"), answer[:200]
    answer = _post_head_only(base, "/api/batches", FIFTY_MB, {"Authorization": f"Bearer {ADMIN}"})
    assert answer.startswith(b"HTTP/1.1 413") and b"over the limit of 1048576 bytes" in answer
    # the server still serves after refusing them
    assert httpx.get(f"{base}/api/health").status_code == 200


def test_the_limit_is_configured_and_holds_for_chunked_bodies(serve_app, rendered):
    base = serve_app(max_body_bytes=2000)
    h = {"Authorization": f"Bearer {ADMIN}"}
    small = {"dataset_id": rendered["dataset_id"], "n_pairs": 1, "name": "x" * 50}
    assert httpx.post(f"{base}/api/batches", json=small, headers=h).status_code == 201
    big = dict(small, name="x" * 3000)
    r = httpx.post(f"{base}/api/batches", json=big, headers=h)
    assert r.status_code == 413 and "2000 bytes" in r.json()["detail"]

    def chunks(n: int):
        body = httpx.Request("POST", "/", json=dict(small, name="y" * n)).content
        for i in range(0, len(body), 500):
            yield body[i:i + 500]

    r = httpx.post(f"{base}/api/batches", content=chunks(3000), headers=dict(h, **{"Content-Type": "application/json"}))
    assert r.status_code == 413
    r = httpx.post(f"{base}/api/batches", content=chunks(60), headers=dict(h, **{"Content-Type": "application/json"}))
    assert r.status_code == 201, r.text
    r = httpx.post(f"{base}/api/batches", content=chunks(3000), headers={"Content-Type": "application/json"})
    assert r.status_code == 401


def test_tokens_stay_out_of_the_access_log_and_a_session_cookie_carries_them(serve_app, access_log, rendered,
                                                                              annotator):
    base = serve_app()
    token = annotator("logged")["Authorization"].split()[1]
    with httpx.Client(base_url=base) as c:
        assert c.get(f"/label?batch={rendered['batch_id']}&token={token}").status_code == 200
        assert c.get(f"/dashboard?token={ADMIN}").status_code == 200
        nxt = c.get(f"/api/label/next?batch={rendered['batch_id']}", headers={"X-Paws-Token": token}).json()
        clip = nxt["comparisons"][0]["left"]["url"]
        assert c.get(f"{clip}?token={token}").status_code == 200
        # the page's session: an HttpOnly, SameSite=Strict cookie, and clips need no token
        assert c.get(clip).status_code == 401
        r = c.post("/api/session", headers={"Authorization": f"Bearer {token}"})
        assert r.status_code == 204
        cookie = r.headers["set-cookie"].lower()
        assert "httponly" in cookie and "samesite=strict" in cookie and "path=/" in cookie
        assert c.get(clip).status_code == 200
        body = {"comparison_id": nxt["comparisons"][0]["id"], "choice": "left", "request_id": uuid.uuid4().hex}
        assert c.post("/api/label", json=body).status_code == 200  # the cookie alone
        assert c.get("/api/batches").status_code == 401  # an annotator's cookie is no admin token
        assert c.delete("/api/session").status_code == 204
        assert c.get(clip).status_code == 401
    assert httpx.post(f"{base}/api/session", headers={"Authorization": f"Bearer {ADMIN}"}).status_code == 401
    logged = "\n".join(access_log.lines)
    assert "/api/clips/" in logged and "token=***" in logged
    assert token not in logged and ADMIN not in logged


def test_a_token_is_looked_up_once_and_an_unknown_one_every_time(client, rendered, annotator, monkeypatch):
    """A server process looks an annotator's token up in the store once (the next pair's) and
    trusts it for `TOKEN_CACHE_S`, not on every request; an unknown token is looked up each
    time, so an annotator made after it was refused is known at once."""
    from server import deps

    monkeypatch.setattr(deps, "TOKEN_CACHE_S", 600.0)  # however slowly this machine runs the requests
    lookups: list[str] = []
    look_up = deps.annotator_labeller

    def counted(s, *, token):
        lookups.append(token)
        return look_up(s, token=token)

    monkeypatch.setattr(deps, "annotator_labeller", counted)
    b = rendered["batch_id"]
    h = annotator("once")
    assert lookups == []  # creating it checks nothing by token
    pair = client.get(f"/api/label/next?batch={b}&n=1", headers=h).json()["comparisons"][0]["id"]
    for _ in range(2):
        r = client.post("/api/label", headers=h, json={"comparison_id": pair, "choice": "left",
                                                       "request_id": uuid.uuid4().hex})
        assert r.status_code in (200, 201), r.text
    assert len(lookups) == 1, lookups
    for _ in range(2):  # a bad token is refused, and looked up each time
        r = client.post("/api/label", headers={"Authorization": "Bearer nope"}, json={"comparison_id": pair})
        assert r.status_code == 401
    assert lookups[1:] == ["nope", "nope"]


def test_a_finished_route_gives_its_connection_back_before_its_response_waits_for_a_thread(
        client, rendered, annotator, monkeypatch):
    """Sync routes and the serialising of their responses share the threadpool. With more
    concurrent requests than threads, a route that kept its connection until its response was
    sent (FastAPI ends the session dependency then) left the next routes waiting for the pool (a
    500 after the pool's timeout; 500 open-loop annotators on one process stopped the server).
    Two threads, three connections (the server: 40 threads, 64 connections)."""
    import asyncio

    import anyio.to_thread
    from sqlalchemy import create_engine

    from server.app import create_app
    from server.settings import Settings
    from storage import db

    if rendered["database_url"] is not None:
        pytest.skip("the pool under test is SQLite's; PostgreSQL's routes are the same code")
    url = db.database_url()
    tight = create_engine(url, connect_args={"check_same_thread": False, "timeout": 30},
                          pool_size=3, max_overflow=0, pool_timeout=3)
    monkeypatch.setitem(db._engines, url, tight)
    heads = [annotator(f"pool{i}") for i in range(6)]
    app = create_app(Settings(admin_token=ADMIN, data_dir=rendered["dir"], lease_s=60))
    batch = rendered["batch_id"]

    async def load() -> list[int]:
        anyio.to_thread.current_default_thread_limiter().total_tokens = 2
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://test", timeout=30) as c:
            rs = await asyncio.gather(*[c.get(f"/api/label/next?batch={batch}&n=1", headers=h)
                                        for _ in range(3) for h in heads])
        return [r.status_code for r in rs]

    codes = asyncio.run(load())
    tight.dispose()
    assert codes == [200] * 18, codes
