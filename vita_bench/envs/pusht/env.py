"""PushT on pymunk 7: the task of Diffusion Policy / gym-pusht with the same physics and reward.

A kinematic disc (the agent) is driven by a PD controller toward the commanded target and pushes a
T-shaped block; the reward is the fraction of the goal T covered by the block.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pymunk
import shapely
from gymnasium import spaces

from vita_bench.envs.pusht.geometry import (
    AGENT_RADIUS,
    BAR,
    CENTER_OF_GRAVITY,
    GOAL_POSE,
    STEM,
    TEE_OUTLINE,
    WALL_INNER,
    WALL_RADIUS,
    WALLS,
    WORKSPACE,
    to_world,
)
from vita_bench.envs.pusht.render import SceneDrawer
from vita_bench.envs.validation import check_action, check_image_size, check_reset_options, check_vector

SIM_DT = 0.01
CONTROL_HZ = 10
SUBSTEPS = round(1.0 / (SIM_DT * CONTROL_HZ))
K_P, K_V = 100.0, 20.0
SUCCESS_THRESHOLD = 0.95

BLOCK_MASS = 1.0
BLOCK_MOMENT = 2.0 * pymunk.moment_for_poly(BLOCK_MASS, BAR)
"""3000: what Diffusion Policy and gym-pusht actually build (their ``inertia2`` reuses the bar's
vertices). Kept so that the block turns as much per push as in the reference task; the
bar + stem sum would be 7875 and make every rotation 2.6x more expensive."""
BLOCK_FRICTION = 1.0
AGENT_FRICTION = 0.0
"""pymunk multiplies the two shapes' friction. The reference sets ``body.friction = 1``, which no
shape reads, so its agent/block contact is frictionless; the agent's 0 keeps that behaviour."""

_STATE_LOW = np.array([50.0, 50.0, 100.0, 100.0, -math.pi])
_STATE_HIGH = np.array([450.0, 450.0, 400.0, 400.0, math.pi])
_POS_BOUND = (-WORKSPACE / 2, 1.5 * WORKSPACE)
RESET_OPTIONS = {"reset_to_state": "[ax, ay, bx, by, angle], positions in [0, 512]",
                 "legacy": "True: gym-pusht's order of setting that state"}


def _check_start(state) -> np.ndarray:
    """``reset_to_state`` checked: five finite numbers, the agent and block positions inside the walled
    512x512 workspace (a state far outside the walls was accepted and then simulated)."""
    state = check_vector(state, 5, "reset_to_state", "PushT")
    outside = [i for i in range(4) if not 0.0 <= state[i] <= WORKSPACE]
    if outside:
        raise ValueError(f"PushT reset_to_state [ax, ay, bx, by, angle] must have its positions in [0, {WORKSPACE:g}] "
                         f"(inside the walls); got {state.tolist()} (out of range at indices {outside})")
    return state
"""Loose observation bounds: the agent can overshoot an edge slightly, and a block squeezed by
the (kinematic, unstoppable) agent can be pushed into a wall."""


def _tee_keypoint_order() -> np.ndarray:
    """Body-frame vertices in ``shape.get_vertices()`` order (pymunk reorders them to a hull),
    bar then stem: the layout of gym-pusht's ``environment_state``."""
    body = pymunk.Body(1.0, 1.0)
    verts = [v for poly in (BAR, STEM) for v in pymunk.Poly(body, poly).get_vertices()]
    return np.array([tuple(v) for v in verts], dtype=np.float64)


KEYPOINTS_LOCAL = _tee_keypoint_order()


