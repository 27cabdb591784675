"""Importers refuse malformed or inconsistent input in one line naming the file and the key, write nothing,
and never report success for a store their own validator would refuse (issue 28, items 6 and 10).

Every case starts from a valid input (tests/helpers/interchange.py) and breaks one thing.
"""

from __future__ import annotations

import json
import shutil

import h5py
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from helpers.cli import one_error_line
from helpers.files import tree
from helpers.interchange import can_file, import_command

from vita_bench.cli import main
from vita_bench.datasets.store import EpisodeStore


def replace(group, name, value):
    del group[name]
    group[name] = value


def _longer_actions(f):
    replace(f["data/demo_0"], "actions", np.zeros((5, 7)))
    f["data/demo_0"].attrs["num_samples"] = 5


def _action_width(f):
    replace(f["data/demo_0"], "actions", np.zeros((4, 5)))


def _four_channels(f):
    replace(f["data/demo_0/obs"], "agentview_image", np.zeros((4, 84, 84, 4), np.uint8))


def _no_joint_pos(f):
    del f["data/demo_1/obs/robot0_joint_pos"]


def _zero_length(f):
    demo = f["data/demo_0"]
    for name in ("actions", "rewards", "dones"):
        replace(demo, name, np.zeros((0, 7) if name == "actions" else (0,)))
    demo.attrs["num_samples"] = 0


def _actions_group(f):
    del f["data/demo_0/actions"]
    f["data/demo_0"].create_group("actions")["x"] = np.zeros(3)


def _env_args_not_json(f):
    f["data"].attrs["env_args"] = "{env_name: PickPlaceCan"


def _no_env_args(f):
    del f["data"].attrs["env_args"]


def _nan_action(f):
    actions = f["data/demo_1/actions"][:]
    actions[2, 3] = np.nan
    replace(f["data/demo_1"], "actions", actions)


def _inf_observation(f):
    state = f["data/demo_0/obs/object"][:]
    state[1, 0] = np.inf
    replace(f["data/demo_0/obs"], "object", state)


def _float_images(f):
    replace(f["data/demo_0/obs"], "agentview_image", np.linspace(0, 255000, 4 * 84 * 84 * 3).reshape(4, 84, 84, 3))


def _huge_value(f):  # finite in the file, inf once it is the store's float32
    replace(f["data/demo_0/obs"], "robot0_joint_vel", np.full((4, 7), 1e300))


ROBOMIMIC_CASES = {
    "actions length != obs length": (_longer_actions, "data/demo_0/rewards has 4 steps but the demo has 5"),
    "wrong action width": (_action_width, "data/demo_0/actions is (4, 5); expected (4, 7)"),
    "4-channel images": (_four_channels, "data/demo_0/obs/agentview_image is uint8 (4, 84, 84, 4)"),
    "missing robot0_joint_pos": (_no_joint_pos, "data/demo_1 has no obs/robot0_joint_pos"),
    "zero-length demo": (_zero_length, "data/demo_0/actions has no steps"),
    "actions as a group": (_actions_group, "data/demo_0/actions is an HDF5 group, not an array"),
    "env_args not JSON": (_env_args_not_json, "data.attrs['env_args'] is not JSON"),
    "no env_args": (_no_env_args, "has no data.attrs['env_args']"),
    "NaN action": (_nan_action, "data/demo_1/actions has a non-finite value (nan) at step 2"),
    "inf observation": (_inf_observation, "data/demo_0/obs/object has a non-finite value (inf) at step 1"),
    "float64 images 0..255000": (_float_images, "data/demo_0/obs/agentview_image is float64"),
    "a value beyond float32": (_huge_value, "data/demo_0/obs/robot0_joint_vel has a non-finite value (inf)"),
}


@pytest.mark.parametrize("case", ROBOMIMIC_CASES)
def test_malformed_robomimic_is_one_line_naming_file_and_key(workdir, capsys, case):
    mutate, expected = ROBOMIMIC_CASES[case]
    source = can_file(workdir / "can.hdf5")
    with h5py.File(source, "a") as f:
        mutate(f)
    before = tree(workdir)
    assert main(import_command("robomimic", source, "Can", workdir / "out" / "can.zarr")) == 2
    line = one_error_line(capsys)
    assert str(source) in line and expected in line, line
    assert tree(workdir) == before  # no output, no directory for it, the source as it was


