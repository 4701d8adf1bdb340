"""Every table of the label store, in one module, so the engine registers them all by importing
this one. Arrays never live here: the store holds ids, paths, labels, leases, clips, jobs, runs."""

from __future__ import annotations

import json
from datetime import UTC, datetime
from typing import Any, Optional, Protocol

from sqlalchemy import BigInteger, Index, Integer, UniqueConstraint
from sqlmodel import Field, SQLModel


def utcnow() -> datetime:
    return datetime.now(UTC)


class _Keyed(Protocol):
    id: Optional[int]


def row_id(row: _Keyed) -> int:
    """The id of a row that was read from the store or flushed to it (so it has one)."""
    if row.id is None:
        raise RuntimeError(f"{type(row).__name__} has no id: it was never flushed to the store")
    return row.id


class Dataset(SQLModel, table=True):
    """A dataset folder under the data folder (see storage.paths) and its summary."""

    id: Optional[int] = Field(default=None, primary_key=True)
    name: str = Field(index=True, unique=True)
    task: str = Field(index=True)
    path: str  # relative to the data folder
    segment_len: int
    horizon: int
    n_episodes: int
    n_segments: int
    seed: int
    source: str = "generated"  # generated | imported
    created_at: datetime = Field(default_factory=utcnow)


class Labeller(SQLModel, table=True):
    """Whoever labels: a human annotator or an oracle teacher; both write the same Label rows."""

    id: Optional[int] = Field(default=None, primary_key=True)
    name: str = Field(index=True, unique=True)
    kind: str = "human"  # human | oracle
    token_hash: Optional[str] = Field(default=None, index=True)
    teacher_json: Optional[str] = None  # the oracle's resolved teacher config
    created_at: datetime = Field(default_factory=utcnow)


class Batch(SQLModel, table=True):
    """A set of comparisons drawn from one dataset with one pairing scheme, or chosen from the
    labels of earlier batches by a selection scheme (storage.pairs.SELECTIONS)."""

    id: Optional[int] = Field(default=None, primary_key=True)
    dataset_id: int = Field(foreign_key="dataset.id", index=True)
    name: str = Field(index=True)
    scheme: str  # sparse | uniform | disagreement | entropy
    n_pairs: int
    seed: int
    labels_per_pair: int = 1
    created_at: datetime = Field(default_factory=utcnow)
    # pending: a selection job is choosing its pairs | ready: it has its comparisons | failed
    status: str = "ready"
    # How its pairs were chosen from earlier labels (scheme, ensemble, the label ids, seed, ...);
    # None for a batch drawn by a pairing scheme alone.
    selection_json: Optional[str] = None
    select_job_id: Optional[int] = None  # the job that chooses a pending batch's pairs
    error: Optional[str] = None  # why choosing its pairs failed
    # The task statement annotators see above the clips; None: the task's own (TASK_STATEMENTS).
    instructions: Optional[str] = None
    # Share of the batch's pairs that are gold pairs (an oracle fixed their answer; see Comparison.gold).
    gold_fraction: float = 0.0
    # Minimum viewing: an answer (other than a skip) is accepted only after the time both clips
    # take to play once through at the page's fastest speed.
    min_viewing: bool = True
    # Pairs with labels_per_pair human answers (skips not counted), kept by storage.labels as
    # labels are written and undone, so the label page's progress never counts the whole batch.
    done_pairs: int = Field(default=0, sa_column_kwargs={"server_default": "0"})

    @property
    def selection(self) -> Optional[dict[str, Any]]:
        return None if self.selection_json is None else json.loads(self.selection_json)


class Comparison(SQLModel, table=True):
    """Two segments of a dataset (indices into its segments file), shown left (_1) and right (_2)."""

    __table_args__ = (UniqueConstraint("batch_id", "position"),)

    id: Optional[int] = Field(default=None, primary_key=True)
    batch_id: int = Field(foreign_key="batch.id", index=True)
    position: int
    seg_1: int
    seg_2: int
    # A gold pair's known answer (left | right), fixed by an oracle teacher where its scores of the
    # two segments are far apart; None for an ordinary pair. Never sent to annotators.
    gold: Optional[str] = None
    # Its human labels other than skips, kept by storage.labels (what the lease query compares
    # with the batch's labels_per_pair).
    human_answers: int = Field(default=0, sa_column_kwargs={"server_default": "0"})


class Label(SQLModel, table=True):
    """One labeller's answer for one comparison: left | right | equal | skip."""

    __table_args__ = (UniqueConstraint("comparison_id", "labeller_id"),)

    id: Optional[int] = Field(default=None, primary_key=True)
    comparison_id: int = Field(foreign_key="comparison.id", index=True)
    labeller_id: int = Field(foreign_key="labeller.id", index=True)
    choice: str
    shown_at: Optional[datetime] = None
    answered_at: datetime = Field(default_factory=utcnow)
    response_ms: Optional[float] = None
    request_id: Optional[str] = Field(default=None, unique=True)


class Lease(SQLModel, table=True):
    """An annotator holds a comparison until `expires_at` (seconds since the epoch)."""

    # Answers "does anyone (or this annotator) hold this pair now" from the index alone.
    __table_args__ = (Index("ix_lease_comparison_labeller_expires", "comparison_id", "labeller_id",
                            "expires_at"),)

    id: Optional[int] = Field(default=None, primary_key=True)
    comparison_id: int = Field(foreign_key="comparison.id", index=True)
    labeller_id: int = Field(foreign_key="labeller.id", index=True)
    batch_id: int = Field(foreign_key="batch.id", index=True)
    leased_at: float
    expires_at: float = Field(index=True)


