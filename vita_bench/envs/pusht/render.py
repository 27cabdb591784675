"""Top-down drawing of the PushT scene with OpenCV, straight at the requested image size.

Drawing at 96x96 directly (instead of drawing at 512x512 and resizing, as gym-pusht does) is what
makes pixel observations cheap; sub-pixel accuracy comes from OpenCV's fixed-point ``shift``.
"""

from __future__ import annotations

import cv2
import numpy as np

from vita_bench.envs.pusht.geometry import AGENT_RADIUS, WALLS, WORKSPACE

# Colours of gym-pusht / Diffusion Policy (RGB).
BACKGROUND = (255, 255, 255)
GOAL_COLOR = (144, 238, 144)  # LightGreen
BLOCK_COLOR = (119, 136, 153)  # LightSlateGray
AGENT_COLOR = (65, 105, 225)  # RoyalBlue
WALL_COLOR = (211, 211, 211)  # LightGray
ACTION_COLOR = (255, 0, 0)

_SHIFT = 4
_ONE = 1 << _SHIFT


class SceneDrawer:
    """Draws goal, block and agent into an ``(H, W, 3)`` uint8 image of one fixed size."""

    def __init__(self, size: tuple[int, int], goal_outline: np.ndarray):
        self.height, self.width = int(size[0]), int(size[1])
        self._scale = np.array((self.width / WORKSPACE, self.height / WORKSPACE))
        self._gain = self._scale * _ONE
        self._radius = int(round(AGENT_RADIUS * self._scale[0] * _ONE))
        self._background = self._static_layer(goal_outline)

    def _fixed(self, points: np.ndarray) -> np.ndarray:
        """Workspace points -> OpenCV fixed-point pixel coordinates (pixel centres at +0.5)."""
        return np.rint(points * self._gain - 0.5 * _ONE).astype(np.int32)

    def _static_layer(self, goal_outline: np.ndarray) -> np.ndarray:
        """Background, walls and goal region: drawn once, copied every frame."""
        img = np.full((self.height, self.width, 3), BACKGROUND, dtype=np.uint8)
        thickness = max(1, round(4 * self._scale[0]))
        for a, b in WALLS:
            pa, pb = self._fixed(np.array((a, b), dtype=np.float64))
            cv2.line(img, tuple(pa), tuple(pb), WALL_COLOR, thickness, cv2.LINE_AA, _SHIFT)
        cv2.fillPoly(img, [self._fixed(goal_outline)], GOAL_COLOR, cv2.LINE_AA, _SHIFT)
        return img

    def draw(self, block_outline: np.ndarray, agent_xy, action=None) -> np.ndarray:
        """One frame; ``action`` (optional) is marked with a small red cross, as in gym-pusht."""
        img = self._background.copy()
        cv2.fillPoly(img, [self._fixed(block_outline)], BLOCK_COLOR, cv2.LINE_AA, _SHIFT)
        x, y = agent_xy
        center = (round(x * self._gain[0] - 0.5 * _ONE), round(y * self._gain[1] - 0.5 * _ONE))
        cv2.circle(img, center, self._radius, AGENT_COLOR, -1, cv2.LINE_AA, _SHIFT)
        if action is not None:
            px = self._fixed(np.asarray(action, dtype=np.float64)[None])[0] // _ONE
            size = max(3, int(8 / 96 * self.width))
            cv2.drawMarker(img, tuple(int(v) for v in px), ACTION_COLOR, cv2.MARKER_CROSS, size, 1)
        return img
