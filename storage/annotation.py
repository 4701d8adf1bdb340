"""Serving comparisons to human annotators: leases, labels with undo, progress and agreement.

- A comparison handed to an annotator carries a lease with an expiry (docs/concepts.md). It is
  handed out only when both of its clips are rendered and while fewer than the batch's
  `labels_per_pair` human answers (labels or unexpired leases of others) exist for it, so with one
  label per pair two annotators never see the same pair at once. Expired leases simply stop
  counting: the pair is back in the queue.
- On SQLite the lease is written by one INSERT ... SELECT: SQLite runs a write statement under
  its single write lock, so two concurrent requests cannot both see a pair as free and both take
  it. On PostgreSQL a taker first locks a free-looking pair's comparison row (`FOR NO KEY UPDATE
  SKIP LOCKED`: pairs other takers are locking are passed over, not waited for), then writes the
  lease with the same checks in a statement of its own, whose snapshot sees every lease committed
  before the lock was granted; a pair taken meanwhile fails them and the next one is tried.
- A label answers a lease: only the annotator holding an unexpired lease on a pair may answer it
  (a retry of an answer already stored returns it), so a pair leased to another annotator, one
  never handed out or one of an oracle batch is a conflict.
- A skip is the annotator's answer (they are not shown the pair again) but not a label, so a
  skipped pair stays open for others.
- Undo deletes the label and keeps its request id as a `RetractedRequest`: the id stays consumed,
  so a stale client retrying it gets a conflict instead of bringing the label back. Label rows
  are therefore only ever live ones, and every reader of labels needs no filter.
- These run on every annotator request, so they are plain SQL over covering indexes, sent
  straight to the driver (`db.Plain`: the label routes run them on a pool connection, other
  callers in an ORM session's transaction), and each write is one short transaction
  (`db.write_transaction`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from datetime import datetime
from typing import Optional, cast

from sqlalchemy import delete
from sqlmodel import Session, col, select

from storage import db
from storage import labels as store
from storage.clips import ready_comparisons
from storage.errors import InputError
from storage.models import Batch, Comparison, Label, Labeller, Lease, RetractedRequest
from storage.quality import labeller_quality


class Conflict(ValueError):
    """The request contradicts what the store holds (e.g. a request id reused for another pair)."""


# The pairs this annotator may take next: both clips rendered, not answered or held by them, and
# fewer human answers than labels_per_pair, counting non-skip human labels plus other annotators'
# unexpired leases on pairs they have not answered yet. The kept count alone rules out a done pair
# first, before its clips, labels and leases are looked up (the scan in position order passes every
# done pair: 1.9 -> 0.8 ms a lease with 900 of 1000 pairs done).
_FREE = """
FROM comparison c
JOIN batch b ON b.id = c.batch_id
JOIN batchview v ON v.batch_id = b.id
JOIN clip k1 ON k1.dataset_id = b.dataset_id AND k1.segment = c.seg_1 AND k1.camera = v.camera
    AND k1.size = v.size AND k1.fps = v.fps AND k1.fmt = v.fmt AND k1.status = 'rendered'
JOIN clip k2 ON k2.dataset_id = b.dataset_id AND k2.segment = c.seg_2 AND k2.camera = v.camera
    AND k2.size = v.size AND k2.fps = v.fps AND k2.fmt = v.fmt AND k2.status = 'rendered'
WHERE c.batch_id = :batch
  AND c.human_answers < b.labels_per_pair
  AND NOT EXISTS (SELECT 1 FROM label l WHERE l.comparison_id = c.id AND l.labeller_id = :lab)
  AND NOT EXISTS (SELECT 1 FROM lease x WHERE x.comparison_id = c.id AND x.labeller_id = :lab
                  AND x.expires_at > :now)
  AND c.human_answers
    + (SELECT count(*) FROM lease x WHERE x.comparison_id = c.id AND x.expires_at > :now
       AND x.labeller_id != :lab
       AND NOT EXISTS (SELECT 1 FROM label l WHERE l.comparison_id = x.comparison_id
                       AND l.labeller_id = x.labeller_id))
    < b.labels_per_pair
