"""VITA: a noise-free, conditioning-free flow from the vision latent to a latent action.

The observation encoder gives features; one Linear maps them to z0 (the flow source). A strided
Conv1d encoder maps the normalized action chunk to z1 (the flow target) and an MLP decoder maps
latents back to chunks. The flow net sees only (z_t, t): the observation enters through z0 alone.
Loss = FM (OT-paired) + FLC (MSE of the solved latent) + FLD (L1 of its decoding, backpropagated
through all Euler steps) + AE (L1 reconstruction) [+ InfoNCE, KL].

Variant ``"grid"``: the observer's grid mode gives 10 tokens (a state token and the 3x3 pooled
ResNet map) of 512; a per-token Linear maps them to z0 (B, 10, L). The action encoder embeds each
of the T actions (Linear, GELU) and mixes the T steps linearly into 10 latent tokens; the decoder
mixes the 10 tokens back into T steps and applies a per-step MLP. The flow net is a transformer
(RoPE and QK-norm self-attention over the 10 tokens) whose blocks are modulated by the flow time
alone (AdaLN); there is no cross-attention and no condition input.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from vita_bench.errors import UsageError
from vita_bench.policies.base import Policy, PolicySpec
from vita_bench.policies.common.flow import euler_integrate, info_nce, linear_path, ot_pair_indices
from vita_bench.policies.common.layers import Mlp, TimeEmbedding, WindowConv1d
from vita_bench.policies.common.observers import make_observer
from vita_bench.policies.common.transformer import AdaLNBlock, init_flow_weights
from vita_bench.policies.vita.configuration import VITAConfig


class ActionEncoder(nn.Module):
    """(B, T, D) -> (B, L): [Conv1d(k5, s2) -> ReLU] x n, flatten, Linear."""

    def __init__(self, action_dim: int, horizon: int, latent_dim: int, n_layers: int, variational: bool):
        super().__init__()
        if horizon % (2**n_layers):
            raise UsageError(f"VITA's action encoder needs a horizon divisible by {2**n_layers}, got {horizon}")
        convs, channels = [], action_dim
        for _ in range(n_layers):
            convs += [WindowConv1d(channels, latent_dim, kernel_size=5, stride=2, padding=2), nn.ReLU()]
            channels = latent_dim
        self.convs = nn.Sequential(*convs)
        self.out = nn.Linear(latent_dim * (horizon // 2**n_layers), latent_dim * (2 if variational else 1))
        for m in self.modules():
            if isinstance(m, (nn.Conv1d, nn.Linear)):
                nn.init.orthogonal_(m.weight)
                nn.init.zeros_(m.bias)

    def forward(self, actions: torch.Tensor) -> torch.Tensor:
        return self.out(self.convs(actions.transpose(1, 2)).flatten(1))


class ActionDecoder(nn.Module):
    """(B, L) -> (B, T, D): Linear, n MLP blocks (no residuals, no norms), Linear."""

    def __init__(self, action_dim: int, horizon: int, latent_dim: int, n_blocks: int):
        super().__init__()
        self.shape = (horizon, action_dim)
        self.net = nn.Sequential(
            nn.Linear(latent_dim, latent_dim),
            *[Mlp(latent_dim, latent_dim) for _ in range(n_blocks)],
            nn.Linear(latent_dim, horizon * action_dim),
        )
        for m in self.modules():
            if isinstance(m, nn.Linear):
                nn.init.xavier_uniform_(m.weight)
                nn.init.zeros_(m.bias)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.net(z).view(-1, *self.shape)


class FlowLayer(nn.Module):
    """x + gate * MLP(LN(x) * (1 + scale) + shift), modulation from the time embedding."""

    def __init__(self, dim: int, mlp_ratio: float):
        super().__init__()
        self.norm = nn.LayerNorm(dim, elementwise_affine=False, eps=1e-6)
        self.mlp = Mlp(dim, int(dim * mlp_ratio), approximate="tanh")
        self.modulation = nn.Sequential(nn.SiLU(), nn.Linear(dim, 3 * dim))

    @staticmethod
    def split_modulation(modulation: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(gate, 1 + scale, shift): the form :meth:`forward` uses (cached at inference)."""
        gate, scale, shift = modulation.chunk(3, dim=-1)
        return gate, 1 + scale, shift

    def forward(self, x: torch.Tensor, modulation) -> torch.Tensor:
        gate, scale1, shift = modulation if isinstance(modulation, tuple) else self.split_modulation(modulation)
        return torch.addcmul(x, gate, self.mlp(torch.addcmul(shift, self.norm(x), scale1)))


