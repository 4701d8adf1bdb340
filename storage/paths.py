"""The data folder layout. Everything lives under PAWS_DATA_DIR (default ./paws-data):

    paws.sqlite                      the label store
    datasets/<id>/metadata.json      a self-describing dataset (format version, env spec, counts)
    datasets/<id>/rollouts.npz       per-step arrays (E, H, ...) and per-episode fields
    datasets/<id>/segments.npz       segment references (episode, start) into the rollouts
    clips/<dataset id>/...           rendered clips
    runs/<run name>/...              training runs
    tmp/                             staging area for atomic writes
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Optional

DEFAULT_DATA_DIR = Path("./paws-data")

_configured: Optional[Path] = None


def configure(data_dir: Optional[Path]) -> None:
    """Use `data_dir` for this process (the server does, from its Settings); None goes back to
    PAWS_DATA_DIR or the default."""
    global _configured
    _configured = None if data_dir is None else Path(data_dir).resolve()


def data_dir() -> Path:
    """The configured data folder, else PAWS_DATA_DIR, else ./paws-data; made if missing."""
    path = _configured or Path(os.environ.get("PAWS_DATA_DIR") or DEFAULT_DATA_DIR).resolve()
    path.mkdir(parents=True, exist_ok=True)
    return path


def db_path() -> Path:
    return data_dir() / "paws.sqlite"


def datasets_dir() -> Path:
    return _sub("datasets")


def clips_dir() -> Path:
    return _sub("clips")


def runs_dir() -> Path:
    return _sub("runs")


def tmp_dir() -> Path:
    return _sub("tmp")


def _sub(name: str) -> Path:
    path = data_dir() / name
    path.mkdir(parents=True, exist_ok=True)
    return path
