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
    assert trained["train/cpl_pair_accuracy"] >= 0.75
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


def pair_metrics(score, data, pairs) -> tuple[float, float]:
    """Eq. 2's loss and Eq. 3's accuracy of `score(obs, action) -> (B,)` over all of `pairs`."""
    import numpy as np
    import torch

    from trainer.learn import data as offline
    from trainer.learn import maths

    b = offline.pair_batch(data, pairs, np.arange(len(pairs["label"])), torch.device("cpu"))
    with torch.no_grad():
        s1, s2 = score(b["obs_1"], b["action_1"]), score(b["obs_2"], b["action_2"])
    return maths.bt_loss(s1, s2, b["label"]).item(), maths.preference_accuracy(s1, s2, b["label"]).item()


PT_TINY = {"width": 16, "attn_dim": 8, "heads": 2, "dropout": 0.0, "reward_lr": 1e-3, "reward_batch": 16,
           "hidden": 32, "critic_batch": 64}


def test_pt_preference_transformer_learns_the_labels(labelled):
    import torch

    from trainer.algos import pt
    from trainer.learn import data as offline

    cfg = build(pt.Config, merge(merge(TINY, PT_TINY), {"data": labelled, "reward_steps": 200,
                                                         "reward_patience": 1000, "reward_check_every": 100}))
    data = offline.load(cfg.data, cfg.seed)
    torch.manual_seed(cfg.seed)
    untrained = pt.PreferenceTransformer(data.obs_dim, data.action_dim, cfg).eval()
    loss_before, acc_before = pair_metrics(untrained.score, data, data.train)
    torch.manual_seed(cfg.seed)
    model, stats = pt.train_preference_model(cfg, data, Tracker(), torch.device("cpu"))
    loss_after, acc_after = pair_metrics(model.score, data, data.train)
    assert stats["train/reward_steps"] == 200
    assert loss_after < 0.5 * loss_before and acc_after >= max(0.9, acc_before)


@pytest.mark.slow
def test_pt_relabels_d_so_preferred_segments_earn_more_and_trains_a_policy(labelled, tmp_path):
    import numpy as np
    import torch

    from trainer.algos import pt
    from trainer.learn import data as offline

    summary, tracker = run("pt", labelled, tmp_path / "run", steps=10, eval={"every": 10}, critic_steps=20,
                           reward_steps=200, reward_patience=1000, reward_check_every=100, **PT_TINY)
    assert summary["steps"] == 10 and np.isfinite(tracker.curve("train/policy_loss")).all()
    assert summary["labels/train_pairs"] + summary["labels/val_pairs"] == 30
    assert 0 < summary["train/awr_weight_mean"] and len(tracker.curve("eval/success_rate")) == 1
    # the relabelled returns order the labelled pairs as the labels do
    cfg = build(pt.Config, merge(merge(TINY, PT_TINY), {"data": labelled}))
    data = offline.load(cfg.data, cfg.seed)
    saved = torch.load(tmp_path / "run" / "checkpoints" / "preference_transformer.pt")
    model = pt.PreferenceTransformer(data.obs_dim, data.action_dim, cfg)
    model.load_state_dict(saved["state_dict"])
    returns = pt.step_rewards(model.eval(), data, torch.device("cpu")).sum(-1)  # (K,)
    assert np.ptp(returns) == pytest.approx(data.obs.shape[1])  # scaled to span T
    two = data.train["label"] > 0.5
    win = np.where(two, data.train["seg_2"], data.train["seg_1"])
    lose = np.where(two, data.train["seg_1"], data.train["seg_2"])
    assert (returns[win] > returns[lose]).mean() >= 0.75


DPPO_TINY = {"width": 16, "heads": 2, "dropout": 0.0, "reward_lr": 1e-3, "reward_batch": 16, "reward_steps": 200,
             "reward_patience": 1000, "reward_check_every": 100}


def test_dppo_policy_moves_to_the_preferred_segments(labelled):
    """The policy trained on the predictor's scores alone (no reward, no critic) ends closer to the
    preferred segment of most labelled pairs than it started, and its loss falls."""
    over = {**DPPO_TINY, "policy": {"hidden": 32, "batch_segments": 16, "dropout": 0.0, "lr": 1e-3}}
    start, _ = run("dppo", labelled, steps=1, eval={"every": 1}, **over)
    trained, tracker = run("dppo", labelled, steps=300, eval={"every": 100}, **over)
    assert trained["train/reward_steps"] == 200
    assert trained["train/dppo_closer_to_preferred"] >= 0.75
    assert trained["train/dppo_closer_to_preferred"] > start["train/dppo_closer_to_preferred"] + 0.15
    losses = tracker.curve("train/policy_loss")
    assert losses[-1] < losses[0]


@pytest.mark.parametrize("algo, over, first_phase_checks", [
    ("pt", {**PT_TINY, "reward_steps": 20, "reward_check_every": 10, "critic_steps": 10}, 3),
    ("dppo", {**DPPO_TINY, "reward_steps": 20, "reward_check_every": 10}, 2),
])
def test_pt_and_dppo_resumed_after_their_first_phase_repeat_the_run(labelled, tmp_path, algo, over,
                                                                    first_phase_checks):
    """The relabelled weights (PT) or the segments' scores (DPPO) travel in the checkpoint: a run
    stopped after its first policy interval and resumed repeats the policy losses of one that was not."""
    from trainer.learn.metrics import Cancelled

    over = {**over, "steps": 20, "eval": {"every": 10}}
    _, full = run(algo, labelled, tmp_path / "a", **over)
    mod, fixed = algo_module(algo)
    cfg = build(mod.Config, merge(merge(TINY, fixed), {"data": labelled, **over}))
    calls = {"n": 0}

    def stop_once() -> bool:
        calls["n"] += 1
        # the preference model's checks (and PT's critic's), then the first policy interval
        return calls["n"] == first_phase_checks + 1

    with pytest.raises(Cancelled):
        mod.train(cfg, Tracker(tmp_path / "b", should_stop=stop_once))
    import torch

    assert torch.load(tmp_path / "b" / "checkpoints" / "last.pt", weights_only=False)["step"] == 10
    resumed = Tracker(tmp_path / "b")
    mod.train(cfg, resumed)
    assert [s for s, _ in resumed.history["train/policy_loss"]] == [10, 20]
    assert resumed.curve("train/policy_loss") == pytest.approx(full.curve("train/policy_loss"), rel=1e-5)
    assert resumed.curve("train/reward_val_loss") == pytest.approx(full.curve("train/reward_val_loss"))
