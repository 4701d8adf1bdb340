"""A full disk: the data folder (the SQLite store with it) on a tmpfs of 8 MiB that the test mounts
(as root; elsewhere the tests skip, saying why) and then fills with a file until a write gets
ENOSPC. Label answers end with 507, `paws import` and `paws export` with one `error:` line; none
leaves a dataset, an export or a staged folder behind, the store passes SQLite's integrity check,
and once the file is removed the same requests and commands succeed, each label stored once."""

from __future__ import annotations

import errno
import os
import shutil
import subprocess
import uuid
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from typer.testing import CliRunner

from bench.faults_pg import setup
from cli.main import app as paws_app
from server.app import create_app
from server.settings import Settings
from storage import db, paths

FIXTURE = Path(__file__).resolve().parents[1] / "storage" / "fixtures" / "export-v1"
ADMIN = "full-disk-admin"


@pytest.fixture
def small_disk(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, request: pytest.FixtureRequest):
    """A tmpfs (8 MiB, or the `disk_mib` mark's size) as the data folder's file system; the data
    folder is its `paws-data`."""
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    mark = request.node.get_closest_marker("disk_mib")
    mnt = tmp_path / "disk"
    mnt.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={mark.args[0] if mark else 8}m", "tmpfs", str(mnt)],
                          capture_output=True, text=True)
    if done.returncode:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
    data = mnt / "paws-data"
    monkeypatch.setenv("PAWS_DATA_DIR", str(data))
    try:
        yield data
    finally:
        db.dispose(data / "paws.sqlite")
        subprocess.run(["umount", "-l", str(mnt)], check=True)


def fill(folder: Path) -> Path:
    """A file that takes every free block of the file system under `folder`."""
    filler = folder.parent / "filler"
    with open(filler, "wb", buffering=0) as f:
        for size in (1 << 16, 1 << 12, 1):
            try:
                while True:
                    f.write(b"\0" * size)
            except OSError as e:
                assert e.errno == errno.ENOSPC, e
    return filler


def integrity(data: Path) -> str:
    with db.plain(data / "paws.sqlite") as p:
        return p.scalar("PRAGMA integrity_check")


@pytest.mark.faults
def test_labels_on_a_full_disk_are_507_and_go_in_once_space_is_freed(small_disk: Path):
    url = db.database_url(small_disk / "paws.sqlite")
    batch, (token,) = setup(url, pairs=400, annotators=1)
    acked: dict[str, int] = {}
    statuses: list[int] = []
    with TestClient(create_app(Settings(admin_token=ADMIN, data_dir=small_disk))) as c:
        c.headers["Authorization"] = f"Bearer {token}"

        def answer() -> tuple[int, dict]:
            nxt = c.get(f"/api/label/next?batch={batch}&n=1")
            statuses.append(nxt.status_code)
            if nxt.status_code != 200:
                return nxt.status_code, {}
            body = {"comparison_id": nxt.json()["comparisons"][0]["id"], "choice": "left",
                    "request_id": uuid.uuid4().hex}
            return post(body), body

        def post(body: dict) -> int:
            r = c.post("/api/label", json=body)
            statuses.append(r.status_code)
            if r.status_code == 200:
                acked[body["request_id"]] = r.json()["id"]
            else:
                assert r.json()["detail"].startswith("no space left"), r.text
            return r.status_code

        for _ in range(5):
            assert answer()[0] == 200
        filler = fill(small_disk)
        # SQLite may still have room in its own files (a WAL it reuses): answers go on until it has none.
        for _ in range(400):
            code, pending = answer()
            if code != 200:
                break
        assert code == 507 and set(statuses) <= {200, 507}, statuses
        filler.unlink()
        if pending:  # the answer that got 507, sent again as a client would
            assert post(pending) == 200
        for _ in range(5):
            assert answer()[0] == 200
    with db.plain(url) as p:
        rows = p.rows("SELECT request_id, id FROM label")
    assert sorted(rows) == sorted(acked.items()) and len(acked) >= 10
    assert integrity(small_disk) == "ok"


def paws(*args: str) -> tuple[int, str]:
    r = CliRunner().invoke(paws_app, list(args))
    return r.exit_code, r.stderr


