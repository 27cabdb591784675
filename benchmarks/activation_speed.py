"""Forward and forward+backward time of the activations the policies use, at a training step's shape.

A profile of the state VITA step (``cpu`` preset, batch 128) put GELU at about 13% of it: the flow
net's MLP uses the tanh approximation (as the reference does), and ATen's CPU kernel for that form
can be much slower than the exact (erf) one. This prints both, with SiLU and Mish beside them, as
the median over repetitions of many calls on one (rows, width) float32 tensor:

    python benchmarks/activation_speed.py                    # 128 x 512, the flow MLP's hidden layer
    python benchmarks/activation_speed.py --shape 256x512 --threads 1,2

Run it with nothing else on the machine: the figures are wall-clock times.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import pandas as pd
import torch
import torch.nn.functional as F
from train_step_speed import cpu_model

ACTIVATIONS = {
    "gelu (erf)": F.gelu,
    "gelu (tanh)": lambda x: F.gelu(x, approximate="tanh"),
    "silu": F.silu,
    "mish": F.mish,
}


def timed_us(call, calls: int, repetitions: int) -> float:
    """Median microseconds per call over ``repetitions`` runs of ``calls`` calls (after a warm-up)."""
    for _ in range(20):
        call()
    times = []
    for _ in range(repetitions):
        start = time.perf_counter()
        for _ in range(calls):
            call()
        times.append((time.perf_counter() - start) / calls * 1e6)
    return statistics.median(times)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--shape", default="128x512", help="rows x width of the input (default 128x512)")
    p.add_argument("--threads", default="1", help="comma-separated torch thread counts (default 1)")
    p.add_argument("--calls", type=int, default=200, help="calls per repetition (default 200)")
    p.add_argument("--repetitions", type=int, default=5, help="repetitions; the median is printed (default 5)")
    args = p.parse_args()
    rows, width = (int(v) for v in args.shape.lower().split("x"))
    x = torch.randn(rows, width, requires_grad=True)
    grad = torch.randn(rows, width)
    table = []
    for threads in (int(t) for t in args.threads.split(",")):
        torch.set_num_threads(threads)
        for name, fn in ACTIVATIONS.items():
            def forward_backward(fn=fn):
                fn(x).backward(grad)
            with torch.no_grad():
                forward = timed_us(lambda fn=fn: fn(x), args.calls, args.repetitions)
            table.append({"activation": name, "threads": threads, "forward us": round(forward),
                          "forward+backward us": round(timed_us(forward_backward, args.calls, args.repetitions))})
    print(pd.DataFrame(table).to_string(index=False))
    print(f"shape {rows}x{width} float32; CPU: {cpu_model()}, {os.cpu_count()} CPUs; torch {torch.__version__} "
          f"({torch.backends.cpu.get_cpu_capability()})")


if __name__ == "__main__":
    main()
