"""The advantage model's early stopping (Eq. 3) under both rules, on a small real labelled dataset:
`stop_on="train"` (the default) trains on every labelled pair, stops once their accuracy reaches alpha
and keeps the model at the stop; `stop_on="heldout"` keeps the model that did best on the held-out
pairs."""

from __future__ import annotations

import pytest
import torch

from trainer.algos import algo_module, paws
from trainer.labelling.oracle import label_oracle
from trainer.labelling.teachers import TeacherConfig
from trainer.learn import data as offline
from trainer.learn.config import build
from trainer.learn.metrics import Tracker


@pytest.fixture
def labelled(dataset: int) -> dict:
    r = label_oracle(dataset, 30, TeacherConfig("expert"), seed=0)
    return {"dataset_id": dataset, "batch_id": r.batch_id}


def fit(data_ref: dict, tmp_path, **over) -> tuple[dict, Tracker]:
    mod, fixed = algo_module("paws")
    cfg = build(mod.Config, {**fixed, "data": data_ref, "mlp_hidden": 32, "adv_check_every": 10,
                             "adv_min_steps": 10, "runtime": {"threads": 1}, **over})
    loaded = offline.load(cfg.data, cfg.seed)
    data = paws.pairs_for_rule(cfg, loaded)
    # Eq. 3 on D_pref trains on all 30 pairs; the held-out rule holds a tenth of them out
    held = 3 if cfg.stop_on == "heldout" else 0
    assert (len(data.train["label"]), len(data.val["label"])) == (30 - held, held)
    tracker = Tracker(tmp_path / "run")
    _, stats = paws.train_advantage(cfg, data, tracker, torch.device("cpu"))
    return stats, tracker


def test_eq3_on_the_training_pairs_is_the_default_and_keeps_the_model_at_the_stop(labelled, tmp_path):
    assert paws.Config().stop_on == "train" and paws.Config().adv_max_steps == 5000
    stats, tracker = fit(labelled, tmp_path, stop_accuracy=0.9)
    acc = tracker.history["train/adv_accuracy"]
    steps = [s for s, _ in acc]
    assert stats["train/adv_best_step"] == stats["train/adv_steps"] == steps[-1] < 5000
    assert acc[-1][1] >= 0.9 and all(a < 0.9 for s, a in acc[:-1] if s >= 10)  # the first check past alpha
    assert stats["train/adv_accuracy_best"] == pytest.approx(acc[-1][1])


def test_the_held_out_rule_keeps_the_best_model_on_the_held_out_pairs(labelled, tmp_path):
    stats, tracker = fit(labelled, tmp_path, stop_on="heldout", adv_max_steps=60, stop_accuracy=1.01)
    val = tracker.history["train/adv_val_accuracy"]
    assert stats["train/adv_steps"] == 60 and [s for s, _ in val] == [10, 20, 30, 40, 50, 60]
    best = max(a for _, a in val)
    assert stats["train/adv_val_accuracy_best"] == pytest.approx(best)
    assert dict(val)[stats["train/adv_best_step"]] == pytest.approx(best)


@pytest.mark.parametrize("stop_on, trained", [("train", 30), ("heldout", 27)])
def test_paws_trains_on_every_preference_under_eq3_on_d_pref(labelled, tmp_path, stop_on, trained):
    """The run itself: under `stop_on=train` no pair is held out, `labels/train_pairs` is
    `labels/pairs`, and the pairs the advantage model is scored on are all 30."""
    mod, fixed = algo_module("paws")
    cfg = build(mod.Config, {**fixed, "data": labelled, "mlp_hidden": 16, "adv_max_steps": 20,
                             "adv_min_steps": 20, "adv_check_every": 10, "steps": 2,
                             "policy": {"hidden": 16, "batch_segments": 2},
                             "eval": {"every": 2, "episodes": 1, "horizon": 2}, "runtime": {"threads": 1}})
    cfg.stop_on = stop_on
    tracker = Tracker(tmp_path / "run")
    mod.train(cfg, tracker)
    assert tracker.curve("labels/pairs") == [30]
    assert tracker.curve("labels/train_pairs") == [trained]
    assert tracker.curve("labels/val_pairs") == [30 - trained]
    # held-out accuracy is logged only where there is a held-out split
    assert bool(tracker.curve("train/adv_val_accuracy")) == (stop_on == "heldout")
