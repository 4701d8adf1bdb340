"""The labelling API against a real SQLite file and really rendered clips."""

from __future__ import annotations

import time
import uuid
from concurrent.futures import ThreadPoolExecutor

import pytest

N_PAIRS = 6  # the rendered batch's size (conftest)


def rid() -> str:
    return uuid.uuid4().hex


def test_admin_and_annotator_auth(client, rendered, admin_h, annotator):
    assert client.get("/api/batches").status_code == 401
    assert client.get("/api/batches", headers={"Authorization": "Bearer nope"}).status_code == 401
    assert client.get("/api/batches", headers=admin_h).status_code == 200
    b = rendered["batch_id"]
    assert client.get(f"/api/label/next?batch={b}").status_code == 401
    # the admin token is not an annotator token
    assert client.get(f"/api/label/next?batch={b}", headers=admin_h).status_code == 401
    annotator("ann")
    assert client.post("/api/annotators", json={"name": "ann"}, headers=admin_h).status_code == 409


@pytest.mark.backends
def test_validation_and_unknown_ids(client, rendered, admin_h, annotator):
    h = annotator("v")
    assert client.get("/api/label/next?batch=999", headers=h).status_code == 404
    assert client.get("/api/batches/999", headers=admin_h).status_code == 404
    assert client.get("/api/clips/999", headers=h).status_code == 404
    r = client.post("/api/label", headers=h, json={"comparison_id": 1, "choice": "maybe", "request_id": rid()})
    assert r.status_code == 422 and "choice" in r.text
    r = client.post("/api/label", headers=h, json={"comparison_id": 99999, "choice": "left", "request_id": rid()})
    assert r.status_code == 404
    r = client.post("/api/batches", headers=admin_h, json={"dataset_id": rendered["dataset_id"],
                                                           "n_pairs": 2, "size": 100})
    assert r.status_code == 422 and "multiple of 16" in r.text
    r = client.post("/api/batches", headers=admin_h, json={"dataset_id": rendered["dataset_id"],
                                                           "n_pairs": 10_000})
    assert r.status_code == 422 and "segments" in r.text
    paths = client.get("/openapi.json").json()["paths"]
    for p in ("/api/label/next", "/api/label", "/api/label/undo", "/api/clips/{clip_id}",
              "/api/batches", "/api/batches/{batch_id}/stats", "/api/batches/{batch_id}/export"):
        assert p in paths


BIG = [2**63, 334017508710568546302689280]


@pytest.mark.parametrize("big", BIG)
def test_ids_past_64_bits_are_422(client, rendered, admin_h, annotator, big):
    """Every integer a caller names, in a path, a query or a body, is bounded to 1..2^63-1."""
    h = annotator("big")
    d, b = rendered["dataset_id"], rendered["batch_id"]
    gets = [(f"/api/batches/{big}", admin_h), (f"/api/batches/{big}/stats", admin_h),
            (f"/api/batches/{big}/export", admin_h), (f"/api/jobs/{big}", admin_h),
            (f"/api/clips/{big}", h), (f"/api/label/next?batch={big}", h),
            (f"/api/runs/{big}", admin_h), (f"/api/runs/{big}/metrics", admin_h),
            (f"/api/runs?dataset_id={big}", admin_h), (f"/api/label-counts?dataset_id={big}", admin_h),
            ("/api/runs/1/metrics?after_id=" + str(big), admin_h)]
    posts = [(f"/api/batches/{big}/render", admin_h, None), (f"/api/runs/{big}/cancel", admin_h, None),
             ("/api/batches", admin_h, {"dataset_id": big, "n_pairs": 2}),
             ("/api/batches", admin_h, {"dataset_id": d, "n_pairs": 2, "seed": big}),
             ("/api/label", h, {"comparison_id": big, "choice": "left", "request_id": rid()}),
             ("/api/label/undo", h, {"batch_id": big}),
             ("/api/train", admin_h, {"dataset_id": big}),
             ("/api/train", admin_h, {"dataset_id": d, "seed": big}),
             ("/api/train", admin_h, {"dataset_id": d, "labels": {"batch_id": big}})]
    answers = [(url, client.get(url, headers=hd)) for url, hd in gets]
    answers += [(url, client.post(url, headers=hd, json=body)) for url, hd, body in posts]
    wrong = {url: r.status_code for url, r in answers if r.status_code != 422}
    assert wrong == {}
    assert client.get(f"/api/batches/{b}", headers=admin_h).status_code == 200


