"""Transformer pieces for the flow-matching heads: RoPE, QK-norm attention and AdaLN / cross blocks.

Shapes: tokens are (B, N, dim). Modulation vectors are (B, k * dim) and broadcast over tokens.
The blocks take their per-call conditioning (modulations, cross-attention keys and values) as
arguments, so that callers can compute it once for every step of a fixed solver grid.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from vita_bench.policies.common.layers import Mlp


class RotaryEmbedding(nn.Module):
    """Rotary position embedding over a spectrum built for the full model width.

    The frequency table has ``dim / 2`` entries (base 1e4) and is split across heads, so head h
    rotates with frequencies h * head_dim/2 ... (h + 1) * head_dim/2 - 1: each head sees its own
    band. Within a head the rotation pairs channel i with channel i + head_dim / 2.
    """

    def __init__(self, dim: int, num_heads: int, max_len: int):
        super().__init__()
        head_dim = dim // num_heads
        inv_freq = 1.0 / (10000.0 ** (torch.arange(0, dim, 2, dtype=torch.float32) / dim))  # (dim/2,)
        angles = torch.arange(max_len, dtype=torch.float32)[:, None] * inv_freq[None]  # (max_len, dim/2)
        angles = angles.view(max_len, num_heads, head_dim // 2).transpose(0, 1)  # (H, max_len, hd/2)
        angles = torch.cat([angles, angles], dim=-1)  # (H, max_len, hd)
        self.register_buffer("cos", angles.cos(), persistent=False)
        self.register_buffer("sin", angles.sin(), persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x: (B, H, N, head_dim)."""
        n = x.shape[-2]
        if n > self.cos.shape[1]:
            raise ValueError(f"sequence of {n} tokens is longer than the rotary table ({self.cos.shape[1]})")
        cos, sin = self.cos[:, :n], self.sin[:, :n]
        x1, x2 = x.chunk(2, dim=-1)
        return x * cos + torch.cat([-x2, x1], dim=-1) * sin


class SelfAttention(nn.Module):
    """Fused-qkv multi-head self-attention with optional QK-norm (LayerNorm over head_dim) and RoPE."""

    def __init__(self, dim: int, num_heads: int, dropout: float = 0.0, qk_norm: bool = True,
                 rope_len: int | None = None):
        super().__init__()
        if dim % num_heads:
            raise ValueError(f"model width {dim} is not divisible by {num_heads} heads")
        self.num_heads, self.head_dim = num_heads, dim // num_heads
        self.dropout = dropout
        self.qkv = nn.Linear(dim, 3 * dim)
        self.q_norm = nn.LayerNorm(self.head_dim) if qk_norm else nn.Identity()
        self.k_norm = nn.LayerNorm(self.head_dim) if qk_norm else nn.Identity()
        self.rope = RotaryEmbedding(dim, num_heads, rope_len) if rope_len else None
        self.proj = nn.Linear(dim, dim)
        self.proj_drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        B, N, C = x.shape
        q, k, v = self.qkv(x).view(B, N, 3, self.num_heads, self.head_dim).permute(2, 0, 3, 1, 4).unbind(0)
        q, k = self.q_norm(q), self.k_norm(k)
        if self.rope is not None:
            q, k = self.rope(q), self.rope(k)
        out = F.scaled_dot_product_attention(q, k, v, dropout_p=self.dropout if self.training else 0.0)
        return self.proj_drop(self.proj(out.transpose(1, 2).reshape(B, N, C)))


