"""Inference runtime of a policy: eager PyTorch, ``torch.compile``, or an exported ONNX graph.

:func:`apply_inference` puts a :class:`~vita_bench.policies.runner.PolicyRunner` at its precision
and gives it an engine that computes its chunks; what it computes is the eager policy's function,
with the same noise (see :mod:`vita_bench.policies.runtimes.graph`):

``eager``
    The policy's own ``predict_chunk``, as trained.
``compile``
    The traced graph (``torch.export``) under ``torch.compile`` with inductor freezing (weights
    folded into the kernels as constants), and CUDA graphs on CUDA. Compiled in the process at the first call of each
    batch size (inductor keeps its own on-disk cache); fp32 and bf16.
``onnx``
    The traced graph exported to ONNX and run by ONNX Runtime on the CPU, cached beside the
    checkpoint (:mod:`vita_bench.policies.runtimes.cache`): fp32, or at ``int8`` that graph
    quantized by ONNX Runtime (:mod:`vita_bench.policies.runtimes.int8_graph`: convolutions
    statically, their activation ranges calibrated on the task's expert observations; matrix
    products dynamically)
    (:mod:`vita_bench.policies.runtimes.calibration`). Needs the ``onnx`` extra
    (``pip install 'vita-bench[onnx]'``).

The observation encoder for head-only figures, parameter counts and memory figures stay with the
eager policy at the same precision: an engine runs the same tensors through faster kernels, so
its memory is the eager policy's (ONNX Runtime's own arena is not counted). At onnx int8 that
eager policy is the dynamic int8 form (``nn.Linear`` weights at one byte, as the quantized graph
holds them), and the graph is exported from an fp32 copy kept for it.
"""

from __future__ import annotations

import copy
import importlib.util
import json
import sys
import tempfile
from pathlib import Path

import torch

from vita_bench.errors import UsageError
from vita_bench.fileio import atomic_write, check_writable
from vita_bench.policies.precision import apply_precision, check_precision, convert_policy
from vita_bench.policies.runtimes.cache import ExportCache
from vita_bench.policies.runtimes.calibration import Calibration, expert_calibration, synthetic_calibration
from vita_bench.policies.runtimes.graph import PARTS, ExportError, TracedPart, repeat_rows, trace_part
from vita_bench.runspec import RUNTIMES

EXTRA = {"onnx": ("onnxruntime", "onnx", "onnxscript")}
"""The modules each optional runtime imports (the pyproject extra of the same name)."""
ONNX_PRECISIONS = ("fp32", "int8")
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
        if precision not in ONNX_PRECISIONS:
            raise UsageError(f"--runtime onnx takes fp32 or int8 (quantized by ONNX Runtime), not "
                             f"{precision}; use --precision fp32 or int8, or --runtime eager/compile for {precision}")
    if runtime == "compile" and precision == "int8":
        raise UsageError("--runtime compile takes fp32 or bf16: int8's dynamically quantized Linear layers are "
                         "opaque packed objects a traced graph cannot take; use --runtime eager or onnx with int8")


def quantized_by_runtime(runtime: str, precision: str) -> bool:
    """Whether the runtime quantizes the exported fp32 graph itself (ONNX Runtime's int8)."""
    return runtime == "onnx" and precision == "int8"


