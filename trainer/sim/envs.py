"""Environments with the paper's modifications (its appendix E; docs/concepts.md).

MetaWorld v3 tasks, following CPL's changes ported to v3:
- goal and object placement re-drawn at every reset (``_freeze_rand_vec = False``) and the goal
  kept in the observation (``_partially_observable = False``);
- the hand's start drawn uniformly within +-HAND_INIT_RANGE of the task's default and settled by
  MetaWorld's own 50-step ``_reset_hand`` with the gripper open;
- observation indices 18-21 (previous-frame hand position and gripper) removed: 35 dimensions;
- a fixed horizon (250 by default); success means ``info["success"]`` at any step.

Locomotion (HalfCheetah, Hopper, Walker2d, v5): fixed horizon, no early termination.

Every env exposes ``sim_state()`` / ``restore()`` so that a stored step can be re-rendered
exactly, and ``full_obs`` (the raw 39-dim MetaWorld observation).

mujoco, metaworld and gymnasium are imported inside the functions that build environments: the
off-screen GL backend (MUJOCO_GL) is fixed at mujoco's first import, and the renderer and the CLI
choose it first (trainer.sim.render.configure_gl).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    import mujoco  # no stubs: its types read as Any
    from gymnasium.envs.mujoco.mujoco_env import MujocoEnv

METAWORLD_TASKS: tuple[str, ...] = (
    "button-press-v3",
    "door-open-v3",
    "drawer-open-v3",
    "faucet-close-v3",
    "lever-pull-v3",
    "peg-insert-side-v3",
    "plate-slide-v3",
    "push-back-v3",
    "sweep-into-v3",
    "window-close-v3",
)
LOCOMOTION_TASKS: tuple[str, ...] = ("HalfCheetah-v5", "Hopper-v5", "Walker2d-v5")
TASKS: tuple[str, ...] = METAWORLD_TASKS + LOCOMOTION_TASKS

DEFAULT_HORIZON = 250
HAND_INIT_RANGE = np.array([0.25, 0.15, 0.2])
MAX_START_DRAWS = 20  # hand starts MetaWorld cannot score are drawn again (see _reward_defined)
# Indices 18-21 of the 39-dim observation: the previous frame's hand xyz and gripper opening.
REMOVED_OBS_INDICES = (18, 19, 20, 21)
KEPT_OBS_INDICES = np.array([i for i in range(39) if i not in REMOVED_OBS_INDICES])


class UnknownTaskError(ValueError):
    def __init__(self, task: str):
        super().__init__(f"unknown task {task!r}; known tasks: {', '.join(TASKS)}")


def check_task(task: str) -> str:
    if task not in TASKS:
        raise UnknownTaskError(task)
    return task


@dataclass
class SimState:
    """What is needed to put the simulator back into one stored step."""

    qpos: np.ndarray
    qvel: np.ndarray
    mocap_pos: np.ndarray  # (n_mocap, 3); empty for locomotion
    mocap_quat: np.ndarray  # (n_mocap, 4)


class MetaWorldTaskEnv:
    """One MetaWorld v3 task with fresh layouts, a randomised hand start and 35-dim observations."""

    def __init__(self, task: str, seed: int = 0, horizon: int = DEFAULT_HORIZON, **raw_kwargs: Any):
        if task not in METAWORLD_TASKS:
            raise UnknownTaskError(task)
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        import gymnasium  # noqa: F401  (metaworld needs gymnasium's dependencies imported)
        import metaworld

        self.task = task
        self.horizon = horizon
        raw = metaworld.ALL_V3_ENVIRONMENTS[task](**raw_kwargs)
        raw._partially_observable = False
        raw._freeze_rand_vec = False
        raw.seeded_rand_vec = True  # draw layouts from raw.np_random, so seeds reproduce them
        raw._set_task_called = True
        raw.max_path_length = max(raw.max_path_length, horizon)
        # The cached observation space was built for the partially observable layout and would clip
        # the goal to zero.
        if "sawyer_observation_space" in raw.__dict__:
            del raw.sawyer_observation_space
        self.raw = raw
        self._default_hand_init = np.array(raw.hand_init_pos, dtype=np.float64).copy()
        self._rng = np.random.default_rng(seed)
        raw.seed(int(seed))
        self.observation_dim = len(KEPT_OBS_INDICES)
        self.action_dim = 4
        self.t = 0
        self.full_obs: np.ndarray | None = None

    # --- episode interface -----------------------------------------------------------------
    def reset(self, seed: int | None = None) -> np.ndarray:
        if seed is not None:
            self._rng = np.random.default_rng(seed)
            self.raw.seed(int(seed))
        for _ in range(MAX_START_DRAWS):
            offset = self._rng.uniform(-HAND_INIT_RANGE, HAND_INIT_RANGE)
            self.raw.hand_init_pos = np.clip(
                self._default_hand_init + offset, self.raw.mocap_low, self.raw.mocap_high
            )
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                self.raw.reset()
            full = self._fresh_reset_obs()
            if self._reward_defined(full):
                break
        else:
            raise RuntimeError(f"{self.task}: no valid start in {MAX_START_DRAWS} draws")
        self.t = 0
        self.full_obs = full
        return full[KEPT_OBS_INDICES].copy()

    def _reward_defined(self, full: np.ndarray) -> bool:
        """Whether MetaWorld can score this start. Some rewards (sweep-into, push-back, ...) scale
        by the start's hand-to-object distance in x-z and raise when a randomised hand starts on
        the object; such starts are drawn again (from the same seeded generators)."""
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                self.raw.evaluate_state(full, np.zeros(4, dtype=np.float32))
        except ValueError:
            return False
        return True

    def _fresh_reset_obs(self) -> np.ndarray:
        """The first observation, recomputed after mj_forward.

        MetaWorld computes the reset observation before the moved object bodies are forwarded,
        so on some tasks (drawer-open, window-close, ...) it reports last layout's object
        position. We forward first, so the first observation matches the stored state.
        """
        import mujoco

        raw = self.raw
        mujoco.mj_forward(raw.model, raw.data)
        curr = raw._get_curr_obs_combined_no_goal()
        raw._prev_obs = curr.copy()  # right after a reset the previous frame equals the current
        full = np.hstack((curr, curr, raw._get_pos_goal()))
        space = raw.sawyer_observation_space
        return np.clip(full, space.low, space.high).astype(np.float64)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, dict[str, Any]]:
        """Returns (obs, reward, done, info); done only at the horizon, never at success."""
        action = np.clip(np.asarray(action, dtype=np.float32), -1.0, 1.0)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            full, reward, _, _, info = self.raw.step(action)
        self.t += 1
        self.full_obs = full
        info = dict(info)
        info["success"] = bool(info.get("success", 0.0))
        return full[KEPT_OBS_INDICES].copy(), float(reward), self.t >= self.horizon, info

    # --- exact replay ----------------------------------------------------------------------
    @property
    def layout(self) -> np.ndarray:
        """The episode's object/goal placement vector (partly not in qpos)."""
        return np.array(self.raw._last_rand_vec, dtype=np.float64)

    def sim_state(self) -> SimState:
        d = self.raw.data
        return SimState(d.qpos.copy(), d.qvel.copy(), d.mocap_pos.copy(), d.mocap_quat.copy())

    def set_layout(self, layout: np.ndarray) -> None:
        """Rebuild the scene for a stored episode layout (objects, goal, model body positions)."""
        raw = self.raw
        raw._freeze_rand_vec = True
        raw._last_rand_vec = np.asarray(layout, dtype=np.float64).copy()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            raw.reset()
        raw._freeze_rand_vec = False

    def restore(self, state: SimState) -> None:
        import mujoco

        d = self.raw.data
        d.qpos[:] = state.qpos
        d.qvel[:] = state.qvel
        d.mocap_pos[:] = state.mocap_pos
        d.mocap_quat[:] = state.mocap_quat
        mujoco.mj_forward(self.raw.model, d)
        for site in self.raw._target_site_config:
            self.raw._set_pos_site(*site)

    def current_obs_no_goal(self) -> np.ndarray:
        """The current frame's 18 observation values, recomputed from the restored state."""
        return np.asarray(self.raw._get_curr_obs_combined_no_goal(), dtype=np.float64)

    @property
    def model(self) -> mujoco.MjModel:
        return self.raw.model

    @property
    def data(self) -> mujoco.MjData:
        return self.raw.data

    def close(self) -> None:
        self.raw.close()


