"""Exponential moving average of weights with the warm-up of diffusers' ``EMAModel``.

Decay at update n (1-based) is min((1 + s) / (10 + s), max_decay) with s = n - 1 (0 at the first
update, which copies the weights), so early averages follow the raw weights closely. Buffers are copied, not averaged.
"""

from __future__ import annotations

import copy

import torch
from torch import nn


class EMA:
    def __init__(self, model: nn.Module, max_decay: float = 0.9999):
        self.model = copy.deepcopy(model).eval().requires_grad_(False)
        self.max_decay = max_decay
        self.updates = 0

    def decay(self) -> float:
        s = self.updates - 1
        return 0.0 if s <= 0 else min((1 + s) / (10 + s), self.max_decay)

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        self.updates += 1
        d = self.decay()
        ema_params = dict(self.model.named_parameters())
        names = [name for name, _ in model.named_parameters()]
        torch._foreach_lerp_([ema_params[n] for n in names], [p.detach() for _, p in model.named_parameters()], 1.0 - d)
        ema_buffers = dict(self.model.named_buffers())
        for name, b in model.named_buffers():
            ema_buffers[name].copy_(b)

    def state_dict(self) -> dict:
        return {"model": self.model.state_dict(), "updates": self.updates}

    def load_state_dict(self, state: dict) -> None:
        self.model.load_state_dict(state["model"])
        self.updates = int(state["updates"])
