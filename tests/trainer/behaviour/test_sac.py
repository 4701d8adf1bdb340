"""Our SAC: checkpoints, resuming, level selection and the SAC teacher's log-likelihood."""

import json
import math

import numpy as np
import pytest
import torch

from trainer.behaviour.actor import Actor, save_actor
from trainer.behaviour.levels import (
    BANDS,
    LevelsNotFound,
    checkpoint_measure,
    confirm_levels,
    level_checkpoints,
    levels_found,
    load_confirmations,
    manifest_for,
    passed_bands,
    run_status,
    select_levels,
    ship,
    snapshot,
    snapshot_steps,
    write_manifest,
)
from trainer.behaviour.policies import BehaviourSpec, SACPolicy, build_policy
from trainer.behaviour.sac import train_sac

TINY = dict(horizon=50, hidden=(16, 16), eval_episodes=2, learning_starts=50, demo_episodes=1, batch_size=32,
            report=lambda msg: None)


def _weights(path):
    return torch.load(path, weights_only=True)


def test_tiny_run_on_metaworld_saves_evaluated_actor_checkpoints(tmp_path):
    folder = train_sac("drawer-open-v3", steps=200, checkpoint_every=100, out=tmp_path / "run", **TINY)
    index = json.loads((folder / "checkpoints.json").read_text())
    assert [e["step"] for e in index] == [100, 200]
    for e in index:
        assert 0.0 <= e["success_rate"] <= 1.0 and e["episodes"] == 2 and np.isfinite(e["mean_return"])
        meta = json.loads((folder / e["path"]).with_suffix(".json").read_text())
        assert meta["obs_dim"] == 35 and meta["act_dim"] == 4 and meta["hidden"] == [16, 16]
        assert meta["step"] == e["step"] and meta["seed"] == 0
    assert index[1]["train"]["alpha"] > 0  # learning happened between the checkpoints
    assert {p.name for p in (folder / "state").iterdir()} == {"learner.pt", "buffers.npz", "progress.json"}
    assert json.loads((folder / "state" / "progress.json").read_text())["step"] == 200
    # a checkpoint is a behaviour level
    spec = BehaviourSpec("sac", checkpoint=str(folder / index[1]["path"]))
    policy = build_policy(BehaviourSpec.from_dict(spec.to_dict()), "drawer-open-v3", np.random.default_rng(0))
    a = policy.act(None, np.zeros(35))
    assert a.shape == (4,) and np.all(np.abs(a) < 1)


@pytest.mark.slow
def test_resume_gives_the_same_next_checkpoint(tmp_path):
    torch.set_num_threads(1)
    whole = train_sac("drawer-open-v3", steps=200, checkpoint_every=100, out=tmp_path / "whole", **TINY)
    cut = train_sac("drawer-open-v3", steps=100, checkpoint_every=100, out=tmp_path / "cut", **TINY)
    assert json.loads((cut / "state" / "progress.json").read_text())["step"] == 100
    assert not (cut / "actor_000000200.pt").exists()
    cut = train_sac("drawer-open-v3", steps=200, checkpoint_every=100, out=cut, **TINY)  # resumes
    a, b = _weights(whole / "actor_000000200.pt"), _weights(cut / "actor_000000200.pt")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    ia, ib = (json.loads((f / "checkpoints.json").read_text()) for f in (whole, cut))
    assert [(e["step"], e["success_rate"], e["mean_return"]) for e in ia] == \
        [(e["step"], e["success_rate"], e["mean_return"]) for e in ib]
    with pytest.raises(ValueError, match="other settings"):
        train_sac("drawer-open-v3", steps=300, checkpoint_every=100, out=cut, **{**TINY, "batch_size": 64})


def _entry(step, success, ret=None):
    return {"step": step, "path": f"actor_{step:09d}.pt", "success_rate": success,
            "mean_return": 10 * step if ret is None else ret, "episodes": 50}


