"""The label page in a real browser (Debian's Chromium, headless, driven by Playwright) against the
real app under uvicorn: keys after using the speed menu, reloads with unsent answers, held keys,
progress, the phone layout, offline behaviour, the finished state and accessibility."""

from __future__ import annotations

import pytest

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def wait_pair(page, previous: str | None = None) -> str:
    """Wait until a pair (other than `previous`) is on screen and can be answered."""
    page.wait_for_function(
        "prev => document.body.dataset.ready === '1' && document.body.dataset.comparison !== prev",
        arg=previous or "", timeout=30_000)
    return page.evaluate("document.body.dataset.comparison")


def wait_saved(page) -> None:
    page.wait_for_function("document.body.dataset.unsent === '0'", timeout=30_000)


def answer_all(page, key: str, pairs: int = 6) -> None:
    """Answer every pair of the batch with `key`, until the page says it is finished."""
    cur = wait_pair(page)
    for i in range(pairs):
        page.keyboard.press(key)
        if i < pairs - 1:
            cur = wait_pair(page, cur)
    page.wait_for_function("document.body.dataset.state === 'finished'", timeout=30_000)


def stored(batch_id: int, dataset_id: int, who: str = "page") -> dict[int, list[str]]:
    """comparison id -> the choices `who` has in the store for it."""
    from storage import db
    from storage.labels import label_rows

    with db.session() as s:
        rows = label_rows(s, dataset_id=dataset_id, batch_id=batch_id)
    out: dict[int, list[str]] = {}
    for r in rows:
        if r.labeller == who:
            out.setdefault(r.comparison_id, []).append(r.choice)
    return out


def test_keys_answer_after_the_speed_menu_was_used(label_page):
    page = label_page["open"]()
    cur = wait_pair(page)
    page.focus("#speed")  # what choosing with the mouse leaves behind
    page.select_option("#speed", "0.5")
    page.keyboard.press("ArrowRight")
    nxt = wait_pair(page, cur)
    assert page.eval_on_selector("#speed", "s => s.value") == "0.5"
    page.keyboard.press(" ")
    page.wait_for_function("document.querySelector('#left-slot video').paused")
    was_open = page.eval_on_selector("#help", "h => h.open")
    page.keyboard.press("?")
    assert page.eval_on_selector("#help", "h => h.open") is not was_open
    page.keyboard.press("u")
    back = wait_pair(page, nxt)
    assert back == cur
    wait_saved(page)
    assert stored(label_page["batch_id"], label_page["dataset_id"]) == {}
    assert label_page["errors"] == []


def test_reload_never_shows_a_pair_whose_answer_waits_in_the_outbox(label_page):
    unsent = label_page["cut"]("**/api/label", "POST")  # answers are not sent while on
    page = label_page["open"](before=unsent.route)
    cur = wait_pair(page)
    unsent.on = True
    page.keyboard.press("ArrowLeft")
    wait_pair(page, cur)
    page.wait_for_function("document.body.dataset.unsent === '1'")
    page.reload()
    after = wait_pair(page)
    assert after != cur
    # the header counts the answer waiting in this browser (it does not stay "loading…")
    page.wait_for_function("document.getElementById('progress-text').textContent.startsWith('your answers: 1 of 6')")
    assert stored(label_page["batch_id"], label_page["dataset_id"]) == {}  # it never reached the server
    unsent.on = False
    wait_saved(page)
    assert stored(label_page["batch_id"], label_page["dataset_id"]) == {int(cur): ["left"]}
    assert label_page["errors"] == []


def test_a_held_key_answers_one_pair(label_page):
    page = label_page["open"]()
    cur = wait_pair(page)
    page.keyboard.down("ArrowLeft")
    nxt = wait_pair(page, cur)
    page.keyboard.down("ArrowLeft")  # the key's auto-repeat while it is still held
    page.keyboard.down("ArrowLeft")
    page.wait_for_timeout(300)
    page.keyboard.up("ArrowLeft")
    wait_saved(page)
    assert page.evaluate("document.body.dataset.comparison") == nxt
    assert stored(label_page["batch_id"], label_page["dataset_id"]) == {int(cur): ["left"]}


def test_progress_counts_your_answers_and_the_batchs_share(label_page):
    from sqlalchemy import text

    from storage import db

    with db.session() as s:  # three labels wanted per pair
        s.execute(text("UPDATE batch SET labels_per_pair = 3 WHERE id = :b"), {"b": label_page["batch_id"]})
        s.commit()
    page = label_page["open"]()
    cur = wait_pair(page)
    for _ in range(2):
        page.keyboard.press("ArrowLeft")
        cur = wait_pair(page, cur)
    wait_saved(page)
    page.wait_for_function("document.getElementById('progress-text').textContent.includes('your answers: 2 of 6')")
    assert page.eval_on_selector("#progress-bar", "b => [b.value, b.max]") == [2, 6]
    assert "batch: 0 of 6 pairs complete" in page.inner_text("#progress-text")


