"""Data files: compressed .npz written atomically, their shapes checked, segment gathering, and the
metadata.json beside them."""

from __future__ import annotations

import hashlib
import json
import os
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

# Per step (E, H, ...) in a dataset's rollouts, per segment (K, T, ...) in an export.
ROLLOUT_STEP_KEYS = (
    "obs", "obs_full", "action", "reward", "success", "qpos", "qvel", "mocap_pos", "mocap_quat",
)
# Per episode (E, ...) in rollouts, per segment (K, ...) in an export.
ROLLOUT_EPISODE_KEYS = ("layout", "episode_seed", "level")


class CorruptDataError(ValueError):
    """A data file is missing, unreadable or inconsistent."""


def save_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write `arrays` to `path` atomically (a temporary file, then a rename)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".part")
    try:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, allow_pickle=True, **arrays)  # the default; named so **arrays can't be it
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)  # a failed write leaves no partial file behind


def load_npz(path: Path) -> dict[str, np.ndarray]:
    path = Path(path)
    if not path.is_file():
        raise CorruptDataError(f"missing array file {path}")
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as e:
        raise CorruptDataError(f"cannot read array file {path}: {e}") from e


def arrays_digest(parts: dict[str, dict[str, np.ndarray]]) -> str:
    """sha256 over named groups of arrays (groups in the order given; in each, every array's name,
    dtype, shape and bytes, names sorted): equal exactly when the arrays are, whatever order or
    compression their files were written with."""
    h = hashlib.sha256()
    for part, arrays in parts.items():
        for name in sorted(arrays):
            a = np.ascontiguousarray(arrays[name])
            h.update(f"{part}/{name}:{a.dtype.str}:{a.shape};".encode())
            h.update(a.tobytes())
    return h.hexdigest()


def gather_segments(
    rollouts: dict[str, np.ndarray], episode: np.ndarray, start: np.ndarray, length: int,
    keys: tuple[str, ...],
) -> dict[str, np.ndarray]:
    """Materialise segments as (K, T, ...) arrays from per-step rollout arrays (E, H, ...)."""
    episode = np.asarray(episode, dtype=np.int64)
    steps = np.asarray(start, dtype=np.int64)[:, None] + np.arange(length)[None, :]  # (K, T)
    return {k: rollouts[k][episode[:, None], steps] for k in keys}


def check_shapes(arrays: dict[str, np.ndarray], *, step_keys: tuple[str, ...], item_keys: tuple[str, ...],
                 what: str) -> tuple[int, int]:
    """Every `step_keys` array is (N, L, ...) and every `item_keys` array (N, ...) with one N and one L;
    returns (N, L). `what` names the file in the error."""
    missing = [k for k in step_keys + item_keys if k not in arrays]
    if missing:
        raise CorruptDataError(f"{what} lacks {missing}")
    first = arrays[step_keys[0]]
    n, length = first.shape[:2] if first.ndim >= 2 else (-1, -1)
    for k in step_keys:
        if arrays[k].ndim < 2 or arrays[k].shape[:2] != (n, length):
            raise CorruptDataError(f"{what}: {k!r} has shape {arrays[k].shape}, expected ({n}, {length}, ...) "
                                   f"as {step_keys[0]!r}")
    for k in item_keys:
        if arrays[k].ndim < 1 or arrays[k].shape[0] != n:
            raise CorruptDataError(f"{what}: {k!r} has shape {arrays[k].shape}, expected ({n}, ...)")
    return int(n), int(length)


def read_metadata(folder: Path, what: str = "folder") -> dict[str, Any]:
    """A folder's metadata.json as a dict; `what` names the folder's kind in the error."""
    path = Path(folder) / "metadata.json"
    if not path.is_file():
        raise CorruptDataError(f"{what} {folder} has no metadata.json")
    try:
        meta = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise CorruptDataError(f"{path} is not valid JSON: {e}") from e
    if not isinstance(meta, dict):
        raise CorruptDataError(f"{path} is not a JSON object")
    return meta
