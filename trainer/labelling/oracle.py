"""Oracle labelling: a teacher answers a batch's comparisons and writes ordinary label rows.

On data whose levels are checkpoints of one SAC run the `expert` teacher is the paper's oracle,
the best level's own log-probability of a segment's actions, unless another checkpoint is named.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Optional

import numpy as np

from storage import db
from storage import labels as store
from storage.datasets import check_arrays, dataset_folder, get_dataset, load_metadata, segment_arrays
from storage.models import row_id
from trainer import seeds
from trainer.labelling.teachers import TeacherConfig, decide, exact_ties, segment_scores

SCORE_KEYS = ("obs", "obs_full", "action", "reward")


@dataclass
class OracleResult:
    batch_id: int
    labeller: str
    comparisons: int
    new_labels: int
    counts: dict[str, int]
    ties: int
    """Comparisons whose two segments this teacher scores as an exact tie (labelled equal)."""

    @property
    def tie_share(self) -> float:
        return self.ties / max(self.comparisons, 1)


def batch_for(dataset_id: int, n_pairs: int, scheme: str, seed: int) -> int:
    """The batch drawn from this dataset with this scheme, size and seed; created on first use."""
    with db.session() as s:
        ds = get_dataset(s, dataset_id)  # a clear error for an unknown dataset
        found = store.find_batch(s, dataset_id=dataset_id, scheme=scheme, n_pairs=n_pairs, seed=seed)
        if found is not None:
            return row_id(found)
        check_arrays(ds)  # a corrupt dataset gets no batch
        return row_id(store.draw_batch(s, dataset_id=dataset_id, n_pairs=n_pairs, scheme=scheme, seed=seed,
                                       name=f"{scheme}-{n_pairs}-s{seed}"))


def teacher_for(metadata: dict, teacher: TeacherConfig, folder: Optional[Path] = None) -> TeacherConfig:
    """The expert teachers score with the best level's SAC checkpoint where the data has one; a
    dataset holds its levels' checkpoints (`levels/`), read from its `folder`."""
    best = metadata["levels"][-1]["behaviour"]
    if teacher.name in ("expert", "advantage") and teacher.checkpoint is None and best["kind"] == "sac":
        return replace(teacher, checkpoint=best["checkpoint"], base=None if folder is None else str(folder))
    return teacher


def label_batch(batch_id: int, teacher: TeacherConfig, seed: int = 0) -> OracleResult:
    """Have `teacher` answer every comparison of a batch it has not answered yet."""
    with db.session() as s:
        batch = store.get_batch(s, batch_id)
        ds = get_dataset(s, batch.dataset_id)
        comps = store.comparisons(s, batch_id)
    teacher = teacher_for(load_metadata(ds), teacher, dataset_folder(ds))
    used = np.unique([c.seg_1 for c in comps] + [c.seg_2 for c in comps])
    segs = segment_arrays(ds, SCORE_KEYS, indices=used)
    scores = np.zeros(ds.n_segments)
    scores[used] = segment_scores(teacher, ds.task, {k: segs[k] for k in SCORE_KEYS})
    rng = seeds.oracle_rng(seed, batch_id)
    s1, s2 = scores[[c.seg_1 for c in comps]], scores[[c.seg_2 for c in comps]]
    choices = decide(s1, s2, teacher, rng)
    ties = int(exact_ties(s1, s2, teacher.tie_rtol).sum())
    with db.session() as s:
        who = store.get_or_create_oracle(s, teacher.labeller_name(), teacher.to_dict())
        new = store.write_labels(s, labeller_id=row_id(who), labels=[
            store.LabelIn(comparison_id=row_id(c), choice=ch) for c, ch in zip(comps, choices)])
        counts = store.count_labels(s, batch_id)
        return OracleResult(batch_id, who.name, len(comps), new, counts, ties)


def label_oracle(dataset_id: int, n_pairs: int, teacher: TeacherConfig, seed: int = 0,
                 scheme: str = "sparse", batch_id: Optional[int] = None) -> OracleResult:
    if batch_id is None:
        batch_id = batch_for(dataset_id, n_pairs, scheme, seed)
    return label_batch(batch_id, teacher, seed)
