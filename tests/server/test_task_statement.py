"""A batch's task statement: the task's own by default, the batch's `instructions` when given on
creation (API and CLI), refused when blank, too long or holding control characters, and shown on
the label page above the clips and in the help."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from storage.datasets import TASK_STATEMENTS


def test_api_batches_carry_their_task_statement(client, admin_h, rendered):
    base = {"dataset_id": rendered["dataset_id"], "n_pairs": 2, "size": 64}
    r = client.post("/api/batches", json=base, headers=admin_h)
    assert r.status_code == 201, r.text
    assert r.json()["instructions"] is None
    assert r.json()["task_statement"] == TASK_STATEMENTS["door-open-v3"]
    text = "  Open the door: pull it until it swings wide.  "
    r = client.post("/api/batches", json={**base, "seed": 1, "instructions": text}, headers=admin_h)
    assert r.status_code == 201, r.text
    got = client.get(f"/api/batches/{r.json()['id']}", headers=admin_h).json()
    assert got["instructions"] == got["task_statement"] == text.strip()
    n_before = len(client.get("/api/batches", headers=admin_h).json())
    for bad, why in (("   ", "must not be empty"), ("x" * 501, "500"), ("a\x07b", "control characters")):
        r = client.post("/api/batches", json={**base, "seed": 2, "instructions": bad}, headers=admin_h)
        assert r.status_code == 422 and why in r.text, r.text
    assert len(client.get("/api/batches", headers=admin_h).json()) == n_before  # nothing created


@pytest.mark.slow
@pytest.mark.sim  # `paws label batch` makes the batch with the trainer (MuJoCo checks the camera)
def test_cli_batch_instructions(rendered):
    env = dict(os.environ, PAWS_DATA_DIR=str(rendered["dir"]))
    cmd = [sys.executable, "-m", "cli", "label", "batch", "--dataset", str(rendered["dataset_id"]),
           "--pairs", "2", "--size", "64", "--seed", "5"]
    p = subprocess.run([*cmd, "--instructions", "Close the gap: the door should end wide open."],
                       capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 0, p.stderr
    from storage import db
    from storage.labels import get_batch, task_statement

    with db.session() as s:
        batch = get_batch(s, int(p.stdout.strip().splitlines()[-1]))
        assert task_statement(s, batch) == "Close the gap: the door should end wide open."
    p = subprocess.run([*cmd, "--seed", "6", "--instructions", " "], capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 2 and p.stderr.startswith("error: instructions must not be empty"), p.stderr


@pytest.mark.browser
@pytest.mark.slow
def test_the_label_page_shows_the_statement(label_page):
    from storage import db
    from storage.labels import get_batch

    with db.session() as s:
        batch = get_batch(s, label_page["batch_id"])
        batch.instructions = "Open the door: pull it until it swings wide."
        s.add(batch)
        s.commit()
    page = label_page["open"]()
    page.wait_for_function("document.body.dataset.ready === '1'", timeout=30_000)
    task, slot = (page.eval_on_selector(sel, "e => e.getBoundingClientRect().top") for sel in ("#task", "#left-slot"))
    assert page.inner_text("#task") == "Task: Open the door: pull it until it swings wide."
    assert task < slot
    assert "Open the door: pull it until it swings wide." in page.inner_text("#help")
    assert "for example, opening the door" not in page.inner_text("#help")
