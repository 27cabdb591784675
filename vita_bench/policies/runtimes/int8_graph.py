"""int8 of an exported ONNX graph by ONNX Runtime: static for convolutions, dynamic for matrix products.

Convolutions (the image trunk, where a paper-size policy spends its time) are quantized statically:
QDQ format, int8 weights per output channel, uint8 activations whose ranges come from the
calibration set (MinMax), and ``reduce_range`` (7-bit weights), which keeps the u8 x s8 products of
CPUs without VNNI from saturating. Matrix products (MatMul, Gemm: the head, the flow's Euler steps)
are quantized dynamically: uint8 weights per output channel, activations quantized at each call
from their own range, and u8 x u8 products, which do not saturate on any x86 CPU. Static int8 of
every operator (the first probe) was measured first: on a trained state PushT VITA its chunks
differed from fp32 by up to 0.36 (chunk magnitude 2.0; median 0.11), and it succeeded on 11 of 200
episodes where eager fp32 succeeded on 40, its fixed activation ranges failing the flow's six
chained steps; the scheme here differed by up to 0.07 (median 0.03) on the same observations, and
timed the paper-size VITA faster too (57 vs 61 ms, ``benchmarks/onnx_int8_latency.py``). One
cached graph is right for any x86 CPU.
"""

from __future__ import annotations

import logging
import shutil
import tempfile
from pathlib import Path

import torch

from vita_bench.fileio import atomic_write
from vita_bench.policies import noise
from vita_bench.policies.runtimes.graph import ExportError, TracedPart
from vita_bench.policies.runtimes.onnx_graph import named_feeds

NOISE_SEED = 0x1CA1
"""Calibration observation ``k`` draws its noise inputs (start noise, eval crop) from the stream of ``NOISE_SEED + k``."""
STATIC_OPS = ("Conv",)
DYNAMIC_OPS = ("MatMul", "Gemm")
SCHEME = {"static": list(STATIC_OPS), "dynamic": list(DYNAMIC_OPS), "static_weights": "int8 per channel, 7-bit",
          "dynamic_weights": "uint8 per channel", "activations": "uint8", "calibration": "minmax"}
"""The quantization settings, part of an int8 graph's cache key: a change of them is another graph."""
INSTEAD = "use --precision fp32 with --runtime onnx, or --precision int8 with --runtime eager"


def input_names(path: Path) -> list[str]:
    import onnx

    graph = onnx.load(str(path), load_external_data=False).graph
    weights = {init.name for init in graph.initializer}
    return [i.name for i in graph.input if i.name not in weights]


@torch.no_grad()
def calibration_feeds(policy, part: str, info: TracedPart, observations, names: list[str]) -> list[dict]:
    """The graph's inputs for each calibration observation: the observation (``whole``) or its
    features (``head``, from the fp32 encoder), then noise from the observation's own stream."""
    feeds = []
    for k, obs in enumerate(observations):
        with noise.row_streams([noise.episode_generator(NOISE_SEED + k)]):
            inputs = obs if part == "whole" else policy.encode_observation(obs)
            feeds.append(named_feeds(names, info.flat_inputs(inputs, 1, torch.device("cpu"))))
    return feeds


def has_int8_weights(path: Path) -> bool:
    """Whether any weight of the graph at ``path`` was quantized (ONNX Runtime's quantizers name a
    quantized weight ``<weight>_quantized``)."""
    import onnx

    eight_bit = (onnx.TensorProto.INT8, onnx.TensorProto.UINT8)
    return any(init.data_type in eight_bit and init.name.endswith("_quantized")
               for init in onnx.load(str(path)).graph.initializer)


def quantize_int8(source: Path, target: Path, feeds: list[dict], name: str, part: str) -> None:
    """The fp32 graph at ``source`` quantized to static int8 at ``target`` (written atomically),
    calibrated on ``feeds``; raises :class:`ExportError` naming the policy where it cannot be."""
    import onnxruntime
    from onnxruntime.quantization import CalibrationDataReader, QuantFormat, QuantType, quantize_dynamic, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    class Feeds(CalibrationDataReader):
        def __init__(self):
            self.left = iter(feeds)

        def get_next(self):
            return next(self.left, None)

    quiet = logging.getLogger().level
    with tempfile.TemporaryDirectory(prefix="vita-bench-int8-") as folder:
        prepared, quantized = Path(folder) / "prepared.onnx", Path(folder) / "int8.onnx"
        try:
            logging.getLogger().setLevel(max(quiet, logging.ERROR))  # the quantizers' notes on each tensor they skip
            # and the sessions it opens: their notes on nodes they cannot constant-fold (as OnnxGraph's sessions)
            onnxruntime.set_default_logger_severity(3)
            # shape inference and ONNX Runtime's graph fusions first, as its quantizer asks
            quant_pre_process(str(source), str(prepared), skip_symbolic_shape=True)
            convs = Path(folder) / "convs.onnx"
            quantize_static(str(prepared), str(convs), Feeds(), quant_format=QuantFormat.QDQ, per_channel=True,
                            reduce_range=True, activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                            op_types_to_quantize=list(STATIC_OPS))
            quantize_dynamic(str(convs), str(quantized), per_channel=True, reduce_range=False,
                             weight_type=QuantType.QUInt8, op_types_to_quantize=list(DYNAMIC_OPS))
        except Exception as exc:
            reason = (str(exc).strip().splitlines() or [""])[0][:300]
            raise ExportError(f"policy {name!r} cannot be quantized to int8 by ONNX Runtime ({part}): "
                              f"{type(exc).__name__}: {reason}; {INSTEAD}") from exc
        finally:
            logging.getLogger().setLevel(quiet)
        if not has_int8_weights(quantized):
            raise ExportError(f"policy {name!r} has no weights ONNX Runtime quantizes to int8 ({part}: no Conv, MatMul "
                              f"or Gemm with constant weights in its graph); {INSTEAD}")
        atomic_write(target, lambda tmp: shutil.copyfile(quantized, tmp))
