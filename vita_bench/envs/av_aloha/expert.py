"""Scripted experts of the AV-ALOHA tasks: IK-based waypoint scripts with an active camera.

Each expert plans TCP waypoints (``{side}_gripper`` site) from the privileged object state and
turns them into joint targets with damped-least-squares IK on the site Jacobian
(``mujoco.mj_jacSite``), plus a gravity feed-forward so that the position servos reach where they
are sent.  The camera arm is driven by the same IK to look at the current working point.  The
plans are generators: ``yield`` ends one environment step, so closed-loop corrections are plain
code.  Waypoint timing and small offsets are drawn from ``self.rng`` once per episode.
"""

from __future__ import annotations

from collections.abc import Iterator

import mujoco
import numpy as np

from vita_bench.envs.av_aloha import model as mdl
from vita_bench.envs.av_aloha.env import ARM, CAMERA, GRIPPER
from vita_bench.envs.expert import Expert
from vita_bench.envs.ik import SiteIK
from vita_bench.envs.rotations import look_at, mat2quat, quat2mat, rot_x, rot_y, slerp

# Top-down TCP orientations (columns = site x, y, z in the world); fingers close along world y.
TOP_DOWN = {
    "right": np.array([[0, 0, -1], [0, -1, 0], [-1, 0, 0]], float).T,
    "left": np.array([[0, 0, -1], [0, 1, 0], [1, 0, 0]], float).T,
}
HORIZONTAL_LEFT = np.eye(3)  # left gripper pointing along +x, fingers along y
HORIZONTAL_RIGHT = np.diag([-1.0, -1.0, 1.0])  # right gripper pointing along -x


# IK settings: the arms are pulled toward the rest pose on forearm roll and wrist rotate only
ARM_IK = dict(rest=mdl.LEFT_POSE, reg=(0, 0, 0, 2e-3, 0, 2e-3))
CAMERA_IK = dict(rest=mdl.MIDDLE_POSE, damping=3e-2, reg=(2e-3, 1e-3, 1e-3, 2e-3, 1e-3, 2e-3, 1e-3), rot_weight=0.5)


