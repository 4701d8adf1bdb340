"""`paws worker`: claim queued jobs from the store and run them, one at a time.

A handler is `handler(job, ctx) -> None`, registered by kind in `HANDLERS`:

    HANDLERS["render"] = render_handler

- `job` is the claimed `storage.jobs.Job` (`job.payload` is its JSON arguments as a dict);
- `ctx.heartbeat(progress=None, message=None)` records progress (0..1) and a short message;
  a background thread heartbeats anyway, so a slow step never looks like a dead worker;
- `ctx.cancelled()` is true once someone asked to cancel: stop early and return (or raise
  `Cancelled`); the job then ends as `cancelled`;
- `ctx.owned()` is false once the job is no longer this worker's (re-queued as stale while its
  heartbeat stalled): a handler that raises `train_job.JobLost` then leaves the job to its new
  owner, ending nothing;
- return normally to succeed (`ctx.result` may hold a JSON-able summary); raise to fail (the
  message is stored on the job).

Jobs of a worker that died (no heartbeat for `stale_s`, `paws worker --stale`) are re-queued by
any live worker, continuously, also while it runs a job of its own. Render processes die with
their worker (`trainer.sim.render.die_with_parent`).

The store out of reach (PostgreSQL crashed or restarting) stops no worker: claiming, recovering
and heartbeating wait and try again with a bounded backoff (`trainer.service.outage`), a training
job waits where it is and trains on, and a job of another kind that failed on the outage goes back
to the queue rather than failing. A job whose heartbeats lapsed for longer than `stale_s` during
the outage may be recovered by a worker first: its old worker then stops it before writing
anything more for it (`train_job.Lease`), and the new one resumes it from its checkpoint.
"""

from __future__ import annotations

import json
import logging
import threading
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Optional

from sqlmodel import Session

from storage import db
from storage import jobs as jobstore
from storage import labels as labelstore
from storage import runs as runstore
from storage import videos as videostore
from storage.faults import causes
from storage.jobs import Job
from storage.models import row_id
from trainer.labelling.active import fill_pending
from trainer.labelling.clips import render_batch
from trainer.labelling.gold import fill_gold_pending
from trainer.learn.metrics import Cancelled
from trainer.service import train_job
from trainer.service.heartbeat import beating
from trainer.service.outage import note, retrying, unreachable
from trainer.service.train_job import Lease, in_store
from trainer.service.videos import render_run_videos

log = logging.getLogger(__name__)


@dataclass
class JobContext:
    job_id: int
    worker_id: str
    lease: Lease
    result: Optional[dict[str, Any]] = None
    _cancelled: bool = field(default=False, repr=False)

    def heartbeat(self, progress: Optional[float] = None, message: Optional[str] = None) -> None:
        note(lambda: self.lease.renew(progress, message), f"job {self.job_id}'s heartbeat")

    def owned(self) -> bool:
        return self.lease.owned()

    def cancelled(self) -> bool:
        if not self._cancelled:
            self._cancelled = in_store(lambda s: jobstore.cancel_requested(s, job_id=self.job_id),
                                       f"job {self.job_id}")
        return self._cancelled


Handler = Callable[[Job, JobContext], None]


def render_handler(job: Job, ctx: JobContext) -> None:
    """payload: {"batch_id": int, "workers": int | null, "retry_failed": bool}."""
    p = job.payload
    ctx.result = render_batch(int(p["batch_id"]), workers=p.get("workers"),
                              retry_failed=bool(p.get("retry_failed", False)),
                              progress=lambda done, total: ctx.heartbeat(done / max(total, 1),
                                                                         f"{done}/{total} clips"),
                              should_stop=ctx.cancelled)
    if ctx.cancelled():
        raise Cancelled()
    if ctx.result["failed"]:
        raise RuntimeError(f"{ctx.result['failed']} of {ctx.result['total']} clips failed; "
                           f"first error: {ctx.result['first_error']}")


