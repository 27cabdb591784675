"""``--runtime onnx --precision int8``: ONNX Runtime's int8 of the exported graph (convolutions
static, calibrated on the task's expert observations; matrix products dynamic), cached beside the
checkpoint and keyed by its calibration set.

Tiny policies: the shared state-PushT VITA checkpoint (its expert's episodes are the calibration
set) and VITA on 40x40 images cropped to 32x32 (convolutions quantized too). Tolerance of int8
chunks against eager fp32, over a few observations: max |int8 - fp32| <= 0.12 * max |fp32|
(measured: a few percent, the error being about the same in absolute terms whatever a chunk's size;
a graph that computed something else, or took other noise, would be off by the chunks' whole
magnitude). Each export and quantization takes seconds to tens of seconds. Skipped where the ``onnx`` extra is absent.
"""

from __future__ import annotations

import importlib.util
import shutil

import numpy as np
import pytest
import torch
from helpers.cli import one_error_line
from helpers.policy import STATE_SPEC
from test_runtimes import chunks, tiny_policy

import vita_bench
from vita_bench.cli import main
from vita_bench.errors import UsageError
from vita_bench.evaluation.evaluate import file_sha256
from vita_bench.policies import noise
from vita_bench.policies.base import Policy
from vita_bench.policies.runtimes import (
    ExportError,
    GraphEngine,
    apply_inference,
    calibration,
    check_runtime,
    int8_graph,
)
from vita_bench.policies.runtimes.cache import ExportCache
from vita_bench.policies.runtimes.calibration import expert_calibration, expert_observations, synthetic_calibration
from vita_bench.training.checkpoint import Checkpoint

CPU = torch.device("cpu")
HAS_ONNX = all(importlib.util.find_spec(m) is not None for m in ("onnxruntime", "onnx", "onnxscript"))
pytestmark = pytest.mark.skipif(not HAS_ONNX, reason="the onnx extra (onnxruntime, onnx, onnxscript) is not installed")
TOLERANCE = 0.12
OBS = {"agent_pos": np.zeros(2, np.float32), "environment_state": np.zeros(16, np.float32)}


@pytest.fixture
def checkpoint(vita_checkpoint, tmp_path):
    """A copy of the shared checkpoint (its graphs are cached beside it)."""
    path = tmp_path / "run" / "last.pt"
    path.parent.mkdir()
    shutil.copy(vita_checkpoint, path)
    return path


def exports(checkpoint, label: str) -> list:
    return sorted((checkpoint.parent / "exports").glob(f"last.{label}.*.onnx"))


def test_int8_graph_is_cached_reused_and_keyed_by_its_calibration_set(checkpoint, monkeypatch):
    first = vita_bench.load_policy(checkpoint, runtime="onnx", precision="int8")
    action = first.predict(OBS)[0]
    assert first.runner.engine.reused == {"whole": False}
    (fp32_graph,), (int8_graph_path,) = exports(checkpoint, "whole"), exports(checkpoint, "whole-int8")

    def must_not_run(*_args, **_kwargs):
        raise AssertionError("called although the graph is cached")

    # a second load neither rolls out the expert, nor exports, nor quantizes again
    monkeypatch.setattr(calibration, "expert_observations", must_not_run)
    monkeypatch.setattr(int8_graph, "quantize_int8", must_not_run)
    again = vita_bench.load_policy(checkpoint, runtime="onnx", precision="int8")
    assert np.array_equal(again.predict(OBS)[0], action)  # the same graph
    assert again.runner.engine.reused == {"whole": True}

    # another calibration set: another key, so a new int8 graph, quantized from the cached fp32 graph
    monkeypatch.undo()
    monkeypatch.setattr("vita_bench.policies.runtimes.trace_part", must_not_run)
    ckpt = Checkpoint.load(checkpoint)
    cache = ExportCache.beside(checkpoint, file_sha256(checkpoint))
    runner = ckpt.build_runner()
    other = apply_inference(runner, "int8", "onnx", cache, expert_calibration(runner, count=8))
    other.predict_actions({"state": np.zeros((1, runner.spec.state_dim), np.float32)})
    assert other.engine.reused == {"whole": False}
    (new_int8,) = exports(checkpoint, "whole-int8")
    assert new_int8 != int8_graph_path and not int8_graph_path.exists()  # the earlier set's graph replaced
    assert exports(checkpoint, "whole") == [fp32_graph]  # the fp32 graph beside it, kept
    def key(calibration):
        return cache.key("onnx", "int8", "whole", {"calibration": calibration.identity, "scheme": int8_graph.SCHEME})

    default, eight = key(expert_calibration(runner)), key(expert_calibration(runner, count=8))
    assert default in int8_graph_path.name and eight in new_int8.name
    assert key(expert_calibration(runner, seed=5)) not in (default, eight)


