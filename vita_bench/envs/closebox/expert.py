"""Scripted CloseBox expert: IK to the lid's flap edge, then sweep the lid shut about its hinge.

Cartesian waypoints for the fingertips (gripper closed, pointing down, fingers along the hinge)
are turned into joint targets by damped-least-squares IK (``mj_jacSite`` on the Panda's
``end_effector`` site). The sweep follows the arc of the lid's free edge, staying a little
ahead of the lid (on its top face) so the fingertips push it closed, and ends pressing the lid
down onto the box.
"""

from __future__ import annotations

import numpy as np

from vita_bench.envs.closebox.env import SUCCESS_ANGLE
from vita_bench.envs.closebox.scene import ARM_JOINTS, LID_HALF_THICK, LID_LENGTH
from vita_bench.envs.expert import Expert
from vita_bench.envs.ik import SiteIK
from vita_bench.envs.rotations import pointing_down

TIP = 0.048  # fingertips below the end_effector site (m)
FINGER_RADIUS = 0.011
IK_DAMPING = 0.03


class CloseBoxExpert(Expert):
    def __init__(self, env, rng):
        super().__init__(env, rng)
        self.ik = SiteIK(env.model, ARM_JOINTS, "end_effector")
        self._lid = env.model.body("lid").id

    def reset(self, obs: dict, info: dict) -> None:
        env = self.env
        self.q = np.array(obs["agent_pos"][:7], dtype=float)
        self.R = pointing_down(env.box_yaw)
        self.phase = 0
        self.t = 0
        self.r = LID_LENGTH - self.rng.uniform(0.02, 0.045)  # push this far from the hinge
        self.speed = self.rng.uniform(0.012, 0.018)  # m per step in free motion
        self.sweep_rate = self.rng.uniform(0.045, 0.07)  # rad per step while sweeping
        self.standoff = self.rng.uniform(0.06, 0.08)
        self.theta_cmd = env.lid_angle
        self.tip = self._tip_now()  # the commanded fingertip point, moved along the waypoints

    # -- geometry --------------------------------------------------------------------------
    def _frames(self, theta: float):
        d = self.env.data
        H = d.xpos[self._lid].copy()
        box_R = d.xmat[self.env.model.body("box").id].reshape(3, 3)
        d0, n0 = box_R[:, 0], box_R[:, 2]
        dirn = np.cos(theta) * d0 + np.sin(theta) * n0
        normal = -np.sin(theta) * d0 + np.cos(theta) * n0
        return H, dirn, normal

    def _contact_point(self, theta: float, offset: float) -> np.ndarray:
        H, dirn, normal = self._frames(theta)
        return H + self.r * dirn + offset * normal

    def _tip_now(self) -> np.ndarray:
        pos, R = self.ik.fk(self.q)
        return pos + TIP * R[:, 2]

    def _goto(self, tip_target: np.ndarray, speed: float) -> float:
        """Move the commanded fingertip point toward ``tip_target``; returns the distance left."""
        delta = tip_target - self.tip
        dist = float(np.linalg.norm(delta))
        if dist > speed:
            delta *= speed / dist
        self.tip = self.tip + delta
        site = self.tip - TIP * self.R[:, 2]
        self.q = self.ik.solve_dls(self.q, site, self.R, damping=IK_DAMPING, iters=15)
        return dist

    def act(self, obs: dict, info: dict) -> np.ndarray:
        env = self.env
        self.t += 1
        th = env.lid_angle
        touch = LID_HALF_THICK + FINGER_RADIUS
        if self.phase == 0:  # in front of the lid's top face, near its free edge
            target = self._contact_point(th, touch + self.standoff)
            if self._goto(target, self.speed) < 0.005 or self.t > 60:
                self.phase, self.t = 1, 0
        elif self.phase == 1:  # move in until touching
            target = self._contact_point(th, touch - 0.004)
            if self._goto(target, 0.01) < 0.003 or self.t > 20:
                self.phase, self.t = 2, 0
                self.theta_cmd = th
        elif self.phase == 2:  # sweep the arc, keeping just ahead of the lid
            self.theta_cmd = max(self.theta_cmd - self.sweep_rate, th - 0.3, -0.12)
            target = self._contact_point(self.theta_cmd, touch - 0.004)
            self._goto(target, 0.03)
            if th < SUCCESS_ANGLE * 0.5:
                self.phase, self.t = 3, 0
        else:  # press down, then hold
            target = self._contact_point(-0.05, touch - 0.006)
            self._goto(target, 0.01)
        q = np.clip(self.q, env.action_space.low[:7], env.action_space.high[:7])
        return np.concatenate([q, [0.0, 0.0]]).astype(np.float32)
