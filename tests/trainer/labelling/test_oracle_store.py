import numpy as np
import pytest
from sqlmodel import select

from storage import db
from storage import labels as store
from storage.models import Label
from trainer.labelling.oracle import label_oracle
from trainer.labelling.teachers import TeacherConfig


def test_pair_vocabulary_round_trip():
    assert store.choice_to_label("left") == 0.0
    assert store.choice_to_label("right") == 1.0
    assert store.choice_to_label("equal") == 0.5
    assert store.choice_to_label("skip") is None
    for c in ("left", "right", "equal"):
        assert store.label_to_choice(store.choice_to_label(c)) == c
    with pytest.raises(ValueError, match="unknown choice 'up'"):
        store.choice_to_label("up")


def test_oracle_twice_neither_duplicates_nor_loses(dataset):
    first = label_oracle(dataset, 20, TeacherConfig("expert"), seed=1)
    assert first.new_labels == 20 and sum(first.counts.values()) == 20
    again = label_oracle(dataset, 20, TeacherConfig("expert"), seed=1)
    assert again.batch_id == first.batch_id and again.new_labels == 0
    other = label_oracle(dataset, 20, TeacherConfig("return"), seed=1)
    assert other.batch_id == first.batch_id and other.new_labels == 20
    with db.session() as s:
        rows = store.label_rows(s, dataset_id=dataset)
        assert len(rows) == 40
        assert {r.labeller for r in rows} == {"oracle:expert:sigma=0.3", "oracle:return"}
        prefs = store.preference_arrays(store.label_rows(s, dataset_id=dataset,
                                                         labeller="oracle:return"))
        assert prefs["seg_1"].shape == (20,) and set(np.unique(prefs["label"])) <= {0.0, 0.5, 1.0}


def test_request_id_makes_writes_idempotent(dataset):
    r = label_oracle(dataset, 5, TeacherConfig("expert"), seed=2)
    with db.session() as s:
        human, _ = store.create_annotator(s, "alice")
        comp = store.comparisons(s, r.batch_id)[0]
        lab = store.LabelIn(comparison_id=comp.id, choice="left", request_id="req-1", response_ms=900)
        assert store.write_labels(s, labeller_id=human.id, labels=[lab]) == 1
        assert store.write_labels(s, labeller_id=human.id, labels=[lab]) == 0
        mine = s.exec(select(Label).where(Label.labeller_id == human.id)).all()
        assert len(mine) == 1 and mine[0].choice == "left" and mine[0].response_ms == 900
        with pytest.raises(ValueError, match="already exists"):
            store.create_annotator(s, "alice")
