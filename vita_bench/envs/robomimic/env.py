"""Robomimic tasks on robosuite: Square (NutAssemblySquare) and Can (PickPlaceCan).

The Robomimic setting: a Panda arm driven by robosuite's operational-space controller
(``OSC_POSE``, robosuite's ``BASIC`` composite config) at 20 Hz.

Action (7-D, each in [-1, 1]): ``[dx, dy, dz, dax, day, daz, gripper]``. The first six are a
delta end-effector pose in the controller's scale -- 1.0 is 0.05 m of translation or 0.5 rad of
rotation (axis-angle) relative to the current pose, in the robot base frame (which has the world's
orientation here) -- and the last is the gripper command (-1 open, +1 closed).

Observation (``gymnasium.spaces.Dict``):

- ``agent_pos`` (43, float32): robosuite's ``robot0_proprio-state`` without the joint
  accelerations, concatenated in this order: ``robot0_joint_pos`` (7), ``robot0_joint_pos_cos`` (7),
  ``robot0_joint_pos_sin`` (7), ``robot0_joint_vel`` (7), ``robot0_eef_pos`` (3),
  ``robot0_eef_quat`` (4, xyzw), ``robot0_eef_quat_site`` (4, xyzw), ``robot0_gripper_qpos`` (2),
  ``robot0_gripper_qvel`` (2). See :data:`AGENT_POS_KEYS`.
- ``environment_state`` (14, float32): robosuite's ``object-state`` of the active object, in
  robosuite's order (the ``object`` key of robomimic's datasets): ``<obj>_to_robot0_eef_pos`` (3),
  ``<obj>_to_robot0_eef_quat`` (4, xyzw), ``<obj>_pos`` (3), ``<obj>_quat`` (4, xyzw), with
  ``<obj>`` = ``Can`` or ``SquareNut``. See :meth:`RobosuiteEnv.env_state_keys`.
- ``pixels`` (only when ``render_pixels``): ``{camera: HxWx3 uint8}``, upright.

Images are rendered by vita-bench itself with :class:`mujoco.Renderer` from robosuite's model,
not by robosuite's camera observables: shadows, reflections, the skybox and offscreen multisampling
are off (the scene stays fully informative; this is 2-4x faster with software rendering), and the
image is upright (robosuite's own images are upside down under its default OpenGL convention).

``info["is_success"]`` comes from robosuite's own ``_check_success`` (object in its bin / nut on
its peg, with the gripper moved away). The episode terminates on success; the step limit (Can
200, Square 400: the values of the VITA reference configs) is applied by Gymnasium's
``TimeLimit``.

A NaN/inf or wrongly shaped action raises ``ValueError`` before robosuite sees it
(:mod:`vita_bench.envs.validation`); valid actions are clipped to [-1, 1] as before.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from vita_bench.envs.cameras import CameraObservations
from vita_bench.envs.mujoco_log import route_mujoco_warnings
from vita_bench.envs.robomimic._robosuite import import_robosuite
from vita_bench.envs.validation import check_action, check_image_size, check_reset_options

route_mujoco_warnings()  # MuJoCo warnings -> warnings.warn, never MUJOCO_LOG.TXT in the cwd

AGENT_POS_KEYS: tuple[str, ...] = (
    "robot0_joint_pos",
    "robot0_joint_pos_cos",
    "robot0_joint_pos_sin",
    "robot0_joint_vel",
    "robot0_eef_pos",
    "robot0_eef_quat",
    "robot0_eef_quat_site",
    "robot0_gripper_qpos",
    "robot0_gripper_qvel",
)
AGENT_POS_DIM = 43
ENV_STATE_DIM = 14
CONTROL_FREQ = 20


class RobosuiteEnv(CameraObservations, gym.Env):
    """Gymnasium wrapper of one robosuite manipulation task (Panda, OSC_POSE, 20 Hz)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": CONTROL_FREQ}
    default_camera = "agentview"
    hidden_geom_groups = (0,)  # as robosuite's cameras: visual geoms only (collision is group 0)

    robosuite_env_name: str = ""
    object_name: str = ""
    task_name: str = ""
    """The vita-bench task name (for error messages)."""

    def __init__(
        self,
        render_pixels: bool = True,
        image_size: tuple[int, int] = (84, 84),
        cameras: tuple[str, ...] | list[str] = ("agentview",),
        render_mode: str | None = None,
    ):
        if render_mode not in (None, "rgb_array"):  # checked before the slow robosuite build
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        check_image_size(image_size, self.task_name)
        suite = import_robosuite()
        from robosuite.controllers import load_composite_controller_config

        controller = load_composite_controller_config(controller="BASIC", robot="Panda")
        self._env = suite.make(
            self.robosuite_env_name,
            robots="Panda",
            controller_configs=controller,
            has_renderer=False,
            has_offscreen_renderer=False,
            use_camera_obs=False,
            use_object_obs=True,
            reward_shaping=False,
            control_freq=CONTROL_FREQ,
            horizon=10**9,
            ignore_done=True,
            hard_reset=False,
        )
        self._model = self._env.sim.model._model
        self._data = self._env.sim.data._data
        self._setup_cameras(
            self._model, self._data, render_pixels=render_pixels, image_size=image_size,
            cameras=cameras, render_mode=render_mode,
        )

        obs_spaces: dict[str, spaces.Space] = {
            "agent_pos": spaces.Box(-np.inf, np.inf, (AGENT_POS_DIM,), np.float32),
            "environment_state": spaces.Box(-np.inf, np.inf, (ENV_STATE_DIM,), np.float32),
            **self.pixels_space(),
        }
        self.observation_space = spaces.Dict(obs_spaces)
        self.action_space = spaces.Box(-1.0, 1.0, (7,), np.float32)
        self._last_raw: dict[str, np.ndarray] = {}

    # -- robosuite internals the experts and tests use -------------------------------------------
    @property
    def robosuite_env(self):
        """The wrapped robosuite environment."""
        return self._env

    @property
    def sim(self):
        return self._env.sim

    def env_state_keys(self) -> tuple[str, ...]:
        """The robosuite observation keys that make up ``environment_state``, in order."""
        o = self.object_name
        return (f"{o}_to_robot0_eef_pos", f"{o}_to_robot0_eef_quat", f"{o}_pos", f"{o}_quat")

    def check_success(self) -> bool:
        """robosuite's own success check on the current simulator state."""
        return bool(self._env._check_success())

    def eef_pos(self) -> np.ndarray:
        robot = self._env.robots[0]
        return np.array(self._env.sim.data.site_xpos[robot.eef_site_id["right"]])

    # -- gymnasium API -------------------------------------------------------------------------------
    def _obs(self, raw: dict[str, np.ndarray]) -> dict[str, Any]:
        self._last_raw = raw
        obs: dict[str, Any] = {
            "agent_pos": np.concatenate([np.asarray(raw[k]).ravel() for k in AGENT_POS_KEYS]).astype(
                np.float32
            ),
            "environment_state": np.asarray(raw["object-state"], dtype=np.float32).ravel(),
            **self.pixels_obs(),
        }
        return obs

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        check_reset_options(options, {}, self.task_name)  # no options: refused, not ignored
        super().reset(seed=seed)
        # robosuite's placement samplers and robot init noise share ``self._env.rng`` (they keep a
        # reference to that Generator), so its state is reset in place from the Gymnasium RNG.
        sub = np.random.default_rng(int(self.np_random.integers(2**63)))
        self._env.rng.bit_generator.state = sub.bit_generator.state
        self._env.reset()
        # robosuite's reset observation has the object-to-eef entries zeroed (their sensors read a
        # cache the object-pose sensors fill in the same pass); a second pass fills them in
        raw = self._env._get_observations(force_update=True)
        return self._obs(raw), {"is_success": self.check_success()}

    def step(self, action):
        action = check_action(action, self.action_space, self.task_name, dtype=np.float64)
        action = np.clip(action, -1.0, 1.0)
        raw, reward, _, _ = self._env.step(action)
        success = self.check_success()
        return self._obs(raw), float(reward), success, False, {"is_success": success}

    def close(self):
        self.close_renderer()
        if getattr(self, "_env", None) is not None:
            self._env.close()
            self._env = None


class CanEnv(RobosuiteEnv):
    """Pick the red can up and place it into its bin (robosuite ``PickPlaceCan``)."""

    robosuite_env_name = "PickPlaceCan"
    object_name = "Can"
    task_name = "Can"


class SquareEnv(RobosuiteEnv):
    """Put the square nut onto the square peg (robosuite ``NutAssemblySquare``)."""

    robosuite_env_name = "NutAssemblySquare"
    object_name = "SquareNut"
    task_name = "Square"
