"""The answer-time floor: on every batch, with or without minimum viewing, the server stores no
answer (a skip neither) given less than 300 ms after its pair was shown; the label page ignores
such a press."""

from __future__ import annotations

from storage.annotation import MIN_SHOWN_MS


def test_the_server_refuses_an_answer_within_the_floor(client, annotator, rendered):
    batch_id = rendered["batch_id"]  # made without minimum viewing
    alice = annotator("alice")
    comps = client.get(f"/api/label/next?batch={batch_id}&n=4", headers=alice).json()["comparisons"]
    assert MIN_SHOWN_MS == 300.0
    for i, (choice, ms) in enumerate((("left", 5.0), ("skip", 66.0), ("equal", 299.0))):
        r = client.post("/api/label", headers=alice, json={
            "comparison_id": comps[0]["id"], "choice": choice, "request_id": f"soon{i:06d}", "response_ms": ms})
        assert r.status_code == 422 and "double press" in r.json()["detail"], r.text
    ok = [("left", 300.0), ("skip", 301.0), ("right", None)]  # no time sent: nothing to judge by
    for i, (choice, ms) in enumerate(ok):
        body = {"comparison_id": comps[i]["id"], "choice": choice, "request_id": f"late{i:06d}"}
        r = client.post("/api/label", headers=alice, json=body if ms is None else {**body, "response_ms": ms})
        assert r.status_code == 200 and r.json()["created"], r.text
    stats = client.get(f"/api/label/next?batch={batch_id}&n=4", headers=alice).json()["progress"]
    assert stats["mine"] == 3  # the three late answers, none of the early ones
