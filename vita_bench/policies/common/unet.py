"""The 1-D temporal U-Net with FiLM conditioning of Diffusion Policy (Chi et al. 2023).

Layout of the conditional U-Net as LeRobot builds it: residual Conv1d blocks (Conv-GroupNorm-Mish
twice), each modulated by FiLM from the global feature g = [step embedding | observation features]
(``scale * h + bias``); down levels with two blocks and a strided-conv downsample (except the
last), two middle blocks, up levels that concatenate the matching skip (the highest-resolution
skip is never used) and upsample with a transposed conv, then a final Conv block and a 1x1 conv.

The FiLM projections are separated from the convolutions: :meth:`ConditionalUnet1d.films`
computes every block's (scale, bias) from g, and :meth:`ConditionalUnet1d.denoise` runs the
convolutions with them. A sampler with a fixed step grid can therefore compute the FiLM outputs of
all its steps in one batched call per block.
"""

from __future__ import annotations

import torch
from torch import nn

from vita_bench.policies.common.layers import TimeEmbedding, WindowConv1d


class ConvBlock(nn.Sequential):
    def __init__(self, in_ch: int, out_ch: int, kernel_size: int, groups: int):
        super().__init__(WindowConv1d(in_ch, out_ch, kernel_size, padding=kernel_size // 2),
                         nn.GroupNorm(groups, out_ch), nn.Mish())


class FiLMResBlock(nn.Module):
    def __init__(self, in_ch: int, out_ch: int, cond_dim: int, kernel_size: int, groups: int):
        super().__init__()
        self.out_ch = out_ch
        self.conv1 = ConvBlock(in_ch, out_ch, kernel_size, groups)
        self.conv2 = ConvBlock(out_ch, out_ch, kernel_size, groups)
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * out_ch))
        self.residual = WindowConv1d(in_ch, out_ch, 1) if in_ch != out_ch else nn.Identity()

    def forward(self, x: torch.Tensor, film: torch.Tensor) -> torch.Tensor:
        scale, bias = film.view(-1, 2, self.out_ch, 1).unbind(1)
        h = torch.addcmul(bias, self.conv1(x), scale)
        return self.conv2(h) + self.residual(x)


class ConditionalUnet1d(nn.Module):
    """(B, T, D) noisy actions + step + global condition -> (B, T, D).

    ``step_embed_dim``: width of the sinusoidal step encoding and of its MLP output (hidden 4x).
    The horizon must be divisible by 2 ** (len(down_dims) - 1).
    """

    def __init__(self, action_dim: int, global_cond_dim: int, step_embed_dim: int = 128,
                 down_dims: tuple[int, ...] = (256, 512, 1024), kernel_size: int = 5, groups: int = 8):
        super().__init__()
        self.down_factor = 2 ** (len(down_dims) - 1)
        self.step_encoder = TimeEmbedding(step_embed_dim, step_embed_dim, hidden_dim=4 * step_embed_dim)
        cond = step_embed_dim + global_cond_dim
        dims = [action_dim, *down_dims]
        pairs = list(zip(dims[:-1], dims[1:]))
        self.down = nn.ModuleList()
        for i, (cin, cout) in enumerate(pairs):
            last = i == len(pairs) - 1
            self.down.append(nn.ModuleList([
                FiLMResBlock(cin, cout, cond, kernel_size, groups),
                FiLMResBlock(cout, cout, cond, kernel_size, groups),
                nn.Identity() if last else WindowConv1d(cout, cout, 3, stride=2, padding=1),
            ]))
        mid = down_dims[-1]
        self.mid = nn.ModuleList([FiLMResBlock(mid, mid, cond, kernel_size, groups) for _ in range(2)])
        self.up = nn.ModuleList()
        for cout, cin in reversed(pairs[1:]):
            self.up.append(nn.ModuleList([
                FiLMResBlock(2 * cin, cout, cond, kernel_size, groups),
                FiLMResBlock(cout, cout, cond, kernel_size, groups),
                nn.ConvTranspose1d(cout, cout, 4, stride=2, padding=1),
            ]))
        self.final = nn.Sequential(ConvBlock(down_dims[0], down_dims[0], kernel_size, groups),
                                   WindowConv1d(down_dims[0], action_dim, 1))
        self.res_blocks = [m for m in self.modules() if isinstance(m, FiLMResBlock)]

    def film_modules(self) -> list[nn.Module]:
        """The FiLM projections: the modules that exist only to inject the condition."""
        return [b.film for b in self.res_blocks]

    def films(self, step_emb: torch.Tensor, global_cond: torch.Tensor) -> list[torch.Tensor]:
        """Every block's FiLM output (N, 2 * channels) from step embeddings and conditions (N, .)."""
        g = torch.cat([step_emb, global_cond], dim=-1)
        return [b.film(g) for b in self.res_blocks]

    def denoise(self, x: torch.Tensor, films: list[torch.Tensor]) -> torch.Tensor:
        if x.shape[1] % self.down_factor:
            raise ValueError(f"the U-Net needs a horizon divisible by {self.down_factor}, got {x.shape[1]}")
        it = iter(films)
        h = x.transpose(1, 2)
        skips = []
        for res1, res2, down in self.down:
            h = res2(res1(h, next(it)), next(it))
            skips.append(h)
            h = down(h)
        for res in self.mid:
            h = res(h, next(it))
        for res1, res2, up in self.up:
            h = torch.cat([h, skips.pop()], dim=1)
            h = up(res2(res1(h, next(it)), next(it)))
        return self.final(h).transpose(1, 2)

    def forward(self, x: torch.Tensor, step: torch.Tensor, global_cond: torch.Tensor) -> torch.Tensor:
        """x (B, T, D); step (B,) diffusion steps or flow times; global_cond (B, C)."""
        return self.denoise(x, self.films(self.step_encoder(step), global_cond))
