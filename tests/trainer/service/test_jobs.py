"""The job queue the workers share: atomic claims across processes, and dead workers' jobs
recovered (re-queued, or failed with a reason) rather than left `running`."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest

from storage import db
from storage import jobs as jobstore

CLAIM_ALL = """
import json
import os
from storage import db
from storage import jobs as jobstore
got = []
while True:
    with db.session() as s:
        job = jobstore.claim(s, kinds=["train"], worker_id="w%d" % os.getpid())
    if job is None:
        break
    got.append(job.id)
print(json.dumps(got))
"""


@pytest.mark.slow
def test_several_workers_never_claim_the_same_job(data_dir):
    with db.session() as s:
        ids = [jobstore.enqueue(s, kind="train", payload={"i": i}).id for i in range(60)]
        jobstore.enqueue(s, kind="render", payload={})  # another kind is left alone
    env = dict(os.environ, PAWS_DATA_DIR=str(data_dir))
    procs = [subprocess.Popen([sys.executable, "-c", CLAIM_ALL], env=env, stdout=subprocess.PIPE, text=True)
             for _ in range(3)]  # separate processes racing for the same rows
    claimed = [json.loads(p.communicate(timeout=120)[0]) for p in procs]
    assert all(p.returncode == 0 for p in procs)
    flat = [j for c in claimed for j in c]
    assert sorted(flat) == ids  # every job once, none twice
    with db.session() as s:
        assert {j.status for j in jobstore.list_jobs(s, kind="train")} == {"running"}
        assert [j.status for j in jobstore.list_jobs(s, kind="render")] == ["queued"]


DIE_WHILE_HOLDING = """
from storage import db
from storage import jobs as jobstore
import os
with db.session() as s:
    job = jobstore.claim(s, kinds=["train"], worker_id="doomed-%d" % os.getpid())
    assert job is not None
os._exit(9)  # killed mid-run: no finish, no release
"""


@pytest.mark.slow
def test_a_killed_worker_leaves_its_job_recoverable(data_dir):
    with db.session() as s:
        job_id = jobstore.enqueue(s, kind="train", payload={}, max_attempts=2).id
    env = dict(os.environ, PAWS_DATA_DIR=str(data_dir))
    for attempt in (1, 2):
        p = subprocess.run([sys.executable, "-c", DIE_WHILE_HOLDING], env=env, timeout=60)
        assert p.returncode == 9
        with db.session() as s:
            assert jobstore.get(s, job_id=job_id).status == "running"
            time.sleep(0.05)
            assert jobstore.recover_stale(s, older_than_s=3600) == []  # still fresh: left alone
            touched = jobstore.recover_stale(s, older_than_s=0.01)
            assert [j.id for j in touched] == [job_id]
            job = jobstore.get(s, job_id=job_id)
        if attempt == 1:
            assert job.status == "queued" and job.worker_id is None
        else:
            assert job.status == "failed" and "stopped heartbeating (attempt 2 of 2)" in job.error


def _wait_status(job_id: int, status: str, seconds: float) -> None:
    deadline = time.time() + seconds
    while time.time() < deadline:
        with db.session() as s:
            if jobstore.get(s, job_id=job_id).status == status:
                return
        time.sleep(0.05)


def test_a_busy_worker_still_recovers_a_dead_workers_job(data_dir, monkeypatch):
    """While a worker runs a long job of its own, the job of a worker that stopped heartbeating
    is re-queued within the (configurable) stale interval, not after the long job."""
    import threading

    from trainer.service import worker

    release = threading.Event()
    monkeypatch.setitem(worker.HANDLERS, "long", lambda job, ctx: release.wait(30))
    with db.session() as s:
        long_id = jobstore.enqueue(s, kind="long", payload={}).id
    stop = threading.Event()
    thread = threading.Thread(target=worker.run_worker,
                              kwargs={"kinds": ["long"], "stale_s": 2.0, "poll_s": 0.1, "stop": stop})
    thread.start()
    try:
        _wait_status(long_id, "running", 20)
        with db.session() as s:  # a worker claims a job and dies
            dead_id = jobstore.enqueue(s, kind="train", payload={}).id
            assert jobstore.claim(s, kinds=["train"], worker_id="dead-worker").id == dead_id
        _wait_status(dead_id, "queued", 10)
        with db.session() as s:
            assert jobstore.get(s, job_id=dead_id).status == "queued"
            assert jobstore.get(s, job_id=long_id).status == "running"  # still busy
    finally:
        release.set()
        stop.set()
        thread.join(timeout=30)


RENDER_POOL = """
import os, sys, time
import multiprocessing as mp
from concurrent.futures import ProcessPoolExecutor
from trainer.sim import render
pool = ProcessPoolExecutor(1, mp_context=mp.get_context("spawn"), initializer=render._init_child,
                           initargs=("egl", os.getpid()))
