"""The label page holds still and says what is true, in real Chromium against the real app: the
answer row and Undo keep their place and stay on screen at 1366 x 768 and 1280 x 720 while the
minimum-viewing lock lifts, the help opens and closes and banners come and go; a double press
answers one pair; a phone's first visit; coming back to a bare /label; keyboard focus; the states
after a bad token, an unknown batch and an undo while offline."""

from __future__ import annotations

import re

import httpx
import pytest
from sqlalchemy import text

from storage import db
from tests.server.test_label_page import _box, stored, wait_pair, wait_saved

pytestmark = [pytest.mark.browser, pytest.mark.slow]

ROW = ("#btn-left", "#btn-equal", "#btn-skip", "#btn-right", "#btn-undo")


def _row(page) -> dict[str, dict]:
    return {sel: _box(page, sel) for sel in ROW}


def _on_screen(row: dict[str, dict], width: int, height: int) -> None:
    for sel, b in row.items():
        assert b["y"] >= 0 and b["bottom"] <= height and b["x"] >= 0 and b["x"] + b["w"] <= width, (sel, b)


def _min_viewing(batch_id: int) -> None:
    with db.session() as s:
        s.execute(text("UPDATE batch SET min_viewing = 1 WHERE id = :b"), {"b": batch_id})
        s.commit()


@pytest.mark.parametrize("size", [(1366, 768), (1280, 720)])
def test_the_answer_row_holds_still_on_screen_in_every_state(label_page, size):
    _min_viewing(label_page["batch_id"])
    offline = label_page["cut"]("**/api/label**")  # the label API's requests fail while on
    page = label_page["open"](size, before=offline.route)
    cur = wait_pair(page)
    assert page.eval_on_selector("#help", "h => h.open")  # a first visit: the help is open
    row, slot = _row(page), _box(page, "#left-slot")
    _on_screen(row, *size)
    assert page.is_visible("#viewing") and slot["w"] >= 150
    page.keyboard.press("ArrowLeft")  # locked: the line that says why stands out
    assert page.eval_on_selector("#viewing", "v => v.classList.contains('nudge')")
    page.select_option("#speed", "2")
    page.wait_for_function("document.body.dataset.viewed === '1'", timeout=15_000)
    assert not page.is_visible("#viewing")
    assert _row(page) == row and _box(page, "#left-slot") == slot  # the lock lifting moves nothing
    page.keyboard.press("?")
    page.wait_for_function("!document.getElementById('help').open")
    assert _row(page) == row
    page.keyboard.press("?")
    page.wait_for_function("document.getElementById('help').open")
    page.keyboard.press("u")
    page.wait_for_function("document.getElementById('message').textContent === 'Nothing to undo.'")
    assert page.is_visible("#message") and _row(page) == row
    offline.on = True  # offline from here
    page.keyboard.press("ArrowLeft")
    nxt = wait_pair(page, cur)
    page.wait_for_function("!document.getElementById('offline').hidden", timeout=90_000)  # a loaded machine's retries
    assert page.is_visible("#offline") and page.eval_on_selector("#help", "h => h.open")
    assert _row(page) == row
    assert page.inner_text("#sync") == "1 answer kept in this browser until the server is back"
    assert "Your 1 answer is kept" in page.inner_text("#offline")  # the same count as the footer
    assert stored(label_page["batch_id"], label_page["dataset_id"]) == {}  # it never reached the server
    offline.on = False
    wait_saved(page)
    assert stored(label_page["batch_id"], label_page["dataset_id"]) == {int(cur): ["left"]}
    assert page.evaluate("document.body.dataset.comparison") == nxt
    assert label_page["errors"] == []


def test_a_double_press_answers_one_pair(label_page):
    page = label_page["open"]()
    cur = wait_pair(page)
    page.dblclick("#btn-left")
    nxt = wait_pair(page, cur)
    page.keyboard.press("ArrowRight")
    page.keyboard.press("ArrowRight", delay=0)  # two quick presses: the second lands on the next pair
    third = wait_pair(page, nxt)
    page.wait_for_timeout(400)
    wait_saved(page)
    assert stored(label_page["batch_id"], label_page["dataset_id"]) == {int(cur): ["left"], int(nxt): ["right"]}
    assert page.evaluate("document.body.dataset.comparison") == third
    assert label_page["log"].lines == [x for x in label_page["log"].lines if '"POST /api/label HTTP/1.1" 422' not in x]