@pytest.mark.parametrize("name", ["", " ", "   ", "x" * 5000, "a\x00b", "tab\tname", "line\nbreak"])
def test_annotator_names_are_checked(client, admin_h, name):
    r = client.post("/api/annotators", json={"name": name}, headers=admin_h)
    assert r.status_code == 422, r.text


def test_annotator_names_are_trimmed(client, admin_h):
    r = client.post("/api/annotators", json={"name": "  Zoë O'Neil  "}, headers=admin_h)
    assert r.status_code == 201 and r.json()["name"] == "Zoë O'Neil"
    assert client.post("/api/annotators", json={"name": "Zoë O'Neil "}, headers=admin_h).status_code == 409


@pytest.mark.backends
def test_create_batch_queues_render(client, rendered, admin_h, annotator):
    r = client.post("/api/batches", headers=admin_h, json={"dataset_id": rendered["dataset_id"],
                                                           "n_pairs": 3, "scheme": "uniform"})
    assert r.status_code == 201, r.text
    body = r.json()
    assert body["n_pairs"] == 3 and body["clips"]["pending"] >= 3 and body["ready_pairs"] == 0
    job = client.get(f"/api/jobs/{body['render_job_id']}", headers=admin_h).json()
    assert job["kind"] == "render" and job["status"] == "queued"
    # pairs whose clips are not rendered are never served
    h = annotator("early")
    nxt = client.get(f"/api/label/next?batch={body['id']}", headers=h).json()
    assert nxt["state"] == "rendering" and nxt["comparisons"] == []


@pytest.mark.backends
def test_label_flow_idempotent_and_undo(client, rendered, admin_h, annotator):
    b = rendered["batch_id"]
    h = annotator("flow")
    nxt = client.get(f"/api/label/next?batch={b}&n=2", headers=h).json()
    assert nxt["state"] == "ok" and len(nxt["comparisons"]) == 2
    first = nxt["comparisons"][0]
    # asking again returns the pairs already held (a reload shows the same pair)
    again = client.get(f"/api/label/next?batch={b}&n=2", headers=h).json()
    assert [c["id"] for c in again["comparisons"]] == [c["id"] for c in nxt["comparisons"]]
    body = {"comparison_id": first["id"], "choice": "left", "request_id": rid(),
            "shown_at": "2025-01-01T12:00:00Z", "response_ms": 1234.5}
    r1 = client.post("/api/label", headers=h, json=body)
    r2 = client.post("/api/label", headers=h, json=body)  # a retry
    assert r1.status_code == r2.status_code == 200
    assert r1.json()["created"] is True and r2.json()["created"] is False
    assert r1.json()["id"] == r2.json()["id"] and r2.json()["progress"]["mine"] == 1
    # the same request id for another pair is a conflict
    other = dict(body, comparison_id=nxt["comparisons"][1]["id"])
    assert client.post("/api/label", headers=h, json=other).status_code == 409
    stats = client.get(f"/api/batches/{b}/stats", headers=admin_h).json()
    assert stats["counts"]["left"] == 1 and stats["annotators"][0]["median_response_ms"] == 1234.5
    assert client.get(f"/api/batches/{b}", headers=admin_h).json()["done_pairs"] == stats["done_pairs"] == 1
    # undo brings the pair back to this annotator
    u = client.post("/api/label/undo", headers=h, json={"batch_id": b}).json()
    assert u["undone"]["id"] == first["id"] and u["progress"]["mine"] == 0
    assert client.get(f"/api/batches/{b}", headers=admin_h).json()["done_pairs"] == 0
    assert client.post("/api/label/undo", headers=h, json={"batch_id": b}).json()["undone"] is None
    nxt = client.get(f"/api/label/next?batch={b}&n=1", headers=h).json()
    assert nxt["comparisons"][0]["id"] == first["id"]


