"""PushT environment and its scripted expert."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pymunk
import pytest
import shapely
from gymnasium.utils.env_checker import check_env

import vita_bench  # noqa: F401  (registers the tasks)
from vita_bench.envs.pusht.env import K_P, K_V, KEYPOINTS_LOCAL, SIM_DT, SUBSTEPS, PushTEnv
from vita_bench.envs.pusht.expert import MAX_STEP, PushTExpert
from vita_bench.envs.pusht.geometry import CENTER_OF_GRAVITY, GOAL_POSE, WALLS
from vita_bench.envs.pusht.render import AGENT_COLOR, GOAL_COLOR

ENV_ID = "vita_bench/PushT-v0"
AWAY = (60.0, 450.0)  # an agent position far from a block at the goal


def make(render_pixels: bool = False, **kwargs) -> gym.Env:
    return gym.make(ENV_ID, render_pixels=render_pixels, **kwargs)


@pytest.mark.parametrize("render_pixels", [True, False])
def test_check_env(render_pixels):
    env = make(render_pixels)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # [0, 512] actions and a wrapped env only warn
        check_env(env.unwrapped)
        check_env(env)
    env.close()


@pytest.mark.parametrize("render_pixels", [True, False])
def test_observation_layout(render_pixels):
    env = make(render_pixels, image_size=(96, 96))
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert obs["agent_pos"].shape == (2,) and obs["agent_pos"].dtype == np.float32
    assert obs["environment_state"].shape == (16,)
    assert obs["environment_state"].dtype == np.float32
    assert ("pixels" in obs) == render_pixels
    assert ("pixels" in env.observation_space.spaces) == render_pixels
    if render_pixels:
        image = obs["pixels"]["top"]
        assert image.shape == (96, 96, 3) and image.dtype == np.uint8
    assert env.action_space.shape == (2,) and env.action_space.dtype == np.float32
    assert set(info) >= {"is_success", "coverage", "state"}
    assert info["state"].dtype == np.float32 and info["state"].shape == (5,)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs)
    assert set(info) >= {"is_success", "coverage", "state"}


def test_same_seed_same_start_and_episode():
    env = make(True)
    first, info_a = env.reset(seed=123)
    actions = [np.array((100.0 + 20 * i, 300.0), np.float32) for i in range(5)]
    traj_a = [env.step(a)[0] for a in actions]
    again, info_b = env.reset(seed=123)
    traj_b = [env.step(a)[0] for a in actions]
    other, _ = env.reset(seed=124)
    np.testing.assert_array_equal(first["pixels"]["top"], again["pixels"]["top"])
    np.testing.assert_array_equal(first["environment_state"], again["environment_state"])
    np.testing.assert_array_equal(info_a["state"], info_b["state"])
    for a, b in zip(traj_a, traj_b):
        np.testing.assert_array_equal(a["environment_state"], b["environment_state"])
        np.testing.assert_array_equal(a["agent_pos"], b["agent_pos"])
    assert not np.array_equal(first["environment_state"], other["environment_state"])


def test_random_starts_are_valid():
    env = make(False)
    for seed in range(30):
        obs, info = env.reset(seed=seed)
        assert not info["is_success"]
        ax, ay, bx, by, angle = info["state"]
        assert 50 <= ax <= 450 and 50 <= ay <= 450 and 100 <= bx <= 400 and 100 <= by <= 400
        assert 0 <= angle < 2 * math.pi
        quads = shapely.polygons(obs["environment_state"].reshape(2, 4, 2).astype(float))
        assert shapely.distance(shapely.points(ax, ay), quads).min() >= 15.0 - 1e-4


def test_reset_to_state_is_exact():
    env = make(False)
    state = [123.0, 321.0, 200.5, 310.25, -1.0]
    obs, info = env.reset(options={"reset_to_state": state})
    expected = np.array([*state[:4], state[4] % (2 * math.pi)], np.float32)
    np.testing.assert_allclose(info["state"], expected, rtol=0, atol=1e-4)
    assert env.unwrapped.block_pose()[:2] == pytest.approx(state[2:4], abs=1e-9)
    np.testing.assert_allclose(obs["agent_pos"], state[:2], atol=1e-4)
    # The body origin is the bar's top-edge midpoint: the mean of keypoints 0 and 1.
    top = obs["environment_state"].reshape(8, 2)[:2].mean(axis=0)
    np.testing.assert_allclose(top, state[2:4], atol=1e-3)
    # A state read back from info round-trips.
    obs2, info2 = env.reset(options={"reset_to_state": info["state"]})
    np.testing.assert_allclose(info2["state"], info["state"], atol=1e-4)


def test_legacy_reset_to_state_follows_gym_pusht_order():
    """gym-pusht sets the block's position, then its angle (a turn about the centre of gravity),
    then takes one physics step; its keypoints are the local vertices rotated plus the origin."""
    env = make(False)
    state = [123.0, 321.0, 200.5, 310.25, -1.0]
    _, info = env.reset(options={"reset_to_state": state, "legacy": True})
    x, y, angle = env.unwrapped.block_pose()
    cog = np.array(CENTER_OF_GRAVITY)
    c, s = math.cos(state[4]), math.sin(state[4])
    origin = np.array(state[2:4]) + cog - np.array([c * cog[0] - s * cog[1], s * cog[0] + c * cog[1]])
    assert (x, y) == pytest.approx(tuple(origin), abs=1e-9) and angle == pytest.approx(state[4], abs=1e-12)
    assert np.hypot(*(origin - state[2:4])) > 30  # the two orders really differ at this angle
    keypoints = [np.array(pymunk.Vec2d(*v).rotated(angle)) + origin for v in KEYPOINTS_LOCAL]
    np.testing.assert_allclose(env.unwrapped.block_keypoints(), keypoints, atol=1e-9)
    # at angle 0 the orders agree; the default order puts the origin exactly at state[2:4]
    _, legacy0 = env.reset(options={"reset_to_state": [*state[:4], 0.0], "legacy": True})
    _, default0 = env.reset(options={"reset_to_state": [*state[:4], 0.0]})
    np.testing.assert_array_equal(legacy0["state"], default0["state"])
    # gym-pusht's extra physics step starts resolving an overlap (agent on the block), which
    # shows in the next step even though the pose is the same
    on_block = [200.0, 330.0, 200.0, 300.0, 0.0]
    push = np.array(on_block[:2], np.float32)
    after = []
    for legacy in (True, False):
        _, info = env.reset(options={"reset_to_state": on_block, "legacy": legacy})
        np.testing.assert_array_equal(info["state"], np.float32(on_block))
        after.append(env.step(push)[4]["state"])
    assert abs(after[0][3] - after[1][3]) > 0.1
    for bad in ("yes", 1):
        with pytest.raises(ValueError, match="PushT option legacy must be True or False"):
            env.reset(options={"reset_to_state": state, "legacy": bad})
    with pytest.raises(ValueError, match="legacy applies to reset_to_state only"):
        env.reset(seed=0, options={"legacy": True})


def test_goal_pose_covers_goal_and_succeeds():
    env = make(False)
    _, info = env.reset(options={"reset_to_state": [*AWAY, *GOAL_POSE]})
    assert info["coverage"] == pytest.approx(1.0, abs=1e-6)
    assert info["is_success"]
    _, reward, terminated, truncated, info = env.step(np.array(AWAY, np.float32))
    assert reward == pytest.approx(1.0) and terminated and not truncated and info["is_success"]


def test_shifted_block_covers_less():
    env = make(False)
    gx, gy, ga = GOAL_POSE
    coverages = []
    for shift in (3.0, 10.0, 40.0):
        _, info = env.reset(options={"reset_to_state": [*AWAY, gx + shift, gy, ga]})
        coverages.append(info["coverage"])
        _, reward, terminated, _, info = env.step(np.array(AWAY, np.float32))
        assert 0.0 <= reward <= 1.0
        assert reward == pytest.approx(min(info["coverage"] / 0.95, 1.0))
        assert terminated == (info["coverage"] > 0.95)
    assert 1.0 > coverages[0] > coverages[1] > coverages[2] > 0.0
    _, info = env.reset(options={"reset_to_state": [*AWAY, gx, gy, ga + 0.3]})
    assert info["coverage"] < 0.9


def test_coverage_equals_union_overlap():
    """The sum of rectangle overlaps is the overlap of the two T's (each T a union)."""
    env = make(False).unwrapped
    rng = np.random.default_rng(0)
    goal = shapely.union_all(env._goal_quads)
    for _ in range(20):
        pose = np.array(GOAL_POSE) + rng.normal(0, (20, 20, 0.5))
        env.reset(options={"reset_to_state": [*AWAY, *pose]})
        block = shapely.union_all(shapely.polygons(env.block_keypoints().reshape(2, 4, 2)))
        assert env.coverage() == pytest.approx(block.intersection(goal).area / goal.area, abs=1e-9)


