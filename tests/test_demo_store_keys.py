"""What scripted demo stores hold besides the training keys: the env's rewards and, with
``--cameras``, other cameras' images; neither changes what training sees."""

from __future__ import annotations

import numpy as np
from helpers.cli import one_error_line, vita_state

from vita_bench.cli import main
from vita_bench.datasets.sampler import WindowSampler
from vita_bench.datasets.store import EpisodeStore
from vita_bench.envs import TASKS, get_task, make_env


def test_cameras_and_rewards_of_an_av_aloha_store(workdir):
    assert main(["demos", "--task", "CubeTransfer", "--episodes", "1", "--cameras", "wrist_cam_left",
                 "--workers", "1", "--quiet", "--out", "cams.zarr"]) == 0
    store = EpisodeStore.load(workdir / "cams.zarr")
    n, (h, w) = store.n_steps, get_task("CubeTransfer").image_size
    assert store.extra_cameras() == ["wrist_cam_left"] == store.attrs["extra_cameras"]
    extra = store.data["img_wrist_cam_left"]
    assert extra.shape == store.data["img"].shape == (n, h, w, 3) and extra.dtype == np.uint8
    assert not np.array_equal(extra[0], store.data["img"][0])  # another view, not a copy
    assert store.data["reward"].shape == (n,) and store.data["reward"].dtype == np.float32

    # Replaying the stored actions from the episode's seed gives the same images and rewards.
    env = make_env("CubeTransfer", cameras=("zed_cam_left", "wrist_cam_left"))
    obs, _ = env.reset(seed=store.attrs["seed"])
    assert np.array_equal(obs["pixels"]["wrist_cam_left"], extra[0])
    env.close()
    env = make_env("CubeTransfer", render_pixels=False)
    obs, _ = env.reset(seed=store.attrs["seed"])
    states, rewards = [obs["agent_pos"]], []
    for action in store.data["action"]:
        obs, reward, *_ = env.step(action)
        states.append(obs["agent_pos"])
        rewards.append(reward)
    env.close()
    assert np.array_equal(np.asarray(rewards, np.float32), store.data["reward"]) and max(rewards) > 0
    assert np.array_equal(np.asarray(states[:-1]), store.data["agent_pos"])  # rendering changed no state

    # Training reads the store without the extra camera, and its identity is the same.
    lean = EpisodeStore.load(workdir / "cams.zarr", extra_cameras=False)
    assert "img_wrist_cam_left" not in lean.data and "img" in lean.data
    assert lean.fingerprint() == store.fingerprint()


def test_camera_names_are_checked(workdir, capsys):
    assert main(["demos", "--task", "PushT", "--episodes", "1", "--cameras", "side", "--quiet"]) == 2
    assert "task PushT has no camera 'side'; valid cameras: all, top" in one_error_line(capsys)
    assert main(["demos", "--task", "CloseBox", "--cameras", "all", "--no-images", "--quiet"]) == 2
    assert "drop --no-images" in one_error_line(capsys)
    assert not (workdir / "data").exists()


def test_scene_cameras_are_the_models():
    """What ``--cameras all`` records (the robomimic tasks are checked in tests/envs/test_robomimic.py)."""
    for task in [t for t, spec in TASKS.items() if spec.family in ("av_aloha", "closebox")]:
        model = make_env(task, render_pixels=False).unwrapped._camera_model
        assert get_task(task).cameras == tuple(model.camera(i).name for i in range(model.ncam)), task


def test_rewards_leave_training_unchanged(workdir, pusht_store_path, capsys):
    """Training sees the same stats and windows with or without rewards; a store from before
    rewards were recorded still trains."""
    old = EpisodeStore.load(pusht_store_path)
    assert "reward" not in old.data
    rewarded = EpisodeStore({**old.data, "reward": np.linspace(0, 1, old.n_steps, dtype=np.float32)},
                            old.episode_ends, dict(old.attrs))
    rewarded.save(workdir / "rewarded.zarr")
    assert EpisodeStore.load(workdir / "rewarded.zarr").attrs["stats"] == old.attrs["stats"]
    assert rewarded.fingerprint() == old.fingerprint()
    for obs_mode in ("state", "image"):
        windows = [WindowSampler(s, obs_mode, 16, 8).batch(np.arange(5)) for s in (old, rewarded)]
        assert windows[0].keys() == windows[1].keys()
        assert all(np.array_equal(windows[0][k], windows[1][k]) for k in windows[0])
    assert main(["train", *vita_state(pusht_store_path, 1), "--eval-every", "0"]) == 0
    assert "trained 1 steps" in capsys.readouterr().out
