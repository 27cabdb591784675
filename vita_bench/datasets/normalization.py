"""Normalization statistics and the normalizer that applies them.

VITA, FM and ACT use mean/std (x - mean) / (std + 1e-8); DP uses min/max to [-1, 1]. Both kinds of
statistics are computed once, stored with the data and copied into every checkpoint.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

EPS = 1e-8
MIN_SCALE = 1e-4
"""Floor on a dimension's scale: a feature constant in the demos must not explode at evaluation."""
MODES = ("mean_std", "min_max")


def compute_stats(data: dict[str, np.ndarray], keys: tuple[str, ...]) -> dict[str, dict[str, list[float]]]:
    """Per-dimension mean, std, min and max of each low-dimensional key."""
    stats = {}
    for key in keys:
        x = np.asarray(data[key], dtype=np.float64).reshape(len(data[key]), -1)
        stats[key] = {
            "mean": x.mean(0).tolist(),
            "std": x.std(0).tolist(),
            "min": x.min(0).tolist(),
            "max": x.max(0).tolist(),
        }
    return stats


class Normalizer(nn.Module):
    """Normalizes and unnormalizes named low-dimensional tensors with fixed statistics.

    The statistics are buffers, so they move with the policy between devices and are saved in its
    state dict.
    """

    def __init__(self, stats: dict[str, dict[str, list[float]]], mode: str = "mean_std"):
        super().__init__()
        if mode not in MODES:
            raise ValueError(f"normalization mode must be one of {MODES}, not {mode!r}")
        self.mode = mode
        self.keys = tuple(stats)
        for key, s in stats.items():
            if mode == "mean_std":
                offset = torch.tensor(s["mean"], dtype=torch.float32)
                scale = torch.tensor(s["std"], dtype=torch.float32) + EPS
            else:  # x_hat = 2 (x - min) / (max - min + eps) - 1 = (x - center) / half_range
                lo = torch.tensor(s["min"], dtype=torch.float32)
                hi = torch.tensor(s["max"], dtype=torch.float32)
                offset = (hi + lo) / 2
                scale = (hi - lo + EPS) / 2
            self.register_buffer(f"{key}_offset", offset)
            self.register_buffer(f"{key}_scale", scale.clamp_min(MIN_SCALE))

    def normalize(self, key: str, x: torch.Tensor) -> torch.Tensor:
        return (x - getattr(self, f"{key}_offset")) / getattr(self, f"{key}_scale")

    def unnormalize(self, key: str, x: torch.Tensor) -> torch.Tensor:
        return x * getattr(self, f"{key}_scale") + getattr(self, f"{key}_offset")