print(pool.submit(os.getpid).result(), flush=True)
time.sleep(120)
"""


@pytest.mark.slow
def test_render_processes_die_with_their_worker():
    import signal

    parent = subprocess.Popen([sys.executable, "-c", RENDER_POOL], stdout=subprocess.PIPE, text=True)
    child = int(parent.stdout.readline())
    os.kill(child, 0)  # alive
    parent.send_signal(signal.SIGKILL)  # kill -9: no clean-up runs in the parent
    parent.wait()
    deadline = time.time() + 10
    while time.time() < deadline:
        try:
            os.kill(child, 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)
    else:
        os.kill(child, signal.SIGKILL)
        raise AssertionError("the render process outlived its killed parent")


@pytest.mark.parametrize("kind", ["select", "gold"])
def test_a_batch_whose_filling_job_dies_on_its_last_attempt_is_failed_not_left_pending(dataset, kind):
    from storage import labels as store
    from trainer.service import worker

    with db.session() as s:
        batch = store.create_batch(s, dataset_id=dataset, pairs=[], scheme="disagreement", seed=0,
                                   name="next round", selection={"scheme": "disagreement"}, n_pairs=10)
        assert batch.status == "pending"
        job_id = jobstore.enqueue(s, kind=kind, payload={"batch_id": batch.id}, max_attempts=1).id
        assert jobstore.claim(s, kinds=[kind], worker_id="dead-worker").id == job_id
    time.sleep(0.05)
    with db.session() as s:  # its worker stopped heartbeating, and that was the job's only attempt
        (job,) = worker.recover(s, stale_s=0.01)
    with db.session() as s:
        assert jobstore.get(s, job_id=job_id).status == "failed"
        failed = store.get_batch(s, batch.id)
        assert failed.status == "failed" and "dead-worker stopped heartbeating" in failed.error


@pytest.mark.slow  # real training in a thread
def test_a_workers_train_job_re_queued_under_it_stops_training_and_ends_nothing(dataset):
    """A worker whose train job was re-queued while it ran (its heartbeat stalled past the stale
    interval, so another worker may claim it) stops at training's next check: it ends neither the
    job nor the run, so one run never has two trainers writing its folder."""
    import threading

    from storage import runs as runstore
    from storage.runspec import RunSpec
    from trainer.labelling.oracle import label_oracle
    from trainer.labelling.teachers import TeacherConfig
    from trainer.service import worker

    batch = label_oracle(dataset, 12, TeacherConfig("expert"), seed=0).batch_id
    options = {"steps": 1000000, "runtime": {"threads": 1}, "mlp_hidden": 16, "adv_max_steps": 20,
               "adv_min_steps": 20, "policy": {"hidden": 16, "batch_segments": 2},
               "eval": {"every": 200, "episodes": 1, "horizon": 5}}  # checks every 200 steps
    spec = RunSpec.make(dataset_id=dataset, algo="paws", seed=0, batch_id=batch, options=options)
    with db.session() as s:
        task = runstore.check_selection(s, spec).task
        run = runstore.queue_training(s, task=task, algo="paws", seed=0, dataset_id=dataset,
                                      config=spec.to_json())
        run_id, job_id = run.id, run.job_id
        job = jobstore.claim(s, kinds=["train"], worker_id="w1")
    ended: list[str] = []
    thread = threading.Thread(target=lambda: ended.append(worker.run_job(job, "w1", heartbeat_s=0.2)), daemon=True)
    thread.start()
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:  # training the policy (its first check is past)
        with db.session() as s:
            if runstore.get_run(s, run_id).step > 0:
                break
        time.sleep(0.1)
    else:
        raise AssertionError("the worker never started training the policy")
    with db.session() as s:  # what `recover_stale` does to a job whose heartbeat stalled
        assert jobstore.release(s, job_id=job_id, worker_id="w1")
    thread.join(timeout=60)
    if thread.is_alive():
        with db.session() as s:  # stop it, so it does not train on past the test
            runstore.request_cancel(s, run_id)
        thread.join(timeout=60)
        raise AssertionError("the worker trained on after its job was re-queued")
    assert ended == ["lost"]
    with db.session() as s:
        run = runstore.get_run(s, run_id)
        assert (run.status, run.error) == ("running", None)
        job = jobstore.get(s, job_id=job_id)
        assert (job.status, job.worker_id, job.error) == ("queued", None, None)
