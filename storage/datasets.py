"""Dataset folders and their registry rows.

A dataset folder describes itself (docs/data-formats.md): `metadata.json` carries the format
version, task, env spec, segment length, fps, label convention, behaviour levels and counts.
A dataset is staged under tmp/, moved into datasets/ with one rename, and only then registered, so
a killed writer never leaves a half dataset registered.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from sqlmodel import Session, col, select

from storage import paths
from storage.arrays import (
    ROLLOUT_EPISODE_KEYS,
    ROLLOUT_STEP_KEYS,
    CorruptDataError,
    arrays_digest,
    check_shapes,
    gather_segments,
    load_npz,
    read_metadata,
)
from storage.models import Dataset

log = logging.getLogger(__name__)

FORMAT_VERSION = 1
SEGMENT_KEYS = ("episode", "start")
LEVELS_DIR = "levels"  # a dataset's SAC levels' actor checkpoints, which its metadata names relative to it
LABEL_CONVENTION = {
    "choices": ["left", "right", "equal", "skip"],
    "label": "probability that segment 2 (right) is preferred: right 1.0, left 0.0, equal 0.5; "
    "skip is not a label",
}

# What each task asks for, in words (for dataset cards; a test checks every task has one).
TASK_STATEMENTS = {
    "button-press-v3": "press a button from the front",
    "door-open-v3": "open a door with a revolving joint by pulling its handle",
    "drawer-open-v3": "pull a drawer open by its handle",
    "faucet-close-v3": "turn a faucet's handle to close it",
    "lever-pull-v3": "pull a lever up to its goal",
    "peg-insert-side-v3": "pick up a peg and insert it sideways into a hole",
    "plate-slide-v3": "slide a plate along the table into a cabinet",
    "push-back-v3": "push a puck backwards to a goal",
    "sweep-into-v3": "sweep a puck into a hole in the table",
    "window-close-v3": "slide a window closed",
    "HalfCheetah-v5": "run forward as fast as possible (a two-legged planar cheetah)",
    "Hopper-v5": "hop forward as fast as possible on one leg without falling",
    "Walker2d-v5": "walk forward as fast as possible on two legs without falling",
}


class DatasetNotFound(LookupError):
    pass


def new_stage_dir() -> Path:
    path = paths.tmp_dir() / f"stage-{uuid.uuid4().hex}"
    path.mkdir()
    return path


def write_metadata(folder: Path, metadata: dict[str, Any]) -> None:
    tmp = folder / "metadata.json.part"
    tmp.write_text(json.dumps(metadata, indent=2, sort_keys=True, default=_json_default))
    os.replace(tmp, folder / "metadata.json")


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o)}")


def register_staged(s: Session, stage: Path, metadata: dict[str, Any], *, source: str,
                    fill: Callable[[Dataset], None] | None = None) -> Dataset:
    """Move a fully written staged folder into datasets/ and register it in one step.

    `fill(row)` adds rows that belong to the new dataset (an import's batches and labels) in the
    same transaction: if it fails, neither the dataset nor any of them is registered."""
    validate_folder(stage)
    name = metadata["name"]
    final = paths.datasets_dir() / name
    if final.exists():
        raise FileExistsError(f"dataset folder {final} already exists")
    os.replace(stage, final)
    counts = metadata["counts"]
    row = Dataset(
        name=name,
        task=metadata["task"],
        path=str(final.relative_to(paths.data_dir())),
        segment_len=int(metadata["segment_len"]),
        horizon=int(metadata["env_spec"]["horizon"]),
        n_episodes=int(counts["episodes"]),
        n_segments=int(counts["segments"]),
        seed=int(metadata["seed"]),
        source=source,
    )
    try:
        s.add(row)
        s.flush()
        if fill is not None:
            fill(row)
        s.commit()
    except BaseException:
        s.rollback()
        shutil.rmtree(final, ignore_errors=True)
        raise
    s.refresh(row)
    log.info("registered dataset %s (%s) at %s", row.id, name, final)
    return row


def validate_folder(folder: Path) -> dict[str, Any]:
    """Check that a dataset folder is complete and consistent; return its metadata."""
    meta = read_metadata(folder, "dataset folder")
    if meta.get("format_version") != FORMAT_VERSION:
        raise CorruptDataError(
            f"{Path(folder) / 'metadata.json'}: format_version {meta.get('format_version')!r}, expected {FORMAT_VERSION}"
        )
    for f in ("rollouts.npz", "segments.npz"):
        if not (Path(folder) / f).is_file():
            raise CorruptDataError(f"dataset folder {folder} is missing {f}")
    return meta


def get_dataset(s: Session, dataset_id: int) -> Dataset:
    row = s.get(Dataset, dataset_id)
    if row is None:
        raise DatasetNotFound(f"no dataset with id {dataset_id}")
    return row


def list_datasets(s: Session) -> list[Dataset]:
    return list(s.exec(select(Dataset).order_by(col(Dataset.id))))


def dataset_folder(row: Dataset) -> Path:
    return paths.data_dir() / row.path


def load_metadata(row: Dataset) -> dict[str, Any]:
    folder = dataset_folder(row)
    if not folder.is_dir():
        raise CorruptDataError(f"dataset {row.id} folder {folder} is missing")
    return validate_folder(folder)


def load_rollouts(row: Dataset) -> dict[str, np.ndarray]:
    load_metadata(row)
    arrays = load_npz(dataset_folder(row) / "rollouts.npz")
    check_shapes(arrays, step_keys=ROLLOUT_STEP_KEYS, item_keys=ROLLOUT_EPISODE_KEYS,
                 what=f"dataset {row.id} rollouts")
    return arrays


def load_segments(row: Dataset, rollouts: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
    """The (episode, start) references; with `rollouts`, checked to lie inside them."""
    arrays = load_npz(dataset_folder(row) / "segments.npz")
    if any(k not in arrays for k in SEGMENT_KEYS):
        raise CorruptDataError(f"dataset {row.id} segments file lacks {SEGMENT_KEYS}")
    if len(arrays["episode"]) != row.n_segments or len(arrays["start"]) != row.n_segments:
        raise CorruptDataError(
            f"dataset {row.id}: {len(arrays['episode'])} segments on disk, {row.n_segments} registered"
        )
    if rollouts is not None:
        episodes, horizon = rollouts["obs"].shape[:2]
        ep, start = arrays["episode"], arrays["start"]
        bad = np.flatnonzero((ep < 0) | (ep >= episodes) | (start < 0) | (start + row.segment_len > horizon))
        if len(bad):
            i = int(bad[0])
            raise CorruptDataError(
                f"dataset {row.id}: segment {i} is (episode {int(ep[i])}, start {int(start[i])}), outside "
                f"{episodes} episodes of {horizon} steps with segments of {row.segment_len}")
    return arrays


def check_arrays(row: Dataset) -> None:
    """Read a dataset's array files whole and check them; what creates rows for a dataset calls it
    first, so a corrupt dataset gets nothing new registered."""
    load_segments(row, load_rollouts(row))


def content_digest(row: Dataset) -> str:
    """sha256 over the dataset's arrays (rollouts, then segments; each array's name, dtype, shape
    and bytes, names sorted): equal for two datasets exactly when their data are, whatever order
    or compression their files were written with."""
    rollouts = load_rollouts(row)
    return arrays_digest({"rollouts": rollouts, "segments": load_segments(row, rollouts)})


def segment_arrays(row: Dataset, keys: tuple[str, ...] = ("obs", "action"),
                   indices: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Segments (all, or those at `indices`) as (K, T, ...) arrays, plus per-segment episode fields."""
    rollouts = load_rollouts(row)
    segs = load_segments(row, rollouts)
    if indices is not None:
        segs = {k: v[np.asarray(indices, dtype=np.int64)] for k, v in segs.items()}
    out = gather_segments(rollouts, segs["episode"], segs["start"], row.segment_len, keys)
    for k in ROLLOUT_EPISODE_KEYS:
        out[k] = rollouts[k][segs["episode"]]
    out["episode"] = segs["episode"]
    out["start"] = segs["start"]
    return out


def describe(row: Dataset, with_metadata: bool = False) -> dict[str, Any]:
    d: dict[str, Any] = {
        "id": row.id, "name": row.name, "task": row.task, "path": row.path,
        "segment_len": row.segment_len, "horizon": row.horizon, "episodes": row.n_episodes,
        "segments": row.n_segments, "seed": row.seed, "source": row.source,
        "created_at": row.created_at.isoformat(),
    }
    if with_metadata:
        d["metadata"] = load_metadata(row)
    return d
