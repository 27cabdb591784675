"""Data-parallel training in real gloo processes on the CPU: two launches of two ranks each.

``ddp_runs`` starts ``tests/helpers/ddp_worker.py`` under torchrun (its runs are listed there); the resume
test then goes through ``vita-bench train --nproc 2``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from helpers.cli import one_error_line, vita_state
from helpers.ddp_worker import EXACT, POLICIES

from vita_bench.cli import main
from vita_bench.training import trainer
from vita_bench.training.checkpoint import Checkpoint

# One worker runs the module: its tests share one torchrun launch (ddp_runs), and two ranks beside
# another worker's two would be four processes on two cores.
pytestmark = pytest.mark.xdist_group("ddp")

NO_EVAL = ["--eval-every", "0", "--device", "cpu"]

LOSS_RTOL = 1e-5
"""Two ranks of 4 rows and one process of 8 compute the same mean loss and, DDP averaging the two
ranks' gradients, the same gradients; only the order of float sums differs (float32 round-off is
~1e-7 relative; 4 Adam steps leave it far below 1e-5). It holds for ``EXACT``, whose loss draws no
noise: with VITA's flow matching term the ranks draw other flow times than one process would."""


@pytest.fixture(scope="module")
def ddp_runs(pusht_store_path, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ddp")
    tests = str(Path(__file__).parent)  # where the helpers package is, for the ranks' imports
    path = os.pathsep.join(filter(None, [tests, os.environ.get("PYTHONPATH")]))
    done = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
                           "-m", "helpers.ddp_worker", str(pusht_store_path), str(out)],
                          env={**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": path},
                          capture_output=True, text=True, timeout=600)
    # The worker's last run dies on purpose after its step-2 checkpoint; everything before it completed.
    assert done.returncode != 0 and (out / "split" / "last.pt").exists(), done.stderr[-4000:]
    assert Checkpoint.load(out / "split" / "last.pt").step == 2
    return out


def test_two_processes_give_the_loss_of_one_at_the_same_global_batch(ddp_runs, pusht_store_path, tmp_path,
                                                                      monkeypatch):
    init = trainer.TrainOptions.__init__
    monkeypatch.setattr(trainer.TrainOptions, "__init__", lambda self, *a, **k: init(self, *a, **{**k, "log_every": 1}))
    assert main(["train", *vita_state(pusht_store_path, 4, *EXACT, *NO_EVAL), "--run-dir", str(tmp_path)]) == 0
    one, two = pd.read_csv(tmp_path / "train_log.csv"), pd.read_csv(ddp_runs / "exact" / "train_log.csv")
    assert two.step.tolist() == one.step.tolist() == [1, 2, 3, 4]
    assert two.world_size.tolist() == [2] * 4 and one.world_size.tolist() == [1] * 4
    assert one.loss.iloc[-1] < one.loss.iloc[0]  # it trained: the steps' losses are not one number
    for column in ("loss", "loss_flc", "loss_fld", "loss_ae"):
        np.testing.assert_allclose(two[column], one[column], rtol=LOSS_RTOL, err_msg=column)


def test_only_rank_0_writes_and_every_rank_state_is_kept(ddp_runs):
    run = ddp_runs / "exact"
    assert {p.name for p in run.iterdir()} == {"last.pt", "train_log.csv", "config.json", ".last.pt.lock"}
    assert json.loads((run / "config.json").read_text())["world_size"] == 2
    ckpt = Checkpoint.load(run / "last.pt")
    assert ckpt.step == 4 and ckpt.world_size == 2 and ckpt.ema is not None
    (rank_1,) = ckpt.rng["ranks"]
    assert not torch.equal(rank_1["torch"], ckpt.rng["torch"])  # the ranks draw their own noise


@pytest.mark.parametrize("policy", sorted(POLICIES))
def test_every_builtin_trains_in_two_processes(ddp_runs, policy):
    ckpt = Checkpoint.load(ddp_runs / policy / "last.pt")
    assert ckpt.run.policy == policy and ckpt.step == 2 and ckpt.world_size == 2
    assert pd.read_csv(ddp_runs / policy / "train_log.csv").step.tolist() == [2]


def test_a_resumed_two_process_run_is_the_uninterrupted_one(ddp_runs, pusht_store_path, capfd):
    split, whole = ddp_runs / "split", ddp_runs / "whole"
    assert main(["train", *vita_state(pusht_store_path, 4, *NO_EVAL), "--run-dir", str(split), "--nproc", "2"]) == 0
    out = capfd.readouterr().out
    assert "resuming" in out and "from step 2 of 4" in out and out.count("trained 2 steps") == 1
    a, b = Checkpoint.load(whole / "last.pt"), Checkpoint.load(split / "last.pt")
    assert b.step == 4 and b.world_size == 2
    for key in a.model:
        assert torch.equal(a.model[key], b.model[key]), key
    for key in a.ema["model"]:
        assert torch.equal(a.ema["model"][key], b.ema["model"][key]), key


def test_a_global_batch_that_does_not_divide_is_one_line(workdir, pusht_store_path, capsys):
    args = ["train", *vita_state(pusht_store_path, 2, *NO_EVAL), "--batch-size", "6", "--nproc", "4"]
    assert main(args) == 2
    line = one_error_line(capsys)
    assert "--batch-size 6" in line and "does not divide by 4 processes" in line and "1, 2, 3, 6" in line
    assert not (workdir / "runs").exists()


def test_a_store_smaller_than_the_global_batch_is_one_line(workdir, pusht_store_path, capsys):
    args = ["train", *vita_state(pusht_store_path, 2, *NO_EVAL), "--batch-size", "128", "--nproc", "2"]
    assert main(args) == 2
    assert "fewer than the global batch 128" in one_error_line(capsys)


def test_only_train_runs_under_torchrun(monkeypatch, capsys):
    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setenv("RANK", "1")
    assert main(["eval", "--checkpoint", "x.pt"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("vita-bench (rank 1): error: `vita-bench eval` runs in one process")
