"""Each algorithm trains end to end on a small real dataset with oracle labels (tiny sizes)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from trainer.algos import algo_module
from trainer.labelling.oracle import label_oracle
from trainer.labelling.teachers import TeacherConfig
from trainer.learn.config import build
from trainer.learn.metrics import Tracker
from trainer.learn.policy import uses_bf16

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
    from trainer.learn.config import merge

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


@pytest.mark.parametrize("algo, over", [
    ("bc", {"steps": 10}),
    ("cpl", {"steps": 20, "bc_steps": 10}),
    ("piql", {"steps": 10, "hidden": 32, "reward_steps": 30, "critic_steps": 20}),
    ("cpl-kl", {"steps": 20, "bc_steps": 10}),
    ("pt", {"steps": 10, "hidden": 32, "width": 16, "attn_dim": 8, "heads": 2, "reward_steps": 30,
            "critic_steps": 20}),
    ("dppo", {"steps": 10, "width": 16, "heads": 2, "reward_steps": 30}),
    ("paws-state", {"steps": 10, "mlp_hidden": 32, "adv_max_steps": 30, "adv_min_steps": 30}),
    ("paws-transformer", {"steps": 10, "transformer_width": 16, "transformer_layers": 1,
                          "transformer_heads": 2, "adv_max_steps": 20, "adv_min_steps": 20}),
    ("paws-state-transformer", {"steps": 10, "transformer_width": 16, "transformer_layers": 1,
                                "transformer_heads": 2, "adv_max_steps": 20, "adv_min_steps": 20}),
])
@pytest.mark.slow
def test_every_algorithm_trains_and_evaluates(labelled, algo, over, tmp_path):
    mod, cfg = tiny(algo, labelled, **over)
    tracker = Tracker(tmp_path / "run")
    res = mod.train(cfg, tracker)
    assert res.summary["steps"] == over["steps"]
    assert res.summary["runtime/bf16"] == float(uses_bf16(cfg.runtime, torch.device("cpu")))  # what pairing reads
    assert len(tracker.curve("eval/success_rate")) == over["steps"] // 10
    assert np.isfinite(res.summary["eval/return/last"])
    assert np.isfinite(tracker.curve("train/policy_loss")).all()
    if algo.startswith("paws-state"):  # the target n_eff over every step of D
        assert res.summary["train/n_eff_fraction"] == pytest.approx(0.1, abs=1e-3)


@pytest.mark.slow
def test_cpl_loss_improves_preference_accuracy(labelled):
    mod, cfg = tiny("cpl", labelled, steps=160, bc_steps=0, pair_batch=30,
                    eval={"every": 80, "episodes": 1, "horizon": 5},
                    policy={"hidden": 64, "batch_segments": 4, "lr": 1e-3})
    tracker = Tracker()
    mod.train(cfg, tracker)
    losses = tracker.curve("train/policy_loss")
    assert losses[-1] < losses[0]


def test_resume_from_checkpoint_repeats_the_run(labelled, tmp_path):
    mod, cfg = tiny("bc", labelled, steps=20, eval={"every": 10, "episodes": 1, "horizon": 5})
    full = mod.train(cfg, Tracker(tmp_path / "a"))
    # a second run that is stopped after its first interval, then resumed in the same folder
    from trainer.learn.metrics import Cancelled

    calls = {"n": 0}

    def stop_once() -> bool:
        calls["n"] += 1
        return calls["n"] == 1

    with pytest.raises(Cancelled):
        mod.train(cfg, Tracker(tmp_path / "b", should_stop=stop_once))
    resumed_tracker = Tracker(tmp_path / "b")
    resumed = mod.train(cfg, resumed_tracker)
    assert [s for s, _ in resumed_tracker.history["train/policy_loss"]] == [10, 20]
    assert resumed_tracker.curve("train/policy_loss") == pytest.approx(
        [v for _, v in full.history["train/policy_loss"]], rel=1e-5)
    for a, b in zip(full.policy.state_dict().values(), resumed.policy.state_dict().values()):
        assert np.allclose(a.numpy(), b.numpy(), atol=1e-6)
