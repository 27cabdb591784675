"""AV-ALOHA environments: bimanual manipulation with an active-vision camera arm (MuJoCo).

State and action are 21-D: ``[0:6]`` left arm joints, ``[6]`` left gripper (normalised, 1 = open),
``[7:13]`` right arm joints, ``[13]`` right gripper, ``[14:21]`` camera-arm joints.  Actions are
absolute joint-position targets.  One environment step at the default 25/3 Hz spans three 25 Hz
control ticks over which the target is linearly interpolated from the previous one; each tick is
20 physics steps of 2 ms.  A NaN/inf or wrongly shaped action (or ``set_state`` input) raises
``ValueError`` (:mod:`vita_bench.envs.validation`); nothing is reshaped.
"""

from __future__ import annotations

import os
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")  # headless by default; must precede import mujoco

import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from gymnasium import spaces  # noqa: E402

from vita_bench.envs.av_aloha import model as mdl
from vita_bench.envs.av_aloha.rules import (
    boxes_overlap,
    cube_transfer_stage,
    hook_package_stage,
    pour_test_tube_stage,
    slot_insertion_stage,
    sphere_box_overlap,
    thread_needle_stage,
)
from vita_bench.envs.cameras import CameraObservations
from vita_bench.envs.mujoco_log import route_mujoco_warnings
from vita_bench.envs.validation import check_action, check_vector

route_mujoco_warnings()  # MuJoCo warnings -> warnings.warn, never MUJOCO_LOG.TXT in the cwd

CONTROL_DT = 0.04
PHYSICS_DT = 0.002
SUBSTEPS = 20
DEFAULT_FPS = 25.0 / 3.0

_SIDES = ("left", "right")


def gripper_to_ctrl(g):
    """Normalised gripper command (0 closed .. 1 open) -> finger actuator target (m)."""
    lo, hi = mdl.GRIPPER_CTRL
    return lo + (hi - lo) * np.clip(g, 0.0, 1.0)


def finger_to_gripper(q):
    """Finger slide position (m) -> normalised gripper state (not clipped)."""
    lo, hi = mdl.GRIPPER_CTRL
    return (q - lo) / (hi - lo)