class LocomotionEnv:
    """A Gymnasium MuJoCo v5 locomotion task with a fixed horizon and no early termination."""

    def __init__(self, task: str, seed: int = 0, horizon: int = DEFAULT_HORIZON, **make_kwargs: Any):
        if task not in LOCOMOTION_TASKS:
            raise UnknownTaskError(task)
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        import gymnasium as gym
        from gymnasium.envs.mujoco.mujoco_env import MujocoEnv

        self.task = task
        self.horizon = horizon
        kwargs: dict[str, Any] = dict(make_kwargs)
        if task != "HalfCheetah-v5":
            kwargs.setdefault("terminate_when_unhealthy", False)
        # No TimeLimit wrapper: the horizon is ours.
        env = gym.make(task, max_episode_steps=None, **kwargs).unwrapped
        if not isinstance(env, MujocoEnv):
            raise TypeError(f"{task} is not a MuJoCo environment (got {type(env).__name__})")
        obs_shape, act_shape = env.observation_space.shape, env.action_space.shape
        if obs_shape is None or act_shape is None:
            raise TypeError(f"{task} has an observation or action space without a shape")
        self.gym_env: MujocoEnv = env
        self._seed = int(seed)
        self._seeded = False
        self.observation_dim = int(obs_shape[0])
        self.action_dim = int(act_shape[0])
        self.t = 0
        self.full_obs: np.ndarray | None = None

    def reset(self, seed: int | None = None) -> np.ndarray:
        if seed is None and not self._seeded:
            seed = self._seed
        obs, _ = self.gym_env.reset(seed=seed)
        self._seeded = True
        self.t = 0
        self.full_obs = obs
        return np.asarray(obs, dtype=np.float64).copy()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, dict[str, Any]]:
        action = np.clip(np.asarray(action, dtype=np.float32), -1.0, 1.0)
        obs, reward, _, _, gym_info = self.gym_env.step(action)
        self.t += 1
        self.full_obs = obs
        info: dict[str, Any] = dict(gym_info)
        info["success"] = False  # locomotion has no success notion; returns are the measure
        return np.asarray(obs, dtype=np.float64).copy(), float(reward), self.t >= self.horizon, info

    @property
    def layout(self) -> np.ndarray:
        return np.zeros(0)

    def sim_state(self) -> SimState:
        d = self.gym_env.data
        return SimState(d.qpos.copy(), d.qvel.copy(), d.mocap_pos.copy(), d.mocap_quat.copy())

    def set_layout(self, layout: np.ndarray) -> None:
        self.gym_env.reset(seed=0)

    def restore(self, state: SimState) -> None:
        self.gym_env.set_state(state.qpos, state.qvel)

    @property
    def model(self) -> mujoco.MjModel:
        return self.gym_env.model

    @property
    def data(self) -> mujoco.MjData:
        return self.gym_env.data

    def close(self) -> None:
        self.gym_env.close()


