"""The store on both backends: migrations (a fresh store is the models' schema; a store made
before migrations is adopted with its rows; several processes opening one store migrate it once),
64-bit integers, and concurrent writers: job claims and leases with labels, no pair leased past
its labels_per_pair, no label lost or duplicated, selections filling batches at once never storing
one pair twice, labellers made by one name at once being one row."""

from __future__ import annotations

import threading
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
import sqlalchemy as sa
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from sqlalchemy import update
from sqlmodel import Session, select

from storage import annotation, db, jobs, models
from storage import labels as store
from storage.clips import set_batch_view
from storage.models import Clip, Comparison, Dataset, Label

pytestmark = pytest.mark.backends  # each test runs on SQLite and on PostgreSQL


def _dataset(s: Session, n_segments: int = 40) -> int:
    row = Dataset(name=f"d{uuid.uuid4().hex[:6]}", task="door-open-v3", path="datasets/x", segment_len=64,
                  horizon=250, n_episodes=1, n_segments=n_segments, seed=db.MAX_INTEGER)
    s.add(row)
    s.flush()
    return models.row_id(row)


def test_a_fresh_store_is_the_models_schema_at_the_newest_revision(data_dir):
    eng = db.engine()
    with eng.connect() as conn:
        assert db.revision(conn) == db.head()
        diffs = compare_metadata(MigrationContext.configure(conn, opts={"compare_type": True}), models.metadata)
    assert diffs == []


def test_integers_are_64_bit(data_dir):
    with db.session() as s:
        ds = _dataset(s)
        b = store.create_batch(s, dataset_id=ds, pairs=[(0, 1)], scheme="sparse", seed=db.MAX_INTEGER, name="b")
    with db.session() as s:
        assert store.get_batch(s, b.id).seed == db.MAX_INTEGER
        assert s.get(Dataset, ds).seed == db.MAX_INTEGER


def _emptied(url: str) -> sa.Engine:
    """An engine on the database at `url`, with every table dropped (the test's store is made)."""
    eng = sa.create_engine(url)
    with eng.begin() as c:
        for table in [*reversed(models.metadata.sorted_tables), sa.table("alembic_version")]:
            c.execute(sa.text(f'DROP TABLE IF EXISTS "{table.name}"'))
    return eng


def _old_store(url: str) -> None:
    """A store as the code before migrations made it (create_all, no version table), from a time
    before batches had a task statement, minimum viewing or kept answer counts, with rows in it (ids 1, as the first
    rows of a table get)."""
    old = sa.MetaData()
    for table in models.metadata.sorted_tables:
        table.to_metadata(old)
    batch = old.tables["batch"]
    for name in ("instructions", "min_viewing", "done_pairs"):
        batch._columns.remove(batch.c[name])
    old.tables["comparison"]._columns.remove(old.tables["comparison"].c["human_answers"])
    eng = _emptied(url)
    old.create_all(eng)
    with eng.begin() as c:
        c.execute(sa.text("INSERT INTO dataset (name, task, path, segment_len, horizon, n_episodes, n_segments, seed, "
                          "source, created_at) VALUES ('d', 'door-open-v3', 'datasets/d', 64, 250, 1, 10, 0, "
                          "'generated', '2026-01-01 00:00:00')"))
        c.execute(sa.text("INSERT INTO batch (dataset_id, name, scheme, n_pairs, seed, labels_per_pair, created_at, "
                          "status, gold_fraction) VALUES (1, 'old', 'sparse', 1, 0, 1, '2026-01-01 00:00:00', "
                          "'ready', 0.0)"))
        c.execute(sa.text("INSERT INTO comparison (batch_id, position, seg_1, seg_2) VALUES (1, 0, 2, 3)"))
        c.execute(sa.text("INSERT INTO labeller (name, kind, created_at) VALUES ('ann', 'human', "
                          "'2026-01-01 00:00:00')"))
        c.execute(sa.text("INSERT INTO label (comparison_id, labeller_id, choice, answered_at, request_id) "
                          "VALUES (1, 1, 'left', '2026-01-01 00:00:00', 'r1')"))
    eng.dispose()


