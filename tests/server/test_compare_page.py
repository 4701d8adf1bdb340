"""The comparison page in a real browser (Debian's Chromium, headless, driven by Playwright) on a
real uvicorn server: from the dashboard's link to the page, a comparison of two algorithms over
two seeds started on an oracle batch's row at tiny step counts, a real trainer worker trains the
runs, the page's table fills in with the store's numbers, and two runs' policy videos play side
by side; the page passes the axe check."""

from __future__ import annotations

import json

import pytest

from tests.server.test_comparisons import TINY, TINY_PAWS

pytestmark = [pytest.mark.browser, pytest.mark.slow, pytest.mark.sim]


def test_start_a_comparison_from_a_batch_row_and_see_its_table(label_page, assert_accessible):
    from storage import comparisons as cmp
    from storage import db
    from trainer.labelling.oracle import label_oracle
    from trainer.labelling.teachers import TeacherConfig
    from trainer.service.worker import run_worker

    batch = label_oracle(label_page["dataset_id"], 20, TeacherConfig("expert"), seed=0).batch_id
    base = label_page["base"]
    page = label_page["open"]((1366, 900), "/dashboard?token=adm")
    page.click("text=Compare methods on your labels")
    page.wait_for_function("document.body.dataset.ready === '1'", timeout=30_000)
    assert page.url == f"{base}/compare"  # the token stayed in this browser, out of the link
    assert_accessible(page)
    page.fill("#algos", "paws,bc")
    page.fill("#seeds", "2")
    page.fill("#options", json.dumps(TINY))
    page.fill("#algo-options", json.dumps({"paws": TINY_PAWS}))
    page.click(f"#batches button[data-batch='{batch}']")
    page.wait_for_url("**/compare?id=*", timeout=30_000)
    cid = int(page.url.rsplit("=", 1)[1])
    page.wait_for_function("document.body.dataset.status === 'queued'", timeout=30_000)
    assert "0 done, 0 running, 4 queued, 0 failed (of 4)" in page.inner_text("#progress-text")
    assert run_worker(kinds=["train"], once=True, poll_s=0.1) == 4
    page.wait_for_function("document.body.dataset.status === 'done'", timeout=30_000)
    page.wait_for_function("document.body.dataset.curves === '4'", timeout=30_000)
    with db.session() as s:
        d = cmp.describe(s, cmp.get_comparison(s, cid))
    rows = page.locator("#table tbody tr")
    assert rows.count() == 2
    for i, t in enumerate(d["table"]):
        cells = rows.nth(i).locator("td").all_inner_texts()
        assert cells[:2] == [t["algo"], "2"]
        assert cells[2] == f"{100 * t['success_mean']:.1f} ± {100 * t['success_2se']:.1f}"
        assert cells[3] == f"{t['return_mean']:.1f} ± {t['return_2se']:.1f}"
    lead = page.locator("#leads tbody tr").nth(0).locator("td").all_inner_texts()
    assert lead[0] == "bc" and lead[1] == "2" and lead[4].endswith("of 2")
    assert page.evaluate("document.body.dataset.bars") == "2"
    assert page.evaluate("document.getElementById('chart-bars').data[0].error_y.array.length") == 2
    assert "4 done, 0 running, 0 queued, 0 failed (of 4)" in page.inner_text("#progress-text")
    assert page.is_hidden("#cancel")
    # the worker films each run's policy; the page plays two runs' episodes side by side
    assert run_worker(kinds=["video"], once=True, poll_s=0.1) == 4
    page.wait_for_function("document.body.dataset.videos === '4'", timeout=30_000)
    a, b = page.input_value("#video-a"), page.input_value("#video-b")
    algos = {r["id"]: r["algo"] for r in d["run_list"]}
    assert (algos[int(a)], algos[int(b)]) == ("paws", "bc")
    page.wait_for_function("[...document.querySelectorAll('.videos video')]"
                           ".every(v => v.readyState >= 2 && v.videoWidth === 128)", timeout=30_000)
    page.evaluate("document.querySelector('#videos-a video').play()")
    page.wait_for_function("document.querySelector('#videos-a video').currentTime > 0", timeout=15_000)
    caption = page.inner_text("#videos-a figcaption")
    assert caption.startswith("episode 0: ") and "return" in caption
    assert_accessible(page)
    assert label_page["errors"] == []
