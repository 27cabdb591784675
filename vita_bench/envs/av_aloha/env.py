"""AV-ALOHA environments: bimanual manipulation with an active-vision camera arm (MuJoCo).

State and action are 21-D (:data:`ARM`, :data:`GRIPPER`, :data:`CAMERA` name the parts):
``[0:6]`` left arm joints, ``[6]`` left gripper (normalised, 1 = open), ``[7:13]`` right arm
joints, ``[13]`` right gripper, ``[14:21]`` camera-arm joints.  Actions are absolute
joint-position targets.  One environment step at the default 25/3 Hz spans three 25 Hz control
ticks over which the target is linearly interpolated from the previous one; each tick is 20
physics steps of 2 ms.  A NaN/inf or wrongly shaped action (or ``set_state`` qpos) raises
``ValueError`` (:mod:`vita_bench.envs.validation`); nothing is reshaped.

One class, :class:`AVAlohaEnv`, runs every task; a task is a
:class:`~vita_bench.envs.av_aloha.tasks.TaskDef` (objects, layout, facts, stage rule).
"""

from __future__ import annotations

import os
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")  # headless by default; must precede import mujoco

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from gymnasium import spaces  # noqa: E402

from vita_bench.envs.av_aloha import model as mdl  # noqa: E402
from vita_bench.envs.av_aloha import tasks  # noqa: E402
from vita_bench.envs.av_aloha.rules import boxes_overlap, sphere_box_overlap  # noqa: E402
from vita_bench.envs.mujoco_env import MujocoEnv  # noqa: E402
from vita_bench.envs.mujoco_log import route_mujoco_warnings  # noqa: E402
from vita_bench.envs.validation import check_image_size, check_rate, check_vector  # noqa: E402

route_mujoco_warnings()  # MuJoCo warnings -> warnings.warn, never MUJOCO_LOG.TXT in the cwd

CONTROL_DT = 0.04
PHYSICS_DT = 0.002
SUBSTEPS = 20
DEFAULT_FPS = 25.0 / 3.0
FALLEN_Z = -0.25
"""A task object whose body origin is this far below the table top (z = 0) has fallen off the
table. The scene has no floor (as the reference's), so it falls for ever: the episode is lost and
ends there (``terminated``, ``info["object_fell"]``), before the spinning free fall makes the
integrator diverge ("Nan, Inf or huge value in QACC")."""

SIDES = ("left", "right")
ARM = {"left": slice(0, 6), "right": slice(7, 13)}
"""Where each manipulator's six joints sit in the 21-D state / action."""
GRIPPER = {"left": 6, "right": 13}
"""Where each normalised gripper opening sits (0 closed .. 1 open)."""
CAMERA = slice(14, 21)
"""The camera arm's seven joints."""
_GRIPPERS = np.array([GRIPPER["left"], GRIPPER["right"]])


def gripper_to_ctrl(g):
    """Normalised gripper command (0 closed .. 1 open) -> finger actuator target (m)."""
    lo, hi = mdl.GRIPPER_CTRL
    return lo + (hi - lo) * np.clip(g, 0.0, 1.0)


def finger_to_gripper(q):
    """Finger slide position (m) -> normalised gripper state (not clipped)."""
    lo, hi = mdl.GRIPPER_CTRL
    return (q - lo) / (hi - lo)


def rest_action() -> np.ndarray:
    """Both arms at the rest pose with open grippers, the camera arm at its rest pose."""
    a = np.zeros(21)
    a[ARM["left"]] = mdl.LEFT_POSE
    a[GRIPPER["left"]] = 1.0
    a[ARM["right"]] = mdl.RIGHT_POSE
    a[GRIPPER["right"]] = 1.0
    a[CAMERA] = mdl.MIDDLE_POSE
    return a


