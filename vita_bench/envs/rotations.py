"""Rotation helpers of the scripted experts (3x3 matrices, MuJoCo's ``w, x, y, z`` quaternions)."""

from __future__ import annotations

import mujoco
import numpy as np


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two 3-vectors (plain arithmetic: ``np.cross`` costs more at this size)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def mat2quat(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R).reshape(9))
    return q


def quat2mat(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of ``q`` (normalised first)."""
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, q / np.linalg.norm(q))
    return R.reshape(3, 3)


def rotvec(R: np.ndarray) -> np.ndarray:
    """Axis-angle vector (axis times angle in radians, angle <= pi) of a rotation matrix."""
    v = np.zeros(3)
    mujoco.mju_quat2Vel(v, mat2quat(R), 1.0)
    return v


def slerp(q0: np.ndarray, q1: np.ndarray, t: float) -> np.ndarray:
    """Spherical interpolation along the shorter arc (linear when the two nearly agree)."""
    d = float(q0 @ q1)
    if d < 0:
        q1, d = -q1, -d
    if d > 0.9995:
        q = q0 + t * (q1 - q0)
        return q / np.linalg.norm(q)
    th = np.arccos(d)
    return (np.sin((1 - t) * th) * q0 + np.sin(t * th) * q1) / np.sin(th)


def rot_x(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def pointing_down(yaw: float) -> np.ndarray:
    """A gripper frame pointing straight down (z = -world z) whose x axis is (cos yaw, sin yaw, 0)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])


def look_at(cam_pos: np.ndarray, target: np.ndarray) -> np.ndarray:
    """World rotation of a MuJoCo camera frame at ``cam_pos`` looking at ``target``, image up ~ +z."""
    f = target - cam_pos
    f = f / np.linalg.norm(f)
    r = cross3(f, np.array([0.0, 0.0, 1.0]))
    r = r / np.linalg.norm(r)
    u = cross3(r, f)
    return np.stack([r, u, -f], axis=1)