class AVAlohaExpert(Expert):
    """Shared machinery: commanded TCP poses, camera focus, IK, gravity feed-forward."""

    # camera offset from the focus point (world) and its jitter
    CAM_OFFSET = np.array([0.0, -0.26, 0.30])

    def __init__(self, env, rng):
        super().__init__(env, rng)
        m = env.model
        self.m = m
        self.ik = {s: SiteIK(m, [f"{s}_{j}" for j in mdl.ARM_JOINT_NAMES], f"{s}_gripper") for s in ("left", "right")}
        self.cam_ik = SiteIK(m, [f"middle_{j}" for j in mdl.CAM_JOINT_NAMES], "middle_zed_camera_center")
        # fixed rotation between the left ZED camera frame and the IK site
        d = mujoco.MjData(m)
        mujoco.mj_kinematics(m, d)
        mujoco.mj_camlight(m, d)  # camera frames are computed here, not in mj_kinematics
        Rc = d.cam("zed_cam_left").xmat.reshape(3, 3)
        Rs = d.site("middle_zed_camera_center").xmat.reshape(3, 3)
        self._cam_to_site = Rc.T @ Rs
        self._bias = mujoco.MjData(m)
        self._res = np.zeros(m.nv)
        self._kp = m.actuator_gainprm[:, 0].copy()
        self._arm_dadr = np.array(
            [m.joint(f"{s}_{j}").dofadr[0] for s in ("left", "right") for j in mdl.ARM_JOINT_NAMES]
            + [m.joint(f"middle_{j}").dofadr[0] for j in mdl.CAM_JOINT_NAMES]
        )
        self._arm_qadr = np.array(
            [m.joint(f"{s}_{j}").qposadr[0] for s in ("left", "right") for j in mdl.ARM_JOINT_NAMES]
            + [m.joint(f"middle_{j}").qposadr[0] for j in mdl.CAM_JOINT_NAMES]
        )
        self._act_idx = np.r_[ARM["left"], ARM["right"], CAMERA]  # the 19 joint targets

    # -- state helpers ----------------------------------------------------------------------
    def geom_pos(self, name):
        return self.env.data.geom(name).xpos.copy()

    def geom_mat(self, name):
        return self.env.data.geom(name).xmat.reshape(3, 3).copy()

    def site_pos(self, name):
        return self.env.data.site(name).xpos.copy()

    def u(self, lo, hi):
        return float(self.rng.uniform(lo, hi))

    def steps(self, n):
        """A randomized duration around ``n`` steps."""
        return max(1, int(round(n * self.rng.uniform(0.85, 1.2))))

    # -- episode ------------------------------------------------------------------------------
    def reset(self, obs, info):
        self.q = {"left": np.array(mdl.LEFT_POSE), "right": np.array(mdl.RIGHT_POSE)}
        self.qcam = np.array(mdl.MIDDLE_POSE)
        self.pose = {s: self.ik[s].fk(self.q[s]) for s in ("left", "right")}
        self.grip = {"left": 1.0, "right": 1.0}
        self.focus = np.array([0.0, 0.1, 0.05])
        self.cam_offset = self.CAM_OFFSET + self.rng.uniform(-0.02, 0.02, 3)
        self._plan = self.plan()

    def plan(self) -> Iterator[None]:
        raise NotImplementedError
        yield

    def move(self, n, left=None, right=None, focus=None, gl=None, gr=None):
        """Interpolate the commanded TCP poses (and camera focus) to new targets over ``n`` steps."""
        if gl is not None:
            self.grip["left"] = gl
        if gr is not None:
            self.grip["right"] = gr
        start = dict(self.pose)
        f0 = self.focus.copy()
        goals = {"left": left, "right": right}
        for k in range(1, n + 1):
            t = k / n
            t = t * t * (3 - 2 * t)
            for s, g in goals.items():
                if g is None:
                    continue
                p0, R0 = start[s]
                p1, R1 = g
                q = slerp(mat2quat(R0), mat2quat(R1), t)
                self.pose[s] = (p0 + t * (np.asarray(p1) - p0), quat2mat(q))
            if focus is not None:
                self.focus = f0 + t * (np.asarray(focus) - f0)
            yield

    def wait(self, n, gl=None, gr=None):
        yield from self.move(n, gl=gl, gr=gr)

    def act(self, obs, info):
        try:
            next(self._plan)
        except StopIteration:
            pass
        for s in ("left", "right"):
            p, R = self.pose[s]
            self.q[s] = self.ik[s].solve(self.q[s], p, R, **ARM_IK)
        c = self.focus + self.cam_offset
        Rs = look_at(c, self.focus) @ self._cam_to_site
        self.qcam = self.cam_ik.solve(self.qcam, c, Rs, iters=20, tol=(2e-3, 1e-2), polish=0, **CAMERA_IK)
        qa = np.concatenate([self.q["left"], self.q["right"], self.qcam])
        a = np.empty(21)
        a[self._act_idx] = qa + self._gravity_ff(qa)
        a[GRIPPER["left"]], a[GRIPPER["right"]] = self.grip["left"], self.grip["right"]
        lo, hi = self.env.action_space.low, self.env.action_space.high
        return np.clip(a, lo, hi).astype(np.float32)

    def _gravity_ff(self, qa):
        d = self._bias
        d.qpos[:] = self.env.data.qpos
        d.qpos[self._arm_qadr] = qa
        d.qvel[:] = 0
        mujoco.mj_kinematics(self.m, d)
        mujoco.mj_comPos(self.m, d)
        mujoco.mj_rne(self.m, d, 0, self._res)
        return self._res[self._arm_dadr] / self._kp[self._act_idx]


class CubeTransferExpert(AVAlohaExpert):
    """Right arm picks the cube top-down, lifts it; the left arm takes it horizontally."""

    LEFT_RETRACT = (np.array([-0.22, 0.03, 0.28]), HORIZONTAL_LEFT)

    def plan(self):
        u, S = self.u, self.steps
        cube = self.geom_pos("cube")
        td = TOP_DOWN["right"]
        above = cube + [0, 0, 0.10]
        yield from self.move(S(10), left=self.LEFT_RETRACT, right=(above, td), focus=cube)
        cube = self.geom_pos("cube")
        grasp = cube + [u(-0.003, 0.003), u(-0.003, 0.003), 0.018 + u(-0.002, 0.002)]
        yield from self.move(S(7), right=(grasp, td))
        yield from self.wait(2)
        yield from self.wait(S(4), gr=0.0)
        hand = np.array([u(-0.02, 0.02), u(0.05, 0.10), u(0.18, 0.22)])
        yield from self.move(S(10), right=(hand, td), focus=hand + [0, 0, -0.05])
        yield from self.wait(S(3))
        c = self.geom_pos("cube")
        z = c[2] - 0.006 + u(-0.001, 0.001)
        yield from self.move(S(6), left=(np.array([c[0] - 0.07, c[1], z]), HORIZONTAL_LEFT))
        c = self.geom_pos("cube")
        yield from self.move(S(6), left=(np.array([c[0] - 0.003 + u(-0.002, 0.002), c[1], z]), HORIZONTAL_LEFT))
        yield from self.wait(2)
        yield from self.wait(S(4), gl=0.0)
        yield from self.wait(S(3), gr=1.0)
        p, R = self.pose["right"]
        yield from self.move(S(6), right=(p + [0.0, 0.0, 0.08], R))


