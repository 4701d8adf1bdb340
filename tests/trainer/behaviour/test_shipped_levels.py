"""Every shipped behaviour level: its manifest is whole, its actor loads and acts in its task, and its
measured score is in its band, or the manifest says why not (`exceptions`)."""

import json

import numpy as np
import pytest

from trainer.behaviour.actor import load_actor
from trainer.behaviour.levels import BANDS, MANIFEST, RETURN_TARGETS, SHIPPED_DIR, score_key
from trainer.sim.envs import LOCOMOTION_TASKS, METAWORLD_TASKS, make_env

MANIFESTS = sorted(SHIPPED_DIR.glob(f"*/{MANIFEST}"))
MAX_ACTOR_BYTES = 400_000  # about 310 KB an actor: the repository stays cheap to clone


def test_levels_ship_for_every_task_of_the_paper_and_no_other():
    tasks = {p.parent.name for p in MANIFESTS}
    assert tasks == set(METAWORLD_TASKS) | set(LOCOMOTION_TASKS)


@pytest.mark.parametrize("path", MANIFESTS, ids=[p.parent.name for p in MANIFESTS])
def test_a_shipped_manifest_is_in_its_bands_or_says_why_not(path):
    m = json.loads(path.read_text())
    task = path.parent.name
    assert m["task"] == task and m["format"] == "paws-behaviour-levels-1"
    assert [tuple(b) for b in m["bands"]] == list(BANDS)
    key = m.get("selected_by", "success_rate")
    assert key == score_key(task)
    levels = m["levels"]
    assert [lvl["level"] for lvl in levels] == [0, 1, 2, 3]
    assert [lvl["step"] for lvl in levels] == sorted({lvl["step"] for lvl in levels})  # later = more trained
    excepted = {e["level"]: e["why"] for e in m.get("exceptions", [])}
    assert all(isinstance(why, str) and why for why in excepted.values())
    for lvl, (lo, hi) in zip(levels, BANDS):
        assert lvl["eval_episodes"] >= 50
        if lvl["level"] not in excepted:
            assert lo - 1e-9 <= lvl[key] <= hi + 1e-9, f"{task} L{lvl['level']}: {key} {lvl[key]} not in [{lo}, {hi}]"
    if task in RETURN_TARGETS and levels[3]["mean_return"] < RETURN_TARGETS[task]:
        assert "target" in m.get("return_target_note", ""), f"{task}: best return below the paper's, unexplained"
    assert "/work/" not in m["command"] and not m["command"].split("--out ")[-1].startswith("/")


@pytest.mark.parametrize("path", MANIFESTS, ids=[p.parent.name for p in MANIFESTS])
def test_a_shipped_actor_loads_and_acts_in_its_task(path):
    m = json.loads(path.read_text())
    env = make_env(m["task"], seed=0)
    try:
        obs = env.reset(seed=0).astype(np.float32)
        for lvl in m["levels"]:
            actor_path = path.parent / lvl["path"]
            assert actor_path.stat().st_size <= MAX_ACTOR_BYTES
            actor, meta = load_actor(actor_path)
            assert meta["step"] == lvl["step"] and meta["obs_dim"] == env.observation_dim
            import torch

            with torch.no_grad():
                mean, _ = actor(torch.from_numpy(obs[None]))
            assert mean.shape == (1, env.action_dim) and torch.isfinite(mean).all()
    finally:
        env.close()
