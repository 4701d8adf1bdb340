"""`POST /api/train` refuses an option outside its range (`storage.runspec.BOUNDS`) with 422 and
a one-line message before anything is stored; so is a label selection that names its batches
two ways."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from server.settings import Settings

ADMIN = "bounds-admin"
H = {"Authorization": f"Bearer {ADMIN}"}


@pytest.fixture
def api(dataset, tmp_path):
    with TestClient(create_app(Settings(admin_token=ADMIN, data_dir=tmp_path / "paws-data"))) as c:
        yield c


@pytest.mark.parametrize("options, detail", [
    ({"eval": {"every": 0}}, "body.options: option 'eval.every' must be >= 1, got 0"),
    ({"eval": {"every": -1}}, "body.options: option 'eval.every' must be >= 1, got -1"),
    ({"policy": {"lr": -1}}, "body.options: option 'policy.lr' must be > 0, got -1"),
    ({"steps": 0}, "body.options: option 'steps' must be >= 1, got 0"),
    ({"runtime": {"device": "tpu"}}, "body.options: option 'runtime.device' takes auto, cpu, cuda or cuda:N, got 'tpu'"),
])
def test_out_of_range_options_are_refused_at_the_door(api, dataset, options, detail):
    r = api.post("/api/train", json={"dataset_id": dataset, "algo": "bc", "options": options}, headers=H)
    assert r.status_code == 422 and r.json()["detail"] == detail, r.text
    assert r.json()["errors"][0]["loc"] == ["body", "options"]
    assert api.get("/api/runs", headers=H).json() == []  # nothing queued
    ok = api.post("/api/train", json={"dataset_id": dataset, "algo": "bc", "options": {"steps": 1, "eval": {"every": 1}}},
                  headers=H)
    assert ok.status_code == 202, ok.text


def test_both_ways_of_naming_batches_give_one_line(api, dataset):
    r = api.post("/api/train", json={"dataset_id": dataset, "labels": {"batch_id": 1, "batch_ids": [1]}}, headers=H)
    assert r.status_code == 422, r.text
    assert r.json()["detail"] == "body.labels: give batch_id (one batch) or batch_ids (several), not both"
