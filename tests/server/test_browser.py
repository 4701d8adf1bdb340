"""A real browser (Debian's Chromium, headless, driven by Playwright) labels pairs on the label
page served by a real uvicorn server; the store then holds exactly those labels."""

from __future__ import annotations

import os
import socket
import threading
import time
from pathlib import Path

import pytest

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]

pytestmark = pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="needs Debian's chromium")


@pytest.fixture
def live_server(rendered):
    import uvicorn

    from server.app import create_app
    from server.settings import Settings
    from storage import db
    from storage.labels import create_annotator

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    app = create_app(Settings(admin_token="adm", data_dir=rendered["dir"]))
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    while not server.started:
        time.sleep(0.05)
    with db.session() as s:
        who, token = create_annotator(s, "browser")
        labeller_id = who.id
    yield {"base": f"http://127.0.0.1:{port}", "token": token, "labeller_id": labeller_id, **rendered}
    server.should_exit = True
    thread.join(timeout=10)


def _wait_pair(page, previous: str | None = None) -> str:
    """Wait until a pair (other than `previous`) is on screen with both clips playable."""
    page.wait_for_function(
        "prev => document.body.dataset.ready === '1' && document.body.dataset.comparison !== prev",
        arg=previous or "", timeout=30_000)
    return page.evaluate("document.body.dataset.comparison")


def test_label_pairs_with_keyboard_and_buttons(live_server, tmp_path):
    from playwright.sync_api import sync_playwright

    from storage import db
    from storage.labels import label_rows

    url = f"{live_server['base']}/label?batch={live_server['batch_id']}&token={live_server['token']}"
    expected: dict[int, str] = {}
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        page = browser.new_page(viewport={"width": 1366, "height": 768})
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(url)
        cur = _wait_pair(page)
        # both clips really decode and play in the browser
        assert page.evaluate("[...document.querySelectorAll('.slot video')]"
                             ".every(v => v.readyState >= 2 && v.videoWidth === 64)")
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