@pytest.mark.backends
def test_undone_request_id_stays_consumed(client, rendered, admin_h, annotator):
    """A stale client retrying the request id of an undone label gets a conflict, not the label
    back; the pair can still be answered anew, and every reader sees only the live label."""
    b = rendered["batch_id"]
    h = annotator("stale")
    first = client.get(f"/api/label/next?batch={b}&n=1", headers=h).json()["comparisons"][0]
    body = {"comparison_id": first["id"], "choice": "left", "request_id": rid()}
    assert client.post("/api/label", headers=h, json=body).json()["created"] is True
    assert client.post("/api/label/undo", headers=h, json={"batch_id": b}).json()["undone"]
    r = client.post("/api/label", headers=h, json=body)  # the stale retry
    assert r.status_code == 409 and "undone" in r.text
    stats = client.get(f"/api/batches/{b}/stats", headers=admin_h).json()
    assert stats["counts"]["left"] == 0 and stats["done_pairs"] == 0
    again = {"comparison_id": first["id"], "choice": "right", "request_id": rid()}
    assert client.post("/api/label", headers=h, json=again).json()["created"] is True
    assert client.post("/api/label", headers=h, json=body).status_code == 409
    from storage import db
    from storage.labels import count_labels, label_rows

    with db.session() as s:
        rows = label_rows(s, dataset_id=rendered["dataset_id"], batch_id=b)
        counts = count_labels(s, b)
    assert [(r.comparison_id, r.choice) for r in rows] == [(first["id"], "right")]
    assert counts["right"] == 1 and counts["left"] == 0


@pytest.mark.backends
def test_the_label_routes_wait_for_a_store_another_process_is_writing(client, rendered, annotator):
    """The next pair and an answer run in the event loop on a connection that never waits; while
    another process holds SQLite's write lock they run again in a thread that waits for it, and
    answer once it is free, not with an error."""
    import sqlite3
    import threading

    if rendered["database_url"] is not None:
        pytest.skip("SQLite's write lock: PostgreSQL's writers take row locks")
    b, h = rendered["batch_id"], annotator("waits")
    other = sqlite3.connect(rendered["dir"] / "paws.sqlite", isolation_level=None, check_same_thread=False)
    other.execute("BEGIN IMMEDIATE")
    threading.Timer(0.5, other.execute, ["COMMIT"]).start()
    t0 = time.perf_counter()
    nxt = client.get(f"/api/label/next?batch={b}&n=1", headers=h)
    assert nxt.status_code == 200 and nxt.json()["state"] == "ok"
    assert time.perf_counter() - t0 >= 0.4  # it waited for the lock
    other.execute("BEGIN IMMEDIATE")
    threading.Timer(0.5, other.execute, ["COMMIT"]).start()
    pair = nxt.json()["comparisons"][0]["id"]
    r = client.post("/api/label", headers=h, json={"comparison_id": pair, "choice": "left", "request_id": rid(),
                                                   "response_ms": 99_999})
    assert r.status_code == 200 and r.json()["created"] is True and r.json()["progress"]["mine"] == 1
    other.close()


def test_a_label_answers_a_lease_the_caller_holds(client, rendered, admin_h, annotator):
    """Another annotator's pair, a pair never handed out and an oracle batch's pair are refused
    with 409 and store nothing; the holder's answer and its retry go through."""
    b = rendered["batch_id"]
    a, other = annotator("holder"), annotator("intruder")
    held = client.get(f"/api/label/next?batch={b}&n=1", headers=a).json()["comparisons"][0]["id"]
    r = client.post("/api/label", headers=other, json={"comparison_id": held, "choice": "left",
                                                       "request_id": rid()})
    assert r.status_code == 409 and "not leased to you" in r.json()["detail"]
    from storage import db
    from storage import labels as store

    with db.session() as s:
        never = next(c.id for c in store.comparisons(s, b) if c.id != held)
        # an oracle's batch, drawn as the trainer's oracle draws one (trainer.labelling.oracle.batch_for)
        oracle_batch = store.draw_batch(s, dataset_id=rendered["dataset_id"], n_pairs=2, scheme="sparse", seed=0,
                                        name="sparse-2-s0")
        oracle_pair = store.comparisons(s, oracle_batch.id)[0].id
    for cid in (never, oracle_pair):
        r = client.post("/api/label", headers=a, json={"comparison_id": cid, "choice": "left",
                                                       "request_id": rid()})
        assert r.status_code == 409, r.text
    body = {"comparison_id": held, "choice": "right", "request_id": rid()}
    assert client.post("/api/label", headers=a, json=body).json()["created"] is True
    assert client.post("/api/label", headers=a, json=body).json()["created"] is False
    # once answered, another answer to the same pair returns the stored label
    again = client.post("/api/label", headers=a, json=dict(body, request_id=rid(), choice="left"))
    assert again.status_code == 200 and again.json()["created"] is False
    assert again.json()["choice"] == "right"
    stats = client.get(f"/api/batches/{b}/stats", headers=admin_h).json()
    assert stats["counts"] == {"left": 0, "right": 1, "equal": 0, "skip": 0}


