"""The data folder layout. Everything lives under PAWS_DATA_DIR (default ./paws-data):

    paws.sqlite                      the label store (unless PAWS_DATABASE_URL names another)
    datasets/<id>/metadata.json      a self-describing dataset (format version, env spec, counts)
    datasets/<id>/rollouts.npz       per-step arrays (E, H, ...) and per-episode fields
    datasets/<id>/segments.npz       segment references (episode, start) into the rollouts
    clips/<dataset id>/...           rendered clips
    runs/<run name>/...              training runs
    tmp/                             staging area for atomic writes
"""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path
from typing import Optional

DEFAULT_DATA_DIR = Path("./paws-data")

_configured: Optional[Path] = None
_configured_url: Optional[str] = None


def configure(data_dir: Optional[Path], database_url: Optional[str] = None) -> None:
    """Use `data_dir` (and the label store at `database_url`) for this process (the server does,
    from its Settings); None goes back to PAWS_DATA_DIR (PAWS_DATABASE_URL) or the default."""
    global _configured, _configured_url
    _configured = None if data_dir is None else Path(data_dir).resolve()
    _configured_url = database_url or None


@lru_cache(maxsize=16)
def _resolved(text: str, cwd: str) -> Path:
    return (Path(cwd) / text).resolve()


def _root() -> Path:
    """The data folder's path, without touching the disk (every store session asks for it)."""
    return _configured or _resolved(os.environ.get("PAWS_DATA_DIR") or str(DEFAULT_DATA_DIR), os.getcwd())


def data_dir() -> Path:
    """The configured data folder, else PAWS_DATA_DIR, else ./paws-data; made if missing."""
    path = _root()
    path.mkdir(parents=True, exist_ok=True)
    return path


_made: set[Path] = set()


def db_path() -> Path:
    """The SQLite store's file; its folder is made the first time a process asks for it here
    (and again whenever the store is opened)."""
    root = _root()
    if root not in _made:
        root.mkdir(parents=True, exist_ok=True)
        _made.add(root)
    return root / "paws.sqlite"


def database_url() -> str:
    """The label store: the configured URL, else PAWS_DATABASE_URL, else the SQLite file in the
    data folder. `postgresql+psycopg://user:password@host:port/name` names a PostgreSQL database."""
    return _configured_url or os.environ.get("PAWS_DATABASE_URL") or _sqlite_url(_root())


@lru_cache(maxsize=16)
def _sqlite_url(root: Path) -> str:  # asked on every request: paths are slow to join and print
    return f"sqlite:///{db_path()}"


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
