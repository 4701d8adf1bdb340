"""The one way to make a batch for the label page: a validated `BatchSpec` and `make_batch`.

The API route, the CLI and the trainer's in-process callers all build a `BatchSpec` and call
`make_batch`; the rules of a batch are the spec's validators (what a request may say) and
`make_batch`'s checks against the store (the dataset and its arrays, the batches a selection learns
from). A batch whose pairs need the trainer (gold pairs chosen by an oracle, pairs chosen from
earlier labels) is either made `pending` with a job that a trainer worker runs (`gold`, `select`;
the worker stores its choice with `fill_pending_batch`), or made whole from pairs its caller chose
in process (`ChosenPairs`).
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Annotated, Any, Literal, Optional

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator
from sqlmodel import Session

from storage import jobs
from storage.clips import batch_view, queue_render, set_batch_view
from storage.datasets import check_arrays, get_dataset
from storage.db import MAX_INTEGER
from storage.labels import (
    GOLD_FRACTION_MAX,
    INSTRUCTIONS_MAX,
    MAX_MEMBERS,
    check_instructions,
    create_batch,
    draw_batch,
    fill_batch,
    gold_count,
    selection_record,
)
from storage.models import Batch, Job, row_id

Scheme = Literal["sparse", "uniform"]  # storage.pairs.SCHEMES
Selection = Literal["uniform", "disagreement", "entropy"]  # storage.pairs.SELECTIONS
ClipFormat = Literal["mp4", "webm"]
# Cameras of the MetaWorld scenes and the locomotion models' `track`, plus "default" (corner for
# MetaWorld, track for locomotion) and "free" (MuJoCo's free camera). Which of them a task has is
# the renderer's check (`trainer.sim.render.check_camera`).
Camera = Literal["default", "free", "corner", "corner2", "corner3", "corner4", "topview",
                 "behindGripper", "gripperPOV", "track"]

MAX_PAIRS = 100_000
MAX_LABELS_PER_PAIR = 20
MAX_FROM_LABELS = 1000
CLIP_SIZES = (64, 1024)  # width = height in pixels, a multiple of 16
CLIP_FPS = (1.0, 120.0)
NAME_MAX = 100


def _digest(text: str) -> str:
    """Six hex digits that tell two texts apart in a batch name."""
    return hashlib.sha256(text.encode()).hexdigest()[:6]


class BatchSpec(BaseModel):
    """What a batch for the label page is: its pairs (drawn by `scheme`, or chosen by `select`
    from the labels of `from_labels`), its gold share, labels wanted per pair, clip look, task
    statement and minimum viewing."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    dataset_id: int = Field(ge=1, le=MAX_INTEGER)
    n_pairs: int = Field(ge=1, le=MAX_PAIRS, description="Number of comparisons to draw.")
    scheme: Scheme = Field("sparse", description="sparse: each segment once; uniform: independent pairs.")
    seed: int = Field(0, ge=0, le=MAX_INTEGER)
    labels_per_pair: int = Field(1, ge=1, le=MAX_LABELS_PER_PAIR, description=">1 for agreement studies.")
    name: Optional[str] = Field(None, min_length=1, max_length=NAME_MAX)
    camera: Camera = "default"
    size: int = Field(256, ge=CLIP_SIZES[0], le=CLIP_SIZES[1], description="Clip width = height in pixels.")
    fps: float = Field(20.0, ge=CLIP_FPS[0], le=CLIP_FPS[1], description="Playback frames per second.")
    fmt: ClipFormat = "mp4"
    select: Optional[Selection] = Field(
        None, description="Choose the pairs from the labels so far instead of drawing them by `scheme`: "
                          "uniform (fresh pairs at random), disagreement (the ensemble's variance of the "
                          "preference probability) or entropy (of its mean). A trainer worker chooses "
                          "them (202, the batch `pending` until then).")
    from_labels: list[Annotated[int, Field(ge=1, le=MAX_INTEGER)]] = Field(
        default_factory=list, max_length=MAX_FROM_LABELS,
        description="The batches whose labels the ensemble learns from.")
    members: int = Field(5, ge=2, le=MAX_MEMBERS, description="Ensemble members (bootstrap resamples).")
    diversity: bool = Field(False, description="Pick the batch among the best-scored candidates by "
                                               "k-center over segment features.")
    instructions: Optional[str] = Field(
        None, max_length=INSTRUCTIONS_MAX,
        description="The task statement annotators see above the clips and in the help "
                    f"(1-{INSTRUCTIONS_MAX} characters); left out: the task's own.")
    gold_fraction: float = Field(0.0, ge=0, le=GOLD_FRACTION_MAX,
                                 description="Share of gold pairs (an oracle fixes their answer where it "
                                             "scores the clips far apart): a trainer worker draws the pairs "
                                             "(202, the batch `pending` until then). Not with `select`.")
    min_viewing: bool = Field(True, description="Accept an answer (not a skip) only once both clips have played "
                                                "through once (the server checks the response time).")

    @field_validator("size")
    @classmethod
    def _multiple_of_16(cls, v: int) -> int:
        if v % 16:
            raise ValueError("size must be a multiple of 16 (the video encoder's block size)")
        return v

    @field_validator("instructions")
    @classmethod
    def _instructions(cls, v: Optional[str]) -> Optional[str]:
        return check_instructions(v)

    @model_validator(mode="after")
    def _pairs_rules(self) -> BatchSpec:
        if self.from_labels and self.select is None:
            raise ValueError("from_labels needs select (uniform, disagreement or entropy)")
        if self.gold_fraction and self.select is not None:
            raise ValueError("gold_fraction goes with scheme, not with select")
        gold_count(self.n_pairs, self.gold_fraction)
        return self

    @property
    def n_gold(self) -> int:
        return gold_count(self.n_pairs, self.gold_fraction)

    @property
    def needs_trainer(self) -> bool:
        """Whether choosing its pairs takes the trainer (gold pairs, or a selection)."""
        return self.select is not None or self.n_gold > 0

    def batch_name(self) -> str:
        """The name given, or one that tells batches of different settings apart: how the pairs are
        drawn, how many and the seed (`human-sparse-20-s1`), then each setting that differs from
        its default (`-x3` labels per pair, `-gold20` percent gold, `-nominview`, the clip look,
        `-select` for a uniform selection, its members, diversity and batches, `-i` and a digest
        of the task statement). Too long for a name, the tail becomes a digest of all of it."""
        if self.name:
            return self.name
        parts = [f"human-{self.select or self.scheme}-{self.n_pairs}-s{self.seed}"]
        if self.labels_per_pair != 1:
            parts.append(f"x{self.labels_per_pair}")
        if self.gold_fraction:
            parts.append(f"gold{self.gold_fraction * 100:g}")
        if not self.min_viewing:
            parts.append("nominview")
        if self.camera != "default":
            parts.append(self.camera)
        if self.size != 256:
            parts.append(f"{self.size}px")
        if self.fps != 20.0:
            parts.append(f"{self.fps:g}fps")
        if self.fmt != "mp4":
            parts.append(self.fmt)
        if self.select is not None:
            if self.select == "uniform":  # fresh pairs chosen at random, not the uniform scheme's draw
                parts.append("select")
            if self.members != 5:
                parts.append(f"m{self.members}")
            if self.diversity:
                parts.append("div")
            if self.from_labels:
                parts.append("from" + "+".join(str(b) for b in self.from_labels))
        if self.instructions is not None:
            parts.append("i" + _digest(self.instructions))
        name = "-".join(parts)
        if len(name) <= NAME_MAX:
            return name
        return f"{name[:NAME_MAX - 7]}-{_digest(name)}"

    def look(self) -> dict[str, Any]:
        return {"camera": self.camera, "size": self.size, "fps": self.fps, "fmt": self.fmt}