@torch.no_grad()
def test_int8_chunk_of_a_checkpoint_is_near_eager_fp32_on_held_out_expert_observations(checkpoint):
    ckpt = Checkpoint.load(checkpoint)
    eager = ckpt.build_runner().eval()
    int8 = apply_inference(ckpt.build_runner(), "int8", "onnx",
                           ExportCache.beside(checkpoint, file_sha256(checkpoint)))
    worst = scale = 0.0
    for k, obs in enumerate(expert_observations(eager, 8, seed=400_000)):  # not the calibration seeds
        with noise.row_streams([noise.episode_generator(k)]):
            reference = eager.policy.predict_chunk(obs)
        with noise.row_streams([noise.episode_generator(k)]):
            quantized = int8.engine.predict_chunk(obs)
        worst, scale = max(worst, float((quantized - reference).abs().max())), max(scale, float(reference.abs().max()))
    assert 0 < worst <= TOLERANCE * scale  # int8 (not the fp32 graph), and near eager fp32


def test_int8_chunk_of_an_image_policy_is_near_eager_fp32():
    policy = tiny_policy("vita")
    engine = GraphEngine(policy, "onnx", "int8", calibration=synthetic_calibration(policy.spec, CPU))
    for batch in (1, 3):  # one graph, any batch size; the random crop is a graph input
        eager, graph = chunks(policy, engine, "whole", batch)
        assert graph.shape == eager.shape
        assert 0 < (graph - eager).abs().max() <= TOLERANCE * eager.abs().max()


class NoWeights(Policy):
    """A chunk computed from the state without any weight matrix: nothing for int8 to quantize."""

    name = "no-weights"

    def __init__(self):
        super().__init__(None, STATE_SPEC)
        self.scale = torch.nn.Parameter(torch.tensor(0.5))

    def encode_observation(self, obs):
        return obs["state"]

    def predict_from_features(self, features):
        return (features[:, :2].tanh() * self.scale).unsqueeze(1).expand(-1, 16, -1) + noise.randn(features.shape[0], 16, 2)

    def compute_loss(self, batch):
        raise NotImplementedError


def test_a_graph_without_quantizable_weights_is_refused_naming_why():
    policy = NoWeights().eval()
    engine = GraphEngine(policy, "onnx", "int8", calibration=synthetic_calibration(policy.spec, CPU))
    with pytest.raises(ExportError, match=r"policy 'no-weights' has no weights ONNX Runtime quantizes to int8 "
                                          r"\(whole: .*\); use --precision fp32 with --runtime onnx, or "
                                          r"--precision int8 with --runtime eager"):
        engine.predict_chunk({"state": torch.randn(1, 6)})


def test_a_failed_quantization_is_one_error_line_and_no_row(checkpoint, workdir, monkeypatch, capsys):
    import onnxruntime.quantization

    def fails(*_args, **_kwargs):
        raise RuntimeError("unsupported operator\nmore detail")

    monkeypatch.setattr(onnxruntime.quantization, "quantize_static", fails)
    assert main(["eval", "--checkpoint", str(checkpoint), "--episodes", "1", "--runtime", "onnx",
                 "--precision", "int8", "--quiet"]) != 0
    assert ("cannot be quantized to int8 by ONNX Runtime (whole): RuntimeError: unsupported operator; use "
            "--precision fp32 with --runtime onnx" in one_error_line(capsys))
    assert not [p for p in workdir.rglob("*") if p.is_file() and "results" in p.parts]  # no row
    assert not exports(checkpoint, "whole-int8")


def test_onnx_takes_fp32_and_int8_and_refuses_the_rest_naming_what_is_valid(monkeypatch):
    check_runtime("onnx", CPU, "int8")
    with pytest.raises(UsageError, match=r"--runtime onnx takes fp32 or int8 \(quantized by ONNX Runtime\), not "
                                         r"bf16; use --precision fp32 or int8, or --runtime eager/compile for bf16"):
        check_runtime("onnx", CPU, "bf16")
    with pytest.raises(UsageError, match="--runtime compile takes fp32 or bf16.*use --runtime eager or onnx with int8"):
        check_runtime("compile", CPU, "int8")
    with pytest.raises(ValueError, match="needs a calibration set"):
        GraphEngine(tiny_policy("fm"), "onnx", "int8")
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "onnxruntime" else object())
    with pytest.raises(UsageError, match=r"--runtime onnx needs onnxruntime, not installed here"):
        check_runtime("onnx", CPU, "int8")