def train_handler(job: Job, ctx: JobContext) -> None:
    """The worker's `train` handler: payload {"run_id": int}."""
    run_id = int(job.payload["run_id"])
    # the store lost in the middle of training: trained on from the checkpoint once it is back
    state = retrying(lambda: train_job.execute(
        run_id, should_stop=ctx.cancelled, lease=ctx.lease,
        progress=lambda step, total: ctx.heartbeat(step / max(total, 1), f"step {step}/{total}")),
        f"run {run_id}")
    row = in_store(lambda s: runstore.get_run(s, run_id), f"run {run_id}")
    ctx.result = {"run_id": run_id, "status": state, "summary": json.loads(row.summary_json or "null")}
    if state == "cancelled":
        raise Cancelled()
    if state == "failed":
        raise RuntimeError(row.error or "run failed")
    if job.payload.get("videos"):  # a comparison's run: its policy filmed next (`storage.videos`)
        with db.session() as s:
            videostore.queue_videos(s, row, int(job.payload["videos"]))


def video_handler(job: Job, ctx: JobContext) -> None:
    """payload: {"run_id": int, "episodes": int}: film a succeeded run's policy (`trainer.service.videos`)."""
    videos = render_run_videos(int(job.payload["run_id"]), int(job.payload["episodes"]), should_stop=ctx.cancelled,
                               progress=lambda done, total: ctx.heartbeat(done / total, f"{done}/{total} episodes"))
    ctx.result = {"run_id": int(job.payload["run_id"]), "videos": len(videos),
                  "succeeded": sum(v["success"] for v in videos)}


def select_handler(job: Job, ctx: JobContext) -> None:
    """payload: {"batch_id": int}: choose a pending batch's pairs (`trainer.labelling.active`)."""
    ctx.result = fill_pending(int(job.payload["batch_id"]),
                              progress=lambda done, total: ctx.heartbeat(done / max(total, 1),
                                                                         f"{done}/{total} ensemble members"))


def gold_handler(job: Job, ctx: JobContext) -> None:
    """payload: {"batch_id": int}: draw a pending batch's pairs with its gold pairs (`trainer.labelling.gold`)."""
    ctx.result = fill_gold_pending(int(job.payload["batch_id"]))


HANDLERS: dict[str, Handler] = {
    "render": render_handler,
    "train": train_handler,
    "select": select_handler,
    "gold": gold_handler,
    "video": video_handler,
}


def run_job(job: Job, worker_id: str, heartbeat_s: float = 10.0) -> str:
    """Run one claimed job to its end state; returns that state, or "lost" for a job that stopped
    being this worker's while it ran (left as its new owner has it), or "released" for one that
    failed on an outage of the store (back in the queue)."""
    job_id = row_id(job)
    # a write for the job waits for a heartbeat of its own when the last one is older than two beats
    ctx = JobContext(job_id, worker_id, Lease(job_id, worker_id, fresh_s=2 * heartbeat_s))
    handler = HANDLERS.get(job.kind)
    what = f"job {job_id}"
    try:
        with beating(ctx.lease.beat, heartbeat_s):
            if handler is None:
                raise RuntimeError(f"no handler for job kind {job.kind!r}; known: {', '.join(HANDLERS)}")
            handler(job, ctx)
    except Cancelled:
        in_store(lambda s: jobstore.mark_cancelled(s, job_id=job_id, worker_id=worker_id), what)
        return "cancelled"
    except train_job.JobLost as e:  # its new owner ends it
        log.warning("job %s: %s", job.id, e)
        return "lost"
    except KeyboardInterrupt:
        with db.session() as s:  # leave it for the next worker rather than failing it
            jobstore.release(s, job_id=job_id, worker_id=worker_id)
        raise
    except Exception as e:  # noqa: BLE001 - recorded on the job
        if unreachable(e):  # not the job's fault: it runs again once the store is back
            log.warning("job %s stopped on an outage of the label store; back in the queue", job.id)
            in_store(lambda s: jobstore.release(s, job_id=job_id, worker_id=worker_id), what)
            return "released"
        log.error("job %s failed:\n%s", job.id, traceback.format_exc())
        error = f"{type(e).__name__}: {e}"
        in_store(lambda s: jobstore.fail(s, job_id=job_id, worker_id=worker_id, error=error), what)
        return "failed"
    in_store(lambda s: jobstore.finish(s, job_id=job_id, worker_id=worker_id, result=ctx.result), what)
    return "succeeded"