class GraphEngine:
    """A policy's whole chunk and head run as graphs of one runtime, built at first use of each part."""

    def __init__(self, policy, runtime: str, precision: str = "fp32", cache: ExportCache | None = None,
                 calibration: Calibration | None = None):
        """``policy``: in fp32 for a graph the runtime quantizes (:func:`quantized_by_runtime`), which
        also needs the ``calibration`` set its activation ranges come from."""
        if quantized_by_runtime(runtime, precision) and calibration is None:
            raise ValueError(f"--runtime {runtime} at {precision} needs a calibration set")
        self.policy, self.runtime, self.precision, self.calibration = policy, runtime, precision, calibration
        self._observations = None  # the calibration set, made once for both parts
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
            from vita_bench.policies.runtimes.onnx_graph import OnnxGraph, read_info

            if self.precision == "int8":
                path = self._quantized(part, sample)
            else:
                path, self.reused[part] = self._exported(part, sample)
            return OnnxGraph(path), read_info(path)
        program, info = trace_part(self.policy, part, sample)
        self.reused[part] = False
        # on CUDA with CUDA graphs too (what mode="reduce-overhead" sets; mode and options do not combine)
        cuda = next((t.is_cuda for t in self.policy.parameters()), False)
        return torch.compile(program.module(), options={"freezing": True, "triton.cudagraphs": cuda},
                             dynamic=False), info

    @property
    def _name(self) -> str:
        return getattr(self.policy, "name", type(self.policy).__name__)

    def _exported(self, part: str, sample) -> tuple[Path, bool]:
        """The fp32 ONNX graph of ``part`` in the cache (exported now if absent), and whether it was there."""
        from vita_bench.policies.runtimes.onnx_graph import write_onnx

        path = self.cache.path("onnx", "fp32", part, ".onnx")
        if path.exists() and path.with_suffix(".json").exists():
            return path, True
        program, info = trace_part(self.policy, part, sample)
        check_writable(path)
        try:
            write_onnx(program, info, path)
        except Exception as exc:
            reason = (str(exc).strip().splitlines() or [""])[0][:300]
            raise ExportError(f"policy {self._name!r} cannot be exported to ONNX ({part}): {type(exc).__name__}: "
                              f"{reason}; use --runtime eager or compile") from exc
        self._remove_stale(path)
        return path, False

    def _quantized(self, part: str, sample) -> Path:
        """The int8 graph of ``part`` for this calibration set in the cache (quantized now from the
        fp32 graph if absent)."""
        from vita_bench.policies.runtimes.int8_graph import SCHEME, calibration_feeds, input_names, quantize_int8
        from vita_bench.policies.runtimes.onnx_graph import read_info

        identity = {"calibration": self.calibration.identity, "scheme": SCHEME}
        path = self.cache.path("onnx", "int8", part, ".onnx", identity)
        self.reused[part] = path.exists() and path.with_suffix(".json").exists()
        if not self.reused[part]:
            source, _ = self._exported(part, sample)
            check_writable(path)
            if self._observations is None:
                self._observations = self.calibration.observations()
            feeds = calibration_feeds(self.policy, part, read_info(source), self._observations, input_names(source))
            quantize_int8(source, path, feeds, self._name, part)
            meta = json.loads(source.with_suffix(".json").read_text()) | identity
            atomic_write(path.with_suffix(".json"), lambda tmp: tmp.write_text(json.dumps(meta, indent=1)))
            self._remove_stale(path)
        return path

    def _remove_stale(self, path: Path) -> None:
        for old in self.cache.stale(path):
            old.unlink(missing_ok=True)


def _engine(policy, device: torch.device, precision: str, runtime: str, cache: ExportCache | None,
            calibration: Calibration | None, default_calibration) -> GraphEngine | None:
    """The ``runtime`` engine of ``policy`` (still in fp32; ``None`` for eager), made before the policy
    is converted to ``precision``: a graph the runtime quantizes is exported from an fp32 copy and
    calibrated on ``calibration``, else on ``default_calibration()``."""
    check_runtime(runtime, device, precision)
    if runtime == "eager":
        return None
    if quantized_by_runtime(runtime, precision):
        policy = copy.deepcopy(policy).eval()  # the policy itself takes the eager form of its precision
        calibration = calibration or default_calibration()
    return GraphEngine(policy, runtime, precision, cache, calibration)


def inference_form(policy, precision: str, runtime: str, cache: ExportCache | None = None,
                   calibration: Calibration | None = None, allow_emulated: bool = False):
    """A bare policy (on its device) at ``precision`` (converted in place) and the ``runtime`` engine
    that computes its chunks (``None`` for eager). ``calibration``: for a graph the runtime quantizes;
    ``None`` there takes :func:`synthetic_calibration` (fresh weights: nothing real to observe)."""
    device = next((t.device for t in policy.parameters()), torch.device("cpu"))
    check_precision(precision, device, allow_emulated)
    engine = _engine(policy, device, precision, runtime, cache, calibration,
                     lambda: synthetic_calibration(policy.spec, device))
    return convert_policy(policy, precision, device, allow_emulated), engine


def apply_inference(runner, precision: str, runtime: str, cache: ExportCache | None = None,
                    calibration: Calibration | None = None):
    """Put ``runner`` (an fp32 PolicyRunner on its device) at ``precision`` under ``runtime``; returns it.

    ``cache``: where the ONNX graphs of this checkpoint live (:meth:`ExportCache.beside`); ``None``
    exports into a temporary folder (a bench's freshly built weights). ``calibration``: the set an
    int8 graph is calibrated on; default the runner's task's expert observations
    (:func:`expert_calibration`).
    """
    check_precision(precision, runner.device)
    runner.engine = _engine(runner.policy, runner.device, precision, runtime, cache, calibration,
                            lambda: expert_calibration(runner))
    apply_precision(runner, precision)
    runner.runtime = runtime
    return runner
