"""API models: what callers send (XCreate, strict: no unknown fields, no coercion) and what they
get back (XPublic); every error is an `ErrorPublic`. Table objects never leave the server; every
route declares one of these as its response_model, and its error statuses (`errors`)."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal, Optional, Union

from fastapi import Path, Query
from pydantic import BaseModel, ConfigDict, Field, field_validator

from storage.batchspec import BatchSpec
from storage.db import MAX_INTEGER
from storage.labels import ANNOTATOR_NAME_MAX, check_annotator_name

Choice = Literal["left", "right", "equal", "skip"]
# Every id a caller names, in a body, a path or a query: 1 .. 2^63-1 (SQLite's INTEGER).
Id = Annotated[int, Field(ge=1, le=MAX_INTEGER)]
IdPath = Annotated[int, Path(ge=1, le=MAX_INTEGER)]
IdQuery = Annotated[int, Query(ge=1, le=MAX_INTEGER)]
Seed = Annotated[int, Field(ge=0, le=MAX_INTEGER)]


class Public(BaseModel):
    model_config = ConfigDict(from_attributes=True)


class Strict(BaseModel):
    """A request body: unknown fields and values of another type are refused (`true` is not an
    id, `"3"` is not a number), not coerced."""

    model_config = ConfigDict(extra="forbid", strict=True)


class ErrorItem(BaseModel):
    loc: list[Union[str, int]] = Field(description="Where: body, query, path or header, then the field.")
    msg: str
    type: str


class ErrorPublic(BaseModel):
    """The body of every error answer."""

    detail: str = Field(description="What went wrong, in one line.")
    errors: list[ErrorItem] = Field(default_factory=list,
                                    description="Each invalid field of a request that does not fit the "
                                                "schema (422); empty otherwise.")


ERROR_STATUSES = {
    400: "The request body could not be read (not JSON, or not UTF-8).",
    401: "No valid token for this route.",
    404: "Something the request names does not exist.",
    409: "The request conflicts with what is stored.",
    413: "The request body is over the configured limit.",
    422: "The request is invalid.",
}


def errors(*codes: int) -> dict[Union[int, str], dict[str, Any]]:
    """The `responses` of a route that can answer these error statuses."""
    return {code: {"model": ErrorPublic, "description": ERROR_STATUSES[code]} for code in codes}


class BatchCreate(BatchSpec):
    """A batch for the label page (`storage.batchspec.BatchSpec`: its fields and rules), strict as
    every request body is."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


class ClipCounts(BaseModel):
    pending: int = 0
    rendered: int = 0
    failed: int = 0


class BatchPublic(Public):
    id: int
    dataset_id: int
    name: str
    scheme: str
    n_pairs: int
    seed: int
    labels_per_pair: int
    created_at: datetime
    camera: Optional[str] = None
    size: Optional[int] = None
    fps: Optional[float] = None
    fmt: Optional[str] = None
    clips: ClipCounts = ClipCounts()
    ready_pairs: int = 0
    done_pairs: int = Field(0, description="Pairs with labels_per_pair human answers (skips not counted).")
    render_job_id: Optional[int] = None
    status: str = "ready"
    selection: Optional[dict] = None
    select_job_id: Optional[int] = None
    error: Optional[str] = None
    instructions: Optional[str] = Field(None, description="The batch's own task statement, if it has one.")
    min_viewing: bool = True
    gold_fraction: float = 0.0
    task_statement: str = Field("", description="What annotators are asked to judge: `instructions`, else the task's statement.")


class AnnotatorCreate(Strict):
    name: str = Field(description=f"1-{ANNOTATOR_NAME_MAX} characters once surrounding spaces are "
                                  "trimmed, no control characters.")

    @field_validator("name")
    @classmethod
    def _a_name(cls, v: str) -> str:
        return check_annotator_name(v)


class AnnotatorPublic(Public):
    id: int
    name: str
    created_at: datetime


