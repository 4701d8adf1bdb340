"""Method comparisons: queue every chosen algorithm on the same labels over several seeds
(POST /api/comparisons), follow them and read the table (GET /api/comparisons/{id}), cancel them;
the comparison page. The runs are ordinary runs (`/api/runs/{id}` shows each); a trainer worker
trains them. The queries and the statistics are `storage.comparisons`."""

from __future__ import annotations

from typing import Annotated, Any, Optional

from fastapi import HTTPException, Request, status
from fastapi.responses import FileResponse
from pydantic import BaseModel, Field, ValidationError
from sqlmodel import Session

from server import schemas
from server.deps import AdminDep, SessionDep, StoreRouter
from server.routers.runs import LabelSelection, body_error
from storage import comparisons as cmp
from storage import videos as videostore
from storage.models import MethodComparison, row_id
from storage.runspec import ALGO_NAMES, AlgoName, PresetName

router = StoreRouter(prefix="/api", tags=["comparisons"])
pages = StoreRouter(include_in_schema=False)

RunSeed = Annotated[int, Field(ge=0, le=2**31 - 1)]


class ComparisonLabels(LabelSelection):
    min_gold_accuracy: Optional[float] = Field(
        None, ge=0, le=1, description="Only labels of labellers whose gold accuracy on the selected labels is at "
                                      "least this.")


class MethodComparisonCreate(schemas.Strict):
    dataset_id: schemas.Id
    labels: ComparisonLabels = Field(default_factory=ComparisonLabels)
    algos: Optional[list[AlgoName]] = Field(
        None, min_length=1, max_length=len(ALGO_NAMES),
        description="The algorithms (of " + ", ".join(ALGO_NAMES) + "); left out: every registered one but "
                    "PAWS's variants.")
    seeds: Optional[list[RunSeed]] = Field(None, min_length=1, max_length=100,
                                           description=f"The seeds; left out: 0 .. {cmp.DEFAULT_SEEDS - 1}.")
    preset: PresetName = Field("cpu", description="cpu (minutes on a CPU) or paper (Table 10 sizes).")
    options: dict[str, Any] = Field(default_factory=dict,
                                    description="Config overrides for every run, e.g. {\"steps\": 2000}; "
                                                "checked against each algorithm's typed config.")
    algo_options: dict[AlgoName, dict[str, Any]] = Field(
        default_factory=dict, description="Overrides for one algorithm's runs, on top of `options`, e.g. "
                                          "{\"paws\": {\"adv_max_steps\": 500}}.")
    videos: int = Field(videostore.DEFAULT_EPISODES, ge=0, le=videostore.MAX_EPISODES,
                        description="Evaluation episodes of each succeeded run's policy a worker films "
                                    "(GET /api/runs/{id}/videos); 0: none.")


class MethodComparisonQueued(BaseModel):
    id: int
    run_ids: list[int]


class RunCounts(BaseModel):
    done: int = Field(description="Runs that succeeded.")
    queued: int
    running: int
    failed: int
    cancelled: int


class ComparisonRun(BaseModel):
    id: int
    algo: str
    seed: int
    status: str
    step: int
    total_steps: Optional[int]
    error: Optional[str]
    success: Optional[float] = Field(description="Max of the 8-point moving average of the success rate.")
    # `return` is a Python keyword: the field is named so on the wire only.
    return_: Optional[float] = Field(alias="return", description="Max of the 8-point moving average of the return.")


class AlgoRow(BaseModel):
    algo: str
    seeds: int = Field(description="Seeds in: the algorithm's runs that succeeded.")
    success_mean: Optional[float]
    success_2se: Optional[float]
    return_mean: Optional[float]
    return_2se: Optional[float]


class LeadRow(BaseModel):
    algo: str = Field(description="The algorithm PAWS is compared with.")
    baseline: str
    seeds: int = Field(description="Seeds where both runs succeeded.")
    ahead: int = Field(description="Of those, seeds where PAWS's success is higher.")
    success_lead_mean: Optional[float]
    success_lead_2se: Optional[float]
    return_lead_mean: Optional[float]
    return_lead_2se: Optional[float]