def test_level_selection_picks_one_checkpoint_per_band(tmp_path):
    curve = [(5, 0.0), (10, 0.1), (15, 0.2), (20, 0.36), (25, 0.44), (30, 0.9), (35, 0.7), (40, 0.62),
             (45, 0.96), (50, 0.98), (55, 0.98), (60, 0.5)]
    index = [_entry(s * 1000, p) for s, p in curve]
    levels = select_levels(index)
    # L0 the latest poor checkpoint before L1, L1-L2 the earliest of their band after the level
    # below, L3 the best (ties: higher return); steps increase
    assert [e["step"] for e in levels] == [10000, 20000, 35000, 55000]
    # too few evaluation episodes do not count
    index[4]["episodes"] = 10
    assert [e["step"] for e in select_levels(index)] == [10000, 20000, 35000, 55000]
    with pytest.raises(LevelsNotFound, match=r"\[0.60, 0.80\] after step 2000"):
        select_levels([_entry(1000, 0.0), _entry(2000, 0.4), _entry(3000, 0.95)])
    with pytest.raises(LevelsNotFound, match=r"\[0.90, 1.00\] after step 4000"):
        select_levels([_entry(1000, 0.0), _entry(2000, 0.4), _entry(3000, 0.95), _entry(4000, 0.7)])
    # the levels come in training order: a 30-50 % dip after the first 60-80 % checkpoint is L1
    curve2 = [(1, 0.0), (2, 0.22), (3, 0.54), (4, 0.78), (5, 0.68), (6, 0.44), (7, 0.7), (8, 0.92), (9, 0.9)]
    assert [e["step"] for e in select_levels([_entry(s * 1000, p) for s, p in curve2])] == [1000, 6000, 7000, 8000]

    # the manifest and the shipped copy
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"task": "door-open-v3", "seed": 3, "learning_starts": 2000}))
    (run / "checkpoints.json").write_text(json.dumps([_entry(s * 1000, p) for s, p in curve]))
    actor = Actor(35, 4, (8,))
    for s, _ in curve:
        save_actor(actor, run / f"actor_{s * 1000:09d}.pt", {"step": s * 1000})
    manifest = write_manifest(run, "paws behaviour train --task door-open-v3 --seed 3", confirm_episodes=0)
    assert manifest["task"] == "door-open-v3" and manifest["seed"] == 3
    assert [lvl["step"] for lvl in manifest["levels"]] == [10000, 20000, 35000, 55000]
    with pytest.raises(LevelsNotFound, match=r"\[0.00, 0.15\]"):  # min_step leaves no poor checkpoint
        select_levels(json.loads((run / "checkpoints.json").read_text()), min_step=10000)
    assert manifest["levels"][3]["success_rate"] == 0.98 and manifest["levels"][3]["eval_episodes"] == 50
    (tmp_path / "shipped").mkdir()
    (tmp_path / "shipped" / "actor_000000001.pt").write_bytes(b"stale")
    dest = ship(run, tmp_path / "shipped")
    assert sorted(p.name for p in dest.iterdir()) == sorted(
        ["manifest.json"] + [f"actor_{s:09d}.{x}" for s in (10000, 20000, 35000, 55000) for x in ("pt", "json")])
    paths = level_checkpoints(dest / "manifest.json")
    assert [SACPolicy(p).meta["step"] for p in paths] == [10000, 20000, 35000, 55000]


CURVE = [(5, 0.0), (10, 0.1), (15, 0.2), (20, 0.36), (25, 0.44), (30, 0.9), (35, 0.7), (40, 0.62),
         (45, 0.96), (50, 0.98), (55, 0.98), (60, 0.5)]


