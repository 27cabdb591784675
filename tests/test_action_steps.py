"""`vita-bench eval --action-steps K`: the receding horizon as part of the evaluation protocol."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from helpers.cli import one_error_line

from vita_bench.cli import main
from vita_bench.errors import UsageError
from vita_bench.evaluation import evaluate
from vita_bench.evaluation.evaluate import sample_observation
from vita_bench.leaderboard.aggregate import compact, leaderboard
from vita_bench.leaderboard.results import read_results
from vita_bench.runspec import EvalProtocol
from vita_bench.training.checkpoint import Checkpoint

QUICK = ["--episodes", "2", "--envs", "1", "--vectorization", "sync", "--quiet"]


def test_the_runner_executes_the_first_k_actions_of_each_chunk(vita_checkpoint):
    runner = Checkpoint.load(vita_checkpoint).build_runner()
    obs = {k: v.numpy() for k, v in sample_observation(runner).items()}
    full = runner.predict_actions(obs, [torch.Generator().manual_seed(0)])
    assert full.shape == (1, 8, 2)  # the class's n_action_steps
    runner.set_action_steps(12)
    longer = runner.predict_actions(obs, [torch.Generator().manual_seed(0)])
    assert longer.shape == (1, 12, 2) and np.allclose(longer[:, :8], full)
    for bad in (0, 17):
        with pytest.raises(UsageError, match=f"--action-steps {bad}: policy 'vita' predicts chunks of 16 action"
                                             r"\(s\); valid: 1 to 16"):
            runner.set_action_steps(bad)


def test_the_default_protocol_keeps_its_id_and_k_makes_another():
    assert EvalProtocol().protocol_id == EvalProtocol(action_steps=None).protocol_id
    assert len({EvalProtocol(action_steps=k).protocol_id for k in (None, 4, 12)}) == 3
    with pytest.raises(UsageError, match="--action-steps must be at least 1, got 0"):
        EvalProtocol(action_steps=0)


def test_eval_records_the_steps_in_its_row_and_never_merges_two_of_them(vita_checkpoint, workdir, monkeypatch, capsys):
    monkeypatch.setattr(evaluate, "LATENCY_CALLS", 3)  # the row, not the timing, is under test
    flags = ["eval", "--checkpoint", str(vita_checkpoint), *QUICK]
    assert main(flags) == 0
    assert main([*flags, "--action-steps", "12"]) == 0
    rows = read_results("results/results.csv")
    assert rows.action_steps.tolist() == [8, 12] and rows.protocol_id.nunique() == 2
    assert sorted(leaderboard(rows).action_steps) == [8, 12]
    printed = compact(leaderboard(rows))  # the printed table tells the protocols apart
    assert sorted(printed["action steps"]) == ["12", "8"] and printed["eval seed"].tolist() == [100000, 100000]
    older = rows.assign(action_steps=float("nan")).iloc[:1]  # a row from before the column
    assert compact(leaderboard(older))["action steps"].tolist() == ["default"]
    before = open("results/results.csv", "rb").read()
    capsys.readouterr()
    assert main([*flags, "--action-steps", "20"]) == 2
    assert "valid: 1 to 16" in one_error_line(capsys)
    assert open("results/results.csv", "rb").read() == before  # nothing written, nothing lost


def test_a_row_at_another_k_carries_no_best_periodic_rate_of_the_policys_own_k(vita_checkpoint, tmp_path, monkeypatch):
    monkeypatch.setattr(evaluate, "LATENCY_CALLS", 3)
    ckpt = Checkpoint.load(vita_checkpoint)
    ckpt.best_success, ckpt.best_episodes, ckpt.best_step = 0.5, 2, 2  # as if periodic evaluations had run (at K = 8)
    path = ckpt.save(tmp_path / "last.pt")
    rows = {k: evaluate.evaluate_checkpoint(path, EvalProtocol(episodes=1, action_steps=k), num_envs=1,
                                            vectorization="sync", progress=False).row for k in (None, 8, 12)}
    assert [(rows[k].best_success_rate, rows[k].best_success_step) for k in (None, 8)] == [(0.5, 2), (0.5, 2)]
    assert (rows[12].best_success_rate, rows[12].best_success_episodes, rows[12].best_success_step) == (None, None, None)
