"""A sweep on a local Ray: tiny runs of 2 tasks x 2 algorithms finish as ordinary runs in the store,
a second start submits nothing, and shipped data reaches a node whose data folder lacks it.

Ray starts slowly (about 17 s on 2 cores), so every test that needs it shares one Ray session; the
tests of the plan, the progress lines and the heartbeat need no Ray."""

from __future__ import annotations

import filecmp
import json
import os
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

import pytest

from storage import db
from storage import jobs as jobstore
from storage import labels as store
from storage import runs as runstore
from storage.datasets import get_dataset, list_datasets
from storage.models import Job
from trainer.service import sweep

TINY = sweep.Settings(
    episodes_per_level=2, segments=20, behaviour="checkpoints", horizon=40, segment_len=16,
    options={"steps": 4, "policy": {"hidden": 16, "batch_segments": 2},
             "eval": {"every": 4, "episodes": 1, "horizon": 5}},
    algo_options={"paws": {"mlp_hidden": 16, "adv_max_steps": 5, "adv_min_steps": 5, "adv_check_every": 5}},
)


@pytest.fixture(scope="module")
def local_ray():
    """One local Ray with 2 CPUs for the module (the sweep leaves a Ray it did not start running);
    its tests skip where Ray is not installed, the others run without it."""
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


@pytest.mark.slow
def test_a_sweep_on_ray_runs_every_run_and_a_second_start_submits_nothing(local_ray, data_dir):
    keys = sweep.grid(["door-open-v3", "drawer-open-v3"], ["bc", "paws"], [0], [5])
    lines: list[str] = []
    out = sweep.sweep(keys, TINY, sweep.Plan(sweep.plan_path("tiny")), backend="ray", echo=lines.append)
    assert out["backend"] == "ray"
    assert sorted(out["submitted"]) == sorted(k.id for k in keys)
    assert [r["status"] for r in out["rows"]] == ["succeeded"] * 4, out["rows"]
    with db.session() as s:  # ordinary runs of the store, each with its held job ended
        runs = {r.id: r for r in runstore.list_runs(s)}
        assert len(runs) == 4
        for r in runs.values():
            assert r.step == r.total_steps == 4
            assert jobstore.get(s, job_id=r.job_id).status == "succeeded"
            assert json.loads(r.config_json)["options"]["runtime"]["threads"] == 1
        assert runstore.metrics(s, next(iter(runs)))  # metric points, as the dashboard reads them
    assert {(r["task"], r["algo"]) for r in out["rows"]} == {(k.task, k.algo) for k in keys}
    assert any("4 to run on ray" in line for line in lines)

    again = sweep.sweep(keys, TINY, sweep.Plan(sweep.plan_path("tiny")), backend="ray", echo=lines.append)
    assert again["submitted"] == []
    assert [r["id"] for r in again["rows"]] == [r["id"] for r in out["rows"]]
    assert "4 runs: 4 succeeded before, 0 to run on ray" in lines[-1]
    with db.session() as s:
        assert len(runstore.list_runs(s)) == 4  # nothing made twice

    # shipped data: a "node" whose own data folder has no dataset and no run folder (the store is
    # the driver's, named by its URL)
    node = data_dir.parent / "node-data"
    one = sweep.grid(["door-open-v3"], ["bc"], [1], [5])
    shipped = sweep.sweep(one, TINY, sweep.Plan(sweep.plan_path("tiny")), backend="ray", data="ship",
                          node_data_dir=str(node), echo=lines.append)
    (row,) = shipped["rows"]
    assert row["status"] == "succeeded", row
    with db.session() as s:
        ds_path = get_dataset(s, row["dataset_id"]).path
    for f in sweep.DATASET_FILES:  # the node got the dataset through the object store, byte for byte
        assert filecmp.cmp(node / ds_path / f, data_dir / ds_path / f, shallow=False)
    print("\n".join(lines))
    assert not (node / "paws.sqlite").exists()  # the node's folder holds data, not a store of its own
    for where in (node, data_dir):  # the run folder came back to the driver's data folder
        assert (where / row["folder"] / "summary.json").is_file()
        assert (where / row["folder"] / "metrics.jsonl").is_file()


def test_without_ray_the_sweep_says_how_to_install_it(monkeypatch, data_dir):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError, as when not installed
    assert not sweep.ray_available()
    with pytest.raises(ValueError, match=r'pip install "paws-studio\[cluster\]"'):
        sweep.sweep([], TINY, sweep.Plan(sweep.plan_path("none")), backend="ray")
    lines: list[str] = []
    out = sweep.sweep([], TINY, sweep.Plan(sweep.plan_path("none")), backend="auto", echo=lines.append)
    assert out["backend"] == "processes"
    assert 'pip install "paws-studio[cluster]"' in lines[0] and "local processes" in lines[0]
    assert os.environ["PAWS_DATA_DIR"] == str(data_dir)


def test_a_sweep_name_is_a_folder_name(data_dir: Path):
    with pytest.raises(ValueError, match="plain folder name"):
        sweep.plan_path("../elsewhere")


