"""The preference baselines beside PAWS that the paper compares against (CPL+KL, Preference
Transformer, DPPO): each learns the labelled preferences on a small real dataset, not only runs."""

from __future__ import annotations

import pytest

from trainer.algos import algo_module
from trainer.labelling.oracle import label_oracle
from trainer.labelling.teachers import TeacherConfig
from trainer.learn.config import build, merge
from trainer.learn.metrics import Tracker

TINY = {"policy": {"hidden": 32, "batch_segments": 4, "dropout": 0.0}, "eval": {"episodes": 1, "horizon": 5},
        "runtime": {"threads": 1}}


@pytest.fixture
def labelled(dataset: int) -> dict:
    return {"dataset_id": dataset, "batch_id": label_oracle(dataset, 30, TeacherConfig("expert"), seed=0).batch_id}


def run(algo: str, data: dict, tmp_path=None, **over) -> tuple[dict, Tracker]:
    mod, fixed = algo_module(algo)
    cfg = build(mod.Config, merge(merge(TINY, fixed), {"data": data, **over}))
    tracker = Tracker(tmp_path)
    return mod.train(cfg, tracker).summary, tracker


def test_cpl_kl_learns_the_preferences_its_reference_cannot_tell_apart(labelled):
    """At the switch pi = pi_ref, every pair scores 0 - 0 (a tie, 0 accuracy); a short CPL phase
    with the labels moves the policy so that the preferred segments score higher."""
    over = {"bc_steps": 20, "pair_batch": 30, "cpl_lr_scale": 1.0, "warmup_steps": 1,
            "policy": {"lr": 1e-3}}
    at_switch, _ = run("cpl-kl", labelled, steps=20, eval={"every": 20}, **over)
    trained, tracker = run("cpl-kl", labelled, steps=220, eval={"every": 100}, **over)
    assert at_switch["train/cpl_pair_accuracy"] == 0.0
    assert trained["train/cpl_pair_accuracy"] >= 0.8
    losses = tracker.curve("train/policy_loss")
    assert losses[-1] < losses[1]  # the CPL phase's loss falls (losses[0] is the BC phase's)


def test_cpl_kl_resumed_inside_its_cpl_phase_repeats_the_run(labelled, tmp_path):
    """The frozen reference travels in the checkpoint: a run stopped and resumed after the switch
    gives the same losses as one that was not."""
    from trainer.learn.metrics import Cancelled

    over = {"steps": 30, "bc_steps": 10, "pair_batch": 4, "eval": {"every": 10}}
    _, full = run("cpl-kl", labelled, tmp_path / "a", **over)
    calls = {"n": 0}

    def stop_in_cpl_phase() -> bool:
        calls["n"] += 1
        return calls["n"] == 2

    mod, fixed = algo_module("cpl-kl")
    cfg = build(mod.Config, merge(merge(TINY, fixed), {"data": labelled, **over}))
    with pytest.raises(Cancelled):
        mod.train(cfg, Tracker(tmp_path / "b", should_stop=stop_in_cpl_phase))
    resumed = Tracker(tmp_path / "b")
    mod.train(cfg, resumed)
    assert resumed.curve("train/policy_loss") == pytest.approx(full.curve("train/policy_loss"), rel=1e-5)
