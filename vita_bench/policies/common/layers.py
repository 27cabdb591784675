"""Small network pieces shared by several policies."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn


def sinusoidal_embedding(t: torch.Tensor, dim: int) -> torch.Tensor:
    """[sin(t f) | cos(t f)] with f_i = exp(-i ln(1e4) / (dim/2 - 1)); ``t`` used as given."""
    half = dim // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, device=t.device, dtype=torch.float32) / (half - 1))
    angles = t.float().reshape(-1, 1) * freqs.reshape(1, -1)
    return torch.cat([angles.sin(), angles.cos()], dim=-1)


def repeat_each_row(x: torch.Tensor, times: int) -> torch.Tensor:
    """``x.repeat_interleave(times, dim=0)`` as expand + reshape (the same values), which ONNX
    exports with a symbolic ``times``; ``repeat_interleave``'s export fails at run time then."""
    return x.unsqueeze(1).expand(x.shape[0], times, *x.shape[1:]).reshape(-1, *x.shape[1:])


class WindowConv1d(nn.Conv1d):
    """A Conv1d computed as one matrix product over its unfolded windows: the same parameters
    (state_dict keys included) and the same function.

    On the tiny shapes of action chunks (batch 128, T <= 16) oneDNN's conv1d forward and backward
    are the bulk of a CPU training step: 68% of a state DP step and 20 of 88 ms of a state VITA step
    on a 2-core EPYC, both 1.6x or more slower than this form. Zero padding, groups 1, dilation 1 only."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        if self.groups != 1 or self.dilation != (1,) or self.padding_mode != "zeros" or isinstance(self.padding, str):
            raise ValueError("WindowConv1d supports groups=1, dilation=1 and integer zero padding only")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        (k,), (stride,), (pad,) = self.kernel_size, self.stride, self.padding
        windows = F.pad(x, (pad, pad)).unfold(2, k, stride)  # (B, C_in, T_out, k)
        out = F.linear(windows.transpose(1, 2).flatten(2), self.weight.flatten(1), self.bias)  # (B, T_out, C_out)
        return out.transpose(1, 2)


class TimeEmbedding(nn.Module):
    """Sinusoid of a flow time in [0, 1] (or a diffusion step), then Linear-Mish-Linear."""

    def __init__(self, out_dim: int, sinusoid_dim: int = 256, hidden_dim: int | None = None):
        super().__init__()
        self.sinusoid_dim = sinusoid_dim
        hidden_dim = hidden_dim or 4 * out_dim
        self.mlp = nn.Sequential(nn.Linear(sinusoid_dim, hidden_dim), nn.Mish(), nn.Linear(hidden_dim, out_dim))

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        # The sinusoid is computed in fp32 and handed to the MLP in its weights' dtype (bf16 inference).
        weight = next(self.mlp.parameters(), None)
        dtype = weight.dtype if weight is not None else torch.float32
        return self.mlp(sinusoidal_embedding(t, self.sinusoid_dim).to(dtype))


class Mlp(nn.Module):
    """Linear -> GELU -> Linear (the timm ``Mlp`` shape)."""

    def __init__(self, dim: int, hidden_dim: int, out_dim: int | None = None, approximate: str = "none"):
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden_dim)
        self.act = nn.GELU(approximate=approximate)
        self.fc2 = nn.Linear(hidden_dim, out_dim or dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(self.act(self.fc1(x)))
