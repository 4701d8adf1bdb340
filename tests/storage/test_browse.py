"""The dataset browser's queries on a real (small) dataset: levels from its metadata with their
segment counts, each segment's level, episode and start from its files, label tallies counted by
hand, rendered clips, and the level and labelled filters."""

from __future__ import annotations

import numpy as np
import pytest

from storage import browse, db
from storage import labels as store
from storage.datasets import dataset_folder, get_dataset, load_metadata, load_segments
from storage.models import Clip, row_id

pytestmark = pytest.mark.backends  # each test runs on SQLite and on PostgreSQL


def _labelled(s, dataset_id: int) -> list[int]:
    batch = store.create_batch(s, dataset_id=dataset_id, pairs=[(0, 1), (0, 2), (3, 4), (5, 6)], scheme="sparse",
                               seed=0, name="hand")
    pairs = store.comparisons(s, row_id(batch))
    a, _ = store.create_annotator(s, "a")
    b, _ = store.create_annotator(s, "b")
    s.commit()
    store.write_labels(s, labeller_id=row_id(a), labels=[
        store.LabelIn(row_id(pairs[0]), "left"), store.LabelIn(row_id(pairs[1]), "right"),
        store.LabelIn(row_id(pairs[2]), "equal"), store.LabelIn(row_id(pairs[3]), "skip")])
    store.write_labels(s, labeller_id=row_id(b), labels=[store.LabelIn(row_id(pairs[0]), "right")])
    s.commit()
    return [row_id(p) for p in pairs]


def test_levels_segments_and_label_tallies(dataset):
    with db.session() as s:
        _labelled(s, dataset)
        row = get_dataset(s, dataset)
        got = browse.browse(s, dataset, limit=500)
        segs = load_segments(row)
        with np.load(dataset_folder(row) / "rollouts.npz") as z:
            level = z["level"][segs["episode"]]
    assert got["segments_total"] == got["matching"] == len(got["segments"]) == 60
    meta = load_metadata(row)["levels"]
    assert [(lv["level"], lv["success_rate"], lv["mean_return"]) for lv in got["levels"]] == \
        [(m["level"], m["success_rate"], m["mean_return"]) for m in meta]
    assert sum(lv["segments"] for lv in got["levels"]) == 60
    assert [lv["segments"] for lv in got["levels"]] == [int((level == lv["level"]).sum()) for lv in got["levels"]]
    for seg in got["segments"]:
        i = seg["segment"]
        assert (seg["episode"], seg["start"], seg["level"]) == (int(segs["episode"][i]), int(segs["start"][i]),
                                                                int(level[i]))
    by = {seg["segment"]: seg["labels"] for seg in got["segments"]}
    # 0 beat 1 (a), lost to 1 (b), lost to 2 (a: right); 3 and 4 equal; 5 and 6 skipped
    assert by[0] == {"won": 1, "lost": 2, "equal": 0, "skip": 0}
    assert by[1] == {"won": 1, "lost": 1, "equal": 0, "skip": 0}
    assert by[2] == {"won": 1, "lost": 0, "equal": 0, "skip": 0}
    assert by[3] == by[4] == {"won": 0, "lost": 0, "equal": 1, "skip": 0}
    assert by[5] == by[6] == {"won": 0, "lost": 0, "equal": 0, "skip": 1}
    assert by[7] == {"won": 0, "lost": 0, "equal": 0, "skip": 0}
    assert all(seg["clip_id"] is None for seg in got["segments"])


def test_filters_paging_and_clips(dataset):
    with db.session() as s:
        _labelled(s, dataset)
        s.add(Clip(dataset_id=dataset, segment=3, camera="corner", size=64, fps=20.0, fmt="mp4", status="rendered",
                   path="x.mp4"))
        s.add(Clip(dataset_id=dataset, segment=4, camera="corner", size=64, fps=20.0, fmt="mp4", status="pending"))
        s.commit()
        labelled = browse.browse(s, dataset, labelled=True)
        assert [seg["segment"] for seg in labelled["segments"]] == [0, 1, 2, 3, 4]  # skips alone do not count
        unlabelled = browse.browse(s, dataset, labelled=False, limit=3, offset=2)
        assert unlabelled["matching"] == 55 and [seg["segment"] for seg in unlabelled["segments"]] == [7, 8, 9]
        everything = browse.browse(s, dataset, limit=500)["segments"]
        lv = everything[0]["level"]
        of_level = browse.browse(s, dataset, level=lv, limit=500)
        assert [seg["segment"] for seg in of_level["segments"]] == [x["segment"] for x in everything if x["level"] == lv]
        assert browse.browse(s, dataset, level=99)["matching"] == 0
        assert [x["clip_id"] is not None for x in everything[:5]] == [False, False, False, True, False]
        with pytest.raises(ValueError, match="limit"):
            browse.browse(s, dataset, limit=0)
