"""Active selection on the session's small real dataset (60 segments), with tiny real ensembles."""

from __future__ import annotations

import numpy as np
import pytest

from storage import db
from storage import labels as store
from storage.datasets import get_dataset, segment_arrays
from storage.pairs import pair_key
from trainer.labelling import active
from trainer.labelling.oracle import label_oracle
from trainer.labelling.teachers import TeacherConfig

TINY = {"mlp_hidden": 16, "mlp_layers": 2, "adv_max_steps": 30, "adv_min_steps": 10,
        "adv_check_every": 10, "adv_batch": 16}


@pytest.fixture
def labelled(dataset: int) -> dict:
    """The dataset with 20 oracle-labelled sparse pairs (batch 1) and an open, unlabelled batch."""
    first = label_oracle(dataset, 20, TeacherConfig("expert"), seed=1).batch_id
    with db.session() as s:
        open_batch = store.draw_batch(s, dataset_id=dataset, n_pairs=5, scheme="sparse", seed=9,
                                      name="open").id
    return {"dataset": dataset, "labelled": first, "open": open_batch}


def _keys(pairs) -> set[tuple[int, int]]:
    return {pair_key(int(a), int(b)) for a, b in pairs}


@pytest.mark.parametrize("scheme, diversity", [("disagreement", False), ("entropy", True),
                                               ("uniform", True), ("uniform", False)])
def test_selection_is_deterministic_for_a_seed_and_never_repeats_a_pair(labelled, scheme, diversity):
    ds, src = labelled["dataset"], [labelled["labelled"]]
    a = active.select_batch(ds, 8, scheme, src, members=3, diversity=diversity, seed=4, model=TINY)
    b = active.select_batch(ds, 8, scheme, src, members=3, diversity=diversity, seed=4, model=TINY)
    np.testing.assert_array_equal(a.pairs, b.pairs)
    np.testing.assert_array_equal(a.scores, b.scores)
    assert a.pairs.shape == (8, 2) and (a.pairs[:, 0] != a.pairs[:, 1]).all()
    assert len(_keys(a.pairs)) == 8  # no pair twice in the batch
    with db.session() as s:
        used = store.used_pairs(s, dataset_id=ds)
        labelled_pairs = _keys((r.seg_1, r.seg_2) for r in store.label_rows(s, dataset_id=ds))
        open_pairs = _keys((c.seg_1, c.seg_2) for c in store.comparisons(s, labelled["open"]))
    assert labelled_pairs and open_pairs and labelled_pairs | open_pairs <= used
    assert not _keys(a.pairs) & used  # neither a labelled pair nor one waiting in the open batch
    assert a.record["scheme"] == scheme and a.record["seed"] == 4 and a.record["diversity"] is diversity
    assert a.record["from_batches"] == src and a.record["n_labels"] == 20
    assert len(a.record["label_ids"]) == 20 and a.record["excluded_pairs"] == len(used)
    if scheme != "uniform":
        assert a.record["model"]["mlp_hidden"] == 16 and a.record["members"] == 3
    other = active.select_batch(ds, 8, scheme, src, members=3, diversity=diversity, seed=5, model=TINY)
    assert _keys(other.pairs) != _keys(a.pairs)


def test_the_record_chooses_again_what_it_chose(labelled):
    """Stored on the batch, the completed record reproduces the choice (with the same batches)."""
    ds = labelled["dataset"]
    a = active.select_batch(ds, 6, "disagreement", [labelled["labelled"]], members=2, seed=1, model=TINY)
    again = active.choose_pairs(ds, 6, a.record)
    np.testing.assert_array_equal(a.pairs, again.pairs)
    assert again.record == a.record


def test_consecutive_rounds_never_repropose(labelled):
    ds = labelled["dataset"]
    seen = set()
    sources = [labelled["labelled"]]
    for round_seed in range(3):
        c = active.select_batch(ds, 6, "entropy", sources, members=2, seed=round_seed, model=TINY)
        keys = _keys(c.pairs)
        assert not keys & seen
        seen |= keys
        with db.session() as s:
            b = store.create_batch(s, dataset_id=ds, pairs=[tuple(p) for p in c.pairs.tolist()],
                                   scheme="entropy", seed=round_seed, name=f"round{round_seed}",
                                   selection=c.record)
            assert b.status == "ready" and b.selection == c.record
        sources.append(label_oracle(ds, 0, TeacherConfig("expert"), batch_id=b.id).batch_id)