class PushTEnv(gym.Env):
    """Push the T block onto the goal T (256, 256, pi/4); success at > 95 % coverage.

    Observation: ``agent_pos`` (2,), ``environment_state`` (16,) = the block's 8 rectangle
    vertices, and (unless ``render_pixels=False``) ``pixels["top"]``, a top-down image.
    Action: the agent's target position in workspace pixels. ``info["state"]`` is
    ``[agent_x, agent_y, block_x, block_y, block_angle mod 2 pi]`` (block: its body origin),
    accepted back by ``reset(options={"reset_to_state": state})``; add ``"legacy": True`` to
    read a state the way gym-pusht does (see :meth:`_set_state`). A NaN/inf or wrongly shaped
    action or ``reset_to_state`` raises ``ValueError`` (:mod:`vita_bench.envs.validation`).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": CONTROL_HZ}

    def __init__(
        self,
        render_pixels: bool = True,
        image_size: tuple[int, int] = (96, 96),
        render_mode: str | None = None,
        render_size: tuple[int, int] = (256, 256),
    ):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', not {render_mode!r}")
        self.render_pixels = bool(render_pixels)
        self.image_size = check_image_size(image_size, "PushT")
        self.render_mode = render_mode
        self.render_size = check_image_size(render_size, "PushT", "render_size")

        self.action_space = spaces.Box(0.0, WORKSPACE, shape=(2,), dtype=np.float32)
        self.observation_space = self._make_observation_space()

        goal_quads = np.array([to_world(q, *GOAL_POSE) for q in KEYPOINTS_LOCAL.reshape(2, 4, 2)])
        self._goal_quads = shapely.polygons(goal_quads)
        self._goal_boxes = (goal_quads.min(axis=1), goal_quads.max(axis=1))
        self._goal_area = shapely.union_all(self._goal_quads).area
        goal_outline = to_world(TEE_OUTLINE, *GOAL_POSE)
        self._obs_drawer = SceneDrawer(self.image_size, goal_outline) if render_pixels else None
        self._video_drawer = None
        self._space: pymunk.Space | None = None
        self._last_action: np.ndarray | None = None

    # ------------------------------------------------------------------ spaces

    def _make_observation_space(self) -> spaces.Dict:
        low, high = _POS_BOUND
        entries = {
            "agent_pos": spaces.Box(low, high, shape=(2,), dtype=np.float32),
            "environment_state": spaces.Box(low, high, shape=(16,), dtype=np.float32),
        }
        if self.render_pixels:
            image = spaces.Box(0, 255, shape=(*self.image_size, 3), dtype=np.uint8)
            entries = {"pixels": spaces.Dict({"top": image}), **entries}
        return spaces.Dict(entries)

    # ----------------------------------------------------------------- physics

    def _build_space(self) -> None:
        """A fresh space per episode, so that no contact cache leaks between episodes."""
        space = pymunk.Space()
        space.gravity = (0.0, 0.0)
        space.damping = 0.0  # bodies keep no velocity between steps: quasi-static pushing
        for a, b in WALLS:
            space.add(pymunk.Segment(space.static_body, a, b, WALL_RADIUS))

        agent = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        disc = pymunk.Circle(agent, AGENT_RADIUS)
        disc.friction = AGENT_FRICTION

        block = pymunk.Body(BLOCK_MASS, BLOCK_MOMENT)
        shapes = [pymunk.Poly(block, verts) for verts in (BAR, STEM)]
        for shape in shapes:
            shape.friction = BLOCK_FRICTION
        block.center_of_gravity = CENTER_OF_GRAVITY
        space.add(agent, disc, block, *shapes)
        self._space, self._agent, self._block = space, agent, block

    def _set_state(self, state: np.ndarray, legacy: bool = False) -> None:
        """Put the agent and the block at ``state`` in a fresh space.

        pymunk turns a body about its centre of gravity, so the order matters.  By default the
        angle is set before the position, which puts the block's body origin exactly at
        ``state[2:4]`` (so ``info["state"]`` round-trips).  ``legacy`` is gym-pusht's order:
        position first, then the angle (the origin moves by the turn about the centre of
        gravity), followed by one physics step as gym-pusht takes, which resolves any overlap.
        """
        self._build_space()
        self._agent.position = (float(state[0]), float(state[1]))
        if legacy:
            self._block.position = (float(state[2]), float(state[3]))
            self._block.angle = float(state[4])
            self._space.step(SIM_DT)
        else:
            self._block.angle = float(state[4])
            self._block.position = (float(state[2]), float(state[3]))

    # -------------------------------------------------------------- geometry

    def agent_state(self) -> tuple[float, float, float, float]:
        """``(x, y, vx, vy)`` of the agent (privileged access for the expert)."""
        (x, y), (vx, vy) = self._agent.position, self._agent.velocity
        return x, y, vx, vy

    def block_pose(self) -> tuple[float, float, float]:
        """``(x, y, angle)`` of the block's body origin (angle not wrapped)."""
        x, y = self._block.position
        return x, y, self._block.angle

    def block_keypoints(self) -> np.ndarray:
        """The block's 8 rectangle vertices in world coordinates, ``(8, 2)`` float64."""
        return to_world(KEYPOINTS_LOCAL, *self.block_pose())

    def coverage(self, keypoints: np.ndarray | None = None) -> float:
        """Area of block-and-goal overlap / goal area.

        The T's two rectangles only share an edge, so the overlap of the two unions is the sum of
        the rectangle-rectangle overlaps: one vectorised shapely call, no union needed, and
        none at all for pairs whose bounding boxes are apart.
        """
        quads = (self.block_keypoints() if keypoints is None else keypoints).reshape(2, 4, 2)
        lo, hi = quads.min(axis=1), quads.max(axis=1)
        glo, ghi = self._goal_boxes
        touching = np.all((lo[:, None] < ghi[None]) & (glo[None] < hi[:, None]), axis=-1)
        if not touching.any():  # bounding boxes apart: no overlap, no shapely call
            return 0.0
        i, j = np.nonzero(touching)
        block = shapely.polygons(quads[i])
        overlap = shapely.area(shapely.intersection(block, self._goal_quads[j]))
        return float(overlap.sum() / self._goal_area)

    def _state(self) -> np.ndarray:
        ax, ay, _, _ = self.agent_state()
        bx, by, angle = self.block_pose()
        return np.array([ax, ay, bx, by, angle % (2 * math.pi)], dtype=np.float32)

    # ------------------------------------------------------------- gym API

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = check_reset_options(options, RESET_OPTIONS, "PushT")
        state, legacy = options.get("reset_to_state"), options.get("legacy", False)
        if not isinstance(legacy, (bool, np.bool_)):
            raise ValueError(f"PushT option legacy must be True or False, got {legacy!r}")
        if state is not None:
            self._set_state(_check_start(state), legacy=bool(legacy))
        elif legacy:
            raise ValueError("PushT option legacy applies to reset_to_state only; pass both")
        else:
            self._set_state(self._sample_start())
        self._last_action = None
        obs, coverage = self._observe()
        return obs, self._info(coverage)

    def _sample_start(self) -> np.ndarray:
        """Uniform start, resampled while the block is already solved, the agent overlaps the
        block, or the block overlaps a wall (a start the physics would resolve by a jump)."""
        for _ in range(1000):
            state = self.np_random.uniform(_STATE_LOW, _STATE_HIGH)
            keypoints = to_world(KEYPOINTS_LOCAL, state[2], state[3], state[4])
            if self._valid_start(state, keypoints):
                return state
        raise RuntimeError("could not sample a valid PushT start")

    def _valid_start(self, state: np.ndarray, keypoints: np.ndarray) -> bool:
        lo, hi = WALL_INNER
        if keypoints.min() < lo or keypoints.max() > hi:
            return False
        quads = shapely.polygons(keypoints.reshape(2, 4, 2))
        if shapely.distance(shapely.points(state[:2]), quads).min() < AGENT_RADIUS:
            return False
        return self.coverage(keypoints) <= SUCCESS_THRESHOLD

    def step(self, action):
        action = check_action(action, self.action_space, "PushT", dtype=np.float64)
        target = np.clip(action, 0.0, WORKSPACE)
        self._last_action = target
        tx, ty = float(target[0]), float(target[1])
        agent, space = self._agent, self._space
        for _ in range(SUBSTEPS):
            # PD control, written exactly as gym-pusht's
            # v += (k_p * (target - p) + k_v * (0 - v)) * dt, on plain floats for speed.
            (px, py), (vx, vy) = agent.position, agent.velocity
            agent.velocity = (
                vx + (K_P * (tx - px) - K_V * vx) * SIM_DT,
                vy + (K_P * (ty - py) - K_V * vy) * SIM_DT,
            )
            space.step(SIM_DT)

        obs, coverage = self._observe()
        reward = min(max(coverage / SUCCESS_THRESHOLD, 0.0), 1.0)
        info = self._info(coverage)
        return obs, reward, info["is_success"], False, info

    def _observe(self) -> tuple[dict, float]:
        """Observation and coverage from one read of the bodies."""
        pose = self.block_pose()
        agent = self._agent.position
        keypoints = to_world(KEYPOINTS_LOCAL, *pose)
        obs = {
            "agent_pos": np.array(agent, dtype=np.float32),
            "environment_state": keypoints.astype(np.float32).ravel(),
        }
        if self.render_pixels:
            image = self._obs_drawer.draw(to_world(TEE_OUTLINE, *pose), agent)
            obs = {"pixels": {"top": image}, **obs}
        return obs, self.coverage(keypoints)

    def _info(self, coverage: float) -> dict:
        return {
            "is_success": bool(coverage > SUCCESS_THRESHOLD),
            "coverage": coverage,
            "state": self._state(),
        }

    def render(self):
        """A ``render_size`` RGB frame with the last commanded target marked (for videos)."""
        if self.render_mode is None:
            gym.logger.warn("PushTEnv.render() called with render_mode=None; pass 'rgb_array'.")
            return None
        if self._video_drawer is None:
            self._video_drawer = SceneDrawer(self.render_size, to_world(TEE_OUTLINE, *GOAL_POSE))
        outline = to_world(TEE_OUTLINE, *self.block_pose())
        return self._video_drawer.draw(outline, self._agent.position, self._last_action)

    def close(self):
        self._space = None