"""
_INSERT = "INSERT INTO lease (comparison_id, labeller_id, batch_id, leased_at, expires_at)\nSELECT c.id, :lab, c.batch_id, :now, :exp"
# SQLite: the first free pair, leased in one statement under SQLite's write lock.
_TAKE = (f"{_INSERT} {_FREE} ORDER BY c.position LIMIT 1 RETURNING comparison_id, expires_at")
# PostgreSQL: lock the first free-looking pair nobody else is locking, then lease it if it is
# still free in a snapshot taken after the lock was granted.
_PICK = (f"SELECT c.id {_FREE} ORDER BY c.position LIMIT 1 FOR NO KEY UPDATE OF c SKIP LOCKED")
_TAKE_PICKED = (f"{_INSERT} {_FREE} AND c.id = :cid RETURNING comparison_id, expires_at")


def _take(p: db.Plain, params: dict[str, float]) -> Optional[tuple]:
    """Lease the next free pair: (comparison id, expiry), or None when there is none."""
    if not db.locks_rows(p):
        return p.first(_TAKE, params)
    for _ in range(1000):  # a retry follows a lease another taker committed meanwhile
        cid = p.scalar(_PICK, params)
        if cid is None:
            return None
        row = p.first(_TAKE_PICKED, {**params, "cid": cid})
        if row is not None:
            return row
    return None


@dataclass
class Leased:
    comparison_id: int
    expires_at: float


# The pairs this annotator holds and has not answered yet (several leases on one pair: the latest).
_HELD = """
SELECT x.comparison_id, max(x.expires_at) FROM lease x JOIN comparison c ON c.id = x.comparison_id
WHERE x.labeller_id = :lab AND x.batch_id = :batch AND x.expires_at > :now
  AND NOT EXISTS (SELECT 1 FROM label l WHERE l.comparison_id = x.comparison_id
                  AND l.labeller_id = :lab)
