"""The baselines as the paper ran them: BC with CPL's BC-phase learning rate, CPL's fresh optimiser
and warm-up at the BC -> CPL switch, P-IQL's reward model stopped at its held-out plateau."""

from __future__ import annotations

import pytest
import torch

from trainer.algos import algo_module
from trainer.labelling.oracle import label_oracle
from trainer.labelling.teachers import TeacherConfig
from trainer.learn.config import build, merge
from trainer.learn.metrics import Tracker

TINY = {"policy": {"hidden": 16, "batch_segments": 2}, "eval": {"every": 10, "episodes": 1, "horizon": 5},
        "runtime": {"threads": 1}}


@pytest.fixture
def labelled(dataset: int) -> dict:
    return {"dataset_id": dataset, "batch_id": label_oracle(dataset, 30, TeacherConfig("expert"), seed=0).batch_id}


def config(algo: str, data: dict, **over):
    mod, fixed = algo_module(algo)
    return mod, build(mod.Config, merge(merge(TINY, fixed), {"data": data, **over}))


def test_bc_uses_cpl_s_bc_phase_learning_rate():
    mod, _ = algo_module("bc")
    assert mod.Config().policy.lr == 1e-4
    mod, _ = algo_module("cpl")
    assert mod.Config().policy.lr == 1e-4


def test_bc_reads_no_labels_so_its_run_on_few_pairs_is_its_run_on_many(dataset):
    """The reproduction reports BC at 50 preferences from its run at 500: that rests on this."""
    few = label_oracle(dataset, 10, TeacherConfig("expert"), seed=1).batch_id
    many = label_oracle(dataset, 30, TeacherConfig("expert"), seed=0).batch_id
    curves = []
    for batch in (few, many):
        mod, cfg = config("bc", {"dataset_id": dataset, "batch_id": batch}, steps=20)
        tracker = Tracker()
        mod.train(cfg, tracker)
        curves.append({k: [v for _, v in pts] for k, pts in tracker.history.items()
                       if not k.startswith(("perf/", "labels/"))})
    assert curves[0]["train/policy_loss"] and curves[0]["eval/return"]
    assert curves[0] == curves[1]


def test_cpl_switch_resets_the_optimiser_and_warms_up(labelled, monkeypatch):
    """Record, at every update, the learning rate and whether Adam already has moments."""
    from trainer.learn import policy as policy_mod

    seen: list[tuple[float, bool]] = []
    original = torch.optim.Adam.step

    def spy(self, *a, **kw):
        seen.append((self.param_groups[0]["lr"], bool(self.state)))
        return original(self, *a, **kw)

    monkeypatch.setattr(policy_mod.torch.optim.Adam, "step", spy)
    mod, cfg = config("cpl", labelled, steps=20, bc_steps=10, warmup_steps=4, pair_batch=4)
    mod.train(cfg, Tracker())
    lrs = [lr for lr, _ in seen]
    # BC phase: constant 1e-4; the first BC update starts from an empty Adam, later ones do not
    assert lrs[:10] == pytest.approx([1e-4] * 10)
    assert [had for _, had in seen[:2]] == [False, True]
    # the switch: a fresh Adam (no moments) and a linear warm-up 1/4, 2/4, 3/4, then 1e-4
    assert seen[10][1] is False and seen[11][1] is True
    assert lrs[10:16] == pytest.approx([2.5e-5, 5e-5, 7.5e-5, 1e-4, 1e-4, 1e-4])


def test_cpl_resumed_inside_its_cpl_phase_repeats_the_run(labelled, tmp_path):
    from trainer.learn.metrics import Cancelled

    mod, cfg = config("cpl", labelled, steps=30, bc_steps=10, warmup_steps=15, pair_batch=4)
    full = mod.train(cfg, Tracker(tmp_path / "a"))
    calls = {"n": 0}

    def stop_in_cpl_phase() -> bool:
        calls["n"] += 1
        return calls["n"] == 2  # checked after step 10 (not yet) and after step 20 (stop)

    with pytest.raises(Cancelled):
        mod.train(cfg, Tracker(tmp_path / "b", should_stop=stop_in_cpl_phase))
    resumed = Tracker(tmp_path / "b")
    mod.train(cfg, resumed)
    assert resumed.curve("train/policy_loss") == pytest.approx(
        [v for _, v in full.history["train/policy_loss"]], rel=1e-5)


def test_piql_reward_model_stops_at_its_held_out_plateau(labelled):
    mod, cfg = config("piql", labelled, steps=10, hidden=32, reward_steps=5000, reward_check_every=5,
                      reward_patience=3, critic_steps=10)
    tracker = Tracker()
    res = mod.train(cfg, tracker)
    s = res.summary
    val = tracker.curve("train/reward_val_loss")
    # stopped long before the cap, exactly `patience` checks after the best held-out loss
    assert s["train/reward_steps"] < 5000
    assert s["train/reward_steps"] == s["train/reward_best_step"] + 3 * 5
    assert s["train/reward_val_loss_best"] == pytest.approx(min(val))
    assert min(val[-3:]) >= s["train/reward_val_loss_best"]