def test_confirmation_replaces_a_lucky_read_and_selects_again(tmp_path):
    index = [_entry(s * 1000, p) for s, p in CURVE]
    # what fresh episodes say: L1's 0.36 was lucky (0.28 leaves its band), so was L3's 0.98 at 55k
    truth = {10000: 0.12, 20000: 0.28, 25000: 0.41, 35000: 0.72, 45000: 0.95, 50000: 0.93, 55000: 0.85}
    calls = []

    def measure(e):
        calls.append(e["step"])
        return {"success_rate": truth[e["step"]], "mean_return": 1.0, "episodes": 200}

    saved = []
    levels = confirm_levels(index, measure, save=lambda c: saved.append(dict(c)))
    # L1 moves to 25k; L3 is the best confirmed checkpoint after L2, not the best first read
    assert [e["step"] for e in levels] == [10000, 25000, 35000, 45000]
    assert [e["success_rate"] for e in levels] == [0.12, 0.41, 0.72, 0.95]
    assert all(e["episodes"] == 200 for e in levels) and levels[1]["screen"]["success_rate"] == 0.44
    assert sorted(calls) == sorted(set(calls))  # nothing measured twice
    assert set(calls) == {10000, 20000, 25000, 35000, 45000, 50000, 55000}
    assert set(saved[-1]) == set(calls)
    # resumed with the saved confirmations: nothing is measured again, the same levels come back
    assert [e["step"] for e in confirm_levels(index, lambda e: pytest.fail("measured again"), saved[-1])] == \
        [10000, 25000, 35000, 45000]
    # a band that no confirmed checkpoint stays in
    with pytest.raises(LevelsNotFound, match=r"\[0.90, 1.00\]"):
        confirm_levels(index, lambda e: {"success_rate": min(truth[e["step"]], 0.89), "mean_return": 1.0,
                                         "episodes": 200})

    # write_manifest keeps the confirmations in the run folder and both reads in the manifest
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"task": "door-open-v3", "seed": 3, "horizon": 50,
                                                 "learning_starts": 2000}))
    (run / "checkpoints.json").write_text(json.dumps(index))
    manifest = write_manifest(run, "paws behaviour train --task door-open-v3", confirm_episodes=200, measure=measure)
    assert [lvl["step"] for lvl in manifest["levels"]] == [10000, 25000, 35000, 45000]
    assert manifest["levels"][3] == {"level": 3, "step": 45000, "path": "actor_000045000.pt", "success_rate": 0.95,
                                     "mean_return": 1.0, "eval_episodes": 200,
                                     "screen": {"success_rate": 0.96, "mean_return": 450000, "episodes": 50}}
    assert set(load_confirmations(run)) == set(calls)
    # confirmations over another number of episodes do not count
    calls.clear()
    write_manifest(run, "x", confirm_episodes=100,
                   measure=lambda e: {**measure(e), "episodes": 100})
    assert calls and set(load_confirmations(run)) == set(calls)


@pytest.mark.slow
def test_checkpoint_measure_rolls_out_the_actor_on_fresh_seeds(tmp_path):
    actor = Actor(35, 4, (8,))
    save_actor(actor, tmp_path / "actor_000000100.pt", {"step": 100})
    measure = checkpoint_measure(tmp_path, "door-open-v3", horizon=20, seed=0, episodes=3)
    entry = {"step": 100, "path": "actor_000000100.pt"}
    a, b = measure(entry), measure(entry)
    assert a == b and a["episodes"] == 3 and 0.0 <= a["success_rate"] <= 1.0 and np.isfinite(a["mean_return"])
    # other actions, other returns: the seed of the step is in the actions' generator
    assert measure({**entry, "step": 101})["mean_return"] != a["mean_return"]


def test_log_prob_matches_a_hand_computation(tmp_path):
    torch.manual_seed(0)
    actor = Actor(3, 2, (4,))
    path = tmp_path / "actor.pt"
    save_actor(actor, path, {"step": 0})
    policy = SACPolicy(str(path))
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(5, 7, 3))
    act = rng.uniform(-0.99, 0.99, size=(5, 7, 2))
    lp = policy.log_prob(obs, act)
    assert lp.shape == (5, 7)

    sd = {k: v.double().numpy() for k, v in actor.state_dict().items()}
    o, a = obs.reshape(-1, 3).astype(np.float32).astype(np.float64), act.reshape(-1, 2)
    h = np.maximum(o @ sd["trunk.0.weight"].T + sd["trunk.0.bias"], 0)
    out = h @ sd["head.weight"].T + sd["head.bias"]
    mean, log_std = out[:, :2], np.clip(out[:, 2:], -5, 2)
    u = np.arctanh(a)
    std = np.exp(log_std)
    log_n = -0.5 * ((u - mean) / std) ** 2 - np.log(std) - 0.5 * math.log(2 * math.pi)
    expected = (log_n - np.log(1 - np.tanh(u) ** 2)).sum(-1)
    np.testing.assert_allclose(lp.reshape(-1), expected, rtol=1e-5, atol=1e-5)

    # stochastic acting: a = tanh(mean + std * eps), reproducible from the policy's generator
    policy.rng = np.random.default_rng(1)
    a1 = policy.act(None, obs[0, 0])
    policy.rng = np.random.default_rng(1)
    eps = np.random.default_rng(1).standard_normal(2)
    np.testing.assert_allclose(a1, np.tanh(mean[0] + std[0] * eps), rtol=1e-5)
    np.testing.assert_allclose(policy.act(None, obs[0, 0]), a1)


