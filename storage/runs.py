"""Training runs and their metrics.

A run is named `{task}__{algo}__s{seed}__{timestamp}` (docs/concepts.md) and owns a folder
`runs/<name>/` under the data folder holding `config.json` (the resolved config), `provenance.json`
(the git revision), `checkpoints/` and `metrics.jsonl`: enough to rebuild and re-evaluate the
policy. The store holds the run's status and every metric point, so the dashboard can follow a run
live. Status: queued -> running -> succeeded | failed | cancelled.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Iterable
from datetime import datetime
from pathlib import Path
from typing import Any, Optional

from sqlalchemy import delete
from sqlalchemy import select as sa_select
from sqlmodel import Session, col, func, select

from storage import jobs, paths
from storage import labels as labelstore
from storage.datasets import get_dataset
from storage.errors import InputError
from storage.models import Batch, Comparison, Dataset, Label, Labeller, Metric, Run, row_id, utcnow
from storage.quality import labeller_filter
from storage.runspec import RunSpec

log = logging.getLogger(__name__)

STATUSES = ("queued", "running", "succeeded", "failed", "cancelled")
FINAL = ("succeeded", "failed", "cancelled")


class RunNotFound(LookupError):
    pass


def check_selection(s: Session, spec: RunSpec) -> Dataset:
    """The run's dataset, once its label selection names what exists: the batch is one of the
    dataset's (NotFound, ValueError) and the labeller is known (NotFound)."""
    data = spec.data
    ds = get_dataset(s, data.dataset_id)
    for batch_id in ([data.batch_id] if data.batch_id is not None else []) + (data.batch_ids or []):
        if labelstore.get_batch(s, batch_id).dataset_id != ds.id:
            raise InputError(f"batch {batch_id} is not a batch of dataset {ds.id}")
    if data.labeller is not None and s.exec(
            select(Labeller).where(Labeller.name == data.labeller)).first() is None:
        raise labelstore.NotFound(f"no labeller named {data.labeller!r}")
    if data.min_gold_accuracy is not None:
        labeller_record(s, spec)  # refuses a threshold that no labeller reaches
    return ds


def labeller_record(s: Session, spec: RunSpec) -> Optional[dict[str, Any]]:
    """With a gold-accuracy threshold: the labellers the run keeps and drops, with their gold
    accuracy (None without a threshold); ValueError when it keeps no label."""
    data = spec.data
    if data.min_gold_accuracy is None:
        return None
    rows = labelstore.selected_label_rows(s, dataset_id=data.dataset_id, batch_id=data.batch_id,
                                          batch_ids=data.batch_ids, labeller=data.labeller,
                                          labeller_kind=data.labeller_kind)
    kept, record = labeller_filter(rows, data.min_gold_accuracy)
    if not kept:
        measured = ", ".join(f"{who} {'not measured' if a is None else f'{a:.2f}'}" for who, a in record["dropped"].items())
        raise InputError(f"no labeller reaches gold accuracy {data.min_gold_accuracy} on the selected labels"
                         f" ({measured or 'no labels'})")
    return record


def run_name(task: str, algo: str, seed: int, when: datetime) -> str:
    return f"{task}__{algo}__s{seed}__{when:%Y%m%d-%H%M%S-%f}"


def run_folder(run: Run) -> Path:
    return paths.data_dir() / run.folder


