"""This project's CPL baseline trained from a `cpl` export file alone: no store, no dataset."""

from __future__ import annotations

import numpy as np
import pytest

from storage import db
from storage.export import export
from trainer.algos import algo_module
from trainer.labelling.oracle import label_oracle
from trainer.labelling.teachers import TeacherConfig
from trainer.learn import data as offline
from trainer.learn.config import build, merge
from trainer.learn.metrics import Tracker

TINY = {"policy": {"hidden": 16, "batch_segments": 2}, "eval": {"every": 10, "episodes": 1, "horizon": 5},
        "runtime": {"threads": 1}}


@pytest.mark.slow
def test_cpl_trains_from_a_200_pair_export_alone(dataset, tmp_path, monkeypatch):
    r = label_oracle(dataset, 200, TeacherConfig("return", equal_threshold=20.0), seed=3, scheme="uniform")
    with db.session() as s:
        out = export(s, dataset_id=dataset, out=tmp_path / "prefs.npz", fmt="cpl", batch_id=r.batch_id)
    monkeypatch.setenv("PAWS_DATA_DIR", str(tmp_path / "no-store"))  # nothing to read from a store
    data = {"cpl_file": str(out), "task": "door-open-v3"}
    loaded = offline.load(build(offline.DataConfig, dict(data, val_fraction=0.0)), seed=0)
    z = np.load(out)
    np.testing.assert_array_equal(loaded.obs, np.concatenate([z["obs_1"], z["obs_2"]]))
    order = np.argsort(loaded.train["seg_1"])  # the pairs come shuffled by the split
    np.testing.assert_array_equal(loaded.train["seg_2"][order], np.arange(200, 400))
    np.testing.assert_array_equal(loaded.train["label"][order], z["label"])

    mod, fixed = algo_module("cpl")
    cfg = build(mod.Config, merge(merge(TINY, fixed), {"data": data, "steps": 20, "bc_steps": 10, "pair_batch": 8}))
    result = mod.train(cfg, Tracker())
    assert result.summary["labels/pairs"] == 200 and result.summary["steps"] == 20
    assert np.isfinite(result.summary["eval/return/last"])
    losses = [v for _, v in result.history["train/policy_loss"]]
    assert len(losses) == 2 and all(np.isfinite(losses))
    assert not (tmp_path / "no-store").exists()


def test_training_from_a_cpl_file_needs_the_task(tmp_path):
    with pytest.raises(ValueError, match="needs data.task"):
        offline.load(offline.DataConfig(cpl_file=str(tmp_path / "x.npz")), seed=0)