def test_ensemble_members_differ(labelled):
    ds = labelled["dataset"]
    with db.session() as s:
        row = get_dataset(s, ds)
        rec = store.selection_record(s, dataset_id=ds, scheme="disagreement",
                                     from_batches=[labelled["labelled"]], members=3)
        prefs = store.selection_labels(s, dataset_id=ds, label_ids=rec["label_ids"])
    segs = segment_arrays(row, ("obs", "action"))
    scores = active.ensemble_scores(segs["obs"].astype(np.float32), segs["action"].astype(np.float32),
                                    prefs, members=3, seed=0, model=TINY)
    assert scores.shape == (3, row.n_segments) and np.isfinite(scores).all()
    for i in range(3):
        for j in range(i + 1, 3):
            assert not np.allclose(scores[i], scores[j]), (i, j)
    probs = active.preference_probs(scores, np.array([[0, 1], [2, 3], [4, 5]]))
    assert probs.shape == (3, 3) and (active.disagreement(probs) > 0).all()
    # the resamples themselves differ, and a member is the same for the same seed
    again = active.ensemble_scores(segs["obs"].astype(np.float32), segs["action"].astype(np.float32),
                                   prefs, members=1, seed=0, model=TINY)
    np.testing.assert_array_equal(again[0], scores[0])


def test_scores_and_k_center_by_hand():
    probs = np.array([[0.9, 0.5, 0.2], [0.1, 0.5, 0.2]])  # members x pairs
    np.testing.assert_allclose(active.disagreement(probs), [0.16, 0.0, 0.0])
    ent = active.entropy(probs)
    assert ent[0] == pytest.approx(np.log(2)) and ent[1] == pytest.approx(np.log(2))
    assert ent[2] == pytest.approx(-(0.2 * np.log(0.2) + 0.8 * np.log(0.8)))
    x = np.array([[0.0], [0.1], [5.0], [10.0], [10.1]])
    assert active.k_center(x, 3).tolist() == [0, 4, 2]
    assert sorted(active.k_center(np.zeros((4, 2)), 4).tolist()) == [0, 1, 2, 3]  # distinct even for copies
    with pytest.raises(ValueError, match="k-center needs"):
        active.k_center(x, 6)


def test_bad_requests_are_refused(labelled, tmp_path):
    ds = labelled["dataset"]
    with pytest.raises(ValueError, match="unknown selection scheme 'greedy'"):
        active.select_batch(ds, 4, "greedy", [labelled["labelled"]])
    with pytest.raises(ValueError, match="name the batches whose labels"):
        active.select_batch(ds, 4, "disagreement", [])
    with pytest.raises(ValueError, match="have no labels yet"):
        active.select_batch(ds, 4, "entropy", [labelled["open"]])
    with pytest.raises(store.NotFound, match="no batch with id 99"):
        active.select_batch(ds, 4, "entropy", [99])
    with pytest.raises(ValueError, match="2 to 20 members"):
        active.select_batch(ds, 4, "entropy", [labelled["labelled"]], members=1)
    with pytest.raises(ValueError, match=r"pair\(s\) in no batch yet; 5000 were asked for"):
        active.select_batch(ds, 5000, "uniform", [])


def test_a_selected_batch_survives_export_and_import(labelled, tmp_path, monkeypatch):
    import json

    import jsonschema

    from storage.export import export, import_export

    ds = labelled["dataset"]
    c = active.select_batch(ds, 5, "disagreement", [labelled["labelled"]], members=2, seed=3, model=TINY)
    with db.session() as s:
        b = store.create_batch(s, dataset_id=ds, pairs=[tuple(p) for p in c.pairs.tolist()],
                               scheme="disagreement", seed=3, name="chosen", selection=c.record)
        batch_id = b.id
    label_oracle(ds, 0, TeacherConfig("expert"), batch_id=batch_id)
    with db.session() as s:
        out = export(s, dataset_id=ds, out=tmp_path / "exp", fmt="paws")
    meta = json.loads((out / "metadata.json").read_text())
    jsonschema.Draft202012Validator(json.loads((out / "schema" / "metadata.schema.json").read_text())).validate(meta)
    assert "batch `chosen`: 5 pairs, disagreement (chosen from earlier labels" in (out / "README.md").read_text()
    monkeypatch.setenv("PAWS_DATA_DIR", str(tmp_path / "elsewhere"))
    with db.session() as s:
        row = import_export(s, out)
        again = [x for x in store.list_batches(s, row.id) if x.name == "chosen"][0]
        assert again.scheme == "disagreement" and again.status == "ready" and again.selection == c.record
        assert [(x.seg_1, x.seg_2) for x in store.comparisons(s, again.id)] == [tuple(p) for p in c.pairs.tolist()]


def test_members_keep_their_best_model_on_the_pairs_their_resample_left_out():
    from trainer.algos import paws

    assert paws.Config().stop_on == "train"  # PAWS's own default is Eq. 3 on the training pairs
    assert active.member_config({}, 0).stop_on == "heldout"
    assert active.member_config({"stop_on": "train"}, 0).stop_on == "train"  # a request may choose