class MethodComparisonPublic(BaseModel):
    id: int
    dataset_id: int
    task: str
    labels: dict[str, Any]
    algos: list[str]
    seeds: list[int]
    preset: str
    options: dict[str, Any]
    algo_options: dict[str, dict[str, Any]]
    videos: int = Field(description="Episodes filmed of each succeeded run's policy.")
    status: str = Field(description="queued, running, done or cancelled.")
    runs: RunCounts
    run_list: list[ComparisonRun]
    table: list[AlgoRow]
    leads: list[LeadRow]
    created_at: Optional[str]


def _public(s: Session, row: MethodComparison) -> MethodComparisonPublic:
    return MethodComparisonPublic.model_validate(cmp.describe(s, row))


def _comparison(s: Session, comparison_id: int) -> MethodComparison:
    try:
        return cmp.get_comparison(s, comparison_id)
    except cmp.ComparisonNotFound as e:
        raise HTTPException(status.HTTP_404_NOT_FOUND, str(e)) from e


@router.post("/comparisons", response_model=MethodComparisonQueued, status_code=status.HTTP_202_ACCEPTED,
             responses=schemas.errors(404))
def create(body: MethodComparisonCreate, s: SessionDep, _: AdminDep) -> MethodComparisonQueued:
    """Validate every run (each algorithm's options, the dataset, the label selection), then queue
    one run per (algorithm, seed) for the trainer workers."""
    labels = body.labels.model_dump(exclude_none=True, exclude_defaults=True)
    algos = list(body.algos) if body.algos is not None else cmp.default_algos()
    seeds = list(body.seeds) if body.seeds is not None else list(range(cmp.DEFAULT_SEEDS))
    try:
        specs = cmp.run_specs(dataset_id=body.dataset_id, labels=labels, algos=algos, seeds=seeds,
                              preset=body.preset, options=body.options, algo_options=body.algo_options)
    except ValidationError as e:  # a rule of a run's spec the body's own checks do not know
        raise body_error(e) from None
    request = {"labels": labels, "algos": algos, "seeds": seeds, "preset": body.preset,
               "options": body.options, "algo_options": body.algo_options, "videos": body.videos}
    row, runs = cmp.queue_comparison(s, specs, request=request, videos=body.videos)
    return MethodComparisonQueued(id=row_id(row), run_ids=[row_id(r) for r in runs])


@router.get("/comparisons", response_model=list[MethodComparisonPublic])
def list_comparisons(s: SessionDep, _: AdminDep,
                     dataset_id: Optional[schemas.IdQuery] = None) -> list[MethodComparisonPublic]:
    return [_public(s, r) for r in cmp.list_comparisons(s, dataset_id=dataset_id)]


@router.get("/comparisons/{comparison_id}", response_model=MethodComparisonPublic, responses=schemas.errors(404))
def get_comparison(comparison_id: schemas.IdPath, s: SessionDep, _: AdminDep) -> MethodComparisonPublic:
    """Status, run counts and, over the runs that have succeeded so far, the table and PAWS's leads."""
    return _public(s, _comparison(s, comparison_id))


@router.post("/comparisons/{comparison_id}/cancel", response_model=MethodComparisonPublic,
             responses=schemas.errors(404))
def cancel(comparison_id: schemas.IdPath, s: SessionDep, _: AdminDep) -> MethodComparisonPublic:
    """Cancel the runs that have not ended; finished ones stay in the table."""
    _comparison(s, comparison_id)
    return _public(s, cmp.cancel(s, comparison_id))


@pages.get("/compare")
def compare_page(request: Request) -> FileResponse:
    return FileResponse(request.app.state.web_dir / "compare.html", media_type="text/html",
                        headers={"Cache-Control": "no-cache"})
