"""One rule for a token in the URL: `?token=` (by any spelling that decodes to it) is taken on GET
requests only and masked in the access log by every such spelling; a request with a body or
that changes something is told to send its token in a header."""

from __future__ import annotations

import uuid

import httpx

from server.deps import URL_TOKEN_REFUSED


def test_a_url_token_is_taken_on_gets_only_and_masked_by_every_spelling(serve_app, access_log, rendered, annotator):
    token = annotator("url")["Authorization"].split()[1]
    base = serve_app()
    b = rendered["batch_id"]
    with httpx.Client(base_url=base, timeout=30) as c:
        for name in ("token", "tok%65n", "%74oken"):
            r = c.get(f"/api/label/batches?{name}={token}")
            assert r.status_code == 200, (name, r.text)
        nxt = c.get(f"/api/label/next?batch={b}&n=1&token={token}")
        assert nxt.status_code == 200, nxt.text
        pair = nxt.json()["comparisons"][0]
        assert c.get(f"{pair['left']['url']}?TOK%45N=x&token={token}").status_code == 200
        body = {"comparison_id": pair["id"], "choice": "left", "request_id": uuid.uuid4().hex, "response_ms": 4000}
        for path, sent in (("/api/label", body), ("/api/label/undo", {"batch_id": b}), ("/api/session", None)):
            r = c.post(f"{path}?token={token}", json=sent) if sent is not None else c.post(f"{path}?token={token}")
            assert r.status_code == 401 and r.json()["detail"] == URL_TOKEN_REFUSED, (path, r.text)
        # nothing was stored by the refused answer: the pair is still the annotator's to answer
        ok = c.post("/api/label", json=body, headers={"Authorization": f"Bearer {token}"})
        assert ok.status_code in (200, 201) and ok.json()["created"] is True, ok.text
        # a wrong token in the URL is refused as any wrong token is
        assert c.get("/api/label/batches?token=nope").status_code == 401
    logged = "\n".join(access_log.lines)
    assert "/api/label/batches?tok%65n=***" in logged and "?%74oken=***" in logged and "TOK%45N=***" in logged
    assert token not in logged