def test_clip_range_and_content_type(client, rendered, admin_h, annotator):
    h = annotator("clips")
    comp = client.get(f"/api/label/next?batch={rendered['batch_id']}", headers=h).json()["comparisons"][0]
    url = comp["left"]["url"]
    full = client.get(url, headers=h)
    assert full.status_code == 200 and full.headers["content-type"] == "video/mp4"
    assert full.headers["accept-ranges"] == "bytes" and full.content[4:8] == b"ftyp"
    part = client.get(url, headers=dict(h, Range="bytes=10-99"))
    assert part.status_code == 206 and part.content == full.content[10:100]
    assert part.headers["content-range"] == f"bytes 10-99/{len(full.content)}"
    token = h["Authorization"].split()[1]
    assert client.get(f"{url}?token={token}").status_code == 200  # <video> URLs carry the token
    assert client.get(url).status_code == 401
    # nothing outside the clips folder: ids only, and a tampered stored path is refused
    assert client.get("/api/clips/..%2F..%2Fpaws.sqlite", headers=h).status_code in (404, 422)
    from storage import db
    from storage.clips import Clip

    with db.session() as s:
        clip = s.get(Clip, comp["left"]["id"])
        clip.path = "../paws.sqlite"
        s.add(clip)
    assert client.get(url, headers=h).status_code == 404


@pytest.mark.backends
def test_export_after_labels(client, rendered, admin_h, annotator):
    b = rendered["batch_id"]
    h = annotator("exp")
    comps = client.get(f"/api/label/next?batch={b}&n=3", headers=h).json()["comparisons"]
    for c, choice in zip(comps, ["left", "right", "skip"]):
        assert client.post("/api/label", headers=h, json={"comparison_id": c["id"], "choice": choice,
                                                          "request_id": rid()}).status_code == 200
    r = client.get(f"/api/batches/{b}/export?fmt=cpl", headers=admin_h)
    assert r.status_code == 200
    import io

    import numpy as np

    z = np.load(io.BytesIO(r.content))
    assert z["obs_1"].shape[0] == 2 and sorted(z["label"].tolist()) == [0.0, 1.0]
    r = client.get(f"/api/batches/{b}/export?fmt=paws", headers=admin_h)
    assert r.status_code == 200 and r.content[:2] == b"PK"
    assert client.get(f"/api/batches/{b}/export?fmt=xml", headers=admin_h).status_code == 422


def test_a_failed_export_leaves_no_temp_folder(client, rendered, admin_h, monkeypatch, tmp_path):
    import tempfile

    temp = tmp_path / "temp"
    temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp))
    url = f"/api/batches/{rendered['batch_id']}/export"
    r = client.get(url + "?fmt=cpl", headers=admin_h)  # the batch has no labels yet
    assert r.status_code == 422 and "no labels" in r.text
    import shutil

    from storage import db
    from storage.datasets import dataset_folder, get_dataset

    with db.session() as s:
        shutil.rmtree(dataset_folder(get_dataset(s, rendered["dataset_id"])))
    r = client.get(url + "?fmt=paws", headers=admin_h)
    assert r.status_code >= 400 and "missing" in r.text
    assert list(temp.iterdir()) == []


@pytest.mark.backends
def test_many_annotators_at_once_no_double_lease_no_lost_label(client, rendered, admin_h, annotator):
    """12 annotators race for 6 pairs with one label each: every pair goes to exactly one of them,
    every answer is stored exactly once even when each POST is sent twice."""
    b = rendered["batch_id"]
    heads = [annotator(f"c{i}") for i in range(12)]

    def work(h):
        got = []
        while True:
            nxt = client.get(f"/api/label/next?batch={b}&n=1", headers=h).json()
            if nxt["state"] == "waiting":  # the open pairs are leased to others right now
                time.sleep(0.02)
                continue
            if not nxt["comparisons"]:
                return got, nxt["state"]
            c = nxt["comparisons"][0]["id"]
            body = {"comparison_id": c, "choice": "right", "request_id": rid()}
            for _ in range(2):  # a retried POST
                assert client.post("/api/label", headers=h, json=body).status_code == 200
            got.append(c)

    with ThreadPoolExecutor(12) as pool:
        results = list(pool.map(work, heads))
    labelled = [c for got, _ in results for c in got]
    assert len(labelled) == N_PAIRS and len(set(labelled)) == N_PAIRS
    assert {state for _, state in results} == {"finished"}
    from storage import db
    from storage.labels import label_rows

    with db.session() as s:
        rows = label_rows(s, dataset_id=rendered["dataset_id"], batch_id=b)
    assert sorted(r.comparison_id for r in rows) == sorted(labelled)


