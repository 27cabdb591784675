"""Inference runtimes: one chunk of each built-in's graph matches eager fp32 (same noise), the ONNX
cache beside a checkpoint is reused and rebuilt, and what cannot run is refused in one line.

Tiny configs: state PushT for FM, DP and ACT, and VITA on 40x40 images cropped to 32x32 (the
random evaluation crop is a noise draw the graph takes as input). Each export or compilation takes
tens of seconds on a small CPU, so each test builds one or two graphs. Tolerance: |graph - eager| <=
1e-4 * max|eager| + 1e-5. Tests that need ONNX Runtime skip where the ``onnx`` extra is absent.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import shutil

import numpy as np
import pandas as pd
import pytest
import torch
from helpers.cli import one_error_line
from helpers.plug_policy import Plug
from helpers.policy import IMAGE_SPEC, STATE_SPEC
from torch import nn

import vita_bench
from vita_bench.cli import main
from vita_bench.errors import PluginError, UsageError
from vita_bench.evaluation import bench, efficiency
from vita_bench.policies import noise
from vita_bench.policies.act import ACTConfig, ACTPolicy
from vita_bench.policies.base import Policy
from vita_bench.policies.dp import DPConfig, DPPolicy
from vita_bench.policies.dp.modeling import ddpm_step
from vita_bench.policies.fm import FMConfig, FMPolicy
from vita_bench.policies.registry import PolicyEntry
from vita_bench.policies.runtimes import ExportError, GraphEngine, check_runtime
from vita_bench.policies.vita import VITAConfig, VITAPolicy
from vita_bench.runspec import EvalProtocol
from vita_bench.training.checkpoint import Checkpoint

CPU = torch.device("cpu")
HAS_ONNX = all(importlib.util.find_spec(m) is not None for m in ("onnxruntime", "onnx", "onnxscript"))
needs_onnx = pytest.mark.skipif(not HAS_ONNX, reason="the onnx extra (onnxruntime, onnx, onnxscript) is not installed")
RELATIVE, ABSOLUTE = 1e-4, 1e-5


def tiny_policy(name: str):
    torch.manual_seed(0)
    if name == "vita":
        config = VITAConfig(latent_dim=32, flow_layers=1, decoder_blocks=1, time_sinusoid_dim=16)
        return VITAPolicy(config, IMAGE_SPEC).eval()
    if name == "fm":
        config = FMConfig(variant="transformer", hidden_dim=32, num_layers=2, num_heads=4, time_sinusoid_dim=16,
                          dropout=0.0, state_hidden_dim=32)
        return FMPolicy(config, STATE_SPEC).eval()
    if name == "dp":
        return DPPolicy(DPConfig(down_dims=(16, 32, 64), step_embed_dim=16, state_hidden_dim=32), STATE_SPEC).eval()
    config = ACTConfig(dim_model=32, n_heads=4, dim_feedforward=64, n_encoder_layers=1, n_vae_encoder_layers=1,
                       state_hidden_dim=32, dropout=0.0)
    return ACTPolicy(config, STATE_SPEC).eval()


def observation(policy, batch: int) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(7)
    obs = {"state": torch.randn(batch, policy.spec.state_dim, generator=g)}
    if policy.spec.image_shape is not None:
        obs["image"] = torch.rand(batch, *policy.spec.image_shape, generator=g)
    return obs


def streams(batch: int) -> list[torch.Generator]:
    return [noise.episode_generator(100 + k) for k in range(batch)]


@torch.no_grad()
def chunks(policy, engine, part: str, batch: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Eager and engine output of ``part`` for the same inputs and the same per-row noise streams."""
    obs = observation(policy, batch)
    inputs = obs if part == "whole" else policy.encode_observation(obs)
    call = "predict_chunk" if part == "whole" else "predict_from_features"
    with noise.row_streams(streams(batch)):
        eager = getattr(policy, call)(inputs)
    with noise.row_streams(streams(batch)):
        graph = getattr(engine, call)(inputs)
    return eager, graph


def assert_close(eager: torch.Tensor, graph: torch.Tensor) -> None:
    assert graph.shape == eager.shape
    assert (graph - eager).abs().max() <= RELATIVE * eager.abs().max() + ABSOLUTE