def _box(page, sel: str) -> dict:
    return page.eval_on_selector(sel, "e => { const r = e.getBoundingClientRect(); "
                                      "return {x: r.x, y: r.y, w: r.width, h: r.height, bottom: r.bottom}; }")


def test_phone_layout_keeps_clips_side_by_side_and_buttons_on_screen(label_page):
    page = label_page["open"]((390, 844))
    wait_pair(page)
    assert page.eval_on_selector("#help", "h => h.open")  # first visit: the help is open
    open_left = _box(page, "#left-slot")
    page.keyboard.press("?")
    page.wait_for_function("!document.getElementById('help').open")
    left, right = _box(page, "#left-slot"), _box(page, "#right-slot")
    assert left["y"] == right["y"] and left["x"] < right["x"]  # side by side
    assert left["w"] >= 160 and open_left["w"] == left["w"]  # the open help does not shrink them
    for b in ("#btn-left", "#btn-right", "#btn-equal", "#btn-skip"):
        assert _box(page, b)["bottom"] <= 844, b
    assert page.evaluate("document.scrollingElement.scrollWidth") <= 390
    assert _box(page, "#progress-bar")["w"] >= 100


def test_offline_one_backing_off_retry_and_an_honest_message(label_page):
    cut = label_page["cut"]("**/api/label**")  # the label API's requests fail while on
    page = label_page["open"](before=cut.route)
    cur = wait_pair(page)
    page.wait_for_function("document.body.dataset.queued === '2'")  # two pairs preloaded
    nexts: list[float] = []
    page.on("request", lambda r: nexts.append(1) if "/api/label/next" in r.url else None)
    cut.on = True
    for _ in range(3):
        page.keyboard.press("ArrowLeft")
        if _ < 2:
            cur = wait_pair(page, cur)
    page.wait_for_function("document.body.dataset.ready === '0'")
    page.wait_for_timeout(12_000)
    assert len(nexts) <= 5, len(nexts)
    offline = page.inner_text("#offline")
    assert "Keep going" not in offline and "3 answers" in offline and "kept in this browser" in offline
    assert not page.is_visible("#left-slot") and not page.is_visible("#btn-play")
    assert stored(label_page["batch_id"], label_page["dataset_id"]) == {}  # none reached the server
    cut.on = False
    # back online, the browser says so: the answers go at once, however long the backoff has grown
    # (waiting on the page's state, not on how quickly a busy machine runs its timers)
    page.evaluate("window.dispatchEvent(new Event('online'))")
    wait_saved(page)
    assert len(stored(label_page["batch_id"], label_page["dataset_id"])) == 3


def test_finished_state_hides_the_player(label_page):
    page = label_page["open"]()
    answer_all(page, "ArrowUp")
    wait_saved(page)
    for sel in ("#left-slot", "#right-slot", "#btn-play", "#btn-restart", "#speed", "#pair-info", "#btn-left"):
        assert not page.is_visible(sel), sel
    assert "finished" in page.inner_text("#message")


def test_accessibility_label_page_and_dashboard(label_page, assert_accessible):
    import httpx

    page = label_page["open"]()
    wait_pair(page)
    for sel in ("#message", "#offline", "#sync"):
        assert page.get_attribute(sel, "aria-live") in ("polite", "assertive"), sel
    assert page.eval_on_selector_all(".slot video", "vs => vs.map(v => v.getAttribute('aria-label'))") == [
        "left clip", "right clip"]
    assert_accessible(page)
    # the speed is remembered
    page.select_option("#speed", "0.5")
    page.reload()
    wait_pair(page)
    assert page.eval_on_selector("#speed", "s => s.value") == "0.5"
    page.wait_for_function("document.querySelector('#left-slot video').playbackRate === 0.5")
    # the finished state (the done banner's colours)
    answer_all(page, "ArrowLeft")
    assert_accessible(page)
    dash = label_page["open"]((390, 844), "/dashboard?token=adm")
    dash.wait_for_function("document.body.dataset.ready === '1'", timeout=30_000)
    assert dash.evaluate("document.scrollingElement.scrollWidth") <= 390
    # no runs and no gold answered: the charts say so, no empty gold plot
    assert dash.evaluate("document.getElementById('chart-success').layout.annotations[0].text") == "no training runs yet"
    assert not dash.is_visible("#chart-quality")
    assert_accessible(dash)
    assert httpx.get(f"{label_page['base']}/favicon.ico").status_code == 200
    assert label_page["errors"] == []


