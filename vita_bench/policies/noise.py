"""Per-episode random streams for stochastic inference.

During evaluation every episode owns a :class:`torch.Generator` seeded from its episode seed, and
inference draws each batch row's noise (FM and DP start noise, DDPM step noise, random eval crops)
from that row's generator. An episode's result then depends on its seed alone, not on how many
environments run beside it or which episodes share an inference batch.

Policies (plugins included) draw inference noise through :func:`randn` and :func:`randint`;
outside an evaluation (training, benchmarks) these fall back to torch's global generator.

An exported or compiled policy (:mod:`vita_bench.policies.runtimes`) takes its noise as graph
inputs: :func:`recording` notes which draws one chunk makes (:class:`Draw`), :func:`draw` makes
them again from the active streams, and inside :func:`supplied` every draw returns the next given
tensor instead, so the traced graph reads its noise from its inputs and eager and graph see the same
numbers. A policy that takes :func:`row_generators` itself (to hand them to another library) cannot
be traced this way; exporting it is refused.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence
from contextvars import ContextVar
from dataclasses import dataclass

import numpy as np
import torch

_STREAMS: ContextVar[tuple[torch.Generator, ...] | None] = ContextVar("vita_bench_noise_streams", default=None)
_POLICY_NOISE = 0x5EED_0001  # keeps the policy's stream apart from other uses of the episode seed
_RECORD: ContextVar[list | None] = ContextVar("vita_bench_noise_record", default=None)
_SUPPLY: ContextVar[Iterator[torch.Tensor] | None] = ContextVar("vita_bench_noise_supply", default=None)


@dataclass(frozen=True)
class Draw:
    """One noise draw of a chunk: ``randn`` of ``shape`` per row, or ``randint`` below ``high`` per row."""

    kind: str
    shape: tuple[int, ...] = ()
    dtype: torch.dtype | None = None
    high: int = 0


class UntraceableNoise(RuntimeError):
    """A policy used the per-row generators directly, which a traced graph cannot take as inputs."""


def episode_generator(episode_seed: int) -> torch.Generator:
    """The policy-noise generator of one evaluation episode."""
    seed = int(np.random.SeedSequence([episode_seed, _POLICY_NOISE]).generate_state(1, np.uint64)[0])
    return torch.Generator().manual_seed(seed)


@contextlib.contextmanager
def row_streams(generators: Sequence[torch.Generator] | None) -> Iterator[None]:
    """Within the block, batch row ``i`` draws its noise from ``generators[i]``."""
    if generators is None:
        yield
        return
    token = _STREAMS.set(tuple(generators))
    try:
        yield
    finally:
        _STREAMS.reset(token)


@contextlib.contextmanager
def recording() -> Iterator[list[Draw]]:
    """Within the block, every draw is noted (in order) in the yielded list; draws come from torch's
    global generator, so recording a chunk takes nothing from any episode's stream."""
    draws: list[Draw] = []
    token, streams = _RECORD.set(draws), _STREAMS.set(None)
    try:
        yield draws
    finally:
        _STREAMS.reset(streams)
        _RECORD.reset(token)


@contextlib.contextmanager
def supplied(tensors: Sequence[torch.Tensor]) -> Iterator[None]:
    """Within the block, the k-th draw returns ``tensors[k]`` (randn: (B, *shape); randint: (B,) int64)."""
    token = _SUPPLY.set(iter(tensors))
    try:
        yield
    finally:
        _SUPPLY.reset(token)


def _next_supplied() -> torch.Tensor | None:
    supply = _SUPPLY.get()
    if supply is None:
        return None
    tensor = next(supply, None)
    if tensor is None:
        raise UntraceableNoise("the policy drew more noise than when its draws were recorded")
    return tensor


def draw(draws: Sequence[Draw], batch_size: int, device: torch.device | str | None = None) -> list[torch.Tensor]:
    """The tensors of ``draws`` for a batch, from the active streams (as the eager policy draws them)."""
    out = []
    for d in draws:
        if d.kind == "randn":
            out.append(randn(batch_size, *d.shape, device=device, dtype=d.dtype))
        else:
            values = randint(d.high, batch_size)
            out.append(torch.tensor(values, dtype=torch.int64) if values is not None
                       else torch.randint(0, d.high, (batch_size,)))
    return out


def row_generators(batch_size: int) -> list[torch.Generator] | None:
    """The active per-row generators (``None`` outside :func:`row_streams`)."""
    if _SUPPLY.get() is not None or _RECORD.get() is not None:
        raise UntraceableNoise("the policy takes the noise generators itself (noise.row_generators) instead of "
                               "drawing through noise.randn / noise.randint")
    return _active(batch_size)


def _active(batch_size: int) -> list[torch.Generator] | None:
    streams = _STREAMS.get()
    if streams is None:
        return None
    if len(streams) != batch_size:
        raise ValueError(f"a batch of {batch_size} rows under {len(streams)} noise streams")
    return list(streams)


def randn(*shape: int, device: torch.device | str | None = None, dtype: torch.dtype | None = None) -> torch.Tensor:
    """``torch.randn(shape)`` whose row ``i`` comes from the ``i``-th active stream, if any."""
    given = _next_supplied()
    if given is not None:
        return given.to(device=device, dtype=dtype)
    record = _RECORD.get()
    if record is not None:
        record.append(Draw("randn", tuple(shape[1:]), dtype))
    streams = _active(shape[0])
    if streams is None:
        return torch.randn(shape, device=device, dtype=dtype)
    rows = [torch.randn(shape[1:], generator=g, dtype=dtype) for g in streams]
    return torch.stack(rows).to(device)


def randint(high: int, batch_size: int) -> list[int] | torch.Tensor | None:
    """One integer in ``[0, high)`` per row from the active streams (``None`` outside them; a (B,)
    tensor inside :func:`supplied`, a list from torch's global generator while :func:`recording`)."""
    given = _next_supplied()
    if given is not None:
        return given
    record = _RECORD.get()
    if record is not None:
        record.append(Draw("randint", high=high))
    streams = _active(batch_size)
    if streams is None:
        if record is not None:
            return [int(v) for v in torch.randint(0, high, (batch_size,))]
        return None
    return [int(torch.randint(high, (1,), generator=g)) for g in streams]
