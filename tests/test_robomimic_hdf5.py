"""Robomimic HDF5 import/export: a file built here imports and trains; store -> HDF5 -> store is exact."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest
from helpers.cli import TINY, one_error_line

from vita_bench.cli import main
from vita_bench.datasets.robomimic_hdf5 import AGENT_POS_PARTS, export_robomimic, import_robomimic
from vita_bench.datasets.store import EpisodeStore

LENGTHS = (6, 9)


def robomimic_file(path, rng, with_site=False):
    """A robomimic-layout Can file as robomimic publishes them (no eef_quat_site, OpenGL images)."""
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        data.attrs["env_args"] = json.dumps({"env_name": "PickPlaceCan", "type": 1, "env_kwargs": {}})
        for k, n in enumerate(LENGTHS):
            demo = data.create_group(f"demo_{k}")
            demo["actions"] = rng.uniform(-1, 1, (n, 7))
            demo["rewards"] = (np.arange(n) == n - 1).astype(float)
            demo["dones"] = (np.arange(n) == n - 1).astype(np.int64)
            for name, width in AGENT_POS_PARTS:
                if name != "robot0_eef_quat_site" or with_site:
                    demo[f"obs/{name}"] = rng.normal(size=(n, width))
            demo["obs/object"] = rng.normal(size=(n, 14))
            demo["obs/agentview_image"] = rng.integers(0, 256, (n, 84, 84, 3), dtype=np.uint8)
            demo["obs/robot0_eye_in_hand_image"] = rng.integers(0, 256, (n, 84, 84, 3), dtype=np.uint8)
    return path


def test_import_maps_keys_and_trains(workdir, capsys):
    rng = np.random.default_rng(0)
    source = robomimic_file(workdir / "can.hdf5", rng)
    assert main(["import", "robomimic", str(source), "--task", "Can"]) == 0
    assert "used obs/robot0_eef_quat in its place" in capsys.readouterr().out
    store = EpisodeStore.load(workdir / "data" / "Can" / "robomimic-can.zarr")
    assert store.episode_ends.tolist() == np.cumsum(LENGTHS).tolist() and store.data["agent_pos"].shape[1] == 43
    with h5py.File(source) as f:
        demo = f["data/demo_1"]
        start = LENGTHS[0]
        assert np.array_equal(store.data["img"][start:], demo["obs/agentview_image"][:][:, ::-1])  # flipped upright
        assert np.array_equal(store.data["img_robot0_eye_in_hand"][start:],
                              demo["obs/robot0_eye_in_hand_image"][:][:, ::-1])
        assert np.array_equal(store.data["agent_pos"][start:, 35:39], demo["obs/robot0_eef_quat"][:].astype(np.float32))
        assert np.array_equal(store.data["reward"][start:], demo["rewards"][:].astype(np.float32))

    assert main(["train", "--policy", "vita", "--task", "Can", "--obs", "state", "--demos-path",
                 str(workdir / "data" / "Can" / "robomimic-can.zarr"), *TINY, "--steps", "2", "--eval-every", "0"]) == 0
    assert "trained 2 steps" in capsys.readouterr().out


def test_store_to_hdf5_to_store_is_exact(tmp_path):
    rng = np.random.default_rng(1)
    original = import_robomimic(robomimic_file(tmp_path / "a.hdf5", rng, with_site=True), "Can")
    original.save(tmp_path / "a.zarr")
    original = EpisodeStore.load(tmp_path / "a.zarr")
    export_robomimic(original, tmp_path / "b.hdf5")
    again = import_robomimic(tmp_path / "b.hdf5", "Can")
    assert np.array_equal(again.episode_ends, original.episode_ends)
    assert set(again.data) == set(original.data) == {"action", "agent_pos", "environment_state", "img", "reward", "done",
                                                     "img_robot0_eye_in_hand"}
    for key, value in original.data.items():
        assert again.data[key].dtype == value.dtype and np.array_equal(again.data[key], value), key


def test_wrong_robosuite_env_is_one_line(workdir, capsys):
    source = robomimic_file(workdir / "can.hdf5", np.random.default_rng(2))
    assert main(["import", "robomimic", str(source), "--task", "Square"]) == 2
    assert "holds 'PickPlaceCan' demos; task Square is robosuite's 'NutAssemblySquare'" in one_error_line(capsys)
    with pytest.raises(Exception, match="does not exist"):
        import_robomimic(workdir / "none.hdf5", "Can")


def test_store_to_lerobot_v3_to_store(tmp_path, pusht_store_path):
    """Every low-dimensional array exactly; images through the video within a few levels."""
    import pyarrow.parquet as pq

    from vita_bench.datasets.lerobot_v3 import export_lerobot, import_lerobot

    original = EpisodeStore.load(pusht_store_path)
    original.data["reward"] = np.random.default_rng(0).random(original.n_steps).astype(np.float32)
    original.data["img_side"] = original.data["img"][:, ::-1].copy()  # another camera (as demos --cameras)
    export_lerobot(original, tmp_path / "lerobot")
    info = json.loads((tmp_path / "lerobot" / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["total_frames"] == original.n_steps
    assert {"observation.state", "observation.environment_state", "action", "observation.images.top",
            "observation.images.side", "next.reward", "vita_bench.state"} <= set(info["features"])
    episodes = pq.read_table(tmp_path / "lerobot" / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
    assert episodes.column("dataset_to_index").to_pylist() == original.episode_ends.tolist()

    again = import_lerobot(tmp_path / "lerobot", "PushT")
    assert np.array_equal(again.episode_ends, original.episode_ends) and set(again.data) == set(original.data)
    for key, value in original.data.items():
        if key not in ("img", "img_side"):
            assert again.data[key].dtype == value.dtype and np.array_equal(again.data[key], value), key
    for key in ("img", "img_side"):
        error = np.abs(again.data[key].astype(int) - original.data[key].astype(int))
        assert again.data[key].shape == original.data[key].shape and error.max() <= 4 and error.mean() < 1, key


def test_lerobot_cli_round_trip(workdir, pusht_store_path, capsys):
    assert main(["export", "lerobot", str(pusht_store_path), "--out", "lr"]) == 0
    assert main(["import", "lerobot", "lr", "--task", "PushT", "--no-images", "--out", "back.zarr"]) == 0
    back = EpisodeStore.load(workdir / "back.zarr")
    assert "img" not in back.data and np.array_equal(back.data["action"], EpisodeStore.load(pusht_store_path).data["action"])
    assert main(["import", "lerobot", "lr", "--task", "Can"]) == 2
    assert "task Can needs" in one_error_line(capsys)