def test_dashboard_shows_labeller_quality_and_runs(label_page, assert_accessible):
    from sqlalchemy import text

    from storage import db
    from storage import labels as store
    from storage import runs as runstore

    with db.session() as s:
        # a finished run with points, then a newer one cancelled before its first evaluation
        done = runstore.create_run(s, task="door-open-v3", algo="paws", seed=0, dataset_id=label_page["dataset_id"],
                                   config={"algo": "paws"}, total_steps=200)
        runstore.mark_running(s, done.id)
        for step, sr in ((100, 0.2), (200, 0.4)):
            runstore.add_metrics(s, done.id, step, {"eval/success_rate": sr, "eval/return": 1000 * sr})
        runstore.finish_run(s, done.id, "succeeded")
        cancelled = runstore.create_run(s, task="door-open-v3", algo="bc", seed=0, dataset_id=label_page["dataset_id"],
                                        config={"algo": "bc"}, total_steps=200)
        runstore.finish_run(s, cancelled.id, "cancelled")
        comps = store.comparisons(s, label_page["batch_id"])
        s.execute(text("UPDATE comparison SET gold = 'right' WHERE batch_id = :b"), {"b": label_page["batch_id"]})
        s.commit()
        for name, choice in (("careful", "right"), ("careless", "left")):
            who, _ = store.create_annotator(s, name)
            store.write_labels(s, labeller_id=who.id, labels=[
                store.LabelIn(comparison_id=c.id, choice=choice, response_ms=2000.0) for c in comps])
    dash = label_page["open"]((1366, 900), "/dashboard?token=adm")
    dash.wait_for_function("document.body.dataset.quality === '2'", timeout=30_000)
    rows = dash.inner_text("#quality tbody")
    assert "careful\t100 % (61 %–100 %), 6/6\t6\thuman" in rows and "careless\t0 % (0 %–39 %), 0/6\t6\thuman" in rows
    phone = label_page["open"]((390, 844), "/dashboard?token=adm")  # gold accuracy without scrolling sideways
    phone.wait_for_function("document.body.dataset.quality === '2'", timeout=30_000)
    cell = phone.eval_on_selector("#quality tbody td:nth-child(3)", "e => e.getBoundingClientRect().right")
    assert cell <= 390, cell
    phone.close()
    assert dash.evaluate("document.getElementById('chart-quality').data[0].y") == [1, 0]
    boxes = dash.eval_on_selector_all("#runs tbody input", "bs => bs.map(b => [b.getAttribute('aria-label'), b.checked])")
    assert boxes == [[f"show run {cancelled.id} (bc, seed 0) in the charts", False],
                     [f"show run {done.id} (paws, seed 0) in the charts", True]]  # the newest run with points
    assert dash.evaluate("document.getElementById('chart-success').data.map(t => t.x.length)") == [2]
    assert_accessible(dash)


def test_dashboard_asks_before_cancelling_and_says_how_to_give_the_token(label_page):
    from storage import db
    from storage import runs as runstore

    with db.session() as s:
        run = runstore.create_run(s, task="door-open-v3", algo="bc", seed=1, dataset_id=label_page["dataset_id"],
                                  config={"algo": "bc"}, total_steps=200)
    dash = label_page["open"]((1366, 900), "/dashboard?token=adm")
    dash.wait_for_function("document.body.dataset.ready === '1'", timeout=30_000)
    answers = iter([False, True])  # no, then yes
    asked: list[str] = []
    dash.on("dialog", lambda d: (asked.append(d.message), d.accept() if next(answers) else d.dismiss()))
    dash.click("#runs tbody button")
    dash.wait_for_timeout(500)
    assert "queued" in dash.inner_text("#runs tbody")
    dash.click("#runs tbody button")
    dash.wait_for_function("document.querySelector('#runs tbody').innerText.includes('cancelled')", timeout=15_000)
    assert asked == [f"Cancel run {run.id} (bc, seed 1)? A cancelled run cannot be resumed."] * 2
    dash.close()  # (its polls would count below)
    # a browser that never had the admin token: one refused poll, then a hint and no more polls
    bare = label_page["open"]((1366, 900), "/dashboard")
    bare.wait_for_function("document.getElementById('error').textContent.includes('?token=')", timeout=30_000)
    before = sum("GET /api/runs HTTP" in x for x in label_page["log"].lines)
    bare.wait_for_timeout(7_000)  # more than two poll periods
    assert sum("GET /api/runs HTTP" in x for x in label_page["log"].lines) == before
    assert label_page["errors"] == []