@dataclass(frozen=True)
class ChosenPairs:
    """A spec's pairs chosen by its caller (in process): each pair's gold answer (left | right)
    or None where the spec has gold pairs, and the completed selection record where it selects."""

    pairs: Sequence[tuple[int, int]]
    gold: Optional[Sequence[Optional[str]]] = None
    selection: Optional[dict[str, Any]] = None


def selection_of(s: Session, spec: BatchSpec) -> dict[str, Any]:
    """The selection record of a spec with `select`, checked against the store."""
    if spec.select is None:
        raise ValueError("the batch has no selection (select)")
    return selection_record(s, dataset_id=spec.dataset_id, scheme=spec.select, from_batches=spec.from_labels,
                            members=spec.members, diversity=spec.diversity, seed=spec.seed)


def make_batch(s: Session, spec: BatchSpec, *, chosen: Optional[ChosenPairs] = None,
               workers: Optional[int] = None) -> tuple[Batch, Job]:
    """The batch `spec` describes, with its clip look, task statement and the job that comes next.

    - Pairs drawn by `scheme` (no gold, no selection): a `ready` batch, its pending clips and a
      queued `render` job.
    - Gold pairs or a selection, `chosen` None: a `pending` batch and a queued `gold` or `select`
      job; a trainer worker chooses the pairs, fills the batch and queues the render.
    - Gold pairs or a selection with `chosen` (pairs its caller chose in process): a `ready` batch
      of them and a queued `render` job.

    Returns (batch, job). Nothing is stored when a check fails (a missing or corrupt dataset, a
    selection's batches of another dataset or without labels, chosen pairs that do not fit)."""
    check_arrays(get_dataset(s, spec.dataset_id))  # the clips are rendered from them
    selection = selection_of(s, spec) if spec.select is not None else None
    scheme = spec.select or spec.scheme
    if chosen is None and spec.needs_trainer:
        batch = create_batch(s, dataset_id=spec.dataset_id, pairs=[], scheme=scheme, seed=spec.seed,
                             name=spec.batch_name(), labels_per_pair=spec.labels_per_pair, selection=selection,
                             n_pairs=spec.n_pairs)
        batch.status, batch.n_pairs, batch.gold_fraction = "pending", spec.n_pairs, spec.gold_fraction
        return _with_job(s, batch, spec, kind="select" if selection is not None else "gold")
    if chosen is None:
        batch = draw_batch(s, dataset_id=spec.dataset_id, n_pairs=spec.n_pairs, scheme=spec.scheme, seed=spec.seed,
                           name=spec.batch_name(), labels_per_pair=spec.labels_per_pair)
    else:
        _check_chosen(spec, chosen)
        batch = create_batch(s, dataset_id=spec.dataset_id, pairs=[(int(a), int(b)) for a, b in chosen.pairs],
                             scheme=scheme, seed=spec.seed, name=spec.batch_name(),
                             labels_per_pair=spec.labels_per_pair, selection=chosen.selection, gold=chosen.gold)
    return _with_job(s, batch, spec, kind="render", workers=workers)


