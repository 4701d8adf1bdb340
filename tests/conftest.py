"""Shared fixtures: a fresh data folder per test, and one small real dataset per session.

The label store of a test is the SQLite file in its data folder. A test marked `backends` runs
once per store backend: on SQLite, and on PostgreSQL, in a database of its own on a throwaway
cluster the session starts (devtools/pgcluster.py) and removes. The PostgreSQL runs need Debian's
`postgresql` package (scripts/setup.sh installs it): without it they fail, saying so, unless
`--backends sqlite` deselects them (for a machine where you cannot install it).

The shared data (`dataset`, and the rendered batch of tests/server) is loaded from the committed
tests/fixtures/small-data (`tests.fixtures.small_data`), so the storage and server tests need no
simulator. With PAWS_TEST_NO_SIM=1 MuJoCo, MetaWorld, gymnasium and torch cannot be imported, in
the test process and in every Python process it starts (tests/fixtures/no_sim), and the tests
marked `sim` or `render` are skipped: `make test` runs tests/storage and tests/server so.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Optional

import pytest

from tests.fixtures import small_data

os.environ.setdefault("MUJOCO_GL", "egl")

NO_SIM = os.environ.get("PAWS_TEST_NO_SIM") == "1"
if NO_SIM:
    _blocker = Path(__file__).resolve().parent / "fixtures" / "no_sim"
    _spec = importlib.util.spec_from_file_location("sitecustomize", _blocker / "sitecustomize.py")
    assert _spec is not None and _spec.loader is not None
    _spec.loader.exec_module(importlib.util.module_from_spec(_spec))  # blocks them in this process
    os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(_blocker), os.environ.get("PYTHONPATH")]))

BACKENDS = ("sqlite", "postgresql")


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--backends", default=",".join(BACKENDS),
                     help="store backends for the tests marked `backends` (default: sqlite,postgresql; "
                          "`--backends sqlite` skips PostgreSQL where it cannot be installed)")


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "backends: runs once per store backend of --backends (SQLite, PostgreSQL)")
    chosen = [b.strip() for b in config.getoption("--backends").split(",") if b.strip()]
    unknown = [b for b in chosen if b not in BACKENDS]
    if unknown or not chosen:
        raise pytest.UsageError(f"--backends takes {', '.join(BACKENDS)}, got {config.getoption('--backends')!r}")
    config.paws_backends = chosen  # type: ignore[attr-defined]


def pytest_report_header(config: pytest.Config) -> list[str]:
    lines = ["store backends: " + ", ".join(config.paws_backends)]  # type: ignore[attr-defined]
    if NO_SIM:
        lines.append("PAWS_TEST_NO_SIM=1: mujoco, metaworld, gymnasium and torch blocked; `sim` and `render` tests skipped")
    return lines


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if not NO_SIM:
        return
    skip = pytest.mark.skip(reason="needs the simulator or torch (PAWS_TEST_NO_SIM=1)")
    for item in items:
        if item.get_closest_marker("sim") or item.get_closest_marker("render"):
            item.add_marker(skip)


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    if "backend" in metafunc.fixturenames and metafunc.definition.get_closest_marker("backends"):
        metafunc.parametrize("backend", metafunc.config.paws_backends, indirect=True)  # type: ignore[attr-defined]


@pytest.fixture
def backend(request: pytest.FixtureRequest) -> str:
    """The store backend of this test: `sqlite` unless the test is marked `backends`."""
    return getattr(request, "param", "sqlite")


@pytest.fixture(scope="session")
def pg_cluster() -> Iterator:
    """A PostgreSQL cluster for the session; fails (not skips) where PostgreSQL is missing."""
    from devtools.pgcluster import Cluster, NoPostgres

    try:
        cluster = Cluster().start()
    except NoPostgres as e:
        pytest.fail(f"{e}. To run the tests without PostgreSQL: pytest --backends sqlite", pytrace=False)
    cluster.templates = {}
    yield cluster
    cluster.stop()


def _template(cluster, sqlite_store: Optional[Path]) -> str:
    """A database with the rows of this SQLite store (None: no rows), made once per session."""
    from storage import db

    key = str(sqlite_store)
    if key not in cluster.templates:
        name = cluster.create_database()
        url = cluster.url(name)
        db.engine(url)  # migrated
        if sqlite_store is not None:
            db.copy_store(sqlite_store, url)
            db.dispose(sqlite_store)
        db.dispose(url)  # a template has no one connected
        cluster.templates[key] = name
    return cluster.templates[key]


def use_store(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch, backend: str,
              rows_of: Optional[Path] = None) -> Optional[str]:
    """Point PAWS_DATABASE_URL at this test's store: on PostgreSQL a database of its own with the
    rows of the SQLite store `rows_of` (None: empty), dropped after the test; on SQLite nothing
    (the file in the data folder). Returns the URL (None on SQLite)."""
    if backend == "sqlite":
        return None
    from storage import db

    cluster = request.getfixturevalue("pg_cluster")
    name = cluster.create_database(template=_template(cluster, rows_of))
    url = cluster.url(name)
    monkeypatch.setenv("PAWS_DATABASE_URL", url)

    def drop() -> None:
        db.dispose(url)
        cluster.drop_database(name)
    request.addfinalizer(drop)
    return url


@pytest.fixture(autouse=True)
def _unconfigured_store():
    """A server app configures the data folder for its process; the next test starts afresh."""
    yield
    from storage import paths

    paths.configure(None)


@pytest.fixture
def data_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, backend: str, request: pytest.FixtureRequest) -> Path:
    """An empty data folder (PAWS_DATA_DIR) and store for one test."""
    d = tmp_path / "paws-data"
    monkeypatch.setenv("PAWS_DATA_DIR", str(d))
    use_store(request, monkeypatch, backend)
    return d


@pytest.fixture(scope="session")
def _session_dataset(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, int]:
    """The committed small door-open dataset (4 levels x 3 episodes, 60 segments, made by the real
    pipeline: tests/fixtures/small_data.py) in a data folder of the session, with its store."""
    d = tmp_path_factory.mktemp("session-data") / "paws-data"
    return d, small_data.load(d, with_batch=False)["dataset_id"]


@pytest.fixture
def dataset(_session_dataset: tuple[Path, int], tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
            backend: str, request: pytest.FixtureRequest) -> int:
    """A copy of the session's small dataset in this test's own data folder and store; returns its id."""
    src, dataset_id = _session_dataset
    dst = tmp_path / "paws-data"
    shutil.copytree(src, dst)
    monkeypatch.setenv("PAWS_DATA_DIR", str(dst))
    use_store(request, monkeypatch, backend, rows_of=src / "paws.sqlite")
    return dataset_id


@pytest.fixture
def move_to(monkeypatch: pytest.MonkeyPatch, backend: str, request: pytest.FixtureRequest):
    """move_to(folder): the test goes on in another data folder, with an empty store of its own."""
    def move(folder: Path) -> None:
        monkeypatch.setenv("PAWS_DATA_DIR", str(folder))
        use_store(request, monkeypatch, backend)
    return move
