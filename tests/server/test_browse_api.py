"""The dataset browser over HTTP and in a real browser: levels and segments with their labels and
rendered clips (the shared rendered batch's), the filters, the admin's clip route, bad input; the
page `/datasets/{id}` filters to the labelled segments and plays a clip, and passes the axe check."""

from __future__ import annotations

import pytest

from tests.server.conftest import ADMIN

H = {"Authorization": f"Bearer {ADMIN}"}


def _label_first_pair(batch_id: int) -> tuple[int, int]:
    """An annotator answers the batch's first pair `left`; returns its two segments."""
    from storage import db
    from storage import labels as store
    from storage.models import row_id

    with db.session() as s:
        first = store.comparisons(s, batch_id)[0]
        who, _ = store.create_annotator(s, "browse")
        s.commit()
        store.write_labels(s, labeller_id=row_id(who), labels=[store.LabelIn(row_id(first), "left")])
        return first.seg_1, first.seg_2


def test_browse_filters_and_clips(client, rendered):
    d, b = rendered["dataset_id"], rendered["batch_id"]
    won, lost = _label_first_pair(b)
    got = client.get(f"/api/datasets/{d}/browse?limit=500", headers=H).json()
    assert got["segments_total"] == 60 and len(got["levels"]) == 4
    assert sum(lv["segments"] for lv in got["levels"]) == 60
    by = {seg["segment"]: seg for seg in got["segments"]}
    assert by[won]["labels"]["won"] == 1 and by[lost]["labels"]["lost"] == 1
    with_clip = [seg for seg in got["segments"] if seg["clip_url"]]
    assert len(with_clip) == 12  # the batch's six pairs, rendered
    clip = client.get(with_clip[0]["clip_url"], headers=H)
    assert clip.status_code == 200 and clip.headers["content-type"] == "video/mp4" and len(clip.content) > 500
    assert client.get(with_clip[0]["clip_url"]).status_code == 401
    bare = next(seg["segment"] for seg in got["segments"] if not seg["clip_url"])
    assert client.get(f"/api/datasets/{d}/segments/{bare}/clip", headers=H).status_code == 404
    labelled = client.get(f"/api/datasets/{d}/browse?labelled=true", headers=H).json()
    assert sorted(seg["segment"] for seg in labelled["segments"]) == sorted([won, lost])
    level = by[won]["level"]
    of_level = client.get(f"/api/datasets/{d}/browse?level={level}&limit=500", headers=H).json()
    assert {seg["level"] for seg in of_level["segments"]} == {level}
    assert of_level["matching"] == next(lv["segments"] for lv in got["levels"] if lv["level"] == level)
    assert client.get("/api/datasets/999/browse", headers=H).status_code == 404
    assert client.get(f"/api/datasets/{d}/browse?limit=0", headers=H).status_code == 422
    assert client.get(f"/api/datasets/{d}/browse?labelled=maybe", headers=H).status_code == 422
    assert client.get(f"/api/datasets/{d}/browse").status_code == 401
    page = client.get(f"/datasets/{d}")
    assert page.status_code == 200 and "dataset.js" in page.text


@pytest.mark.browser
@pytest.mark.slow
def test_the_dataset_page_filters_and_plays_a_clip(label_page, assert_accessible):
    d = label_page["dataset_id"]
    won, lost = _label_first_pair(label_page["batch_id"])
    page = label_page["open"]((1366, 900), f"/datasets/{d}?token=adm")
    page.wait_for_function("document.body.dataset.ready === '1'", timeout=30_000)
    assert page.locator("#levels tbody tr").count() == 4
    assert page.locator("#segments tbody tr").count() == 50
    assert "50 of 60 matching" in page.inner_text("#matching")
    page.select_option("#labelled", "true")
    page.wait_for_function("document.querySelectorAll('#segments tbody tr').length === 2", timeout=15_000)
    rows = [page.locator("#segments tbody tr").nth(i).locator("td").all_inner_texts() for i in range(2)]
    assert sorted(int(r[0]) for r in rows) == sorted([won, lost])
    labels = {int(r[0]): r[4] for r in rows}
    assert labels[won] == "1 / 0 / 0 / 0" and labels[lost] == "0 / 1 / 0 / 0"
    page.wait_for_function("[...document.querySelectorAll('#segments video')].length === 2 && "
                           "[...document.querySelectorAll('#segments video')].every(v => v.readyState >= 2)",
                           timeout=30_000)
    assert_accessible(page)
    assert label_page["errors"] == []
