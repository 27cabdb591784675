"""Scripted experts for Can and Square: waypoint following with the OSC delta-pose action.

Both read privileged simulator state (object poses, end-effector pose) from the unwrapped
environment and turn a small finite-state plan into 7-D actions: a proportional law on the
end-effector position error (in units of the controller's 0.05 m scale) and on the orientation
error (axis-angle, in units of 0.5 rad), plus the gripper command.
"""

from __future__ import annotations

import numpy as np

from vita_bench.envs.expert import Expert
from vita_bench.envs.rotations import pointing_down, rotvec

POS_SCALE = 0.05  # metres per unit action (OSC output_max)
ROT_SCALE = 0.5  # radians per unit action


def _wrap(a: float, period: float) -> float:
    """``a`` wrapped into [-period/2, period/2)."""
    return (a + period / 2.0) % period - period / 2.0


class _OSCExpert(Expert):
    """Shared machinery: pose servoing and a phase counter."""

    pos_gain = 3.0
    rot_gain = 1.0
    max_pos_action = 1.0

    def reset(self, obs: dict, info: dict) -> None:
        env = self.env.robosuite_env
        self._eef_site = env.robots[0].eef_site_id["right"]
        self.phase = 0
        self.t_phase = 0
        self._R0 = self._eef_R().copy()  # gripper pointing down, as after robosuite's reset
        self._prev_eef = self._eef_pos()

    # -- state -------------------------------------------------------------------------------
    def _eef_pos(self) -> np.ndarray:
        return np.array(self.env.sim.data.site_xpos[self._eef_site])

    def _eef_R(self) -> np.ndarray:
        return np.array(self.env.sim.data.site_xmat[self._eef_site]).reshape(3, 3)

    def _eef_speed(self) -> float:
        """End-effector displacement since the previous call (metres per step)."""
        eef = self._eef_pos()
        speed = float(np.linalg.norm(eef - self._prev_eef))
        self._prev_eef = eef
        return speed

    def _next(self) -> None:
        self.phase += 1
        self.t_phase = 0

    # -- action ------------------------------------------------------------------------------
    def _servo(self, target_pos: np.ndarray, target_R: np.ndarray, gripper: float, max_pos=None):
        max_pos = self.max_pos_action if max_pos is None else max_pos
        dp = (np.asarray(target_pos) - self._eef_pos()) / POS_SCALE * self.pos_gain
        n = np.abs(dp).max()
        if n > max_pos:  # scale (keeping the direction) so that every axis is within the limit
            dp *= max_pos / n
        dr = rotvec(target_R @ self._eef_R().T) / ROT_SCALE * self.rot_gain
        dr = np.clip(dr, -1.0, 1.0)
        return np.concatenate([dp, dr, [gripper]]).astype(np.float32)