def make_env(task: str, seed: int = 0, horizon: int = DEFAULT_HORIZON,
             **kwargs: Any) -> MetaWorldTaskEnv | LocomotionEnv:
    """The one way to build a task's environment; raises UnknownTaskError naming the known tasks."""
    check_task(task)
    if task in METAWORLD_TASKS:
        return MetaWorldTaskEnv(task, seed=seed, horizon=horizon, **kwargs)
    return LocomotionEnv(task, seed=seed, horizon=horizon, **kwargs)


def env_spec(task: str, horizon: int = DEFAULT_HORIZON, env: Any = None) -> dict[str, Any]:
    """A JSON-able description of the environment, stored in every dataset's metadata; from `env`
    (of this task) where one is at hand, else from one made here (1.6 s for MetaWorld)."""
    import metaworld  # noqa: F401
    import mujoco

    check_task(task)
    own = env is None
    if own:
        env = make_env(task, seed=0, horizon=horizon)
    dt = float(env.raw.dt if task in METAWORLD_TASKS else env.gym_env.dt)
    if own:
        env.close()
    spec: dict[str, Any] = {"task": task, "horizon": horizon, "mujoco": mujoco.__version__,
                            "control_hz": round(1.0 / dt, 3)}
    if task in METAWORLD_TASKS:
        import importlib.metadata as md

        spec.update(
            suite="metaworld",
            metaworld=md.version("metaworld"),
            obs_dim=len(KEPT_OBS_INDICES),
            full_obs_dim=39,
            action_dim=4,
            removed_obs_indices=list(REMOVED_OBS_INDICES),
            hand_init_range=HAND_INIT_RANGE.tolist(),
            layout="re-randomised every reset",
            success="info['success'] at any step",
        )
    else:
        import gymnasium

        spec.update(suite="gymnasium-mujoco", gymnasium=gymnasium.__version__,
                    early_termination=False)
    return spec