class TimeModulatedFlowNet(nn.Module):
    """v(z_t, t) = output(layers(input(z_t))), every layer modulated by the flow time alone.

    Subclasses build ``input``, ``time``, ``layers`` (each with a ``modulation`` head and a
    ``split_modulation``) and ``output``; VITA's cached-modulation solver serves all of them.
    """

    def modulations(self, t: torch.Tensor) -> list[torch.Tensor]:
        """Per-layer modulation vectors for flow times ``t``; they depend on t alone."""
        emb = self.time(t)
        return [layer.modulation(emb) for layer in self.layers]

    def forward(self, z: torch.Tensor, t: torch.Tensor, modulations: list | None = None):
        mods = modulations if modulations is not None else self.modulations(t)
        x = self.input(z)
        for layer, mod in zip(self.layers, mods):
            x = layer(x, mod)
        return self.output(x)


class SimpleFlowNet(TimeModulatedFlowNet):
    """The conditioning-free MLP velocity net v(z_t, t)."""

    def __init__(self, dim: int, n_layers: int, mlp_ratio: float, sinusoid_dim: int):
        super().__init__()
        self.input = nn.Linear(dim, dim)
        self.time = TimeEmbedding(dim, sinusoid_dim, hidden_dim=2 * dim)
        self.layers = nn.ModuleList(FlowLayer(dim, mlp_ratio) for _ in range(n_layers))
        self.output = nn.Sequential(nn.LayerNorm(dim), nn.Linear(dim, dim))
        # As the reference: xavier everywhere (this overrides adaLN-zero), N(0, .02) for the time MLP.
        for m in self.modules():
            if isinstance(m, nn.Linear):
                nn.init.xavier_uniform_(m.weight)
                nn.init.zeros_(m.bias)
        for m in self.time.mlp:
            if isinstance(m, nn.Linear):
                nn.init.normal_(m.weight, std=0.02)



