"""Serving comparisons to human annotators: leases, labels with undo, progress and agreement.

- A comparison handed to an annotator carries a lease with an expiry (DESIGN.md section 3). It is
  handed out only when both of its clips are rendered and while fewer than the batch's
  `labels_per_pair` human answers (labels or unexpired leases of others) exist for it, so with one
  label per pair two annotators never see the same pair at once. Expired leases simply stop
  counting: the pair is back in the queue.
- The lease is written by one INSERT ... SELECT: SQLite runs a write statement under its single
  write lock, so two concurrent requests cannot both see a pair as free and both take it.
- A skip is the annotator's answer (they are not shown the pair again) but not a label, so a
  skipped pair stays open for others.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Optional

from sqlalchemy import delete, text
from sqlmodel import Field, Session, SQLModel, select

from storage import labels as store
from storage.models import Batch, Comparison, Label, Labeller


class Lease(SQLModel, table=True):
    """An annotator holds a comparison until `expires_at` (seconds since the epoch)."""

    id: Optional[int] = Field(default=None, primary_key=True)
    comparison_id: int = Field(foreign_key="comparison.id", index=True)
    labeller_id: int = Field(foreign_key="labeller.id", index=True)
    batch_id: int = Field(foreign_key="batch.id", index=True)
    leased_at: float
    expires_at: float = Field(index=True)


class Conflict(ValueError):
    """The request contradicts what the store holds (e.g. a request id reused for another pair)."""


# Human answers that count against labels_per_pair: non-skip human labels, plus other annotators'
# unexpired leases on pairs they have not answered yet.
_TAKE = text("""
INSERT INTO lease (comparison_id, labeller_id, batch_id, leased_at, expires_at)
SELECT c.id, :lab, c.batch_id, :now, :exp
FROM comparison c
JOIN batch b ON b.id = c.batch_id
JOIN batchview v ON v.batch_id = b.id
JOIN clip k1 ON k1.dataset_id = b.dataset_id AND k1.segment = c.seg_1 AND k1.camera = v.camera
    AND k1.size = v.size AND k1.fps = v.fps AND k1.fmt = v.fmt AND k1.status = 'rendered'
JOIN clip k2 ON k2.dataset_id = b.dataset_id AND k2.segment = c.seg_2 AND k2.camera = v.camera
    AND k2.size = v.size AND k2.fps = v.fps AND k2.fmt = v.fmt AND k2.status = 'rendered'
WHERE c.batch_id = :batch
  AND NOT EXISTS (SELECT 1 FROM label l WHERE l.comparison_id = c.id AND l.labeller_id = :lab)
  AND NOT EXISTS (SELECT 1 FROM lease x WHERE x.comparison_id = c.id AND x.labeller_id = :lab
                  AND x.expires_at > :now)
  AND (SELECT count(*) FROM label l JOIN labeller w ON w.id = l.labeller_id
       WHERE l.comparison_id = c.id AND w.kind = 'human' AND l.choice != 'skip')
    + (SELECT count(*) FROM lease x WHERE x.comparison_id = c.id AND x.expires_at > :now
       AND x.labeller_id != :lab
       AND NOT EXISTS (SELECT 1 FROM label l WHERE l.comparison_id = x.comparison_id
                       AND l.labeller_id = x.labeller_id))
    < b.labels_per_pair
