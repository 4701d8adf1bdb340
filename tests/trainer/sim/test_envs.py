import numpy as np
import pytest

from trainer.sim.envs import KEPT_OBS_INDICES, LOCOMOTION_TASKS, METAWORLD_TASKS, UnknownTaskError, make_env


@pytest.mark.parametrize("task", METAWORLD_TASKS)
def test_metaworld_observation_layout(task):
    env = make_env(task, seed=0)
    obs = env.reset(seed=1)
    assert obs.shape == (35,)
    full = env.full_obs
    assert full.shape == (39,)
    np.testing.assert_array_equal(obs, full[KEPT_OBS_INDICES])
    # indices 18-21 (previous hand xyz + gripper) are gone: obs[18:] starts at full[22]
    np.testing.assert_array_equal(obs[18:], full[22:])
    # the goal is observable (not clipped to zero) and sits in the last three dims
    assert np.abs(obs[-3:]).sum() > 0
    obs2, _, done, info = env.step(np.zeros(4))
    assert obs2.shape == (35,) and not done and isinstance(info["success"], bool)


def test_hand_and_goal_randomised_and_seeded():
    env = make_env("drawer-open-v3", seed=0)
    starts, goals, layouts = [], [], []
    for seed in range(4):
        obs = env.reset(seed=seed)
        starts.append(obs[:3].copy())
        goals.append(obs[-3:].copy())
        layouts.append(env.layout.copy())
    assert len({tuple(np.round(s, 4)) for s in starts}) == 4
    assert len({tuple(np.round(g, 4)) for g in layouts}) == 4
    # within the +-(0.25, 0.15, 0.2) box around the default (clipped to the mocap range)
    default = np.array(env._default_hand_init)
    assert np.all(np.abs(np.array(starts) - default) <= np.array([0.25, 0.15, 0.2]) + 0.02)
    # the same seed reproduces the layout and the hand start
    again = env.reset(seed=2)
    np.testing.assert_allclose(again[:3], starts[2], atol=1e-9)
    np.testing.assert_allclose(env.layout, layouts[2])


def test_horizon_and_success_any_step():
    env = make_env("button-press-v3", seed=0, horizon=30)
    env.reset(seed=0)
    for t in range(30):
        _, _, done, _ = env.step(np.zeros(4))
        assert done == (t == 29)


@pytest.mark.parametrize("task", LOCOMOTION_TASKS)
def test_locomotion_no_early_termination(task):
    env = make_env(task, seed=0)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    done, steps = False, 0
    while not done:
        _, _, done, _ = env.step(rng.uniform(-1, 1, env.action_dim))
        steps += 1
    assert steps == 250


def test_unknown_task_names_known_tasks():
    with pytest.raises(UnknownTaskError) as e:
        make_env("door-close-v9")
    assert "door-close-v9" in str(e.value) and "door-open-v3" in str(e.value)
    assert "Hopper-v5" in str(e.value)


def test_unscorable_hand_start_is_drawn_again():
    """sweep-into's reward raises when the randomised hand starts on the object (seed 70's first
    draw does); the env draws that start again, reproducibly, and the episode runs."""
    env = make_env("sweep-into-v3", seed=0)
    first = env.reset(seed=70)
    for _ in range(5):
        env.step(np.zeros(4))  # raised ValueError in MetaWorld's reward before
    np.testing.assert_array_equal(env.reset(seed=70), first)
