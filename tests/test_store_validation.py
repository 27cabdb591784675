"""EpisodeStore.load validates a store fully (one UsageError line per defect); check_fits and fingerprint."""

from __future__ import annotations

import dataclasses
import shutil

import numpy as np
import pytest
import zarr

from vita_bench.datasets.normalization import compute_stats
from vita_bench.datasets.store import LOWDIM_KEYS, EpisodeStore
from vita_bench.envs import get_task
from vita_bench.errors import UsageError


@pytest.fixture
def store_copy(tmp_path, pusht_store_path):
    """A writable copy of the valid PushT store and its zarr group, to break."""
    path = tmp_path / "broken.zarr"
    shutil.copytree(pusht_store_path, path)
    return path, zarr.open_group(str(path), mode="r+")


def load_error(path) -> str:
    with pytest.raises(UsageError) as info:
        EpisodeStore.load(path)
    message = str(info.value)
    assert "\n" not in message and str(path) in message
    return message


def test_the_valid_store_loads(pusht_store_path):
    store = EpisodeStore.load(pusht_store_path)
    assert store.n_episodes == 3 and store.path == pusht_store_path
    assert set(store.attrs["stats"]) == set(LOWDIM_KEYS)


@pytest.mark.parametrize("key", ["environment_state", "action"])
def test_missing_required_key(store_copy, key):
    path, root = store_copy
    del root["data"][key]
    message = load_error(path)
    assert f"no data/{key}" in message and "required keys: action, agent_pos, environment_state" in message


def test_missing_agent_pos(store_copy):
    path, root = store_copy
    del root["data"]["agent_pos"]
    del root["data"]["state"]  # with PushT's state (N, 5) left, it would read as a Diffusion Policy buffer
    assert "no data/agent_pos" in load_error(path)


def test_array_of_another_length(store_copy):
    path, root = store_copy
    root["data"].array("agent_pos", root["data"]["agent_pos"][:-1], overwrite=True)
    message = load_error(path)
    assert "data/agent_pos has 89 steps but data/action has 90" in message


def test_image_array_of_another_length(store_copy):
    path, root = store_copy
    root["data"].array("img", root["data"]["img"][:50], overwrite=True)
    assert "data/img has 50 steps" in load_error(path)


@pytest.mark.parametrize("ends, defect", [
    ([30, 60, 100], "ends at 100 but data/action has 90 steps"),
    ([30, 60, 80], "ends at 80 but data/action has 90 steps"),
    ([60, 30, 90], "not strictly increasing"),
    ([30, 30, 90], "not strictly increasing"),
    ([0, 30, 90], "starts at 0"),
    ([], "is empty"),
])
def test_bad_episode_ends(store_copy, ends, defect):
    path, root = store_copy
    root["meta"].array("episode_ends", np.asarray(ends, dtype=np.int64), overwrite=True)
    assert defect in load_error(path)


@pytest.mark.parametrize("ends", [np.array([30.0, 60.0, 90.0]), np.array([[30, 60, 90]])])
def test_episode_ends_not_a_1d_integer_array(store_copy, ends):
    path, root = store_copy
    root["meta"].array("episode_ends", ends, overwrite=True)
    assert "expected a 1-D integer array" in load_error(path)


def test_missing_episode_ends(store_copy):
    path, root = store_copy
    del root["meta"]["episode_ends"]
    assert "no meta/episode_ends" in load_error(path)


def test_corrupt_chunk(store_copy):
    path, _ = store_copy
    chunks = sorted(p for p in (path / "data" / "action").iterdir() if not p.name.startswith("."))
    chunks[0].write_bytes(b"not a blosc chunk" * 7)
    message = load_error(path)
    assert "data/action cannot be decoded" in message and "corrupt" in message


@pytest.mark.parametrize("key, value", [("action", np.nan), ("environment_state", np.inf), ("agent_pos", -np.inf)])
def test_non_finite_values(store_copy, key, value):
    path, root = store_copy
    arr = root["data"][key][:]
    arr[45, 1] = value
    arr[70, 0] = value
    root["data"][key] = arr
    message = load_error(path)
    assert f"data/{key} has a non-finite value ({value})" in message and "at index 45, episode 1" in message


def test_image_of_the_wrong_dtype_or_shape(store_copy):
    path, root = store_copy
    img = root["data"]["img"][:]
    root["data"].array("img", img.astype(np.float32), overwrite=True)
    message = load_error(path)
    assert "data/img is float32" in message and "expected uint8 (N, H, W, 3)" in message
    root["data"].array("img", img[..., :1], overwrite=True)
    assert "expected uint8 (N, H, W, 3)" in load_error(path)


def test_low_dimensional_array_of_the_wrong_rank(store_copy):
    path, root = store_copy
    root["data"].array("action", root["data"]["action"][:, 0], overwrite=True)
    assert "data/action has shape (90,); expected (N, D)" in load_error(path)


