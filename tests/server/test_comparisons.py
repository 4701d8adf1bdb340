"""POST /api/comparisons -> one queued run per (algorithm, seed) -> a real trainer worker trains
them -> GET /api/comparisons/{id} gives the table, checked against the reproduction's statistics
on the same runs -> the worker films each run's policy (GET /api/runs/{id}/videos); validation
that stores nothing; cancel; the comparison page and the dashboard's link to it."""

from __future__ import annotations

import pytest

from experiments.report import mean_2se

# Every test labels with the trainer's oracle (its expert runs MetaWorld) or runs its worker (torch).
pytestmark = pytest.mark.sim

ADMIN = "comparisons-admin-token"
H = {"Authorization": f"Bearer {ADMIN}"}
# Options every algorithm takes, and PAWS's own: a run of a few seconds.
TINY = {"steps": 10, "policy": {"hidden": 16, "batch_segments": 2},
        "eval": {"every": 5, "episodes": 1, "horizon": 5}, "runtime": {"threads": 1}}
TINY_PAWS = {"mlp_hidden": 16, "adv_max_steps": 20, "adv_min_steps": 20}


@pytest.fixture
def api(dataset: int):
    import os
    from pathlib import Path

    from fastapi.testclient import TestClient

    from server.app import create_app
    from server.settings import Settings
    from trainer.labelling.oracle import label_oracle
    from trainer.labelling.teachers import TeacherConfig

    batch = label_oracle(dataset, 20, TeacherConfig("expert"), seed=0).batch_id
    app = create_app(Settings(admin_token=ADMIN, data_dir=Path(os.environ["PAWS_DATA_DIR"])))
    with TestClient(app) as c:
        yield c, dataset, batch


@pytest.mark.slow
def test_a_comparison_runs_through_a_worker_and_its_table_is_the_reproductions(api):
    from trainer.service.worker import run_worker

    c, dataset, batch = api
    body = {"dataset_id": dataset, "labels": {"batch_id": batch}, "algos": ["paws", "bc"], "seeds": [0, 1],
            "options": TINY, "algo_options": {"paws": TINY_PAWS}}
    r = c.post("/api/comparisons", headers=H, json=body)
    assert r.status_code == 202, r.text
    cid, run_ids = r.json()["id"], r.json()["run_ids"]
    assert set(r.json()) == {"id", "run_ids"} and len(run_ids) == 4
    first = c.get(f"/api/comparisons/{cid}", headers=H).json()
    assert first["status"] == "queued" and first["runs"]["queued"] == 4 and first["runs"]["done"] == 0
    assert run_worker(kinds=["train"], once=True, poll_s=0.1) == 4
    got = c.get(f"/api/comparisons/{cid}", headers=H).json()
    assert got["status"] == "done" and got["runs"] == {"done": 4, "queued": 0, "running": 0, "failed": 0,
                                                       "cancelled": 0}
    runs = {rid: c.get(f"/api/runs/{rid}", headers=H).json() for rid in run_ids}
    assert sorted((x["algo"], x["seed"]) for x in runs.values()) == [("bc", 0), ("bc", 1), ("paws", 0), ("paws", 1)]
    assert all(x["config"]["data"] == {"dataset_id": dataset, "batch_id": batch} for x in runs.values())
    assert {x["config"]["options"].get("adv_max_steps") for x in runs.values() if x["algo"] == "paws"} == {20}

    def values(algo: str, key: str) -> dict[int, float]:
        return {x["seed"]: x["summary"][key] for x in runs.values() if x["algo"] == algo}

    table = {row["algo"]: row for row in got["table"]}
    assert list(table) == ["paws", "bc"]
    for algo in ("paws", "bc"):
        for name, key in (("success", "eval/success_rate/max_smoothed"), ("return", "eval/return/max_smoothed")):
            m, se, n = mean_2se(list(values(algo, key).values()))
            assert table[algo][f"{name}_mean"] == pytest.approx(m) and table[algo]["seeds"] == n == 2
            assert table[algo][f"{name}_2se"] == pytest.approx(se)
    (lead,) = got["leads"]
    ret_p, ret_b = values("paws", "eval/return/max_smoothed"), values("bc", "eval/return/max_smoothed")
    m, se, n = mean_2se([ret_p[k] - ret_b[k] for k in (0, 1)])
    assert (lead["algo"], lead["seeds"]) == ("bc", 2)
    assert lead["return_lead_mean"] == pytest.approx(m) and lead["return_lead_2se"] == pytest.approx(se)
    assert [x["id"] for x in c.get(f"/api/comparisons?dataset_id={dataset}", headers=H).json()] == [cid]

    # each succeeded run's policy is filmed by the worker's video job: two evaluation episodes
    assert c.get(f"/api/runs/{run_ids[0]}/videos", headers=H).json() == []
    assert run_worker(kinds=["video"], once=True, poll_s=0.1) == 4
    for rid, run in runs.items():
        videos = c.get(f"/api/runs/{rid}/videos", headers=H).json()
        assert [v["episode"] for v in videos] == [0, 1] and all(v["frames"] == 6 for v in videos)
        # episode 0 is the run's one evaluation episode, played again by the same final policy
        assert videos[0]["return"] == pytest.approx(run["summary"]["eval/return/last"], rel=1e-5)
        assert videos[0]["success"] == (run["summary"]["eval/success_rate/last"] == 1.0)
        clip = c.get(videos[1]["url"], headers=H)
        assert clip.status_code == 200 and clip.headers["content-type"] == "video/mp4" and len(clip.content) > 500
    assert c.get(f"/api/runs/{run_ids[0]}/videos/5", headers=H).status_code == 404
    assert c.get(f"/api/runs/{run_ids[0]}/videos/0").status_code == 401
    # the video job also leaves each PAWS run's segment weights for the dataset browser
    from storage import db
    from storage.runs import get_run as store_run
    from storage.runs import run_folder
    from trainer.learn.inspect import run_weights

    paws_id = next(rid for rid, run in runs.items() if run["algo"] == "paws")
    bc_id = next(rid for rid, run in runs.items() if run["algo"] == "bc")
    seen = c.get(f"/api/datasets/{dataset}/browse?run_id={paws_id}&limit=500", headers=H).json()["segments"]
    with db.session() as s:
        _, expected, _ = run_weights(run_folder(store_run(s, paws_id)))
    assert [x["weight"] for x in seen] == pytest.approx(list(expected))
    assert sum(x["weight"] for x in seen) / len(seen) == pytest.approx(1.0, rel=1e-3)
    no_weights = c.get(f"/api/datasets/{dataset}/browse?run_id={bc_id}", headers=H)
    assert no_weights.status_code == 422 and "no segment weights" in no_weights.json()["detail"]
    assert c.get(f"/api/datasets/{dataset}/browse?run_id=999", headers=H).status_code == 404
    again = c.post(f"/api/runs/{run_ids[0]}/videos", headers=H, json={"episodes": 1})
    assert again.status_code == 202 and again.json()["job_id"] > 0