class CrossAttention(nn.Module):
    """Queries from the action tokens, keys/values from context tokens; QK-norm, RoPE on q only.

    :meth:`keys_values` is split out so a fixed context can be projected once per call.
    """

    def __init__(self, dim: int, num_heads: int, dropout: float = 0.0, qk_norm: bool = True,
                 rope_len: int | None = None):
        super().__init__()
        self.num_heads, self.head_dim = num_heads, dim // num_heads
        self.dropout = dropout
        self.q = nn.Linear(dim, dim)
        self.kv = nn.Linear(dim, 2 * dim)
        self.q_norm = nn.LayerNorm(self.head_dim) if qk_norm else nn.Identity()
        self.k_norm = nn.LayerNorm(self.head_dim) if qk_norm else nn.Identity()
        self.rope = RotaryEmbedding(dim, num_heads, rope_len) if rope_len else None
        self.proj = nn.Linear(dim, dim)
        self.proj_drop = nn.Dropout(dropout)

    def keys_values(self, context: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """context (B, M, dim) -> normalized keys and values, each (B, H, M, head_dim)."""
        B, M, _ = context.shape
        k, v = self.kv(context).view(B, M, 2, self.num_heads, self.head_dim).permute(2, 0, 3, 1, 4).unbind(0)
        return self.k_norm(k), v

    def forward(self, x: torch.Tensor, kv: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
        B, N, C = x.shape
        q = self.q_norm(self.q(x).view(B, N, self.num_heads, self.head_dim).transpose(1, 2))
        if self.rope is not None:
            q = self.rope(q)
        out = F.scaled_dot_product_attention(q, *kv, dropout_p=self.dropout if self.training else 0.0)
        return self.proj_drop(self.proj(out.transpose(1, 2).reshape(B, N, C)))


class AdaLNBlock(nn.Module):
    """Transformer block with AdaLN modulation (DiT style, gates included).

    ``modulation`` maps a conditioning vector to (gamma1, gamma2, scale1, scale2, shift1, shift2):
        x <- x + gamma1 * Attn((1 + scale1) * LN(x) + shift1)
        x <- x + gamma2 * MLP((1 + scale2) * LN(x) + shift2)
    """

    n_mod = 6

    def __init__(self, dim: int, num_heads: int, mlp_ratio: float = 4.0, dropout: float = 0.0,
                 qk_norm: bool = True, rope_len: int | None = None):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, elementwise_affine=False, eps=1e-6)
        self.attn = SelfAttention(dim, num_heads, dropout, qk_norm, rope_len)
        self.norm2 = nn.LayerNorm(dim, elementwise_affine=False, eps=1e-6)
        self.mlp = Mlp(dim, int(dim * mlp_ratio), approximate="tanh")
        self.modulation = nn.Sequential(nn.SiLU(), nn.Linear(dim, self.n_mod * dim))

    @staticmethod
    def split_modulation(mod: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """(B, 6 dim) -> (gamma1, gamma2, 1 + scale1, 1 + scale2, shift1, shift2), each (B, 1, dim)."""
        g1, g2, s1, s2, b1, b2 = mod.unsqueeze(1).chunk(6, dim=-1)
        return g1, g2, 1 + s1, 1 + s2, b1, b2

    def forward(self, x: torch.Tensor, mod) -> torch.Tensor:
        """``mod``: the modulation vector (B, 6 dim) or its :meth:`split_modulation` form."""
        g1, g2, s1, s2, b1, b2 = mod if isinstance(mod, tuple) else self.split_modulation(mod)
        x = torch.addcmul(x, g1, self.attn(torch.addcmul(b1, self.norm1(x), s1)))
        return torch.addcmul(x, g2, self.mlp(torch.addcmul(b2, self.norm2(x), s2)))


class MLPAdaLNBlock(nn.Module):
    """Attention-free AdaLN block on independent tokens: x <- x + gamma * MLP((1 + s) * LN(x) + b).

    The modulation is computed from ``cond_mlp(c) + t`` (the per-block condition MLP is the
    conditioning overhead of this variant).
    """

    n_mod = 3

    def __init__(self, dim: int, mlp_ratio: float = 4.0):
        super().__init__()
        self.norm = nn.LayerNorm(dim, elementwise_affine=False, eps=1e-6)
        self.mlp = Mlp(dim, int(dim * mlp_ratio), approximate="tanh")
        self.cond_mlp = Mlp(dim, int(dim * mlp_ratio), approximate="tanh")
        self.modulation = nn.Sequential(nn.SiLU(), nn.Linear(dim, self.n_mod * dim))

    @staticmethod
    def split_modulation(mod: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """(B, 3 dim) -> (gate, 1 + scale, shift), each (B, 1, dim)."""
        gate, scale, shift = mod.unsqueeze(1).chunk(3, dim=-1)
        return gate, 1 + scale, shift

    def forward(self, x: torch.Tensor, mod) -> torch.Tensor:
        gate, scale1, shift = mod if isinstance(mod, tuple) else self.split_modulation(mod)
        return torch.addcmul(x, gate, self.mlp(torch.addcmul(shift, self.norm(x), scale1)))


class CrossAttnBlock(nn.Module):
    """Pre-LN block: self-attention, cross-attention to context tokens, MLP (LayerNorms affine)."""

    def __init__(self, dim: int, num_heads: int, mlp_ratio: float = 4.0, dropout: float = 0.0,
                 qk_norm: bool = True, rope_len: int | None = None):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim)
        self.attn = SelfAttention(dim, num_heads, dropout, qk_norm, rope_len)
        self.norm2 = nn.LayerNorm(dim)
        self.cross = CrossAttention(dim, num_heads, dropout, qk_norm, rope_len)
        self.norm3 = nn.LayerNorm(dim)
        self.mlp = Mlp(dim, int(dim * mlp_ratio), approximate="tanh")

    def forward(self, x: torch.Tensor, kv: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
        x = x + self.attn(self.norm1(x))
        x = x + self.cross(self.norm2(x), kv)
        return x + self.mlp(self.norm3(x))


def init_flow_weights(module: nn.Module, time_mlp: nn.Module | None = None) -> None:
    """Xavier-uniform Linear weights, zero biases (this overrides adaLN-zero, as the reference
    does); the time-embedding MLP's Linears get N(0, 0.02)."""
    for m in module.modules():
        if isinstance(m, nn.Linear):
            nn.init.xavier_uniform_(m.weight)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
    if time_mlp is not None:
        for m in time_mlp.modules():
            if isinstance(m, nn.Linear):
                nn.init.normal_(m.weight, std=0.02)
