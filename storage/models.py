"""The label store's tables. Arrays never live here: the store holds ids, paths, labels, runs."""

from __future__ import annotations

from datetime import datetime, timezone
from typing import Optional

from sqlalchemy import UniqueConstraint
from sqlmodel import Field, SQLModel


def utcnow() -> datetime:
    return datetime.now(timezone.utc)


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
    """A set of comparisons drawn from one dataset with one pairing scheme."""

    id: Optional[int] = Field(default=None, primary_key=True)
    dataset_id: int = Field(foreign_key="dataset.id", index=True)
    name: str = Field(index=True)
    scheme: str  # sparse | uniform
    n_pairs: int
    seed: int
    labels_per_pair: int = 1
    created_at: datetime = Field(default_factory=utcnow)


class Comparison(SQLModel, table=True):
    """Two segments of a dataset (indices into its segments file), shown left (_1) and right (_2)."""

    __table_args__ = (UniqueConstraint("batch_id", "position"),)

    id: Optional[int] = Field(default=None, primary_key=True)
    batch_id: int = Field(foreign_key="batch.id", index=True)
    position: int
    seg_1: int
    seg_2: int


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