class ThreadNeedleExpert(AVAlohaExpert):
    """Right arm grasps the needle's +x end from above, threads it through the hole along -x with
    closed-loop alignment on the measured needle pose; the left arm grasps the protruding end,
    the right lets go and the left pulls the needle out of the wall.  Both grippers lean outward
    (away from the wall) so that their bodies clear each other."""

    LEFT_RETRACT = (np.array([-0.22, 0.03, 0.28]), HORIZONTAL_LEFT)
    GRASP_DX = 0.038  # grasp points: needle centre -/+ GRASP_DX along x

    def needle(self):
        return self.geom_pos("needle")

    def hole(self):
        return self.geom_pos("pin-wall")

    def align(self, target, ns, left=None):
        """Move the right TCP so that the needle centre goes to ``target`` (closed loop: one
        correction per entry of ``ns``, each a move of that many steps)."""
        for k, n in enumerate(ns):
            p, R = self.pose["right"]
            err = np.asarray(target) - self.needle()
            yield from self.move(n, right=(p + err, R), left=left if k == 0 else None)

    def plan(self):
        u, S = self.u, self.steps
        tilt = u(0.25, 0.4)
        td_r = rot_y(tilt) @ TOP_DOWN["right"]
        td_l = rot_y(-tilt) @ TOP_DOWN["left"]
        nd = self.needle()
        gdx = self.GRASP_DX + u(-0.003, 0.003)
        dz = 0.012 + u(-0.001, 0.001)
        yield from self.move(S(8), left=self.LEFT_RETRACT, right=(nd + [gdx, 0, dz + 0.08], td_r), focus=nd)
        nd = self.needle()
        yield from self.move(S(5), right=(nd + [gdx, 0, dz], td_r))
        yield from self.wait(2)
        yield from self.wait(S(3), gr=0.0)
        p, R = self.pose["right"]
        yield from self.move(S(5), right=(p + [0, 0, 0.07], R))
        # carry the needle in front of the hole (centre 9.5 cm to the +x side of the hole)
        h = self.hole()
        pre = h + [0.095, 0.0, 0.0]
        yield from self.align(pre + [0, 0, 0.02], [S(8)])
        yield from self.move(1, focus=h)
        yield from self.align(pre, [S(4), 2])
        # thread along -x, re-aligning y/z on the way; meanwhile the left arm comes above
        h = self.hole()
        ldx = -self.GRASP_DX + u(-0.003, 0.003)
        above_l = (h + [ldx, 0.0, dz + 0.08], td_l)
        yield from self.align(h + [0.05, 0.0, 0.0], [S(5)], left=above_l)
        h = self.hole()
        yield from self.align(h + [u(-0.004, 0.0), 0.0, 0.0], [S(6), 2])
        # left grasps the protruding end
        nd = self.needle()
        yield from self.move(S(5), left=(nd + [ldx, 0.0, dz], td_l))
        yield from self.wait(1)
        yield from self.wait(S(3), gl=0.0)
        yield from self.wait(S(3), gr=1.0)
        p, R = self.pose["right"]
        yield from self.move(S(4), right=(p + [0.05, 0.0, 0.06], R))
        # pull out along -x
        p, R = self.pose["left"]
        yield from self.move(S(8), left=(p + [-0.09, 0.0, 0.01], R), focus=self.hole() + [-0.06, 0, 0])


