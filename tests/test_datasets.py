"""Episode stores (round trip, bad files, the DP replay-buffer layout), the window sampler, the
normalizer, and scripted demos that depend on episode seeds only."""

import numpy as np
import pytest
import torch

from vita_bench.datasets.demos import expert_trial, generate_demos
from vita_bench.datasets.normalization import Normalizer, compute_stats
from vita_bench.datasets.sampler import WindowSampler
from vita_bench.datasets.store import EpisodeStore
from vita_bench.errors import UsageError


def toy_store(lengths=(5, 20)):
    episodes = []
    for e, n in enumerate(lengths):
        t = np.arange(n, dtype=np.float32)
        episodes.append({
            "agent_pos": np.stack([t, t + 100 * e], 1),
            "environment_state": np.stack([-t, t * 0 + e], 1),
            "action": np.stack([t + 1000 * e, -t], 1),
            "img": np.full((n, 4, 4, 3), e, dtype=np.uint8),
        })
    store = EpisodeStore.from_episodes(episodes, {"task": "PushT"})
    store.attrs["stats"] = compute_stats(store.data, ("agent_pos", "environment_state", "action"))
    return store


def test_store_round_trip_and_overwrite(tmp_path):
    store = toy_store()
    path = store.save(tmp_path / "demos.zarr")
    loaded = EpisodeStore.load(path)
    assert loaded.episode_ends.tolist() == [5, 25]
    for key, value in store.data.items():
        np.testing.assert_array_equal(loaded.data[key], value)
    assert loaded.attrs["stats"]["action"]["max"] == store.attrs["stats"]["action"]["max"]
    np.testing.assert_array_equal(loaded.episode(1)["action"][:, 0], np.arange(20) + 1000)
    # Saving again replaces the store whole and leaves no temporary directories.
    toy_store((3,)).save(path)
    assert EpisodeStore.load(path).n_episodes == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demos.zarr"]


def test_missing_and_corrupt_store_give_usage_errors(tmp_path):
    with pytest.raises(UsageError, match="does not exist"):
        EpisodeStore.load(tmp_path / "nope.zarr")
    bad = tmp_path / "bad.zarr"
    bad.mkdir()
    (bad / ".zgroup").write_text("not json")
    with pytest.raises(UsageError, match="unreadable|corrupt"):
        EpisodeStore.load(bad)


def test_sampler_windows_pad_at_episode_end():
    store = toy_store()
    sampler = WindowSampler(store, "state", horizon=16, n_action_steps=8)
    # Episode 0 (5 steps) is shorter than the dropped tail: only its first frame starts a window.
    # Episode 1 (20 steps) contributes starts 5..16 (its last 8 frames are never starts).
    assert sampler.starts.tolist() == [0] + list(range(5, 17))
    batch = sampler.batch(np.array([0, len(sampler) - 1]))
    assert batch["state"].shape == (2, 4) and batch["action"].shape == (2, 16, 2)
    # Window at the start of episode 0: actions 0..4 then the last action repeated, marked as pad.
    np.testing.assert_array_equal(batch["action"][0, :, 1], -np.minimum(np.arange(16), 4))
    assert batch["action_is_pad"][0].tolist() == [False] * 5 + [True] * 11
    # Last window of episode 1 starts at its frame 11 and runs past the end by 7 frames.
    np.testing.assert_array_equal(batch["action"][1, :, 0], 1000 + np.minimum(np.arange(11, 27), 19))
    assert batch["action_is_pad"][1].sum() == 7
    # Windows never mix episodes.
    assert (batch["action"][0, :, 0] < 1000).all()


def test_sampler_image_mode_and_epochs():
    store = toy_store()
    sampler = WindowSampler(store, "image", horizon=16, n_action_steps=8)
    batch = next(sampler.iterate(4, seed=0))
    assert batch["image"].shape == (4, 4, 4, 3) and batch["image"].dtype == np.uint8
    assert batch["state"].shape == (4, 2)  # image mode observes agent_pos only


@pytest.mark.parametrize("mode", ["mean_std", "min_max"])
def test_normalizer_round_trip(mode):
    store = toy_store()
    norm = Normalizer({"action": store.attrs["stats"]["action"]}, mode)
    x = torch.as_tensor(store.data["action"])
    xn = norm.normalize("action", x)
    torch.testing.assert_close(norm.unnormalize("action", xn), x, rtol=1e-5, atol=1e-3)
    if mode == "min_max":
        assert xn.min() >= -1 - 1e-6 and xn.max() <= 1 + 1e-6
    else:
        torch.testing.assert_close(xn.mean(0), torch.zeros(2), atol=1e-4, rtol=0)


def test_diffusion_policy_pusht_replay_buffer_reads_as_a_store(tmp_path, pusht_store_path):
    """A store in DP's PushT layout (img float, state, keypoint, action) loads with our keys."""
    import zarr

    ours = EpisodeStore.load(pusht_store_path)
    root = zarr.open_group(str(tmp_path / "pusht_cchi_v7_replay.zarr"), mode="w")
    data = root.create_group("data")
    data.array("img", ours.data["img"].astype(np.float32))
    data.array("state", ours.data["state"])
    data.array("keypoint", np.zeros((ours.n_steps, 9, 2), dtype=np.float32))
    data.array("action", ours.data["action"])
    root.create_group("meta").array("episode_ends", ours.episode_ends)

    loaded = EpisodeStore.load(tmp_path / "pusht_cchi_v7_replay.zarr")
    np.testing.assert_array_equal(loaded.data["img"], ours.data["img"])
    np.testing.assert_array_equal(loaded.data["agent_pos"], ours.data["agent_pos"])
    # The env's own keypoints are recovered from the block pose alone.
    np.testing.assert_allclose(loaded.data["environment_state"], ours.data["environment_state"], atol=1e-2)
    assert set(loaded.attrs["stats"]) == {"agent_pos", "environment_state", "action"}


def test_demos_depend_on_episode_seeds_only_not_on_workers():
    one, report = generate_demos("PushT", 3, seed=0, with_images=False, progress=False, workers=1)
    two, _ = generate_demos("PushT", 3, seed=0, with_images=False, progress=False, workers=2)
    later, _ = generate_demos("PushT", 2, seed=1, with_images=False, progress=False)  # in this process
    assert report.kept == 3 and one.attrs["attempts"] == two.attrs["attempts"]
    assert set(one.data) == {"action", "agent_pos", "environment_state", "reward", "state"}
    for key in one.data:
        np.testing.assert_array_equal(one.data[key], two.data[key])
    ends = one.episode_ends
    np.testing.assert_array_equal(one.data["action"][ends[0]:], later.data["action"])  # seeds 1, 2

    trial = expert_trial("PushT", 3, seed=0, workers=2)
    assert trial["successes"] == 3 and trial["failed_seeds"] == [] and trial["wilson95"][1] == 1.0
    assert trial["mean_length"] == pytest.approx(ends[-1] / 3)
