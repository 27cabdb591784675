"""Inference precision of a policy: fp32 (as trained), bf16 weights, or int8 Linear layers.

:func:`apply_precision` turns a trained :class:`~vita_bench.policies.runner.PolicyRunner` into
its inference form; what the policy computes is unchanged up to rounding:

``fp32``
    The weights as trained.
``bf16``
    Every floating weight and buffer of the policy in bfloat16, conv weights channels-last (the
    layout oneDNN's bf16 convolutions want; camera images already arrive channels-last). The
    runner casts observations to bf16 at the policy boundary and the action chunk back to fp32
    before unnormalization, so normalization and the executed actions stay fp32. Allowed on
    CUDA and on CPUs with native bf16 arithmetic (AVX512-BF16 or AMX). On other CPUs oneDNN
    emulates it and it is *slower* than fp32 (ResNet-18 at 224x308, batch 1, one thread on a
    2-core AVX-512 Xeon without AMX: 742 ms bf16 vs 223 ms fp32, other jobs running), so it is
    refused there unless the caller asks for emulation (the bench does, to show it).
``int8``
    Dynamic quantization of every ``nn.Linear`` (int8 weights per tensor, activations quantized
    per call) with ``torch.ao.quantization.quantize_dynamic``, CPU only. Convolutions, norms and
    attention's fused projections stay fp32: static int8 of the ResNet-18 encoder (FX, x86
    backend) was 16% faster on the machine above with 4.5% relative error in its features, not
    worth a calibration step. torchao's successor (``Int8DynamicActivationInt8WeightConfig``,
    torchao 0.18) ran a 4-block 512/2048 MLP 8x slower than ``quantize_dynamic`` in eager mode
    on that CPU (48 ms vs 6 ms; fp32 8.4 ms), so the torch.ao path is kept and its deprecation
    warning silenced here (the API is present in every torch this project allows).
"""

from __future__ import annotations

import warnings

import torch
from torch import nn

from vita_bench.errors import UsageError
from vita_bench.runspec import PRECISIONS

DTYPES = {"fp32": torch.float32, "bf16": torch.bfloat16, "int8": torch.float32}
"""The dtype of the tensors a policy receives under each precision (int8 takes fp32 inputs)."""


def native_bf16_cpu() -> bool:
    """Whether this CPU computes bf16 natively (AVX512-BF16 or AMX tiles) rather than emulating it."""
    probes = (getattr(torch.cpu, "_is_avx512_bf16_supported", None), getattr(torch.cpu, "_is_amx_tile_supported", None))
    return any(probe is not None and probe() for probe in probes)


def check_precision(precision: str, device: torch.device, allow_emulated: bool = False) -> None:
    """Refuse, in one line, a precision that is unknown or that ``device`` cannot run well."""
    if precision not in PRECISIONS:
        raise UsageError(f"unknown precision {precision!r}; valid: {', '.join(PRECISIONS)}")
    if precision == "int8" and device.type != "cpu":
        raise UsageError(f"--precision int8 (dynamic quantization) runs on the CPU only, not on {device.type}; "
                         "use bf16 there, or --device cpu")
    if precision == "bf16":
        if device.type == "mps":
            raise UsageError("--precision bf16 is supported on CUDA and on CPUs with native bf16, not on mps; use fp32")
        if device.type == "cpu" and not (native_bf16_cpu() or allow_emulated):
            raise UsageError("--precision bf16 needs a CPU with native bf16 (AVX512-BF16 or AMX) or CUDA; this CPU "
                             "would emulate it, slower than fp32; use fp32 or int8")


def quantize_linear_int8(module: nn.Module) -> nn.Module:
    """``module`` with every ``nn.Linear`` replaced by a dynamically quantized int8 Linear (in place)."""
    with warnings.catch_warnings():
        # torch.ao.quantization's import and quantize_dynamic warn that they are deprecated; see the
        # module docstring for why this path is still the right one.
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        warnings.filterwarnings("ignore", message=".*deprecated.*")
        from torch.ao.quantization import quantize_dynamic

        return quantize_dynamic(module, {nn.Linear}, dtype=torch.qint8, inplace=True)


def cast_bf16(module: nn.Module) -> nn.Module:
    """bf16 weights and buffers; 4-d (conv) weights channels-last."""
    module.to(torch.bfloat16)
    for m in module.modules():
        if isinstance(m, nn.Conv2d):
            m.to(memory_format=torch.channels_last)
    return module


def convert_policy(policy: nn.Module, precision: str, device: torch.device, allow_emulated: bool = False) -> nn.Module:
    """A bare policy (on ``device`` already) in eval mode at ``precision``, converted in place.

    Its inputs must then be cast to ``DTYPES[precision]``; :func:`apply_precision` does that
    for a runner. Inference only: a policy at bf16 or int8 is not for training.
    """
    check_precision(precision, device, allow_emulated)
    policy.eval()
    if precision == "bf16":
        cast_bf16(policy)
    elif precision == "int8":
        quantize_linear_int8(policy)
    return policy


def apply_precision(runner, precision: str, allow_emulated: bool = False):
    """Put ``runner`` (a PolicyRunner, on its device already) in eval mode at ``precision``; returns it.

    Observations are cast at the policy boundary and chunks come back as fp32 (see the module
    docstring). ``allow_emulated`` permits bf16 on a CPU without native bf16 (measurement only).
    """
    convert_policy(runner.policy, precision, runner.device, allow_emulated)
    runner.eval()
    runner.precision = precision
    runner.input_dtype = DTYPES[precision]
    return runner