@pytest.mark.faults
def test_import_and_export_on_a_full_disk_leave_nothing_half_written(small_disk: Path):
    paths.configure(small_disk)
    db.engine()  # the store made while there is room
    out = small_disk.parent / "out"

    def leftovers() -> list[str]:
        found = [p for p in (small_disk / "tmp").glob("*")] if (small_disk / "tmp").is_dir() else []
        found += [p for p in (small_disk / "datasets").glob("*")] if (small_disk / "datasets").is_dir() else []
        return sorted(str(p.relative_to(small_disk.parent)) for p in found + list(small_disk.parent.glob(".out*")))

    filler = fill(small_disk)
    code, err = paws("import", str(FIXTURE))
    assert code == 2 and err.startswith("error: no space left") and "Traceback" not in err, err
    assert leftovers() == [] and integrity(small_disk) == "ok"
    with db.plain() as p:
        assert p.scalar("SELECT count(*) FROM dataset") == 0
    filler.unlink()
    code, err = paws("import", str(FIXTURE))
    assert code == 0, err

    filler = fill(small_disk)
    code, err = paws("export", "--dataset", "1", "--out", str(out))
    assert code == 2 and err.startswith("error: no space left") and "Traceback" not in err, err
    assert not out.exists() and [p for p in leftovers() if not p.startswith("paws-data/datasets/")] == []
    filler.unlink()
    code, err = paws("export", "--dataset", "1", "--out", str(out))
    assert code == 0 and (out / "metadata.json").is_file(), err
    assert integrity(small_disk) == "ok"


@pytest.mark.faults
@pytest.mark.slow
def test_dataset_create_on_a_full_disk_registers_nothing(small_disk: Path):
    paths.configure(small_disk)
    db.engine()
    args = ("dataset", "create", "--task", "door-open-v3", "--episodes-per-level", "1", "--segments", "20",
            "--segment-len", "16", "--horizon", "40", "--behaviour", "scripted", "--workers", "1")
    filler = fill(small_disk)
    code, err = paws(*args)  # (a progress bar on stderr first)
    assert code == 2 and err.strip().splitlines()[-1].startswith("error: no space left") and "Traceback" not in err, err
    assert not any((small_disk / "tmp").glob("*")) and not any((small_disk / "datasets").glob("*"))
    with db.plain() as p:
        assert p.scalar("SELECT count(*) FROM dataset") == 0
    assert integrity(small_disk) == "ok"
    filler.unlink()
    code, err = paws(*args)
    assert code == 0, err
    with db.plain() as p:
        assert p.scalar("SELECT count(*) FROM dataset") == 1


@pytest.mark.faults
@pytest.mark.slow
@pytest.mark.render
@pytest.mark.disk_mib(64)
def test_clip_rendering_on_a_full_disk_leaves_no_partial_clip(small_disk: Path, _session_dataset):
    from storage import clips as clipstore
    from storage.batchspec import BatchSpec
    from trainer.labelling.batches import make_batch_here
    from trainer.labelling.clips import render_batch

    shutil.copytree(_session_dataset[0], small_disk)
    paths.configure(small_disk)
    batch, _job = make_batch_here(BatchSpec(dataset_id=_session_dataset[1], n_pairs=3, size=64, seed=5,
                                            min_viewing=False))
    filler = fill(small_disk)
    try:
        result = render_batch(batch.id, workers=1)
        print(result)
        assert result["rendered"] == 0 and result["failed"] == 6, result
    except Exception as e:  # noqa: BLE001 - the store's own file full too: the render stops with it
        print(repr(e))
        assert "full" in str(e) or getattr(e, "errno", None) == errno.ENOSPC, e
    with db.session() as s:
        rows = clipstore.batch_clips(s, batch_id=batch.id)
    assert not [r for r in rows if r.status == "rendered"], rows
    clips = list((small_disk / "clips").rglob("*")) if (small_disk / "clips").is_dir() else []
    assert not [c for c in clips if c.is_file()], clips
    filler.unlink()
    again = render_batch(batch.id, workers=1, retry_failed=True)
    assert again["rendered"] + again["failed"] <= 6 and again["failed"] == 0, again
    with db.session() as s:
        rows = clipstore.batch_clips(s, batch_id=batch.id)
    assert [r.status for r in rows] == ["rendered"] * 6
    assert all((small_disk / "clips" / r.path).stat().st_size == r.bytes for r in rows)
    assert integrity(small_disk) == "ok"