def test_agent_follows_pd_target_exactly():
    """The agent obeys v += (k_p (target - p) - k_v v) dt at 100 Hz, 10 substeps per step."""
    env = make(False)
    env.reset(options={"reset_to_state": [100.0, 100.0, 400.0, 400.0, 0.0]})
    target = np.array((200.0, 150.0))
    p, v = np.array((100.0, 100.0)), np.zeros(2)
    distances = []
    for _ in range(8):
        obs, *_ = env.step(target.astype(np.float32))
        for _ in range(SUBSTEPS):
            v = v + (K_P * (target - p) + K_V * (0.0 - v)) * SIM_DT
            p = p + v * SIM_DT
        np.testing.assert_allclose(env.unwrapped.agent_state()[:2], p, atol=1e-9)
        distances.append(np.linalg.norm(obs["agent_pos"] - target))
    assert all(b < a for a, b in zip(distances, distances[1:]))
    assert distances[-1] < 1.0


def test_walls_contain_block_and_agent_stays_on_workspace():
    env = make(False)
    # Push the block into the left wall with an action beyond the workspace.
    env.reset(options={"reset_to_state": [200.0, 150.0, 120.0, 130.0, 0.0]})
    for _ in range(40):
        obs, *_ = env.step(np.array((-100.0, 150.0), np.float32))
    keypoints = obs["environment_state"].reshape(8, 2)
    wall_lo, wall_hi = WALLS[0][1][0], WALLS[2][0][0]  # wall segments at 5 and 506
    assert keypoints.min() >= wall_lo and keypoints.max() <= wall_hi
    assert 0.0 <= obs["agent_pos"].min() and obs["agent_pos"].max() <= 512.0
    for corner in ((600.0, -100.0), (-50.0, 700.0)):
        for _ in range(25):
            obs, *_ = env.step(np.array(corner, np.float32))
        assert np.all(obs["agent_pos"] >= -1e-6) and np.all(obs["agent_pos"] <= 512 + 1e-6)


