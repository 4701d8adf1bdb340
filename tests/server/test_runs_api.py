"""POST /api/train -> a queued run -> a trainer worker trains it -> the run and its metrics over
the API; cancellation; validation; the dashboard page and plotly.js."""

from __future__ import annotations

import pytest

from trainer.labelling.oracle import label_oracle
from trainer.labelling.teachers import TeacherConfig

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


def test_bad_options_fail_the_run_with_the_reason(api):
    from trainer.service.worker import run_worker

    c, dataset, _ = api
    run_id = c.post("/api/train", headers=H, json={"dataset_id": dataset, "algo": "bc",
                                                   "options": {"stepz": 3}}).json()["run_id"]
    run_worker(kinds=["train"], once=True, poll_s=0.1)
    run = c.get(f"/api/runs/{run_id}", headers=H).json()
    assert run["status"] == "failed" and "stepz" in run["error"]


def test_dashboard_and_plotly_are_served(api):
    c, _, _ = api
    page = c.get("/dashboard")
    assert page.status_code == 200 and "dashboard.js" in page.text
    js = c.get("/vendor/plotly.min.js")
    assert js.status_code == 200 and len(js.content) > 1_000_000
    assert c.get("/static/js/dashboard.js").status_code == 200
