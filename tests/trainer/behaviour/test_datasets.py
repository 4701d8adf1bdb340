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


@pytest.mark.parametrize("behaviour", ["checkpoints", pytest.param("scripted", marks=pytest.mark.slow)])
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


def test_a_dataset_holds_its_checkpoint_levels_and_its_oracle_travels_with_an_export(data_dir, tmp_path):
    """The levels' actors are copied into the dataset (`levels/`): the oracle still answers when the
    files it came from are gone, reads the same weights, and an export and its import carry them."""
    import numpy as np
    import torch

    from storage import db
    from storage.datasets import dataset_folder, load_metadata, segment_arrays
    from storage.export import export, import_export
    from trainer.behaviour.actor import Actor, save_actor
    from trainer.behaviour.datasets import create_dataset
    from trainer.labelling.oracle import SCORE_KEYS, label_oracle
    from trainer.labelling.teachers import segment_scores

    src = tmp_path / "run"
    src.mkdir()
    torch.manual_seed(0)
    for step in (100, 200):
        save_actor(Actor(35, 4, (8,)), src / f"actor_{step:09d}.pt", {"step": step})
    ckpts = [str(src / "actor_000000100.pt"), str(src / "actor_000000200.pt")]
    ds = create_dataset("door-open-v3", 1, 6, seed=0, horizon=20, segment_len=8, checkpoints=ckpts, workers=1)
    with db.session() as s:
        folder = dataset_folder(ds)
        meta = load_metadata(ds)
        segs = segment_arrays(ds, SCORE_KEYS)
    assert [lvl["behaviour"]["checkpoint"] for lvl in meta["levels"]] == \
        ["levels/L0_actor_000000100.pt", "levels/L1_actor_000000200.pt"]
    assert [lvl["checkpoint_source"] for lvl in meta["levels"]] == ckpts
    assert (folder / "levels" / "L1_actor_000000200.pt").read_bytes() == (src / "actor_000000200.pt").read_bytes()
    expected = segment_scores(TeacherConfig("expert", checkpoint=ckpts[1]), "door-open-v3", segs)
    for f in src.iterdir():  # the run folder is gone (a level re-shipped, the repository moved)
        f.unlink()
    teacher = teacher_for(meta, TeacherConfig("expert"), folder)
    assert teacher.labeller_name() == "oracle:expert:ckpt=levels/L1_actor_000000200.pt"
    assert "base" not in teacher.to_dict()
    np.testing.assert_array_equal(segment_scores(teacher, "door-open-v3", segs), expected)
    lab = label_oracle(ds.id, 3, TeacherConfig("expert"), seed=0)
    assert lab.new_labels == 3 and lab.labeller == teacher.labeller_name()

    out = tmp_path / "export"
    with db.session() as s:
        export(s, dataset_id=ds.id, out=out, fmt="paws")
        assert sorted(p.name for p in (out / "levels").iterdir()) == sorted(p.name for p in (folder / "levels").iterdir())
        imported = import_export(s, out)
        assert (dataset_folder(imported) / "levels" / "L1_actor_000000200.pt").is_file()
    assert label_oracle(imported.id, 2, TeacherConfig("expert"), seed=1).new_labels == 2


def test_the_content_digest_follows_the_arrays_not_the_files(dataset):
    from storage import db
    from storage.arrays import load_npz, save_npz
    from storage.datasets import content_digest, dataset_folder, get_dataset

    with db.session() as s:
        row = get_dataset(s, dataset)
    before = content_digest(row)
    assert len(before) == 64 and content_digest(row) == before
    path = dataset_folder(row) / "rollouts.npz"
    arrays = load_npz(path)
    save_npz(path, {k: arrays[k] for k in reversed(list(arrays))})  # the same arrays, another order
    assert content_digest(row) == before
    arrays["reward"] = arrays["reward"].copy()
    arrays["reward"].flat[0] += 1e-3  # one value changed
    save_npz(path, arrays)
    assert content_digest(row) != before
