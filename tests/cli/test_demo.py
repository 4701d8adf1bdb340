"""`paws demo`: its human batch (made once, made anew once every pair is labelled), the render
progress it prints, and a whole demo in a subprocess stopped by Ctrl-C with one line."""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from sqlalchemy import text

from cli.serve import demo_batch, render_progress
from storage import db
from storage import labels as store


def _label_all(batch_id: int, name: str) -> None:
    with db.session() as s:
        who, _ = store.create_annotator(s, name)
        store.write_labels(s, labeller_id=who.id, labels=[
            store.LabelIn(comparison_id=c.id, choice="left", response_ms=2000.0) for c in store.comparisons(s, batch_id)])


def test_the_demo_batch_is_made_once_and_made_anew_once_finished(dataset):
    first, said = demo_batch(dataset, 3)
    assert said == [f"made batch {first} (demo-human) of 3 pairs for you to label"]
    again, said = demo_batch(dataset, 3)
    assert again == first and said == [f"batch {first} (demo-human): 0 of 3 pairs labelled"]
    _label_all(first, "ann")
    second, said = demo_batch(dataset, 3)
    assert second != first and said == [f"batch {first} (demo-human) is finished: all 3 pairs are labelled",
                                        f"made a new batch {second} (demo-human-2) of 3 pairs for you to label"]
    with db.session() as s:
        pairs = [{(c.seg_1, c.seg_2) for c in store.comparisons(s, b)} for b in (first, second)]
    assert pairs[0] != pairs[1]  # the next seed
    assert demo_batch(dataset, 3)[0] == second


def test_render_progress_counts_the_batch_clips_until_none_is_pending(dataset):
    batch_id, _ = demo_batch(dataset, 3)
    line, done = render_progress(batch_id)
    assert (line, done) == ("clips rendered: 0/6", False)
    with db.session() as s:
        ids = [r[0] for r in s.execute(text("SELECT id FROM clip ORDER BY id"))]
        s.execute(text("UPDATE clip SET status = 'rendered' WHERE id = :a"), {"a": ids[0]})
        s.execute(text("UPDATE clip SET status = 'failed' WHERE id = :a"), {"a": ids[1]})
        s.commit()
    assert render_progress(batch_id) == ("clips rendered: 1/6, 1 failed (see the worker log)", False)
    with db.session() as s:
        s.execute(text("UPDATE clip SET status = 'rendered' WHERE status = 'pending'"))
        s.commit()
    assert render_progress(batch_id) == ("clips rendered: 5/6, 1 failed (see the worker log): all done", True)


@pytest.mark.slow
def test_the_demo_prints_its_links_and_progress_and_stops_with_one_line(dataset):
    env = dict(os.environ, PAWS_ADMIN_TOKEN="demo-admin-token", PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "cli.main", "demo", "--pairs", "2", "--human-pairs", "2",
                             "--port", "8765"], cwd=Path(__file__).resolve().parents[2], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            # a test run in the background inherits SIGINT ignored; Ctrl-C must reach it
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    lines: list[str] = []
    said: queue.Queue[str] = queue.Queue()
    out = proc.stdout
    assert out is not None

    def read() -> None:
        for x in out:
            said.put(x)

    threading.Thread(target=read, daemon=True).start()
    try:
        deadline = time.time() + 240
        while time.time() < deadline and not any("all done" in x for x in lines):
            try:
                lines.append(said.get(timeout=max(0.1, deadline - time.time())).rstrip("\n"))
            except queue.Empty:
                break
        assert any(x.startswith("clips rendered: ") and x.endswith("/4: all done") for x in lines), lines
        assert any("/dashboard?token=demo-admin-token" in x for x in lines), lines
        assert any("/label?batch=" in x and "&token=" in x for x in lines), lines
        os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C sends: SIGINT to the whole foreground process group
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:  # stop it as Ctrl-C would (its server and worker with it), else kill it
            os.killpg(proc.pid, signal.SIGINT)
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
    time.sleep(0.5)  # the reader thread takes the last lines
    while not said.empty():
        lines.append(said.get().rstrip("\n"))
    assert proc.stderr is not None
    err = proc.stderr.read()
    assert proc.returncode == 0, err
    assert lines[-1] == "stopped: the server and the worker are shut down", lines
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