GROUP BY x.comparison_id ORDER BY min(c.position)
"""

# Expired leases count for nothing; dropping them keeps the lease table the size of the live ones.
# On PostgreSQL rows another purge is deleting are left to it (no waits, no deadlocks between two).
_PURGE = "DELETE FROM lease WHERE expires_at <= :now"
_PURGE_SKIPPING = ("DELETE FROM lease WHERE id IN "
                   "(SELECT id FROM lease WHERE expires_at <= :now FOR UPDATE SKIP LOCKED)")


def next_comparisons(s: db.Store, *, batch_id: int, labeller_id: int, n: int = 1,
                     lease_s: float = 300.0, now: Optional[float] = None) -> list[Leased]:
    """Up to `n` comparisons for this annotator: the ones it already holds, then new leases."""
    p = db.plain_of(s)
    store.batch_state(p, batch_id)
    now = time.time() if now is None else now
    held = p.rows(_HELD, {"lab": labeller_id, "batch": batch_id, "now": now})[:n]
    got = [(int(cid), float(exp)) for cid, exp in held]
    if len(got) < n:
        with db.write_transaction(p):
            p.run(_PURGE_SKIPPING if db.locks_rows(p) else _PURGE, {"now": now})
            while len(got) < n:
                row = _take(p, {"lab": labeller_id, "batch": batch_id, "now": now, "exp": now + lease_s})
                if row is None:
                    break
                got.append((int(row[0]), float(row[1])))
    return [Leased(cid, exp) for cid, exp in got]


@dataclass
class Answer:
    """A stored label as the label page gets it back."""

    id: int
    comparison_id: int
    choice: str
    answered_at: datetime


@dataclass
class LabelResult:
    label: Answer
    created: bool
    batch_id: int  # the comparison's batch


# What an answer to a comparison is checked against, in one statement: its batch, whether the
# batch asks for a minimum viewing time, and the clip rate and segment length that time comes from.
_ANSWERING = """
SELECT c.batch_id, b.min_viewing, v.fps, d.segment_len FROM comparison c
JOIN batch b ON b.id = c.batch_id JOIN dataset d ON d.id = b.dataset_id
LEFT JOIN batchview v ON v.batch_id = c.batch_id
WHERE c.id = :cid
"""


# The lease an answer answers (deleted with it), a request id whose label was undone, and the
# labels a request could repeat: the one its request id made and this annotator's answer to the
# pair (the same row for a retry).
_RELEASE = "DELETE FROM lease WHERE comparison_id = :c AND labeller_id = :l AND expires_at > :now"
_RETRACTED = "SELECT 1 FROM retractedrequest WHERE request_id = :r"
_ANSWERS = ("SELECT request_id, comparison_id, labeller_id FROM label "
            "WHERE request_id = :r OR (comparison_id = :c AND labeller_id = :l)")
_ANSWER = "SELECT id, choice, answered_at FROM label WHERE comparison_id = :c AND labeller_id = :l"


def post_label(s: db.Store, *, labeller_id: int, comparison_id: int, choice: str,
               request_id: str, shown_at: Optional[datetime] = None, response_ms: Optional[float] = None,
               now: Optional[float] = None) -> LabelResult:
    """Record an answer to a pair this annotator holds an unexpired lease on, once: a retried
    request id, or a second answer to the same pair, returns the stored label instead of adding
    one; a request id whose label was undone, or a pair not held, is a conflict."""
    p = db.plain_of(s)
    answering = p.first(_ANSWERING, {"cid": comparison_id})
    if answering is None:
        raise store.NotFound(f"no comparison with id {comparison_id}")
    batch_id, min_viewing, fps, segment_len = answering
    now = time.time() if now is None else now
    with db.write_transaction(p):
        # The delete comes first: it opens the write transaction, so the checks below read the
        # latest state and nothing can change it before the commit. A failed check rolls it back.
        held = p.run(_RELEASE, {"c": comparison_id, "l": labeller_id, "now": now})
        if p.first(_RETRACTED, {"r": request_id}) is not None:
            raise Conflict(f"request id {request_id!r} belongs to a label that was undone")
        stored = p.rows(_ANSWERS, {"r": request_id, "c": comparison_id, "l": labeller_id})
        prior = next((x for x in stored if x[0] == request_id), None)
        answered = next((x for x in stored if x[1] == comparison_id and x[2] == labeller_id), None)
        if prior is not None and (prior[1] != comparison_id or prior[2] != labeller_id):
            raise Conflict(f"request id {request_id!r} was already used for another label")
        if prior is None and not held and answered is None:
            raise Conflict(f"comparison {comparison_id} is not leased to you: its lease expired "
                           "or it was never handed to you (ask for the next pair)")
        if answered is None:
            least = viewing_ms(min_viewing=bool(min_viewing), fps=fps, segment_len=segment_len)
            check_viewing(least, choice=choice, response_ms=response_ms)
            store.write_labels(p, labeller_id=labeller_id, labels=[store.LabelIn(
                comparison_id=comparison_id, choice=choice, shown_at=shown_at, response_ms=response_ms,
                request_id=request_id)])
    label_id, stored_choice, answered_at = cast(tuple, p.first(_ANSWER, {"c": comparison_id, "l": labeller_id}))
    return LabelResult(Answer(int(label_id), comparison_id, str(stored_choice), cast(datetime, p.timestamp(answered_at))),
                       answered is None, int(batch_id))


MAX_PLAYBACK_RATE = 2.0  # the label page's fastest speed
# On every batch, an answer (a skip too) this soon after its pair appeared is the second half of a
# double press or of two quick key presses, not a judgement of that pair.
MIN_SHOWN_MS = 300.0


class TooSoon(InputError):
    """An answer came before both clips could have played once through."""


def viewing_ms(*, min_viewing: bool, fps: Optional[float], segment_len: int) -> Optional[float]:
    """The least response time a batch accepts for an answer (ms): one play of a clip at the
    fastest speed, both clips playing side by side, less two frames (the page counts a clip as
    played once it is within a frame or two of its end); None when the batch does not ask for it
    (or has no clips, `fps` None)."""
    if not min_viewing or fps is None:
        return None
    return 1000.0 * max(0, segment_len - 2) / fps / MAX_PLAYBACK_RATE


def check_viewing(least: Optional[float], *, choice: str, response_ms: Optional[float]) -> None:
    """TooSoon for an answer (not a skip) given before both clips played once through, `least`
    ms after the pair was shown (`viewing_ms`), and for any answer given less than MIN_SHOWN_MS
    after the pair was shown."""
    if least is not None and choice != "skip" and (response_ms is None or response_ms < least):
        got = "no response time" if response_ms is None else f"a response time of {response_ms:.0f} ms"
        raise TooSoon(f"answer with {got}: this batch accepts an answer once both clips have played through "
                      f"once, at least {least:.0f} ms after the pair was shown (a skip is accepted sooner)")
    if response_ms is not None and response_ms < MIN_SHOWN_MS:
        raise TooSoon(f"answer {response_ms:.0f} ms after the pair was shown: an answer within "
                      f"{MIN_SHOWN_MS:.0f} ms of its pair is taken for a double press and not stored")


def undo_last(s: Session, *, batch_id: int, labeller_id: int, lease_s: float = 300.0) -> Optional[Leased]:
    """Delete this annotator's most recent label in the batch, keep its request id consumed, and
    lease its pair back to them."""
    with db.write_transaction(s):
        last = s.exec(select(Label).join(Comparison, col(Comparison.id) == Label.comparison_id)
                      .where(Comparison.batch_id == batch_id, Label.labeller_id == labeller_id)
                      .order_by(col(Label.answered_at).desc(), col(Label.id).desc())).first()
        if last is None:
            return None
        now, cid = time.time(), last.comparison_id
        s.execute(delete(Label).where(col(Label.id) == last.id))
        store.count_human_answers(s, labeller_id=labeller_id, delta=-1,
                                  comparison_ids=[] if last.choice == "skip" else [cid])
        s.expunge(last)
        if last.request_id is not None:
            db.insert_new(s, RetractedRequest, [dict(request_id=last.request_id, labeller_id=labeller_id,
                                                     comparison_id=cid, retracted_at=now)])
        s.add(Lease(comparison_id=cid, labeller_id=labeller_id, batch_id=batch_id, leased_at=now,
                    expires_at=now + lease_s))
    return Leased(cid, now + lease_s)


# --- progress and statistics -------------------------------------------------------------------

@dataclass
class Progress:
    n_pairs: int
    labels_per_pair: int
    ready_pairs: int  # both clips rendered
    done_pairs: int  # pairs with labels_per_pair human (non-skip) labels
    mine: int  # this annotator's answers in the batch (skips included)
    open_for_me: int  # pairs not answered by this annotator that still want a human label


# The batch's done pairs (kept as labels are written) and this annotator's answers in it, with
# how many of those pairs are done, in one snapshot: nothing here counts over the whole batch.
_PROGRESS = """
SELECT (SELECT done_pairs FROM batch WHERE id = :b), count(*), coalesce(sum(CASE WHEN c.human_answers >= :k THEN 1 ELSE 0 END), 0)
FROM label l JOIN comparison c ON c.id = l.comparison_id
WHERE l.labeller_id = :w AND c.batch_id = :b
"""


def progress(s: db.Store, *, batch_id: int, labeller_id: Optional[int] = None) -> Progress:
    p = db.plain_of(s)
    batch = store.batch_state(p, batch_id)
    k = batch.labels_per_pair
    done, mine, mine_done = (int(x) for x in cast(tuple, p.first(_PROGRESS, {"b": batch_id, "w": labeller_id, "k": k})))
    return Progress(batch.n_pairs, k, ready_comparisons(p, batch_id=batch_id, batch=batch), done,
                    mine, batch.n_pairs - mine - (done - mine_done))


@dataclass
class BatchStats:
    batch_id: int
    n_pairs: int
    labels_per_pair: int
    done_pairs: int
    counts: dict[str, int]  # label distribution, humans only
    annotators: list[dict] = field(default_factory=list)  # name, labels, choice counts, median ms
    human_agreement: Optional[float] = None  # over pairs answered (non-skip) by >= 2 humans
    human_agreement_pairs: int = 0
    oracle_agreement: dict[str, dict] = field(default_factory=dict)  # oracle -> {rate, pairs}
    quality: list[dict] = field(default_factory=list)  # per labeller: storage.quality.labeller_quality


def batch_stats(s: Session, *, batch_id: int) -> BatchStats:
    batch: Batch = store.get_batch(s, batch_id)
    rows = store.label_rows(s, dataset_id=batch.dataset_id, batch_id=batch_id)
    humans = [r for r in rows if r.labeller_kind == "human"]
    oracles = [r for r in rows if r.labeller_kind != "human"]
    counts = {c: 0 for c in store.CHOICES}
    per: dict[str, dict] = {}
    for r in humans:
        counts[r.choice] += 1
        a = per.setdefault(r.labeller, {"name": r.labeller, "labels": 0, "ms": [],
                                        "counts": {c: 0 for c in store.CHOICES}})
        a["labels"] += 1
        a["counts"][r.choice] += 1
        if r.response_ms is not None:
            a["ms"].append(r.response_ms)
    annotators = []
    for a in sorted(per.values(), key=lambda a: a["name"]):
        ms = sorted(a.pop("ms"))
        a["median_response_ms"] = ms[len(ms) // 2] if ms else None
        annotators.append(a)
    by_pair: dict[int, list[str]] = {}
    for r in humans:
        if r.choice != "skip":
            by_pair.setdefault(r.comparison_id, []).append(r.choice)
    agree = total = 0
    for choices in by_pair.values():  # agreement over all pairs of annotators on a comparison
        for i in range(len(choices)):
            for j in range(i + 1, len(choices)):
                total += 1
                agree += choices[i] == choices[j]
    oracle_agreement: dict[str, dict] = {}
    for name in sorted({r.labeller for r in oracles}):
        truth = {r.comparison_id: r.choice for r in oracles if r.labeller == name and r.choice != "skip"}
        hits = n = 0
        for r in humans:
            if r.choice != "skip" and r.comparison_id in truth:
                n += 1
                hits += r.choice == truth[r.comparison_id]
        oracle_agreement[name] = {"rate": hits / n if n else None, "pairs": n}
    done = sum(1 for v in by_pair.values() if len(v) >= batch.labels_per_pair)
    return BatchStats(batch_id, batch.n_pairs, batch.labels_per_pair, done, counts, annotators,
                      agree / total if total else None, total, oracle_agreement, labeller_quality(rows))


_ANNOTATOR = ("SELECT id, name, kind, token_hash, teacher_json, created_at FROM labeller "
              "WHERE token_hash = :h AND kind = 'human'")


def annotator_labeller(s: db.Store, *, token: str) -> Optional[Labeller]:
    """The human labeller whose token this is (a row not bound to any session), or None."""
    p = db.plain_of(s)
    row = p.first(_ANNOTATOR, {"h": store.hash_token(token)})
    if row is None:
        return None
    return Labeller(id=row[0], name=row[1], kind=row[2], token_hash=row[3], teacher_json=row[4],
                    created_at=cast(datetime, p.timestamp(row[5])))


# How long a server process may trust a token it has looked up (`server.deps.known_annotator`). A
# token can be revoked (`revoke_annotator`) by any process or by the CLI, so this is also how long
# a revoked token may go on working in a process that did not revoke it.
TOKEN_CACHE_S = 2.0


class NotAnAnnotator(InputError):
    """The labeller named is an oracle teacher, which has no token to revoke."""


def revoke_annotator(s: Session, *, name: Optional[str] = None, labeller_id: Optional[int] = None) -> Labeller:
    """Revoke a human annotator's token (found by name or id): its hash is cleared, so the token
    finds nobody, and the pairs the annotator holds and has not answered go back to the queue at
    once. The annotator's labels stay. Revoking a revoked token again changes nothing.
    `storage.labels.NotFound` for no such labeller, `NotAnAnnotator` for an oracle teacher."""
    if (name is None) == (labeller_id is None):
        raise TypeError("give the annotator's name or its id")
    q = select(Labeller).where(Labeller.name == name) if name is not None else \
        select(Labeller).where(Labeller.id == labeller_id)
    with db.write_transaction(s):
        row = s.exec(q).first()
        if row is None:
            raise store.NotFound(f"no annotator named {name!r}" if name is not None
                                 else f"no annotator {labeller_id}")
        if row.kind != "human":
            raise NotAnAnnotator(f"labeller {row.name!r} is an {row.kind} teacher, not an annotator: "
                                 "it has no token")
        row.token_hash = None
        s.add(row)
        s.flush()
        answered = select(Label.comparison_id).where(Label.labeller_id == row.id)
        s.execute(delete(Lease).where(col(Lease.labeller_id) == row.id)
                  .where(~col(Lease.comparison_id).in_(answered)))
    s.refresh(row)
    return row


def has_token(row: Labeller) -> bool:
    """Whether an annotator can sign in: it has a token that is not revoked (an annotator brought
    in by `paws import` never had one)."""
    return row.token_hash is not None