def test_dp_step_is_diffusers_step_with_the_same_noise():
    policy = tiny_policy("dp")
    x, out = torch.randn(2, 16, 2), torch.randn(2, 16, 2)
    for t in (90, 10, 0):
        gens = [torch.Generator().manual_seed(k) for k in range(2)]
        expected = policy.scheduler.step(out, t, x, generator=gens).prev_sample
        gens = [torch.Generator().manual_seed(k) for k in range(2)]
        with noise.row_streams(gens):
            step_noise = noise.randn(2, 16, 2)
        assert torch.equal(ddpm_step(policy.scheduler, out, t, x, step_noise), expected)


def test_draws_are_recorded_and_replayed_from_the_streams():
    policy = tiny_policy("fm")
    obs = observation(policy, 2)
    with torch.no_grad(), noise.recording() as draws:
        policy.predict_chunk(obs)
    assert [d.kind for d in draws] == ["randn"] and draws[0].shape == (16, 2)
    with noise.row_streams(streams(2)):
        (replayed,) = noise.draw(draws, 2)
    with noise.row_streams(streams(2)):
        assert torch.equal(replayed, noise.randn(2, 16, 2))


@needs_onnx
@pytest.mark.parametrize("name", ["vita", "fm", "dp", "act"])
def test_onnx_chunk_matches_eager(name):
    policy = tiny_policy(name)
    engine = GraphEngine(policy, "onnx")
    for batch in (1, 3):  # one graph, any batch size
        assert_close(*chunks(policy, engine, "whole", batch))
    if name == "vita":  # the head-only graph (features in) of the bench's head figures
        assert_close(*chunks(policy, engine, "head", 2))


def test_compiled_chunk_matches_eager():
    policy = tiny_policy("fm")  # a small graph to compile, with start noise as an input
    assert_close(*chunks(policy, GraphEngine(policy, "compile"), "whole", 2))


class DrawsItsOwnNoise(Policy):
    """Hands the episode generators to its own sampler, which no traced graph can take as inputs."""

    name = "own-noise"

    def __init__(self):
        super().__init__(None, STATE_SPEC)
        self.observer = torch.nn.Linear(6, 4)
        self.head = torch.nn.Linear(4, 32)

    def encode_observation(self, obs):
        return self.observer(obs["state"])

    def predict_from_features(self, features):
        gens = noise.row_generators(features.shape[0])
        jitter = torch.randn(features.shape[0], 1, 1, generator=gens[0] if gens else None)
        return self.head(features).view(-1, 16, 2) + jitter

    def compute_loss(self, batch):
        raise NotImplementedError


@pytest.mark.parametrize("runtime", ["compile", pytest.param("onnx", marks=needs_onnx)])
def test_a_policy_that_cannot_be_traced_is_refused_naming_why(runtime):
    policy = DrawsItsOwnNoise().eval()
    with pytest.raises(ExportError, match=r"policy 'own-noise' cannot be traced as one graph \(whole\): "
                                          r"UntraceableNoise: the policy takes the noise generators itself"):
        GraphEngine(policy, runtime).predict_chunk({"state": torch.randn(1, 6)})
    assert issubclass(ExportError, PluginError)


def test_refusals_name_what_is_valid(monkeypatch):
    with pytest.raises(UsageError, match="unknown runtime 'tensorrt'; valid: eager, compile, onnx"):
        check_runtime("tensorrt", CPU)
    with pytest.raises(UsageError, match="--runtime openvino: OpenVINO is not wired into this version"):
        check_runtime("openvino", CPU)
    with pytest.raises(UsageError, match="--runtime compile takes fp32 or bf16"):
        check_runtime("compile", CPU, "int8")
    with pytest.raises(UsageError, match="unknown runtime 'jit'; valid: eager, compile, onnx"):
        EvalProtocol(runtime="jit")
    assert EvalProtocol().protocol_id != EvalProtocol(runtime="onnx").protocol_id
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "onnxruntime" else object())
    with pytest.raises(UsageError, match=r"--runtime onnx needs onnxruntime, not installed here .*"
                                         r"pip install 'vita-bench\[onnx\]'"):
        check_runtime("onnx", CPU)


def test_missing_runtime_is_one_error_line_before_any_work(vita_checkpoint, workdir, monkeypatch, capsys):
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "onnxruntime" else object())
    assert main(["eval", "--checkpoint", str(vita_checkpoint), "--episodes", "1", "--runtime", "onnx"]) != 0
    assert "--runtime onnx needs onnxruntime" in one_error_line(capsys)
    assert not (workdir / "results").exists()


