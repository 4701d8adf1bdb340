"""GET /api/batches/{id}/stats gives each labeller's quality: gold accuracy with its interval,
kappa with the others, response times, skip and equal shares; the label API never reveals which
pairs are gold."""

from __future__ import annotations

import pytest
from sqlalchemy import text

from storage import db
from storage import labels as store


@pytest.mark.backends
def test_stats_carry_labeller_quality_and_gold_stays_hidden(client, admin_h, annotator, rendered):
    batch_id = rendered["batch_id"]
    with db.session() as s:
        comps = store.comparisons(s, batch_id)
        for c in comps[:3]:
            s.execute(text("UPDATE comparison SET gold = 'left' WHERE id = :c"), {"c": c.id})
        s.commit()
    alice = annotator("alice")
    r = client.get(f"/api/label/next?batch={batch_id}&n=5", headers=alice)
    assert r.status_code == 200 and r.json()["comparisons"]
    assert all("gold" not in c for c in r.json()["comparisons"])
    with db.session() as s:
        for name, choices in (("bob", ["left", "left", "right", "equal", "skip", "left"]),
                              ("carol", ["left", "right", "right", "equal", "left", "left"])):
            who, _ = store.create_annotator(s, name)
            store.write_labels(s, labeller_id=who.id, labels=[
                store.LabelIn(comparison_id=c.id, choice=ch, response_ms=500.0 * (i + 1))
                for i, (c, ch) in enumerate(zip(comps, choices))])
    r = client.get(f"/api/batches/{batch_id}/stats", headers=admin_h)
    assert r.status_code == 200, r.text
    q = {e["name"]: e for e in r.json()["quality"]}
    assert set(q) == {"bob", "carol"}
    assert (q["bob"]["gold_answered"], q["bob"]["gold_correct"], q["bob"]["gold_accuracy"]) == (3, 2, 2 / 3)
    assert q["carol"]["gold_accuracy"] == 1 / 3
    low, high = q["bob"]["gold_ci"]
    assert 0.0 < low < 2 / 3 < high < 1.0
    # shared answered pairs: all but bob's skip; they agree on 4 of 5
    assert q["bob"]["kappa_pairs"] == 5 and 0 < q["bob"]["kappa"] < 1
    assert q["bob"]["skip_share"] == 1 / 6 and q["bob"]["equal_share"] == 1 / 6
    assert q["carol"]["response_ms"] == {"p10": 750.0, "p50": 1750.0, "p90": 2750.0, "n": 6}


def test_the_quality_and_label_count_apis_count_labels_and_skips_alike(client, admin_h, rendered):
    """The dashboard's two tables: a labeller's labels (skips not counted) and skips are the same
    numbers in /api/label-counts and in the batch's quality stats."""
    batch_id = rendered["batch_id"]
    with db.session() as s:
        comps = store.comparisons(s, batch_id)
        for name, choices in (("dora", ["left", "skip", "skip", "equal", "right"]), ("erin", ["skip", "right"])):
            who, _ = store.create_annotator(s, name)
            store.write_labels(s, labeller_id=who.id, labels=[
                store.LabelIn(comparison_id=c.id, choice=ch, response_ms=900.0) for c, ch in zip(comps, choices)])
    counts = {c["labeller"]: c for c in client.get("/api/label-counts", headers=admin_h).json()
              if c["batch_id"] == batch_id}
    quality = {q["name"]: q for q in client.get(f"/api/batches/{batch_id}/stats", headers=admin_h).json()["quality"]}
    assert set(counts) == set(quality) >= {"dora", "erin"}
    for who, q in quality.items():
        assert (q["labels"], q["skips"]) == (counts[who]["labels"], counts[who]["skips"]), who
        assert q["answers"] == q["labels"] + q["skips"] and q["skip_share"] == q["skips"] / q["answers"]
    assert (quality["dora"]["labels"], quality["dora"]["skips"]) == (3, 2)
    assert (quality["erin"]["labels"], quality["erin"]["skips"]) == (1, 1)
