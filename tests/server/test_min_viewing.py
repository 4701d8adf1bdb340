"""Minimum viewing: with the batch setting on (the default), an answer other than a skip is
accepted only after both clips could have played once through at the fastest speed; the page keeps
its answer buttons off until both clips have played and says why."""

from __future__ import annotations

import pytest
from sqlalchemy import text

from storage import db


def _min_viewing(batch_id: int) -> None:
    with db.session() as s:
        s.execute(text("UPDATE batch SET min_viewing = 1 WHERE id = :b"), {"b": batch_id})
        s.commit()


def test_the_server_refuses_an_answer_before_the_clips_could_play(client, admin_h, annotator, rendered):
    r = client.post("/api/batches", json={"dataset_id": rendered["dataset_id"], "n_pairs": 2, "size": 64},
                    headers=admin_h)
    assert r.status_code == 201 and r.json()["min_viewing"] is True  # the default
    batch_id = rendered["batch_id"]
    _min_viewing(batch_id)
    alice = annotator("alice")
    comps = client.get(f"/api/label/next?batch={batch_id}&n=3", headers=alice).json()["comparisons"]
    # 64 frames at 20 fps, at 2x and less two frames: 1550 ms
    for ms in (100.0, 1549.0, None):
        body = {"comparison_id": comps[0]["id"], "choice": "left", "request_id": f"early{int(ms or 0):05d}"}
        r = client.post("/api/label", json=body if ms is None else {**body, "response_ms": ms}, headers=alice)
        assert r.status_code == 422 and "at least 1550 ms" in r.text, r.text
    r = client.post("/api/label", json={"comparison_id": comps[0]["id"], "choice": "left", "request_id": "late000001",
                                        "response_ms": 1550.0}, headers=alice)
    assert r.status_code == 200 and r.json()["created"], r.text
    r = client.post("/api/label", json={"comparison_id": comps[1]["id"], "choice": "skip", "request_id": "skip000001",
                                        "response_ms": 400.0}, headers=alice)
    assert r.status_code == 200, r.text


@pytest.mark.browser
@pytest.mark.slow
def test_the_page_unlocks_answers_once_both_clips_played(label_page, assert_accessible):
    from storage.labels import label_rows

    _min_viewing(label_page["batch_id"])
    page = label_page["open"]()
    page.wait_for_function("document.body.dataset.ready === '1'", timeout=30_000)
    assert page.is_disabled("#btn-left") and page.is_disabled("#btn-equal") and page.is_enabled("#btn-skip")
    assert "unlock once both clips have played" in page.inner_text("#viewing")
    assert_accessible(page)
    page.keyboard.press("ArrowLeft")  # too early: nothing happens
    page.wait_for_timeout(300)
    assert page.evaluate("document.body.dataset.unsent") in (None, "0")
    page.select_option("#speed", "2")
    page.wait_for_function("document.body.dataset.viewed === '1'", timeout=15_000)
    assert page.is_enabled("#btn-left") and not page.is_visible("#viewing")
    page.keyboard.press("ArrowLeft")
    page.wait_for_function("document.body.dataset.unsent === '0' && document.body.dataset.viewed === '0'",
                           timeout=15_000)
    with db.session() as s:
        rows = [r for r in label_rows(s, dataset_id=label_page["dataset_id"], batch_id=label_page["batch_id"])
                if r.labeller == "page"]
    assert [r.choice for r in rows] == ["left"] and rows[0].response_ms >= 1550
    assert label_page["errors"] == []
