"""Where a dataset's behaviour levels come from: shipped SAC checkpoints, the scripted stand-in,
or checkpoints given by hand; and the oracle that goes with each."""

from __future__ import annotations

import threading

import pytest

from trainer.behaviour import datasets
from trainer.behaviour.datasets import resolve_levels
from trainer.labelling.oracle import teacher_for
from trainer.labelling.teachers import TeacherConfig


def test_scripted_levels_on_request_and_checkpoints_by_hand():
    levels, source = resolve_levels("door-open-v3", 250, None, "scripted")
    assert [lv.kind for lv in levels] == ["scripted"] * 4 and levels[-1].p_random == 0.0
    assert "calibration" in source
    levels, source = resolve_levels("door-open-v3", 250, ["a.pt", "b.pt"], "scripted")
    assert [lv.checkpoint for lv in levels] == ["a.pt", "b.pt"] and source == "sac checkpoints"
    with pytest.raises(ValueError, match="unknown behaviour 'noisy'"):
        resolve_levels("door-open-v3", 250, None, "noisy")


def test_checkpoint_levels_need_a_shipped_manifest(tmp_path, monkeypatch):
    monkeypatch.setattr(datasets, "SHIPPED_DIR", tmp_path)
    with pytest.raises(ValueError, match="no shipped behaviour checkpoints.*paws behaviour train --task lever-pull-v3"):
        resolve_levels("lever-pull-v3", 250, None, "checkpoints")
    # auto falls back to the scripted levels where nothing is shipped
    assert resolve_levels("lever-pull-v3", 250, None, "auto")[0][0].kind == "scripted"
    (tmp_path / "lever-pull-v3").mkdir()
    (tmp_path / "lever-pull-v3" / "manifest.json").write_text(
        '{"levels": [{"path": "a.pt"}, {"path": "b.pt"}, {"path": "c.pt"}, {"path": "d.pt"}]}')
    for behaviour in ("auto", "checkpoints"):
        levels, source = resolve_levels("lever-pull-v3", 250, None, behaviour)
        assert [lv.checkpoint for lv in levels] == [str(tmp_path / "lever-pull-v3" / f) for f in
                                                    ("a.pt", "b.pt", "c.pt", "d.pt")]
        assert "shipped SAC checkpoints" in source


def test_the_expert_oracle_on_checkpoint_data_is_the_best_level():
    sac = {"levels": [{"behaviour": {"kind": "sac", "checkpoint": f"l{i}.pt"}} for i in range(4)]}
    scripted = {"levels": [{"behaviour": {"kind": "scripted", "p_random": 0.0, "checkpoint": None}}]}
    assert teacher_for(sac, TeacherConfig("expert")).checkpoint == "l3.pt"
    assert teacher_for(sac, TeacherConfig("expert", checkpoint="mine.pt")).checkpoint == "mine.pt"
    assert teacher_for(sac, TeacherConfig("return")).checkpoint is None
    assert teacher_for(scripted, TeacherConfig("expert")).checkpoint is None


@pytest.mark.parametrize("behaviour", ["checkpoints", "scripted"])
def test_episodes_do_not_depend_on_the_chunks_or_the_process_that_ran_them(behaviour):
    """A process reuses one environment for every chunk of episodes it runs: the same seed gives
    bit-identical rollouts whatever the chunk size, and when the env was used before."""
    import numpy as np

    from trainer.behaviour import rollouts

    levels, _ = resolve_levels("door-open-v3", 30, None, behaviour)
    runs = [rollouts.collect("door-open-v3", 30, levels[:2], 3, seed=5, workers=1, chunk=c) for c in (1, 3, 2)]
    # This process and a spawned one sharing the chunks; progress is heard in this thread.
    heard = []
    runs.append(rollouts.collect("door-open-v3", 30, levels[:2], 3, seed=5, workers=2, chunk=1,
                                 progress=lambda n: heard.append((n, threading.get_ident()))))
    assert sum(n for n, _ in heard) == 6 and {t for _, t in heard} == {threading.get_ident()}
    for other in runs[1:]:
        assert sorted(other) == sorted(runs[0])
        for k in runs[0]:
            assert np.array_equal(runs[0][k], other[k]), k


def test_a_chunk_that_fails_fails_the_whole_collection():
    from trainer.behaviour import rollouts

    jobs = [("door-open-v3", 5, {"kind": "scripted", "p_random": 0.0, "noise": 0.0}, 0, [1])] * 3
    jobs += [("no-such-task-v3", 5, {"kind": "scripted", "p_random": 0.0, "noise": 0.0}, 0, [2])] * 2
    with pytest.raises(ValueError, match="no-such-task-v3"):
        rollouts._map(rollouts._run_chunk, jobs, 2, None)


def test_the_behaviour_policy_acts_with_exactly_the_actors_numbers():
    """`SACPolicy` acts through its own copy of the actor's forward pass (no module overhead);
    it must give the actor's own mean and std, bit for bit, or datasets would change."""
    import numpy as np
    import torch

    from trainer.behaviour.policies import SACPolicy

    levels, _ = resolve_levels("door-open-v3", 30, None, "checkpoints")
    policy = SACPolicy(levels[2].checkpoint)
    for obs in np.random.default_rng(0).normal(size=(50, policy.actor.obs_dim)) * 3:
        mean, std = policy._dist_one(obs)
        with torch.no_grad():
            m, log_std = policy.actor(torch.as_tensor(obs, dtype=torch.float32))
        assert np.array_equal(mean, m.numpy().astype(np.float64))
        assert np.array_equal(std, torch.exp(log_std).numpy().astype(np.float64))