def test_a_store_made_before_migrations_is_adopted_with_its_rows(data_dir):
    url = db.database_url()
    _old_store(url)
    with db.session() as s:
        old = store.get_batch(s, 1)
        assert (old.name, old.instructions, old.min_viewing) == ("old", None, True)
        assert [(r.comparison_id, r.labeller, r.choice) for r in store.label_rows(s, dataset_id=1)] == [(1, "ann", "left")]
        # new rows get new ids after the old ones
        new = store.create_batch(s, dataset_id=1, pairs=[(4, 5)], scheme="sparse", seed=1, name="new")
        assert new.id == 2 and store.comparisons(s, new.id)[0].id == 2
    with db.engine().connect() as conn:
        assert db.revision(conn) == db.head()
        assert {"instructions", "min_viewing"} <= {c["name"] for c in sa.inspect(conn).get_columns("batch")}
    assert _kept_counts(1) == ({1: 1}, 1)  # the old label is counted


def test_processes_opening_one_new_store_at_once_migrate_it_once(data_dir):
    url = db.database_url()
    _emptied(url).dispose()
    engines = [db._create(sa.make_url(url)) for _ in range(4)]
    start = threading.Barrier(len(engines))

    def open_one(eng: sa.Engine) -> None:
        start.wait()
        db.migrate(eng)

    try:
        with ThreadPoolExecutor(len(engines)) as pool:
            list(pool.map(open_one, engines))
        with engines[0].connect() as c:
            assert c.execute(sa.text("SELECT count(*) FROM alembic_version")).scalar_one() == 1
            assert db.revision(c) == db.head()
    finally:
        for eng in engines:
            eng.dispose()


def test_concurrent_workers_claim_each_job_once(data_dir):
    with db.session() as s:
        queued = [jobs.enqueue(s, kind="render", payload={"i": i}).id for i in range(40)]
    claimed: list[int] = []
    lock = threading.Lock()

    def work(w: int) -> None:
        with Session(db.engine(), expire_on_commit=False) as s:
            while (job := jobs.claim(s, kinds=["render"], worker_id=f"w{w}")) is not None:
                with lock:
                    claimed.append(job.id)
                jobs.finish(s, job_id=job.id, worker_id=f"w{w}")

    with ThreadPoolExecutor(8) as pool:
        list(pool.map(work, range(8)))
    assert sorted(claimed) == sorted(queued)
    with db.session() as s:
        assert {j.status for j in jobs.list_jobs(s, kind="render")} == {"succeeded"}


def _labelling_batch(n_pairs: int, labels_per_pair: int) -> int:
    """A batch of `n_pairs` pairs whose clips are all rendered (rows only: nothing reads the files)."""
    with db.session() as s:
        ds = _dataset(s, 2 * n_pairs)
        b = store.create_batch(s, dataset_id=ds, pairs=[(2 * i, 2 * i + 1) for i in range(n_pairs)], scheme="sparse",
                               seed=0, name="race", labels_per_pair=labels_per_pair)
        b.min_viewing = False
        set_batch_view(s, batch_id=b.id, camera="default", size=64, fps=20.0, fmt="mp4")
        s.add_all(Clip(dataset_id=ds, segment=i, camera="default", size=64, fps=20.0, fmt="mp4") for i in range(2 * n_pairs))
        s.flush()
        s.execute(update(Clip).values(status="rendered", path="x.mp4"))
        return models.row_id(b)


def test_many_threads_leasing_and_labelling_at_once(data_dir):
    """16 annotators, each on its own connection, race for 24 pairs wanting 2 labels each, asking
    for 2 pairs at a time and posting every answer twice: each pair ends with exactly 2 labels from
    2 annotators, nobody is handed a pair beyond what its labels_per_pair allows, nothing is lost."""
    n_pairs, per_pair, n_annotators = 24, 2, 16
    b = _labelling_batch(n_pairs, per_pair)
    with db.session() as s:
        who = [models.row_id(store.create_annotator(s, f"a{i}")[0]) for i in range(n_annotators)]
    holders: dict[int, set[int]] = {}
    answered: list[tuple[int, int]] = []
    lock = threading.Lock()

    def work(lab: int) -> None:
        with Session(db.engine(), expire_on_commit=False) as s:
            while True:
                got = annotation.next_comparisons(s, batch_id=b, labeller_id=lab, n=2, lease_s=600)
                s.commit()
                if not got:
                    return
                for leased in got:
                    cid = leased.comparison_id
                    with lock:
                        holders.setdefault(cid, set()).add(lab)
                        assert len(holders[cid]) <= per_pair, f"pair {cid} handed to {sorted(holders[cid])}"
                    rid = uuid.uuid4().hex
                    first = annotation.post_label(s, labeller_id=lab, comparison_id=cid, choice="left", request_id=rid)
                    again = annotation.post_label(s, labeller_id=lab, comparison_id=cid, choice="left", request_id=rid)
                    assert first.created and not again.created and again.label.id == first.label.id
                    with lock:
                        answered.append((cid, lab))

    t0 = time.monotonic()
    with ThreadPoolExecutor(n_annotators) as pool:
        list(pool.map(work, who))
    assert time.monotonic() - t0 < 120
    assert len(answered) == len(set(answered)) == n_pairs * per_pair
    with db.session() as s:
        rows = list(s.exec(select(Label.comparison_id, Label.labeller_id).join(Comparison)
                           .where(Comparison.batch_id == b)))
    assert sorted(rows) == sorted(answered)
    assert all(len(h) == per_pair for h in holders.values()) and len(holders) == n_pairs
    assert _kept_counts(b) == _recounted(b) == ({c: per_pair for c, _ in rows}, n_pairs)


