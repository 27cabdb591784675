"""Batch-1 latency of the whole paper-size VITA as an ONNX graph, fp32 and quantized to int8.

This probe showed ONNX Runtime's int8 worth building; it is now the suite's ``--runtime onnx
--precision int8`` (:mod:`vita_bench.policies.runtimes.int8_graph`, whose quantization this script
calls: convolutions static with ``reduce_range`` for CPUs without VNNI, matrix products dynamic;
the first probe quantized every operator statically). The bench's ``VITA MLP`` variant (ResNet-18
on the paper's 240x320 camera cropped to 224x308, D = S = 21) is built with fresh weights, traced
as the ``onnx`` runtime traces it, exported, calibrated on ``--calibration`` random observations
(fresh weights have no task to observe; a checkpoint's graph is calibrated on its task's expert
observations) and quantized; then eager fp32, ONNX fp32 and ONNX int8 are timed interleaved call
by call, one thread each (the bench, ``vita-bench bench --runtime eager,onnx --precision
fp32,int8``, times one row after the other).

    python benchmarks/onnx_int8_latency.py --calls 10 --calibration 8

Prints the median latencies, the ratios to eager and the largest chunk difference of int8 against
ONNX fp32 on one held-out observation. Fresh weights say nothing about success: the success parity
of int8 on a trained checkpoint is in docs/results/2026-12-17-inference-runtimes.md. Needs the
``onnx`` extra. Run it with nothing else on the machine: the figures are wall-clock times.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--calls", type=int, default=10, help="timed calls per runtime (default 10)")
    p.add_argument("--calibration", type=int, default=8, help="random calibration observations (default 8)")
    args = p.parse_args()

    import onnxruntime as ort

    from vita_bench.evaluation import bench
    from vita_bench.policies import noise
    from vita_bench.policies.runtimes.graph import trace_part
    from vita_bench.policies.runtimes.int8_graph import quantize_int8
    from vita_bench.policies.runtimes.onnx_graph import write_onnx

    torch.set_num_threads(1)
    cpu = torch.device("cpu")
    policy = bench.build_variant(bench.VARIANTS[0], bench.bench_spec(bench.BenchOptions()), cpu, None).eval()

    def observation(seed: int):
        torch.manual_seed(seed)
        return bench.random_batch(policy.spec, 1, cpu, with_actions=False)

    obs = observation(0)
    program, info = trace_part(policy, "whole", obs)

    def feed(session, seed: int) -> dict[str, np.ndarray]:
        with noise.recording():
            flat = [t.numpy() for t in info.flat_inputs(observation(seed), 1, cpu)]
        return {i.name: flat[int(i.name.rsplit("_", 1)[1])] for i in session.get_inputs()}

    def session(path: Path):
        options = ort.SessionOptions()
        options.intra_op_num_threads = options.inter_op_num_threads = 1
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        options.log_severity_level = 3
        return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])

    with tempfile.TemporaryDirectory(prefix="vita-bench-int8-") as folder:
        fp32_path, int8_path = Path(folder) / "whole.onnx", Path(folder) / "int8.onnx"
        t0 = time.perf_counter()
        write_onnx(program, info, fp32_path)
        fp32 = session(fp32_path)
        export_s = time.perf_counter() - t0

        t0 = time.perf_counter()
        quantize_int8(fp32_path, int8_path, [feed(fp32, 1000 + k) for k in range(args.calibration)], "vita", "whole")
        int8 = session(int8_path)
        quantize_s = time.perf_counter() - t0

        held_out = feed(fp32, 99)
        reference, quantized = fp32.run(None, held_out)[0], int8.run(None, held_out)[0]
        calls = {"eager fp32": lambda: policy.predict_chunk(obs), "onnx fp32": lambda: fp32.run(None, held_out),
                 "onnx int8": lambda: int8.run(None, held_out)}
        times: dict[str, list[float]] = {name: [] for name in calls}
        with torch.no_grad():
            for k in range(args.calls + 2):  # interleaved, so load changes hit every runtime alike
                for name, call in calls.items():
                    t0 = time.perf_counter()
                    call()
                    if k >= 2:  # the first two calls warm up
                        times[name].append(time.perf_counter() - t0)
    eager_ms = 1e3 * statistics.median(times["eager fp32"])
    print(f"export {export_s:.1f} s, calibration + quantization {quantize_s:.1f} s ({args.calibration} observations)")
    for name, values in times.items():
        ms = 1e3 * statistics.median(values)
        print(f"{name}: {ms:.1f} ms median over {len(values)} calls, {eager_ms / ms:.2f}x eager fp32")
    print(f"int8 vs onnx fp32 on a held-out observation: max |diff| {np.abs(reference - quantized).max():.4f}, "
          f"max |chunk| {np.abs(reference).max():.4f}")


if __name__ == "__main__":
    main()
