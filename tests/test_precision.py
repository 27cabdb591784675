"""Inference precisions: each builds, predicts finite chunks near fp32, is recorded, and is kept apart."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from helpers.cli import one_error_line, vita_state
from helpers.policy import IMAGE_SPEC

from vita_bench import load_policy
from vita_bench.cli import main
from vita_bench.errors import UsageError
from vita_bench.evaluation import evaluate
from vita_bench.evaluation.efficiency import copy_bandwidth, resident_bytes, weight_bytes_read
from vita_bench.leaderboard.aggregate import leaderboard
from vita_bench.leaderboard.results import read_results
from vita_bench.policies import precision as precision_module
from vita_bench.policies.config import build_config
from vita_bench.policies.precision import apply_precision, check_precision, convert_policy
from vita_bench.policies.runner import PolicyRunner
from vita_bench.policies.vita import VITAConfig, VITAPolicy
from vita_bench.runspec import EvalProtocol

TOLERANCE = {"bf16": 0.05, "int8": 0.05}
"""Largest |chunk - fp32 chunk| allowed, as a fraction of the fp32 chunk's largest magnitude."""
CPU = torch.device("cpu")
TINY_VITA = {"latent_dim": "32", "flow_layers": "1", "decoder_blocks": "1", "time_sinusoid_dim": "16"}


def tiny_image_runner() -> PolicyRunner:
    torch.manual_seed(0)
    policy = VITAPolicy(build_config(VITAConfig, None, TINY_VITA), IMAGE_SPEC)
    unit = {"mean": [0.0] * 3, "std": [1.0] * 3, "min": [-1.0] * 3, "max": [1.0] * 3}
    stats = {"agent_pos": {k: v[:2] for k, v in unit.items()}, "action": unit}
    return PolicyRunner(policy, stats).eval()


@pytest.mark.parametrize("precision", ["bf16", "int8"])
def test_each_precision_predicts_finite_chunks_close_to_fp32(precision):
    reference = tiny_image_runner()
    runner = apply_precision(copy.deepcopy(reference), precision, allow_emulated=True)
    rng = np.random.default_rng(0)
    obs = {"state": rng.normal(size=(2, 2)).astype(np.float32), "image": rng.integers(0, 256, (2, 40, 40, 3), np.uint8)}
    torch.manual_seed(1)  # the same random crop for both
    expected = reference.predict_actions(obs)
    torch.manual_seed(1)
    actions = runner.predict_actions(obs)
    assert actions.shape == expected.shape == (2, 8, 3) and actions.dtype == np.float32
    assert np.isfinite(actions).all()
    assert np.abs(actions - expected).max() <= TOLERANCE[precision] * np.abs(expected).max()
    assert runner.precision == precision
    if precision == "bf16":
        conv = runner.policy.observer.backbone[0]
        assert conv.weight.dtype == torch.bfloat16 and conv.weight.is_contiguous(memory_format=torch.channels_last)
    else:
        assert resident_bytes(runner.policy.flow) < resident_bytes(reference.policy.flow) / 3  # int8 weights


def test_bf16_needs_native_support_on_the_cpu(monkeypatch):
    monkeypatch.setattr(precision_module, "native_bf16_cpu", lambda: False)
    with pytest.raises(UsageError, match="needs a CPU with native bf16 .*use fp32 or int8"):
        check_precision("bf16", CPU)
    check_precision("bf16", CPU, allow_emulated=True)
    monkeypatch.setattr(precision_module, "native_bf16_cpu", lambda: True)
    check_precision("bf16", CPU)
    with pytest.raises(UsageError, match="int8 .* CPU only, not on cuda"):
        check_precision("int8", torch.device("cuda"))
    with pytest.raises(UsageError, match="unknown precision 'fp16'; valid: fp32, bf16, int8"):
        EvalProtocol(precision="fp16")


def test_weight_bytes_read_counts_every_use_of_a_weight():
    net = torch.nn.Sequential(torch.nn.Linear(16, 32), torch.nn.GELU(), torch.nn.Linear(32, 8))
    x = torch.randn(1, 16)
    assert weight_bytes_read(lambda: net(x), net) == resident_bytes(net) == (16 * 32 + 32 + 32 * 8 + 8) * 4
    assert weight_bytes_read(lambda: net(net[0](x)[:, :16]), net) == resident_bytes(net) + (16 * 32 + 32) * 4
    int8 = convert_policy(copy.deepcopy(net), "int8", CPU)
    assert weight_bytes_read(lambda: int8(x), int8) == resident_bytes(int8) == 16 * 32 + 32 * 8 + (32 + 8) * 4


def test_copy_bandwidth_is_measured():
    assert copy_bandwidth(CPU, nbytes=4 * 2**20, repeats=2) > 1e8  # > 0.1 GB/s on any machine


def test_eval_int8_writes_its_own_row_and_leaderboard_line(pusht_store_path, workdir, monkeypatch):
    monkeypatch.setattr(evaluate, "LATENCY_CALLS", 3)  # the row, not the timing, is under test
    args = vita_state(pusht_store_path, 2, "--episodes", "1", "--envs", "1", "--vectorization", "sync")
    assert main(["train", *vita_state(pusht_store_path, 2), "--eval-every", "0"]) == 0
    assert main(["eval", *args]) == 0
    assert main(["eval", *args, "--precision", "int8"]) == 0
    rows = read_results("results/results.csv")
    assert rows.precision.tolist() == ["fp32", "int8"] and rows.protocol_id.nunique() == 2
    board = leaderboard(rows)
    assert sorted(board.precision) == ["fp32", "int8"] and (board.seeds == 1).all()
    predictor = load_policy(rows.checkpoint.iloc[0], precision="int8")  # the public load API takes it too
    assert predictor.runner.precision == "int8" and predictor.runner.policy.training is False


def test_bad_precision_is_one_error_line(capsys):
    with pytest.raises(SystemExit) as info:
        main(["eval", "--policy", "vita", "--task", "PushT", "--precision", "fp16"])
    assert info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "argument --precision: invalid choice: 'fp16'" in err[0]


def test_eval_refuses_emulated_bf16_before_any_work(monkeypatch, workdir, capsys):
    monkeypatch.setattr(precision_module, "native_bf16_cpu", lambda: False)
    assert main(["eval", "--policy", "vita", "--task", "PushT", "--device", "cpu", "--precision", "bf16"]) == 2
    assert "needs a CPU with native bf16" in one_error_line(capsys)
    assert not (workdir / "runs").exists()