def _kept_counts(batch_id: int) -> tuple[dict[int, int], int]:
    with db.session() as s:
        per_pair = {c.id: c.human_answers for c in store.comparisons(s, batch_id)}
        return per_pair, store.get_batch(s, batch_id).done_pairs


def _recounted(batch_id: int) -> tuple[dict[int, int], int]:
    """The counts from the labels themselves: human answers other than skips, per pair."""
    with db.session() as s:
        batch = store.get_batch(s, batch_id)
        per_pair = {c.id: 0 for c in store.comparisons(s, batch_id)}
        for r in store.label_rows(s, dataset_id=batch.dataset_id, batch_id=batch_id):
            per_pair[r.comparison_id] += r.labeller_kind == "human" and r.choice != "skip"
        return per_pair, sum(n >= batch.labels_per_pair for n in per_pair.values())


def test_kept_answer_counts_follow_answers_skips_retries_undos_and_oracles(data_dir):
    """The counts the lease query and the progress read stay equal to a recount of the labels
    through every way a label comes and goes; oracle answers and skips count for nothing."""
    b = _labelling_batch(4, 2)
    with db.session() as s:
        ann = [models.row_id(store.create_annotator(s, f"a{i}")[0]) for i in range(3)]
        oracle = models.row_id(store.get_or_create_oracle(s, "oracle:expert", {}))
        cids = [c.id for c in store.comparisons(s, b)]
        store.write_labels(s, labeller_id=oracle, labels=[store.LabelIn(comparison_id=c, choice="left") for c in cids])
    assert _kept_counts(b) == _recounted(b) == ({c: 0 for c in cids}, 0)

    def answer(lab: int, choice: str) -> int:
        with db.session() as s:
            cid = annotation.next_comparisons(s, batch_id=b, labeller_id=lab)[0].comparison_id
            rid = uuid.uuid4().hex
            for _ in range(2):  # a retry adds nothing
                annotation.post_label(s, labeller_id=lab, comparison_id=cid, choice=choice, request_id=rid)
            return cid

    first = answer(ann[0], "left")
    assert answer(ann[1], "right") == first  # the pair wants a second human answer
    assert _kept_counts(b) == _recounted(b) and _kept_counts(b)[1] == 1
    skipped = answer(ann[0], "skip")
    assert _kept_counts(b) == _recounted(b) and _kept_counts(b)[0][skipped] == 0
    with db.session() as s:  # undoing the skip, then the answer that made the first pair done
        annotation.undo_last(s, batch_id=b, labeller_id=ann[0])
        annotation.undo_last(s, batch_id=b, labeller_id=ann[1])
    assert _kept_counts(b) == _recounted(b) and _kept_counts(b)[1] == 0
    with db.session() as s:  # a human's imported answers, one of them already stored
        store.write_labels(s, labeller_id=ann[2], labels=[store.LabelIn(comparison_id=c, choice="equal") for c in cids])
        store.write_labels(s, labeller_id=ann[2], labels=[store.LabelIn(comparison_id=cids[0], choice="left")])
    assert _kept_counts(b) == _recounted(b) and _kept_counts(b)[1] == 1
    with db.session() as s:
        p = annotation.progress(s, batch_id=b, labeller_id=ann[1])
        assert (p.done_pairs, p.mine, p.open_for_me) == (1, 0, 4 - 1)
        p = annotation.progress(s, batch_id=b, labeller_id=ann[2])
        assert (p.done_pairs, p.mine, p.open_for_me) == (1, 4, 0)