@pytest.mark.backends
def test_labels_per_pair_and_expired_leases(rendered):
    """With two labels per pair two annotators get the same pair; an expired lease frees a pair;
    agreement is computed between annotators and with an oracle."""
    from storage import annotation, db
    from storage import labels as store
    from storage.models import Batch

    b = rendered["batch_id"]
    with db.session() as s:
        batch = s.get(Batch, b)
        batch.labels_per_pair = 2
        s.add(batch)
        a1, _ = store.create_annotator(s, "a1")
        a2, _ = store.create_annotator(s, "a2")
        a3, _ = store.create_annotator(s, "a3")
        oracle = store.get_or_create_oracle(s, "oracle-x", {"name": "x"})
        s.commit()
        x1 = annotation.next_comparisons(s, batch_id=b, labeller_id=a1.id, n=1, lease_s=10, now=1000)
        x2 = annotation.next_comparisons(s, batch_id=b, labeller_id=a2.id, n=1, lease_s=10, now=1000)
        assert x1[0].comparison_id == x2[0].comparison_id
        first = x1[0].comparison_id
        # a third annotator does not get the pair while both leases run ...
        x3 = annotation.next_comparisons(s, batch_id=b, labeller_id=a3.id, n=1, lease_s=10, now=1005)
        assert x3[0].comparison_id != first
        annotation.post_label(s, labeller_id=a2.id, comparison_id=first, choice="left",
                              request_id=rid(), now=1006)
        # ... but does once a1's lease has expired
        x3b = annotation.next_comparisons(s, batch_id=b, labeller_id=a3.id, n=2, lease_s=10, now=1020)
        assert first in [x.comparison_id for x in x3b]
        # a1's lease is gone: its late answer is refused and stores nothing
        with pytest.raises(annotation.Conflict, match="not leased to you"):
            annotation.post_label(s, labeller_id=a1.id, comparison_id=first, choice="right",
                                  request_id=rid(), now=1021)
        annotation.post_label(s, labeller_id=a3.id, comparison_id=first, choice="right",
                              request_id=rid(), now=1021)
        store.write_labels(s, labeller_id=oracle.id, labels=[store.LabelIn(first, "left")])
        s.commit()
        st = annotation.batch_stats(s, batch_id=b)
    assert st.human_agreement == 0.0 and st.human_agreement_pairs == 1
    assert st.oracle_agreement["oracle-x"] == {"rate": 0.5, "pairs": 2}
    assert st.done_pairs == 1


@pytest.mark.parametrize("kinds", [["render"]])
def test_server_process_imports_no_simulator(rendered, kinds, tmp_path):
    """Create the app and serve requests in a fresh process: torch, mujoco, metaworld stay out."""
    import subprocess
    import sys

    code = f"""
import sys
from fastapi.testclient import TestClient
from server.app import create_app
from server.settings import Settings
app = create_app(Settings(admin_token="a", data_dir={str(rendered['dir'])!r}))
c = TestClient(app)
h = {{"Authorization": "Bearer a"}}
tok = c.post("/api/annotators", json={{"name": "imp"}}, headers=h).json()["token"]
assert c.get("/api/batches", headers=h).status_code == 200
assert c.post("/api/batches", headers=h, json={{"dataset_id": {rendered['dataset_id']}, "n_pairs": 2}}).status_code == 201
n = c.get("/api/label/next?batch={rendered['batch_id']}", headers={{"Authorization": "Bearer " + tok}}).json()
assert c.get(n["comparisons"][0]["left"]["url"] + "?token=" + tok).status_code == 200
assert c.get("/label").status_code == 200
bad = [m for m in ("torch", "mujoco", "metaworld", "gymnasium") if m in sys.modules]
print("HEAVY", bad)
sys.exit(1 if bad else 0)
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "HEAVY []" in r.stdout