class TokenMix(nn.Module):
    """A Linear over the token axis: (B, N_in, C) -> (B, N_out, C)."""

    def __init__(self, n_in: int, n_out: int):
        super().__init__()
        self.linear = nn.Linear(n_in, n_out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.linear(x.transpose(1, 2)).transpose(1, 2)


class GridActionEncoder(nn.Module):
    """(B, T, D) -> (B, N, L): per-step Linear + GELU, then a linear mix of the T steps into N tokens."""

    def __init__(self, action_dim: int, horizon: int, n_tokens: int, latent_dim: int, variational: bool):
        super().__init__()
        self.embed = nn.Linear(action_dim, latent_dim)
        self.mix = TokenMix(horizon, n_tokens)
        self.out = nn.Linear(latent_dim, 2 * latent_dim) if variational else nn.Identity()
        init_flow_weights(self)

    def forward(self, actions: torch.Tensor) -> torch.Tensor:
        return self.out(self.mix(F.gelu(self.embed(actions))))


class GridActionDecoder(nn.Module):
    """(B, N, L) -> (B, T, D): a linear mix of the N tokens into T steps, then a per-step MLP."""

    def __init__(self, action_dim: int, horizon: int, n_tokens: int, latent_dim: int):
        super().__init__()
        self.mix = TokenMix(n_tokens, horizon)
        self.mlp = Mlp(latent_dim, latent_dim, action_dim)
        init_flow_weights(self)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.mlp(self.mix(z))


class GridFlowNet(TimeModulatedFlowNet):
    """Conditioning-free transformer velocity net on latent tokens: v(z_t, t), z_t (B, N, L)."""

    def __init__(self, dim: int, n_tokens: int, n_layers: int, n_heads: int, mlp_ratio: float,
                 sinusoid_dim: int, dropout: float):
        super().__init__()
        self.input = nn.Linear(dim, dim)
        self.time = TimeEmbedding(dim, sinusoid_dim, hidden_dim=4 * sinusoid_dim)
        self.layers = nn.ModuleList(AdaLNBlock(dim, n_heads, mlp_ratio, dropout, qk_norm=True, rope_len=n_tokens)
                                    for _ in range(n_layers))
        self.output = nn.Sequential(nn.LayerNorm(dim), nn.Linear(dim, dim))
        init_flow_weights(self, self.time.mlp)



class VITAPolicy(Policy):
    name = "vita"
    config_class = VITAConfig

    def __init__(self, config: VITAConfig, spec: PolicySpec):
        super().__init__(config, spec)
        L = config.latent_dim
        self.observer = make_observer(spec, config, grid=config.variant == "grid")
        self.vision_head = nn.Linear(self.observer.out_dim, L)
        if config.variant == "grid":
            n = self.observer.out_shape[0]
            self.action_encoder = GridActionEncoder(spec.action_dim, spec.horizon, n, L, config.variational)
            self.action_decoder = GridActionDecoder(spec.action_dim, spec.horizon, n, L)
            self.flow = GridFlowNet(L, n, config.flow_layers, config.flow_heads, config.flow_mlp_ratio,
                                    config.time_sinusoid_dim, config.flow_dropout)
        else:
            self.action_encoder = ActionEncoder(
                spec.action_dim, spec.horizon, L, config.encoder_layers, config.variational
            )
            self.action_decoder = ActionDecoder(spec.action_dim, spec.horizon, L, config.decoder_blocks)
            self.flow = SimpleFlowNet(L, config.flow_layers, config.flow_mlp_ratio, config.time_sinusoid_dim)
        self._inference_modulations: tuple | None = None

    # -- parts -----------------------------------------------------------------------------
    def encode_actions(self, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """z1 and, for the variational ablation, the KL term."""
        out = self.action_encoder(actions)
        if not self.config.variational:
            return out, None
        mu, logvar = out.chunk(2, dim=-1)
        kl = 0.5 * (mu.pow(2) + logvar.exp() - 1 - logvar).sum(-1).mean()
        z = mu + torch.randn_like(mu) * (0.5 * logvar).exp() if self.training else mu
        return z, kl

    def solve(self, z0: torch.Tensor) -> torch.Tensor:
        """Euler-integrate the flow from z0; differentiable in training."""
        if self.training or torch.is_grad_enabled():
            return euler_integrate(self.flow, z0, self.config.euler_steps)
        mods = self._cached_modulations(z0)
        z, dt = z0, 1.0 / self.config.euler_steps
        for k in range(self.config.euler_steps):
            z = z.add(self.flow(z, None, mods[k]), alpha=dt)
        return z

    def _cached_modulations(self, z0: torch.Tensor) -> list[list[torch.Tensor]]:
        """At inference the time grid is fixed, so its embeddings and modulations are too.

        The cache is keyed on the parameters' in-place version counters, so optimizer and EMA
        updates invalidate it.
        """
        params = [p for m in [self.flow.time, *(layer.modulation for layer in self.flow.layers)] for p in m.parameters()]
        key = (z0.device, z0.dtype, tuple(p._version for p in params), tuple(id(p) for p in params))
        if self._inference_modulations is None or self._inference_modulations[0] != key:
            steps = self.config.euler_steps
            t = torch.arange(steps, device=z0.device, dtype=z0.dtype) / steps
            per_layer = self.flow.modulations(t)  # each (steps, k L)
            mods = [[layer.split_modulation(m[k : k + 1]) for layer, m in zip(self.flow.layers, per_layer)]
                    for k in range(steps)]
            self._inference_modulations = (key, mods)
        return self._inference_modulations[1]

    # -- interface -------------------------------------------------------------------------
    def predict_from_features(self, features):
        z0 = self.vision_head(features)
        return self.action_decoder(self.solve(z0))

    def compute_loss(self, batch):
        cfg = self.config
        actions = batch["action"]
        z0 = self.vision_head(self.encode_observation(batch))
        z1, kl = self.encode_actions(actions)

        x0, x1 = z0, z1
        if cfg.ot_pairing:
            i, j = ot_pair_indices(z0, z1)
            x0, x1 = z0[i], z1[j]
        t = torch.rand(len(x0), device=z0.device)
        xt, target = linear_path(x0, x1, t, cfg.sigma)
        fm = F.mse_loss(self.flow(xt, t), target)

        z1_hat = euler_integrate(self.flow, z0, cfg.euler_steps)
        flc = F.mse_loss(z1_hat, z1)
        fld = F.l1_loss(self.action_decoder(z1_hat), actions)
        ae = F.l1_loss(self.action_decoder(z1), actions)

        loss = cfg.fm_weight * fm + cfg.flc_weight * flc + cfg.fld_weight * fld + cfg.ae_weight * ae
        terms = {"fm": fm, "flc": flc, "fld": fld, "ae": ae}
        if cfg.enc_contrastive_weight:
            terms["enc_nce"] = info_nce(z0, z1, cfg.contrastive_temperature)
            loss = loss + cfg.enc_contrastive_weight * terms["enc_nce"]
        if cfg.flow_contrastive_weight:
            terms["flow_nce"] = info_nce(z0, z1_hat, cfg.contrastive_temperature)
            loss = loss + cfg.flow_contrastive_weight * terms["flow_nce"]
        if kl is not None:
            terms["kl"] = kl
            loss = loss + cfg.kl_weight * kl
        return loss, {k: float(v.detach()) for k, v in terms.items()}