ORDER BY c.position
LIMIT 1
RETURNING comparison_id, expires_at
""")


@dataclass
class Leased:
    comparison: Comparison
    expires_at: float


def _held(s: Session, batch_id: int, labeller_id: int, now: float) -> list[tuple[Comparison, float]]:
    q = (select(Comparison, Lease.expires_at).join(Lease, Lease.comparison_id == Comparison.id)
         .where(Lease.batch_id == batch_id, Lease.labeller_id == labeller_id,
                Lease.expires_at > now)
         .where(~select(Label.id).where(Label.comparison_id == Comparison.id,
                                        Label.labeller_id == labeller_id).exists())
         .order_by(Comparison.position))
    seen: dict[int, tuple[Comparison, float]] = {}
    for c, exp in s.exec(q):
        seen.setdefault(c.id, (c, exp))
    return list(seen.values())


def next_comparisons(s: Session, *, batch_id: int, labeller_id: int, n: int = 1,
                     lease_s: float = 300.0, now: Optional[float] = None) -> list[Leased]:
    """Up to `n` comparisons for this annotator: the ones it already holds, then new leases."""
    store.get_batch(s, batch_id)
    now = time.time() if now is None else now
    out = [Leased(c, e) for c, e in _held(s, batch_id, labeller_id, now)][:n]
    s.commit()  # the write below must start its own transaction to see the latest state
    while len(out) < n:
        row = s.execute(_TAKE, {"lab": labeller_id, "batch": batch_id, "now": now,
                                "exp": now + lease_s}).first()
        s.commit()
        if row is None:
            break
        out.append(Leased(s.get(Comparison, row[0]), row[1]))
    return out


@dataclass
class LabelResult:
    label: Label
    created: bool


def post_label(s: Session, *, labeller_id: int, comparison_id: int, choice: str,
               request_id: str, shown_at=None, response_ms: Optional[float] = None) -> LabelResult:  # noqa: ANN001
    """Record an answer once: a retried request id, or a second answer to the same pair, returns
    the stored label instead of adding one."""
    comp = s.get(Comparison, comparison_id)
    if comp is None:
        raise store.NotFound(f"no comparison with id {comparison_id}")
    prior = s.exec(select(Label).where(Label.request_id == request_id)).first()
    if prior is not None:
        if prior.comparison_id != comparison_id or prior.labeller_id != labeller_id:
            raise Conflict(f"request id {request_id!r} was already used for another label")
        return LabelResult(prior, False)
    new = store.write_labels(s, labeller_id=labeller_id, labels=[store.LabelIn(
        comparison_id=comparison_id, choice=choice, shown_at=shown_at, response_ms=response_ms,
        request_id=request_id)])
    s.execute(delete(Lease).where(Lease.comparison_id == comparison_id,
                                  Lease.labeller_id == labeller_id))
    s.commit()
    label = s.exec(select(Label).where(Label.comparison_id == comparison_id,
                                       Label.labeller_id == labeller_id)).one()
    return LabelResult(label, new == 1)


def undo_last(s: Session, *, batch_id: int, labeller_id: int, lease_s: float = 300.0) -> Optional[Leased]:
    """Delete this annotator's most recent label in the batch and lease its pair back to them."""
    last = s.exec(select(Label).join(Comparison, Comparison.id == Label.comparison_id)
                  .where(Comparison.batch_id == batch_id, Label.labeller_id == labeller_id)
                  .order_by(Label.answered_at.desc(), Label.id.desc())).first()
    if last is None:
        return None
    comp = s.get(Comparison, last.comparison_id)
    s.delete(last)
    now = time.time()
    s.add(Lease(comparison_id=comp.id, labeller_id=labeller_id, batch_id=batch_id, leased_at=now,
                expires_at=now + lease_s))
    s.commit()
    return Leased(comp, now + lease_s)


# --- progress and statistics -------------------------------------------------------------------

@dataclass
class Progress:
    n_pairs: int
    labels_per_pair: int
    ready_pairs: int  # both clips rendered
    done_pairs: int  # pairs with labels_per_pair human (non-skip) labels
    mine: int  # this annotator's answers in the batch (skips included)
    open_for_me: int  # pairs not answered by this annotator that still want a human label


def progress(s: Session, *, batch_id: int, labeller_id: Optional[int] = None) -> Progress:
    from storage.clips import ready_comparisons

    batch = store.get_batch(s, batch_id)
    per_pair = s.execute(text("""
        SELECT count(*) FROM (SELECT c.id FROM comparison c JOIN label l ON l.comparison_id = c.id
        JOIN labeller w ON w.id = l.labeller_id
        WHERE c.batch_id = :b AND w.kind = 'human' AND l.choice != 'skip'
        GROUP BY c.id HAVING count(*) >= :k)"""), {"b": batch_id, "k": batch.labels_per_pair}).scalar()
    mine = s.execute(text("""SELECT count(*) FROM label l JOIN comparison c ON c.id = l.comparison_id
        WHERE c.batch_id = :b AND l.labeller_id = :w"""), {"b": batch_id, "w": labeller_id}).scalar()
    open_for_me = s.execute(text("""SELECT count(*) FROM comparison c WHERE c.batch_id = :b
        AND NOT EXISTS (SELECT 1 FROM label l WHERE l.comparison_id = c.id AND l.labeller_id = :w)
        AND (SELECT count(*) FROM label l JOIN labeller w ON w.id = l.labeller_id
             WHERE l.comparison_id = c.id AND w.kind = 'human' AND l.choice != 'skip') < :k"""),
        {"b": batch_id, "w": labeller_id, "k": batch.labels_per_pair}).scalar()
    return Progress(batch.n_pairs, batch.labels_per_pair, ready_comparisons(s, batch_id=batch_id),
                    int(per_pair), int(mine), int(open_for_me))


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
                      agree / total if total else None, total, oracle_agreement)


def annotator_labeller(s: Session, *, token: str) -> Optional[Labeller]:
    who = store.labeller_by_token(s, token)
    return who if who is not None and who.kind == "human" else None