class AnnotatorCreated(AnnotatorPublic):
    token: str = Field(description="Shown once; only its hash is stored.")


class ClipPublic(BaseModel):
    id: int
    url: str = Field(description="Relative URL; a <video> element fetches it with the session cookie "
                                 "(POST /api/session).")
    frames: int
    fps: float
    size: int
    content_type: str


class ComparisonPublic(BaseModel):
    id: int
    batch_id: int
    position: int
    left: ClipPublic
    right: ClipPublic
    lease_expires_at: float = Field(description="Seconds since the epoch.")


class ProgressPublic(Public):
    n_pairs: int
    labels_per_pair: int
    ready_pairs: int
    done_pairs: int
    mine: int
    open_for_me: int


class NextPublic(BaseModel):
    state: Literal["ok", "finished", "rendering", "waiting", "unavailable"] = Field(
        description="finished: nothing left for you; rendering: clips still being made; "
                    "waiting: the open pairs are held by other annotators; unavailable: what is "
                    "left shows clips that failed to render.")
    comparisons: list[ComparisonPublic]
    progress: ProgressPublic


class LabelCreate(Strict):
    comparison_id: Id
    choice: Choice
    request_id: str = Field(min_length=8, max_length=64, pattern=r"^[A-Za-z0-9_-]+$",
                            description="Client-chosen; a retry with the same id adds nothing.")
    shown_at: Optional[datetime] = Field(None, strict=False, description="When the pair appeared on screen "
                                                                       "(ISO 8601).")
    response_ms: Optional[float] = Field(None, ge=0, le=86_400_000)


class LabelPublic(BaseModel):
    id: int
    comparison_id: int
    choice: Choice
    answered_at: datetime
    created: bool = Field(description="False when this request had already been recorded.")
    progress: ProgressPublic


class UndoCreate(Strict):
    batch_id: Id


class UndoPublic(BaseModel):
    undone: Optional[ComparisonPublic]
    progress: ProgressPublic


class AnnotatorStats(BaseModel):
    name: str
    labels: int
    counts: dict[str, int]
    median_response_ms: Optional[float]


class OracleAgreement(BaseModel):
    rate: Optional[float]
    pairs: int


class ResponseTimes(BaseModel):
    p10: Optional[float] = None
    p50: Optional[float] = None
    p90: Optional[float] = None
    n: int = 0


class LabellerQuality(BaseModel):
    name: str
    kind: str
    answers: int = Field(description="Every answer, skips included: labels + skips.")
    labels: int = Field(description="The answers that are not skips (left, right, equal), as /api/label-counts "
                                    "counts them.")
    skips: int
    gold_answered: int = Field(description="Gold pairs answered (not skipped).")
    gold_correct: int
    gold_accuracy: Optional[float] = Field(description="gold_correct / gold_answered; null with no gold pair answered.")
    gold_ci: list[Optional[float]] = Field(description="95 % Wilson interval of the gold accuracy.")
    kappa: Optional[float] = Field(description="Cohen's kappa with the other labellers on the pairs both answered.")
    kappa_pairs: int
    response_ms: ResponseTimes
    skip_share: float
    equal_share: float


class StatsPublic(Public):
    batch_id: int
    n_pairs: int
    labels_per_pair: int
    done_pairs: int
    counts: dict[str, int]
    annotators: list[AnnotatorStats]
    human_agreement: Optional[float] = Field(description="Share of agreeing annotator pairs.")
    human_agreement_pairs: int
    oracle_agreement: dict[str, OracleAgreement]
    clips: ClipCounts
    quality: list[LabellerQuality] = Field(default_factory=list, description="Per labeller (humans and oracles).")


class JobPublic(Public):
    id: int
    kind: str
    status: str
    progress: Optional[float]
    message: Optional[str]
    error: Optional[str]
    created_at: datetime
    finished_at: Optional[datetime]


class DatasetPublic(Public):
    id: int
    name: str
    task: str
    segment_len: int
    n_episodes: int
    n_segments: int