class AVAlohaEnv(MujocoEnv):
    """One AV-ALOHA task (the class attribute :attr:`task`) over the shared robot scene."""

    task: tasks.TaskDef
    metadata = {"render_modes": ["rgb_array"], "render_fps": DEFAULT_FPS}
    default_camera = "zed_cam_left"
    # the model itself turns shadows and multisampling off; the plain renderer keeps its grey
    # skybox backdrop (fast rendering would draw it black, at no measurable gain here)
    fast_rendering = False

    def __init__(
        self,
        render_pixels: bool = True,
        image_size: tuple[int, int] = (240, 320),
        cameras: tuple[str, ...] | list[str] = ("zed_cam_left",),
        render_mode: str | None = None,
        fps: float = DEFAULT_FPS,
    ):
        task = self.task
        self.task_name = task.name
        self.fps = check_rate(fps, "fps", task.name, maximum=1.0 / CONTROL_DT)
        image_size = check_image_size(image_size, task.name)
        self.n_ctrl = max(1, int(round((1.0 / self.fps) / CONTROL_DT)))
        self.metadata = dict(self.metadata, render_fps=self.fps)

        h, w = int(image_size[0]), int(image_size[1])
        xml = mdl.scene_xml(task.add_objects, offscreen=(max(h, 480), max(w, 640)), exclusions=task.contact_exclusions)
        model = mujoco.MjModel.from_xml_string(xml)
        model.opt.timestep = PHYSICS_DT
        super().__init__(
            model, n_substeps=SUBSTEPS, render_pixels=render_pixels, image_size=image_size, cameras=cameras,
            render_mode=render_mode,
        )
        m = self.model

        def qadr(joint: str) -> int:
            return m.joint(joint).qposadr[0]

        # qpos addresses of the parts of the 21-D state (a gripper's state reads its left finger)
        self.arm_qadr = {s: np.array([qadr(f"{s}_{j}") for j in mdl.ARM_JOINT_NAMES]) for s in SIDES}
        self.camera_qadr = np.array([qadr(f"middle_{j}") for j in mdl.CAM_JOINT_NAMES])
        self.finger_qadr = {s: [qadr(f"{s}_left_finger"), qadr(f"{s}_right_finger")] for s in SIDES}
        self._gripper_state_qadr = {"left": qadr("left_left_finger"), "right": qadr("right_right_finger")}
        self.object_qadr = np.concatenate(
            [np.arange(qadr(j), qadr(j) + 7) for j in task.object_joints]
        ) if task.object_joints else np.zeros(0, int)
        self._object_z_qadr = self.object_qadr[2::7]  # each free joint's qpos is (x, y, z, quaternion)

        lo = m.actuator_ctrlrange[:, 0].copy()
        hi = m.actuator_ctrlrange[:, 1].copy()
        lo[_GRIPPERS], hi[_GRIPPERS] = 0.0, 1.0
        self.action_space = spaces.Box(lo.astype(np.float32), hi.astype(np.float32), dtype=np.float32)
        self._act_lo, self._act_hi = lo, hi

        self.geom_names = [m.geom(i).name or "" for i in range(m.ngeom)]
        self._masks: dict[str, np.ndarray] = {}

        obs_spaces: dict[str, spaces.Space] = self.pixels_space()
        obs_spaces["agent_pos"] = spaces.Box(-np.inf, np.inf, (21,), dtype=np.float32)
        obs_spaces["environment_state"] = spaces.Box(-np.inf, np.inf, (len(self.object_qadr),), dtype=np.float32)
        self.observation_space = spaces.Dict(obs_spaces)

        self._prev_action = rest_action()
        self.stage = 0
        self.flags = {f: False for f in task.sticky}

    # -- geometry queries -----------------------------------------------------------------------
    def geom_group(self, selector: str) -> np.ndarray:
        """Boolean mask over the geoms: the one named ``selector``, or all starting with its
        prefix if it ends in ``*``."""
        mask = self._masks.get(selector)
        if mask is None:
            if selector.endswith("*"):
                mask = np.array([n.startswith(selector[:-1]) for n in self.geom_names])
            else:
                mask = np.array([n == selector for n in self.geom_names])
            self._masks[selector] = mask
        return mask

    def touching(self, a: np.ndarray, b: np.ndarray) -> bool:
        """Whether any geom in mask ``a`` is in contact with any geom in mask ``b``."""
        n = self.data.ncon
        if n == 0:
            return False
        c = np.asarray(self.data.contact.geom[:n]).reshape(n, 2)
        i, j = c[:, 0], c[:, 1]
        return bool(np.any((a[i] & b[j]) | (a[j] & b[i])))

    def geom_box(self, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(centre, rotation, half sizes) of a box geom; a cylinder gives its bounding box."""
        g, d = self.model.geom(name), self.data.geom(name)
        size = g.size.copy()
        if g.type[0] == mujoco.mjtGeom.mjGEOM_CYLINDER:
            size = np.array([size[0], size[0], size[1]])
        return d.xpos.copy(), d.xmat.reshape(3, 3).copy(), size

    def fact(self, f: tasks.Fact) -> bool:
        if isinstance(f, tasks.Touch):
            return self.touching(self.geom_group(f.a), self.geom_group(f.b))
        if isinstance(f, tasks.BoxOverlap):
            return boxes_overlap(*self.geom_box(f.a), *self.geom_box(f.b))
        radius = self.model.geom(f.sphere).size[0]
        return sphere_box_overlap(self.data.geom(f.sphere).xpos, radius, *self.geom_box(f.box))

    def contact_facts(self) -> dict[str, bool]:
        """The task's facts in the current state."""
        return {name: self.fact(f) for name, f in self.task.facts.items()}

    def compute_stage(self) -> int:
        """The stage of the current state by the task's rule (updates the sticky flags)."""
        out = self.task.rule(**self.contact_facts(), **self.flags)
        if not self.task.sticky:
            return out
        stage, *flags = out
        self.flags = dict(zip(self.task.sticky, flags))
        return stage

    # -- state -----------------------------------------------------------------------------------
    def action_to_ctrl(self, a: np.ndarray) -> np.ndarray:
        u = np.array(a, dtype=np.float64)
        u[_GRIPPERS] = gripper_to_ctrl(u[_GRIPPERS])
        return u

    def get_state(self) -> np.ndarray:
        """The 21-D joint state."""
        q = self.data.qpos
        s = np.empty(21)
        for side in SIDES:
            s[ARM[side]] = q[self.arm_qadr[side]]
            s[GRIPPER[side]] = finger_to_gripper(q[self._gripper_state_qadr[side]])
        s[CAMERA] = q[self.camera_qadr]
        return s

    def place_body(self, joint: str, x: float, y: float, z: float = 0.0) -> None:
        """Put the free body of ``joint`` at (x, y, z), upright; kinematics follow at the next
        ``mj_forward`` (reset and :meth:`set_state` run one)."""
        check_vector((x, y, z), 3, f"{joint} position", self.task_name)
        a = self.model.joint(joint).qposadr[0]
        self.data.qpos[a : a + 7] = [x, y, z, 1, 0, 0, 0]

    # -- MujocoEnv -------------------------------------------------------------------------------
    def reset_model(self) -> None:
        d = self.data
        for side, pose in (("left", mdl.LEFT_POSE), ("right", mdl.RIGHT_POSE)):
            d.qpos[self.arm_qadr[side]] = pose
            d.qpos[self.finger_qadr[side]] = mdl.GRIPPER_CTRL[1]
        d.qpos[self.camera_qadr] = mdl.MIDDLE_POSE
        self._prev_action = rest_action()
        d.ctrl[:] = self.action_to_ctrl(self._prev_action)
        self.flags = {f: False for f in self.task.sticky}
        for p in self.task.placements:
            x, y, z = p.draw(self.np_random)
            for joint in p.joints:
                self.place_body(joint, x, y, z)

    def observe(self) -> dict[str, Any]:
        obs: dict[str, Any] = self.pixels_obs()
        obs["agent_pos"] = self.get_state().astype(np.float32)
        obs["environment_state"] = self.data.qpos[self.object_qadr].astype(np.float32)
        return obs

    def evaluate(self) -> dict[str, Any]:
        self.stage = self.compute_stage()
        return {
            "is_success": bool(self.stage == self.task.max_stage),
            "stage": int(self.stage),
            "max_reward": int(self.task.max_stage),
            "object_fell": bool(np.any(self.data.qpos[self._object_z_qadr] < FALLEN_Z)),
        }

    def step(self, action):
        a = np.clip(self.checked_action(action), self._act_lo, self._act_hi)
        prev = self._prev_action
        for k in range(1, self.n_ctrl + 1):  # the target moves linearly over the control ticks
            self.do_simulation(self.action_to_ctrl(prev + (a - prev) * (k / self.n_ctrl)))
        self._prev_action = a
        info = self.evaluate()
        return self.step_result(float(self.stage), info["is_success"] or info["object_fell"], info)


class CubeTransferEnv(AVAlohaEnv):
    """The right arm picks up the red cube and hands it over to the left arm."""

    task = tasks.CUBE_TRANSFER


class ThreadNeedleEnv(AVAlohaEnv):
    """The right arm threads the needle through the hole in the wall; the left pulls it out."""

    task = tasks.THREAD_NEEDLE


class SlotInsertionEnv(AVAlohaEnv):
    """Both arms pick up the stick and insert it into the slot."""

    task = tasks.SLOT_INSERTION


class HookPackageEnv(AVAlohaEnv):
    """Both arms lift the package and hang its handle on the hook in the wall."""

    task = tasks.HOOK_PACKAGE


class PourTestTubeEnv(AVAlohaEnv):
    """The right arm lifts tube 1 holding a ball, the left tube 2; pour the ball into tube 2."""

    task = tasks.POUR_TEST_TUBE