def test_a_run_stops_early_at_the_episode_end_after_its_stop_rule_holds(tmp_path):
    asked = []

    def stop(index):
        asked.append([e["step"] for e in index])
        return len(index) >= 2

    folder = train_sac("drawer-open-v3", steps=500, checkpoint_every=60, out=tmp_path / "run", stop=stop, **TINY)
    index = json.loads((folder / "checkpoints.json").read_text())
    # the rule holds at the second checkpoint (120); the run ends with that episode (horizon 50: at 150)
    assert [e["step"] for e in index] == [60, 120] and asked == [[60], [60, 120]]
    assert json.loads((folder / "state" / "progress.json").read_text())["step"] == 150
    # started again with a rule that still holds, it trains no further
    train_sac("drawer-open-v3", steps=500, checkpoint_every=60, out=folder, stop=stop, **TINY)
    assert json.loads((folder / "state" / "progress.json").read_text())["step"] == 150


def _returns(curve):
    return [{"step": s * 1000, "path": f"actor_{s * 1000:09d}.pt", "success_rate": 0.0, "mean_return": r,
             "episodes": 50} for s, r in curve]


def test_locomotion_levels_are_bands_of_the_share_of_the_best_return():
    # best 1000: shares -0.08 (counts as 0), 0.1, 0.2, 0.4, 0.65, 0.9, 1.0, 0.7
    index = _returns([(5, -80.0), (10, 100.0), (15, 200.0), (20, 400.0), (25, 650.0), (30, 900.0), (35, 1000.0),
                      (40, 700.0)])
    levels = select_levels(index, key="return_share")
    assert [e["step"] for e in levels] == [10000, 20000, 25000, 35000]
    assert [e["return_share"] for e in levels] == [0.1, 0.4, 0.65, 1.0]
    assert select_levels(index[:1] + index[2:], key="return_share")[0]["step"] == 5000  # 15k: 0.2 is above L0
    rule = levels_found("Hopper-v5")
    assert rule(index) and not rule(index[:4])  # no 60-80 % checkpoint yet
    assert not levels_found("Hopper-v5", return_target=1001.0)(index)  # the best return is short of the target
    assert levels_found("Hopper-v5", return_target=1000.0)(index)
    # a confirmation that puts the best checkpoint lower changes every share
    confirmed = {35000: {"success_rate": 0.0, "mean_return": 880.0, "episodes": 200}}
    assert not levels_found("Hopper-v5", confirmed=lambda: confirmed, return_target=950.0)(index)


def test_a_run_past_the_bottom_band_at_its_first_learned_checkpoint_takes_the_untrained_actor(tmp_path):
    # Hopper-like: the actor before learning falls (-30), the first learned checkpoint already has a
    # third of the best return, so no learned checkpoint is in the bottom band
    index = _returns([(2, -30.0), (4, 350.0), (6, 340.0), (8, 700.0), (10, 1000.0)])
    with pytest.raises(LevelsNotFound):
        select_levels(index[1:], key="return_share", min_step=2000)
    levels = select_levels(index, key="return_share", min_step=2000)
    assert [e["step"] for e in levels] == [2000, 4000, 8000, 10000]
    assert [bool(e.get("untrained")) for e in levels] == [True, False, False, False]
    assert levels_found("Hopper-v5", min_step=2000)(index)
    # where a learned checkpoint is in the bottom band, the untrained actor is not taken
    learned = index[:1] + _returns([(3, 100.0)]) + index[1:]
    assert select_levels(learned, key="return_share", min_step=2000)[0]["step"] == 3000
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"task": "Hopper-v5", "seed": 0, "learning_starts": 2000}))
    (run / "checkpoints.json").write_text(json.dumps(index))
    manifest = write_manifest(run, "paws behaviour train --task Hopper-v5", confirm_episodes=0)
    assert [e["level"] for e in manifest["exceptions"]] == [0]
    assert "saved before learning started" in manifest["exceptions"][0]["why"]


