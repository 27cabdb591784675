"""Inference latency and peak memory, measured the same way for every policy.

Peak memory of a part of a policy = the bytes of its weights and buffers + the peak of bytes held
by tensors allocated *during* the call (:func:`peak_memory_bytes`; inputs that already exist do not
count). That is the paper's absolute peak with the shared encoder left out. On CUDA the activation
term is ``torch.cuda.max_memory_allocated`` minus the allocation before the call. On the CPU,
PyTorch keeps no allocator statistics, so a ``TorchDispatchMode`` records the storage of every
tensor an operator returns and releases it when the storage is freed (a finalizer on the storage
object): the same quantity, counted from tensors.

Batch-1 latencies on the CPU are measured with one intra-op thread (:func:`latency_threads`):
each operator of a batch-1 chunk takes microseconds, so with several OpenMP threads the figure
measures thread wake-ups and barrier waits (and, on a shared machine, other processes' time
slices) rather than the policy. Heads that run many small operators in a row, such as the Euler
steps of a flow, were hit hardest: by 10x and more on a busy 2-core machine.
"""

from __future__ import annotations

import contextlib
import statistics
import time
import weakref
from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import nn
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils._pytree import tree_flatten


@dataclass
class Latency:
    median_ms: float
    p90_ms: float
    calls: int


def device_name(device: torch.device) -> str:
    """What results rows call a device: the GPU's name on CUDA, else ``cpu`` or ``mps``."""
    return torch.cuda.get_device_name(device) if device.type == "cuda" else device.type


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    elif device.type == "mps":
        torch.mps.synchronize()


@torch.no_grad()
def measure_latency(fn: Callable[[], object], device: torch.device, warmup: int = 10, calls: int = 100) -> Latency:
    """Median and p90 wall time of ``fn()`` in milliseconds, synchronized on CUDA."""
    for _ in range(warmup):
        fn()
    _sync(device)
    times = []
    for _ in range(calls):
        t0 = time.perf_counter()
        fn()
        _sync(device)
        times.append(1e3 * (time.perf_counter() - t0))
    times.sort()
    return Latency(statistics.median(times), times[min(len(times) - 1, int(round(0.9 * (len(times) - 1))))], calls)


@contextlib.contextmanager
def latency_threads(device: torch.device):
    """One intra-op thread on the CPU for the duration of the block (see the module docstring)."""
    if device.type != "cpu":
        yield None
        return
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield 1
    finally:
        torch.set_num_threads(previous)


class _TensorBytes(TorchDispatchMode):
    """Tracks live bytes of storages created while active."""

    def __init__(self):
        super().__init__()
        self.current = 0
        self.peak = 0
        self._live: set[int] = set()

    def _release(self, key: int, nbytes: int) -> None:
        if key in self._live:
            self._live.discard(key)
            self.current -= nbytes

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        out = func(*args, **(kwargs or {}))
        # Views and in-place results share an input's storage: nothing new was allocated.
        inputs = {
            id(t.untyped_storage()) for t in tree_flatten((args, kwargs))[0] if isinstance(t, torch.Tensor)
        }
        for t in tree_flatten(out)[0]:
            if isinstance(t, torch.Tensor) and t.device.type != "cuda":
                storage = t.untyped_storage()
                key, nbytes = id(storage), storage.nbytes()
                if key in self._live or key in inputs or nbytes == 0:
                    continue
                self._live.add(key)
                self.current += nbytes
                self.peak = max(self.peak, self.current)
                weakref.finalize(storage, self._release, key, nbytes)
        return out


def peak_memory_bytes(fn: Callable[[], object], device: torch.device) -> int:
    """Peak bytes allocated by tensors during one ``fn()`` call (see module docstring)."""
    if device.type == "cuda":
        _sync(device)
        torch.cuda.reset_peak_memory_stats(device)
        base = torch.cuda.memory_allocated(device)
        fn()
        _sync(device)
        return int(torch.cuda.max_memory_allocated(device) - base)
    tracker = _TensorBytes()
    with tracker:
        result = fn()
        del result
    return int(tracker.peak)


MEMORY_METHOD = {
    "cuda": "weights + (torch.cuda.max_memory_allocated minus the allocation before the call)",
    "cpu": "weights + peak of tensor storage bytes allocated during the call (TorchDispatchMode)",
}
MEMORY_METHOD["mps"] = MEMORY_METHOD["cpu"]  # MPS keeps no peak statistics either


def resident_bytes(modules: list[nn.Module] | nn.Module) -> int:
    """Bytes of the parameters and buffers of ``modules`` (shared tensors counted once)."""
    if isinstance(modules, nn.Module):
        modules = [modules]
    seen, total = set(), 0
    for m in modules:
        for t in (*m.parameters(), *m.buffers()):
            if id(t) not in seen:
                seen.add(id(t))
                total += t.numel() * t.element_size()
    return total


def count_parameters(modules: list[nn.Module] | nn.Module) -> int:
    if isinstance(modules, nn.Module):
        modules = [modules]
    seen, total = set(), 0
    for m in modules:
        for p in m.parameters():
            if id(p) not in seen:
                seen.add(id(p))
                total += p.numel()
    return total
