"""A frozen chunk policy (VITA, FM, DP, ACT, a plugin) under a learned residual: the ``sb3`` policy's
residual mode and ``vita-bench rl --residual-over``'s training environment share this code.

The base runs as it does in evaluation: it predicts a chunk from the current observation whenever
its queue is empty and executes the chunk's ``n_action_steps`` actions in order, each chunk at batch
size 1 with the episode's noise stream. The residual (an SB3 actor acting in [-1, 1]^D) sees the
state as the base normalizes it followed by the base's current action mapped to [-1, 1] by the task's
action bounds; the applied action is ``clip(base + scale * residual * half_range, low, high)``, so
``scale`` is the largest correction as a fraction of each action's half range (0.1 by default).
"""

from __future__ import annotations

import json
from collections import deque

import numpy as np
import torch
from torch import nn

from vita_bench.errors import UsageError

QUEUE_KEY = "residual_base_queue"
"""The base's action queue in an episode memory (:mod:`vita_bench.policies.episode_memory`)."""


def base_description(checkpoint, low: np.ndarray, high: np.ndarray) -> str:
    """A base checkpoint without its weights, as JSON: run identity, config, statistics, action bounds
    (the residual checkpoint holds the weights with its own)."""
    return json.dumps({"run": checkpoint.run.to_dict(), "config": checkpoint.config, "stats": checkpoint.stats,
                       "action_low": np.asarray(low, float).tolist(), "action_high": np.asarray(high, float).tolist()})


class ResidualBase(nn.Module):
    """The frozen base policy, its action queue per episode, and the residual's input and output."""

    def __init__(self, runner, low: np.ndarray, high: np.ndarray):
        super().__init__()
        self.runner = runner.eval().requires_grad_(False)
        self.register_buffer("low", torch.as_tensor(low, dtype=torch.float32))
        self.register_buffer("high", torch.as_tensor(high, dtype=torch.float32))

    @classmethod
    def from_description(cls, text: str) -> ResidualBase:
        """The base of :func:`base_description` (untrained weights: the caller loads them)."""
        from vita_bench.runspec import RunSpec
        from vita_bench.training.checkpoint import Checkpoint

        try:
            values = json.loads(text)
            ckpt = Checkpoint(run=RunSpec.from_dict(values["run"]), config=values["config"], stats=values["stats"],
                              model={}, step=1)
            low, high = values["action_low"], values["action_high"]
        except (json.JSONDecodeError, KeyError, TypeError) as exc:
            raise UsageError(f"malformed residual base description ({type(exc).__name__}: {exc})") from exc
        if ckpt.run.obs_mode != "state":
            raise UsageError(f"a residual corrects a state-observation base; run {ckpt.run.run_id} sees images")
        return cls(ckpt.untrained_runner(), np.asarray(low), np.asarray(high))

    @property
    def action_dim(self) -> int:
        return int(self.low.numel())

    @torch.no_grad()
    def next_actions(self, state: torch.Tensor, memories: list[dict] | None,
                     generators: list[torch.Generator] | None) -> torch.Tensor:
        """The base's action for each row of raw states ``(B, S)``: the next one of its episode's queue,
        after predicting a new chunk (batch size 1, the row's noise stream) when the queue is empty.
        Without memories (outside an evaluation) every call starts from an empty queue."""
        queues = [m.setdefault(QUEUE_KEY, deque()) for m in memories] if memories is not None \
            else [deque() for _ in range(len(state))]
        rows = state.detach().cpu().numpy()
        for i, queue in enumerate(queues):
            if not queue:
                chunk = self.runner.predict_actions({"state": rows[i:i + 1]},
                                                    [generators[i]] if generators is not None else None)
                queue.extend(chunk[0])
        return torch.as_tensor(np.stack([q.popleft() for q in queues]), dtype=torch.float32, device=state.device)

    def _half_range(self) -> tuple[torch.Tensor, torch.Tensor]:
        return (self.high + self.low) / 2, (self.high - self.low) / 2

    @torch.no_grad()
    def residual_input(self, state: torch.Tensor, base_action: torch.Tensor) -> torch.Tensor:
        """What the residual sees: the state as the base normalizes it, then the base action in [-1, 1]."""
        centre, half = self._half_range()
        normalized = self.runner.normalizer.normalize("state", state.to(self.low.device))
        return torch.cat([normalized, (base_action - centre) / half], dim=-1)

    def apply(self, base_action: torch.Tensor, residual: torch.Tensor, scale: float) -> torch.Tensor:
        """The executed action: ``clip(base + scale * clip(residual, -1, 1) * half_range, low, high)``, never
        further than ``scale * half_range`` from the base's (exactly the base's for scale 0)."""
        _, half = self._half_range()
        bounded = residual.clamp(-1.0, 1.0)  # SAC's, TD3's and DDPG's are tanh outputs already; PPO's are Gaussian
        return torch.minimum(torch.maximum(base_action + scale * bounded * half, self.low), self.high)