def test_a_can_file_is_not_pusht_demonstrations(workdir, capsys):
    source = can_file(workdir / "can.hdf5", images=False)
    assert main(import_command("robomimic", source, "PushT", workdir / "out.zarr", "--no-images")) == 2
    assert "holds 'PickPlaceCan' demos; task PushT is 'PushT'" in one_error_line(capsys)
    assert not (workdir / "out.zarr").exists()


def test_a_valid_import_passes_the_stores_own_validator(workdir, capsys):
    source = can_file(workdir / "can.hdf5")
    assert main(import_command("robomimic", source, "Can", workdir / "can.zarr")) == 0
    store = EpisodeStore.load(workdir / "can.zarr")
    assert store.n_episodes == 2 and store.data["img"].dtype == np.uint8


# -- LeRobot -----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def lerobot_export(tmp_path_factory):
    """A LeRobot export of a 2-episode PushT store with images (made once; each test copies it)."""
    from helpers.stores import random_walk_store

    from vita_bench.datasets.lerobot_v3 import export_lerobot

    root = tmp_path_factory.mktemp("lerobot") / "pusht"
    export_lerobot(random_walk_store(n_episodes=2, steps=6), root)
    return root


DATA = "data/chunk-000/file-000.parquet"
VIDEO = "videos/observation.images.top/chunk-000/file-000.mp4"


def _edit_info(edit):
    def mutate(root):
        info = json.loads((root / "meta/info.json").read_text())
        edit(info)
        (root / "meta/info.json").write_text(json.dumps(info))
    return mutate


def _edit_table(edit):
    def mutate(root):
        pq.write_table(edit(pq.read_table(root / DATA)), root / DATA)
    return mutate


def _cut(relative):
    def mutate(root):
        data = (root / relative).read_bytes()
        (root / relative).write_bytes(data[:len(data) // 2])
    return mutate


def _nan_action(table):
    action = table.column("action").combine_chunks()
    values = action.flatten().to_numpy().copy()
    values[3] = np.nan
    return table.set_column(table.column_names.index("action"), "action",
                            pa.FixedSizeListArray.from_arrays(pa.array(values), action.type.list_size))


def _set(key, value):
    return _edit_info(lambda info: info.update({key: value}))


LEROBOT_CASES = {
    "data parquet cut in half": (_cut(DATA), f"{DATA} (a parquet data file) is malformed"),
    "random parquet": (lambda root: pq.write_table(pa.table({"a": [1, 2]}), root / DATA),
                       f"{DATA} has no column index, episode_index, action"),
    "info.json cut": (_cut("meta/info.json"), "meta/info.json is not JSON"),
    "info.json a list": (lambda root: (root / "meta/info.json").write_text("[1, 2]"), "holds a JSON list"),
    "no features": (_edit_info(lambda info: info.pop("features")), "meta/info.json has no features"),
    "wrong action shape": (_edit_info(lambda info: info["features"]["action"].update(shape=[3])),
                           "column action holds 2 values per frame; meta/info.json says shape [3]"),
    "dropped observation.state": (_edit_table(lambda t: t.drop(["observation.state"])),
                                  f"{DATA} has no column observation.state"),
    "mp4 cut in half": (_cut(VIDEO), "videos/observation.images.top"),
    "mp4 missing": (lambda root: (root / VIDEO).unlink(), "has no chunk-*/file-*.mp4"),
    "total_episodes 5 of 2": (_set("total_episodes", 5), "holds 2 episodes; meta/info.json total_episodes says 5"),
    "total_frames 999 of 12": (_set("total_frames", 999), "holds 12 frames; meta/info.json total_frames says 999"),
    "fps -3": (_set("fps", -3), "fps is -3; expected a finite number > 0"),
    "fps NaN": (_set("fps", float("nan")), "fps is nan"),
    "NaN actions": (_edit_table(_nan_action), "column action has a non-finite value (nan) at step 1"),
    "another task's export": (lambda root: pq.write_table(pa.table({"task_index": [0], "task": ["Can"]}),
                                                          root / "meta/tasks.parquet"),
                              "holds Can demonstrations (meta/tasks.parquet); task PushT needs its own"),
}


@pytest.mark.parametrize("case", LEROBOT_CASES)
def test_malformed_lerobot_is_one_line_naming_file_and_key(workdir, capsys, lerobot_export, case):
    mutate, expected = LEROBOT_CASES[case]
    source = workdir / "pusht"
    shutil.copytree(lerobot_export, source)
    mutate(source)
    before = tree(workdir)
    assert main(import_command("lerobot", source, "PushT", workdir / "out" / "pusht.zarr")) == 2
    line = one_error_line(capsys)
    assert str(source) in line and expected in line, line
    assert tree(workdir) == before
