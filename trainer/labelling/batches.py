"""A batch for the label page made in this process: its gold pairs or its selection chosen here
(what a trainer worker's `gold` or `select` job does for a batch the API made), then stored by the
one entry point, `storage.batchspec.make_batch`. The CLI, the benchmarks and the tests use it."""

from __future__ import annotations

from typing import Optional

from storage import db
from storage.batchspec import BatchSpec, ChosenPairs, make_batch, selection_of
from storage.datasets import get_dataset
from storage.models import Batch, Job
from trainer.labelling.active import choose_pairs
from trainer.labelling.gold import gold_batch_pairs
from trainer.sim.render import check_camera


def choose(spec: BatchSpec) -> Optional[ChosenPairs]:
    """The spec's pairs where choosing them takes the trainer (gold pairs, a selection); None
    where `make_batch` draws them itself."""
    if spec.select is not None:
        with db.session() as s:
            record = selection_of(s, spec)
        choice = choose_pairs(spec.dataset_id, spec.n_pairs, record)
        return ChosenPairs([(int(a), int(b)) for a, b in choice.pairs], selection=choice.record)
    if spec.n_gold:
        pairs, answers = gold_batch_pairs(spec.dataset_id, spec.n_pairs, spec.scheme, spec.seed, spec.gold_fraction)
        return ChosenPairs(pairs, gold=answers)
    return None


def make_batch_here(spec: BatchSpec, workers: Optional[int] = None) -> tuple[Batch, Job]:
    """The batch with its pairs chosen in this process and its clip render queued: (batch, render
    job). The camera is checked against the dataset's task first; nothing is stored when a check
    or the choice fails."""
    with db.session() as s:
        check_camera(get_dataset(s, spec.dataset_id).task, spec.camera)
    chosen = choose(spec)
    with db.session() as s:
        return make_batch(s, spec, chosen=chosen, workers=workers)