def test_metaworld_stop_rule_waits_for_a_candidate_that_passed_its_confirmation():
    index = [_entry(s * 1000, p) for s, p in CURVE[:9]]  # 0.96 at 45k is the only top-band read after L2
    assert levels_found("door-open-v3")(index)
    failed = {45000: {"success_rate": 0.86, "mean_return": 1.0, "episodes": 200}}
    assert not levels_found("door-open-v3", confirmed=lambda: failed)(index)
    later = index + [_entry(50000, 0.98)]
    assert levels_found("door-open-v3", confirmed=lambda: failed)(later)


def test_nearest_levels_leave_a_checkpoint_for_each_band_above():
    # L1's only in-band read is the last checkpoint: taking it would leave L2 and L3 nothing
    index = [_entry(s * 1000, p) for s, p in [(5, 0.0), (10, 0.05), (15, 0.1), (20, 0.4)]]
    with pytest.raises(LevelsNotFound):
        select_levels(index)
    levels = select_levels(index, closest=True)
    assert [e["step"] for e in levels] == [5000, 10000, 15000, 20000]
    assert [bool(e.get("outside_band")) for e in levels] == [False, True, True, True]
    with pytest.raises(LevelsNotFound):  # three checkpoints cannot make four levels
        select_levels(index[:3], closest=True)


def test_a_top_band_out_of_reach_takes_the_best_checkpoint_not_a_worse_one_after_it():
    # lever-pull-like: the run tops out at 66 % and falls back to about 50 %
    curve = [(5, 0.0), (10, 0.1), (20, 0.4), (30, 0.5), (40, 0.66), (50, 0.5), (60, 0.52)]
    levels = select_levels([_entry(s * 1000, p) for s, p in curve], closest=True)
    # L2 at 40k (in its band) would leave L3 0.52 (0.38 short); L3 at 40k and L2 at 30k are 0.24 + 0.1 short
    assert [e["step"] for e in levels] == [10000, 20000, 30000, 40000]
    assert [bool(e.get("outside_band")) for e in levels] == [False, False, True, True]


def test_nearest_levels_never_get_worse_from_level_to_level():
    # lever-pull's confirmed curve: L2 at 0.59 (0.01 short) would leave L3 0.53, below it
    curve = [(5, 0.0), (10, 0.3), (20, 0.4), (30, 0.59), (40, 0.53)]
    levels = select_levels([_entry(s * 1000, p) for s, p in curve], closest=True)
    assert [e["step"] for e in levels] == [5000, 10000, 20000, 30000]
    assert [e["success_rate"] for e in levels] == sorted(e["success_rate"] for e in levels)
    with pytest.raises(LevelsNotFound, match="do not decrease"):  # a run that only got worse
        select_levels([_entry(s * 1000, p) for s, p in [(5, 0.2), (10, 0.1), (15, 0.05), (20, 0.0)]], closest=True)


def test_a_run_short_of_a_band_ships_the_nearest_checkpoints_and_says_so(tmp_path):
    # plate-slide-like: the curve jumps from 0.1 to 0.7, never in 30-50 %, and tops out at 0.86
    curve = [(5, 0.02), (10, 0.1), (15, 0.7), (20, 0.62), (25, 0.8), (30, 0.86), (35, 0.84)]
    index = [_entry(s * 1000, p) for s, p in curve]
    with pytest.raises(LevelsNotFound):
        select_levels(index)
    levels = select_levels(index, closest=True)
    assert [e["step"] for e in levels] == [10000, 20000, 25000, 30000]  # 0.62 is nearer 30-50 % than 0.1 or 0.7
    assert [bool(e.get("outside_band")) for e in levels] == [False, True, False, True]
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"task": "plate-slide-v3", "seed": 0, "learning_starts": 2000}))
    (run / "checkpoints.json").write_text(json.dumps(index))
    manifest = write_manifest(run, f"paws behaviour train --task plate-slide-v3 --out {run}", confirm_episodes=0,
                              closest=True)
    assert [e["level"] for e in manifest["exceptions"]] == [1, 3]
    assert "[0.30, 0.50]" in manifest["exceptions"][0]["why"] and "35000 steps" in manifest["exceptions"][0]["why"]
    assert manifest["command"] == "paws behaviour train --task plate-slide-v3 --out RUN_DIR"