def create_run(s: Session, *, task: str, algo: str, seed: int, dataset_id: int,
               config: dict[str, Any], git_revision: Optional[str] = None,
               total_steps: Optional[int] = None) -> Run:
    """A queued run, its folder with the given config, and (if known) the code revision."""
    now = utcnow()
    name = run_name(task, algo, seed, now)
    folder = paths.runs_dir() / name
    folder.mkdir(parents=True)
    (folder / "checkpoints").mkdir()
    write_json(folder / "config.json", config)
    gated = (config.get("data") or {}).get("min_gold_accuracy") is not None
    record = labeller_record(s, RunSpec.model_validate(config)) if gated else None
    if record is not None:  # which labellers' labels the run learns from, and why
        write_json(folder / "labellers.json", record)
        log.info("run %s: labellers kept %s, dropped %s (gold accuracy >= %s)", name, sorted(record["kept"]),
                 sorted(record["dropped"]), record["min_gold_accuracy"])
    write_json(folder / "provenance.json", {"git_revision": git_revision,
                                            "created_at": now.isoformat()})
    row = Run(name=name, task=task, algo=algo, seed=seed, dataset_id=dataset_id,
              config_json=json.dumps(config, sort_keys=True), git_revision=git_revision,
              folder=str(folder.relative_to(paths.data_dir())), total_steps=total_steps,
              created_at=now)
    s.add(row)
    s.flush()
    log.info("created run %s (%s)", row.id, name)
    return row


def write_json(path: Path, obj: Any) -> None:
    tmp = path.with_suffix(path.suffix + ".part")
    tmp.write_text(json.dumps(obj, indent=2, sort_keys=True, default=str))
    os.replace(tmp, path)


def get_run(s: Session, run_id: int) -> Run:
    row = s.get(Run, run_id)
    if row is None:
        raise RunNotFound(f"no run with id {run_id}")
    return row


def job_ids(s: Session, run_ids: Iterable[int]) -> list[int]:
    """The jobs of the runs `run_ids` that have one, in one query."""
    ids = list(run_ids)
    if not ids:
        return []
    return [j for j in s.exec(select(Run.job_id).where(col(Run.id).in_(ids))) if j is not None]


def list_runs(s: Session, *, dataset_id: Optional[int] = None, status: Optional[str] = None,
              limit: int = 200) -> list[Run]:
    q = select(Run).order_by(col(Run.id).desc()).limit(limit)
    if dataset_id is not None:
        q = q.where(Run.dataset_id == dataset_id)
    if status is not None:
        q = q.where(Run.status == status)
    return list(s.exec(q))


def mark_running(s: Session, run_id: int, *, git_revision: Optional[str] = None) -> Run:
    row = get_run(s, run_id)
    row.status = "running"
    row.started_at = row.started_at or utcnow()
    row.error = None
    if git_revision:
        row.git_revision = git_revision
    s.add(row)
    s.flush()
    return row


def set_progress(s: Session, run_id: int, step: int, total_steps: Optional[int] = None) -> None:
    row = get_run(s, run_id)
    row.step = step
    if total_steps is not None:
        row.total_steps = total_steps
    s.add(row)


def finish_run(s: Session, run_id: int, status: str, *, summary: Optional[dict[str, Any]] = None,
               error: Optional[str] = None) -> Run:
    if status not in FINAL:
        raise ValueError(f"a run finishes as one of {', '.join(FINAL)}, not {status!r}")
    row = get_run(s, run_id)
    row.status = status
    row.finished_at = utcnow()
    row.error = error
    if summary is not None:
        row.summary_json = json.dumps(summary, sort_keys=True)
    s.add(row)
    s.flush()
    return row


def request_cancel(s: Session, run_id: int) -> Run:
    """Ask a run to stop; a queued run is cancelled at once, a running one at its next check."""
    row = get_run(s, run_id)
    if row.status in FINAL:
        return row
    row.cancel_requested = True
    if row.status == "queued":
        row.status = "cancelled"
        row.finished_at = utcnow()
    s.add(row)
    s.flush()
    return row


def cancel_requested(s: Session, run_id: int) -> bool:
    return bool(get_run(s, run_id).cancel_requested)


def add_metrics(s: Session, run_id: int, step: int, values: dict[str, float]) -> None:
    s.add_all(Metric(run_id=run_id, step=int(step), key=k, value=float(v))
              for k, v in values.items())


def drop_metrics_after(s: Session, run_id: int, step: int, keep: tuple[str, ...] = ()) -> None:
    """Forget points logged after `step` (a resumed run logs them again from its checkpoint),
    except keys starting with a prefix in `keep`."""
    q = delete(Metric).where(col(Metric.run_id) == run_id, col(Metric.step) > step)
    for prefix in keep:
        q = q.where(col(Metric.key).not_like(prefix + "%"))
    s.execute(q)


