"""The ``onnx`` runtime: a traced part written as an ONNX file and run by ONNX Runtime on the CPU.

Sessions use as many intra-op threads as torch has at the call (the suite's choice: one for
batch-1 latency, :func:`vita_bench.threads.work_threads` for rollouts), one session per count,
with spinning off so idle ONNX Runtime threads do not take the cores the simulator runs on.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import torch
from torch.utils._pytree import treespec_dumps, treespec_loads

from vita_bench.fileio import atomic_write
from vita_bench.policies import noise
from vita_bench.policies.runtimes.graph import TracedPart

DTYPE_NAMES = {torch.float32: "float32", torch.bfloat16: "bfloat16", None: None}


def write_onnx(program: torch.export.ExportedProgram, info: TracedPart, path: Path) -> None:
    """``program`` as ONNX at ``path`` (weights inside the file) and ``info`` beside it as JSON."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the exporter's notes on its own internals
        onnx_program = torch.onnx.export(program, (), dynamo=True, optimize=True, verbose=False, report=False)
    atomic_write(path, lambda tmp: onnx_program.save(str(tmp), external_data=False))
    meta = {"part": info.part, "n_leaves": info.n_leaves, "spec": treespec_dumps(info.spec),
            "draws": [{"kind": d.kind, "shape": list(d.shape), "dtype": DTYPE_NAMES[d.dtype], "high": d.high}
                      for d in info.draws]}
    atomic_write(path.with_suffix(".json"), lambda tmp: tmp.write_text(json.dumps(meta, indent=1)))


def read_info(path: Path) -> TracedPart:
    meta = json.loads(path.with_suffix(".json").read_text())
    dtypes = {name: dtype for dtype, name in DTYPE_NAMES.items()}
    draws = [noise.Draw(d["kind"], tuple(d["shape"]), dtypes[d["dtype"]], d["high"]) for d in meta["draws"]]
    return TracedPart(meta["part"], draws, treespec_loads(meta["spec"]), meta["n_leaves"])


def named_feeds(names, tensors) -> dict:
    """The graph's inputs by name from the traced function's flat arguments: inputs are named
    ``tensors_<k>`` after the k-th argument, and the exporter may drop an argument the graph does not use."""
    return {name: tensors[int(name.rsplit("_", 1)[1])].detach().cpu().numpy() for name in names}


class OnnxGraph:
    """An ONNX file's graph as a function of the flat inputs (:class:`TracedPart`) -> chunk tensor."""

    def __init__(self, path: Path):
        import onnxruntime

        self._ort = onnxruntime
        self.path = path
        self._sessions: dict[int, object] = {}

    def session(self, threads: int):
        if threads not in self._sessions:
            options = self._ort.SessionOptions()
            options.intra_op_num_threads = threads
            options.inter_op_num_threads = 1
            options.add_session_config_entry("session.intra_op.allow_spinning", "0")
            options.add_session_config_entry("session.inter_op.allow_spinning", "0")
            options.graph_optimization_level = self._ort.GraphOptimizationLevel.ORT_ENABLE_ALL
            options.log_severity_level = 3  # its notes on nodes it cannot constant-fold are not the user's concern
            self._sessions[threads] = self._ort.InferenceSession(str(self.path), options,
                                                                 providers=["CPUExecutionProvider"])
        return self._sessions[threads]

    def __call__(self, *tensors: torch.Tensor) -> torch.Tensor:
        session = self.session(torch.get_num_threads())
        return torch.from_numpy(session.run(None, named_feeds([i.name for i in session.get_inputs()], tensors))[0])
