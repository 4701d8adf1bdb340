"""Labellers, batches, comparisons and labels: the one interface human and oracle labellers share.

Pair vocabulary (docs/concepts.md): the UI and the store say left / right / equal / skip; the
trainer says _1 / _2 and `label` = probability that segment 2 is preferred. `choice_to_label` and
`label_to_choice` are the only conversions.
"""

from __future__ import annotations

import hashlib
import json
import secrets
import unicodedata
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Any, Optional

import numpy as np
from sqlmodel import Session, col, func, select

from storage import db
from storage.datasets import TASK_STATEMENTS
from storage.errors import InputError
from storage.models import Batch, Comparison, Dataset, Label, Labeller, row_id, utcnow
from storage.pairs import SCHEMES, SELECTIONS, pair_key, sample_pairs

CHOICES = ("left", "right", "equal", "skip")
_CHOICE_TO_LABEL = {"left": 0.0, "right": 1.0, "equal": 0.5, "skip": None}


class NotFound(LookupError):
    pass


class PairsTaken(ValueError):
    """Pairs chosen for a batch entered another batch before they were stored."""


def choice_to_label(choice: str) -> Optional[float]:
    """left -> 0.0, right -> 1.0, equal -> 0.5, skip -> None (not a label)."""
    if choice not in _CHOICE_TO_LABEL:
        raise InputError(f"unknown choice {choice!r}; expected one of {', '.join(CHOICES)}")
    return _CHOICE_TO_LABEL[choice]


def label_to_choice(label: float) -> str:
    if label == 0.0:
        return "left"
    if label == 1.0:
        return "right"
    if label == 0.5:
        return "equal"
    raise ValueError(f"label must be 0.0, 0.5 or 1.0, got {label!r}")


# --- labellers ---------------------------------------------------------------------------------

