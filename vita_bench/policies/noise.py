"""Per-episode random streams for stochastic inference.

During evaluation every episode owns a :class:`torch.Generator` seeded from its episode seed, and
inference draws each batch row's noise (FM and DP start noise, DDPM step noise, random eval crops)
from that row's generator. An episode's result then depends on its seed alone, not on how many
environments run beside it or which episodes share an inference batch.

Policies (plugins included) draw inference noise through :func:`randn` and :func:`row_generators`;
outside an evaluation (training, benchmarks) these fall back to torch's global generator.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence
from contextvars import ContextVar

import numpy as np
import torch

_STREAMS: ContextVar[tuple[torch.Generator, ...] | None] = ContextVar("vita_bench_noise_streams", default=None)
_POLICY_NOISE = 0x5EED_0001  # keeps the policy's stream apart from other uses of the episode seed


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


def row_generators(batch_size: int) -> list[torch.Generator] | None:
    """The active per-row generators (``None`` outside :func:`row_streams`)."""
    streams = _STREAMS.get()
    if streams is None:
        return None
    if len(streams) != batch_size:
        raise ValueError(f"a batch of {batch_size} rows under {len(streams)} noise streams")
    return list(streams)


def randn(*shape: int, device: torch.device | str | None = None, dtype: torch.dtype | None = None) -> torch.Tensor:
    """``torch.randn(shape)`` whose row ``i`` comes from the ``i``-th active stream, if any."""
    streams = row_generators(shape[0])
    if streams is None:
        return torch.randn(shape, device=device, dtype=dtype)
    rows = [torch.randn(shape[1:], generator=g, dtype=dtype) for g in streams]
    return torch.stack(rows).to(device)


def randint(high: int, batch_size: int) -> list[int] | None:
    """One integer in ``[0, high)`` per row from the active streams (``None`` outside them)."""
    streams = row_generators(batch_size)
    if streams is None:
        return None
    return [int(torch.randint(high, (1,), generator=g)) for g in streams]
