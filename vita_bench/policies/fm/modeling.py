"""FM: conventional conditional flow matching from Gaussian noise to the action chunk.

The observation is injected at every solver step (AdaLN modulation, FiLM or cross-attention).
Training uses the "Target" conditional flow matcher (Lipman et al. 2023; torchcfm's
``TargetConditionalFlowMatcher``) with sigma_min = 0: eps ~ N(0, I), t ~ U[0, 1],
x_t = t x1 + (1 - t) eps, target u = (x1 - x_t) / (1 - t) = x1 - eps; no minibatch OT (it would
break the pairing with the condition). Sampling: 6 Euler steps from noise at t_k = k / 6.

Every velocity net has the same three-part interface, so that the solver can compute everything
that depends on the condition and the fixed time grid once per call (in one batched matmul per
block) and run only the action-token path per step:
    ``embed_time(t)`` -> time embedding; ``contexts(cond, t_emb)`` -> per-block conditioning;
    ``step(x, contexts)`` -> velocity.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from vita_bench.errors import UsageError
from vita_bench.policies import noise
from vita_bench.policies.base import Policy, PolicySpec
from vita_bench.policies.common.cache import WeightCache
from vita_bench.policies.common.layers import TimeEmbedding, repeat_each_row
from vita_bench.policies.common.observers import make_observer
from vita_bench.policies.common.transformer import AdaLNBlock, CrossAttnBlock, MLPAdaLNBlock, init_flow_weights
from vita_bench.policies.common.unet import ConditionalUnet1d
from vita_bench.policies.fm.configuration import FMConfig


class FlowTransformer(nn.Module):
    """Velocity net on per-timestep action tokens: Linear(D -> H), blocks, LayerNorm, Linear(H -> D).

    ``kind``: ``"adaln"`` (AdaLN transformer blocks; modulation from SiLU(t_emb + c)),
    ``"mlp"`` (attention-free AdaLN blocks; modulation from cond_mlp(c) + t_emb) or ``"cross"``
    (self-attention, then cross-attention to the condition tokens + t_emb, then MLP).
    """

    def __init__(self, kind: str, action_dim: int, cond_dim: int, horizon: int, cfg: FMConfig):
        super().__init__()
        H = cfg.hidden_dim
        self.kind = kind
        self.input_proj = nn.Linear(action_dim, H)
        self.time = TimeEmbedding(H, cfg.time_sinusoid_dim, hidden_dim=4 * cfg.time_sinusoid_dim)
        self.cond_embed = nn.Linear(cond_dim, H)
        rope = horizon if cfg.rope else None
        if kind == "adaln":
            blocks = [AdaLNBlock(H, cfg.num_heads, cfg.mlp_ratio, cfg.dropout, cfg.qk_norm, rope)
                      for _ in range(cfg.num_layers)]
        elif kind == "mlp":
            blocks = [MLPAdaLNBlock(H, cfg.mlp_ratio) for _ in range(cfg.num_layers)]
        else:
            blocks = [CrossAttnBlock(H, cfg.num_heads, cfg.mlp_ratio, cfg.dropout, cfg.qk_norm, rope)
                      for _ in range(cfg.num_layers)]
        self.blocks = nn.ModuleList(blocks)
        self.norm = nn.LayerNorm(H)
        self.out_proj = nn.Linear(H, action_dim)
        init_flow_weights(self, self.time.mlp)

    def conditioning_modules(self) -> list[nn.Module]:
        if self.kind == "adaln":
            return [self.cond_embed, *(b.modulation for b in self.blocks)]
        if self.kind == "mlp":
            return [self.cond_embed, *(m for b in self.blocks for m in (b.cond_mlp, b.modulation))]
        return [self.cond_embed, *(m for b in self.blocks for m in (b.norm2, b.cross))]

    def embed_time(self, t: torch.Tensor) -> torch.Tensor:
        return self.time(t)

    def contexts(self, cond: torch.Tensor, t_emb: torch.Tensor) -> list:
        c = self.cond_embed(cond)
        if self.kind == "adaln":
            h = F.silu(c + t_emb)
            return [b.split_modulation(b.modulation(h)) for b in self.blocks]
        if self.kind == "mlp":
            return [b.split_modulation(b.modulation(b.cond_mlp(c) + t_emb)) for b in self.blocks]
        context = c + t_emb.unsqueeze(1)  # (N, M, H): condition tokens + flow time
        return [b.cross.keys_values(context) for b in self.blocks]

    def step(self, x: torch.Tensor, contexts: list) -> torch.Tensor:
        h = self.input_proj(x)
        for block, ctx in zip(self.blocks, contexts):
            h = block(h, ctx)
        return self.out_proj(self.norm(h))


class FlowUnet(nn.Module):
    """Velocity net: the 1-D U-Net with FiLM from [time embedding | observation features]."""

    def __init__(self, action_dim: int, cond_dim: int, cfg: FMConfig):
        super().__init__()
        self.unet = ConditionalUnet1d(action_dim, cond_dim, cfg.unet_step_embed_dim, tuple(cfg.unet_down_dims),
                                      cfg.unet_kernel_size, cfg.unet_groups)
        self.time = self.unet.step_encoder

    def conditioning_modules(self) -> list[nn.Module]:
        return self.unet.film_modules()

    def embed_time(self, t: torch.Tensor) -> torch.Tensor:
        return self.time(t)

    def contexts(self, cond: torch.Tensor, t_emb: torch.Tensor) -> list:
        return self.unet.films(t_emb, cond)

    def step(self, x: torch.Tensor, contexts: list) -> torch.Tensor:
        return self.unet.denoise(x, contexts)


def split_steps(contexts: list, steps: int) -> list[list]:
    """Per-block contexts with leading dim steps * B -> one list of per-block contexts per step."""
    def split(x):
        if isinstance(x, tuple):
            return list(zip(*(split(y) for y in x)))
        return list(x.view(steps, -1, *x.shape[1:]).unbind(0))
    per_block = [split(c) for c in contexts]
    return [[blk[k] for blk in per_block] for k in range(steps)]


class FMPolicy(Policy):
    name = "fm"
    config_class = FMConfig

    def __init__(self, config: FMConfig, spec: PolicySpec):
        super().__init__(config, spec)
        self.observer = make_observer(spec, config, grid=config.variant == "cross")
        cond_dim = self.observer.out_dim
        if config.variant == "unet":
            factor = 2 ** (len(config.unet_down_dims) - 1)
            if spec.horizon % factor:
                raise UsageError(f"the FM U-Net needs a horizon divisible by {factor}, got {spec.horizon}")
            self.net = FlowUnet(spec.action_dim, cond_dim, config)
        else:
            kind = {"transformer": "adaln", "mlp": "mlp", "cross": "cross"}[config.variant]
            self.net = FlowTransformer(kind, spec.action_dim, cond_dim, spec.horizon, config)
        self._time_cache = WeightCache()

    def conditioning_modules(self):
        return self.net.conditioning_modules()

    def velocity(self, x: torch.Tensor, t: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        return self.net.step(x, self.net.contexts(features, self.net.embed_time(t)))

    def _time_grid(self, device, dtype) -> torch.Tensor:
        K = self.config.euler_steps
        return self._time_cache.get([self.net.time], device, dtype,
                                    lambda: self.net.embed_time(torch.arange(K, device=device, dtype=dtype) / K))

    def predict_from_features(self, features):
        K, B = self.config.euler_steps, features.shape[0]
        t_emb = self._time_grid(features.device, features.dtype)  # (K, H), fixed grid t_k = k / K
        cond = features.repeat(K, *([1] * (features.dim() - 1)))  # step-major: row k * B + b
        per_step = split_steps(self.net.contexts(cond, repeat_each_row(t_emb, B)), K)
        z = noise.randn(B, self.spec.horizon, self.spec.action_dim, device=features.device, dtype=features.dtype)
        dt = 1.0 / K
        for k in range(K):
            z = z.add(self.net.step(z, per_step[k]), alpha=dt)
        return z

    def compute_loss(self, batch):
        x1 = batch["action"]
        features = self.encode_observation(batch)
        eps = torch.randn_like(x1)
        t = torch.rand(len(x1), device=x1.device, dtype=x1.dtype)
        tb = t.view(-1, 1, 1)
        s = self.config.sigma_min
        xt = tb * x1 + (1 - (1 - s) * tb) * eps
        # (x1 - (1 - s) x_t) / (1 - (1 - s) t) is x1 - (1 - s) eps exactly; use the closed form
        # and avoid the division's round-off as t -> 1.
        target = x1 - (1 - s) * eps
        loss = F.mse_loss(self.velocity(xt, t, features), target)
        return loss, {"fm": float(loss.detach())}