def test_a_runs_status_is_read_from_its_folder(tmp_path):
    """`run_status` (`paws behaviour status`): step against budget, pace, best checkpoint, the band
    missing and the nearest levels, with a confirmation in place of its first read."""
    curve = [(5, 0.02), (10, 0.1), (15, 0.7), (20, 0.62), (25, 0.8), (30, 0.86), (35, 0.84)]
    index = [{**_entry(s * 1000, p), "wall_s": 100.0 * s} for s, p in curve]  # 10 steps/s
    run = tmp_path / "run"
    (run / "state").mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({"task": "plate-slide-v3", "seed": 3, "steps": 40000,
                                                 "eval_episodes": 50, "learning_starts": 2000}))
    (run / "checkpoints.json").write_text(json.dumps(index))
    (run / "state" / "progress.json").write_text(json.dumps({"step": 36000}))
    (run / "confirmations.json").write_text(json.dumps(
        [{"step": 30000, "success_rate": 0.82, "mean_return": 290000.0, "episodes": 200}]))
    s = run_status(run)
    assert (s["task"], s["seed"], s["step"], s["steps"], s["checkpoints"], s["wall_s"]) == (
        "plate-slide-v3", 3, 36000, 40000, 7, 3500.0)
    assert s["steps_per_s"] == pytest.approx(10.0) and s["eta_s"] == pytest.approx(400.0)
    assert s["best"] == {"step": 35000, "success_rate": 0.84, "mean_return": 350000, "episodes": 50}
    assert "[0.30, 0.50]" in s["missing"] and "levels" not in s
    assert [(x["step"], x["outside_band"], x["confirmed"]) for x in s["nearest"]] == [
        (10000, False, False), (20000, True, False), (25000, False, False), (35000, True, False)]
    assert s["confirmed"] == 1 and not s["manifest"] and "return_target" not in s
    (run / "checkpoints.json").write_text('[{"step": 5000,')  # cut off mid-write by hand
    with pytest.raises(ValueError, match="checkpoints.json is not valid JSON"):
        run_status(run)
    (run / "checkpoints.json").write_text(json.dumps(index))
    (run / "confirmations.json").write_text("[")
    with pytest.raises(ValueError, match="confirmations.json is not valid JSON"):
        run_status(run)
    with pytest.raises(FileNotFoundError, match="is not a SAC run folder"):
        run_status(tmp_path)


def test_a_band_the_run_jumped_over_takes_its_nearest_once_the_rest_are_found(tmp_path):
    """`passed_after`: peg-insert-like, 16 % to 52 % in one checkpoint and above 50 % from there on;
    the run waits for the top band, then stops with L1 the nearest (marked passed), not at its budget."""
    curve = [(10, 0.04), (20, 0.12), (22, 0.16), (25, 0.52), (27, 0.6), (30, 0.72), (35, 0.78), (40, 0.82),
             (45, 0.86), (50, 0.84), (55, 0.88), (60, 0.88), (65, 0.86)]
    index = [_entry(s * 1000, p) for s, p in curve]
    assert passed_bands(index, BANDS, "success_rate", 20000) == {0, 1, 2}  # the last 20k steps all above 80 %
    assert passed_bands(index, BANDS, "success_rate", 60000) == set()  # a window longer than the run
    for window in (0, 20000):  # the top band is never passed: train on
        with pytest.raises(LevelsNotFound):
            select_levels(index, passed_after=window)
    stop = levels_found("peg-insert-side-v3", passed_after=20000)
    assert not stop(index)
    index.append(_entry(70000, 0.93))
    assert stop(index) and not levels_found("peg-insert-side-v3")(index)
    levels = select_levels(index, passed_after=20000)
    assert [(e["step"], bool(e.get("outside_band")), bool(e.get("passed_band"))) for e in levels] == [
        (20000, False, False), (25000, True, True), (27000, False, False), (70000, False, False)]
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"task": "peg-insert-side-v3", "seed": 0, "learning_starts": 2500}))
    (run / "checkpoints.json").write_text(json.dumps(index))
    manifest = write_manifest(run, "paws behaviour train", confirm_episodes=0, passed_after=20000)
    [exc] = manifest["exceptions"]
    assert exc["level"] == 1 and exc["why"].endswith(
        "the nearest, 0.520, is shipped (the run passed the band: every checkpoint of its last 20000 steps is above it)")


