"""Shared fixtures: a fresh data folder per test, and one small real dataset per session."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(autouse=True)
def _unconfigured_store():
    """A server app configures the data folder for its process; the next test starts afresh."""
    yield
    from storage import paths

    paths.configure(None)


@pytest.fixture
def data_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """An empty data folder (PAWS_DATA_DIR) for one test."""
    d = tmp_path / "paws-data"
    monkeypatch.setenv("PAWS_DATA_DIR", str(d))
    return d


@pytest.fixture(scope="session")
def _session_dataset(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, int]:
    """A small door-open dataset (4 levels x 3 episodes, 60 segments), generated once."""
    d = tmp_path_factory.mktemp("session-data") / "paws-data"
    old = os.environ.get("PAWS_DATA_DIR")
    os.environ["PAWS_DATA_DIR"] = str(d)
    try:
        from trainer.behaviour.datasets import create_dataset

        row = create_dataset("door-open-v3", episodes_per_level=3, segments=60, seed=7, workers=2, behaviour="scripted")
    finally:
        if old is None:
            os.environ.pop("PAWS_DATA_DIR", None)
        else:
            os.environ["PAWS_DATA_DIR"] = old
    return d, row.id


@pytest.fixture
def dataset(_session_dataset: tuple[Path, int], tmp_path: Path,
            monkeypatch: pytest.MonkeyPatch) -> int:
    """A copy of the session's small dataset in this test's own data folder; returns its id."""
    src, dataset_id = _session_dataset
    dst = tmp_path / "paws-data"
    shutil.copytree(src, dst)
    monkeypatch.setenv("PAWS_DATA_DIR", str(dst))
    return dataset_id
