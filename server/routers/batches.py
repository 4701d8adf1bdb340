"""Admin routes for labelling batches: create (clips render in the background), inspect, export."""

from __future__ import annotations

import shutil
from typing import Annotated, Literal, Optional

from fastapi import BackgroundTasks, Query, Response, status
from fastapi.responses import FileResponse

from server import schemas, views
from server.deps import AdminDep, SessionDep, StoreRouter
from storage import annotation, jobs
from storage import clips as clipstore
from storage import labels as store
from storage.batchspec import make_batch
from storage.datasets import list_datasets
from storage.errors import InputError
from storage.export import export_download

router = StoreRouter(prefix="/api", tags=["batches"])
ExportFormat = Literal["paws", "cpl"]


@router.get("/datasets", response_model=list[schemas.DatasetPublic])
def datasets(s: SessionDep, _: AdminDep) -> list:
    return list_datasets(s)


@router.post("/batches", response_model=schemas.BatchPublic, status_code=status.HTTP_201_CREATED,
             responses={202: {"model": schemas.BatchPublic, "description": "Pending: a worker chooses the pairs."},
                        **schemas.errors(404)})
def create_batch(s: SessionDep, _: AdminDep, body: schemas.BatchCreate, response: Response) -> schemas.BatchPublic:
    """Draw the comparisons, record the clip look and queue the render job; with `select` or a
    `gold_fraction`, a pending batch and the `select` or `gold` job that fills in its pairs."""
    batch, _job = make_batch(s, body)
    if batch.status == "pending":
        response.status_code = status.HTTP_202_ACCEPTED
    return views.batch_public(s, batch)


@router.get("/batches", response_model=list[schemas.BatchPublic])
def list_all(s: SessionDep, _: AdminDep) -> list[schemas.BatchPublic]:
    return [views.batch_public(s, b) for b in store.list_batches(s)]


@router.get("/batches/{batch_id}", response_model=schemas.BatchPublic, responses=schemas.errors(404))
def get_one(batch_id: schemas.IdPath, s: SessionDep, _: AdminDep) -> schemas.BatchPublic:
    return views.batch_public(s, store.get_batch(s, batch_id))


@router.get("/batches/{batch_id}/stats", response_model=schemas.StatsPublic, responses=schemas.errors(404))
def stats(batch_id: schemas.IdPath, s: SessionDep, _: AdminDep) -> schemas.StatsPublic:
    """Counts per choice and annotator, agreement between annotators and with oracles."""
    st = annotation.batch_stats(s, batch_id=batch_id)
    return schemas.StatsPublic(**vars(st), clips=clipstore.clip_counts(s, batch_id=batch_id))


@router.post("/batches/{batch_id}/render", response_model=schemas.JobPublic,
             status_code=status.HTTP_202_ACCEPTED, responses=schemas.errors(404))
def rerender(batch_id: schemas.IdPath, s: SessionDep, _: AdminDep) -> jobs.Job:
    """Queue a render of the batch's pending clips, retrying failed ones."""
    store.get_batch(s, batch_id)
    return jobs.enqueue(s, kind="render", payload={"batch_id": batch_id, "retry_failed": True})


@router.get("/jobs/{job_id}", response_model=schemas.JobPublic, responses=schemas.errors(404))
def job(job_id: schemas.IdPath, s: SessionDep, _: AdminDep) -> jobs.Job:
    return jobs.get(s, job_id=job_id)


@router.get("/batches/{batch_id}/export", response_class=FileResponse,
            responses={200: {"content": {"application/zip": {}, "application/octet-stream": {}}},
                       **schemas.errors(404)})
def export_batch(batch_id: schemas.IdPath, s: SessionDep, _: AdminDep, tasks: BackgroundTasks,
                 export_format: Annotated[Optional[ExportFormat], Query(alias="format")] = None,
                 fmt: Annotated[Optional[ExportFormat], Query(deprecated=True, description="Alias of `format`.")] = None,
                 ) -> FileResponse:
    """The batch's labelled dataset: `?format=paws` (a zipped folder, the default) or `cpl` (.npz);
    `fmt` is an alias of `format` (both given, they must agree)."""
    if export_format and fmt and export_format != fmt:
        raise InputError(f"format={export_format} and fmt={fmt} disagree: give one of them")
    fmt = export_format or fmt or "paws"
    out = export_download(s, batch_id=batch_id, fmt=fmt)
    tasks.add_task(shutil.rmtree, out.parent, ignore_errors=True)  # once the file is sent
    if fmt == "paws":
        return FileResponse(out, media_type="application/zip", filename=f"batch{batch_id}-paws.zip")
    return FileResponse(out, media_type="application/octet-stream", filename=f"batch{batch_id}-cpl.npz")
