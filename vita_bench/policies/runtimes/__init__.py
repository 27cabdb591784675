"""Inference runtime of a policy: eager PyTorch, ``torch.compile``, or an exported ONNX graph.

:func:`apply_runtime` gives a :class:`~vita_bench.policies.runner.PolicyRunner` (already at its
precision) an engine that computes its chunks; what it computes is the eager policy's function,
with the same noise (see :mod:`vita_bench.policies.runtimes.graph`):

``eager``
    The policy's own ``predict_chunk``, as trained.
``compile``
    The traced graph (``torch.export``) under ``torch.compile`` with inductor freezing (weights
    folded into the kernels as constants), and CUDA graphs on CUDA. Compiled in the process at the first call of each
    batch size (inductor keeps its own on-disk cache); fp32 and bf16.
``onnx``
    The traced graph exported to ONNX and run by ONNX Runtime on the CPU, fp32, cached beside the
    checkpoint (:mod:`vita_bench.policies.runtimes.cache`). Needs the ``onnx`` extra
    (``pip install 'vita-bench[onnx]'``).

The observation encoder for head-only figures, parameter counts and memory figures stay with the
eager policy: an engine runs the same tensors through faster kernels, so its memory is the eager
policy's (ONNX Runtime's own arena is not counted).
"""

from __future__ import annotations

import importlib.util
import sys
import tempfile
from pathlib import Path

import torch

from vita_bench.errors import UsageError
from vita_bench.fileio import check_writable
from vita_bench.policies.runtimes.cache import ExportCache
from vita_bench.policies.runtimes.graph import PARTS, ExportError, TracedPart, repeat_rows, trace_part
from vita_bench.runspec import RUNTIMES

EXTRA = {"onnx": ("onnxruntime", "onnx", "onnxscript")}
"""The modules each optional runtime imports (the pyproject extra of the same name)."""
NOT_BUILT = {"openvino": "OpenVINO is not wired into this version (it was not installed or measured here)"}


def check_runtime(runtime: str, device: torch.device, precision: str = "fp32") -> None:
    """Refuse, in one line, a runtime that is unknown, not installed, or unable to run ``device``/``precision``."""
    if runtime in NOT_BUILT:
        raise UsageError(f"--runtime {runtime}: {NOT_BUILT[runtime]}; valid: {', '.join(RUNTIMES)}")
    if runtime not in RUNTIMES:
        raise UsageError(f"unknown runtime {runtime!r}; valid: {', '.join(RUNTIMES)}")
    if runtime == "onnx":
        missing = [m for m in EXTRA["onnx"] if importlib.util.find_spec(m) is None]
        if missing:
            raise UsageError(f"--runtime onnx needs {', '.join(missing)}, not installed here (Python "
                             f"{sys.version_info.major}.{sys.version_info.minor}); "
                             "pip install 'vita-bench[onnx]' (wheels for Python >= 3.11), or use --runtime compile")
        if device.type != "cpu":
            raise UsageError(f"--runtime onnx runs on the CPU (ONNX Runtime's CPU build), not on {device.type}; "
                             "use --device cpu, or --runtime compile")
        if precision != "fp32":
            raise UsageError(f"--runtime onnx exports fp32 graphs, not {precision}; use --precision fp32, or "
                             f"--runtime eager/compile for {precision}")
    if runtime == "compile" and precision == "int8":
        raise UsageError("--runtime compile takes fp32 or bf16: int8's dynamically quantized Linear layers are "
                         "opaque packed objects a traced graph cannot take; use --runtime eager with int8")


class GraphEngine:
    """A policy's whole chunk and head run as graphs of one runtime, built at first use of each part."""

    def __init__(self, policy, runtime: str, precision: str = "fp32", cache: ExportCache | None = None):
        self.policy, self.runtime, self.precision = policy, runtime, precision
        self._temp = None
        if cache is None and runtime == "onnx":  # nothing to key a lasting cache by (a bench's fresh weights)
            self._temp = tempfile.TemporaryDirectory(prefix="vita-bench-onnx-")
            cache = ExportCache(Path(self._temp.name), "policy", "fresh")
        self.cache = cache
        self._parts: dict[tuple[str, tuple[int, ...]], tuple[object, TracedPart]] = {}
        self.reused: dict[str, bool] = {}
        """Per part: whether its graph came from the cache (``True``) or was exported now."""

    def encode_observation(self, obs):
        return self.policy.encode_observation(obs)

    def predict_chunk(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        return self._run("whole", obs)

    def predict_from_features(self, features) -> torch.Tensor:
        return self._run("head", features)

    def prepare(self, part: str, sample) -> None:
        """Build (or load) ``part``'s graph for inputs like ``sample`` now rather than at its first call."""
        self._graph(part, sample)

    def _run(self, part: str, inputs) -> torch.Tensor:
        graph, info = self._graph(part, inputs)
        from torch.utils._pytree import tree_flatten

        leaves = tree_flatten(inputs)[0]
        flat = info.flat_inputs(inputs, leaves[0].shape[0], leaves[0].device)
        return graph(*flat).to(leaves[0].device)

    def _graph(self, part: str, inputs):
        from torch.utils._pytree import tree_flatten

        if part not in PARTS:
            raise ValueError(f"unknown part {part!r}")
        # one graph per input structure and per-row shape; the batch size is free
        leaves = tree_flatten(inputs)[0]
        key = (part, tuple(tuple(t.shape[1:]) for t in leaves))
        if key not in self._parts:
            self._parts[key] = self._build(part, repeat_rows(inputs, 1))
        return self._parts[key]

    def _build(self, part: str, sample):
        if self.runtime == "onnx":
            from vita_bench.policies.runtimes.onnx_graph import OnnxGraph, read_info, write_onnx

            path = self.cache.path("onnx", self.precision, part, ".onnx")
            self.reused[part] = path.exists() and path.with_suffix(".json").exists()
            if not self.reused[part]:
                program, info = trace_part(self.policy, part, sample)
                check_writable(path)
                try:
                    write_onnx(program, info, path)
                except Exception as exc:
                    name = getattr(self.policy, "name", type(self.policy).__name__)
                    reason = (str(exc).strip().splitlines() or [""])[0][:300]
                    raise ExportError(f"policy {name!r} cannot be exported to ONNX ({part}): {type(exc).__name__}: "
                                      f"{reason}; use --runtime eager or compile") from exc
                for old in self.cache.stale(path):
                    old.unlink(missing_ok=True)
            return OnnxGraph(path), read_info(path)
        program, info = trace_part(self.policy, part, sample)
        self.reused[part] = False
        # on CUDA with CUDA graphs too (what mode="reduce-overhead" sets; mode and options do not combine)
        cuda = next((t.is_cuda for t in self.policy.parameters()), False)
        return torch.compile(program.module(), options={"freezing": True, "triton.cudagraphs": cuda},
                             dynamic=False), info


def apply_runtime(runner, runtime: str, cache: ExportCache | None = None):
    """Give ``runner`` (at its precision, on its device) the ``runtime`` engine; returns it.

    ``cache``: where the ONNX graphs of this checkpoint live (:meth:`ExportCache.beside`); ``None``
    exports into a temporary folder (a bench's freshly built weights).
    """
    check_runtime(runtime, runner.device, runner.precision)
    runner.runtime = runtime
    runner.engine = None if runtime == "eager" else GraphEngine(runner.policy, runtime, runner.precision, cache)
    return runner
