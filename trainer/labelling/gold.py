"""Gold pairs: comparisons whose answer an oracle teacher fixes because its scores of the two
segments are far apart, mixed into a human batch at random places so annotators cannot tell them
from the others. Their answers measure each annotator (`storage.quality`).

The teacher scores up to `MAX_SCORED` segments of the dataset; among `CANDIDATES_PER_GOLD` random
pairs of them per gold pair, the ones with the largest score gap relative to the spread of the
scores are kept, and the better-scored segment is the answer (never `equal`: a clear gap only).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from storage import db
from storage import labels as store
from storage.batchspec import ChosenPairs, fill_pending_batch
from storage.datasets import dataset_folder, get_dataset, load_metadata, segment_arrays
from storage.pairs import pair_key, sample_pairs
from trainer import seeds
from trainer.labelling.oracle import SCORE_KEYS, teacher_for
from trainer.labelling.teachers import TeacherConfig, segment_scores

MAX_SCORED = 2000
CANDIDATES_PER_GOLD = 20


@dataclass
class GoldPairs:
    pairs: list[tuple[int, int]]  # (seg_1, seg_2), shown left and right
    answers: list[str]  # left | right: the better-scored segment
    gaps: list[float]  # score gap / the scores' standard deviation


def choose_gold(dataset_id: int, n_gold: int, seed: int, exclude: Iterable[tuple[int, int]] = (),
                teacher: TeacherConfig = TeacherConfig()) -> GoldPairs:
    """`n_gold` clearly decided pairs of the dataset's segments, none of them in `exclude`."""
    with db.session() as s:
        ds = get_dataset(s, dataset_id)
    teacher = teacher_for(load_metadata(ds), teacher, dataset_folder(ds))
    rng = seeds.rng(seed, seeds.GOLD_PAIRS)
    scored = np.sort(rng.choice(ds.n_segments, size=min(ds.n_segments, MAX_SCORED), replace=False))
    segs = segment_arrays(ds, SCORE_KEYS, indices=scored)
    scores = segment_scores(teacher, ds.task, {k: segs[k] for k in SCORE_KEYS})
    spread = float(np.std(scores)) or 1.0
    cand = sample_pairs("uniform", len(scored), CANDIDATES_PER_GOLD * n_gold, int(rng.integers(2**31)))
    gap = np.abs(scores[cand[:, 1]] - scores[cand[:, 0]]) / spread
    taken = {pair_key(a, b) for a, b in exclude}
    out = GoldPairs([], [], [])
    for i in np.argsort(-gap, kind="stable"):
        a, b = int(scored[cand[i, 0]]), int(scored[cand[i, 1]])
        if len(out.pairs) == n_gold or gap[i] == 0:
            break
        if pair_key(a, b) in taken:
            continue
        taken.add(pair_key(a, b))
        out.pairs.append((a, b))
        out.answers.append("right" if scores[cand[i, 1]] > scores[cand[i, 0]] else "left")
        out.gaps.append(float(gap[i]))
    if len(out.pairs) < n_gold:
        raise ValueError(f"the dataset has only {len(out.pairs)} clearly decided pairs for {n_gold} gold pairs")
    return out


def gold_batch_pairs(dataset_id: int, n_pairs: int, scheme: str, seed: int,
                     gold_fraction: float) -> tuple[list[tuple[int, int]], list]:
    """A batch's `n_pairs`: the ordinary ones drawn by `scheme`, the gold ones chosen by the
    teacher, in one random order, with each pair's gold answer or None."""
    n_gold = store.gold_count(n_pairs, gold_fraction)
    with db.session() as s:
        n_segments = get_dataset(s, dataset_id).n_segments
    ordinary = [(int(a), int(b)) for a, b in sample_pairs(scheme, n_segments, n_pairs - n_gold, seed)]
    return mix_in_gold(ordinary, choose_gold(dataset_id, n_gold, seed, exclude=ordinary), seed)


def fill_gold_pending(batch_id: int) -> dict:
    """The `gold` job of a batch made by the API with a gold fraction: draw and store its pairs,
    queue their clips' render; the batch is marked `failed` with the reason when that fails."""
    with db.session() as s:
        batch = store.get_batch(s, batch_id)
    if batch.status != "pending":  # a re-run of a job whose batch is already filled
        return {"batch_id": batch_id, "status": batch.status}
    try:
        pairs, answers = gold_batch_pairs(batch.dataset_id, batch.n_pairs, batch.scheme, batch.seed,
                                          batch.gold_fraction)
        with db.session() as s:
            render = fill_pending_batch(s, batch_id=batch_id, chosen=ChosenPairs(pairs, gold=answers))
            render_job = None if render is None else render.id
    except Exception as e:
        with db.session() as s:
            store.fail_batch(s, batch_id=batch_id, error=f"{type(e).__name__}: {e}")
        raise
    return {"batch_id": batch_id, "status": "ready", "pairs": len(pairs),
            "gold": sum(a is not None for a in answers), "render_job_id": render_job}


def mix_in_gold(pairs: list[tuple[int, int]], gold: GoldPairs, seed: int) -> tuple[list[tuple[int, int]], list]:
    """The ordinary pairs and the gold pairs in one random order; each pair's gold answer or None."""
    rows = [(p, None) for p in pairs] + list(zip(gold.pairs, gold.answers))
    order = np.random.default_rng([seed, seeds.GOLD_PAIRS, 1]).permutation(len(rows))
    return [rows[i][0] for i in order], [rows[i][1] for i in order]