def metrics(s: Session, run_id: int, *, keys: Optional[Iterable[str]] = None,
            after_id: int = 0) -> list[Metric]:
    """A run's metric points in insertion order; `after_id` returns only newer ones (live updates)."""
    q = (select(Metric).where(Metric.run_id == run_id, col(Metric.id) > after_id)
         .order_by(col(Metric.id)))
    if keys is not None:
        q = q.where(col(Metric.key).in_(list(keys)))
    return list(s.exec(q))


def describe(row: Run) -> dict[str, Any]:
    return {
        "id": row.id, "name": row.name, "task": row.task, "algo": row.algo, "seed": row.seed,
        "dataset_id": row.dataset_id, "status": row.status, "step": row.step,
        "total_steps": row.total_steps, "config": json.loads(row.config_json),
        "summary": json.loads(row.summary_json) if row.summary_json else None,
        "error": row.error, "git_revision": row.git_revision, "folder": row.folder,
        "cancel_requested": row.cancel_requested, "job_id": row.job_id,
        "created_at": row.created_at.isoformat() if row.created_at else None,
        "started_at": row.started_at.isoformat() if row.started_at else None,
        "finished_at": row.finished_at.isoformat() if row.finished_at else None,
    }


def queue_training(s: Session, *, task: str, algo: str, seed: int, dataset_id: int,
                   config: dict[str, Any]) -> Run:
    """A queued run plus the `train` job a trainer worker will claim (payload: the run id)."""
    row = create_run(s, task=task, algo=algo, seed=seed, dataset_id=dataset_id, config=config)
    s.commit()
    job = jobs.enqueue(s, kind="train", payload={"run_id": row.id})
    row.job_id = job.id
    s.add(row)
    s.commit()
    return row


def sync_with_job(s: Session, row: Run) -> Run:
    """A run whose job ended without the run ending (its worker died for good, or the job was
    cancelled while queued) takes the job's end state, so no run stays `running` forever. A job
    whose owner process on this host is gone (a killed `paws train`) is recovered first."""
    if row.job_id is None or row.status in FINAL:
        return row
    jobs.recover_stale(s, older_than_s=None, job_ids=[row.job_id])
    job = s.get(jobs.Job, row.job_id)
    if job is None or job.status not in jobs.FINISHED:
        return row
    if job.status == "succeeded":  # the worker finished the job but not the run: should not happen
        return finish_run(s, row_id(row), "failed", error="job ended without finishing the run")
    return finish_run(s, row_id(row), job.status,
                      error=job.error or (None if job.status == "cancelled" else "job failed"))


def label_counts(s: Session, *, dataset_id: Optional[int] = None) -> list[dict[str, Any]]:
    """Labels per batch and labeller (skips apart): what a training run can draw on."""
    # SQLAlchemy's select: SQLModel's is typed for at most four columns.
    q = (sa_select(col(Batch.id), col(Batch.name), col(Batch.dataset_id), col(Labeller.name),
                   col(Labeller.kind), col(Label.choice), func.count())
         .join(Comparison, col(Label.comparison_id) == Comparison.id)
         .join(Batch, col(Comparison.batch_id) == Batch.id)
         .join(Labeller, col(Label.labeller_id) == Labeller.id)
         .group_by(col(Batch.id), col(Labeller.id), col(Label.choice))
         .order_by(col(Batch.id), col(Labeller.name)))
    if dataset_id is not None:
        q = q.where(col(Batch.dataset_id) == dataset_id)
    out: dict[tuple[int, str], dict[str, Any]] = {}
    for batch_id, batch_name, ds_id, who, kind, choice, n in s.execute(q):
        row = out.setdefault((batch_id, who), {
            "batch_id": batch_id, "batch": batch_name, "dataset_id": ds_id, "labeller": who,
            "kind": kind, "labels": 0, "skips": 0})
        row["skips" if choice == "skip" else "labels"] += int(n)
    return list(out.values())