class CanExpert(_OSCExpert):
    """Grasp the can from above, carry it over its bin, lower it in and release."""

    def reset(self, obs: dict, info: dict) -> None:
        super().reset(obs, info)
        env = self.env.robosuite_env
        self._can_body = env.obj_body_id[env.obj_to_use]
        # the can's quadrant of the goal bin; its far corner is at the edge of the Panda's reach,
        # so aim a little toward the middle of the bin (still well inside the quadrant)
        quadrant = np.array(env.target_bin_placements[env.object_id])[:2]
        goal = quadrant + 0.35 * (np.array(env.bin2_pos[:2]) - quadrant)
        self._goal_xy = goal + self.rng.uniform(-0.01, 0.01, size=2)
        self._bin_z = float(env.bin2_pos[2])
        self._grasp_dz = self.rng.uniform(-0.005, 0.01)
        self._close_steps = int(self.rng.integers(8, 13))

    def _can_pos(self) -> np.ndarray:
        return np.array(self.env.sim.data.body_xpos[self._can_body])

    def act(self, obs: dict, info: dict) -> np.ndarray:
        self.t_phase += 1
        speed = self._eef_speed()
        eef, can, R = self._eef_pos(), self._can_pos(), self._R0
        open_, close = -1.0, 1.0
        carry_z = self._bin_z + 0.25
        if self.phase == 0:  # above the can
            target = np.array([can[0], can[1], can[2] + 0.10])
            xy_err, z_err = np.linalg.norm(target[:2] - eef[:2]), abs(target[2] - eef[2])
            # settled (not still swinging) above the can: the open fingers clear it by ~7 mm
            if (xy_err < 0.006 and z_err < 0.02 and speed < 0.002) or self.t_phase > 60:
                self._next()
            return self._servo(target, R, open_)
        if self.phase == 1:  # straight down around the can
            target = np.array([can[0], can[1], can[2] + self._grasp_dz])
            if np.linalg.norm(target - eef) < 0.012 or self.t_phase > 30:
                self._next()
            return self._servo(target, R, open_, max_pos=0.6)
        if self.phase == 2:  # close the fingers
            target = np.array([can[0], can[1], can[2] + self._grasp_dz])
            if self.t_phase >= self._close_steps:
                self._next()
            return self._servo(target, R, close)
        if self.phase == 3:  # lift
            if eef[2] - can[2] > 0.05:  # the can stayed behind: open and try again
                self.phase, self.t_phase = 8, 0
                return self._servo(eef, R, open_)
            target = np.array([eef[0], eef[1], carry_z])
            if eef[2] > carry_z - 0.03 or self.t_phase > 40:
                self._next()
            return self._servo(target, R, close)
        if self.phase == 4:  # carry over the goal bin
            # servo the can (not the hand) over the goal point
            offset = eef[:2] - can[:2]
            target = np.array([*(self._goal_xy + offset), carry_z])
            if np.linalg.norm(target[:2] - eef[:2]) < 0.015 or self.t_phase > 80:
                self._next()
            return self._servo(target, R, close)
        if self.phase == 5:  # lower into the bin
            offset = eef[:2] - can[:2]
            target = np.array([*(self._goal_xy + offset), self._bin_z + 0.12])
            if abs(target[2] - eef[2]) < 0.01 or self.t_phase > 40:
                self._next()
            return self._servo(target, R, close)
        if self.phase == 6:  # release
            if self.t_phase >= 6:
                self._next()
            return self._servo(eef, R, open_)
        if self.phase == 8:  # failed grasp: open, back up, start over
            target = np.array([eef[0], eef[1], can[2] + 0.12])
            if self.t_phase > 8:
                self.phase, self.t_phase = 0, 0
            return self._servo(target, R, open_)
        # retreat upwards, away from the can
        target = np.array([eef[0], eef[1], self._bin_z + 0.35])
        return self._servo(target, R, open_)


