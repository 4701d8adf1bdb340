"""`storage.batchspec`: the one way to make a batch for the label page, its rules, and what it
stores (or, when a rule fails, does not)."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from storage import db
from storage import jobs as jobstore
from storage import labels as store
from storage.batchspec import BatchSpec, ChosenPairs, make_batch
from storage.clips import batch_view, clip_counts
from storage.datasets import DatasetNotFound


@pytest.mark.parametrize("fields, message", [
    ({"n_pairs": 0}, "greater than or equal to 1"),
    ({"n_pairs": 100_001}, "less than or equal to 100000"),
    ({"dataset_id": 2**63}, "less than or equal to 9223372036854775807"),
    ({"labels_per_pair": 21}, "less than or equal to 20"),
    ({"size": 100}, "size must be a multiple of 16"),
    ({"size": 2048}, "less than or equal to 1024"),
    ({"fps": 0.5}, "greater than or equal to 1"),
    ({"camera": "nope"}, "Input should be 'default'"),
    ({"scheme": "greedy"}, "Input should be 'sparse' or 'uniform'"),
    ({"instructions": " \n "}, "instructions must not be empty"),
    ({"instructions": "a\x07b"}, "must not contain control characters"),
    ({"from_labels": [2]}, "from_labels needs select"),
    ({"gold_fraction": 0.25, "select": "uniform"}, "gold_fraction goes with scheme, not with select"),
    ({"gold_fraction": 0.01}, "is not one gold pair"),
    ({"members": 1, "select": "uniform"}, "greater than or equal to 2"),
    ({"surprise": 1}, "Extra inputs are not permitted"),
])
def test_the_spec_refuses_what_no_batch_can_be(fields, message):
    with pytest.raises(ValidationError, match=message):
        BatchSpec(**{"dataset_id": 1, "n_pairs": 4, **fields})


def test_the_spec_keeps_its_values_tidy():
    spec = BatchSpec(dataset_id=1, n_pairs=10, gold_fraction=0.2, instructions="  Open the door.  ")
    assert spec.instructions == "Open the door." and spec.n_gold == 2 and spec.needs_trainer
    assert spec.batch_name().startswith("human-sparse-10-s0-gold20-i")
    assert BatchSpec(dataset_id=1, n_pairs=3, select="entropy", from_labels=[1]).batch_name() == "human-entropy-3-s0-from1"
    assert not BatchSpec(dataset_id=1, n_pairs=3).needs_trainer


SETTINGS = [{}, {"seed": 1}, {"n_pairs": 21}, {"scheme": "uniform"}, {"labels_per_pair": 3}, {"gold_fraction": 0.2},
            {"gold_fraction": 0.25}, {"min_viewing": False}, {"camera": "corner2"}, {"size": 128}, {"fps": 10},
            {"fps": 10.5}, {"fmt": "webm"}, {"instructions": "Open the door."}, {"instructions": "Close the door."},
            {"select": "uniform"}, {"select": "entropy"}, {"select": "entropy", "members": 3},
            {"select": "entropy", "diversity": True}, {"select": "entropy", "from_labels": [1]},
            {"select": "entropy", "from_labels": [1, 2]}, {"select": "entropy", "from_labels": [12]},
            {"min_viewing": False, "labels_per_pair": 3},
            {"select": "entropy", "from_labels": list(range(1, 400))},
            {"select": "entropy", "from_labels": list(range(1, 401))}]


def test_default_names_tell_different_settings_apart():
    names = [BatchSpec(**{"dataset_id": 1, "n_pairs": 20, **fields}).batch_name() for fields in SETTINGS]
    assert len(set(names)) == len(names), names
    assert names[0] == "human-sparse-20-s0" and names[1] == "human-sparse-20-s1"  # the defaults read as before
    assert "human-sparse-20-s0-x3-nominview" in names and all(len(n) <= 100 for n in names)
    # the same settings, the same name; a name given is kept as it is
    assert BatchSpec(dataset_id=1, n_pairs=20, min_viewing=False).batch_name() == "human-sparse-20-s0-nominview"
    assert BatchSpec(dataset_id=1, n_pairs=20, min_viewing=False, name="mine").batch_name() == "mine"


def test_make_batch_stores_the_distinct_default_names(dataset):
    with db.session() as s:
        one, _ = make_batch(s, BatchSpec(dataset_id=dataset, n_pairs=5, seed=1))
        other, _ = make_batch(s, BatchSpec(dataset_id=dataset, n_pairs=5, seed=1, min_viewing=False, size=64))
        named, _ = make_batch(s, BatchSpec(dataset_id=dataset, n_pairs=5, seed=1, name="human-sparse-5-s1"))
        assert (one.name, other.name, named.name) == (
            "human-sparse-5-s1", "human-sparse-5-s1-nominview-64px", "human-sparse-5-s1")


def test_drawn_pairs_make_a_ready_batch_with_its_look_and_a_render_job(dataset):
    spec = BatchSpec(dataset_id=dataset, n_pairs=5, scheme="uniform", seed=2, size=64, fps=10, fmt="webm",
                     labels_per_pair=2, instructions="Which one opens it?", min_viewing=False, name="mine")
    with db.session() as s:
        batch, job = make_batch(s, spec)
        assert (batch.status, batch.n_pairs, batch.name, batch.labels_per_pair) == ("ready", 5, "mine", 2)
        assert batch.instructions == "Which one opens it?" and batch.min_viewing is False
        view = batch_view(s, batch_id=batch.id)
        assert view is not None and (view.camera, view.size, view.fps, view.fmt) == ("default", 64, 10.0, "webm")
        assert job.kind == "render" and view.render_job_id == job.id
        assert len(store.comparisons(s, batch.id)) == 5 and clip_counts(s, batch_id=batch.id)["pending"] > 0


@pytest.mark.parametrize("fields, kind", [({"gold_fraction": 0.2}, "gold"), ({"select": "uniform"}, "select")])
def test_pairs_the_trainer_chooses_make_a_pending_batch_and_its_job(dataset, fields, kind):
    with db.session() as s:
        batch, job = make_batch(s, BatchSpec(dataset_id=dataset, n_pairs=10, **fields))
        assert batch.status == "pending" and batch.n_pairs == 10 and store.comparisons(s, batch.id) == []
        assert job.kind == kind and job.payload == {"batch_id": batch.id} and batch.select_job_id == job.id
        assert batch_view(s, batch_id=batch.id) is not None


def test_pairs_chosen_in_process_make_a_ready_batch(dataset):
    spec = BatchSpec(dataset_id=dataset, n_pairs=4, gold_fraction=0.25)
    chosen = ChosenPairs([(0, 1), (2, 3), (4, 5), (6, 7)], gold=[None, "left", None, None])
    with db.session() as s:
        batch, job = make_batch(s, spec, chosen=chosen)
        assert batch.status == "ready" and job.kind == "render" and batch.gold_fraction == pytest.approx(0.25)
        assert [c.gold for c in store.comparisons(s, batch.id)] == [None, "left", None, None]


@pytest.mark.parametrize("fields, chosen, message", [
    ({}, ChosenPairs([(0, 1)]), "this one draws them"),
    ({"gold_fraction": 0.5}, ChosenPairs([(0, 1), (2, 3)], gold=[None, None]), "wants 1 gold pairs, 0 were chosen"),
    ({"gold_fraction": 0.5}, ChosenPairs([(0, 1)], gold=["left"]), "wants 2 pairs, 1 were chosen"),
    ({"select": "uniform"}, ChosenPairs([(0, 1), (2, 3)]), "come with its record"),
    ({"gold_fraction": 0.5}, ChosenPairs([(0, 1), (2, 999)], gold=[None, "right"]), "outside dataset"),
])
def test_chosen_pairs_that_do_not_fit_store_nothing(dataset, fields, chosen, message):
    with db.session() as s:
        with pytest.raises(ValueError, match=message):
            make_batch(s, BatchSpec(dataset_id=dataset, n_pairs=2, **fields), chosen=chosen)
        s.rollback()
        assert store.list_batches(s, dataset) == [] and jobstore.list_jobs(s) == []


def test_a_selection_the_store_cannot_back_stores_nothing(dataset):
    with db.session() as s:
        with pytest.raises(ValueError, match="name the batches whose labels to use"):
            make_batch(s, BatchSpec(dataset_id=dataset, n_pairs=2, select="entropy"))
        with pytest.raises(store.NotFound, match="no batch with id 99"):
            make_batch(s, BatchSpec(dataset_id=dataset, n_pairs=2, select="entropy", from_labels=[99]))
        with pytest.raises(DatasetNotFound, match="no dataset with id 42"):
            make_batch(s, BatchSpec(dataset_id=42, n_pairs=2))
        s.rollback()
        assert store.list_batches(s) == [] and jobstore.list_jobs(s) == []
