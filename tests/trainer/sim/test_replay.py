"""Stored simulator states replay exactly: observations and rendered pixels."""

import numpy as np
import pytest

from storage import db
from storage.datasets import get_dataset, load_rollouts
from trainer.behaviour.policies import ScriptedExpert
from trainer.sim.envs import SimState, make_env


def _state(r, e, t):
    return SimState(r["qpos"][e, t], r["qvel"][e, t], r["mocap_pos"][e, t], r["mocap_quat"][e, t])


def test_stored_states_reproduce_observations(dataset):
    with db.session() as s:
        row = get_dataset(s, dataset)
    r = load_rollouts(row)
    env = make_env(row.task, seed=123)  # a fresh env: nothing carried over from generation
    for e in (0, len(r["level"]) - 1):
        env.set_layout(r["layout"][e])
        for t in (0, 17, 120, row.horizon - 1):
            env.restore(_state(r, e, t))
            np.testing.assert_allclose(env.current_obs_no_goal(), r["obs_full"][e, t, :18], atol=1e-5)
            np.testing.assert_allclose(env.raw._target_pos, r["obs_full"][e, t, 36:39], atol=1e-5)


def _renderer(model):
    import mujoco

    try:
        return mujoco.Renderer(model, 96, 96)
    except Exception as e:  # noqa: BLE001 - no off-screen GL here
        pytest.skip(f"off-screen rendering unavailable: {e}")


@pytest.mark.render
def test_stored_states_reproduce_pixels():
    task = "door-open-v3"
    env = make_env(task, seed=0)
    expert = ScriptedExpert(task)
    env.reset(seed=5)
    layout, states, frames = env.layout, [], []
    renderer = _renderer(env.model)
    for t in range(40):
        if t in (0, 39):
            states.append(env.sim_state())
            renderer.update_scene(env.data, camera="corner")
            frames.append(renderer.render().copy())
        env.step(expert.action(env.full_obs))
    renderer.close()

    fresh = make_env(task, seed=99)
    fresh.set_layout(layout)
    renderer = _renderer(fresh.model)
    for st, frame in zip(states, frames):
        fresh.restore(st)
        renderer.update_scene(fresh.data, camera="corner")
        np.testing.assert_array_equal(renderer.render(), frame)
    renderer.close()
    assert not np.array_equal(frames[0], frames[1])  # the scene did move
