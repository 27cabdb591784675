"""CloseBox: close the hinged lid of a box by pushing its flap (RLBench-style, MuJoCo).

Scene: gymnasium-robotics' Franka Panda (position-controlled joints, gravity-compensated) at
the origin, a table plane, and a cardboard-coloured box (primitives) whose lid is hinged on the box
edge nearest the robot and starts open. A blue flap runs along the lid's free edge.

- Control: 20 Hz (one step = 25 physics steps of 2 ms). Action (9, float32): absolute position
  targets for the 7 arm joints and the 2 finger joints (each finger 0..0.04 m), bounded by the
  actuators' control ranges.
- ``agent_pos`` (9, float32): the 7 arm joint positions and the 2 finger positions.
- ``environment_state`` (8, float32): ``[lid_angle, box_x, box_y, box_z, box_yaw, flap_x, flap_y,
  flap_z]`` (lid angle 0 = closed, radians; positions in metres, world frame; flap = the middle
  of the lid's free edge).
- ``pixels`` (with ``render_pixels``): ``{"head_cam": HxWx3 uint8}``, default 128x128 (256x256 via
  ``image_size``); a ``front`` camera is available through ``cameras``.
- Reset (seeded): box centre x in [0.50, 0.60] m, y in [-0.10, 0.10] m, yaw in [-0.3, 0.3] rad;
  lid open at an angle in [1.2, 1.9] rad (69-109 deg); arm at a home pose with 0.02 rad noise.
- Success (``info["is_success"]``): lid angle below :data:`SUCCESS_ANGLE` (0.08 rad, 4.6 deg). The
  episode terminates on success; the step limit is 200 (10 s), applied by ``TimeLimit``.
- A NaN/inf or wrongly shaped action, or a non-finite ``set_lid_angle``, raises ``ValueError``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from vita_bench.envs.closebox.scene import ARM_JOINTS, FINGER_JOINTS, build_model
from vita_bench.envs.mujoco_env import MujocoEnv
from vita_bench.envs.mujoco_log import route_mujoco_warnings
from vita_bench.envs.validation import check_scalar

route_mujoco_warnings()  # MuJoCo warnings -> warnings.warn, never MUJOCO_LOG.TXT in the cwd

FPS = 20
PHYSICS_DT = 0.002
N_SUBSTEPS = int(round(1.0 / FPS / PHYSICS_DT))
SUCCESS_ANGLE = 0.08
HOME = np.array([0.0, -0.84, 0.0, -2.56, 0.0, 0.15, 0.0])
LID_RANGE = (1.2, 1.9)
BOX_X_RANGE = (0.50, 0.60)
BOX_Y_RANGE = (-0.10, 0.10)
BOX_YAW_RANGE = (-0.3, 0.3)
ENV_STATE_DIM = 8


class CloseBoxEnv(MujocoEnv):
    metadata = {"render_modes": ["rgb_array"], "render_fps": FPS}
    default_camera = "head_cam"
    task_name = "CloseBox"

    def __init__(
        self,
        render_pixels: bool = True,
        image_size: tuple[int, int] = (128, 128),
        cameras: tuple[str, ...] | list[str] = ("head_cam",),
        render_mode: str | None = None,
    ):
        super().__init__(
            build_model(), n_substeps=N_SUBSTEPS, render_pixels=render_pixels, image_size=image_size,
            cameras=cameras, render_mode=render_mode,
        )
        m = self.model
        self._qadr = np.array([m.jnt_qposadr[m.joint(j).id] for j in ARM_JOINTS + FINGER_JOINTS])
        self._lid_qadr = m.jnt_qposadr[m.joint("lid_hinge").id]
        self._box = m.body("box").id
        self._flap = m.site("flap_site").id
        self._box_pos0 = m.body_pos[self._box].copy()

        lo = m.actuator_ctrlrange[:, 0].astype(np.float32)
        hi = m.actuator_ctrlrange[:, 1].astype(np.float32)
        self.action_space = spaces.Box(lo, hi, dtype=np.float32)
        obs_spaces: dict[str, spaces.Space] = {
            "agent_pos": spaces.Box(-np.inf, np.inf, (9,), np.float32),
            "environment_state": spaces.Box(-np.inf, np.inf, (ENV_STATE_DIM,), np.float32),
            **self.pixels_space(),
        }
        self.observation_space = spaces.Dict(obs_spaces)
        self.box_yaw = 0.0

    # -- state ---------------------------------------------------------------------------------
    @property
    def lid_angle(self) -> float:
        return float(self.data.qpos[self._lid_qadr])

    def set_lid_angle(self, angle: float) -> None:
        """Set the lid's hinge angle (radians, 0 = closed) and recompute the kinematics."""
        qpos = self.data.qpos.copy()
        qpos[self._lid_qadr] = check_scalar(angle, "lid angle", self.task_name)
        self.set_state(qpos)

    def check_success(self) -> bool:
        return self.lid_angle < SUCCESS_ANGLE

    def flap_pos(self) -> np.ndarray:
        return self.data.site_xpos[self._flap].copy()

    # -- MujocoEnv -----------------------------------------------------------------------------
    def reset_model(self) -> None:
        """Box pose (a model change: the box has no joint), lid angle and arm pose from the seed."""
        rng, m, d = self.np_random, self.model, self.data
        x, y = rng.uniform(*BOX_X_RANGE), rng.uniform(*BOX_Y_RANGE)
        self.box_yaw = float(rng.uniform(*BOX_YAW_RANGE))
        m.body_pos[self._box] = [x, y, self._box_pos0[2]]
        m.body_quat[self._box] = [np.cos(self.box_yaw / 2), 0.0, 0.0, np.sin(self.box_yaw / 2)]
        q = HOME + rng.normal(0.0, 0.02, size=7)
        d.qpos[self._qadr[:7]] = q
        d.qpos[self._qadr[7:]] = 0.04
        d.qpos[self._lid_qadr] = rng.uniform(*LID_RANGE)
        d.ctrl[:7] = q
        d.ctrl[7:9] = 0.04

    def observe(self) -> dict[str, Any]:
        box = self.data.xpos[self._box]
        return {
            "agent_pos": self.data.qpos[self._qadr].astype(np.float32),
            "environment_state": np.array(
                [self.lid_angle, *box, self.box_yaw, *self.flap_pos()], dtype=np.float32
            ),
            **self.pixels_obs(),
        }

    def evaluate(self) -> dict[str, Any]:
        return {"is_success": self.check_success()}

    def step(self, action):
        action = np.clip(self.checked_action(action), self.action_space.low, self.action_space.high)
        self.do_simulation(action)
        info = self.evaluate()
        success = info["is_success"]
        return self.step_result(float(success), success, info)
