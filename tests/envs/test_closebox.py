"""CloseBox: Gymnasium contract, success rule, seeding, control, the scripted expert."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

pytest.importorskip("mujoco")
pytest.importorskip("gymnasium_robotics")

import gymnasium as gym  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

import vita_bench  # noqa: E402,F401
from vita_bench.datasets.demos import record_episode  # noqa: E402
from vita_bench.envs.closebox.env import SUCCESS_ANGLE, CloseBoxEnv  # noqa: E402
from vita_bench.envs.registry import get_task, make_expert  # noqa: E402


@pytest.fixture(scope="module")
def env():
    e = CloseBoxEnv(render_pixels=False)
    yield e
    e.close()


def test_check_env_and_spaces():
    e = gym.make(get_task("CloseBox").gym_id, image_size=(32, 32), render_mode="rgb_array")
    try:
        check_env(e.unwrapped, skip_render_check=False)
        obs, info = e.reset(seed=0)
        assert obs["agent_pos"].shape == (9,)
        assert obs["environment_state"].shape == (get_task("CloseBox").env_state_dim,)
        assert obs["pixels"]["head_cam"].shape == (32, 32, 3)
        assert info["is_success"] is False
        assert e.action_space.shape == (9,)
        assert e.render().shape == (32, 32, 3)
    finally:
        e.close()


def test_spec():
    spec = get_task("CloseBox")
    assert (spec.action_dim, spec.state_dim, spec.paper_demos, spec.fps) == (9, 9, 200, 20.0)
    assert (spec.camera, spec.max_episode_steps) == ("head_cam", 200)


def test_state_only_and_256_images():
    e = CloseBoxEnv(render_pixels=False)
    obs, _ = e.reset(seed=0)
    assert set(obs) == {"agent_pos", "environment_state"}
    e.close()
    e = CloseBoxEnv(image_size=(256, 256), cameras=("head_cam", "front"))
    try:
        obs, _ = e.reset(seed=0)
        assert obs["pixels"]["head_cam"].shape == (256, 256, 3)
        assert obs["pixels"]["front"].shape == (256, 256, 3)
        assert obs["pixels"]["head_cam"].std() > 10  # not blank
    finally:
        e.close()


# xdist_group: one worker builds the CloseBox env for these tests
@pytest.mark.xdist_group("closebox_env")
def test_success_rule_on_lid_angle(env):
    env.reset(seed=0)
    assert not env.check_success()  # starts open
    env.set_lid_angle(0.0)
    assert env.check_success()
    env.set_lid_angle(SUCCESS_ANGLE * 0.9)
    assert env.check_success()
    env.set_lid_angle(SUCCESS_ANGLE * 1.5)
    assert not env.check_success()
    env.set_lid_angle(1.0)
    assert not env.check_success()
    assert env.observe()["environment_state"][0] == pytest.approx(1.0)


@pytest.mark.xdist_group("closebox_env")
def test_closed_lid_lies_on_the_box(env):
    env.reset(seed=1)
    env.set_lid_angle(0.0)
    box_top = env.data.xpos[env.model.body("box").id][2] + 0.06
    flap = env.flap_pos()
    assert flap[2] == pytest.approx(box_top + 0.004, abs=2e-3)


@pytest.mark.xdist_group("closebox_env")
def test_seeding(env):
    a, _ = env.reset(seed=5)
    b, _ = env.reset(seed=6)
    c, _ = env.reset(seed=5)
    np.testing.assert_array_equal(a["environment_state"], c["environment_state"])
    np.testing.assert_array_equal(a["agent_pos"], c["agent_pos"])
    assert not np.allclose(a["environment_state"], b["environment_state"])
    lid = [env.reset(seed=s)[0]["environment_state"][0] for s in range(20)]
    assert 1.2 <= min(lid) and max(lid) <= 1.9


@pytest.mark.xdist_group("closebox_env")
def test_absolute_joint_targets(env):
    obs, _ = env.reset(seed=2)
    target = obs["agent_pos"].copy()
    target[0] += 0.2
    target[7:] = 0.0
    for _ in range(30):
        obs, *_ = env.step(target)
    np.testing.assert_allclose(obs["agent_pos"][:7], target[:7], atol=0.02)
    assert obs["agent_pos"][7:].max() < 0.005


def test_expert_closes_the_box():
    # through the demo recorder, so the expert is reseeded per episode as in `vita-bench demos`
    env = gym.make(get_task("CloseBox").gym_id, render_pixels=False)
    try:
        expert = make_expert("CloseBox", env)
        for seed in (200, 201, 202):
            episode, success = record_episode(env, expert, seed, camera=None)
            assert success, f"seed {seed} failed"
            assert all(env.action_space.contains(a) for a in episode["action"])
    finally:
        env.close()


def test_image_is_upright():
    """The blue flap, projected through head_cam, lands where it is drawn."""
    e = CloseBoxEnv(image_size=(64, 64))
    try:
        obs, _ = e.reset(seed=0)
        img = obs["pixels"]["head_cam"].astype(int)
        blue = (img[..., 2] > 120) & (img[..., 0] < 90) & (img[..., 2] - img[..., 1] > 40)
        assert blue.sum() > 2
        rows, cols = np.nonzero(blue)
        m, d = e.model, e.data
        cam = m.camera("head_cam").id
        R = d.cam_xmat[cam].reshape(3, 3)
        p = R.T @ (e.flap_pos() - d.cam_xpos[cam])
        f = 0.5 * 64 / np.tan(np.deg2rad(m.cam_fovy[cam]) / 2)
        u, v = 32 + f * p[0] / -p[2], 32 - f * p[1] / -p[2]
        assert abs(rows.mean() - v) < 5 and abs(cols.mean() - u) < 5
    finally:
        e.close()


@pytest.mark.xdist_group("closebox_env")
def test_open_lid_stays_open_untouched(env):
    """Friction in the hinge holds the lid: the task is not solved by waiting."""
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        lid0 = env.lid_angle
        hold = obs["agent_pos"].copy()
        for _ in range(40):
            obs, _, terminated, _, info = env.step(hold)
        assert not info["is_success"] and not terminated
        assert abs(env.lid_angle - lid0) < 0.05
