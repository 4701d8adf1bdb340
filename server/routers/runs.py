"""Training runs: queue one (POST /api/train), follow it (GET /api/runs, /api/runs/{id},
/api/runs/{id}/metrics), cancel it; label counts for the dashboard; the dashboard page and the
plotly.js bundled in the `plotly` Python package. Routes only write Run and Job rows: the trainer
service does the work (this process never imports torch, MuJoCo or MetaWorld)."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Annotated, Any, Optional

from fastapi import HTTPException, Query, Request, status
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse
from pydantic import BaseModel, Field, ValidationError, ValidationInfo, WithJsonSchema, field_validator, model_validator
from sqlmodel import Session

from server import schemas
from server.deps import AdminDep, SessionDep, StoreRouter
from storage import jobs
from storage import runs as runstore
from storage.db import MAX_INTEGER
from storage.models import row_id
from storage.runspec import ALGO_NAMES, AlgoName, PresetName, RunSpec, check_options

router = StoreRouter(prefix="/api", tags=["runs"])
pages = StoreRouter(include_in_schema=False)


class LabelSelection(schemas.Strict):
    batch_id: Optional[schemas.Id] = Field(None, description="Only this batch's labels.")
    batch_ids: Optional[list[schemas.Id]] = Field(None, min_length=1, max_length=1000,
                                                  description="Only these batches' labels (e.g. rounds of "
                                                              "an active selection).")
    labeller: Optional[str] = Field(None, min_length=1, max_length=100,
                                    description="Only this annotator's or teacher's labels.")
    human: bool = Field(False, description="Only human labels (all annotators).")

    @model_validator(mode="after")
    def _one_way_to_name_batches(self) -> LabelSelection:
        if self.batch_id is not None and self.batch_ids is not None:
            raise ValueError("give batch_id (one batch) or batch_ids (several), not both")
        return self


class TrainCreate(schemas.Strict):
    dataset_id: schemas.Id
    labels: LabelSelection = Field(default_factory=LabelSelection)
    algo: AlgoName = Field("paws", description=f"One of {', '.join(ALGO_NAMES)}.")
    preset: PresetName = Field("cpu", description="cpu (minutes on a CPU) or paper (Table 10 sizes).")
    seed: int = Field(0, ge=0, le=2**31 - 1)
    options: dict[str, Any] = Field(default_factory=dict,
                                    description="Config overrides, e.g. {\"steps\": 2000}; checked "
                                                "against the algorithm's typed config.")

    @field_validator("options")
    @classmethod
    def _fit_the_algorithm(cls, v: dict[str, Any], info: ValidationInfo) -> dict[str, Any]:
        if "algo" in info.data:  # an unknown algorithm is reported on its own field
            check_options(info.data["algo"], v)
        return v


# One metric point, [step, value], on the wire. Its schema is an array of two numbers rather than
# the tuple's `prefixItems`, which tools that read 3.0-style tuples (`items: [...]`) get wrong.
MetricPoint = Annotated[tuple[int, float], WithJsonSchema(
    {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2,
     "description": "[step, value]"})]


class RunQueued(BaseModel):
    run_id: int
    name: str
    job_id: Optional[int]


class RunPublic(BaseModel):
    id: int
    name: str
    task: str
    algo: str
    seed: int
    dataset_id: int
    status: str
    step: int
    total_steps: Optional[int]
    config: dict[str, Any]
    summary: Optional[dict[str, Any]]
    error: Optional[str]
    git_revision: Optional[str]
    folder: str
    cancel_requested: bool
    job_id: Optional[int]
    created_at: Optional[str]
    started_at: Optional[str]
    finished_at: Optional[str]


class RunDetail(RunPublic):
    metrics: dict[str, list[MetricPoint]]
    last_metric_id: int


class MetricsPublic(BaseModel):
    metrics: dict[str, list[MetricPoint]]
    last_metric_id: int


class LabelCount(BaseModel):
    batch_id: int
    batch: str
    dataset_id: int
    labeller: str
    kind: str
    labels: int = Field(description="The answers that are not skips (left, right, equal).")
    skips: int


def _metrics(s: Session, run_id: int, after_id: int) -> MetricsPublic:
    out: dict[str, list[MetricPoint]] = {}
    last = after_id
    for m in runstore.metrics(s, run_id, after_id=after_id):
        out.setdefault(m.key, []).append((m.step, m.value))
        last = row_id(m)
    return MetricsPublic(metrics=out, last_metric_id=last)


def _run(s: Session, run_id: int) -> runstore.Run:
    try:
        return runstore.sync_with_job(s, runstore.get_run(s, run_id))
    except runstore.RunNotFound as e:
        raise HTTPException(status.HTTP_404_NOT_FOUND, str(e)) from e



def body_error(e: ValidationError) -> RequestValidationError:
    """A pydantic error of a spec made from the body, as the 422 of the body itself."""
    return RequestValidationError([{**err, "loc": ("body", *err["loc"])} for err in e.errors()])

@router.post("/train", response_model=RunQueued, status_code=status.HTTP_202_ACCEPTED,
             responses=schemas.errors(404))
def train(body: TrainCreate, s: SessionDep, _: AdminDep) -> RunQueued:
    """Validate the options, the dataset and the label selection, then queue the run for a
    trainer worker."""
    sel = body.labels
    try:
        spec = RunSpec.make(dataset_id=body.dataset_id, algo=body.algo, seed=body.seed, preset=body.preset,
                            batch_id=sel.batch_id, batch_ids=sel.batch_ids, labeller=sel.labeller,
                            human=sel.human, options=body.options)
    except ValidationError as e:  # a rule of the stored spec the body's own checks do not know: one line
        raise body_error(e) from None
    ds = runstore.check_selection(s, spec)
    row = runstore.queue_training(s, task=ds.task, algo=body.algo, seed=body.seed,
                                  dataset_id=row_id(ds), config=spec.to_json())
    return RunQueued(run_id=row.id, name=row.name, job_id=row.job_id)


@router.get("/runs", response_model=list[RunPublic])
def list_runs(s: SessionDep, _: AdminDep, dataset_id: Optional[schemas.IdQuery] = None) -> list[RunPublic]:
    rows = [runstore.sync_with_job(s, r) for r in runstore.list_runs(s, dataset_id=dataset_id)]
    return [RunPublic(**runstore.describe(r)) for r in rows]


@router.get("/runs/{run_id}", response_model=RunDetail, responses=schemas.errors(404))
def get_run(run_id: schemas.IdPath, s: SessionDep, _: AdminDep) -> RunDetail:
    row = _run(s, run_id)
    return RunDetail(**runstore.describe(row), **_metrics(s, run_id, 0).model_dump())


@router.get("/runs/{run_id}/metrics", response_model=MetricsPublic, responses=schemas.errors(404))
def run_metrics(run_id: schemas.IdPath, s: SessionDep, _: AdminDep,
                after_id: Annotated[int, Query(ge=0, le=MAX_INTEGER)] = 0) -> MetricsPublic:
    """Metric points newer than `after_id`, for live curves."""
    _run(s, run_id)
    return _metrics(s, run_id, after_id)


@router.post("/runs/{run_id}/cancel", response_model=RunPublic, responses=schemas.errors(404))
def cancel(run_id: schemas.IdPath, s: SessionDep, _: AdminDep) -> RunPublic:
    _run(s, run_id)
    row = runstore.request_cancel(s, run_id)
    if row.job_id is not None:
        jobs.request_cancel(s, job_id=row.job_id)
    return RunPublic(**runstore.describe(row))


@router.get("/label-counts", response_model=list[LabelCount])
def label_counts(s: SessionDep, _: AdminDep, dataset_id: Optional[schemas.IdQuery] = None) -> list[LabelCount]:
    return [LabelCount(**c) for c in runstore.label_counts(s, dataset_id=dataset_id)]


@pages.get("/dashboard")
def dashboard(request: Request) -> FileResponse:
    return FileResponse(request.app.state.web_dir / "dashboard.html", media_type="text/html",
                        headers={"Cache-Control": "no-cache"})


@pages.get("/vendor/plotly.min.js")
def plotly_js() -> FileResponse:
    """plotly.js as bundled in the installed `plotly` package (found without importing it)."""
    spec = importlib.util.find_spec("plotly")
    if spec is None or not spec.submodule_search_locations:
        raise HTTPException(status.HTTP_404_NOT_FOUND, "the plotly package is not installed")
    path = Path(list(spec.submodule_search_locations)[0]) / "package_data" / "plotly.min.js"
    return FileResponse(path, media_type="text/javascript",
                        headers={"Cache-Control": "public, max-age=86400"})
