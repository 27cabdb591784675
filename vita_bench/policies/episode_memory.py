"""Per-episode memory for policies that keep state from one step of an episode to the next.

The evaluator gives every episode a fresh dict, its memory, and runs inference with each batch
row's memory active, as it does with noise streams (:mod:`vita_bench.policies.noise`). A policy
that keeps state (a residual policy's base action queue, :mod:`vita_bench.rl.sb3.residual`)
reads it with :func:`row_memories`; stateless policies never look. Because a memory belongs to one
episode, an episode's result still depends on its seed alone, not on ``--envs``. Outside an
evaluation (training, benchmarks) :func:`row_memories` is ``None``.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence
from contextvars import ContextVar

_MEMORIES: ContextVar[tuple[dict, ...] | None] = ContextVar("vita_bench_episode_memories", default=None)


@contextlib.contextmanager
def active(memories: Sequence[dict] | None) -> Iterator[None]:
    """Within the block, batch row ``i`` belongs to the episode whose memory is ``memories[i]``."""
    token = _MEMORIES.set(tuple(memories) if memories is not None else None)
    try:
        yield
    finally:
        _MEMORIES.reset(token)


def row_memories(batch_size: int) -> list[dict] | None:
    """The active per-row episode memories (``None`` outside an evaluation)."""
    memories = _MEMORIES.get()
    if memories is None:
        return None
    if len(memories) != batch_size:
        raise ValueError(f"a batch of {batch_size} rows under {len(memories)} episode memories")
    return list(memories)
