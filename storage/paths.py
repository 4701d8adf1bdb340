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


def data_dir() -> Path:
    path = Path(os.environ.get("PAWS_DATA_DIR", "./paws-data")).resolve()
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
