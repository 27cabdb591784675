"""What a user of import/export, leaderboard and plot meets (issue 29, "Outputs and records"): a PushT
store survives robomimic export and import exactly (its `state` kept, no `done` made up), a LeRobot
export carries `next.done`, `import --help` does not limit robomimic to Can and Square, a directory
given as a robomimic file is named as one, and tables and figures land beside their input."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pyarrow.parquet as pq
import pytest
from helpers.cli import one_error_line
from helpers.tables import results_store, run_with_log

from vita_bench.cli import main
from vita_bench.datasets.lerobot_v3 import export_lerobot, import_lerobot
from vita_bench.datasets.robomimic_hdf5 import export_robomimic, import_robomimic
from vita_bench.datasets.store import EpisodeStore


def test_pusht_store_robomimic_round_trip_is_exact(tmp_path, pusht_store_path):
    original = EpisodeStore.load(pusht_store_path)
    assert "state" in original.data and "done" not in original.data
    export_robomimic(original, tmp_path / "pusht.hdf5")
    with h5py.File(tmp_path / "pusht.hdf5") as f:  # robomimic readers still find rewards and dones
        assert {"rewards", "dones", "obs"} <= set(f["data/demo_0"]) and "state" in f["data/demo_0/obs"]
    again = import_robomimic(tmp_path / "pusht.hdf5", "PushT")
    assert set(again.data) == set(original.data)
    assert np.array_equal(again.episode_ends, original.episode_ends)
    for key, value in original.data.items():
        assert again.data[key].dtype == value.dtype and np.array_equal(again.data[key], value), key


def test_lerobot_export_has_next_done_and_import_leaves_it_out(tmp_path, pusht_store_path):
    original = EpisodeStore.load(pusht_store_path)
    export_lerobot(original, tmp_path / "lr")
    info = json.loads((tmp_path / "lr" / "meta" / "info.json").read_text())
    assert info["features"]["next.done"]["dtype"] == "bool"
    done = np.asarray(pq.read_table(tmp_path / "lr" / "data" / "chunk-000" / "file-000.parquet")
                      .column("next.done").to_pylist())
    assert np.flatnonzero(done).tolist() == (original.episode_ends - 1).tolist()  # each episode's last frame
    again = import_lerobot(tmp_path / "lr", "PushT", images=False)
    assert set(again.data) == set(original.data) - {"img"}


def test_a_stores_own_done_is_exported_as_is(tmp_path, pusht_store_path):
    original = EpisodeStore.load(pusht_store_path)
    original.data["done"] = np.zeros(original.n_steps, np.float32)  # a store that says "never done"
    export_lerobot(original, tmp_path / "lr")
    again = import_lerobot(tmp_path / "lr", "PushT", images=False)
    assert np.array_equal(again.data["done"], original.data["done"])


def test_import_help_and_a_directory_given_as_a_robomimic_file(workdir, capsys):
    with pytest.raises(SystemExit):
        main(["import", "--help"])
    help_text = capsys.readouterr().out
    assert "Can or Square)" not in help_text and "any task" in " ".join(help_text.split())
    (workdir / "folder").mkdir()
    assert main(["import", "robomimic", "folder", "--task", "PushT"]) == 2
    assert "folder is a directory; give the HDF5 file" in one_error_line(capsys)
    (workdir / "file.txt").write_text("x")
    assert main(["import", "lerobot", "file.txt", "--task", "PushT"]) == 2
    assert "file.txt is a file; give the dataset's directory" in one_error_line(capsys)
    assert not (workdir / "data").exists()


def test_leaderboard_and_plots_land_beside_their_input(workdir, capsys):
    results = results_store(workdir / "exp" / "results.csv")
    assert main(["leaderboard", "--results", str(results)]) == 0
    assert main(["plot", "leaderboard", "--results", str(results)]) == 0
    assert (workdir / "exp" / "leaderboard.csv").is_file() and (workdir / "exp" / "leaderboard.png").is_file()
    run = run_with_log(workdir / "runs" / "a", [1.0, 0.5])
    other = run_with_log(workdir / "runs" / "b", [1.0, 0.7])
    assert main(["plot", "curves", str(run)]) == 0
    assert (run / "curves.png").is_file() and (run / "curves.svg").is_file()
    assert main(["plot", "curves", str(run), str(other / "train_log.csv")]) == 0
    assert (workdir / "runs" / "curves.png").is_file()
    assert not (workdir / "results").exists() and not (workdir / "plots").exists()  # nothing in the cwd
