"""A demo store with a chunk file deleted is refused in one line naming the array, instead of
training on zarr's fill values (zeros)."""

from __future__ import annotations

import shutil

import pytest
import zarr
from helpers.cli import one_error_line, vita_state

from vita_bench.cli import main
from vita_bench.datasets.store import EpisodeStore
from vita_bench.errors import UsageError


@pytest.mark.parametrize("array", ["data/action", "data/agent_pos", "meta/episode_ends"])
def test_a_missing_chunk_file_is_refused(tmp_path, pusht_store_path, array):
    path = tmp_path / "store.zarr"
    shutil.copytree(pusht_store_path, path)
    arr = zarr.open_group(str(path), mode="r")[array]
    assert arr.nchunks_initialized == arr.nchunks
    (path / array / "0" if arr.ndim == 1 else path / array / "0.0").unlink()
    with pytest.raises(UsageError) as info:
        EpisodeStore.load(path)
    message = str(info.value)
    assert "\n" not in message and f"{array} lacks 1 of its {arr.nchunks} chunk files" in message, message
    assert f"(first: {array}/0" in message


def test_training_on_a_store_with_a_missing_chunk_is_one_line(workdir, pusht_store_path, capsys):
    path = workdir / "store.zarr"
    shutil.copytree(pusht_store_path, path)
    (path / "data" / "action" / "0.0").unlink()
    assert main(["train", *vita_state(path, 2, "--eval-every", "0")]) == 2
    assert "data/action lacks 1 of its" in one_error_line(capsys)
    assert not (workdir / "runs").exists()
