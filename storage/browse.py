"""Browsing a dataset before asking people to label it: its behaviour levels as measured when it was
made (success rate and mean return, from its metadata), and its segments with their level, episode
and start, the labels each has received and its rendered clip, filtered by level and by labelled
or not. Reads the segments file, the rollouts' levels and the store.

A segment's labels count every answer to a pair it is in: `won` (it was chosen), `lost`, `equal`
and `skip`. For a finished PAWS run, each segment's weight (mean 1 over D) comes from the numpy copy
its video job writes (`storage.videos.WEIGHTS`).
"""

from __future__ import annotations

import zipfile
from typing import Any, Optional

import numpy as np
from sqlalchemy import select as sa_select
from sqlmodel import Session, col

from storage import runs as runstore
from storage import videos as videostore
from storage.arrays import CorruptDataError
from storage.datasets import dataset_folder, get_dataset, load_metadata, load_segments
from storage.errors import InputError
from storage.models import Batch, Clip, Comparison, Label, row_id

MAX_LIMIT = 500


def _segment_levels(s: Session, dataset_id: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per segment: its episode, start and level (the episode's)."""
    row = get_dataset(s, dataset_id)
    segs = load_segments(row)
    path = dataset_folder(row) / "rollouts.npz"
    try:
        with np.load(path, allow_pickle=False) as z:  # the levels alone, not the observations
            level = np.asarray(z["level"])
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as e:
        raise CorruptDataError(f"cannot read the levels of {path}: {e}") from e
    return segs["episode"].astype(np.int64), segs["start"].astype(np.int64), np.asarray(level)[segs["episode"]]


def label_tally(s: Session, dataset_id: int) -> dict[int, dict[str, int]]:
    """segment -> {"won", "lost", "equal", "skip"} over every label of a pair it is in."""
    q = (sa_select(col(Comparison.seg_1), col(Comparison.seg_2), col(Label.choice))
         .join(Comparison, col(Label.comparison_id) == Comparison.id)
         .join(Batch, col(Comparison.batch_id) == Batch.id)
         .where(col(Batch.dataset_id) == dataset_id))
    out: dict[int, dict[str, int]] = {}
    for seg_1, seg_2, choice in s.execute(q):
        for seg, mine, theirs in ((seg_1, "left", "right"), (seg_2, "right", "left")):
            t = out.setdefault(int(seg), {"won": 0, "lost": 0, "equal": 0, "skip": 0})
            key = "won" if choice == mine else "lost" if choice == theirs else choice
            t[key if key in t else "skip"] += 1
    return out


def rendered_clips(s: Session, dataset_id: int) -> dict[int, int]:
    """segment -> the id of one rendered clip of it (the newest), in any look."""
    q = (sa_select(col(Clip.segment), col(Clip.id)).where(col(Clip.dataset_id) == dataset_id,
                                                          col(Clip.status) == "rendered")
         .order_by(col(Clip.id)))
    return {int(seg): int(cid) for seg, cid in s.execute(q)}


def run_weights(s: Session, dataset_id: int, run_id: int) -> np.ndarray:
    """A PAWS run's per-segment weights (K,), mean 1 over D, as its video job wrote them; ValueError
    for a run of another dataset or without them."""
    run = runstore.get_run(s, run_id)
    if run.dataset_id != dataset_id:
        raise InputError(f"run {run_id} is a run on dataset {run.dataset_id}, not {dataset_id}")
    path = runstore.run_folder(run) / videostore.FOLDER / videostore.WEIGHTS
    if not path.is_file():
        raise InputError(f"run {run_id} has no segment weights (a PAWS run has them once its videos are made)")
    return np.load(path, allow_pickle=False)


def browse(s: Session, dataset_id: int, *, level: Optional[int] = None, labelled: Optional[bool] = None,
           limit: int = 50, offset: int = 0, run_id: Optional[int] = None) -> dict[str, Any]:
    """The dataset's levels and a page of its segments (in index order), filtered by `level` and by
    `labelled` (True: with at least one label other than a skip; False: without); with `run_id`, a
    PAWS run's weight of each segment (`run_weights`)."""
    if not 1 <= limit <= MAX_LIMIT:
        raise InputError(f"limit must be from 1 to {MAX_LIMIT}, got {limit}")
    row = get_dataset(s, dataset_id)
    weights = None if run_id is None else run_weights(s, dataset_id, run_id)
    meta = load_metadata(row)
    episode, start, levels = _segment_levels(s, dataset_id)
    tally = label_tally(s, dataset_id)
    clips = rendered_clips(s, dataset_id)
    counts = {int(k): int(n) for k, n in zip(*np.unique(levels, return_counts=True))}
    out_levels = [{"level": int(lv["level"]), "episodes": int(lv.get("episodes", 0)),
                   "success_rate": lv.get("success_rate"), "mean_return": lv.get("mean_return"),
                   "behaviour": (lv.get("behaviour") or {}).get("kind"), "segments": counts.get(int(lv["level"]), 0)}
                  for lv in meta.get("levels") or []]
    empty = {"won": 0, "lost": 0, "equal": 0, "skip": 0}
    chosen = []
    for i in range(len(episode)):
        t = tally.get(i, empty)
        answered = t["won"] + t["lost"] + t["equal"] > 0
        if (level is None or int(levels[i]) == level) and (labelled is None or answered == labelled):
            chosen.append(i)
    page = [{"segment": i, "level": int(levels[i]), "episode": int(episode[i]), "start": int(start[i]),
             "labels": tally.get(i, empty), "clip_id": clips.get(i),
             "weight": None if weights is None or i >= len(weights) else float(weights[i])}
            for i in chosen[offset:offset + limit]]
    return {"dataset_id": row_id(row), "task": row.task, "segment_len": row.segment_len,
            "segments_total": len(episode), "matching": len(chosen), "levels": out_levels, "segments": page}
