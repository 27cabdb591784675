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

The roofline of a head: :func:`weight_bytes_read` (the weight bytes one chunk reads) over
:func:`copy_bandwidth` (the device's memory-copy bandwidth) is the least time a chunk can take
when streaming the weights is the limit, as it is at batch size 1 for a head of the paper's sizes.
A small head is limited by something else: weights that fit in the last-level cache
(:func:`last_level_cache_bytes`) are not streamed from memory, and each operator costs at least
:func:`operator_seconds` to dispatch, whatever it reads.
"""

from __future__ import annotations

import functools
import statistics
import time
import weakref
from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import nn
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils._pytree import tree_flatten

from vita_bench.threads import intra_op_threads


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


MIN_CALLS = 5
"""Timed calls a latency figure keeps even when its time budget runs out."""


@torch.no_grad()
def measure_latency(fn: Callable[[], object], device: torch.device, warmup: int = 10, calls: int = 100,
                    max_seconds: float | None = None) -> Latency:
    """Median and p90 wall time of ``fn()`` in milliseconds, synchronized on CUDA.

    ``max_seconds``: stop timing after this long once ``MIN_CALLS`` calls are in (a slow whole
    policy on a small CPU gets fewer calls than a fast head); ``calls`` in the result says how many.
    """
    for _ in range(warmup):
        fn()
    _sync(device)
    times = []
    start = time.perf_counter()
    for _ in range(calls):
        t0 = time.perf_counter()
        fn()
        _sync(device)
        times.append(1e3 * (time.perf_counter() - t0))
        if max_seconds is not None and len(times) >= MIN_CALLS and time.perf_counter() - start > max_seconds:
            break
    times.sort()
    return Latency(statistics.median(times), times[min(len(times) - 1, int(round(0.9 * (len(times) - 1))))], len(times))


def latency_threads(device: torch.device):
    """One intra-op thread on the CPU for the duration of the block (see the module docstring)."""
    return intra_op_threads(device, 1)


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


def _quantized_linears(module: nn.Module) -> list[nn.Module]:
    """The dynamically quantized int8 Linears in ``module``: their weights live in packed objects,
    outside ``parameters()`` and ``buffers()``."""
    from torch.ao.nn.quantized.dynamic import Linear as DynamicQuantizedLinear

    return [m for m in module.modules() if isinstance(m, DynamicQuantizedLinear)]


def _packed_tensors(module: nn.Module) -> list[torch.Tensor]:
    """Weight and bias of a dynamically quantized Linear."""
    weight, bias = module._weight_bias()
    return [t for t in (weight, bias) if t is not None]


def _weights(modules: list[nn.Module] | nn.Module, buffers: bool) -> list[torch.Tensor]:
    """Parameters (and buffers), int8 packed weights included, each tensor once."""
    if isinstance(modules, nn.Module):
        modules = [modules]
    seen, out = set(), []
    for m in modules:
        packed = [t for q in _quantized_linears(m) for t in _packed_tensors(q)]
        for t in (*m.parameters(), *(m.buffers() if buffers else ()), *packed):
            if id(t) not in seen:
                seen.add(id(t))
                out.append(t)
    return out


def resident_bytes(modules: list[nn.Module] | nn.Module) -> int:
    """Bytes of the parameters and buffers of ``modules`` (shared tensors counted once)."""
    return sum(t.numel() * t.element_size() for t in _weights(modules, buffers=True))


def count_parameters(modules: list[nn.Module] | nn.Module) -> int:
    """Parameter count; a quantized Linear counts its weight and bias as before quantization."""
    return sum(t.numel() for t in _weights(modules, buffers=False))


class _WeightReads(TorchDispatchMode):
    """Sums the bytes of weight tensors (or views of them) that each non-view operator takes, and
    counts the non-view operators."""

    def __init__(self, module: nn.Module):
        super().__init__()
        self.storages = {t.untyped_storage().data_ptr() for t in (*module.parameters(), *module.buffers())}
        self.bytes = 0
        self.ops = 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        if not func.is_view:
            self.ops += 1
            seen = set()
            for t in tree_flatten((args, kwargs))[0]:
                if isinstance(t, torch.Tensor) and t.untyped_storage().data_ptr() in self.storages:
                    key = (t.untyped_storage().data_ptr(), t.storage_offset(), t.numel())
                    if key not in seen:
                        seen.add(key)
                        self.bytes += t.numel() * t.element_size()
        return func(*args, **(kwargs or {}))


@torch.no_grad()
def weight_bytes_read(fn: Callable[[], object], module: nn.Module) -> int:
    """Bytes of ``module``'s weights that one ``fn()`` call reads: over every operator call, the
    weight tensors it takes (a flow net's weights count once per Euler step). An int8 Linear's
    packed weight and bias count once per call of the layer."""
    return weight_reads(fn, module)[0]


@torch.no_grad()
def weight_reads(fn: Callable[[], object], module: nn.Module) -> tuple[int, int]:
    """(:func:`weight_bytes_read`, the operators one ``fn()`` call dispatches, views excluded)."""
    tracker = _WeightReads(module)
    packed = {id(q): sum(t.numel() * t.element_size() for t in _packed_tensors(q)) for q in _quantized_linears(module)}

    def count_packed(layer, _inputs):
        tracker.bytes += packed[id(layer)]

    handles = [q.register_forward_pre_hook(count_packed) for q in _quantized_linears(module)]
    try:
        with tracker:
            fn()
    finally:
        for h in handles:
            h.remove()
    return tracker.bytes, tracker.ops


CPU_CACHES = "/sys/devices/system/cpu/cpu0/cache"
"""Where Linux describes the CPU's caches (``index*/level`` and ``index*/size``, e.g. ``32768K``)."""


@functools.cache
def last_level_cache_bytes(device: torch.device) -> int | None:
    """Bytes of the device's last-level cache: the GPU's L2 on CUDA; on the CPU the highest cache
    level Linux reports for CPU 0 (the slice it shares with its neighbours); ``None`` if unknown."""
    from pathlib import Path

    if device.type == "cuda":
        return getattr(torch.cuda.get_device_properties(device), "L2_cache_size", None) or None
    sizes = {}
    for index in Path(CPU_CACHES).glob("index*"):
        try:
            level, size = int((index / "level").read_text()), (index / "size").read_text().strip()
        except (OSError, ValueError):
            continue
        units = {"K": 2**10, "M": 2**20, "G": 2**30}
        if size[:-1].isdigit() and size[-1] in units:
            sizes[level] = max(sizes.get(level, 0), int(size[:-1]) * units[size[-1]])
    return sizes[max(sizes)] if sizes else None


@functools.cache
def operator_seconds(device: torch.device, calls: int = 200) -> float:
    """Median seconds of one tiny operator call on ``device`` (a 1-element add, synchronized, with
    the batch-1 latency threads): what every operator of a chunk costs however few bytes it reads.
    Cached per device."""
    x = torch.zeros(1, device=device)
    with latency_threads(device):
        return measure_latency(lambda: x.add(1), device, warmup=20, calls=calls).median_ms / 1e3


COPY_BUFFER_BYTES = 256 * 2**20
"""Larger than any CPU's last-level cache (35.8 MiB on the machine the README's figures come from)."""


@functools.cache
def copy_bandwidth(device: torch.device, nbytes: int | None = None, repeats: int = 5) -> float:
    """Memory-copy bandwidth of ``device`` in bytes/s: best of ``repeats`` copies of an ``nbytes``
    buffer (default ``COPY_BUFFER_BYTES``), counting the bytes read and written (STREAM's
    convention); on the CPU with the one thread the batch-1 latencies use. Cached per argument set."""
    nbytes = nbytes or COPY_BUFFER_BYTES
    src = torch.ones(nbytes // 4, dtype=torch.float32, device=device)
    dst = torch.empty_like(src)
    best = float("inf")
    with latency_threads(device):
        dst.copy_(src)
        for _ in range(repeats):
            _sync(device)
            t0 = time.perf_counter()
            dst.copy_(src)
            _sync(device)
            best = min(best, time.perf_counter() - t0)
    return 2 * nbytes / best


@dataclass
class Efficiency:
    """Inference figures of one policy at batch size 1, measured the same way by eval and bench."""

    latency_ms_median: float
    latency_ms_p90: float
    head_latency_ms_median: float
    head_latency_ms_p90: float
    peak_infer_mem_bytes: int
    """Head only (shared observation encoder excluded), as the paper reports: weights + activations."""
    infer_activation_bytes: int
    """The activation part of ``peak_infer_mem_bytes``."""
    peak_infer_mem_bytes_total: int
    params_total: int
    params_head: int
    head_weight_bytes: int
    """Resident bytes of the head's weights and buffers (at the policy's precision)."""
    head_bytes_read: int
    """Weight bytes one head call reads (:func:`weight_bytes_read`), the roofline's numerator."""
    memory_method: str
    latency_threads: int | None
    head_ops: int = 0
    """Operators one head call dispatches (views excluded): each costs at least :func:`operator_seconds`."""


@torch.no_grad()
def measure_efficiency(policy, obs: dict[str, torch.Tensor], device: torch.device, calls: int = 100,
                       warmup: int = 10, max_seconds: float | None = None, engine=None) -> Efficiency:
    """Latency per chunk at batch size 1 (whole policy and head), peak inference memory, parameter
    counts and the head's weight traffic. ``obs``: a batch-1 observation at the policy's dtype.

    ``engine`` (:class:`~vita_bench.policies.runtimes.GraphEngine`): the latencies are its whole and
    head graphs'; memory, weight traffic and parameters stay the eager policy's (the same tensors)."""
    from vita_bench.errors import PluginError

    policy.eval()
    try:
        with latency_threads(device) as threads:
            features = policy.encode_observation(obs)
            timed = engine or policy
            whole = measure_latency(lambda: timed.predict_chunk(obs), device, warmup, calls, max_seconds)
            head = measure_latency(lambda: timed.predict_from_features(features), device, warmup, calls, max_seconds)
        head_activations = peak_memory_bytes(lambda: policy.predict_from_features(features), device)
        whole_activations = peak_memory_bytes(lambda: policy.predict_chunk(obs), device)
        encoder = policy.encoder_modules()
        head_reads, head_ops = weight_reads(lambda: policy.predict_from_features(features), policy)
    except PluginError:
        raise
    except Exception as exc:  # a plugin can fail in any way while it is timed
        name = getattr(policy, "name", type(policy).__name__)
        raise PluginError(f"policy {name!r} raised while its latency and memory were measured: "
                          f"{type(exc).__name__}: {exc}") from exc
    total_params = count_parameters(policy)
    head_weights = resident_bytes(policy) - resident_bytes(encoder)
    return Efficiency(
        latency_ms_median=whole.median_ms,
        latency_ms_p90=whole.p90_ms,
        head_latency_ms_median=head.median_ms,
        head_latency_ms_p90=head.p90_ms,
        peak_infer_mem_bytes=head_weights + head_activations,
        infer_activation_bytes=head_activations,
        peak_infer_mem_bytes_total=resident_bytes(policy) + whole_activations,
        params_total=total_params,
        params_head=total_params - count_parameters(encoder),
        head_weight_bytes=head_weights,
        head_bytes_read=head_reads,
        memory_method=MEMORY_METHOD[device.type],
        latency_threads=threads,
        head_ops=head_ops,
    )
