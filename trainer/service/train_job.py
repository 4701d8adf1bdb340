"""Running a training run: from a `Run` row to a trained, evaluated policy and a final status.

Used in-process by `paws train` and by the worker's `train` job handler. A run resumes from its
folder's last checkpoint, so a worker killed mid-run leaves it recoverable: the job is re-queued
(`storage.jobs.recover_stale`), the next worker calls `execute` again and training continues from
the checkpoint; a job out of attempts fails and the run with it (`storage.runs.sync_with_job`).

An in-process run (`create_local_run`, `run_local`) is a job its process holds
(`storage.jobs.hold`: one attempt) and heartbeats, so when that process is killed the same
recovery fails the job and the run with the reason, instead of leaving the run `running`. A run
has one trainer: a process whose held job is no longer its own (taken over by a sweep started
again, or recovered as stale) stops training at its next check and leaves the run to its new owner
(`JobLost`).

The store out of reach for a while (PostgreSQL restarting) pauses a run rather than failing it:
every read and write of the run is tried again until the store is back (`outage.retrying`), and a
write first makes sure the job is still this process's (`Lease.ensure`), so a run whose job was
recovered by another worker during the outage stops there without writing a metric point twice.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import time
import traceback
import types
import typing
from collections.abc import Callable
from types import ModuleType
from typing import Any, Optional, TypeVar

from sqlmodel import Session

from storage import db
from storage import jobs as jobstore
from storage import runs as runstore
from storage.models import row_id
from storage.runspec import ALGO_NAMES, OPTIONS_FILE, RunSpec
from trainer.algos import algo_module
from trainer.learn.config import build, merge, to_dict
from trainer.learn.metrics import Cancelled, Tracker
from trainer.provenance import git_revision
from trainer.service.heartbeat import beating
from trainer.service.outage import note, retrying, unreachable

log = logging.getLogger(__name__)

# How often an in-process run heartbeats its held job: well inside any worker's stale interval.
HELD_HEARTBEAT_S = 1.0


class JobLost(RuntimeError):
    """The job this process held for the run it trains is no longer its own: another process took
    the run over (`take_over`) or a recovery judged this one gone. The run is not this process's
    to train or to end any more."""


T = TypeVar("T")


class Lease:
    """A running job this process holds: renewed by its heartbeat (`beat`, `renew`), lost once a
    heartbeat finds the job someone else's. `ensure`, called before each write made for the job,
    renews a lease not renewed for `fresh_s` (after an outage of the store, the first thing done),
    so nothing is written for a job another process recovered meanwhile: `JobLost` instead. Keep
    `fresh_s` well inside the stale interval after which workers recover a job."""

    def __init__(self, job_id: int, worker_id: Optional[str], fresh_s: float):
        self.job_id, self.worker_id, self.fresh_s = job_id, worker_id, fresh_s
        self.renewed = time.monotonic()
        self.lost = False

    def renew(self, progress: Optional[float] = None, message: Optional[str] = None) -> bool:
        with db.session() as s:
            ok = jobstore.heartbeat(s, job_id=self.job_id, worker_id=self.worker_id, progress=progress,
                                    message=message)
        if ok:
            self.renewed = time.monotonic()
        else:
            self.lost = True
        return ok

    def beat(self) -> None:
        """A heartbeat that waits out an outage of the store: the next one tries again."""
        note(self.renew, f"job {self.job_id}'s heartbeat")

    def owned(self) -> bool:
        return not self.lost

    def ensure(self, what: str) -> None:
        """Raises `JobLost` (naming `what`, the job's run) unless the job is still this process's."""
        if not self.lost and time.monotonic() - self.renewed > self.fresh_s:
            retrying(self.renew, what)
        if self.lost:
            raise JobLost(f"{what}'s job is held by another process now; stopped training it here")


def resolve(spec: dict[str, Any]) -> tuple[ModuleType, Any]:
    """The algorithm module and its typed Config: preset, then the options, then data and seed."""
    run = RunSpec.model_validate(spec)
    mod, fixed = algo_module(run.algo)
    opts = merge(merge(mod.PRESETS.get(run.preset, {}), fixed), run.options)
    opts = merge(opts, {"data": run.data.model_dump(exclude_none=True), "seed": run.seed})
    return mod, build(mod.Config, opts)


def create_local_run(spec: dict[str, Any]) -> int:
    """A run row for in-process training and the `train` job this process holds for it
    (`run_local` trains it); validates the spec and its label selection first (ValueError, or
    NotFound for what does not exist)."""
    _, cfg = resolve(spec)
    with db.session() as s:
        ds = runstore.check_selection(s, RunSpec.model_validate(spec))
        row = runstore.create_run(s, task=ds.task, algo=spec["algo"], seed=spec["seed"],
                                  dataset_id=row_id(ds), config=spec, git_revision=git_revision(),
                                  total_steps=cfg.steps)
        run_id = row_id(row)
        job = jobstore.hold(s, kind="train", payload={"run_id": run_id},
                            worker_id=jobstore.new_worker_id("train"))
        row.job_id = job.id
        s.add(row)
        return run_id


def take_over(run_id: int) -> bool:
    """Hold a fresh job for a run of `create_local_run` that has not ended and whose job this
    process does not hold, so that `run_local` resumes it (from its checkpoint) under a live owner:
    what a sweep started again does with the runs it had left running. The old job, if still
    running, is failed. Returns whether the run was taken over."""
    mine = jobstore.new_worker_id("x").rsplit(":", 1)[0] + ":"  # host:pid:
    with db.session() as s:
        row = runstore.get_run(s, run_id)
        old = None if row.job_id is None else jobstore.get(s, job_id=row.job_id)
        if row.status in runstore.FINAL or (old is not None and old.status == "running"
                                            and (old.worker_id or "").startswith(mine)):
            return False
        job = jobstore.hold(s, kind="train", payload={"run_id": run_id},
                            worker_id=jobstore.new_worker_id("train"))
        row.job_id = job.id
        s.add(row)
        s.commit()
        if old is not None and old.status == "running":
            jobstore.fail(s, job_id=row_id(old), worker_id=old.worker_id, error="taken over by a resumed sweep",
                          expected=True)
    return True


def run_local(run_id: int, *, progress: Optional[Callable[[int, int], None]] = None,
              echo: bool = False) -> str:
    """Train a run of `create_local_run` in this process, heartbeating its held job, and end the
    job with the run. Ctrl-C cancels both; returns the run's final status. Raises `JobLost`,
    leaving the run and both jobs as they are, once the held job is no longer this process's."""
    job = in_store(lambda s: jobstore.get(s, job_id=runstore.get_run(s, run_id).job_id or 0), f"run {run_id}")
    job_id, owner = row_id(job), job.worker_id
    lease = Lease(job_id, owner, fresh_s=3 * HELD_HEARTBEAT_S)
    retrying(lease.renew, f"run {run_id}")  # a job taken over before this process began is lost from the start
    try:
        with beating(lease.beat, HELD_HEARTBEAT_S):
            # the store lost in the middle of training: trained on from the checkpoint once it is back
            state = retrying(lambda: execute(run_id, progress=progress, echo=echo, lease=lease), f"run {run_id}")
    except JobLost:
        raise
    except KeyboardInterrupt:
        _finish(run_id, "cancelled", error="interrupted")
        with db.session() as s:
            jobstore.mark_cancelled(s, job_id=job_id, worker_id=owner)
        raise
    except Exception as e:  # a failure outside training (the store, the run folder): the run fails
        _finish(run_id, "failed", error=f"{type(e).__name__}: {e}")
        with db.session() as s:
            jobstore.fail(s, job_id=job_id, worker_id=owner, error=f"{type(e).__name__}: {e}")
        raise

    def end(s: Session) -> None:
        if state == "succeeded":
            jobstore.finish(s, job_id=job_id, worker_id=owner, result={"run_id": run_id, "status": state})
        elif state == "cancelled":
            jobstore.mark_cancelled(s, job_id=job_id, worker_id=owner)
        else:
            jobstore.fail(s, job_id=job_id, worker_id=owner,
                          error=runstore.get_run(s, run_id).error or "run failed")
    in_store(end, f"run {run_id}")
    return state


def in_store(fn: Callable[[Session], T], what: str, lease: Optional[Lease] = None) -> T:
    """`fn` in a session of its own, tried again while the store is out of reach; with a `lease`,
    only while the job is still this process's (`Lease.ensure`, else `JobLost`)."""
    def once() -> T:
        if lease is not None:
            lease.ensure(what)
        with db.session() as s:
            return fn(s)
    return retrying(once, what)


def options_schema() -> dict[str, Any]:
    """Each algorithm's typed Config described as `storage.runspec.check_options` reads it."""
    return {name: _schema_fields(algo_module(name)[0].Config) for name in ALGO_NAMES}


def write_options_schema() -> None:
    OPTIONS_FILE.write_text(json.dumps(options_schema(), indent=1, sort_keys=True) + "\n")


def _schema_fields(cls: type) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    return {f.name: _schema_field(hints[f.name]) for f in dataclasses.fields(cls)}


def _schema_field(tp: Any) -> dict[str, Any]:
    """The same reading of a type as `trainer.learn.config.build`'s coercion."""
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return {"fields": _schema_fields(tp)}
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is typing.Union or origin is types.UnionType:
        return {**_schema_field([a for a in args if a is not type(None)][0]), "nullable": type(None) in args}
    if origin is typing.Literal:
        return {"choices": list(args)}
    return {"type": {bool: "bool", int: "int", float: "float", str: "str"}.get(tp, "any")}


class StoreSink:
    """Tracker sink writing metric points to the store (and dropping redone ones on resume), each
    write made while the run's job is this process's (`lease`) and tried again through an outage
    of the store."""

    def __init__(self, run_id: int, lease: Optional[Lease] = None):
        self.run_id, self.lease = run_id, lease

    def __call__(self, step: int, values: dict[str, float]) -> None:
        tried = False

        def add(s: Session) -> None:
            nonlocal tried
            # a commit whose answer was lost with the connection may have been stored: not twice
            if tried and self._stored(s, step, values):
                return
            tried = True
            runstore.add_metrics(s, self.run_id, step, values)
        in_store(add, f"run {self.run_id}", self.lease)

    def _stored(self, s: Session, step: int, values: dict[str, float]) -> bool:
        have = {(m.key, m.value) for m in runstore.metrics(s, self.run_id, keys=list(values)) if m.step == step}
        return bool(values) and all((k, float(v)) in have for k, v in values.items())

    def truncate(self, step: int, keep: tuple[str, ...] = ()) -> None:
        in_store(lambda s: runstore.drop_metrics_after(s, self.run_id, step, keep), f"run {self.run_id}",
                 self.lease)


def execute(run_id: int, *, should_stop: Optional[Callable[[], bool]] = None,
            progress: Optional[Callable[[int, int], None]] = None, echo: bool = False,
            lease: Optional[Lease] = None) -> str:
    """Train run `run_id` to its end; returns the final status (succeeded, failed or cancelled).
    `lease` is the run's job as this process holds it: asked at each of training's checks, and
    before each write, whether it is still this process's; when not, `JobLost` is raised there and
    the run is left to its new owner. A run that has ended is not trained again, whoever holds its
    job: its status comes back. Through an outage of the store the run waits (`in_store`)."""
    what = f"run {run_id}"

    def start(s: Session) -> tuple[Optional[str], dict[str, Any], Any]:
        row = runstore.get_run(s, run_id)
        if row.status in runstore.FINAL:
            return row.status, {}, None
        if lease is not None and not lease.owned():
            raise JobLost(f"run {run_id}'s job is held by another process")
        runstore.mark_running(s, run_id, git_revision=git_revision())
        return None, json.loads(row.config_json), runstore.run_folder(row)

    ended, spec, folder = in_store(start, what)  # (a run that ended comes back whoever holds its job)
    if ended is not None:
        return ended
    try:
        mod, cfg = resolve(spec)
        runstore.write_json(folder / "config.json", {"algo": spec["algo"], "preset": spec.get("preset"),
                                                     "config": to_dict(cfg)})
        runstore.write_json(folder / "provenance.json", {"git_revision": git_revision()})
    except Exception as e:  # noqa: BLE001 - a bad spec fails the run with the reason
        return _finish(run_id, "failed", error=f"invalid run options: {e}", lease=lease)

    def stop() -> bool:
        if lease is not None:
            lease.ensure(what)
        if should_stop is not None and should_stop():
            return True
        return in_store(lambda s: runstore.cancel_requested(s, run_id), what)

    def on_progress(step: int, total: int) -> None:
        in_store(lambda s: runstore.set_progress(s, run_id, step, total), what, lease)
        if progress is not None:
            progress(step, total)

    tracker = Tracker(folder, sink=StoreSink(run_id, lease), should_stop=stop, progress=on_progress,
                      echo=echo)
    try:
        result = mod.train(cfg, tracker)
    except Cancelled:
        return _finish(run_id, "cancelled", lease=lease)
    except JobLost:
        raise
    except Exception as e:  # recorded on the run
        if unreachable(e):  # not the run's fault: the caller trains it again once the store is back
            raise
        log.error("run %s failed:\n%s", run_id, traceback.format_exc())
        return _finish(run_id, "failed", error=f"{type(e).__name__}: {e}", lease=lease)
    runstore.write_json(folder / "summary.json", result.summary)
    return _finish(run_id, "succeeded", summary=result.summary, lease=lease)


def _finish(run_id: int, status: str, summary: Optional[dict] = None,
            error: Optional[str] = None, lease: Optional[Lease] = None) -> str:
    in_store(lambda s: runstore.finish_run(s, run_id, status, summary=_finite(summary), error=error),
             f"run {run_id}", lease)
    return status


def _finite(summary: Optional[dict]) -> Optional[dict]:
    if summary is None:
        return None
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in summary.items()}


def train_in_process(spec: dict[str, Any], echo: bool = True,
                     progress: Optional[Callable[[int, int], None]] = None) -> tuple[int, str]:
    """`paws train`: create a run and train it here; returns (run id, final status)."""
    run_id = create_local_run(spec)
    return run_id, run_local(run_id, progress=progress, echo=echo)