def test_a_phone_first_visit_shows_the_answers_without_key_hints(label_page):
    page = label_page["open"]((390, 844))
    cdp = page.context.new_cdp_session(page)  # a touch screen: no hover, a coarse pointer
    cdp.send("Emulation.setTouchEmulationEnabled", {"enabled": True, "maxTouchPoints": 1})
    wait_pair(page)
    assert page.evaluate("matchMedia('(hover: none) and (pointer: coarse)').matches")
    assert page.eval_on_selector("#help", "h => h.open")  # first visit
    row = _row(page)
    _on_screen(row, 390, 844)
    left, right, equal, skip = (row[s] for s in ("#btn-left", "#btn-right", "#btn-equal", "#btn-skip"))
    assert left["y"] == right["y"] and left["x"] < right["x"]  # Left and Right side by side, on top
    assert equal["y"] == skip["y"] > left["y"] and equal["x"] < skip["x"]
    assert _box(page, "#left-slot")["w"] >= 150
    assert not page.is_visible("#btn-left kbd") and "press" not in page.inner_text("#help summary")
    assert page.evaluate("document.scrollingElement.scrollWidth") <= 390


def test_a_bare_link_opens_the_batch_you_were_on(label_page):
    first = label_page["batch_id"]
    r = httpx.post(f"{label_page['base']}/api/batches", headers={"Authorization": "Bearer adm"},
                   json={"dataset_id": label_page["dataset_id"], "n_pairs": 2, "size": 64})
    assert r.status_code == 201, r.text
    assert r.json()["id"] > first  # the newest batch is another one
    page = label_page["open"]()
    cur = wait_pair(page)
    page.goto(f"{label_page['base']}/label")  # the token stays in this browser
    assert wait_pair(page) == cur and page.inner_text("#batch-info") == f"batch {first}"
    page.goto(f"{label_page['base']}/label?batch={r.json()['id']}")  # no worker renders its clips
    page.wait_for_function("document.body.dataset.state === 'rendering'", timeout=30_000)
    assert re.fullmatch(r"Clips are still being rendered \(\d+ of [1-4] rendered\); pairs appear here as soon "
                        r"as they are ready…", page.inner_text("#message")), page.inner_text("#message")


def test_keyboard_focus_stays_on_the_answer_row(label_page):
    page = label_page["open"]()
    cur = wait_pair(page)
    page.focus("#btn-left")
    page.keyboard.press("Enter")
    nxt = wait_pair(page, cur)
    page.wait_for_function("document.activeElement.id === 'btn-left'")
    page.keyboard.press("Tab")
    assert page.evaluate("document.activeElement.id") == "btn-equal"
    assert page.eval_on_selector("#btn-equal", "e => getComputedStyle(e).outlineWidth") == "3px"
    page.keyboard.press("Enter")
    wait_pair(page, nxt)
    page.wait_for_function("document.activeElement.id === 'btn-equal'")
    wait_saved(page)
    assert stored(label_page["batch_id"], label_page["dataset_id"]) == {int(cur): ["left"], int(nxt): ["equal"]}


def _stopped(page) -> str:
    page.wait_for_function("document.body.dataset.state === 'stopped'", timeout=30_000)
    assert "loading" not in page.inner_text("header")
    for sel in ("#btn-undo", "#sync", "#stage", "#btn-left"):
        assert not page.is_visible(sel), sel
    return page.inner_text("#message")


def test_error_states_say_what_is_true(label_page):
    base, batch = label_page["base"], label_page["batch_id"]
    bad = label_page["open"]((1366, 768), f"/label?batch={batch}&token=not-a-token")
    assert "not accepted" in _stopped(bad)
    unknown = label_page["open"]((1366, 768), f"/label?batch=999&token={label_page['token']}")
    assert "no batch 999" in _stopped(unknown)
    offline = label_page["cut"](f"{base}/api/**")  # every API request fails while on
    page = label_page["open"](before=offline.route)
    wait_pair(page)
    offline.on = True
    page.keyboard.press("u")
    page.wait_for_function("!document.getElementById('offline').hidden", timeout=90_000)  # a loaded machine's retries
    assert "Undo needs the server" in page.inner_text("#message")
    assert not [x for x in label_page["log"].lines if "/api/label/undo" in x]  # the undo never reached the server
    assert "Failed to fetch" not in page.inner_text("body")
