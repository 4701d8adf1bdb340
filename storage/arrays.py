"""Array files: compressed .npz written atomically, and segment gathering."""

from __future__ import annotations

import os
import zipfile
from pathlib import Path

import numpy as np


class CorruptDataError(ValueError):
    """A data file is missing, unreadable or inconsistent."""


def save_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write `arrays` to `path` atomically (a temporary file, then a rename)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".part")
    with open(tmp, "wb") as f:
        np.savez_compressed(f, allow_pickle=True, **arrays)  # the default; named so **arrays can't be it
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def load_npz(path: Path) -> dict[str, np.ndarray]:
    path = Path(path)
    if not path.is_file():
        raise CorruptDataError(f"missing array file {path}")
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as e:
        raise CorruptDataError(f"cannot read array file {path}: {e}") from e


def gather_segments(
    rollouts: dict[str, np.ndarray], episode: np.ndarray, start: np.ndarray, length: int,
    keys: tuple[str, ...],
) -> dict[str, np.ndarray]:
    """Materialise segments as (K, T, ...) arrays from per-step rollout arrays (E, H, ...)."""
    episode = np.asarray(episode, dtype=np.int64)
    steps = np.asarray(start, dtype=np.int64)[:, None] + np.arange(length)[None, :]  # (K, T)
    return {k: rollouts[k][episode[:, None], steps] for k in keys}
