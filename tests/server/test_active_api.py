"""POST /api/batches with a selection: a pending batch and a `select` job that a real trainer
worker runs (a real ensemble) to fill in the pairs, and the new fields' validation."""

from __future__ import annotations

import pytest

from storage import db
from storage import labels as store
from storage.models import Dataset
from storage.pairs import pair_key

# Every test labels with the trainer's oracle (its expert runs MetaWorld) or runs its worker (torch).
pytestmark = pytest.mark.sim


@pytest.fixture
def labelled(rendered: dict) -> dict:
    """The rendered batch answered by the oracle, so its labels can teach an ensemble."""
    from trainer.labelling.oracle import label_batch
    from trainer.labelling.teachers import TeacherConfig

    label_batch(rendered["batch_id"], TeacherConfig("expert"))
    return rendered


def _post(client, admin_h, **body):
    return client.post("/api/batches", headers=admin_h, json=body)


def test_a_selection_batch_is_filled_by_a_worker(client, labelled, admin_h):
    from trainer.service.worker import run_worker

    ds, src = labelled["dataset_id"], labelled["batch_id"]
    r = _post(client, admin_h, dataset_id=ds, n_pairs=4, select="disagreement", from_labels=[src],
              members=2, seed=3, size=64)
    assert r.status_code == 202, r.text
    b = r.json()
    assert b["status"] == "pending" and b["n_pairs"] == 4 and b["scheme"] == "disagreement"
    assert b["select_job_id"] and b["render_job_id"] is None and b["ready_pairs"] == 0
    rec = b["selection"]
    assert rec["scheme"] == "disagreement" and rec["members"] == 2 and rec["from_batches"] == [src]
    assert rec["seed"] == 3 and rec["n_labels"] == 6 and len(rec["label_ids"]) == 6
    assert client.get(f"/api/jobs/{b['select_job_id']}", headers=admin_h).json()["kind"] == "select"
    with db.session() as s:
        before = store.used_pairs(s, dataset_id=ds)

    assert run_worker(["select"], once=True) == 1
    job = client.get(f"/api/jobs/{b['select_job_id']}", headers=admin_h).json()
    assert job["status"] == "succeeded", job
    got = client.get(f"/api/batches/{b['id']}", headers=admin_h).json()
    assert got["status"] == "ready" and got["render_job_id"] and got["clips"]["pending"] > 0
    assert got["selection"]["candidates"] > 4 and "model" in got["selection"]
    with db.session() as s:
        pairs = {pair_key(c.seg_1, c.seg_2) for c in store.comparisons(s, b["id"])}
    assert len(pairs) == 4 and not pairs & before


@pytest.mark.backends
def test_a_uniform_selection_needs_no_labels(client, labelled, admin_h):
    from trainer.service.worker import run_worker

    r = _post(client, admin_h, dataset_id=labelled["dataset_id"], n_pairs=3, select="uniform", size=64)
    assert r.status_code == 202, r.text
    assert run_worker(["select"], once=True) == 1
    got = client.get(f"/api/batches/{r.json()['id']}", headers=admin_h).json()
    assert got["status"] == "ready" and got["selection"]["n_labels"] == 0


def test_a_selection_that_cannot_be_made_fails_its_batch(client, labelled, admin_h):
    from trainer.service.worker import run_worker

    r = _post(client, admin_h, dataset_id=labelled["dataset_id"], n_pairs=5000, select="uniform", size=64)
    assert r.status_code == 202, r.text
    run_worker(["select"], once=True)
    got = client.get(f"/api/batches/{r.json()['id']}", headers=admin_h).json()
    assert got["status"] == "failed" and "5000 were asked for" in got["error"]
    assert client.get(f"/api/jobs/{got['select_job_id']}", headers=admin_h).json()["status"] == "failed"


def test_the_new_fields_are_validated(client, labelled, admin_h):
    ds, src = labelled["dataset_id"], labelled["batch_id"]
    with db.session() as s:
        other = Dataset(name="other", task="door-open-v3", path="datasets/other", segment_len=64, horizon=250,
                        n_episodes=1, n_segments=10, seed=0)
        s.add(other)
        s.flush()
        foreign = store.create_batch(s, dataset_id=other.id, pairs=[(0, 1)], scheme="sparse", seed=0, name="f").id
        unlabelled = store.draw_batch(s, dataset_id=ds, n_pairs=2, scheme="sparse", seed=11, name="u").id
    cases = [
        (dict(select="greedy", from_labels=[src]), 422, "'uniform', 'disagreement' or 'entropy'"),
        (dict(select="disagreement"), 422, "name the batches whose labels to use"),
        (dict(select="entropy", from_labels=[]), 422, "name the batches whose labels to use"),
        (dict(select="entropy", from_labels=[foreign]), 422, f"batch {foreign} is not a batch of dataset {ds}"),
        (dict(select="entropy", from_labels=[unlabelled]), 422, "have no labels yet"),
        (dict(select="entropy", from_labels=[98765]), 404, "no batch with id 98765"),
        (dict(from_labels=[src]), 422, "from_labels needs select"),
        (dict(select="entropy", from_labels=[src], members=1), 422, "greater than or equal to 2"),
        (dict(select="entropy", from_labels=[0]), 422, "greater than or equal to 1"),
    ]
    for extra, code, message in cases:
        r = _post(client, admin_h, dataset_id=ds, n_pairs=2, size=64, **extra)
        assert r.status_code == code and message in r.text, (extra, r.status_code, r.text)
    # nothing was created by the refused requests
    names = [b["name"] for b in client.get("/api/batches", headers=admin_h).json()]
    assert not [n for n in names if n.startswith("human-entropy") or n.startswith("human-disagreement")]


def test_a_run_can_train_on_several_batches(client, labelled, admin_h):
    from trainer.labelling.oracle import label_oracle
    from trainer.labelling.teachers import TeacherConfig
    from trainer.service.worker import run_worker

    ds, src = labelled["dataset_id"], labelled["batch_id"]
    second = label_oracle(ds, 8, TeacherConfig("expert"), seed=21).batch_id
    tiny = {"steps": 5, "mlp_hidden": 16, "adv_max_steps": 10, "adv_min_steps": 10,
            "policy": {"hidden": 16, "batch_segments": 2},
            "eval": {"every": 5, "episodes": 1, "horizon": 5}, "runtime": {"threads": 1}}
    r = client.post("/api/train", headers=admin_h, json={"dataset_id": ds, "algo": "paws", "options": tiny,
                                                        "labels": {"batch_ids": [src, second]}})
    assert r.status_code == 202, r.text
    assert run_worker(["train"], once=True) == 1
    run = client.get(f"/api/runs/{r.json()['run_id']}", headers=admin_h).json()
    assert run["status"] == "succeeded", run["error"]
    assert run["config"]["data"]["batch_ids"] == [src, second]
    pairs = {k: v[-1][1] for k, v in run["metrics"].items() if k.startswith("labels/")}
    assert pairs["labels/train_pairs"] + pairs["labels/val_pairs"] == 6 + 8
    for labels, message in (({"batch_ids": []}, "at least 1 item"),
                            ({"batch_ids": [98765]}, "no batch with id 98765"),
                            ({"batch_id": src, "batch_ids": [second]}, "not both")):
        r = client.post("/api/train", headers=admin_h, json={"dataset_id": ds, "labels": labels})
        assert r.status_code in (404, 422) and message in r.text, (labels, r.text)

