"""A generic job queue in the store: render and training work claimed by trainer workers.

States: queued -> running -> succeeded | failed | cancelled. A running job carries its worker's
id (`host:pid:tag`, `worker_id`) and a heartbeat; `recover_stale` puts the job of a worker that
stopped heartbeating, or whose process on this host is gone, back in the queue (or fails it after
`max_attempts`), so nothing stays "running" forever. Work a process does itself (`paws train`)
is a job it `hold`s: running from the start, one attempt, so its death fails the job with the
reason instead of handing the work to a worker.

`claim` is one UPDATE ... WHERE id = (SELECT ... FOR UPDATE SKIP LOCKED) AND status = 'queued'
RETURNING: SQLite runs a write statement under its single write lock (and has no FOR UPDATE);
PostgreSQL locks the job row, passing over rows other claimers hold, and re-checks the status of
a row updated meanwhile. Either way two workers can never claim the same job.
"""

from __future__ import annotations

import json
import logging
import os
import socket
import uuid
from collections.abc import Iterable, Sequence
from datetime import datetime, timedelta
from typing import Any, Optional

from sqlalchemy import ColumnElement, update
from sqlmodel import Session, col, select

from storage.models import Job, utcnow

log = logging.getLogger(__name__)

STATUSES = ("queued", "running", "succeeded", "failed", "cancelled")
FINISHED = ("succeeded", "failed", "cancelled")


class JobNotFound(LookupError):
    pass


def _now() -> datetime:
    return utcnow()


def new_worker_id(tag: str = "") -> str:
    """This process's id as a job owner: `host:pid:tag` (a random tag by default)."""
    return f"{socket.gethostname()}:{os.getpid()}:{tag or uuid.uuid4().hex[:6]}"


def owner_gone(worker_id: Optional[str]) -> bool:
    """Whether `worker_id` names a process on this host that no longer exists. An owner on
    another host, or an id of another form, is never known to be gone (its heartbeat tells)."""
    host, _, rest = (worker_id or "").partition(":")
    pid = rest.partition(":")[0]
    if host != socket.gethostname() or not pid.isdigit():
        return False
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return True
    except (PermissionError, OverflowError):  # someone else's process, or no pid at all
        return False
    return False


def enqueue(s: Session, *, kind: str, payload: dict[str, Any], max_attempts: int = 3) -> Job:
    job = Job(kind=kind, payload_json=json.dumps(payload, sort_keys=True), max_attempts=max_attempts,
              created_at=_now())
    s.add(job)
    s.commit()
    s.refresh(job)
    log.info("queued %s job %s", kind, job.id)
    return job


def hold(s: Session, *, kind: str, payload: dict[str, Any], worker_id: str) -> Job:
    """A job run by the process that makes it: running at once, owned by `worker_id`, with one
    attempt, so no worker ever claims it and recovery fails it when its owner dies."""
    now = _now()
    job = Job(kind=kind, payload_json=json.dumps(payload, sort_keys=True), status="running",
              worker_id=worker_id, attempts=1, max_attempts=1, created_at=now, claimed_at=now,
              heartbeat_at=now)
    s.add(job)
    s.flush()
    log.info("%s holds %s job %s", worker_id, kind, job.id)
    return job


def get(s: Session, *, job_id: int) -> Job:
    job = s.get(Job, job_id)
    if job is None:
        raise JobNotFound(f"no job with id {job_id}")
    return job


def list_jobs(s: Session, *, kind: Optional[str] = None, status: Optional[str] = None,
              limit: int = 100) -> list[Job]:
    q = select(Job).order_by(col(Job.id).desc()).limit(limit)
    if kind is not None:
        q = q.where(Job.kind == kind)
    if status is not None:
        q = q.where(Job.status == status)
    return list(s.exec(q))


def claim(s: Session, *, kinds: Sequence[str], worker_id: str) -> Optional[Job]:
    """Atomically take the oldest queued job of one of `kinds`, or None."""
    now = _now()
    oldest = (select(Job.id).where(Job.status == "queued", col(Job.kind).in_(list(kinds)))
              .order_by(col(Job.id)).limit(1).with_for_update(skip_locked=True).scalar_subquery())
    stmt = (update(Job).where(col(Job.id) == oldest, col(Job.status) == "queued")
            .values(status="running", worker_id=worker_id, claimed_at=now, heartbeat_at=now,
                    attempts=Job.attempts + 1)
            .returning(col(Job.id)))
    row = s.execute(stmt).first()
    s.commit()
    if row is None:
        return None
    job = get(s, job_id=row[0])
    s.refresh(job)
    log.info("worker %s claimed %s job %s", worker_id, job.kind, job.id)
    return job


def _owned(job_id: int, worker_id: Optional[str]) -> list[ColumnElement[bool]]:
    cond = [col(Job.id) == job_id, col(Job.status) == "running"]
    if worker_id is not None:
        cond.append(col(Job.worker_id) == worker_id)
    return cond


