"""`vita-bench eval` from nothing (demos, training, evaluation) on every task family, tiny budgets.

The paper's setting (image + proprio) is exercised on ThreadNeedle, the project's headline task;
the other tasks run with state observations to keep the suite short.
"""

import pandas as pd
import pytest

from vita_bench.cli import main

TINY = ["--set", "latent_dim=32", "--set", "flow_layers=1", "--set", "decoder_blocks=1",
        "--set", "state_hidden_dim=32", "--steps", "2", "--batch-size", "4", "--demo-episodes", "1",
        "--demo-workers", "1", "--episodes", "1", "--envs", "1", "--vectorization", "sync", "--quiet"]
"""One demo, one episode, one process: a demo worker pool would start processes and finish episodes no
one needs (demos in worker processes: test_datasets.py and the PushT case of test_cpu_image_recipe.py)."""


@pytest.mark.parametrize("task, obs", [
    ("ThreadNeedle", "image"),
    ("CubeTransfer", "state"),
    ("SlotInsertion", "state"),
    ("HookPackage", "state"),
    ("PourTestTube", "state"),
    ("Can", "state"),
    ("Square", "state"),
    ("CloseBox", "state"),
])
def test_eval_trains_and_evaluates_from_scratch(tmp_path, monkeypatch, capsys, task, obs):
    monkeypatch.chdir(tmp_path)
    assert main(["eval", "--policy", "vita", "--task", task, "--obs", obs, *TINY]) == 0
    out = capsys.readouterr().out
    assert "generating 1 scripted" in out and "no complete checkpoint" in out and "training it for 2 steps" in out
    row = pd.read_csv(tmp_path / "results" / "results.csv").iloc[0]
    assert row.task == task and row.obs_mode == obs and row.episodes == 1 and row.checkpoint_step == 2