def test_a_plan_from_a_lost_data_folder_gets_new_datasets_batches_and_runs(data_dir: Path):
    """A plan.json carried to a fresh data folder (the reproduction spans machines) names a dataset,
    batches and runs this store never had: they are made again, none of the stale ids is used."""
    keys = [sweep.RunKey("door-open-v3", "bc", 5, 0),
            sweep.RunKey("door-open-v3", "paws", 5, 0, "oracle=advantage")]
    plan = sweep.Plan(sweep.plan_path("lost"))
    plan.data["datasets"] = {"door-open-v3": 7}
    plan.data["batches"] = {"door-open-v3/n5/s0": {"batch_id": 21}, "door-open-v3/n5/s0/advantage": {"batch_id": 22}}
    plan.data["runs"] = {k.id: 40 + i for i, k in enumerate(keys)}
    run_ids = sweep.prepare(keys, TINY, plan)
    with db.session() as s:
        (ds,) = list_datasets(s)
        runs = {r.id: r for r in runstore.list_runs(s)}
    assert plan.data["datasets"] == {"door-open-v3": ds.id}
    assert {b["batch_id"] for b in plan.data["batches"].values()}.isdisjoint({21, 22})
    assert sorted(run_ids.values()) == sorted(runs) and not set(runs) & {40, 41}
    assert all(r.dataset_id == ds.id for r in runs.values())
    # the dataset is there now, the advantage copy's id is stale again (the state a cut-off start left)
    plan.data["batches"]["door-open-v3/n5/s0/advantage"] = {"batch_id": 22}
    plan.data["runs"].pop(keys[1].id)
    sweep.prepare(keys, TINY, plan)
    with db.session() as s:
        copy = store.get_batch(s, plan.data["batches"]["door-open-v3/n5/s0/advantage"]["batch_id"])
    assert copy.dataset_id == ds.id


def test_a_queued_run_whose_options_changed_is_replaced_and_a_started_one_is_kept(data_dir: Path):
    """Options of a sweep's key changed between two starts: a run that never started is cancelled
    (with its held job) and made again from the new spec; one that started keeps its spec."""
    plan = sweep.Plan(sweep.plan_path("changed"))
    old = [sweep.RunKey("door-open-v3", "paws", 5, 0, "stop=train", {"stop_on": "train"}),
           sweep.RunKey("door-open-v3", "bc", 5, 0, "long", {"steps": 6})]
    first = sweep.prepare(old, TINY, plan)
    with db.session() as s:
        runstore.mark_running(s, first[old[1].id])
    new = [sweep.RunKey("door-open-v3", "paws", 5, 0, "stop=train", {"stop_on": "train", "adv_max_steps": 7}),
           sweep.RunKey("door-open-v3", "bc", 5, 0, "long", {"steps": 8})]
    second = sweep.prepare(new, TINY, plan)
    assert second[new[1].id] == first[old[1].id]  # started: kept as it is
    assert second[new[0].id] != first[old[0].id]
    with db.session() as s:
        gone = runstore.get_run(s, first[old[0].id])
        assert gone.status == "cancelled" and "changed" in gone.error
        assert jobstore.get(s, job_id=gone.job_id).status == "failed"
        fresh = json.loads(runstore.get_run(s, second[new[0].id]).config_json)
        assert fresh["options"]["adv_max_steps"] == 7 and fresh["options"]["stop_on"] == "train"
    assert sweep.prepare(new, TINY, plan) == second  # the same spec again: nothing replaced


def test_a_progress_line_prints_a_summary_number_to_four_digits_and_a_missing_one_as_a_dash():
    assert sweep.metric_text(0.36999999999999994) == "0.37"
    assert sweep.metric_text(454.4822654456168) == "454.5"
    assert sweep.metric_text(1636.2) == "1636"
    assert sweep.metric_text(None) == "-"


def test_while_a_sweep_waits_it_beats_every_held_job_at_once_and_leaves_ended_ones_alone(data_dir: Path, monkeypatch):
    """The waiting runs' jobs are beaten in one statement each beat (not one commit a job); a job
    that already ended keeps its last heartbeat."""
    keys = [sweep.RunKey("door-open-v3", algo, 5, 0) for algo in ("bc", "cpl", "paws")]
    run_ids = list(sweep.prepare(keys, TINY, sweep.Plan(sweep.plan_path("beats"))).values())
    long_ago = datetime(2000, 1, 1, tzinfo=UTC)
    with db.session() as s:
        jobs = [runstore.get_run(s, r).job_id for r in run_ids]
        for j in jobs:
            s.get(Job, j).heartbeat_at = long_ago
        s.commit()
        jobstore.fail(s, job_id=jobs[2], error="ended", expected=True)
        ended_at = jobstore.get(s, job_id=jobs[2]).heartbeat_at
        assert runstore.job_ids(s, run_ids) == jobs and runstore.job_ids(s, []) == []
    monkeypatch.setattr(sweep, "PENDING_HEARTBEAT_S", 0.05)
    with sweep.holding(run_ids):
        time.sleep(0.5)
    with db.session() as s:
        beats = [jobstore.get(s, job_id=j).heartbeat_at for j in jobs]
        assert jobstore.heartbeat_all(s, []) == 0
        assert jobstore.heartbeat_all(s, jobs) == 2
    assert all(b > long_ago for b in beats[:2]) and beats[2] == ended_at
