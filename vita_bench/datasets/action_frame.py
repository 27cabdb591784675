"""Chunks relative to the observed proprio: the ``action_frame="relative"`` config field.

A relative chunk holds ``action[t + k] - agent_pos[t][reference]`` for its ``horizon`` steps: the
targets as offsets from where the robot is when the chunk is predicted, with ``reference`` the task's
:attr:`~vita_bench.envs.spec.TaskSpec.action_reference`. The runner subtracts the reference from
training windows and adds it back to predicted chunks, so policies and plugins see only normalized
chunks, as in the absolute frame. Relative chunks are normalized with their own statistics, computed
over every training window of the store and kept in the run's statistics under
:data:`RELATIVE_STATS_KEY` (so a checkpoint carries them).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vita_bench.datasets.sampler import WindowSampler
from vita_bench.datasets.store import EpisodeStore
from vita_bench.envs import TASKS
from vita_bench.errors import UsageError

RELATIVE_STATS_KEY = "action_relative"
_ROWS_PER_PASS = 8192
"""Windows per pass of the statistics (bounds their memory on long stores)."""


def is_relative(config: Any) -> bool:
    """Whether ``config`` asks for relative chunks (a plugin config without the field: absolute)."""
    return getattr(config, "action_frame", "absolute") == "relative"


def check_action_frame(config: Any, task_spec) -> None:
    """Refuse the relative frame, in one line, on a task whose actions are not targets of its proprio."""
    if is_relative(config) and task_spec.action_reference is None:
        valid = ", ".join(t.name for t in TASKS.values() if t.action_reference is not None)
        raise UsageError(f"action_frame=relative needs actions that are targets of agent_pos; {task_spec.name}'s "
                         f"are not (they are deltas already): use action_frame=absolute, or one of {valid}")


def reference(state, indices: tuple[int, ...]):
    """``(B, 1, action_dim)``: the observed proprio each chunk is relative to, from raw ``state``
    rows ``(B, state_dim)`` (``agent_pos`` first in either observation mode); numpy or torch."""
    return state[:, list(indices)][:, None, :]


def relative_action_stats(store: EpisodeStore, obs_mode: str, horizon: int, n_action_steps: int,
                          indices: tuple[int, ...]) -> dict[str, list[float]]:
    """Per-dimension mean, std, min and max of the relative chunks of every training window
    (steps past an episode's end repeat its last action, as the windows do; images are not read)."""
    sampler = WindowSampler(store, obs_mode, horizon, n_action_steps)
    dim = sampler.action.shape[1]
    total, total_sq, count = np.zeros(dim), np.zeros(dim), 0
    low, high = np.full(dim, np.inf), np.full(dim, -np.inf)
    for begin in range(0, len(sampler), _ROWS_PER_PASS):
        t0, action_frames, _ = sampler.frames(np.arange(begin, min(begin + _ROWS_PER_PASS, len(sampler))))
        chunks = (sampler.action[action_frames] - reference(sampler.state[t0], indices)).astype(np.float64).reshape(-1, dim)
        total += chunks.sum(0)
        total_sq += np.square(chunks).sum(0)
        count += len(chunks)
        low, high = np.minimum(low, chunks.min(0)), np.maximum(high, chunks.max(0))
    mean = total / count
    std = np.sqrt(np.maximum(total_sq / count - np.square(mean), 0.0))
    return {"mean": mean.tolist(), "std": std.tolist(), "min": low.tolist(), "max": high.tolist()}