def test_store_without_stats_gets_them_computed(store_copy, pusht_store_path):
    path, root = store_copy
    del root.attrs["stats"]
    store = EpisodeStore.load(path)
    assert store.attrs["stats"] == compute_stats(store.data, LOWDIM_KEYS)
    assert store.attrs["stats"] == EpisodeStore.load(pusht_store_path).attrs["stats"]


def test_stats_missing_a_key(store_copy):
    path, root = store_copy
    stats = root.attrs["stats"]
    del stats["environment_state"]
    root.attrs["stats"] = stats
    assert "no entry for 'environment_state'" in load_error(path)


@pytest.mark.parametrize("mutate, defect", [
    (lambda s: s["action"].pop("std"), "stats['action'] needs fields mean, std, min, max"),
    (lambda s: s["action"].update(mean=[0.0]), "stats['action']['mean'] must be 2 finite numbers"),
    (lambda s: s["agent_pos"].update(max=["a", "b"]), "stats['agent_pos']['max'] must be 2 finite numbers"),
    (lambda s: s.update(action=[1, 2]), "stats['action'] needs fields"),
])
def test_malformed_stats(store_copy, mutate, defect):
    path, root = store_copy
    stats = root.attrs["stats"]
    mutate(stats)
    root.attrs["stats"] = stats
    message = load_error(path)
    assert "malformed normalization stats" in message and defect in message


def test_stats_not_a_dict(store_copy):
    path, root = store_copy
    root.attrs["stats"] = [1, 2, 3]
    assert "attrs['stats'] is list" in load_error(path)


# -- check_fits -------------------------------------------------------------------------------
def test_check_fits_accepts_its_own_task(pusht_store_path):
    store = EpisodeStore.load(pusht_store_path)
    store.check_fits(get_task("PushT"), with_images=True)
    store.check_fits(get_task("PushT"), with_images=False)


def test_check_fits_refuses_another_tasks_dimensions(pusht_store_path):
    store = EpisodeStore.load(pusht_store_path)
    with pytest.raises(UsageError) as info:
        store.check_fits(get_task("Can"), with_images=False, path="data/Can/demos.zarr")
    assert str(info.value) == ("episode store data/Can/demos.zarr holds task 'PushT' demonstrations "
                               "(action dim 2, state dim 2, env state dim 16); task Can needs action dim 7, "
                               "state dim 43, env state dim 14")


def test_check_fits_names_the_loaded_path_by_default(pusht_store_path):
    store = EpisodeStore.load(pusht_store_path)
    del store.attrs["task"]
    with pytest.raises(UsageError, match=f"^episode store {pusht_store_path} holds demonstrations "
                                         r"\(action dim 2, .*\); task CubeTransfer needs action dim 21"):
        store.check_fits(get_task("CubeTransfer"), with_images=False)


def test_check_fits_refuses_another_task_name_with_the_same_dimensions(pusht_store_path):
    store = EpisodeStore.load(pusht_store_path)
    twin = dataclasses.replace(get_task("PushT"), name="PushTwin")
    with pytest.raises(UsageError, match="holds task 'PushT' demonstrations; task PushTwin needs its own"):
        store.check_fits(twin, with_images=False)
    del store.attrs["task"]  # a store that does not say its task is judged by its dimensions
    store.check_fits(twin, with_images=False)


def test_check_fits_with_images(pusht_store_path):
    store = EpisodeStore.load(pusht_store_path)
    small = dataclasses.replace(get_task("PushT"), image_size=(84, 84))
    with pytest.raises(UsageError, match="holds 96x96 images; this run of task PushT needs 84x84"):
        store.check_fits(small, with_images=True)
    store.check_fits(small, with_images=False)
    del store.data["img"]
    with pytest.raises(UsageError, match=r"has no images \(data/img\)"):
        store.check_fits(get_task("PushT"), with_images=True)


# -- fingerprint ------------------------------------------------------------------------------
def test_fingerprint_is_stable_and_sees_the_actions(store_copy, pusht_store_path):
    path, root = store_copy
    store = EpisodeStore.load(pusht_store_path)
    fp = store.fingerprint()
    assert len(fp) == 16 and int(fp, 16) >= 0
    assert EpisodeStore.load(path).fingerprint() == fp == store.fingerprint()

    store.data["img"] = store.data["img"] // 2  # images are not hashed
    assert store.fingerprint() == fp
    store.data["action"] = store.data["action"].astype(np.float64)  # nor the dtype that holds the numbers
    assert store.fingerprint() == fp

    action = root["data"]["action"][:]
    action[17, 0] += 0.5
    root["data"]["action"] = action
    assert EpisodeStore.load(path).fingerprint() != fp
    ends = store.episode_ends.copy()
    ends[0] += 1
    assert dataclasses.replace(store, episode_ends=ends).fingerprint() != fp
