"""The same commands and seeds from an empty data folder give identical data, labels and metrics
(one thread): the pipeline runs twice in two fresh folders and every stored value is compared."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from storage import db
from storage import runs as runstore
from storage.datasets import content_digest, get_dataset, load_rollouts, load_segments
from storage.labels import label_rows
from storage.runspec import RunSpec
from trainer.behaviour.datasets import create_dataset
from trainer.labelling.oracle import label_oracle
from trainer.labelling.teachers import TeacherConfig
from trainer.service.train_job import train_in_process

TINY = {"steps": 20, "mlp_hidden": 32, "adv_max_steps": 50, "adv_min_steps": 50, "adv_check_every": 25,
        "policy": {"hidden": 32, "batch_segments": 4},
        "eval": {"every": 10, "episodes": 2, "horizon": 30}, "runtime": {"threads": 1}}


def pipeline(folder: Path, monkeypatch: pytest.MonkeyPatch) -> dict:
    monkeypatch.setenv("PAWS_DATA_DIR", str(folder))
    ds = create_dataset("drawer-open-v3", episodes_per_level=2, segments=40, seed=3, horizon=100, workers=2)
    batch = label_oracle(ds.id, 12, TeacherConfig("expert"), seed=5).batch_id
    spec = RunSpec.make(dataset_id=ds.id, algo="paws", seed=5, batch_id=batch, options=TINY)
    run_id, status = train_in_process(spec.to_json(), echo=False)
    assert status == "succeeded"
    with db.session() as s:
        row = get_dataset(s, ds.id)
        labels = [(r.seg_1, r.seg_2, r.choice) for r in label_rows(s, dataset_id=ds.id)]
        # every value but the wall-clock throughput (perf/...)
        metrics = [(m.step, m.key, m.value) for m in runstore.metrics(s, run_id) if not m.key.startswith("perf/")]
    return {"rollouts": load_rollouts(row), "segments": load_segments(row), "labels": labels, "metrics": metrics,
            "digest": content_digest(row)}


@pytest.mark.slow
def test_two_fresh_folders_give_identical_results(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    a = pipeline(tmp_path / "a", monkeypatch)
    b = pipeline(tmp_path / "b", monkeypatch)
    for part in ("rollouts", "segments"):
        assert a[part].keys() == b[part].keys()
        for k in a[part]:
            np.testing.assert_array_equal(a[part][k], b[part][k], err_msg=f"{part}/{k}")
    assert a["digest"] == b["digest"]  # equal data, equal digest, though the files were written apart
    assert a["labels"] == b["labels"] and len(a["labels"]) == 12
    assert len(a["metrics"]) > 20
    keys = {k for _, k, _ in a["metrics"]}
    assert {"train/adv_loss", "train/lambda", "eval/success_rate", "train/policy_loss"} <= keys
    assert a["metrics"] == b["metrics"]
