"""Inverse kinematics of a MuJoCo site over a chain of hinge joints (``mj_jacSite``).

One class, two solvers, because the two experts that use it need different behaviour:

- :meth:`SiteIK.solve` (AV-ALOHA): joint-space damped least squares, regularised toward a rest
  posture on chosen joints for the first iterations (keeps forearm roll / wrist rotate sane near
  the wrist singularity), with joints that hit a limit frozen (a basic active set), then a few
  plain iterations to polish.
- :meth:`SiteIK.solve_dls` (CloseBox): task-space damped least squares with a step limit and an
  optional null-space pull toward a posture.

Both work on their own :class:`mujoco.MjData`, so solving never disturbs the simulation.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from vita_bench.envs.rotations import cross3, rotvec


def orientation_error(R: np.ndarray, Rd: np.ndarray) -> np.ndarray:
    """1/2 sum_k (c_k x d_k) over the columns of the current / desired rotation."""
    return 0.5 * (cross3(R[:, 0], Rd[:, 0]) + cross3(R[:, 1], Rd[:, 1]) + cross3(R[:, 2], Rd[:, 2]))


def _spd_solve(H: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve a small symmetric positive-definite system (MuJoCo's dense Cholesky: LAPACK's call
    overhead dominates at this size, and multithreaded BLAS stalls on a busy machine)."""
    Hc = np.array(H, dtype=np.float64, order="C")
    mujoco.mju_cholFactor(Hc, 0.0)
    x = np.zeros(len(b))
    mujoco.mju_cholSolve(x, Hc, np.ascontiguousarray(b, dtype=np.float64))
    return x


class SiteIK:
    """Position + orientation IK of the site ``site`` over the hinge ``joints``."""

    def __init__(self, model: mujoco.MjModel, joints: Sequence[str], site: str):
        self.model = model
        self.data = mujoco.MjData(model)
        self.qadr = np.array([model.joint(j).qposadr[0] for j in joints])
        self.dadr = np.array([model.joint(j).dofadr[0] for j in joints])
        self.lo = np.array([model.joint(j).range[0] for j in joints])
        self.hi = np.array([model.joint(j).range[1] for j in joints])
        self.site = model.site(site).id
        self._jp = np.zeros((3, model.nv))
        self._jr = np.zeros((3, model.nv))

    def fk(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Site position and rotation matrix at joint positions ``q``."""
        self.data.qpos[self.qadr] = q
        mujoco.mj_kinematics(self.model, self.data)
        return self.data.site_xpos[self.site].copy(), self.data.site_xmat[self.site].reshape(3, 3).copy()

    def _pose_at(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Site position and rotation at ``q``, ready for :meth:`_jacobian`."""
        m, d = self.model, self.data
        d.qpos[self.qadr] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        return d.site_xpos[self.site], d.site_xmat[self.site].reshape(3, 3)

    def _jacobian(self) -> tuple[np.ndarray, np.ndarray]:
        """Translational and rotational site Jacobians over the chain's joints."""
        mujoco.mj_jacSite(self.model, self.data, self._jp, self._jr, self.site)
        return self._jp[:, self.dadr], self._jr[:, self.dadr]

    def solve(
        self,
        q0: np.ndarray,
        pos: np.ndarray,
        R: np.ndarray,
        *,
        rest: Sequence[float],
        reg: Sequence[float],
        damping: float = 1e-2,
        rot_weight: float = 0.3,
        iters: int = 40,
        tol: tuple[float, float] = (2e-4, 2e-3),
        polish: int = 10,
    ) -> np.ndarray:
        """Joints near ``q0`` that put the site at (pos, R): ``iters`` iterations pulled toward
        ``rest`` with per-joint weights ``reg``, then up to ``polish`` plain ones."""
        rest, reg_w = np.asarray(rest, float), np.asarray(reg, float)
        lam2 = damping**2
        q = np.array(q0, float)
        n = len(q)
        free = np.ones(n, bool)  # joints not held at a limit
        for it in range(iters + polish):
            p, Rc = self._pose_at(q)
            ep = pos - p
            er = orientation_error(Rc, R)
            done = np.linalg.norm(ep) < tol[0] and np.linalg.norm(er) < tol[1]
            if done and it >= iters:
                break
            if done:
                continue
            Jp, Jr = self._jacobian()
            J = np.vstack([Jp, rot_weight * Jr]) * free
            e = np.concatenate([ep, rot_weight * er])
            sc = 1.0 / max(1.0, np.linalg.norm(e) / 0.05)  # keep steps in the linear range
            w = (reg_w if it < iters else 0.0 * reg_w) * free
            H = J.T @ J + lam2 * np.eye(n) + np.diag(w)
            dq = _spd_solve(H, J.T @ (sc * e) + w * (rest - q))
            qn = q + dq
            free &= ~(((qn <= self.lo) & (dq < 0)) | ((qn >= self.hi) & (dq > 0)))
            q = np.clip(qn, self.lo, self.hi)
        return q

    def solve_dls(
        self,
        q0: np.ndarray,
        pos: np.ndarray,
        R: np.ndarray | None = None,
        *,
        damping: float = 0.05,
        iters: int = 20,
        rot_weight: float = 0.3,
        max_dq: float = 0.2,
        tol: float = 1e-4,
        posture: np.ndarray | None = None,
        posture_gain: float = 0.02,
    ) -> np.ndarray:
        """Joints that bring the site to ``pos`` (and orientation ``R`` if given)."""
        q = np.array(q0, dtype=float)
        n = len(q)
        for _ in range(iters):
            p, Rc = self._pose_at(q)
            err_p = pos - p
            Jp, Jr = self._jacobian()
            if R is None:
                J, err = Jp, err_p
            else:
                err_r = rotvec(R @ Rc.T) * rot_weight
                J = np.vstack([Jp, Jr * rot_weight])
                err = np.concatenate([err_p, err_r])
            if np.linalg.norm(err) < tol:
                break
            JJt = J @ J.T + (damping**2) * np.eye(J.shape[0])
            dq = J.T @ np.linalg.solve(JJt, err)
            if posture is not None:  # null-space pull toward a comfortable posture
                N = np.eye(n) - np.linalg.pinv(J) @ J
                dq += N @ ((posture - q) * posture_gain)
            scale = np.abs(dq).max() / max_dq
            if scale > 1:
                dq /= scale
            q = np.clip(q + dq, self.lo, self.hi)
        return q
