"""Dataset folders and their registry rows.

A dataset folder describes itself (DESIGN.md section 4.7): `metadata.json` carries the format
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
from pathlib import Path
from typing import Any

import numpy as np
from sqlmodel import Session, col, select

from storage import paths
from storage.arrays import CorruptDataError, gather_segments, load_npz
from storage.models import Dataset

log = logging.getLogger(__name__)

FORMAT_VERSION = 1
ROLLOUT_STEP_KEYS = (
    "obs", "obs_full", "action", "reward", "success", "qpos", "qvel", "mocap_pos", "mocap_quat",
)
ROLLOUT_EPISODE_KEYS = ("layout", "episode_seed", "level")
SEGMENT_KEYS = ("episode", "start")
LABEL_CONVENTION = {
    "choices": ["left", "right", "equal", "skip"],
    "label": "probability that segment 2 (right) is preferred: right 1.0, left 0.0, equal 0.5; "
    "skip is not a label",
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


def register_staged(s: Session, stage: Path, metadata: dict[str, Any], *, source: str) -> Dataset:
    """Move a fully written staged folder into datasets/ and register it in one step."""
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
    meta_path = Path(folder) / "metadata.json"
    if not meta_path.is_file():
        raise CorruptDataError(f"dataset folder {folder} has no metadata.json")
    try:
        meta = json.loads(meta_path.read_text())
    except json.JSONDecodeError as e:
        raise CorruptDataError(f"{meta_path} is not valid JSON: {e}") from e
    if meta.get("format_version") != FORMAT_VERSION:
        raise CorruptDataError(
            f"{meta_path}: format_version {meta.get('format_version')!r}, expected {FORMAT_VERSION}"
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
    missing = [k for k in ROLLOUT_STEP_KEYS + ROLLOUT_EPISODE_KEYS if k not in arrays]
    if missing:
        raise CorruptDataError(f"dataset {row.id} rollouts lack {missing}")
    return arrays


def load_segments(row: Dataset) -> dict[str, np.ndarray]:
    arrays = load_npz(dataset_folder(row) / "segments.npz")
    if any(k not in arrays for k in SEGMENT_KEYS):
        raise CorruptDataError(f"dataset {row.id} segments file lacks {SEGMENT_KEYS}")
    if len(arrays["episode"]) != row.n_segments:
        raise CorruptDataError(
            f"dataset {row.id}: {len(arrays['episode'])} segments on disk, {row.n_segments} registered"
        )
    return arrays


def segment_arrays(row: Dataset, keys: tuple[str, ...] = ("obs", "action"),
                   indices: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Segments (all, or those at `indices`) as (K, T, ...) arrays, plus per-segment episode fields."""
    rollouts = load_rollouts(row)
    segs = load_segments(row)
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