def test_copy_store_moves_every_row(data_dir, tmp_path: Path):
    """A SQLite store copied into this backend's store: the same rows, and new ids follow on."""
    src = tmp_path / "source.sqlite"
    with db.session(src) as s:
        ds = _dataset(s)
        store.create_batch(s, dataset_id=ds, pairs=[(0, 1), (2, 3)], scheme="sparse", seed=0, name="b")
        who, _ = store.create_annotator(s, "ann")
    with db.session() as s:  # this test's store, still empty
        assert s.exec(select(Dataset)).all() == []
    counts = db.copy_store(src, db.database_url())
    assert counts["comparison"] == 2 and counts["labeller"] == 1
    with db.session() as s:
        assert store.comparisons(s, 1)[1].seg_1 == 2
        new, _ = store.create_annotator(s, "second")
        assert new.id == who.id + 1
    with pytest.raises(ValueError, match="has rows already"):
        db.copy_store(src, db.database_url())


def _while_held(hold, race, delay: float = 0.5):
    """`hold(s)` runs in a session left open (its writes uncommitted) while `race(s)` runs in
    another session on another thread; `hold`'s session commits `delay` s later. Returns what
    `race` returned or raised, and whether it was still running when `hold` committed."""
    outcome: dict = {}

    def other() -> None:
        with Session(db.engine(), expire_on_commit=False) as s:
            try:
                outcome["value"] = race(s)
                s.commit()
            except Exception as e:  # noqa: BLE001 (any error is the outcome under test)
                s.rollback()
                outcome["error"] = e

    with Session(db.engine(), expire_on_commit=False) as held:
        hold(held)
        worker = threading.Thread(target=other)
        worker.start()
        time.sleep(delay)
        waited = worker.is_alive()
        held.commit()
    worker.join(60)
    assert not worker.is_alive()
    return outcome, waited


def test_two_selections_filling_batches_at_once_never_store_one_pair_twice(data_dir):
    """Two selection jobs fill pending batches of one dataset with a common pair at once: the
    second waits for the first and is refused (PairsTaken), and the pair is in one batch."""
    with db.session() as s:
        ds = _dataset(s, 10)
        rec = store.selection_record(s, dataset_id=ds, scheme="uniform", from_batches=[])
        first, second = (store.create_batch(s, dataset_id=ds, pairs=[], scheme="uniform", seed=i, name=f"p{i}",
                                            selection=rec, n_pairs=2).id for i in range(2))
    outcome, waited = _while_held(
        lambda s: store.fill_batch(s, batch_id=first, pairs=[(0, 1), (2, 3)], selection=rec),
        lambda s: store.fill_batch(s, batch_id=second, pairs=[(1, 0), (4, 5)], selection=rec))
    assert waited and isinstance(outcome.get("error"), store.PairsTaken), outcome
    with db.session() as s:
        assert [store.get_batch(s, b).status for b in (first, second)] == ["ready", "pending"]
        assert store.comparisons(s, second) == []
        rows = s.exec(select(Comparison.seg_1, Comparison.seg_2).join(models.Batch)
                      .where(models.Batch.dataset_id == ds)).all()
    assert sorted(rows) == [(0, 1), (2, 3)]


@pytest.mark.parametrize("make", ["import", "oracle", "annotator"])
def test_labellers_made_by_name_at_once_are_one_row(data_dir, make):
    """Two callers making the labeller of one name at once: both get the one row (import,
    oracle), or the second is told the name is taken (annotator); never a unique-index error."""
    def made(s: Session):
        if make == "import":
            return store.get_or_create_labeller(s, "same", "human").id
        if make == "oracle":
            return store.get_or_create_oracle(s, "same", {"name": "x"}).id
        return store.create_annotator(s, "same")[0].id

    first: list[int] = []
    outcome, waited = _while_held(lambda s: first.append(made(s)), made)
    assert waited
    if make == "annotator":
        err = outcome.get("error")  # a ValueError the API answers with 409, not an IntegrityError
        assert isinstance(err, ValueError) and "already exists" in str(err), outcome
    else:
        assert outcome == {"value": first[0]}
    with db.session() as s:
        assert [w.id for w in s.exec(select(models.Labeller))] == first
