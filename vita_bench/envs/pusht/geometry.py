"""Geometry of the PushT scene shared by the environment, its rendering and its expert.

All coordinates are workspace pixels (512 x 512, y pointing down in images). The T block is
described in its body frame, whose origin is the top edge's midpoint (not the centre of gravity),
exactly as in Diffusion Policy's / gym-pusht's ``add_tee(scale=30, length=4)``.
"""

from __future__ import annotations

import math

import numpy as np

WORKSPACE = 512.0
GOAL_POSE = (256.0, 256.0, math.pi / 4)
AGENT_RADIUS = 15.0
WALL_RADIUS = 2.0
WALLS = (
    ((5.0, 506.0), (5.0, 5.0)),
    ((5.0, 5.0), (506.0, 5.0)),
    ((506.0, 5.0), (506.0, 506.0)),
    ((5.0, 506.0), (506.0, 506.0)),
)
WALL_INNER = (7.0, 504.0)
"""Where the walls' inner surfaces are (segment at 5 / 506 plus the radius 2)."""

BAR = ((-60.0, 30.0), (60.0, 30.0), (60.0, 0.0), (-60.0, 0.0))
STEM = ((-15.0, 30.0), (-15.0, 120.0), (15.0, 120.0), (15.0, 30.0))
TEE_OUTLINE = np.array(
    [(-60, 0), (60, 0), (60, 30), (15, 30), (15, 120), (-15, 120), (-15, 30), (-60, 30)],
    dtype=np.float64,
)
"""The T's boundary as one simple polygon (for drawing and for the expert's contact search)."""
CENTER_OF_GRAVITY = (0.0, 45.0)
"""Mean of the 8 rectangle vertices = mean of the two rectangles' centroids."""


def rotation(angle: float) -> np.ndarray:
    """2x2 matrix turning body-frame vectors into world-frame vectors."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array(((c, -s), (s, c)))


def to_world(points: np.ndarray, x: float, y: float, angle: float) -> np.ndarray:
    """Body-frame points ``(N, 2)`` of a body with origin ``(x, y)`` and ``angle`` -> world."""
    c, s = math.cos(angle), math.sin(angle)
    return points @ np.array(((c, s), (-s, c))) + (x, y)


def wrap_angle(angle):
    """Angle(s) in [-pi, pi) (floats or arrays)."""
    return (np.asarray(angle) + math.pi) % (2.0 * math.pi) - math.pi
