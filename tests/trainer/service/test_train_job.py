"""The run options the server checks without the trainer agree with the algorithms' typed configs;
an in-process run that is killed or interrupted does not stay `running`."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from storage import db
from storage import jobs as jobstore
from storage import runs as runstore
from storage.models import row_id
from storage.runspec import OPTIONS_FILE, RunSpec, check_options
from trainer.algos import algo_module
from trainer.labelling.oracle import label_oracle
from trainer.labelling.teachers import TeacherConfig
from trainer.learn.config import build, merge
from trainer.service.sweep import execute_run
from trainer.service.train_job import create_local_run, options_schema, take_over


def test_the_stored_options_schema_is_the_configs_own():
    """storage/algo_options.json is what the configs say today; if this fails, run
    `python -c "from trainer.service.train_job import write_options_schema as w; w()"`."""
    assert json.loads(OPTIONS_FILE.read_text()) == options_schema()


@pytest.mark.parametrize("algo, options", [
    ("paws", {"steps": 5, "eval": {"every": 5}, "policy": {"lr": 1e-3, "fixed_std": None}}),
    ("paws-transformer", {"transformer_width": 32, "stop_on": "train"}),
    ("cpl", {"bc_steps": None, "warmup_steps": 3, "alpha": 1}),
    ("piql", {"runtime": {"device": "cpu", "threads": 1}}),
    ("bc", {"nope": 1}),
    ("bc", {"policy": {"hidden": "wide"}}),
    ("paws", {"advantage_model": "rnn"}),
    ("paws", {"standardise": "yes"}),
    ("cpl", {"policy": 3}),
    ("paws", {"steps": None}),
])
def test_check_options_agrees_with_building_the_config(algo, options):
    mod, fixed = algo_module(algo)
    try:
        build(mod.Config, merge(fixed, options))
    except ValueError:
        built = False
    else:
        built = True
    try:
        check_options(algo, options)
    except ValueError:
        checked = False
    else:
        checked = True
    assert checked == built
    if not checked:
        with pytest.raises(ValueError):
            RunSpec.make(dataset_id=1, algo=algo, seed=0, options=options)


# long enough to be stopped while it trains; its checks (cancel, a lost job) come every 200 steps
SLOW_TRAIN = ["--steps", "100000", "--threads", "1", "--option", "mlp_hidden=16", "--option", "adv_max_steps=20",
              "--option", "adv_min_steps=20", "--option", "policy.hidden=16", "--option", "policy.batch_segments=2",
              "--option", "eval.every=200", "--option", "eval.episodes=1", "--option", "eval.horizon=5"]


def _start_training(dataset: int, batch: int) -> tuple[subprocess.Popen, int, jobstore.Job]:
    """A real `paws train` subprocess, once its run is running and its held job has heartbeaten."""
    proc = subprocess.Popen([sys.executable, "-m", "cli", "train", "--dataset", str(dataset),
                             "--batch", str(batch), *SLOW_TRAIN], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True,
                            # a test run in the background inherits SIGINT ignored; Ctrl-C must reach it
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
        with db.session() as s:
            rows = runstore.list_runs(s)
            job = jobstore.get(s, job_id=rows[0].job_id) if rows and rows[0].job_id else None
            if (job is not None and rows[0].status == "running" and job.heartbeat_at is not None
                    and job.claimed_at is not None and job.heartbeat_at > job.claimed_at):
                return proc, row_id(rows[0]), job
        time.sleep(0.2)
    proc.kill()
    raise AssertionError("paws train never started training")


@pytest.mark.slow  # a training subprocess
def test_a_killed_paws_train_fails_its_run_with_the_reason(dataset: int):
    """kill -9 of an in-process `paws train`: its held job's owner is gone, so the next look at the
    run (the API, or any worker's recovery) fails the job and the run with the reason; nothing is
    left `running`."""
    from fastapi.testclient import TestClient

    from server.app import create_app
    from server.settings import Settings

    batch = label_oracle(dataset, 12, TeacherConfig("expert"), seed=0).batch_id
    proc, run_id, job = _start_training(dataset, batch)
    assert job.kind == "train" and job.max_attempts == 1 and job.status == "running"
    assert job.worker_id is not None and job.worker_id.split(":")[1] == str(proc.pid)
    with db.session() as s:  # alive: left alone however old its heartbeat
        assert jobstore.recover_stale(s, older_than_s=None) == []
        assert runstore.sync_with_job(s, runstore.get_run(s, run_id)).status == "running"
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    with db.session() as s:
        assert runstore.get_run(s, run_id).status == "running"  # what a kill -9 leaves behind
    app = create_app(Settings(admin_token="adm", data_dir=Path(os.environ["PAWS_DATA_DIR"])))
    with TestClient(app) as c:
        run = c.get(f"/api/runs/{run_id}", headers={"Authorization": "Bearer adm"}).json()
    assert run["status"] == "failed"
    assert f"worker {job.worker_id} exited without finishing (attempt 1 of 1)" == run["error"]
    with db.session() as s:
        assert jobstore.get(s, job_id=row_id(job)).status == "failed"


@pytest.mark.slow  # a training subprocess
def test_ctrl_c_of_paws_train_cancels_its_run_and_job(dataset: int):
    batch = label_oracle(dataset, 12, TeacherConfig("expert"), seed=0).batch_id
    proc, run_id, job = _start_training(dataset, batch)
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=60) != 0
    with db.session() as s:
        run = runstore.get_run(s, run_id)
        assert (run.status, run.error) == ("cancelled", "interrupted")
        assert jobstore.get(s, job_id=row_id(job)).status == "cancelled"


@pytest.mark.slow  # a training subprocess
def test_a_paws_train_whose_job_is_taken_over_stops_and_leaves_the_run_to_its_new_owner(dataset: int):
    """A sweep started again takes over a run whose trainer still lives (`take_over`): that trainer
    stops at its next check with the reason, and ends neither the run nor the new owner's job, so
    one run never has two trainers writing its folder."""
    batch = label_oracle(dataset, 12, TeacherConfig("expert"), seed=0).batch_id
    proc, run_id, job = _start_training(dataset, batch)
    assert take_over(run_id)
    assert proc.wait(timeout=60) == 2
    assert f"error: run {run_id}'s job is held by another process now; stopped training it here" \
        in (proc.stderr.read() if proc.stderr else "")
    with db.session() as s:
        run = runstore.get_run(s, run_id)
        assert (run.status, run.error) == ("running", None)
        new = jobstore.get(s, job_id=run.job_id or 0)
        assert new.status == "running" and (new.worker_id or "").split(":")[1] == str(os.getpid())
        old = jobstore.get(s, job_id=row_id(job))
        assert (old.status, old.error) == ("failed", "taken over by a resumed sweep")


def test_a_sweep_worker_reports_no_time_for_a_run_that_had_ended_and_no_row_for_one_taken_over(dataset: int):
    """`execute_run`: a run that had ended before, whoever holds its job, trains nothing and comes
    back with its status (its wall time is not this start's: NaN, so no pace counts it); a run
    whose job another process holds is left untouched."""
    batch = label_oracle(dataset, 12, TeacherConfig("expert"), seed=0).batch_id
    spec = RunSpec.make(dataset_id=dataset, algo="bc", seed=0, batch_id=batch).to_json()
    ended, ended_elsewhere, lost = (create_local_run(spec) for _ in range(3))
    with db.session() as s:
        for run_id in (ended, ended_elsewhere):
            runstore.finish_run(s, run_id, "succeeded", summary={"steps": 1})
        for run_id in (ended_elsewhere, lost):  # the job another process took over
            job = jobstore.get(s, job_id=runstore.get_run(s, run_id).job_id or 0)
            jobstore.fail(s, job_id=row_id(job), worker_id=job.worker_id, error="taken over by a resumed sweep",
                          expected=True)
    for run_id in (ended, ended_elsewhere):
        row = execute_run(run_id)
        assert row is not None and row["status"] == "succeeded" and math.isnan(row["wall_s"])
    assert execute_run(lost) is None
    with db.session() as s:
        assert runstore.get_run(s, lost).status == "queued"


def test_a_held_job_of_a_silent_owner_elsewhere_fails_after_the_stale_interval(data_dir):
    """An owner on another host is judged by its heartbeat alone; one attempt, so it fails."""
    with db.session() as s:
        job_id = row_id(jobstore.hold(s, kind="train", payload={}, worker_id="other-host:1:train"))
        s.commit()
        assert jobstore.recover_stale(s, older_than_s=None) == []
        assert jobstore.recover_stale(s, older_than_s=3600) == []
        time.sleep(0.05)
        assert [j.id for j in jobstore.recover_stale(s, older_than_s=0.01)] == [job_id]
        job = jobstore.get(s, job_id=job_id)
        assert job.status == "failed"
        assert job.error == "worker other-host:1:train stopped heartbeating (attempt 1 of 1)"


def test_owner_gone_only_for_a_dead_process_on_this_host():
    import socket

    host = socket.gethostname()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    assert jobstore.owner_gone(f"{host}:{dead.pid}:x")
    assert not jobstore.owner_gone(jobstore.new_worker_id())  # this very process
    assert not jobstore.owner_gone(f"elsewhere-{host}:{dead.pid}:x")
    assert not jobstore.owner_gone("dead-worker") and not jobstore.owner_gone(None)