class SquareExpert(_OSCExpert):
    """Grasp the square nut by its handle, carry it over the square peg, align its yaw, drop it.

    The nut's pose is servoed directly once it is in the hand (the offset hand -> nut centre is
    re-read every step), so the small slip of the grasp does not matter.
    """

    def reset(self, obs: dict, info: dict) -> None:
        super().reset(obs, info)
        env = self.env.robosuite_env
        nut = env.nuts[env.nut_id]
        self._nut_body = env.obj_body_id[nut.name]
        self._handle_site = env.sim.model.site_name2id(nut.important_sites["handle"])
        self._peg = np.array(env.sim.data.body_xpos[env.peg1_body_id])
        self._table_z = float(env.table_offset[2])
        # along the handle, outward of its centre: the open fingers must clear the nut's ring
        self._grasp_dx = self.rng.uniform(0.006, 0.012)
        self._close_steps = int(self.rng.integers(12, 16))
        self._carry_z = self._peg[2] + 0.17 + self.rng.uniform(0.0, 0.02)
        self._psi = None
        self._yaw_goal = None

    def _nut(self):
        d = self.env.sim.data
        return np.array(d.body_xpos[self._nut_body]), np.array(d.body_xmat[self._nut_body]).reshape(3, 3)

    def _gripper_yaw(self) -> float:
        x = self._eef_R()[:, 0]
        return float(np.arctan2(x[1], x[0]))

    def act(self, obs: dict, info: dict) -> np.ndarray:
        self.t_phase += 1
        speed = self._eef_speed()
        eef = self._eef_pos()
        nut, nut_R = self._nut()
        nut_yaw = float(np.arctan2(nut_R[1, 0], nut_R[0, 0]))
        handle = np.array(self.env.sim.data.site_xpos[self._handle_site])
        open_, close = -1.0, 1.0
        if self._psi is None:
            # fingers close across the handle, i.e. along the nut's y axis; of the two choices
            # pick the one nearer the current gripper yaw
            psi = nut_yaw + np.pi / 2
            g = self._gripper_yaw()
            psi = g + _wrap(psi - g, np.pi)
            self._psi = psi
        grasp = handle + nut_R[:, 0] * self._grasp_dx
        grasp[2] = max(grasp[2] + 0.002, self._table_z + 0.008)
        if self.phase == 0:  # above the handle, fingers turned across it
            target = np.array([grasp[0], grasp[1], grasp[2] + 0.08])
            R = pointing_down(self._psi)
            rot_err = np.linalg.norm(rotvec(R @ self._eef_R().T))
            xy_err, z_err = np.linalg.norm(target[:2] - eef[:2]), abs(target[2] - eef[2])
            settled = speed < 0.002
            if (xy_err < 0.004 and z_err < 0.015 and rot_err < 0.06 and settled) or self.t_phase > 80:
                self._next()
            return self._servo(target, R, open_)
        if self.phase == 1:  # down around the handle
            target = grasp
            if np.linalg.norm(target - eef) < 0.005 or self.t_phase > 30:
                self._next()
            return self._servo(target, pointing_down(self._psi), open_, max_pos=0.6)
        if self.phase == 2:  # close
            target = grasp
            if self.t_phase >= self._close_steps:
                self._next()
                self._grip_R = self._eef_R()
            return self._servo(target, pointing_down(self._psi), close)
        # nut in hand: servo the nut centre, rotating the hand to square the nut with the peg
        if self._yaw_goal is None:
            # square the nut with the peg (yaw a multiple of 90 deg) by the smallest turn that
            # does not leave the handle pointing away from the robot (out of the arm's reach)
            base = nut_yaw + _wrap(-nut_yaw, np.pi / 2)
            cands = [base + k * np.pi / 2 for k in (-2, -1, 0, 1, 2)]
            cands = [c for c in cands if np.cos(c) < 0.5]
            self._yaw_goal = min(cands, key=lambda c: abs(c - nut_yaw))
        dyaw = _wrap(self._yaw_goal - nut_yaw, 2 * np.pi)
        # turn slowly: a fast wrist turn swings the nut about the handle in the fingers
        R = pointing_down(self._gripper_yaw() + np.clip(dyaw, -0.12, 0.12))
        offset = eef - nut  # hand relative to nut centre
        if self.phase == 3:  # lift above the peg, not turning yet
            target = np.array([eef[0], eef[1], self._carry_z])
            if eef[2] > self._carry_z - 0.03 or self.t_phase > 40:
                self._next()
            return self._servo(target, pointing_down(self._psi), close, max_pos=0.7)
        if self.phase == 4:  # nut centre over the peg, squared
            target = np.array([*(self._peg[:2] + offset[:2]), self._carry_z])
            xy_err = np.linalg.norm(self._peg[:2] - nut[:2])
            if (xy_err < 0.004 and abs(dyaw) < 0.05) or self.t_phase > 120:
                self._next()
            return self._servo(target, R, close)
        if self.phase == 5:  # lower onto the peg
            target = np.array([*(self._peg[:2] + offset[:2]), eef[2] - 0.02])
            if nut[2] < self._table_z + 0.04 or self.t_phase > 80:
                self._next()
            return self._servo(target, R, close, max_pos=0.5)
        if self.phase == 6:  # release
            if self.t_phase == 1:
                self._release_R = self._eef_R()
            if self.t_phase >= 6:
                self._next()
            return self._servo(eef, self._release_R, open_)
        target = np.array([eef[0], eef[1], self._carry_z])  # retreat upwards
        return self._servo(target, self._release_R, open_)