def _check_chosen(spec: BatchSpec, chosen: ChosenPairs) -> None:
    if not spec.needs_trainer:
        raise ValueError("pairs are chosen for a batch with gold pairs or a selection; this one draws them")
    if len(chosen.pairs) != spec.n_pairs:
        raise ValueError(f"the batch wants {spec.n_pairs} pairs, {len(chosen.pairs)} were chosen")
    n_gold = sum(g is not None for g in chosen.gold or [])
    if n_gold != spec.n_gold:
        raise ValueError(f"the batch wants {spec.n_gold} gold pairs, {n_gold} were chosen")
    if (spec.select is None) != (chosen.selection is None):
        raise ValueError("chosen pairs of a selection come with its record, and only they do")


def _with_job(s: Session, batch: Batch, spec: BatchSpec, *, kind: str,
              workers: Optional[int] = None) -> tuple[Batch, Job]:
    """The batch's task statement, minimum viewing and clip look, then its next job: `render`
    (its clips), or `gold` / `select` (a trainer worker fills in its pairs)."""
    batch.instructions, batch.min_viewing = spec.instructions, spec.min_viewing
    batch_id = row_id(batch)
    set_batch_view(s, batch_id=batch_id, **spec.look())
    if kind == "render":
        return batch, queue_render(s, batch_id=batch_id, workers=workers)
    s.commit()
    job = jobs.enqueue(s, kind=kind, payload={"batch_id": batch_id})
    batch.select_job_id = job.id
    s.add(batch)
    s.commit()
    return batch, job


def fill_pending_batch(s: Session, *, batch_id: int, chosen: ChosenPairs) -> Optional[Job]:
    """A trainer worker's `gold` or `select` job stores the pairs it chose for a pending batch that
    `make_batch` made, and queues their clips' render where the batch has a clip look (a batch of
    the active pipeline has none): the render job, or None. `storage.labels.fill_batch` refuses a
    batch that is not pending or pairs that do not fit (PairsTaken where a selection's pairs
    entered another batch meanwhile)."""
    fill_batch(s, batch_id=batch_id, pairs=[(int(a), int(b)) for a, b in chosen.pairs], selection=chosen.selection,
               gold=chosen.gold)
    if batch_view(s, batch_id=batch_id) is None:
        s.commit()
        return None
    return queue_render(s, batch_id=batch_id)
