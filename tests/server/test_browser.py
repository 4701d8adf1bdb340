"""A real browser (Debian's Chromium, headless, driven by Playwright) on pages served by a real
uvicorn server: it labels pairs on the label page and the store then holds exactly those labels;
the dashboard shows runs from the store and updates live."""

from __future__ import annotations

import pytest

ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]

pytestmark = [pytest.mark.browser, pytest.mark.slow]


@pytest.fixture
def live_server(rendered, serve_app, access_log):
    """The real app under uvicorn; `log` is its access log."""
    from storage import db
    from storage.labels import create_annotator

    base = serve_app(admin_token="adm")
    with db.session() as s:
        who, token = create_annotator(s, "browser")
        labeller_id = who.id
    return {"base": base, "token": token, "labeller_id": labeller_id, "log": access_log, **rendered}


def _wait_pair(page, previous: str | None = None) -> str:
    """Wait until a pair (other than `previous`) is on screen with both clips playable."""
    page.wait_for_function(
        "prev => document.body.dataset.ready === '1' && document.body.dataset.comparison !== prev",
        arg=previous or "", timeout=30_000)
    return page.evaluate("document.body.dataset.comparison")


def test_label_pairs_with_keyboard_and_buttons(live_server, tmp_path, chromium):
    from playwright.sync_api import sync_playwright

    from storage import db
    from storage.labels import label_rows

    url = f"{live_server['base']}/label?batch={live_server['batch_id']}&token={live_server['token']}"
    expected: dict[int, str] = {}
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, headless=True, args=ARGS)
        page = browser.new_page(viewport={"width": 1366, "height": 768})
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(url)
        cur = _wait_pair(page)
        # both clips really decode and play in the browser, fetched with the session cookie
        assert page.evaluate("[...document.querySelectorAll('.slot video')]"
                             ".every(v => v.readyState >= 2 && v.videoWidth === 64 && !v.src.includes('token'))")
        assert "token" not in page.url and f"batch={live_server['batch_id']}" in page.url
        cookie = next(c for c in page.context.cookies() if c["name"] == "paws_annotator")
        assert cookie["httpOnly"] and cookie["sameSite"] == "Strict"
        assert page.evaluate("document.cookie") == ""  # out of scripts' reach
        steps = [("key", "ArrowLeft", "left"), ("key", "ArrowRight", "right"),
                 ("button", "#btn-equal", "equal"), ("button", "#btn-right", "right"),
                 ("key", "ArrowDown", "skip")]
        for how, what, choice in steps:
            expected[int(cur)] = choice
            if how == "key":
                page.keyboard.press(what)
            else:
                page.click(what)
            cur = _wait_pair(page, cur)
        # undo the last answer (skip): that pair comes back, and is answered again by button
        page.keyboard.press("u")
        back = _wait_pair(page, cur)
        assert int(back) in expected and expected[int(back)] == "skip"
        page.click("#btn-left")
        expected[int(back)] = "left"
        # the sixth and last pair, then the batch is finished
        last = _wait_pair(page, back)
        page.keyboard.press("ArrowUp")
        expected[int(last)] = "equal"
        page.wait_for_function("document.body.dataset.state === 'finished' && "
                               "document.body.dataset.unsent === '0'", timeout=30_000)
        assert "finished" in page.inner_text("#message")
        page.screenshot(path=str(tmp_path / "finished.png"))
        browser.close()
    assert not errors, errors
    with db.session() as s:
        rows = label_rows(s, dataset_id=live_server["dataset_id"], batch_id=live_server["batch_id"])
    got = {r.comparison_id: r.choice for r in rows if r.labeller == "browser"}
    assert got == expected
    assert all(r.shown_at is not None and r.response_ms > 0 for r in rows)
    logged = "\n".join(live_server["log"].lines)
    assert "/api/clips/" in logged and live_server["token"] not in logged


# --- the dashboard -----------------------------------------------------------------------------

def _trace_points(page, div: str) -> list[int]:
    return page.evaluate(f"(document.getElementById('{div}').data || []).map(t => t.x.length)")


def test_dashboard_overlays_runs_and_updates_live(live_server, chromium):
    from playwright.sync_api import sync_playwright

    from storage import db
    from storage import runs as runstore

    with db.session() as s:
        ids = []
        for algo, seed in (("paws", 0), ("bc", 0)):
            r = runstore.create_run(s, task="door-open-v3", algo=algo, seed=seed,
                                    dataset_id=live_server["dataset_id"], config={"algo": algo},
                                    total_steps=300)
            runstore.mark_running(s, r.id)
            for step, sr in ((100, 0.2), (200, 0.4)):
                runstore.add_metrics(s, r.id, step, {"eval/success_rate": sr,
                                                     "eval/return": 1000 * sr})
            ids.append(r.id)
    url = f"{live_server['base']}/dashboard?token=adm&runs={ids[0]},{ids[1]}"
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, headless=True, args=ARGS)
        page = browser.new_page(viewport={"width": 1366, "height": 900})
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(url)
        page.wait_for_function("document.body.dataset.ready === '1'", timeout=30_000)
        assert "token" not in page.url and "runs=" in page.url
        rows = page.locator("#runs tbody tr")
        assert rows.count() == 2
        assert "running" in rows.nth(0).inner_text()
        # two runs overlaid on both charts, two evaluation points each
        assert _trace_points(page, "chart-success") == [2, 2]
        assert _trace_points(page, "chart-return") == [2, 2]
        # a new evaluation point while the page is open appears without a reload
        with db.session() as s:
            runstore.add_metrics(s, ids[0], 300, {"eval/success_rate": 0.6, "eval/return": 600.0})
            runstore.finish_run(s, ids[0], "succeeded")
        page.wait_for_function(
            "(document.getElementById('chart-success').data || []).some(t => t.x.length === 3)",
            timeout=15_000)
        page.wait_for_function("document.querySelector('#runs tbody').innerText.includes('succeeded')",
                               timeout=15_000)
        assert sorted(_trace_points(page, "chart-success")) == [2, 3]
        assert "60 %" in page.locator("#runs tbody").inner_text()  # the last success value
        browser.close()
    assert errors == []
