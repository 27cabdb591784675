"""vita_bench.wrappers: every task passes SB3's check_env in the state and image views."""

from __future__ import annotations

import numpy as np
import pytest
from stable_baselines3.common.env_checker import check_env

from vita_bench.datasets.observation import policy_observation
from vita_bench.envs import TASKS, get_task, make_env
from vita_bench.wrappers import FlattenPixels, make_sb3_env, sb3_view

SMALL = (40, 40)


@pytest.mark.parametrize("task", list(TASKS))
def test_every_task_passes_check_env_in_both_views(task):
    env = make_env(task, render_pixels=True, image_size=SMALL)  # one build serves both views
    try:
        spec = get_task(task)
        state = sb3_view(env, task, "state")
        check_env(state, skip_render_check=True)
        assert state.observation_space.shape == (spec.state_dim + spec.env_state_dim,)
        assert np.all(state.action_space.low == -1) and np.all(state.action_space.high == 1)
        image = sb3_view(env, task, "image")
        check_env(image, skip_render_check=True)
        assert list(image.observation_space.spaces) == ["agent_pos", f"pixels_{spec.camera}"]
        assert image.observation_space[f"pixels_{spec.camera}"].shape == (*SMALL, 3)
    finally:
        env.close()


def test_state_view_is_the_policy_state_and_actions_map_onto_the_task_bounds():
    raw = make_env("PushT", render_pixels=False)
    env = make_sb3_env("PushT", "state")
    obs, _ = env.reset(seed=3)
    raw_obs, _ = raw.reset(seed=3)
    np.testing.assert_array_equal(obs, policy_observation(raw_obs, "state", None)["state"])
    # -1 and 1 are the corners of PushT's 512 x 512 workspace; 0 its middle
    assert env.action(np.array([-1.0, 1.0], np.float32)) == pytest.approx([0.0, 512.0])
    assert env.action(np.zeros(2, np.float32)) == pytest.approx([256.0, 256.0])
    image = make_sb3_env("PushT", "image")
    assert image.observation_space["pixels_top"].shape == (96, 96, 3)  # the task's default size


def test_flatten_pixels_keeps_every_camera_and_key():
    env = FlattenPixels(make_env("CloseBox", image_size=SMALL, cameras=("head_cam", "front")))
    obs, _ = env.reset(seed=0)
    assert set(obs) == {"agent_pos", "environment_state", "pixels_head_cam", "pixels_front"}
    assert env.observation_space.contains(obs)
    env.close()