class BimanualExpert(AVAlohaExpert):
    """Helpers for scripts in which both grippers hold one object."""

    def carry(self, obj_pos, target, ns, focus=None):
        """Shift both TCPs so that ``obj_pos()`` goes to ``target`` (one correction per ``ns``)."""
        for k, n in enumerate(ns):
            err = np.asarray(target) - obj_pos()
            pl, Rl = self.pose["left"]
            pr, Rr = self.pose["right"]
            yield from self.move(n, left=(pl + err, Rl), right=(pr + err, Rr), focus=focus if k == 0 else None)


class SlotInsertionExpert(BimanualExpert):
    """Both grippers take the stick near its ends from above, lift it, carry it over the
    channel (closed loop on the stick pose) and lower it in."""

    def stick(self):
        return self.geom_pos("stick")

    def plan(self):
        u, S = self.u, self.steps
        tilt = u(0.25, 0.4)
        td_r = rot_y(tilt) @ TOP_DOWN["right"]
        td_l = rot_y(-tilt) @ TOP_DOWN["left"]
        st = self.stick()
        dx = 0.13 + u(-0.005, 0.005)
        dz = 0.016 + u(-0.002, 0.002)  # TCP above the stick centre (stick top at +0.02)
        yield from self.move(
            S(10), left=(st + [-dx, 0, dz + 0.08], td_l), right=(st + [dx, 0, dz + 0.08], td_r), focus=st
        )
        st = self.stick()
        yield from self.move(S(6), left=(st + [-dx, 0, dz], td_l), right=(st + [dx, 0, dz], td_r))
        yield from self.wait(2)
        yield from self.wait(S(4), gl=0.0, gr=0.0)
        slot = self.geom_pos("pin-slot")
        up = st + [0, 0, 0.08]
        yield from self.carry(self.stick, up, [S(6)])
        above = np.array([slot[0], slot[1], 0.02 + 0.07])
        yield from self.carry(self.stick, above, [S(10), S(4), 2], focus=slot)
        low = np.array([slot[0], slot[1], 0.02 + 0.025])
        yield from self.carry(self.stick, low, [S(5), 3])
        yield from self.carry(self.stick, np.array([slot[0], slot[1], 0.018]), [S(5), 3])


class HookPackageExpert(BimanualExpert):
    """Both grippers pinch the package's side edges horizontally, lift it, bring the handle hole
    in front of the hook tip (on the hook axis) and slide it onto the hook."""

    CAM_OFFSET = np.array([0.0, -0.30, 0.16])  # look at the wall from lower down

    def hole(self):
        return self.geom_pos("pin-package")

    def plan(self):
        u, S = self.u, self.steps
        box = self.geom_pos("package-1")  # package body centre
        hook = self.geom_pos("hook")
        axis = self.env.data.geom("hook").xmat.reshape(3, 3)[:, 2]  # points out of the wall
        if axis[1] > 0:
            axis = -axis
        ex = 0.05 - 0.012 + u(-0.002, 0.002)  # TCP inset from the package's side faces
        z = box[2] + u(-0.005, 0.005)
        L, R = HORIZONTAL_LEFT, HORIZONTAL_RIGHT
        # come down outside the package's side faces, then close in
        yield from self.move(
            S(9), left=(box + [-ex - 0.05, 0, 0.12], L), right=(box + [ex + 0.05, 0, 0.12], R), focus=box
        )
        box = self.geom_pos("package-1")
        box[2] = z
        yield from self.move(S(5), left=(box + [-ex - 0.05, 0, 0], L), right=(box + [ex + 0.05, 0, 0], R))
        yield from self.move(S(5), left=(box + [-ex, 0, 0], L), right=(box + [ex, 0, 0], R))
        yield from self.wait(1)
        yield from self.wait(S(4), gl=0.0, gr=0.0)
        # lift to the height of the approach point, then go in front of the hook tip
        start = hook + axis * (0.1 + 0.045 + u(0.0, 0.01))
        h = self.hole()
        yield from self.carry(self.hole, np.array([h[0], h[1], start[2]]), [S(8)], focus=0.5 * (h + hook))
        yield from self.carry(self.hole, start, [S(8), S(3), 2], focus=hook)
        # slide along the hook toward the wall
        on = hook + axis * (0.065 + u(-0.005, 0.005))
        mid = 0.5 * (start + on)
        yield from self.carry(self.hole, mid, [S(4), 2])
        yield from self.carry(self.hole, on, [S(5), 3])


