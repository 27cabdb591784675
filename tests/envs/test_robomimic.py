"""Robomimic tasks (Can, Square): Gymnasium contract, success rules, seeding, images, experts."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import importlib.util  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402

# (not importorskip: robosuite must first be imported by vita-bench, which quiets its logger)
if importlib.util.find_spec("robosuite") is None:
    pytest.skip("robosuite is not installed", allow_module_level=True)

import gymnasium as gym  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

import vita_bench  # noqa: E402,F401
from vita_bench.datasets.demos import record_episode  # noqa: E402
from vita_bench.envs.registry import get_task, make_expert  # noqa: E402
from vita_bench.envs.robomimic.env import AGENT_POS_DIM, CanEnv, SquareEnv  # noqa: E402


@pytest.fixture(scope="module")
def can_env():
    env = CanEnv(render_pixels=False)
    yield env
    env.close()


@pytest.fixture(scope="module")
def square_env():
    env = SquareEnv(render_pixels=False)
    yield env
    env.close()


def _set_free_joint(env, joint: str, pos, quat_wxyz=(1.0, 0.0, 0.0, 0.0)):
    env.sim.data.set_joint_qpos(joint, np.concatenate([pos, quat_wxyz]))
    env.sim.data.qvel[:] = 0.0
    env.sim.forward()


@pytest.mark.parametrize("name", ["Can", "Square"])
def test_check_env_and_spaces(name):
    env = gym.make(get_task(name).gym_id, image_size=(32, 32), render_mode="rgb_array")
    try:
        check_env(env.unwrapped, skip_render_check=False)
        obs, info = env.reset(seed=3)
        assert obs["agent_pos"].shape == (AGENT_POS_DIM,) == (get_task(name).state_dim,)
        assert obs["environment_state"].shape == (get_task(name).env_state_dim,)
        assert obs["pixels"]["agentview"].shape == (32, 32, 3)
        assert obs["pixels"]["agentview"].dtype == np.uint8
        assert info["is_success"] is False
        _, _, _, _, info = env.step(np.zeros(7, np.float32))
        assert "is_success" in info
        assert env.render().shape == (32, 32, 3)
    finally:
        env.close()


def test_specs_and_limits():
    can, square = get_task("Can"), get_task("Square")
    assert (can.max_episode_steps, square.max_episode_steps) == (200, 400)
    assert (can.paper_demos, square.paper_demos) == (192, 175)
    for spec in (can, square):
        assert (spec.family, spec.action_dim, spec.state_dim, spec.fps) == ("robomimic", 7, 43, 20.0)
        assert (spec.camera, spec.image_size) == ("agentview", (84, 84))


def test_no_robosuite_log_spam(caplog, monkeypatch):
    monkeypatch.delenv("VITA_BENCH_ROBOSUITE_LOGS", raising=False)
    with caplog.at_level("DEBUG"):
        env = CanEnv(render_pixels=False)  # robosuite warns about the Panda's missing parts
        env.reset(seed=0)
        env.close()
    assert not [r for r in caplog.records if r.name.startswith("robosuite")]


# xdist_group: one worker builds the Can and Square envs for these tests
@pytest.mark.xdist_group("robomimic_envs")
def test_state_only_has_no_pixels(can_env):
    obs, _ = can_env.reset(seed=0)
    assert set(obs) == {"agent_pos", "environment_state"}
    assert can_env._renderer is None


@pytest.mark.xdist_group("robomimic_envs")
def test_agent_pos_layout(can_env):
    obs, _ = can_env.reset(seed=0)
    raw = can_env._last_raw
    q = obs["agent_pos"]
    np.testing.assert_allclose(q[0:7], raw["robot0_joint_pos"], atol=1e-6)
    np.testing.assert_allclose(q[7:14], np.cos(raw["robot0_joint_pos"]), atol=1e-6)
    np.testing.assert_allclose(q[14:21], np.sin(raw["robot0_joint_pos"]), atol=1e-6)
    np.testing.assert_allclose(q[28:31], can_env.eef_pos(), atol=1e-5)
    np.testing.assert_allclose(q[39:41], raw["robot0_gripper_qpos"], atol=1e-6)
    # robosuite's proprio-state is these keys plus the 7 joint accelerations
    assert raw["robot0_proprio-state"].shape == (AGENT_POS_DIM + 7,)


@pytest.mark.xdist_group("robomimic_envs")
def test_seed_reproduces_placement(can_env, square_env):
    for env in (can_env, square_env):
        a, _ = env.reset(seed=11)
        b, _ = env.reset(seed=12)
        c, _ = env.reset(seed=11)
        np.testing.assert_array_equal(a["environment_state"], c["environment_state"])
        np.testing.assert_array_equal(a["agent_pos"], c["agent_pos"])
        assert not np.allclose(a["environment_state"][7:10], b["environment_state"][7:10])
        raw = env._last_raw
        expected = np.concatenate([raw[k] for k in env.env_state_keys()])
        np.testing.assert_allclose(c["environment_state"], expected, atol=1e-6)
        assert np.abs(c["environment_state"][:3]).sum() > 0  # relative pose filled in at reset


@pytest.mark.xdist_group("robomimic_envs")
def test_scene_cameras_are_the_models(can_env, square_env):
    for env, task in ((can_env, "Can"), (square_env, "Square")):
        model = env._camera_model  # what `demos --cameras all` records
        assert get_task(task).cameras == tuple(model.camera(i).name for i in range(model.ncam))


@pytest.mark.xdist_group("robomimic_envs")
def test_can_success_rule(can_env):
    can_env.reset(seed=0)
    rs = can_env.robosuite_env
    can_joint = rs.objects[rs.object_id].joints[0]
    # in its quadrant of the goal bin, gripper far away -> success
    goal = np.array(rs.target_bin_placements[rs.object_id])
    _set_free_joint(rs, can_joint, goal + [0.0, 0.0, 0.06])
    assert can_env.check_success()
    # still in the start bin -> no success
    _set_free_joint(rs, can_joint, np.array(rs.bin1_pos) + [0.0, 0.0, 0.06])
    assert not can_env.check_success()
    # in the goal bin but in another object's quadrant -> no success
    other = np.array(rs.target_bin_placements[(rs.object_id + 1) % 4])
    _set_free_joint(rs, can_joint, other + [0.0, 0.0, 0.06])
    assert not can_env.check_success()


@pytest.mark.xdist_group("robomimic_envs")
def test_square_success_rule(square_env):
    square_env.reset(seed=0)
    rs = square_env.robosuite_env
    nut = rs.nuts[rs.nut_id]
    peg = np.array(rs.sim.data.body_xpos[rs.peg1_body_id])
    # nut body centred on the square peg, resting low on it -> success
    _set_free_joint(rs, nut.joints[0], [peg[0], peg[1], rs.table_offset[2] + 0.02])
    assert square_env.check_success()
    # same height but beside the peg -> no success
    _set_free_joint(rs, nut.joints[0], [peg[0] + 0.1, peg[1], rs.table_offset[2] + 0.02])
    assert not square_env.check_success()
    # above the peg (not lowered onto it) -> no success
    _set_free_joint(rs, nut.joints[0], [peg[0], peg[1], rs.table_offset[2] + 0.15])
    assert not square_env.check_success()


def test_image_is_upright():
    """The can, projected through the agentview camera, lands where it is drawn (red pixels)."""
    env = CanEnv(image_size=(64, 64))
    try:
        obs, _ = env.reset(seed=0)
        img = obs["pixels"]["agentview"].astype(int)
        red = (img[..., 0] > 120) & (img[..., 1] < 60) & (img[..., 2] < 60)
        assert red.sum() > 3
        rows, cols = np.nonzero(red)
        m, d = env.sim.model._model, env.sim.data._data
        cam = m.camera("agentview").id
        can = np.array(env.sim.data.body_xpos[env.robosuite_env.obj_body_id["Can"]])
        R = d.cam_xmat[cam].reshape(3, 3)
        p = R.T @ (can - d.cam_xpos[cam])  # camera frame: x right, y up, looking along -z
        f = 0.5 * 64 / np.tan(np.deg2rad(m.cam_fovy[cam]) / 2)
        u, v = 32 + f * p[0] / -p[2], 32 - f * p[1] / -p[2]  # v: row from the top
        assert abs(rows.mean() - v) < 4 and abs(cols.mean() - u) < 4
    finally:
        env.close()


@pytest.mark.parametrize("name,episodes", [("Can", 2), ("Square", 2)])
def test_expert_solves_seeded_episodes(name, episodes):
    # through the demo recorder, so the expert is reseeded per episode as in `vita-bench demos`
    env = gym.make(get_task(name).gym_id, render_pixels=False)
    try:
        expert = make_expert(name, env)
        for seed in range(100, 100 + episodes):
            episode, success = record_episode(env, expert, seed, camera=None)
            assert success, f"{name} seed {seed} failed"
            assert all(env.action_space.contains(a) for a in episode["action"])
    finally:
        env.close()
