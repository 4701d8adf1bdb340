"""A generic job queue in the store: render and training work claimed by trainer workers.

States: queued -> running -> succeeded | failed | cancelled. A running job carries its worker's
id and a heartbeat; `recover_stale` puts the job of a worker that stopped heartbeating back in the
queue (or fails it after `max_attempts`), so nothing stays "running" forever.

`claim` is one UPDATE ... WHERE id = (SELECT ...) AND status = 'queued' RETURNING: SQLite runs a
write statement under its single write lock, so two workers can never claim the same job.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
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


def enqueue(s: Session, *, kind: str, payload: dict[str, Any], max_attempts: int = 3) -> Job:
    job = Job(kind=kind, payload_json=json.dumps(payload, sort_keys=True), max_attempts=max_attempts,
              created_at=_now())
    s.add(job)
    s.commit()
    s.refresh(job)
    log.info("queued %s job %s", kind, job.id)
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
              .order_by(col(Job.id)).limit(1).scalar_subquery())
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


def _end(s: Session, job_id: int, worker_id: Optional[str], **values: Any) -> bool:
    n = s.exec(update(Job).where(*_owned(job_id, worker_id))
               .values(finished_at=_now(), heartbeat_at=_now(), **values)).rowcount
    s.commit()
    return n == 1


def finish(s: Session, *, job_id: int, worker_id: Optional[str] = None,
           result: Optional[dict[str, Any]] = None) -> bool:
    return _end(s, job_id, worker_id, status="succeeded", progress=1.0,
                result_json=None if result is None else json.dumps(result, sort_keys=True))


def fail(s: Session, *, job_id: int, error: str, worker_id: Optional[str] = None) -> bool:
    log.warning("job %s failed: %s", job_id, error)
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


def recover_stale(s: Session, *, older_than_s: float) -> list[Job]:
    """Jobs whose worker has not heartbeaten for `older_than_s`: re-queued, or failed when out of
    attempts (or cancelled when cancellation was asked). Returns the jobs touched."""
    cutoff = _now() - timedelta(seconds=older_than_s)
    stale = list(s.exec(select(Job).where(Job.status == "running", col(Job.heartbeat_at) < cutoff)))
    for job in stale:
        base = [col(Job.id) == job.id, col(Job.status) == "running", col(Job.heartbeat_at) < cutoff]
        if job.cancel_requested:
            values: dict[str, Any] = {"status": "cancelled", "finished_at": _now()}
        elif job.attempts >= job.max_attempts:
            values = {"status": "failed", "finished_at": _now(),
                      "error": f"worker {job.worker_id} stopped heartbeating "
                               f"(attempt {job.attempts} of {job.max_attempts})"}
        else:
            values = {"status": "queued", "worker_id": None, "claimed_at": None}
        s.execute(update(Job).where(*base).values(**values))
        log.warning("job %s of worker %s was stale: now %s", job.id, job.worker_id, values["status"])
    s.commit()
    for job in stale:
        s.refresh(job)
    return stale
