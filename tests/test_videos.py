"""Rollout videos and eval_info.json: recording leaves the outcomes alone, files decode at the right size."""

from __future__ import annotations

import json

import av
import numpy as np
import pandas as pd
import pytest
from helpers.cli import vita_state

from vita_bench.cli import main
from vita_bench.evaluation.video import VideoRequest, make_video_env


def decoded(path) -> np.ndarray:
    with av.open(str(path)) as container:
        return np.stack([f.to_ndarray(format="rgb24") for f in container.decode(video=0)])


def test_eval_videos_keep_outcomes_and_decode(workdir, pusht_store_path):
    args = ["eval", *vita_state(pusht_store_path, 2), "--episodes", "2", "--envs", "2", "--vectorization", "sync"]
    assert main(args) == 0
    assert main([*args, "--videos", "2"]) == 0

    rows = pd.read_csv(workdir / "results" / "results.csv")
    episodes = pd.read_csv(workdir / "results" / "results_episodes.csv")
    plain, recorded = (episodes[episodes.row_id == r].reset_index(drop=True) for r in rows.row_id)
    for column in ("seed", "success", "length", "metric"):
        assert plain[column].tolist() == recorded[column].tolist(), column

    evals = workdir / "results" / "results_evals"
    info = json.loads((evals / rows.row_id[0] / "eval_info.json").read_text())
    assert [e["seed"] for e in info["per_episode"]] == plain.seed.tolist() and info["video_paths"] == []
    assert info["aggregated"]["pc_success"] == 100 * rows.success_rate[0]
    info = json.loads((evals / rows.row_id[1] / "eval_info.json").read_text())
    assert len(info["video_paths"]) == 2
    for path, episode in zip(info["video_paths"], recorded.itertuples()):
        outcome = "success" if episode.success else "failure"
        assert path == f"videos/episode{episode.episode:03d}_seed{episode.seed}_{outcome}_{episode.length}steps.mp4"
        frames = decoded(evals / rows.row_id[1] / path)
        assert frames.shape == (episode.length + 1, 256, 256, 3)  # the reset frame, then one per step
    assert not [p for p in evals.iterdir() if p.name.startswith(".")]  # no staging left behind


def test_video_selection_is_by_episode_index():
    outcomes = {3: False, 0: True, 2: False, 1: True, 5: False}
    assert VideoRequest(2, "failures").kept(outcomes) == [2, 3]
    assert VideoRequest(5, "successes").kept(outcomes) == [0, 1]
    assert VideoRequest(2, "first").may_keep(1) and not VideoRequest(2, "first").may_keep(2)
    with pytest.raises(Exception, match="valid: first, failures, successes"):
        VideoRequest(1, "best").validate()


@pytest.mark.parametrize("task, shape", [("CloseBox", (256, 256, 3)), ("CubeTransfer", (240, 640, 3))])
def test_mujoco_view_renders_apart_from_the_policy_camera(task, shape):
    env = make_video_env(task, render_pixels=True)
    try:
        obs, _ = env.reset(seed=0)
        assert env.video_frame() is None  # off until the recorder turns it on
        env.recording = True
        frame = env.video_frame()
        again, _ = env.reset(seed=0)
        assert frame.shape == shape and frame.dtype == np.uint8 and frame.std() > 0
        camera = next(iter(obs["pixels"]))
        assert np.array_equal(obs["pixels"][camera], again["pixels"][camera])
    finally:
        env.close()


def test_demo_videos_show_the_stored_episodes(workdir):
    from vita_bench.datasets.store import EpisodeStore

    out = workdir / "demos.zarr"
    assert main(["demos", "--task", "PushT", "--episodes", "1", "--no-images", "--workers", "1", "--quiet",
                 "--out", str(out), "--videos", "1", "--videos-of", "successes"]) == 0
    store = EpisodeStore.load(out)
    (video,) = (workdir / "demos_videos").iterdir()
    length = int(store.episode_ends[0])
    seed = store.attrs["seed"] + store.attrs["attempts"] - 1  # the one success is the last attempt
    assert video.name.endswith(f"_seed{seed}_success_{length}steps.mp4")
    assert decoded(video).shape == (length + 1, 256, 256, 3)
