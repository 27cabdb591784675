"""Inference caches for tensors that depend only on weights and a fixed solver grid."""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import nn


class WeightCache:
    """Caches ``compute()`` for given modules; recomputed when any of their parameters changes.

    The key holds each parameter's identity and in-place version counter (optimizer and EMA
    updates bump it, ``load_state_dict`` too), plus the device and dtype asked for.
    """

    def __init__(self):
        self._key = None
        self._value = None

    def get(self, modules: list[nn.Module], device: torch.device, dtype: torch.dtype, compute: Callable):
        params = [p for m in modules for p in m.parameters()]
        key = (device, dtype, tuple(id(p) for p in params), tuple(p._version for p in params))
        if self._key != key:
            with torch.no_grad():
                self._value = compute()
            self._key = key
        return self._value