@pytest.mark.backends
def test_default_algorithms_and_seeds_and_cancel(api):
    from storage.comparisons import default_algos

    c, dataset, batch = api
    r = c.post("/api/comparisons", headers=H, json={"dataset_id": dataset, "labels": {"batch_id": batch}})
    assert r.status_code == 202, r.text
    cid = r.json()["id"]
    got = c.get(f"/api/comparisons/{cid}", headers=H).json()
    assert got["algos"] == default_algos() and got["algos"][0] == "paws" and "bc" in got["algos"]
    assert got["seeds"] == [0, 1, 2, 3, 4] and len(r.json()["run_ids"]) == 5 * len(got["algos"])
    queued = r.json()["run_ids"][0]
    refused = c.post(f"/api/runs/{queued}/videos", headers=H)
    assert refused.status_code == 409 and "only a succeeded run" in refused.json()["detail"]
    assert c.post("/api/runs/999/videos", headers=H).status_code == 404
    assert c.get("/api/runs/999/videos", headers=H).status_code == 404
    assert c.get(f"/api/runs/{queued}/videos", headers=H).json() == []
    done = c.post(f"/api/comparisons/{cid}/cancel", headers=H).json()
    assert done["status"] == "cancelled" and done["runs"]["cancelled"] == len(r.json()["run_ids"])
    assert {c.get(f"/api/runs/{i}", headers=H).json()["status"] for i in r.json()["run_ids"]} == {"cancelled"}


@pytest.mark.parametrize("body, code, says", [
    ({"algos": ["nope"]}, 422, "unknown algorithm 'nope'"),
    ({"algos": []}, 422, "at least 1 item"),
    ({"algos": ["bc", "bc"]}, 422, "algorithm named twice: bc"),
    ({"seeds": [-1]}, 422, "greater than or equal to 0"),
    ({"seeds": [3, 3]}, 422, "seed named twice: 3"),
    ({"options": {"adv_max_steps": 5}, "algos": ["paws", "bc"]}, 422, "bc: unknown option 'adv_max_steps'"),
    ({"options": {"steps": 0}, "algos": ["bc"]}, 422, "'steps' must be >= 1"),
    ({"options": {"seed": 1}}, 422, "option 'seed' is not for a comparison"),
    ({"algo_options": {"cpl": {"steps": 1}}, "algos": ["bc"]}, 422, "does not run: cpl"),
    ({"labels": {"batch_id": 999}}, 404, "999"),
    ({"labels": {"labeller": "nobody"}}, 404, "nobody"),
    ({"labels": {"min_gold_accuracy": 0.9}}, 422, "gold accuracy"),
    ({"dataset_id": 999}, 404, "999"),
    ({"extra": 1}, 422, "extra"),
])
def test_a_bad_request_is_refused_and_stores_nothing(api, body, code, says):
    c, dataset, _ = api
    r = c.post("/api/comparisons", headers=H, json={"dataset_id": dataset, **body})
    assert r.status_code == code, r.text
    assert says in r.json()["detail"]
    assert c.get("/api/comparisons", headers=H).json() == [] and c.get("/api/runs", headers=H).json() == []


def test_unknown_comparison_no_token_and_the_pages(api):
    c, dataset, _ = api
    assert c.get("/api/comparisons/999", headers=H).status_code == 404
    assert c.post("/api/comparisons/999/cancel", headers=H).status_code == 404
    assert c.post("/api/comparisons", json={"dataset_id": dataset}).status_code == 401
    assert c.get("/api/comparisons/1").status_code == 401
    page = c.get("/compare")
    assert page.status_code == 200 and "compare.js" in page.text
    assert c.get("/static/js/compare.js").status_code == 200
    assert 'href="/compare"' in c.get("/dashboard").text