@needs_onnx
def test_onnx_export_is_cached_beside_the_checkpoint_and_rebuilt_when_it_changes(vita_checkpoint, tmp_path):
    ckpt = tmp_path / "run" / "last.pt"
    ckpt.parent.mkdir()
    shutil.copy(vita_checkpoint, ckpt)
    obs = {"agent_pos": np.zeros(2, np.float32), "environment_state": np.zeros(16, np.float32)}
    eager = vita_bench.load_policy(ckpt).predict(obs)[0]
    first = vita_bench.load_policy(ckpt, runtime="onnx")
    assert np.allclose(first.predict(obs)[0], eager, rtol=1e-4, atol=1e-4)
    (graph,) = (tmp_path / "run" / "exports").glob("last.whole.*.onnx")
    assert first.runner.engine.reused == {"whole": False}
    again = vita_bench.load_policy(ckpt, runtime="onnx")
    again.predict(obs)
    assert again.runner.engine.reused == {"whole": True}
    # other contents in the same file: a new key, a new graph, the old one gone
    changed = Checkpoint.load(ckpt)
    dataclasses.replace(changed, step=changed.step + 1).save(ckpt)
    rebuilt = vita_bench.load_policy(ckpt, runtime="onnx")
    rebuilt.predict(obs)
    assert rebuilt.runner.engine.reused == {"whole": False}
    (new_graph,) = (tmp_path / "run" / "exports").glob("last.whole.*.onnx")
    assert new_graph != graph and not graph.exists()


@needs_onnx
def test_bench_gives_a_row_per_runtime_and_skips_what_a_runtime_does_not_take(tmp_path, monkeypatch, capsys):
    entries = {"plug": PolicyEntry("plug", "tests:Plug", "test-plugin", Plug)}
    monkeypatch.setattr(bench, "discover", lambda: entries)
    monkeypatch.setattr(bench, "load_policy_class", lambda name: entries[name].policy_class)
    monkeypatch.setattr(efficiency, "COPY_BUFFER_BYTES", 4 * 2**20)
    monkeypatch.setattr(bench, "last_level_cache_bytes", lambda device: None)  # so a roofline is computed,
    monkeypatch.setattr(bench, "operator_seconds", lambda device: 1e-9)  # not blanked as cache- or dispatch-bound
    efficiency.copy_bandwidth.cache_clear()
    out = tmp_path / "bench.csv"
    assert main(["bench", "--policies", "plug", "--precision", "fp32,int8,bf16", "--runtime", "eager,onnx",
                 "--image-size", "8x8", "--action-dim", "3", "--state-dim", "4", "--calls", "2", "--train-steps", "1",
                 "--batch-size", "2", "--device", "cpu", "--out", str(out)]) == 0
    efficiency.copy_bandwidth.cache_clear()
    assert "skipped bf16 with --runtime onnx: --runtime onnx takes fp32 or int8" in capsys.readouterr().out
    table = pd.read_csv(out)
    assert list(zip(table.precision, table.runtime)) == [("fp32", "eager"), ("fp32", "onnx"), ("int8", "eager"),
                                                         ("int8", "onnx"), ("bf16", "eager")]
    for onnx_row, eager_row in ((table.iloc[1], table.iloc[0]), (table.iloc[3], table.iloc[2])):
        assert onnx_row.roofline_x > 0 and onnx_row.head_latency_ms > 0 and pd.isna(onnx_row.train_step_ms)
        assert onnx_row.head_mib_read == eager_row.head_mib_read  # the same weights, the same roofline
    # int8 weights at one byte each: the Linear weights' bytes a quarter of fp32's, the biases' unchanged
    weights, biases = (sum(getattr(layer, kind).numel() for layer in (nn.Linear(4, 64), nn.Linear(64, 48)))
                       for kind in ("weight", "bias"))
    assert table.iloc[0].head_mib_read * 2**20 == 4 * (weights + biases)
    assert table.iloc[3].head_mib_read * 2**20 == weights + 4 * biases
    assert main(["bench", "--policies", "plug", "--runtime", "openvino", "--device", "cpu"]) == 2
    assert "--runtime openvino: OpenVINO is not wired into this version" in one_error_line(capsys)