def hash_token(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


class NameTaken(InputError):
    """A labeller of this name exists already."""


def _labeller_named(s: Session, name: str, **new: Any) -> tuple[Labeller, bool]:
    """The labeller called `name`, made with the values `new` (its kind, ...) if there is none:
    (row, whether it is new). Callers racing on one name get the one row: the INSERT skips a name
    the unique index holds (`ON CONFLICT DO NOTHING`, which on PostgreSQL waits for a racing insert
    of it to commit or roll back) and the row is read afterwards."""
    row = s.exec(select(Labeller).where(Labeller.name == name)).first()
    if row is not None:
        return row, False
    made = db.insert_new(s, Labeller, [{"name": name, "kind": "human", "token_hash": None, "teacher_json": None,
                                        "created_at": utcnow(), **new}])
    return s.exec(select(Labeller).where(Labeller.name == name)).one(), made == 1


# Oracle teachers' names begin so (`TeacherConfig.labeller_name`), human annotators' never: the
# two kinds cannot take each other's names.
ORACLE_PREFIX = "oracle:"


def check_oracle_name(s: Session, name: str) -> str:
    """The name if an oracle teacher may write as it: no labeller of another kind holds it (a store
    from before the rule may have a human one); ValueError otherwise."""
    row = s.exec(select(Labeller).where(Labeller.name == name)).first()
    if row is not None and row.kind != "oracle":
        raise InputError(f"labeller {name!r} exists and is a {row.kind} labeller, not an oracle")
    return name


def get_or_create_oracle(s: Session, name: str, teacher: dict[str, Any]) -> Labeller:
    row, _ = _labeller_named(s, name, kind="oracle", teacher_json=json.dumps(teacher, sort_keys=True))
    if row.kind != "oracle":
        raise InputError(f"labeller {name!r} exists and is a {row.kind} labeller, not an oracle")
    return row


def new_token() -> str:
    """A fresh secret for an annotator or the admin: 24 random bytes, URL-safe."""
    return secrets.token_urlsafe(24)


ANNOTATOR_NAME_MAX = 64


def check_annotator_name(name: str) -> str:
    """The name without surrounding spaces; ValueError unless it is 1-64 characters with no
    control characters and does not begin with `ORACLE_PREFIX` (the API and the CLI accept the
    same names)."""
    name = name.strip()
    if not name:
        raise InputError("an annotator name must not be empty or only spaces")
    if name.casefold().startswith(ORACLE_PREFIX):
        raise InputError(f"an annotator name must not begin with {ORACLE_PREFIX!r} (oracle teachers' names do)")
    if len(name) > ANNOTATOR_NAME_MAX:
        raise InputError(f"an annotator name has at most {ANNOTATOR_NAME_MAX} characters, got {len(name)}")
    bad = next((c for c in name if unicodedata.category(c).startswith("C")), None)
    if bad is not None:
        raise InputError(f"an annotator name must not contain control characters, got {bad!r}")
    return name


INSTRUCTIONS_MAX = 500
GOLD_FRACTION_MAX = 0.5


def gold_count(n_pairs: int, gold_fraction: float) -> int:
    """How many of a batch's `n_pairs` are gold pairs; ValueError unless 0 <= fraction <= 0.5 and,
    when above 0, it makes at least one gold pair and leaves at least one ordinary pair."""
    if not 0.0 <= gold_fraction <= GOLD_FRACTION_MAX:
        raise InputError(f"gold fraction must be in [0, {GOLD_FRACTION_MAX}], got {gold_fraction}")
    n = round(gold_fraction * n_pairs)
    if gold_fraction > 0 and n == 0:
        raise InputError(f"gold fraction {gold_fraction} of {n_pairs} pairs is not one gold pair")
    return n



def check_instructions(text: Optional[str]) -> Optional[str]:
    """A batch's own task statement without surrounding spaces (None: the task's); ValueError
    unless it is 1-500 characters with no control characters other than a line break."""
    if text is None:
        return None
    text = text.strip()
    if not text:
        raise InputError("instructions must not be empty or only spaces (leave them out for the task's statement)")
    if len(text) > INSTRUCTIONS_MAX:
        raise InputError(f"instructions have at most {INSTRUCTIONS_MAX} characters, got {len(text)}")
    bad = next((c for c in text if c != "\n" and unicodedata.category(c).startswith("C")), None)
    if bad is not None:
        raise InputError(f"instructions must not contain control characters, got {bad!r}")
    return text


def task_statement(s: Session, batch: Batch) -> str:
    """What annotators of this batch are asked to judge: its own instructions, else its task's statement."""
    if batch.instructions:
        return batch.instructions
    ds = s.get(Dataset, batch.dataset_id)
    task = ds.task if ds is not None else ""
    return TASK_STATEMENTS.get(task, task)


def create_annotator(s: Session, name: str) -> tuple[Labeller, str]:
    """A human annotator and its token (returned once; only its hash is stored)."""
    name = check_annotator_name(name)
    token = new_token()
    row, made = _labeller_named(s, name, kind="human", token_hash=hash_token(token))
    if not made:
        raise NameTaken(f"a labeller named {name!r} already exists")
    return row, token


def labeller_by_token(s: Session, token: str) -> Optional[Labeller]:
    return s.exec(select(Labeller).where(Labeller.token_hash == hash_token(token))).first()


def get_or_create_labeller(s: Session, name: str, kind: str) -> Labeller:
    """Used by import: a labeller by name, created without a token if new (callers racing on
    one name get the same row)."""
    return _labeller_named(s, name, kind=kind)[0]


# --- batches and comparisons -------------------------------------------------------------------

def _check_pairs(ds: Dataset, pairs: Sequence[tuple[int, int]]) -> None:
    for i, (a, b) in enumerate(pairs):
        if not (0 <= a < ds.n_segments and 0 <= b < ds.n_segments):
            raise InputError(f"pair {i}: segments ({a}, {b}) outside dataset {ds.id}'s "
                             f"{ds.n_segments} segments (0 to {ds.n_segments - 1})")


def _add_comparisons(s: Session, batch: Batch, pairs: Sequence[tuple[int, int]],
                     gold: Optional[Sequence[Optional[str]]] = None) -> None:
    if gold is not None and len(gold) != len(pairs):
        raise InputError(f"{len(gold)} gold answers for {len(pairs)} pairs")
    bad = next((g for g in gold or [] if g not in (None, "left", "right")), None)
    if bad is not None:
        raise InputError(f"a gold answer is left or right, got {bad!r}")
    s.add_all(Comparison(batch_id=row_id(batch), position=i, seg_1=int(a), seg_2=int(b),
                         gold=None if gold is None else gold[i])
              for i, (a, b) in enumerate(pairs))
    s.flush()


def create_batch(s: Session, *, dataset_id: int, pairs: Sequence[tuple[int, int]], scheme: str,
                 seed: int, name: str, labels_per_pair: int = 1,
                 selection: Optional[dict[str, Any]] = None, n_pairs: Optional[int] = None,
                 gold: Optional[Sequence[Optional[str]]] = None) -> Batch:
    """A batch of these comparisons. With `selection` (how the pairs were chosen from earlier
    labels, see `selection_record`) the scheme is a selection scheme, and with no pairs yet the
    batch is `pending` until `fill_batch` gives it its `n_pairs` comparisons."""
    known = SCHEMES + tuple(x for x in SELECTIONS if x not in SCHEMES)
    if scheme not in known:
        raise InputError(f"unknown pairing scheme {scheme!r}; expected one of {', '.join(known)}")
    if labels_per_pair < 1:
        raise InputError(f"labels_per_pair must be >= 1, got {labels_per_pair}")
    ds = s.get(Dataset, dataset_id)
    if ds is None:
        raise NotFound(f"no dataset with id {dataset_id}")
    _check_pairs(ds, pairs)
    pending = selection is not None and not pairs
    batch = Batch(dataset_id=dataset_id, name=name, scheme=scheme,
                  n_pairs=n_pairs if pending and n_pairs is not None else len(pairs), seed=seed,
                  labels_per_pair=labels_per_pair, status="pending" if pending else "ready",
                  selection_json=None if selection is None else json.dumps(selection, sort_keys=True))
    if gold is not None:
        batch.gold_fraction = sum(g is not None for g in gold) / max(1, len(pairs))
    s.add(batch)
    s.flush()
    _add_comparisons(s, batch, pairs, gold)
    return batch


def draw_batch(s: Session, *, dataset_id: int, n_pairs: int, scheme: str, seed: int, name: str,
               labels_per_pair: int = 1) -> Batch:
    """A batch of `n_pairs` comparisons drawn from the dataset's segments by `scheme`."""
    ds = s.get(Dataset, dataset_id)
    if ds is None:
        raise NotFound(f"no dataset with id {dataset_id}")
    pairs = sample_pairs(scheme, ds.n_segments, n_pairs, seed)
    return create_batch(s, dataset_id=dataset_id, pairs=[(int(a), int(b)) for a, b in pairs], scheme=scheme,
                        seed=seed, name=name, labels_per_pair=labels_per_pair)


def find_batch(s: Session, *, dataset_id: int, scheme: str, n_pairs: int, seed: int) -> Optional[Batch]:
    """The batch drawn by this pairing scheme, size and seed (a selected batch is never one)."""
    return s.exec(
        select(Batch).where(Batch.dataset_id == dataset_id, Batch.scheme == scheme,
                            Batch.n_pairs == n_pairs, Batch.seed == seed,
                            col(Batch.selection_json).is_(None)).order_by(col(Batch.id))
    ).first()


def get_batch(s: Session, batch_id: int) -> Batch:
    row = s.get(Batch, batch_id)
    if row is None:
        raise NotFound(f"no batch with id {batch_id}")
    return row


@dataclass(frozen=True)
class BatchState:
    """What an annotator's requests read of their batch (one plain statement, no ORM row)."""

    n_pairs: int
    labels_per_pair: int
    status: str
    created_at: Any  # as the store gives it: a key, not a time to compute with
    done_pairs: int


_BATCH_STATE = "SELECT n_pairs, labels_per_pair, status, created_at, done_pairs FROM batch WHERE id = :b"


def batch_state(s: db.Store, batch_id: int) -> BatchState:
    row = db.plain_of(s).first(_BATCH_STATE, {"b": batch_id})
    if row is None:
        raise NotFound(f"no batch with id {batch_id}")
    return BatchState(int(row[0]), int(row[1]), str(row[2]), row[3], int(row[4]))


def list_batches(s: Session, dataset_id: Optional[int] = None) -> list[Batch]:
    q = select(Batch).order_by(col(Batch.id))
    if dataset_id is not None:
        q = q.where(Batch.dataset_id == dataset_id)
    return list(s.exec(q))


def comparisons(s: Session, batch_id: int) -> list[Comparison]:
    return list(s.exec(select(Comparison).where(Comparison.batch_id == batch_id)
                       .order_by(col(Comparison.position))))


# --- batches chosen from earlier labels -------------------------------------------------------

def used_pairs(s: Session, *, dataset_id: int) -> set[tuple[int, int]]:
    """Every pair (`pair_key`) in a batch of the dataset: labelled, or waiting in an open batch.
    A selection never proposes one of them again."""
    q = (select(Comparison.seg_1, Comparison.seg_2).join(Batch, col(Comparison.batch_id) == Batch.id)
         .where(Batch.dataset_id == dataset_id))
    return {pair_key(int(a), int(b)) for a, b in s.exec(q)}


def check_selection_scheme(scheme: str) -> str:
    if scheme not in SELECTIONS:
        raise InputError(f"unknown selection scheme {scheme!r}; expected one of {', '.join(SELECTIONS)}")
    return scheme


MAX_MEMBERS = 20


def selection_record(s: Session, *, dataset_id: int, scheme: str, from_batches: Sequence[int],
                     members: int = 5, diversity: bool = False, seed: int = 0) -> dict[str, Any]:
    """How a batch's pairs are to be chosen, checked against the store: the scheme, the ensemble
    size, the batches whose labels it learns from and the ids of those labels (skips apart, fixed
    now, so labels that arrive later do not change the choice), the diversity step and the seed.

    `disagreement` and `entropy` need at least one batch of this dataset with labels; `uniform`
    uses none (batches given to it are recorded). NotFound for an unknown dataset or batch,
    ValueError for anything else wrong."""
    check_selection_scheme(scheme)
    if not 2 <= members <= MAX_MEMBERS:
        raise InputError(f"an ensemble has 2 to {MAX_MEMBERS} members, got {members}")
    ds = s.get(Dataset, dataset_id)
    if ds is None:
        raise NotFound(f"no dataset with id {dataset_id}")
    batch_ids = list(dict.fromkeys(int(b) for b in from_batches))
    if scheme != "uniform" and not batch_ids:
        raise InputError(f"selection {scheme!r} learns from labels: name the batches whose labels to use")
    for b in batch_ids:
        if get_batch(s, b).dataset_id != dataset_id:
            raise InputError(f"batch {b} is not a batch of dataset {dataset_id}")
    label_ids = []
    if batch_ids:
        q = (select(Label.id).join(Comparison, col(Label.comparison_id) == Comparison.id)
             .where(col(Comparison.batch_id).in_(batch_ids), Label.choice != "skip")
             .order_by(col(Label.id)))
        label_ids = [i for i in s.exec(q) if i is not None]
    if scheme != "uniform" and not label_ids:
        raise InputError(f"batch(es) {', '.join(map(str, batch_ids))} have no labels yet "
                         "(skips apart) to learn from")
    return {"scheme": scheme, "members": members, "from_batches": batch_ids, "label_ids": label_ids,
            "n_labels": len(label_ids), "diversity": bool(diversity), "seed": seed}


def selection_labels(s: Session, *, dataset_id: int, label_ids: Sequence[int]) -> dict[str, np.ndarray]:
    """The labels a selection recorded, as seg_1, seg_2 and label (P[segment 2 preferred]), in id
    order; ValueError if one is gone (undone) or not of this dataset."""
    ids = sorted({int(i) for i in label_ids})
    rows: list[tuple[int, int, int, str]] = []
    for i in range(0, len(ids), 500):
        q = (select(Label.id, Comparison.seg_1, Comparison.seg_2, Label.choice)
             .join(Comparison, col(Label.comparison_id) == Comparison.id)
             .join(Batch, col(Comparison.batch_id) == Batch.id)
             .where(col(Label.id).in_(ids[i:i + 500]), Batch.dataset_id == dataset_id))
        rows += [(a, b, c, d) for a, b, c, d in s.exec(q) if a is not None]
    if len(rows) != len(ids):
        missing = sorted(set(ids) - {r[0] for r in rows})
        raise ValueError(f"{len(missing)} recorded label(s) are no longer in dataset {dataset_id} "
                         f"(first id {missing[0]})")
    rows.sort()
    return {"seg_1": np.array([r[1] for r in rows], dtype=np.int64),
            "seg_2": np.array([r[2] for r in rows], dtype=np.int64),
            "label": np.array([choice_to_label(r[3]) for r in rows], dtype=np.float32)}


def fill_batch(s: Session, *, batch_id: int, pairs: Sequence[tuple[int, int]],
               selection: Optional[dict[str, Any]], gold: Optional[Sequence[Optional[str]]] = None) -> Batch:
    """Give a pending batch the comparisons its selection chose (and the record, completed with
    what the choice used); refused (PairsTaken) if one of them entered another batch meanwhile,
    also where that batch's fill runs at the same time, in another process or host. A batch
    waiting for its gold pairs has no selection: its pairs are drawn, with their `gold` answers."""
    batch = get_batch(s, batch_id)
    # Fills of one dataset's batches run one at a time (by a lock on the dataset's row held to the
    # commit), so the pairs another fill stores are seen by the check below, or wait for it.
    db.lock_row(s, Dataset, batch.dataset_id)
    s.refresh(batch)
    if batch.status != "pending":
        raise ValueError(f"batch {batch_id} is {batch.status}, not pending")
    if len(pairs) != batch.n_pairs:
        raise ValueError(f"batch {batch_id} wants {batch.n_pairs} pairs, got {len(pairs)}")
    ds = s.get(Dataset, batch.dataset_id)
    if ds is None:
        raise NotFound(f"no dataset with id {batch.dataset_id}")
    _check_pairs(ds, pairs)
    taken = used_pairs(s, dataset_id=batch.dataset_id) & {pair_key(int(a), int(b)) for a, b in pairs}
    if taken and selection is not None:
        raise PairsTaken(f"{len(taken)} chosen pair(s) entered another batch meanwhile, e.g. {min(taken)}")
    _add_comparisons(s, batch, pairs, gold)
    batch.status, batch.error = "ready", None
    if selection is not None:
        batch.selection_json = json.dumps(selection, sort_keys=True)
    s.add(batch)
    s.flush()
    return batch


def fail_batch(s: Session, *, batch_id: int, error: str) -> None:
    """A pending batch whose pairs could not be chosen: `failed`, with the reason."""
    batch = get_batch(s, batch_id)
    if batch.status == "pending":
        batch.status, batch.error = "failed", error[:4000]
        s.add(batch)
        s.flush()


# --- labels ------------------------------------------------------------------------------------

@dataclass
class LabelIn:
    comparison_id: int
    choice: str
    shown_at: Optional[datetime] = None
    answered_at: Optional[datetime] = None
    response_ms: Optional[float] = None
    request_id: Optional[str] = None


_LABEL_COLUMNS = ("comparison_id", "labeller_id", "choice", "shown_at", "answered_at", "response_ms",
                  "request_id")
_LABELS_PER_INSERT = 200  # rows per multi-row INSERT (7 parameters each, well under SQLite's limit)


def _insert_labels(n: int) -> str:
    """An INSERT of n label rows that skips any a unique constraint says exist (comparison and
    labeller, or request id) and returns the new rows' comparison ids."""
    values = ", ".join("(" + ", ".join(f":{c}_{i}" for c in _LABEL_COLUMNS) + ")" for i in range(n))
    return (f"INSERT INTO label ({', '.join(_LABEL_COLUMNS)}) VALUES {values} "
            "ON CONFLICT DO NOTHING RETURNING comparison_id")


def write_labels(s: db.Store, *, labeller_id: int, labels: Iterable[LabelIn]) -> int:
    """Insert labels, keeping any that already exist for (comparison, labeller) or request id.

    Returns how many rows were new. Re-running an oracle, or a retried POST, adds nothing.
    """
    rows = []
    choice: dict[int, str] = {}
    for lab in labels:
        choice_to_label(lab.choice)  # validates
        rows.append((lab.comparison_id, labeller_id, lab.choice, lab.shown_at, lab.answered_at or utcnow(),
                     lab.response_ms, lab.request_id))
        choice.setdefault(lab.comparison_id, lab.choice)  # of two rows for one pair, the first is inserted
    if not rows:
        return 0
    p = db.plain_of(s)
    new: list[int] = []
    for i in range(0, len(rows), _LABELS_PER_INSERT):
        chunk = rows[i:i + _LABELS_PER_INSERT]
        params = {f"{c}_{j}": v for j, row in enumerate(chunk) for c, v in zip(_LABEL_COLUMNS, row)}
        new += [int(r[0]) for r in p.rows(_insert_labels(len(chunk)), params)]
    count_human_answers(p, labeller_id=labeller_id, delta=1,
                        comparison_ids=[c for c in new if choice[c] != "skip"])
    return len(new)


# A labeller's answers change the kept counts (`Comparison.human_answers`, `Batch.done_pairs`)
# when the labeller is human and the answer is not a skip. A pair is done when its count reaches
# its batch's labels_per_pair: after adding one, the pairs now at k; after removing one, at k - 1.
_HUMAN = "SELECT kind = 'human' FROM labeller WHERE id = :l"
_ANSWERS = "UPDATE comparison SET human_answers = human_answers + :d WHERE id IN (:ids)"
_DONE = """
UPDATE batch SET done_pairs = done_pairs + :d * (
    SELECT count(*) FROM comparison c WHERE c.batch_id = batch.id AND c.id IN (:ids)
    AND c.human_answers = batch.labels_per_pair - :below)
WHERE id IN (SELECT batch_id FROM comparison WHERE id IN (:ids))
"""


def count_human_answers(s: db.Store, *, labeller_id: int, comparison_ids: Sequence[int], delta: int) -> None:
    """Keep the counts as one answer (not a skip) by this labeller to each of these pairs is
    added (`delta` 1) or removed (-1), in the caller's transaction."""
    p = db.plain_of(s)
    if not comparison_ids or not p.scalar(_HUMAN, {"l": labeller_id}):
        return
    for i in range(0, len(comparison_ids), 500):
        ids = [int(c) for c in comparison_ids[i:i + 500]]
        p.run(_ANSWERS, {"d": delta, "ids": ids})
        p.run(_DONE, {"d": delta, "ids": ids, "below": 0 if delta > 0 else 1})


@dataclass
class LabelRow:
    """A label joined with its comparison: what the trainer and the exports consume."""

    comparison_id: int
    batch_id: int
    batch_name: str
    position: int
    seg_1: int
    seg_2: int
    labeller: str
    labeller_kind: str
    choice: str
    shown_at: Optional[datetime]
    answered_at: datetime
    response_ms: Optional[float]
    gold: Optional[str] = None  # the comparison's known answer, for a gold pair


def label_rows(s: Session, *, dataset_id: int, batch_id: Optional[int] = None,
               labeller: Optional[str] = None, labeller_kind: Optional[str] = None,
               include_skips: bool = True) -> list[LabelRow]:
    q = (select(Label, Comparison, Batch, Labeller)
         .join(Comparison, col(Label.comparison_id) == Comparison.id)
         .join(Batch, col(Comparison.batch_id) == Batch.id)
         .join(Labeller, col(Label.labeller_id) == Labeller.id)
         .where(Batch.dataset_id == dataset_id))
    if batch_id is not None:
        q = q.where(Batch.id == batch_id)
    if labeller is not None:
        q = q.where(Labeller.name == labeller)
    if labeller_kind is not None:
        q = q.where(Labeller.kind == labeller_kind)
    if not include_skips:
        q = q.where(Label.choice != "skip")
    q = q.order_by(col(Batch.id), col(Comparison.position), col(Labeller.name))
    return [
        LabelRow(row_id(c), row_id(b), b.name, c.position, c.seg_1, c.seg_2, who.name, who.kind, lab.choice,
                 lab.shown_at, lab.answered_at, lab.response_ms, c.gold)
        for lab, c, b, who in s.exec(q)
    ]


def selected_label_rows(s: Session, *, dataset_id: int, batch_id: Optional[int] = None,
                        batch_ids: Optional[Sequence[int]] = None, labeller: Optional[str] = None,
                        labeller_kind: Optional[str] = None) -> list[LabelRow]:
    """The labels a run learns from: of one batch, of several (in the order given), or of the
    whole dataset, optionally of one labeller or one kind of labeller."""
    return [row for b in (list(dict.fromkeys(batch_ids)) if batch_ids else [batch_id])
            for row in label_rows(s, dataset_id=dataset_id, batch_id=b, labeller=labeller,
                                  labeller_kind=labeller_kind)]


def preference_arrays(rows: Sequence[LabelRow]) -> dict[str, np.ndarray]:
    """seg_1, seg_2 (segment indices) and label (P[segment 2 preferred]) without skips."""
    kept = [r for r in rows if r.choice != "skip"]
    return {
        "seg_1": np.array([r.seg_1 for r in kept], dtype=np.int64),
        "seg_2": np.array([r.seg_2 for r in kept], dtype=np.int64),
        "label": np.array([choice_to_label(r.choice) for r in kept], dtype=np.float32),
    }


def count_labels(s: Session, batch_id: int) -> dict[str, int]:
    q = (select(Label.choice, func.count()).join(Comparison, col(Label.comparison_id) == Comparison.id)
         .where(Comparison.batch_id == batch_id).group_by(Label.choice))
    counts = {c: 0 for c in CHOICES}
    counts.update({c: n for c, n in s.exec(q)})
    return counts
