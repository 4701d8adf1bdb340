"""POST /api/batches with a gold fraction: a pending batch and a `gold` job that a real trainer
worker runs (the real oracle teacher) to draw its pairs and choose its gold pairs."""

from __future__ import annotations

import pytest

from storage import db
from storage import labels as store


@pytest.mark.sim
@pytest.mark.backends
def test_a_gold_batch_is_filled_by_a_worker(client, admin_h, rendered):
    from trainer.service.worker import run_worker

    body = {"dataset_id": rendered["dataset_id"], "n_pairs": 10, "scheme": "uniform", "seed": 4, "size": 64,
            "gold_fraction": 0.2, "instructions": "open the door wide"}
    n_before = len(client.get("/api/batches", headers=admin_h).json())
    for bad, why in (({"gold_fraction": 0.6}, "less than or equal to 0.5"),
                     ({"gold_fraction": 0.01}, "is not one gold pair"),
                     ({"select": "uniform"}, "gold_fraction goes with scheme")):
        r = client.post("/api/batches", json={**body, **bad}, headers=admin_h)
        assert r.status_code == 422 and why in r.text, r.text
    assert len(client.get("/api/batches", headers=admin_h).json()) == n_before
    r = client.post("/api/batches", json=body, headers=admin_h)
    assert r.status_code == 202, r.text
    b = r.json()
    assert b["status"] == "pending" and b["gold_fraction"] == 0.2 and b["n_pairs"] == 10
    assert client.get(f"/api/jobs/{b['select_job_id']}", headers=admin_h).json()["kind"] == "gold"
    assert run_worker(["gold"], once=True) == 1
    assert client.get(f"/api/jobs/{b['select_job_id']}", headers=admin_h).json()["status"] == "succeeded"
    got = client.get(f"/api/batches/{b['id']}", headers=admin_h).json()
    assert got["status"] == "ready" and got["render_job_id"] and got["clips"]["pending"] > 0
    assert got["task_statement"] == "open the door wide" and got["min_viewing"] is True
    with db.session() as s:
        comps = store.comparisons(s, b["id"])
    assert len(comps) == 10 and sum(c.gold is not None for c in comps) == 2