class RetractedRequest(SQLModel, table=True):
    """The request id of a label that an undo removed: it stays consumed."""

    request_id: str = Field(primary_key=True)
    labeller_id: int = Field(foreign_key="labeller.id")
    comparison_id: int = Field(foreign_key="comparison.id")
    retracted_at: float


class Clip(SQLModel, table=True):
    # The second index answers "is this segment's clip rendered in this look" (the lease query)
    # and "which clips of this look are rendered" (ready counts) from the index alone.
    __table_args__ = (UniqueConstraint("dataset_id", "segment", "camera", "size", "fps", "fmt"),
                      Index("ix_clip_look_status", "dataset_id", "camera", "size", "fps", "fmt",
                            "status", "segment"))

    id: Optional[int] = Field(default=None, primary_key=True)
    dataset_id: int = Field(foreign_key="dataset.id", index=True)
    segment: int
    camera: str
    size: int
    fps: float
    fmt: str
    status: str = Field(default="pending", index=True)
    path: Optional[str] = None  # relative to the clips folder
    frames: Optional[int] = None
    bytes: Optional[int] = None
    error: Optional[str] = None
    created_at: datetime = Field(default_factory=utcnow)
    rendered_at: Optional[datetime] = None


class BatchView(SQLModel, table=True):
    """How a batch's clips look (camera, size, fps, format)."""

    batch_id: int = Field(foreign_key="batch.id", primary_key=True)
    camera: str
    size: int
    fps: float
    fmt: str
    render_job_id: Optional[int] = None  # the job that renders its clips


class Job(SQLModel, table=True):
    """One unit of background work. `payload_json` is the kind's own JSON arguments."""

    id: Optional[int] = Field(default=None, primary_key=True)
    kind: str = Field(index=True)  # render | train | ...
    status: str = Field(default="queued", index=True)
    payload_json: str = "{}"
    worker_id: Optional[str] = None
    attempts: int = 0
    max_attempts: int = 3
    progress: Optional[float] = None  # 0..1, as reported by the handler
    message: Optional[str] = None  # a short human-readable state, e.g. "12/40 clips"
    result_json: Optional[str] = None
    error: Optional[str] = None
    cancel_requested: bool = False
    created_at: datetime = Field(default_factory=utcnow)
    claimed_at: Optional[datetime] = None
    heartbeat_at: Optional[datetime] = None
    finished_at: Optional[datetime] = None

    @property
    def payload(self) -> dict[str, Any]:
        return json.loads(self.payload_json or "{}")


class Run(SQLModel, table=True):
    """One training run of one algorithm on one dataset's labels with one seed."""

    id: Optional[int] = Field(default=None, primary_key=True)
    name: str = Field(index=True, unique=True)
    task: str = Field(index=True)
    algo: str = Field(index=True)
    seed: int
    dataset_id: int = Field(foreign_key="dataset.id", index=True)
    status: str = Field(default="queued", index=True)
    config_json: str  # the options as given; the folder's config.json has the resolved config
    folder: str  # relative to the data folder
    git_revision: Optional[str] = None
    step: int = 0
    total_steps: Optional[int] = None
    summary_json: Optional[str] = None
    error: Optional[str] = None
    cancel_requested: bool = False
    job_id: Optional[int] = Field(default=None, index=True)
    created_at: datetime = Field(default_factory=utcnow)
    started_at: Optional[datetime] = None
    finished_at: Optional[datetime] = None


class Metric(SQLModel, table=True):
    """One value of one namespaced key (train/..., eval/success_rate, ...) at one step of a run."""

    id: Optional[int] = Field(default=None, primary_key=True)
    run_id: int = Field(foreign_key="run.id", index=True)
    step: int = Field(index=True)
    key: str = Field(index=True)
    value: float
    created_at: datetime = Field(default_factory=utcnow)


class MethodComparison(SQLModel, table=True):
    """Several algorithms trained on the same labels over the same seeds, one run per (algorithm,
    seed), and compared (storage.comparisons). Not a `Comparison`, which is one pair of segments."""

    __tablename__ = "method_comparison"

    id: Optional[int] = Field(default=None, primary_key=True)
    dataset_id: int = Field(foreign_key="dataset.id", index=True)
    task: str
    # What was asked: the label selection, algorithms, seeds, preset and options, as JSON.
    spec_json: str
    cancel_requested: bool = False
    created_at: datetime = Field(default_factory=utcnow)


class MethodComparisonRun(SQLModel, table=True):
    """One run of a method comparison; a run belongs to at most one."""

    __tablename__ = "method_comparison_run"

    run_id: int = Field(foreign_key="run.id", primary_key=True)
    comparison_id: int = Field(foreign_key="method_comparison.id", index=True)


# Every table above, for the engine to create (storage.db).
metadata = SQLModel.metadata


# Every integer is 64-bit on every backend, as SQLite's INTEGER always is (ids, seeds and counts
# go up to storage.db.MAX_INTEGER): BIGINT on PostgreSQL, whose INTEGER has 32 bits. SQLite keeps
# INTEGER, so that an integer primary key stays its rowid (and a store made before is unchanged).
def _wide_integers() -> None:
    for table in metadata.tables.values():
        for column in table.columns:
            if type(column.type) is Integer:
                column.type = BigInteger().with_variant(Integer(), "sqlite")


_wide_integers()