@pytest.mark.slow
def test_a_snapshot_travels_without_buffers_and_resumes_after_a_refill(tmp_path):
    """`snapshot`: no buffers or optimiser state, only the kept actors (the rest `dropped` in the index);
    resumed from a copy, the run steps its current policy without updating until its online buffer
    holds `learning_starts` transitions again, then learns on, and its manifest says so."""
    torch.set_num_threads(1)
    opts = {**TINY, "learning_starts": 60}
    run = train_sac("Hopper-v5", steps=200, checkpoint_every=50, out=tmp_path / "run", **opts)
    with pytest.raises(ValueError, match="not a snapshot"):
        snapshot(run, run)  # a live run folder is never replaced
    r = snapshot(run, tmp_path / "snap")
    snap = tmp_path / "snap"
    assert r["step"] == 200 and {p.name for p in (snap / "state").iterdir()} == {"learner.pt", "progress.json"}
    learner = torch.load(snap / "state" / "learner.pt", weights_only=False)
    assert set(learner["sac"]) == {"actor", "critic", "target", "log_alpha"}
    index = json.loads((snap / "checkpoints.json").read_text())
    assert [e["step"] for e in index] == [50, 100, 150, 200]
    assert {e["step"] for e in index if not e.get("dropped")} == set(r["kept"])
    assert sorted(p.name for p in snap.glob("actor_*.pt")) == [f"actor_{s:09d}.pt" for s in r["kept"]]
    resumed = train_sac("Hopper-v5", steps=300, checkpoint_every=50, out=snap, **opts)
    assert json.loads((resumed / "state" / "progress.json").read_text())["refills"] == [200]
    a200, a250, a300 = (_weights(run / "actor_000000200.pt"), _weights(resumed / "actor_000000250.pt"),
                        _weights(resumed / "actor_000000300.pt"))
    assert all(torch.equal(a200[k], a250[k]) for k in a200)  # 50 refill steps < 60: no update yet
    assert not all(torch.equal(a250[k], a300[k]) for k in a250)  # learning again
    entries = json.loads((resumed / "checkpoints.json").read_text())
    cfg = json.loads((resumed / "config.json").read_text())
    kept = [{**e, "return_share": 0.5} for e in entries if not e.get("dropped")][-4:]
    manifest = manifest_for(resumed, kept, "paws behaviour train", cfg, entries)
    assert "resumed from a snapshot without its replay buffers at step(s) 200" in manifest["refill_note"]


def test_a_snapshot_keeps_the_actors_a_selection_may_take_and_selections_skip_the_rest():
    """A locomotion run of 400 checkpoints whose best so far (800) is short of its target (1023): the
    snapshot keeps a bounded set, among them the untrained actor, the earliest of each band both of the
    best so far and of the best still to come, the best ones and the latest."""
    returns = [5.0] + [min(800.0, 40.0 + 2.0 * i) for i in range(1, 400)]
    index = [{"step": 2500 * (i + 1), "path": f"actor_{2500 * (i + 1):09d}.pt", "success_rate": 0.0,
              "mean_return": r, "episodes": 50} for i, r in enumerate(returns)]
    keep = snapshot_steps(index, "Walker2d-v5", learning_starts=2500)
    assert len(keep) <= 30
    by_return = {e["step"]: e["mean_return"] for e in index}
    assert 2500 in keep and index[-1]["step"] in keep
    assert any(240 <= by_return[s] <= 400 for s in keep)  # L1 of the best so far, [0.3, 0.5] x 800
    assert any(0.3 * 1023 * 1.15 <= by_return[s] <= 0.5 * 1023 * 1.15 for s in keep)  # and of the best to come
    assert any(0.6 * 1023 * 1.15 <= by_return[s] <= 800 for s in keep)
    # a selection takes no checkpoint whose actor was left out
    marked = [e if e["step"] in keep else {**e, "dropped": True} for e in index]
    chosen = select_levels(marked, key="return_share", min_step=2500, closest=True)
    assert all(e["step"] in keep for e in chosen)
