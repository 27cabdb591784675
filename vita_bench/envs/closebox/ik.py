"""Damped-least-squares inverse kinematics on a MuJoCo site (``mj_jacSite``)."""

from __future__ import annotations

import mujoco
import numpy as np


def rotvec(R: np.ndarray) -> np.ndarray:
    """Axis-angle vector of a rotation matrix."""
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R).ravel())
    v = np.zeros(3)
    mujoco.mju_quat2Vel(v, q, 1.0)
    return v


class SiteIK:
    """Position + orientation IK of one site over the first ``n_dof`` (hinge) joints.

    Works on its own :class:`mujoco.MjData`, so solving never disturbs the simulation.
    """

    def __init__(self, model: mujoco.MjModel, site: str, n_dof: int = 7, damping: float = 0.05):
        self.model = model
        self.data = mujoco.MjData(model)
        self.site = model.site(site).id
        self.n = n_dof
        self.damping = damping
        self.lo = model.jnt_range[:n_dof, 0].copy()
        self.hi = model.jnt_range[:n_dof, 1].copy()
        self._jp = np.zeros((3, model.nv))
        self._jr = np.zeros((3, model.nv))

    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Site position and rotation matrix at arm configuration ``q``."""
        self.data.qpos[: self.n] = q
        mujoco.mj_kinematics(self.model, self.data)
        return self.data.site_xpos[self.site].copy(), self.data.site_xmat[self.site].reshape(3, 3).copy()

    def solve(
        self,
        q0: np.ndarray,
        pos: np.ndarray,
        R: np.ndarray | None = None,
        iters: int = 20,
        rot_weight: float = 0.3,
        max_dq: float = 0.2,
        tol: float = 1e-4,
        posture: np.ndarray | None = None,
        posture_gain: float = 0.02,
    ) -> np.ndarray:
        """Joint positions that bring the site to ``pos`` (and orientation ``R`` if given)."""
        q = np.array(q0, dtype=float)
        m, d, n = self.model, self.data, self.n
        for _ in range(iters):
            d.qpos[:n] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            err_p = pos - d.site_xpos[self.site]
            mujoco.mj_jacSite(m, d, self._jp, self._jr, self.site)
            if R is None:
                J, err = self._jp[:, :n], err_p
            else:
                err_r = rotvec(R @ d.site_xmat[self.site].reshape(3, 3).T) * rot_weight
                J = np.vstack([self._jp[:, :n], self._jr[:, :n] * rot_weight])
                err = np.concatenate([err_p, err_r])
            if np.linalg.norm(err) < tol:
                break
            JJt = J @ J.T + (self.damping**2) * np.eye(J.shape[0])
            dq = J.T @ np.linalg.solve(JJt, err)
            if posture is not None:  # null-space pull toward a comfortable posture
                N = np.eye(n) - np.linalg.pinv(J) @ J
                dq += N @ ((posture - q) * posture_gain)
            scale = np.abs(dq).max() / max_dq
            if scale > 1:
                dq /= scale
            q = np.clip(q + dq, self.lo, self.hi)
        return q
