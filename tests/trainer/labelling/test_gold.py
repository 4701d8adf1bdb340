"""Gold pairs and labeller quality, end to end on the real store: a batch with gold_fraction 0.2,
one simulated annotator answering at random and one answering as the oracle; the quality numbers
separate them, and the export carries each labeller's gold accuracy."""

from __future__ import annotations

import json

import numpy as np
import pytest

from storage import db
from storage import labels as store
from storage.quality import labeller_quality, wilson_interval


def test_wilson_interval_worked_by_hand():
    # 8 of 10: centre (0.8 + 1.9208/10) / 1.38415 = 0.71673; half 1.95996/1.38415 * sqrt(0.016 + 0.00096) = 0.18440
    low, high = wilson_interval(8, 10)
    assert low == pytest.approx(0.4902, abs=1e-4) and high == pytest.approx(0.9433, abs=1e-4)
    assert wilson_interval(0, 0) == (None, None)
    low, high = wilson_interval(10, 10)
    assert high == pytest.approx(1.0) and low == pytest.approx(0.7225, abs=1e-4)


def _simulate(batch_id: int, name: str, answer) -> None:
    with db.session() as s:
        who, _token = store.create_annotator(s, name)
        comps = store.comparisons(s, batch_id)
        store.write_labels(s, labeller_id=who.id, labels=[
            store.LabelIn(comparison_id=c.id, choice=answer(c), response_ms=1000.0 + 10 * i)
            for i, c in enumerate(comps)])


@pytest.mark.slow
def test_gold_pairs_separate_a_random_annotator_from_an_oracle_one(dataset, tmp_path):
    from storage.batchspec import BatchSpec
    from storage.export import export
    from trainer.labelling.batches import make_batch_here

    batch, _job = make_batch_here(BatchSpec(dataset_id=dataset, n_pairs=50, scheme="uniform", seed=0, size=64,
                                            gold_fraction=0.2))
    with db.session() as s:
        comps = store.comparisons(s, batch.id)
        assert store.get_batch(s, batch.id).gold_fraction == pytest.approx(0.2)
    gold = [c for c in comps if c.gold is not None]
    assert len(comps) == 50 and len(gold) == 10 and {c.gold for c in gold} <= {"left", "right"}
    assert max(c.position for c in gold) - min(c.position for c in gold) > 10  # mixed in, not in a block
    assert len({store.pair_key(c.seg_1, c.seg_2) for c in comps}) == 50
    rng = np.random.default_rng(0)
    _simulate(batch.id, "random", lambda c: str(rng.choice(["left", "right"])))
    _simulate(batch.id, "oracle-like", lambda c: c.gold or ("left" if c.seg_1 < c.seg_2 else "right"))
    with db.session() as s:
        rows = store.label_rows(s, dataset_id=dataset, batch_id=batch.id)
    q = {e["name"]: e for e in labeller_quality(rows)}
    good, bad = q["oracle-like"], q["random"]
    assert good["gold_accuracy"] == 1.0 and good["gold_answered"] == 10
    assert good["gold_ci"][0] > 0.69 and good["gold_ci"][1] == pytest.approx(1.0)
    assert 0.2 <= bad["gold_accuracy"] <= 0.8 and bad["gold_ci"][0] < 0.5 < bad["gold_ci"][1]
    assert good["kappa_pairs"] == bad["kappa_pairs"] == 50 and abs(good["kappa"]) < 0.4
    assert good["response_ms"]["p50"] == pytest.approx(1245.0) and good["skip_share"] == 0.0
    assert good["equal_share"] == 0.0
    with db.session() as s:
        out = export(s, dataset_id=dataset, out=tmp_path / "exp", fmt="paws", batch_id=batch.id)
    meta = json.loads((out / "metadata.json").read_text())
    by_name = {e["name"]: e["gold_accuracy"] for e in meta["labellers"]}
    assert by_name == {"oracle-like": 1.0, "random": bad["gold_accuracy"]}
    assert "| oracle-like | human | 50 | 0 | 100% |" in (out / "README.md").read_text()
    _train_on_the_good_one_only(dataset, batch.id, bad["gold_accuracy"])


def _train_on_the_good_one_only(dataset: int, batch_id: int, bad_accuracy: float) -> None:
    """--min-gold-accuracy 0.8 keeps the oracle-like annotator's labels only, and the run says so."""
    import os
    import subprocess
    import sys

    from storage import runs as runstore
    from storage.runspec import RunSpec
    from trainer.learn.data import DataConfig, load
    from trainer.service.train_job import create_local_run

    assert load(DataConfig(dataset_id=dataset, batch_id=batch_id), seed=0).n_labels == 100
    assert load(DataConfig(dataset_id=dataset, batch_id=batch_id, min_gold_accuracy=0.8), seed=0).n_labels == 50
    run_id = create_local_run(RunSpec.make(dataset_id=dataset, algo="bc", seed=0, batch_id=batch_id,
                                           min_gold_accuracy=0.8).to_json())
    with db.session() as s:
        folder = runstore.run_folder(runstore.get_run(s, run_id))
    assert json.loads((folder / "labellers.json").read_text()) == {
        "min_gold_accuracy": 0.8, "kept": {"oracle-like": 1.0}, "dropped": {"random": bad_accuracy},
        "labels_kept": 50, "labels_dropped": 50}
    p = subprocess.run([sys.executable, "-m", "cli", "train", "--dataset", str(dataset), "--batch",
                        str(batch_id), "--labeller", "random", "--min-gold-accuracy", "0.8"],
                       capture_output=True, text=True, env=dict(os.environ), timeout=300)
    assert p.returncode == 2 and p.stderr.startswith("error: no labeller reaches gold accuracy 0.8"), p.stderr


def test_gold_fraction_is_validated(dataset):
    from storage.batchspec import BatchSpec

    for frac, why in ((0.6, "less than or equal to 0.5"), (-0.1, "greater than or equal to 0"),
                      (0.01, "is not one gold pair")):
        with pytest.raises(ValueError, match=why):
            BatchSpec(dataset_id=dataset, n_pairs=20, scheme="uniform", size=64, gold_fraction=frac)
    with pytest.raises(ValueError, match="gold_fraction goes with scheme"):
        BatchSpec(dataset_id=dataset, n_pairs=20, size=64, gold_fraction=0.2, select="uniform")
    with db.session() as s:
        assert store.list_batches(s, dataset) == []