BATCH_JOBS = ("select", "gold")
"""Job kinds that fill a pending batch (payload `batch_id`)."""


def recover(s: Session, stale_s: float) -> list[Job]:
    """`jobstore.recover_stale`, and a pending batch whose filling job will not run again (its
    worker died on the last attempt, or it was cancelled) is failed with the job's reason, so it
    does not stay `pending` with nobody filling it."""
    touched = jobstore.recover_stale(s, older_than_s=stale_s)
    for job in touched:
        if job.kind in BATCH_JOBS and job.status in ("failed", "cancelled"):
            labelstore.fail_batch(s, batch_id=int(job.payload["batch_id"]),
                                  error=job.error or f"its {job.kind} job was {job.status}")
    return touched


def run_worker(kinds: Optional[list[str]] = None, worker_id: Optional[str] = None,
               poll_s: float = 1.0, stale_s: float = 60.0, once: bool = False,
               stop: Optional[threading.Event] = None) -> int:
    """Claim and run jobs until stopped (or, with `once`, until the queue is empty).

    Returns how many jobs ran.
    """
    kinds = kinds or list(HANDLERS)
    worker_id = worker_id or jobstore.new_worker_id()
    stop = stop or threading.Event()
    log.info("worker %s serving %s", worker_id, ", ".join(kinds))
    ran = 0
    # Other workers' dead jobs are recovered all along, also while this one runs a long job.
    done = threading.Event()
    recovery = threading.Thread(target=_recover_while, args=(stale_s, done), daemon=True)
    recovery.start()

    def next_job() -> Optional[Job]:
        with db.session() as s:
            recover(s, stale_s)
            return jobstore.claim(s, kinds=kinds, worker_id=worker_id)

    try:
        while not stop.is_set():
            try:  # an outage of the store is waited out here, however long
                job = retrying(next_job, f"worker {worker_id}", stop=stop)
            except Exception as e:
                if stop.is_set() and unreachable(e):
                    break
                raise
            if job is None:
                if once:
                    break
                stop.wait(poll_s)
                continue
            state = run_job(job, worker_id, heartbeat_s=max(0.1, stale_s / 6))
            log.info("job %s (%s) %s", job.id, job.kind, state)
            ran += 1
    finally:
        done.set()
        recovery.join(timeout=5)
    return ran


def _recover_while(stale_s: float, done: threading.Event) -> None:
    def once() -> None:
        with db.session() as s:
            recover(s, stale_s)

    while not done.wait(max(0.5, stale_s / 4)):
        try:
            note(once, "recovering stale jobs")
        except Exception:
            log.exception("recovering stale jobs failed")


def main_loop(kinds: Optional[list[str]] = None, poll_s: float = 1.0, stale_s: float = 60.0) -> None:
    """The `paws worker` entry point: runs until Ctrl-C (or SIGTERM, which the CLI turns into one).
    An interrupt that lands inside a database call can come out as the driver's error about the
    connection it cut short; that is a stop too, not a failure."""
    try:
        run_worker(kinds, poll_s=poll_s, stale_s=stale_s)
    except KeyboardInterrupt:
        log.info("worker stopped")
    except Exception as e:
        if not interrupted(e):
            raise
        log.info("worker stopped (%s while stopping)", type(e).__name__)


def interrupted(e: BaseException) -> bool:
    """Whether `e` was raised while a KeyboardInterrupt was being handled (anywhere in its chain)."""
    return any(isinstance(c, KeyboardInterrupt) for c in causes(e))