def test_pixels_show_goal_and_agent():
    env = make(True, render_mode="rgb_array")
    obs, _ = env.reset(options={"reset_to_state": [100.0, 400.0, 420.0, 120.0, 0.0]})
    image = obs["pixels"]["top"]
    gx, gy = (np.array(GOAL_POSE[:2]) + [0, 20]) * 96 / 512  # inside the goal's bar/stem
    assert tuple(image[int(gy), int(gx)]) == GOAL_COLOR
    assert tuple(image[int(400 * 96 / 512), int(100 * 96 / 512)]) == AGENT_COLOR
    frame = env.render()
    assert frame.shape == (256, 256, 3) and frame.dtype == np.uint8
    with pytest.warns(UserWarning, match="render_mode"):
        assert PushTEnv(render_pixels=False).render() is None


def test_state_only_env_never_draws(monkeypatch):
    env = make(False)
    monkeypatch.setattr(
        "vita_bench.envs.pusht.render.SceneDrawer.draw",
        lambda *a, **k: pytest.fail("drawn without pixels"),
    )
    env.reset(seed=0)
    env.step(env.action_space.sample())


def _expert_episode(seed: int):
    env = make(False)
    obs, info = env.reset(seed=seed)
    expert = PushTExpert(env.unwrapped, np.random.default_rng(seed))
    expert.reset(obs, info)
    actions = []
    for _ in range(300):
        action = expert.act(obs, info)
        assert env.action_space.contains(action)
        actions.append(action)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    return info, np.array(actions)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_expert_solves_fixed_seeds_smoothly(seed):
    info, actions = _expert_episode(seed)
    assert info["is_success"], f"seed {seed}: coverage {info['coverage']:.3f}"
    assert len(actions) < 300
    jumps = np.linalg.norm(np.diff(actions, axis=0), axis=1)
    assert jumps.max() <= MAX_STEP + 1e-3


def test_expert_is_deterministic():
    info_a, actions_a = _expert_episode(5)
    info_b, actions_b = _expert_episode(5)
    np.testing.assert_array_equal(actions_a, actions_b)