class AVAlohaEnv(CameraObservations, gym.Env):
    """Base class of the AV-ALOHA tasks; subclasses add objects, placement and stage rules."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": DEFAULT_FPS}
    default_camera = "zed_cam_left"
    # the model itself turns shadows and multisampling off; the plain renderer keeps its grey
    # skybox backdrop (fast rendering would draw it black, at no measurable gain here)
    fast_rendering = False

    TASK = ""
    MAX_REWARD = 1
    PROMPT = ""
    OBJECT_JOINTS: tuple[str, ...] = ()

    def __init__(
        self,
        render_pixels: bool = True,
        image_size: tuple[int, int] = (240, 320),
        cameras: tuple[str, ...] | list[str] = ("zed_cam_left",),
        render_mode: str | None = None,
        fps: float = DEFAULT_FPS,
    ):
        self.fps = float(fps)
        self.n_ctrl = max(1, int(round((1.0 / self.fps) / CONTROL_DT)))
        self.metadata = dict(self.metadata, render_fps=self.fps)

        h, w = int(image_size[0]), int(image_size[1])
        xml = mdl.scene_xml(
            self.objects_xml(), offscreen=(max(h, 480), max(w, 640)), contact_xml=self.contact_xml()
        )
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.model.opt.timestep = PHYSICS_DT
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._setup_cameras(
            m, self.data, render_pixels=render_pixels, image_size=image_size, cameras=cameras,
            render_mode=render_mode,
        )

        # qpos addresses of the 21-D state (gripper entries: the finger read for the state)
        self._arm_qadr = {
            s: np.array([m.joint(f"{s}_{j}").qposadr[0] for j in mdl.ARM_JOINT_NAMES]) for s in _SIDES
        }
        self._cam_qadr = np.array([m.joint(f"middle_{j}").qposadr[0] for j in mdl.CAM_JOINT_NAMES])
        self._finger_state_qadr = {
            "left": m.joint("left_left_finger").qposadr[0],
            "right": m.joint("right_right_finger").qposadr[0],
        }
        self._finger_qadr = {
            s: [m.joint(f"{s}_left_finger").qposadr[0], m.joint(f"{s}_right_finger").qposadr[0]]
            for s in _SIDES
        }
        self._obj_qadr = np.concatenate(
            [np.arange(m.joint(j).qposadr[0], m.joint(j).qposadr[0] + 7) for j in self.OBJECT_JOINTS]
        ) if self.OBJECT_JOINTS else np.zeros(0, int)
        self.gripper_idx = np.array([6, 13])

        lo = m.actuator_ctrlrange[:, 0].copy()
        hi = m.actuator_ctrlrange[:, 1].copy()
        lo[self.gripper_idx], hi[self.gripper_idx] = 0.0, 1.0
        self.action_space = spaces.Box(lo.astype(np.float32), hi.astype(np.float32), dtype=np.float32)
        self._act_lo, self._act_hi = lo, hi

        self.geom_names = [m.geom(i).name or "" for i in range(m.ngeom)]
        self._is_left = np.array([n.startswith("left") for n in self.geom_names])
        self._is_right = np.array([n.startswith("right") for n in self.geom_names])
        self._table_id = m.geom("table").id

        obs_spaces: dict[str, spaces.Space] = self.pixels_space()
        obs_spaces["agent_pos"] = spaces.Box(-np.inf, np.inf, (21,), dtype=np.float32)
        obs_spaces["environment_state"] = spaces.Box(
            -np.inf, np.inf, (len(self._obj_qadr),), dtype=np.float32
        )
        self.observation_space = spaces.Dict(obs_spaces)

        self._prev_action = self.rest_action()
        self.stage = 0
        self._setup_task()

    # -- task hooks --------------------------------------------------------------------------
    @classmethod
    def objects_xml(cls) -> str:
        return ""

    @classmethod
    def contact_xml(cls) -> str:
        """Extra ``<contact>`` entries (exclusions) of the task."""
        return ""

    def _setup_task(self) -> None:
        """Look up task geoms (called once after the model is built)."""

    def _reset_task(self) -> None:
        """Place objects (``self.np_random``) and clear sticky flags."""

    def place_body(self, joint: str, x: float, y: float, z: float = 0.0) -> None:
        """Put the free body of ``joint`` at (x, y, z), upright (identity orientation)."""
        check_vector((x, y, z), 3, f"{joint} position", self.TASK)
        a = self.model.joint(joint).qposadr[0]
        self.data.qpos[a : a + 7] = [x, y, z, 1, 0, 0, 0]

    def _compute_stage(self) -> int:
        raise NotImplementedError

    # -- helpers -----------------------------------------------------------------------------
    @staticmethod
    def rest_action() -> np.ndarray:
        a = np.zeros(21)
        a[0:6] = mdl.LEFT_POSE
        a[6] = 1.0
        a[7:13] = mdl.RIGHT_POSE
        a[13] = 1.0
        a[14:21] = mdl.MIDDLE_POSE
        return a

    def action_to_ctrl(self, a: np.ndarray) -> np.ndarray:
        u = np.array(a, dtype=np.float64)
        u[self.gripper_idx] = gripper_to_ctrl(u[self.gripper_idx])
        return u

    def get_state(self) -> np.ndarray:
        q = self.data.qpos
        s = np.empty(21)
        s[0:6] = q[self._arm_qadr["left"]]
        s[6] = finger_to_gripper(q[self._finger_state_qadr["left"]])
        s[7:13] = q[self._arm_qadr["right"]]
        s[13] = finger_to_gripper(q[self._finger_state_qadr["right"]])
        s[14:21] = q[self._cam_qadr]
        return s

    def set_state(self, state: np.ndarray, env_state: np.ndarray | None = None) -> None:
        """Write a 21-D joint state (and object qpos) into the simulation and run forward."""
        # dtype=None: the arithmetic below stays in the caller's precision, as before
        state = check_vector(state, 21, "state", self.TASK, dtype=None)
        if env_state is not None:
            env_state = check_vector(env_state, len(self._obj_qadr), "env_state", self.TASK, dtype=None)
        q = self.data.qpos
        lo, hi = mdl.GRIPPER_CTRL
        for s, sl, g in (("left", slice(0, 6), 6), ("right", slice(7, 13), 13)):
            q[self._arm_qadr[s]] = state[sl]
            q[self._finger_qadr[s]] = lo + (hi - lo) * state[g]
        q[self._cam_qadr] = state[14:21]
        if env_state is not None:
            q[self._obj_qadr] = env_state
        mujoco.mj_forward(self.model, self.data)

    def contact_pairs(self) -> np.ndarray:
        """(ncon, 2) geom ids of every listed contact (active or not)."""
        n = self.data.ncon
        if n == 0:
            return np.zeros((0, 2), int)
        return np.asarray(self.data.contact.geom[:n]).reshape(n, 2)

    def touching(self, obj_mask: np.ndarray, other_mask: np.ndarray) -> bool:
        """Whether any geom in ``obj_mask`` is in contact with any geom in ``other_mask``."""
        c = self.contact_pairs()
        if len(c) == 0:
            return False
        a, b = c[:, 0], c[:, 1]
        return bool(np.any((obj_mask[a] & other_mask[b]) | (obj_mask[b] & other_mask[a])))

    def geom_mask(self, pred) -> np.ndarray:
        return np.array([bool(pred(n)) for n in self.geom_names])

    def geom_box(self, name: str):
        g = self.model.geom(name)
        return self.data.geom(name).xpos.copy(), self.data.geom(name).xmat.reshape(3, 3).copy(), g.size.copy()

    def _get_obs(self) -> dict[str, Any]:
        obs: dict[str, Any] = self.pixels_obs()
        obs["agent_pos"] = self.get_state().astype(np.float32)
        obs["environment_state"] = self.data.qpos[self._obj_qadr].astype(np.float32)
        return obs

    def _info(self) -> dict[str, Any]:
        return {
            "is_success": bool(self.stage == self.MAX_REWARD),
            "stage": int(self.stage),
            "max_reward": int(self.MAX_REWARD),
        }

    # -- gym API -----------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        for s, pose in (("left", mdl.LEFT_POSE), ("right", mdl.RIGHT_POSE)):
            d.qpos[self._arm_qadr[s]] = pose
            d.qpos[self._finger_qadr[s]] = mdl.GRIPPER_CTRL[1]
        d.qpos[self._cam_qadr] = mdl.MIDDLE_POSE
        self._prev_action = self.rest_action()
        d.ctrl[:] = self.action_to_ctrl(self._prev_action)
        self._reset_task()
        mujoco.mj_forward(m, d)
        self.stage = self._compute_stage()
        return self._get_obs(), self._info()

    def step(self, action):
        action = check_action(action, self.action_space, self.TASK, dtype=np.float64)
        a = np.clip(action, self._act_lo, self._act_hi)
        m, d = self.model, self.data
        prev = self._prev_action
        for k in range(1, self.n_ctrl + 1):
            u = prev + (a - prev) * (k / self.n_ctrl)
            d.ctrl[:] = self.action_to_ctrl(u)
            mujoco.mj_step(m, d, nstep=SUBSTEPS)
        self._prev_action = a
        self.stage = self._compute_stage()
        info = self._info()
        terminated = info["is_success"]
        return self._get_obs(), float(self.stage), terminated, False, info

    def close(self):
        self.close_renderer()


# ----------------------------------------------------------------------------------------------
_PIN = 'contype="0" conaffinity="0" group="3" mass="0" rgba="0 0 0 0"'


class CubeTransferEnv(AVAlohaEnv):
    """The right arm picks up the red cube and hands it over to the left arm (4 stages)."""

    TASK = "CubeTransfer"
    MAX_REWARD = 4
    PROMPT = "pick red cube"
    OBJECT_JOINTS = ("cube_joint",)

    @classmethod
    def objects_xml(cls) -> str:
        return """
    <body name="cube" pos="0 0.1 0">
      <freejoint name="cube_joint"/>
      <geom name="cube" type="box" size="0.015 0.015 0.015" pos="0 0 0.02" rgba="0.85 0.1 0.1 1"
        solref="0.01 1" mass="0.027" contype="1" conaffinity="1"/>
    </body>"""

    def _setup_task(self):
        self._cube = self.geom_mask(lambda n: n == "cube")
        self._table = self.geom_mask(lambda n: n == "table")
        self.grasped_right = False

    def _reset_task(self):
        self.grasped_right = False
        x = self.np_random.uniform(-0.05, 0.05)
        y = self.np_random.uniform(0.05, 0.15)
        self.place_body("cube_joint", x, y)

    def contact_facts(self) -> dict[str, bool]:
        return {
            "touch_right": self.touching(self._cube, self._is_right),
            "touch_left": self.touching(self._cube, self._is_left),
            "on_table": self.touching(self._cube, self._table),
        }

    def _compute_stage(self) -> int:
        f = self.contact_facts()
        stage, self.grasped_right = cube_transfer_stage(
            f["touch_right"], f["touch_left"], f["on_table"], self.grasped_right
        )
        return stage


class ThreadNeedleEnv(AVAlohaEnv):
    """The right arm threads the needle through the hole in the wall; the left pulls it out (5)."""

    TASK = "ThreadNeedle"
    MAX_REWARD = 5
    PROMPT = "thread needle through wall"
    OBJECT_JOINTS = ("needle_joint", "wall_joint")

    @classmethod
    def objects_xml(cls) -> str:
        w = 'rgba="0.8 0.4 0.4 1" friction="0.01 0.005 0.0001"'
        w1 = f'{w} contype="1" conaffinity="1"'
        # The upright parts stand on the 100 kg base plate; their (redundant) contacts with the
        # table are switched off, they still collide with the needle and the robot.
        wu = f'{w} contype="{mdl.NO_TABLE_BIT}" conaffinity="{mdl.NO_TABLE_BIT}"'
        return f"""
    <body name="needle" pos="0.17 0.05 0">
      <freejoint name="needle_joint"/>
      <geom name="needle" type="box" size="0.05 0.01 0.01" pos="0 0 0.01" rgba="0.3 0.8 0.3 1"
        friction="1 0.005 0.0001" solref="0.01 1" mass="0.04" contype="1" conaffinity="{1 | mdl.NO_TABLE_BIT}"/>
      <geom name="pin-needle" type="box" size="0.003 0.01 0.01" pos="0 0 0.01" {_PIN}/>
    </body>
    <body name="wall" pos="0 0.05 0">
      <freejoint name="wall_joint"/>
      <geom name="wall-1" type="box" size="0.05 0.1 0.01" pos="0 0 0.01" mass="100" {w1}/>
      <geom name="wall-2" type="box" size="0.01 0.0425 0.0425" pos="0 0.0575 0.0425" mass="1" {wu}/>
      <geom name="wall-3" type="box" size="0.01 0.0425 0.0425" pos="0 -0.0575 0.0425" mass="1" {wu}/>
      <geom name="wall-4" type="box" size="0.01 0.015 0.0175" pos="0 0 0.0175" mass="1" {wu}/>
      <geom name="wall-5" type="box" size="0.01 0.015 0.01" pos="0 0 0.075" mass="1" {wu}/>
      <geom name="pin-wall" type="box" size="0.01 0.01 0.01" pos="0 0 0.05" {_PIN}/>
    </body>"""

    def _setup_task(self):
        self._needle = self.geom_mask(lambda n: n == "needle")
        self._table = self.geom_mask(lambda n: n == "table")
        self._wall = self.geom_mask(lambda n: n.startswith("wall-"))
        self.threaded = False

    def _reset_task(self):
        self.threaded = False
        r = self.np_random
        nx, ny = r.uniform(0.15, 0.2), r.uniform(-0.025, 0.1)
        wx, wy = r.uniform(-0.025, 0.025), r.uniform(-0.025, 0.1)
        self.place_body("needle_joint", nx, ny)
        self.place_body("wall_joint", wx, wy)

    def contact_facts(self) -> dict[str, bool]:
        # Pin overlaps are computed geometrically (the pins carry no collision).
        pw = self.geom_box("pin-wall")
        return {
            "touch_right": self.touching(self._needle, self._is_right),
            "touch_left": self.touching(self._needle, self._is_left),
            "on_table": self.touching(self._needle, self._table),
            "touch_wall": self.touching(self._needle, self._wall),
            "pin_overlap": boxes_overlap(*self.geom_box("pin-needle"), *pw),
            "in_wall": boxes_overlap(*self.geom_box("needle"), *pw),
        }

    def _compute_stage(self) -> int:
        f = self.contact_facts()
        stage, self.threaded = thread_needle_stage(
            f["touch_right"], f["touch_left"], f["on_table"], f["touch_wall"],
            f["pin_overlap"], f["in_wall"], self.threaded,
        )
        return stage



class SlotInsertionEnv(AVAlohaEnv):
    """Both arms pick up the stick and insert it into the slot (4 stages)."""

    TASK = "SlotInsertion"
    MAX_REWARD = 4
    PROMPT = "insert stick into slot"
    OBJECT_JOINTS = ("stick_joint", "slot_joint")

    @classmethod
    def objects_xml(cls) -> str:
        # The slot (2 x 50 kg, effectively immovable) is held by a huge free-joint damping (the
        # original's trick for the hook; Euler integrates it implicitly) instead of resting on
        # the table: its walls skip the table contacts, which are the costliest of this scene.
        nt = mdl.NO_TABLE_BIT
        w = f'rgba="0.8 0.4 0.4 1" friction="0.05 0.005 0.0001" mass="50" contype="{nt}" conaffinity="{nt}"'
        return f"""
    <body name="stick" pos="0 -0.05 0">
      <freejoint name="stick_joint"/>
      <geom name="stick" type="box" size="0.17 0.013 0.02" pos="0 0 0.02" rgba="0.4 0.8 0.4 1"
        mass="0.354" contype="1" conaffinity="{1 | nt}"/>
      <geom name="pin-stick" type="box" size="0.02 0.013 0.005" pos="0 0 0.01" {_PIN}/>
    </body>
    <body name="slot" pos="0 0.12 0">
      <joint name="slot_joint" type="free" damping="1e9"/>
      <geom name="slot-1" type="box" size="0.1 0.015 0.02" pos="0 0.032 0.02" {w}/>
      <geom name="slot-2" type="box" size="0.1 0.015 0.02" pos="0 -0.032 0.02" {w}/>
      <geom name="pin-slot" type="box" size="0.07 0.015 0.005" pos="0 0 0.01" {_PIN}/>
    </body>"""

    def _setup_task(self):
        self._stick = self.geom_mask(lambda n: n == "stick")
        self._table = self.geom_mask(lambda n: n == "table")
        self._slot = self.geom_mask(lambda n: n.startswith("slot-"))

    def _reset_task(self):
        r = self.np_random
        sx, sy = r.uniform(-0.05, 0.05), r.uniform(0.10, 0.15)
        kx, ky = r.uniform(-0.08, 0.08), r.uniform(-0.10, 0.0)
        self.place_body("slot_joint", sx, sy)
        self.place_body("stick_joint", kx, ky)

    def contact_facts(self) -> dict[str, bool]:
        return {
            "touch_right": self.touching(self._stick, self._is_right),
            "touch_left": self.touching(self._stick, self._is_left),
            "on_table": self.touching(self._stick, self._table),
            "touch_slot": self.touching(self._stick, self._slot),
            "pin_overlap": boxes_overlap(*self.geom_box("pin-stick"), *self.geom_box("pin-slot")),
        }

    def _compute_stage(self) -> int:
        f = self.contact_facts()
        return slot_insertion_stage(
            f["touch_right"], f["touch_left"], f["on_table"], f["touch_slot"], f["pin_overlap"]
        )


class HookPackageEnv(AVAlohaEnv):
    """Both arms lift the package and hang its handle on the hook in the wall (4 stages)."""

    TASK = "HookPackage"
    MAX_REWARD = 4
    PROMPT = "hook package"
    OBJECT_JOINTS = ("package_joint", "hook_joint")

    @classmethod
    def objects_xml(cls) -> str:
        h = 'friction="0.01 0.005 0.0001" solref="0.01 1" contype="1" conaffinity="1"'
        return f"""
    <body name="wall" pos="0 0 0">
      <geom name="wall" type="box" size="0.4 0.01 0.3" pos="0 0.31 0.3" rgba="0.6 0.6 0.62 1"
        friction="0.5 0.005 0.0001" contype="1" conaffinity="1"/>
    </body>
    <body name="hook" pos="0 0.3 0.25">
      <joint name="hook_joint" type="free" damping="1e9" armature="0.001"/>
      <geom name="hook" type="cylinder" size="0.006 0.1" euler="1.3 0 0" rgba="0.2 0.3 0.9 1" mass="0.0226" {h}/>
      <geom name="pin-hook" type="cylinder" size="0.005 0.075" euler="1.3 0 0" mass="0.0118"
        contype="0" conaffinity="0" group="3" rgba="0 0 0 0"/>
    </body>
    <body name="package" pos="0 0.07 0">
      <freejoint name="package_joint"/>
      <geom name="package-1" type="box" size="0.05 0.015 0.05" pos="0 -0.01 0.05" rgba="0.85 0.15 0.1 1"
        friction="0.5 0.005 0.0001" density="500" contype="1" conaffinity="1"/>
      <geom name="package-2" type="box" size="0.005 0.005 0.015" pos="-0.015 0 0.115" rgba="0.85 0.15 0.1 1" {h}/>
      <geom name="package-3" type="box" size="0.005 0.005 0.015" pos="0.015 0 0.115" rgba="0.85 0.15 0.1 1" {h}/>
      <geom name="package-4" type="box" size="0.02 0.005 0.005" pos="0 0 0.125" rgba="0.85 0.15 0.1 1" {h}/>
      <geom name="pin-package" type="box" size="0.01 0.003 0.01" pos="0 0 0.11" {_PIN}/>
    </body>"""

    @classmethod
    def contact_xml(cls) -> str:
        return '<exclude body1="hook" body2="wall"/>'

    def _setup_task(self):
        self._package = self.geom_mask(lambda n: n.startswith("package-"))
        self._table = self.geom_mask(lambda n: n == "table")
        self._hook = self.geom_mask(lambda n: n == "hook")

    def _reset_task(self):
        r = self.np_random
        hx, hz = r.uniform(-0.1, 0.1), r.uniform(0.2, 0.3)
        px, py = r.uniform(-0.1, 0.1), r.uniform(0.0, 0.15)
        self.place_body("hook_joint", hx, 0.3, hz)
        self.place_body("package_joint", px, py)

    def contact_facts(self) -> dict[str, bool]:
        p, R, size = self.geom_box("pin-hook")
        cyl = (p, R, np.array([size[0], size[0], size[1]]))  # the cylinder's bounding box
        return {
            "touch_right": self.touching(self._package, self._is_right),
            "touch_left": self.touching(self._package, self._is_left),
            "on_table": self.touching(self._package, self._table),
            "touch_hook": self.touching(self._package, self._hook),
            "pin_overlap": boxes_overlap(*self.geom_box("pin-package"), *cyl),
        }

    def _compute_stage(self) -> int:
        f = self.contact_facts()
        return hook_package_stage(
            f["touch_right"], f["touch_left"], f["on_table"], f["touch_hook"], f["pin_overlap"]
        )


class PourTestTubeEnv(AVAlohaEnv):
    """Right arm lifts tube 1 holding a ball, left arm tube 2; pour the ball into tube 2 (3)."""

    TASK = "PourTestTube"
    MAX_REWARD = 3
    PROMPT = "pour ball into test tube"
    OBJECT_JOINTS = ("ball_joint", "tube1_joint", "tube2_joint")

    @classmethod
    def _tube(cls, name, pos) -> str:
        nt = mdl.NO_TABLE_BIT
        g = 'rgba="1 1 1 0.5" friction="0.6 0.005 0.0001" mass="0.02"'
        wall = f'{g} contype="{nt}" conaffinity="{nt}"'
        return f"""
    <body name="{name}" pos="{pos}">
      <joint name="{name}_joint" type="free" armature="1e-5"/>
      <geom name="{name}-1" type="box" size="0.015 0.0035 0.05" pos="0 0.015 0.05" {wall}/>
      <geom name="{name}-2" type="box" size="0.015 0.0035 0.05" pos="0 -0.015 0.05" {wall}/>
      <geom name="{name}-3" type="box" size="0.015 0.0035 0.05" pos="0.015 0 0.05" euler="0 0 1.57" {wall}/>
      <geom name="{name}-4" type="box" size="0.015 0.0035 0.05" pos="-0.015 0 0.05" euler="0 0 1.57" {wall}/>
      <geom name="{name}-5" type="box" size="0.02 0.02 0.005" pos="0 0 0.005" {g} contype="1" conaffinity="{1 | nt}"/>"""

    @classmethod
    def objects_xml(cls) -> str:
        nt = mdl.NO_TABLE_BIT
        return f"""
    <body name="ball" pos="0.07 0 0">
      <joint name="ball_joint" type="free" armature="1.75e-6"/>
      <geom name="ball" type="sphere" size="0.005" pos="0 0 0.04" rgba="0.9 0.1 0.1 1"
        friction="1e-5 0.005 0.0001" mass="0.00052" contype="1" conaffinity="{1 | nt}"/>
    </body>{cls._tube("tube1", "0.07 0 0")}
    </body>{cls._tube("tube2", "-0.07 0 0")}
      <geom name="pin" type="box" size="0.012 0.012 0.04" pos="0 0 0.045" {_PIN}/>
    </body>"""

    def _setup_task(self):
        self._tube1 = self.geom_mask(lambda n: n.startswith("tube1-"))
        self._tube2 = self.geom_mask(lambda n: n.startswith("tube2-"))
        self._table = self.geom_mask(lambda n: n == "table")

    def _reset_task(self):
        r = self.np_random
        x1, y1 = r.uniform(0.05, 0.1), r.uniform(-0.05, 0.05)
        x2, y2 = r.uniform(-0.1, -0.05), r.uniform(-0.05, 0.05)
        for j, (x, y) in (("ball_joint", (x1, y1)), ("tube1_joint", (x1, y1)), ("tube2_joint", (x2, y2))):
            self.place_body(j, x, y)

    def contact_facts(self) -> dict[str, bool]:
        ball = self.data.geom("ball").xpos
        return {
            "right_tube1": self.touching(self._tube1, self._is_right),
            "left_tube2": self.touching(self._tube2, self._is_left),
            "tube1_on_table": self.touching(self._tube1, self._table),
            "tube2_on_table": self.touching(self._tube2, self._table),
            "ball_in_tube2": sphere_box_overlap(ball, 0.005, *self.geom_box("pin")),
        }

    def _compute_stage(self) -> int:
        f = self.contact_facts()
        return pour_test_tube_stage(
            f["right_tube1"], f["left_tube2"], f["tube1_on_table"], f["tube2_on_table"], f["ball_in_tube2"]
        )