class PourTestTubeExpert(AVAlohaExpert):
    """Each gripper pinches its tube horizontally at mid-height (right: tube 1 with the ball,
    left: tube 2); the left holds tube 2 upright in the middle, the right brings tube 1 above it
    and turns it upside down about the gripper axis, placed so that the inverted mouth ends right
    above tube 2's mouth; the ball falls along the axis into tube 2."""

    GRIP_H = (0.085, 0.05)  # grip heights above the tube bottom (tube 1, tube 2; 10 cm tall)
    GAP = 0.022  # inverted tube-1 mouth above tube-2 mouth (+ up to 5 mm)
    LEAD = 0.01

    def tube(self, name):
        """(bottom-centre position, axis) of a tube."""
        d = self.env.data.body(name)
        R = d.xmat.reshape(3, 3)
        return d.xpos.copy(), R[:, 2].copy()

    def plan(self):
        u, S = self.u, self.steps
        L, R = HORIZONTAL_LEFT, HORIZONTAL_RIGHT
        b1, _ = self.tube("tube1")
        b2, _ = self.tube("tube2")
        g1 = b1 + [0.003, 0, self.GRIP_H[0] + u(-0.003, 0.0) + 0.005]
        g2 = b2 + [-0.003, 0, self.GRIP_H[1] + u(-0.003, 0.003) + 0.005]
        # the idle grippers start right above the tubes: back off outward first, then go down
        yield from self.move(
            S(7), left=(np.array([g2[0] - 0.08, g2[1], 0.16]), L), right=(np.array([g1[0] + 0.08, g1[1], 0.16]), R),
            focus=0.5 * (b1 + b2),
        )
        yield from self.move(S(5), left=(g2 + [-0.07, 0, 0], L), right=(g1 + [0.07, 0, 0], R))
        yield from self.move(S(5), left=(g2, L), right=(g1, R))
        yield from self.wait(1)
        yield from self.wait(S(4), gl=0.0, gr=0.0)
        # lift both straight up
        pl, _ = self.pose["left"]
        pr, _ = self.pose["right"]
        yield from self.move(S(5), left=(pl + [0, 0, 0.1], L), right=(pr + [0, 0, 0.2], R))
        # tube 2 to the pouring place
        c = np.array([u(-0.02, 0.02), u(-0.02, 0.03), 0.10 + u(0.0, 0.02)])  # tube-2 bottom target
        for n in (S(8), 3):
            b2, _ = self.tube("tube2")
            pl, _ = self.pose["left"]
            yield from self.move(n, left=(pl + (c - b2), L), focus=c + [0, 0, 0.1])
        # tilt tube 1 to just short of horizontal (the ball stays at its bottom) ...
        sign = 1 if self.rng.random() < 0.5 else -1
        R90 = rot_x(sign * (np.pi / 2 - 0.12)) @ R
        Rf = rot_x(sign * (np.pi - 0.005)) @ R
        yield from self.move(S(5), right=(self.pose["right"][0], R90))
        yield from self.wait(1)
        # ... bring it next to tube 2 at the place from which a turn about the TCP puts its mouth
        # right above tube 2's mouth (closed loop on the measured poses) ...
        gap = self.GAP + u(0.0, 0.005)
        for n in (S(8), S(3), 2):
            b1, ax1 = self.tube("tube1")
            b2, ax2 = self.tube("tube2")
            pr, Rc = self.pose["right"]
            mouth_local = Rc.T @ (b1 + 0.1 * ax1 - pr)  # tube-1 mouth in the commanded TCP frame
            # the turn ends slowly, so the ball leaves along an axis still tilted toward the
            # tilt side: aim the mouth a few mm the other way
            lead = -self.LEAD * np.array([0.0, np.sign(ax1[1]), 0.0])
            target_mouth = b2 + 0.1 * ax2 + [0, 0, gap] + lead
            yield from self.move(n, right=(target_mouth - Rf @ mouth_local, R90))
        # ... and turn it upside down in one step (IK pre-solved through the rotation)
        pr, _ = self.pose["right"]
        q = self.q["right"]
        for t in np.linspace(0.2, 1.0, 5):
            Rt = quat2mat(slerp(mat2quat(R90), mat2quat(Rf), t))
            q = self.ik["right"].solve(q, pr, Rt, **ARM_IK)
        self.q["right"] = q
        yield from self.move(1, right=(pr, Rf))
