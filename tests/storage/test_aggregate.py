"""Several labels per pair: the majority rule (skips not counted, a tie is equal, skips only is no
label), and the export's labels_aggregated.csv with the metadata saying how."""

from __future__ import annotations

import csv
import json
from datetime import UTC, datetime

import pytest

from storage import db
from storage import labels as store
from storage.quality import AGGREGATION_RULE, aggregate

pytestmark = pytest.mark.backends  # each test runs on SQLite and on PostgreSQL


def _row(comparison_id: int, who: str, choice: str) -> store.LabelRow:
    return store.LabelRow(comparison_id, 1, "b", comparison_id, 2 * comparison_id, 2 * comparison_id + 1, who,
                          "human", choice, None, datetime.now(UTC), None)


def test_majority_rule():
    cases = {1: ["left", "left", "right"], 2: ["left", "right"], 3: ["left", "right", "equal"],
             4: ["skip", "skip"], 5: ["right", "skip"], 6: ["equal", "equal", "left"], 7: ["left", "right", "right", "skip"]}
    rows = [_row(c, f"a{i}", ch) for c, chs in cases.items() for i, ch in enumerate(chs)]
    got = {e["comparison_id"]: (e["choice"], e["label"]) for e in aggregate(rows)}
    assert got == {1: ("left", 0.0), 2: ("equal", 0.5), 3: ("equal", 0.5), 4: ("skip", None),
                   5: ("right", 1.0), 6: ("equal", 0.5), 7: ("right", 1.0)}
    assert [e["comparison_id"] for e in aggregate(rows)] == list(cases)


def test_export_aggregates_pairs_with_several_labels(dataset, tmp_path, monkeypatch, move_to):
    import jsonschema

    from storage.export import export, import_export

    with db.session() as s:
        batch = store.draw_batch(s, dataset_id=dataset, n_pairs=3, scheme="uniform", seed=1, name="three",
                                 labels_per_pair=3)
        comps = store.comparisons(s, batch.id)
        answers = {"ann": ["left", "right", "skip"], "ben": ["left", "left", "skip"], "cat": ["right", "equal", "skip"]}
        for name, chs in answers.items():
            who, _ = store.create_annotator(s, name)
            store.write_labels(s, labeller_id=who.id, labels=[store.LabelIn(comparison_id=c.id, choice=ch)
                                                              for c, ch in zip(comps, chs)])
        out = export(s, dataset_id=dataset, out=tmp_path / "exp", fmt="paws", batch_id=batch.id)
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["aggregation"] == {"rule": AGGREGATION_RULE, "pairs_with_several_labels": 3,
                                   "file": "labels_aggregated.csv"}
    jsonschema.validate(meta, json.loads((out / "schema" / "metadata.schema.json").read_text()))
    with open(out / "labels_aggregated.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [(r["pair"], r["votes_left"], r["votes_right"], r["votes_equal"], r["votes_skip"], r["choice"], r["label"])
            for r in rows] == [("0", "2", "1", "0", "0", "left", "0.0"), ("1", "1", "1", "1", "0", "equal", "0.5"),
                               ("2", "0", "0", "0", "3", "skip", "")]
    assert "3 pairs have several labels; `labels_aggregated.csv`" in (out / "README.md").read_text()
    # a store that imports the export writes the same aggregation again
    move_to(tmp_path / "other-data")
    with db.session() as s:
        ds = import_export(s, out)
        again = export(s, dataset_id=ds.id, out=tmp_path / "again", fmt="paws")
    assert (again / "labels_aggregated.csv").read_text() == (out / "labels_aggregated.csv").read_text()
