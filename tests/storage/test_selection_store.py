"""The store's side of active selection: fresh candidate pairs, selection records, pending batches,
and an existing SQLite file gaining the batch table's new columns with every row kept."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import numpy as np
import pytest

from storage import db
from storage import labels as store
from storage.models import Dataset
from storage.pairs import fresh_pairs, pair_key

pytestmark = pytest.mark.backends  # each test runs on SQLite and on PostgreSQL


def test_fresh_pairs_skip_the_excluded_and_repeat_nothing():
    exclude = {pair_key(a, b) for a, b in [(0, 1), (2, 3), (5, 4)]}
    for n_segments, n in ((6, 12), (6, 100), (1000, 50)):
        got = fresh_pairs(n_segments, n, exclude, np.random.default_rng(0))
        keys = [pair_key(int(a), int(b)) for a, b in got]
        assert len(set(keys)) == len(keys) and not set(keys) & exclude
        assert (got[:, 0] != got[:, 1]).all() and ((0 <= got) & (got < n_segments)).all()
        assert len(got) == min(n, n_segments * (n_segments - 1) // 2 - len(exclude))
    a = fresh_pairs(1000, 50, exclude, np.random.default_rng(3))
    np.testing.assert_array_equal(a, fresh_pairs(1000, 50, exclude, np.random.default_rng(3)))
    with pytest.raises(ValueError, match="at least 2 segments"):
        fresh_pairs(1, 1, set(), np.random.default_rng(0))


def _dataset(s, name: str, n_segments: int = 10) -> int:
    row = Dataset(name=name, task="door-open-v3", path=f"datasets/{name}", segment_len=64, horizon=250,
                  n_episodes=1, n_segments=n_segments, seed=0)
    s.add(row)
    s.flush()
    assert row.id is not None
    return row.id


def test_selection_records_and_pending_batches(data_dir):
    with db.session() as s:
        ds, other = _dataset(s, "a"), _dataset(s, "b")
        first = store.create_batch(s, dataset_id=ds, pairs=[(0, 1), (2, 3), (4, 5)], scheme="sparse", seed=0,
                                   name="first")
        empty = store.create_batch(s, dataset_id=ds, pairs=[(6, 7)], scheme="sparse", seed=1, name="empty")
        foreign = store.create_batch(s, dataset_id=other, pairs=[(0, 1)], scheme="sparse", seed=0, name="f")
        who, _ = store.create_annotator(s, "alice")
        comps = store.comparisons(s, first.id)
        store.write_labels(s, labeller_id=who.id, labels=[
            store.LabelIn(comparison_id=comps[0].id, choice="left"),
            store.LabelIn(comparison_id=comps[1].id, choice="skip"),
            store.LabelIn(comparison_id=comps[2].id, choice="right")])
        rec = store.selection_record(s, dataset_id=ds, scheme="disagreement", from_batches=[first.id, first.id],
                                     members=3, diversity=True, seed=7)
        assert rec["from_batches"] == [first.id] and rec["n_labels"] == 2 and rec["members"] == 3
        prefs = store.selection_labels(s, dataset_id=ds, label_ids=rec["label_ids"])
        assert prefs["seg_1"].tolist() == [0, 4] and prefs["label"].tolist() == [0.0, 1.0]
        with pytest.raises(ValueError, match="unknown selection scheme 'sparse'"):
            store.selection_record(s, dataset_id=ds, scheme="sparse", from_batches=[first.id])
        with pytest.raises(ValueError, match="name the batches"):
            store.selection_record(s, dataset_id=ds, scheme="entropy", from_batches=[])
        with pytest.raises(ValueError, match=f"batch {foreign.id} is not a batch of dataset {ds}"):
            store.selection_record(s, dataset_id=ds, scheme="entropy", from_batches=[first.id, foreign.id])
        with pytest.raises(ValueError, match="have no labels yet"):
            store.selection_record(s, dataset_id=ds, scheme="entropy", from_batches=[empty.id])
        with pytest.raises(store.NotFound, match="no batch with id 99"):
            store.selection_record(s, dataset_id=ds, scheme="entropy", from_batches=[99])
        assert store.selection_record(s, dataset_id=ds, scheme="uniform", from_batches=[])["label_ids"] == []

        pending = store.create_batch(s, dataset_id=ds, pairs=[], scheme="entropy", seed=7, name="p",
                                     selection=rec, n_pairs=2)
        assert pending.status == "pending" and pending.n_pairs == 2 and store.comparisons(s, pending.id) == []
        with pytest.raises(store.PairsTaken, match="entered another batch"):
            store.fill_batch(s, batch_id=pending.id, pairs=[(1, 0), (8, 9)], selection=rec)
        with pytest.raises(ValueError, match="wants 2 pairs, got 1"):
            store.fill_batch(s, batch_id=pending.id, pairs=[(8, 9)], selection=rec)
        done = store.fill_batch(s, batch_id=pending.id, pairs=[(8, 9), (0, 9)], selection={**rec, "candidates": 5})
        assert done.status == "ready" and done.selection["candidates"] == 5
        assert [(c.seg_1, c.seg_2) for c in store.comparisons(s, pending.id)] == [(8, 9), (0, 9)]
        assert {(0, 9), (8, 9), (0, 1)} <= store.used_pairs(s, dataset_id=ds)
        with pytest.raises(ValueError, match="is ready, not pending"):
            store.fill_batch(s, batch_id=pending.id, pairs=[(3, 9), (2, 9)], selection=rec)
        # a drawn batch is found again by scheme, size and seed; a selected one never is
        assert store.find_batch(s, dataset_id=ds, scheme="entropy", n_pairs=2, seed=7) is None
        assert store.find_batch(s, dataset_id=ds, scheme="sparse", n_pairs=3, seed=0).id == first.id
        failed = store.create_batch(s, dataset_id=ds, pairs=[], scheme="uniform", seed=0, name="q",
                                    selection=rec, n_pairs=1)
        store.fail_batch(s, batch_id=failed.id, error="ValueError: no pairs left")
        assert store.get_batch(s, failed.id).status == "failed"


# The batch table as stores made before selections have it.
OLD_BATCH = """CREATE TABLE batch (id INTEGER NOT NULL, dataset_id INTEGER NOT NULL, name VARCHAR NOT NULL,
scheme VARCHAR NOT NULL, n_pairs INTEGER NOT NULL, seed INTEGER NOT NULL, labels_per_pair INTEGER NOT NULL,
created_at DATETIME NOT NULL, PRIMARY KEY (id), FOREIGN KEY(dataset_id) REFERENCES dataset (id))"""


def test_an_existing_store_gains_the_new_columns_and_keeps_its_rows(tmp_path: Path):
    path = tmp_path / "old.sqlite"
    con = sqlite3.connect(path)
    con.execute("""CREATE TABLE dataset (id INTEGER NOT NULL, name VARCHAR NOT NULL, task VARCHAR NOT NULL,
        path VARCHAR NOT NULL, segment_len INTEGER NOT NULL, horizon INTEGER NOT NULL, n_episodes INTEGER NOT NULL,
        n_segments INTEGER NOT NULL, seed INTEGER NOT NULL, source VARCHAR NOT NULL, created_at DATETIME NOT NULL,
        PRIMARY KEY (id))""")
    con.execute(OLD_BATCH)
    con.execute("INSERT INTO dataset VALUES (1, 'd', 'door-open-v3', 'datasets/d', 64, 250, 1, 10, 0, "
                "'generated', '2026-01-01 00:00:00')")
    con.execute("INSERT INTO batch VALUES (1, 1, 'old', 'sparse', 3, 0, 1, '2026-01-01 00:00:00')")
    con.commit()
    con.close()
    with db.session(path) as s:
        old = store.get_batch(s, 1)
        assert (old.name, old.scheme, old.n_pairs, old.status, old.selection, old.select_job_id) == \
            ("old", "sparse", 3, "ready", None, None)
        assert old.gold_fraction == 0.0 and old.min_viewing is True
        assert old.instructions is None and store.task_statement(s, old) == "open a door with a revolving joint by pulling its handle"
        new = store.create_batch(s, dataset_id=1, pairs=[], scheme="entropy", seed=0, name="new",
                                 selection={"scheme": "entropy"}, n_pairs=2)
        assert new.status == "pending"
    cols = {r[1]: r for r in sqlite3.connect(path).execute("PRAGMA table_info(batch)")}
    assert {"status", "selection_json", "select_job_id", "error", "instructions", "gold_fraction", "min_viewing"} <= set(cols)
    assert cols["status"][3] == 1 and cols["status"][4] == "'ready'"  # NOT NULL DEFAULT 'ready'