def heartbeat(s: Session, *, job_id: int, worker_id: Optional[str] = None,
              progress: Optional[float] = None, message: Optional[str] = None) -> bool:
    """Record that the job is alive (and its progress). False if the job is no longer ours."""
    values: dict[str, Any] = {"heartbeat_at": _now()}
    if progress is not None:
        values["progress"] = float(progress)
    if message is not None:
        values["message"] = message
    n = s.exec(update(Job).where(*_owned(job_id, worker_id)).values(**values)).rowcount
    s.commit()
    return n == 1


def heartbeat_all(s: Session, job_ids: Iterable[int]) -> int:
    """Record that every running job of `job_ids` is alive, in one statement and one commit;
    how many were running."""
    ids = list(job_ids)
    if not ids:
        return 0
    n = s.exec(update(Job).where(col(Job.id).in_(ids), col(Job.status) == "running")
               .values(heartbeat_at=_now())).rowcount
    s.commit()
    return n


def _end(s: Session, job_id: int, worker_id: Optional[str], **values: Any) -> bool:
    n = s.exec(update(Job).where(*_owned(job_id, worker_id))
               .values(finished_at=_now(), heartbeat_at=_now(), **values)).rowcount
    s.commit()
    return n == 1


def finish(s: Session, *, job_id: int, worker_id: Optional[str] = None,
           result: Optional[dict[str, Any]] = None) -> bool:
    return _end(s, job_id, worker_id, status="succeeded", progress=1.0,
                result_json=None if result is None else json.dumps(result, sort_keys=True))


def fail(s: Session, *, job_id: int, error: str, worker_id: Optional[str] = None, expected: bool = False) -> bool:
    """End a job as failed with `error`; logged as a warning unless the caller `expected` it (a
    job superseded by design, e.g. taken over by a resumed sweep)."""
    log.log(logging.DEBUG if expected else logging.WARNING, "job %s failed: %s", job_id, error)
    return _end(s, job_id, worker_id, status="failed", error=error[:4000])


def mark_cancelled(s: Session, *, job_id: int, worker_id: Optional[str] = None) -> bool:
    """A running job's handler stopped because cancellation was requested."""
    return _end(s, job_id, worker_id, status="cancelled")


def release(s: Session, *, job_id: int, worker_id: Optional[str] = None) -> bool:
    """Put a running job back in the queue (its worker is shutting down cleanly)."""
    n = s.exec(update(Job).where(*_owned(job_id, worker_id))
               .values(status="queued", worker_id=None, claimed_at=None,
                       attempts=Job.attempts - 1)).rowcount
    s.commit()
    return n == 1


def request_cancel(s: Session, *, job_id: int) -> Job:
    """Cancel a queued job now; ask a running one to stop (its handler polls `cancelled()`)."""
    job = get(s, job_id=job_id)
    if job.status == "queued":
        s.execute(update(Job).where(col(Job.id) == job_id, col(Job.status) == "queued")
                  .values(status="cancelled", cancel_requested=True, finished_at=_now()))
    elif job.status == "running":
        s.execute(update(Job).where(col(Job.id) == job_id).values(cancel_requested=True))
    s.commit()
    s.refresh(job)
    return job


def cancel_requested(s: Session, *, job_id: int) -> bool:
    return bool(s.exec(select(Job.cancel_requested).where(Job.id == job_id)).first())


def recover_stale(s: Session, *, older_than_s: Optional[float],
                  job_ids: Optional[Sequence[int]] = None) -> list[Job]:
    """Running jobs whose worker has not heartbeaten for `older_than_s` (None: never by time), or
    whose owner process on this host is gone (`owner_gone`): re-queued, or failed when out of
    attempts (or cancelled when cancellation was asked). `job_ids` limits it to those jobs.
    Returns the jobs touched."""
    now = _now()
    q = select(Job).where(Job.status == "running")
    if job_ids is not None:
        q = q.where(col(Job.id).in_(list(job_ids)))
    cutoff = None if older_than_s is None else now - timedelta(seconds=older_than_s)
    touched = []
    for job in list(s.exec(q)):
        base = [col(Job.id) == job.id, col(Job.status) == "running", col(Job.worker_id) == job.worker_id]
        if owner_gone(job.worker_id):
            why = "exited without finishing"
        elif cutoff is not None and job.heartbeat_at is not None and job.heartbeat_at < cutoff:
            why = "stopped heartbeating"
            base.append(col(Job.heartbeat_at) < cutoff)  # not if it beat meanwhile
        else:
            continue
        if job.cancel_requested:
            values: dict[str, Any] = {"status": "cancelled", "finished_at": now}
        elif job.attempts >= job.max_attempts:
            values = {"status": "failed", "finished_at": now,
                      "error": f"worker {job.worker_id} {why} (attempt {job.attempts} of {job.max_attempts})"}
        else:
            values = {"status": "queued", "worker_id": None, "claimed_at": None}
        if s.exec(update(Job).where(*base).values(**values)).rowcount == 1:
            touched.append(job)
            log.warning("job %s of worker %s %s: now %s", job.id, job.worker_id, why, values["status"])
    s.commit()
    for job in touched:
        s.refresh(job)
    return touched
