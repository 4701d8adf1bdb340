"""The committed small data folder the storage and server tests share (tests/fixtures/small_data.py)
is what the current code reads and what the current pipeline makes: its stores are at the newest
schema revision with the models' schema, its dataset at the current format with sound arrays, its
clips where the store says; and remade by the real pipeline it comes out the same. When one of
these fails, remake it: `python -m tests.fixtures.small_data`."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import numpy as np
import pytest
import sqlalchemy as sa
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from sqlmodel import select

from storage import db, models
from storage.arrays import load_npz
from storage.datasets import FORMAT_VERSION, check_arrays, dataset_folder, get_dataset, load_metadata
from storage.labels import comparisons, get_batch
from storage.models import Clip
from tests.fixtures import small_data

REMAKE = "remake it: python -m tests.fixtures.small_data"


def _dataset_folder(folder: Path) -> Path:
    (found,) = (folder / "datasets").iterdir()
    return found


def test_it_is_small():
    size = sum(f.stat().st_size for f in small_data.FOLDER.rglob("*") if f.is_file())
    assert size < 1_500_000, f"tests/fixtures/small-data holds {size} bytes"


@pytest.mark.parametrize("with_batch", [False, True])
def test_its_stores_are_the_models_schema_at_the_newest_revision(tmp_path, with_batch):
    small_data.load(tmp_path / "d", with_batch=with_batch)
    eng = sa.create_engine(f"sqlite:///{tmp_path / 'd' / 'paws.sqlite'}")  # not db.engine: that would migrate it
    try:
        with eng.connect() as conn:
            assert db.revision(conn) == db.head() == small_data.info()["schema_revision"], REMAKE
            diffs = compare_metadata(MigrationContext.configure(conn, opts={"compare_type": True}), models.metadata)
    finally:
        eng.dispose()
    assert diffs == [], REMAKE


def test_it_loads_with_the_current_code(data_dir):
    made = small_data.load(data_dir, with_batch=True)
    assert made["dataset_format_version"] == FORMAT_VERSION, REMAKE
    spec = small_data.SPEC
    with db.session() as s:
        ds = get_dataset(s, made["dataset_id"])
        assert (ds.task, ds.seed, ds.n_segments) == (spec["dataset"]["task"], spec["dataset"]["seed"],
                                                     spec["dataset"]["segments"])
        check_arrays(ds)  # the format version and every array's shape
        meta = load_metadata(ds)
        assert [lv["behaviour"]["kind"] for lv in meta["levels"]] == ["scripted"] * 4
        assert meta["counts"]["episodes"] == 4 * spec["dataset"]["episodes_per_level"]
        batch = get_batch(s, made["batch_id"])
        assert batch.n_pairs == len(comparisons(s, batch.id)) == small_data.N_PAIRS
        clips = s.exec(select(Clip)).all()
        assert len(clips) == 2 * small_data.N_PAIRS and {c.status for c in clips} == {"rendered"}
        assert {c.size for c in clips} == {spec["batch"]["size"]}
        for c in clips:
            assert c.path is not None
            assert (data_dir / "clips" / c.path).stat().st_size == c.bytes, c.path
        assert dataset_folder(ds).resolve() == _dataset_folder(data_dir).resolve()


# --- remade by the pipeline, it is the same ------------------------------------------------------

VOLATILE_META = {"created_at", "name", "git_revision"}  # when and from which revision it was made


def _rows(sqlite_file: Path) -> dict[str, list[dict]]:
    """Every table's rows, without the columns that say when or how many bytes (an encoder's)."""
    conn = sqlite3.connect(sqlite_file)
    conn.row_factory = sqlite3.Row
    try:
        tables = [r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table' ORDER BY name")]
        return {t: [{k: r[k] for k in r.keys() if not k.endswith("_at") and k != "bytes"}
                    for r in conn.execute(f'SELECT * FROM "{t}" ORDER BY 1')] for t in tables}
    finally:
        conn.close()


@pytest.mark.sim
@pytest.mark.render
@pytest.mark.slow
def test_the_pipeline_makes_it_again(tmp_path):
    made = small_data.make(tmp_path / "again")
    old, new = small_data.FOLDER, tmp_path / "again"
    assert small_data.info(new) == small_data.info(old), REMAKE
    a, b = _dataset_folder(old), _dataset_folder(new)
    meta_a, meta_b = (json.loads((f / "metadata.json").read_text()) for f in (a, b))
    assert {k: v for k, v in meta_b.items() if k not in VOLATILE_META} == \
        {k: v for k, v in meta_a.items() if k not in VOLATILE_META}, REMAKE
    for name in ("rollouts.npz", "segments.npz"):
        x, y = load_npz(a / name), load_npz(b / name)
        assert sorted(x) == sorted(y), REMAKE
        for k in x:
            assert (x[k].dtype, x[k].shape) == (y[k].dtype, y[k].shape), f"{name}:{k}; {REMAKE}"
            np.testing.assert_allclose(y[k], x[k], rtol=1e-5, atol=1e-6, err_msg=f"{name}:{k}; {REMAKE}")
    for dump in ("store-dataset.sql", "store-rendered.sql"):
        for folder in (old, new):
            small_data.restore((folder / dump).read_text(), tmp_path / "stores" / folder.name / dump / "paws.sqlite")
        rows_a, rows_b = (_rows(tmp_path / "stores" / f.name / dump / "paws.sqlite") for f in (old, new))
        for rows in (rows_a, rows_b):  # the dataset's name and folder say when it was made
            for r in rows["dataset"]:
                del r["name"], r["path"]
        assert rows_b == rows_a, f"{dump}; {REMAKE}"
    clips_a = sorted(p.relative_to(old) for p in (old / "clips").rglob("*.mp4"))
    assert clips_a == sorted(p.relative_to(new) for p in (new / "clips").rglob("*.mp4")), REMAKE
    assert len(clips_a) == 2 * small_data.N_PAIRS and made["batch_id"] == small_data.info()["batch_id"]
