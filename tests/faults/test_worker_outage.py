"""`paws worker` through a PostgreSQL crash (`pg_ctl stop -m immediate`, started again seconds
later): an idle worker and a worker holding a training job both live on, the job ends `succeeded`
once, and no metric point is stored twice. When the job's lease lapses during the outage (a stale
interval shorter than the outage, and the holder frozen with SIGSTOP until the other worker has
recovered the job), the old holder stops the run without writing again and the new one resumes
it from its checkpoint."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

import pytest
from sqlmodel import select

from devtools.pgcluster import Cluster
from storage import db
from storage import jobs as jobstore
from storage import runs as runstore
from storage.models import Metric, row_id
from storage.runspec import RunSpec
from trainer.labelling.oracle import label_oracle
from trainer.labelling.teachers import TeacherConfig
from trainer.service.train_job import JobLost, Lease, StoreSink

ROOT = Path(__file__).resolve().parents[2]
# about 25 s of training here (2 busy cores): a metrics point and a checkpoint every 50 steps
SLOW_BC = {"steps": 3000, "policy": {"hidden": 16, "batch_segments": 2},
           "eval": {"every": 50, "episodes": 1, "horizon": 5}, "runtime": {"threads": 1}}


def _queue(dataset: int, batch: int, options: dict[str, Any]) -> int:
    spec = RunSpec.make(dataset_id=dataset, algo="bc", seed=0, batch_id=batch, options=options)
    with db.session() as s:
        return row_id(runstore.queue_training(s, task="door-open-v3", algo="bc", seed=0, dataset_id=dataset,
                                              config=spec.to_json()))


def _wait(what: str, check, timeout: float, procs: list[subprocess.Popen]) -> Any:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert all(p.poll() is None for p in procs), f"a worker exited while waiting for {what}"
        try:
            got = check()
        except Exception:  # noqa: BLE001 - the store may still be coming back
            got = None
        if got:
            return got
        time.sleep(0.3)
    raise AssertionError(f"no {what} in {timeout} s")


def _metric_rows(run_id: int) -> list[tuple[int, str, int]]:
    """(step, key, row id) of every metric point of the run."""
    with db.session() as s:
        return [(m.step, m.key, row_id(m)) for m in s.exec(select(Metric).where(Metric.run_id == run_id))]


def crash_under_workers(dataset_id: int, sqlite_store: Path, work: Path, *, stale: float, down: float,
                        freeze: float = 0.0) -> dict[str, Any]:
    """Two `paws worker` processes on a PostgreSQL store, one of them training a run; the cluster
    crashed and started again `down` s later; with `freeze`, the holder is stopped (SIGSTOP) from
    the crash until `freeze` s after the start. Returns the counts the tests check."""
    with Cluster(durable=True) as cluster:  # as in production: a crash loses no committed transaction
        url = cluster.url(cluster.create_database())
        db.copy_store(sqlite_store, url)
        db.dispose(sqlite_store)
        os.environ["PAWS_DATABASE_URL"] = url
        try:
            return _crash(cluster, url, dataset_id, work, stale, down, freeze)
        finally:
            db.dispose(url)
            del os.environ["PAWS_DATABASE_URL"]


def _crash(cluster: Cluster, url: str, dataset_id: int, work: Path, stale: float, down: float,
           freeze: float) -> dict[str, Any]:
    batch = label_oracle(dataset_id, 12, TeacherConfig("expert"), seed=0).batch_id
    logs = [work / f"worker-{i}.log" for i in range(2)]
    procs = [subprocess.Popen([sys.executable, "-m", "cli", "worker", "--kind", "train", "--stale", str(stale),
                               "--poll", "0.2"], cwd=ROOT, env=dict(os.environ), stdout=log.open("w"),
                              stderr=subprocess.STDOUT) for log in logs]
    try:
        run_id = _queue(dataset_id, batch, SLOW_BC)
        with db.session() as s:
            job_id = runstore.get_run(s, run_id).job_id
        total = SLOW_BC["steps"]

        def training() -> bool:
            with db.session() as s:
                return 200 <= runstore.get_run(s, run_id).step < total // 2
        _wait("run past its first checkpoints", training, 180, procs)
        with db.session() as s:
            holder = jobstore.get(s, job_id=job_id or 0).worker_id
            step_at_crash = runstore.get_run(s, run_id).step
        last_before = max(i for _, _, i in _metric_rows(run_id))
        db.dispose(url)
        holder_pid = int((holder or "").split(":")[1])
        t_crash = time.monotonic()
        cluster.crash()
        if freeze:
            os.kill(holder_pid, signal.SIGSTOP)
        time.sleep(down)
        cluster.start_again()
        down_s = time.monotonic() - t_crash
        if freeze:
            time.sleep(freeze)
            os.kill(holder_pid, signal.SIGCONT)
        alive_after_restart = [p.poll() is None for p in procs]

        def ended() -> bool:
            with db.session() as s:
                return runstore.get_run(s, run_id).status in runstore.FINAL
        _wait("end of the run", ended, 240, procs)
        # the idle worker (or the other) takes a job queued after the outage
        second = _queue(dataset_id, batch, {**SLOW_BC, "steps": 50})

        def second_ended() -> bool:
            with db.session() as s:
                return runstore.get_run(s, second).status in runstore.FINAL
        _wait("end of a run queued after the outage", second_ended, 120, procs)
        alive = [p.poll() is None for p in procs]
        texts = [log.read_text() for log in logs]  # before they are stopped (SIGTERM)
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            p.wait(timeout=60)
    with db.session() as s:
        run, job = runstore.get_run(s, run_id), jobstore.get(s, job_id=job_id or 0)
        second_status = runstore.get_run(s, second).status
        run_status, run_step, attempts, job_status, finisher = (run.status, run.step, job.attempts, job.status,
                                                                job.worker_id)
    rows = _metric_rows(run_id)
    by_point = Counter((step, key) for step, key, _ in rows)
    after = [step for step, _, i in rows if i > last_before]
    steps = sorted({step for step, _, _ in rows})
    return {
        "down_s": round(down_s, 1), "stale_s": stale, "step_at_crash": step_at_crash,
        "workers_alive_after_restart": alive_after_restart, "workers_alive": alive,
        "run_status": run_status, "run_step": run_step, "job_status": job_status, "job_attempts": attempts,
        "same_worker_finished": finisher == holder, "second_run_status": second_status,
        "first_step_logged_after_restart": min(after) if after else None, "metric_rows": len(rows),
        "duplicated_metric_rows": sum(n - 1 for n in by_point.values() if n > 1),
        "metric_steps": len(steps), "metric_steps_expected": total // SLOW_BC["eval"]["every"],
        "missing_steps": sorted(set(range(50, total + 1, 50)) - set(steps))[:10],
        "succeeded_lines": sum(t.count(f"job {job_id} (train) succeeded") for t in texts),
        "lost_lines": sum(t.count(f"job {job_id} (train) lost") for t in texts),
        "unreachable_lines": [t.count("the label store is unreachable") for t in texts],
        "tracebacks": sum(t.count("Traceback") for t in texts),
        "exited_workers": sum(not a for a in alive),
    }


def _check(c: dict[str, Any]) -> None:
    assert all(c["workers_alive_after_restart"]) and all(c["workers_alive"]), c
    assert c["run_status"] == c["job_status"] == c["second_run_status"] == "succeeded", c
    assert c["run_step"] == SLOW_BC["steps"], c
    assert c["first_step_logged_after_restart"] > c["step_at_crash"] - SLOW_BC["eval"]["every"], c  # not from 0
    assert c["duplicated_metric_rows"] == 0, c
    assert c["metric_steps"] == c["metric_steps_expected"], c  # every point once, none missing
    assert c["succeeded_lines"] == 1, c  # trained to its end once
    assert c["tracebacks"] == 0, c
    # said once per outage (twice: it came back and went down again while PostgreSQL was starting up);
    # a holder frozen through the outage may not have seen it
    assert max(c["unreachable_lines"]) >= 1 and all(n <= 2 for n in c["unreachable_lines"]), c


@pytest.mark.faults
@pytest.mark.slow
def test_workers_keep_their_jobs_through_a_postgresql_crash(dataset: int, tmp_path: Path):
    c = crash_under_workers(dataset, Path(os.environ["PAWS_DATA_DIR"]) / "paws.sqlite", tmp_path, stale=60.0,
                            down=6.0)
    print(c)
    _check(c)
    assert c["job_attempts"] == 1 and c["same_worker_finished"] and c["lost_lines"] == 0, c


@pytest.mark.faults
@pytest.mark.slow
def test_a_lease_that_lapsed_during_the_outage_is_taken_over_cleanly(dataset: int, tmp_path: Path):
    """The outage (6 s) outlasts the stale interval (3 s), and the holder stays frozen for 8 s after
    PostgreSQL is back, so the idle worker recovers the job and resumes the run from its
    checkpoint; the thawed holder finds the job gone at its next write and stops. The run is
    trained to its end once, every metric point stored once."""
    c = crash_under_workers(dataset, Path(os.environ["PAWS_DATA_DIR"]) / "paws.sqlite", tmp_path, stale=3.0,
                            down=6.0, freeze=8.0)
    print(c)
    _check(c)
    assert c["job_attempts"] == 2 and not c["same_worker_finished"] and c["lost_lines"] == 1, c


@pytest.mark.faults
def test_a_worker_whose_job_was_recovered_meanwhile_writes_nothing_more_for_it(dataset: int):
    """The holder's lease lapsed while it could not heartbeat, and another worker recovered and
    claimed the job: the holder's next metric write renews its lease first, finds the job gone and
    raises `JobLost` without storing the point."""
    batch = label_oracle(dataset, 12, TeacherConfig("expert"), seed=0).batch_id
    run_id = _queue(dataset, batch, SLOW_BC)
    with db.session() as s:
        job = jobstore.claim(s, kinds=["train"], worker_id="holder")
        assert job is not None
    lease = Lease(row_id(job), "holder", fresh_s=0.05)
    sink = StoreSink(run_id, lease)
    sink(50, {"train/policy_loss": 1.0})  # fresh: written
    time.sleep(0.1)
    with db.session() as s:  # meanwhile the lease lapsed and another worker took the job
        assert [j.id for j in jobstore.recover_stale(s, older_than_s=0.05)] == [job.id]
        assert jobstore.claim(s, kinds=["train"], worker_id="newcomer") is not None
    with pytest.raises(JobLost):
        sink(100, {"train/policy_loss": 0.5})
    assert [(step, key) for step, key, _ in _metric_rows(run_id)] == [(50, "train/policy_loss")]
    assert not lease.owned()
