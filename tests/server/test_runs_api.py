"""POST /api/train -> a queued run -> a trainer worker trains it -> the run and its metrics over
the API; cancellation; validation; the dashboard page and plotly.js."""

from __future__ import annotations

import json

import pytest

# Every test labels with the trainer's oracle (its expert runs MetaWorld) or runs its worker (torch).
pytestmark = pytest.mark.sim

ADMIN = "runs-admin-token"
H = {"Authorization": f"Bearer {ADMIN}"}
TINY = {"steps": 10, "mlp_hidden": 16, "adv_max_steps": 20, "adv_min_steps": 20,
        "policy": {"hidden": 16, "batch_segments": 2},
        "eval": {"every": 5, "episodes": 1, "horizon": 5}, "runtime": {"threads": 1}}


@pytest.fixture
def api(dataset: int, data_dir_of_dataset):
    from fastapi.testclient import TestClient

    from server.app import create_app
    from server.settings import Settings
    from trainer.labelling.oracle import label_oracle
    from trainer.labelling.teachers import TeacherConfig

    batch = label_oracle(dataset, 20, TeacherConfig("expert"), seed=0).batch_id
    app = create_app(Settings(admin_token=ADMIN, data_dir=data_dir_of_dataset))
    with TestClient(app) as c:
        yield c, dataset, batch


@pytest.fixture
def data_dir_of_dataset(dataset: int):
    import os
    from pathlib import Path

    return Path(os.environ["PAWS_DATA_DIR"])


@pytest.mark.slow
def test_post_train_runs_to_succeeded_with_metrics(api):
    from trainer.service.worker import run_worker

    c, dataset, batch = api
    r = c.post("/api/train", headers=H, json={"dataset_id": dataset, "labels": {"batch_id": batch},
                                             "algo": "paws", "seed": 1, "options": TINY})
    assert r.status_code == 202, r.text
    run_id = r.json()["run_id"]
    assert r.json()["name"].startswith("door-open-v3__paws__s1__")
    assert c.get(f"/api/runs/{run_id}", headers=H).json()["status"] == "queued"
    assert run_worker(kinds=["train"], once=True, poll_s=0.1) == 1
    run = c.get(f"/api/runs/{run_id}", headers=H).json()
    assert run["status"] == "succeeded", run["error"]
    assert run["step"] == 10 and run["git_revision"]
    assert [s for s, _ in run["metrics"]["eval/success_rate"]] == [5, 10]
    assert run["summary"]["train/n_eff_fraction"] == pytest.approx(0.1, abs=1e-3)
    newer = c.get(f"/api/runs/{run_id}/metrics?after_id={run['last_metric_id']}", headers=H).json()
    assert newer["metrics"] == {}
    assert any(x["id"] == run_id for x in c.get("/api/runs", headers=H).json())
    counts = c.get(f"/api/label-counts?dataset_id={dataset}", headers=H).json()
    assert counts[0]["batch_id"] == batch and counts[0]["labels"] + counts[0]["skips"] == 20


@pytest.mark.backends
def test_cancel_a_queued_run_and_validation(api):
    c, dataset, batch = api
    r = c.post("/api/train", headers=H, json={"dataset_id": dataset, "algo": "bc"})
    run_id = r.json()["run_id"]
    assert c.post(f"/api/runs/{run_id}/cancel", headers=H).json()["status"] == "cancelled"
    assert c.get(f"/api/runs/{run_id}", headers=H).json()["status"] == "cancelled"
    bad = [{"dataset_id": dataset, "algo": "nope"}, {"dataset_id": dataset, "seed": -1},
           {"dataset_id": dataset, "preset": "huge"}, {"dataset_id": dataset, "extra": 1},
           {"dataset_id": dataset, "labels": {"batch_id": 0}}]
    for body in bad:
        assert c.post("/api/train", headers=H, json=body).status_code == 422, body
    assert c.post("/api/train", headers=H, json={"dataset_id": 999}).status_code == 404
    assert c.post("/api/train", headers=H, json={"dataset_id": dataset,
                                                 "labels": {"batch_id": 999}}).status_code == 404
    assert c.post("/api/train", headers=H, json={"dataset_id": dataset,
                                                 "labels": {"labeller": "nobody"}}).status_code == 404
    assert c.get("/api/runs/999", headers=H).status_code == 404
    assert c.post("/api/train", json={"dataset_id": dataset}).status_code == 401


def _other_dataset_batch() -> int:
    """A batch of a second dataset registered in the same store."""
    from storage import db
    from storage import labels as store
    from storage.models import Dataset

    with db.session() as s:
        other = Dataset(name="other", task="door-open-v3", path="datasets/other", segment_len=64,
                        horizon=250, n_episodes=1, n_segments=4, seed=0)
        s.add(other)
        s.flush()
        return store.create_batch(s, dataset_id=other.id, pairs=[(0, 1)], scheme="sparse", seed=0,
                                  name="theirs").id


@pytest.mark.parametrize("options, key", [
    ({"no_such_option": 1, "steps": "many"}, "no_such_option"),
    ({"steps": "many"}, "steps"),
    ({"steps": 0}, "steps"),
    ({"steps": 2**64}, "steps"),
    ({"eval": {"evry": 3}}, "eval.evry"),
    ({"policy": "big"}, "policy"),
    ({"policy": {"lr": float("inf")}}, "policy.lr"),
    ({"standardise": 1}, "standardise"),
    ({"stop_on": "never"}, "stop_on"),
])
def test_options_are_checked_against_the_typed_config(api, options, key):
    """Bad options are a 422 naming the key, and nothing is queued."""
    c, dataset, _ = api
    body = json.dumps({"dataset_id": dataset, "algo": "paws", "options": options})  # Infinity too
    r = c.post("/api/train", headers=dict(H, **{"Content-Type": "application/json"}), content=body)
    assert r.status_code == 422, r.text
    assert repr(key) in r.text
    assert c.get("/api/runs", headers=H).json() == []


def test_nan_options_and_another_datasets_batch_are_422(api):
    c, dataset, _ = api
    raw = json.dumps({"dataset_id": dataset, "algo": "bc", "options": {"steps": float("nan"),
                                                                       "policy": {"lr": float("nan")}}})
    r = c.post("/api/train", headers=dict(H, **{"Content-Type": "application/json"}), content=raw)
    assert r.status_code == 422 and "'steps'" in r.text
    theirs = _other_dataset_batch()
    r = c.post("/api/train", headers=H, json={"dataset_id": dataset, "labels": {"batch_id": theirs}})
    assert r.status_code == 422 and f"batch {theirs} is not a batch of dataset {dataset}" in r.text
    ok = c.post("/api/train", headers=H, json={"dataset_id": dataset, "algo": "cpl",
                                              "options": {"steps": 5, "bc_steps": None, "policy": {"lr": 1e-3}}})
    assert ok.status_code == 202, ok.text
    assert [r["id"] for r in c.get("/api/runs", headers=H).json()] == [ok.json()["run_id"]]


def test_dashboard_and_plotly_are_served(api):
    c, _, _ = api
    page = c.get("/dashboard")
    assert page.status_code == 200 and "dashboard.js" in page.text
    js = c.get("/vendor/plotly.min.js")
    assert js.status_code == 200 and len(js.content) > 1_000_000
    assert c.get("/static/js/dashboard.js").status_code == 200
