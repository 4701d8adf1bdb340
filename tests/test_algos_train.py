"""Each algorithm trains end to end on a small real dataset with oracle labels (tiny sizes)."""

from __future__ import annotations

import numpy as np
import pytest

from trainer.algos import algo_module
from trainer.config import build
from trainer.metrics import Tracker
from trainer.oracle import label_oracle
from trainer.teachers import TeacherConfig

TINY = {
    "policy": {"hidden": 32, "batch_segments": 4},
    "eval": {"every": 10, "episodes": 2, "horizon": 20},
    "runtime": {"threads": 1},
}


@pytest.fixture
def labelled(dataset: int) -> dict:
    r = label_oracle(dataset, 30, TeacherConfig("expert"), seed=0)
    return {"dataset_id": dataset, "batch_id": r.batch_id}


def tiny(algo: str, data: dict, **over) -> object:
    mod, fixed = algo_module(algo)
    from trainer.config import merge

    return mod, build(mod.Config, merge(merge(TINY, fixed), {"data": data, **over}))


def test_paws_weights_favour_preferred_and_bt_loss_falls(labelled, tmp_path):
    mod, cfg = tiny("paws", labelled, steps=20, mlp_hidden=32, adv_max_steps=150,
                    adv_min_steps=150, adv_check_every=50)
    tracker = Tracker(tmp_path / "run")
    res = mod.train(cfg, tracker)
    losses = tracker.curve("train/adv_loss")
    assert len(losses) == 3 and losses[-1] < losses[0]
    s = res.summary
    assert s["train/weight_preferred_ratio"] > 1.0
    assert s["train/n_eff_fraction"] == pytest.approx(0.1, abs=1e-3)
    assert s["train/lambda"] > 0 and s["train/epsilon"] > 0
    assert 0.0 <= s["eval/success_rate/max_smoothed"] <= 1.0
    assert len(tracker.curve("eval/success_rate")) == 2
    assert (tmp_path / "run" / "checkpoints" / "policy.pt").is_file()
